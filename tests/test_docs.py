"""The README is a manual a user can follow: short, and every `multinav` command it shows exists."""

import re
from pathlib import Path

from multinav.cli import COMMANDS

README = Path(__file__).resolve().parents[1] / "README.md"


def test_the_readme_stays_a_manual_of_at_most_15_kb():
    assert len(README.read_bytes()) <= 15_000


def test_every_multinav_command_in_the_readme_exists():
    named = set(re.findall(r"`?\bmultinav (\w+)", README.read_text()))
    assert named and named <= set(COMMANDS), named - set(COMMANDS)
