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


def _commands() -> list[list[str]]:
    """Every `multinav ...` line of the README's code blocks, as its words (comments dropped)."""
    import shlex

    blocks = re.findall(r"```bash\n(.*?)```", README.read_text(), re.S)
    lines = [ln.split("  #")[0].strip() for block in blocks for ln in block.splitlines()]
    return [shlex.split(ln)[1:] for ln in lines if ln.startswith("multinav ")]


def test_every_multinav_line_of_the_readme_parses_and_fits_the_default_profile(tmp_path):
    """Each line parses with the CLI's own parser, and the scenarios, combinations and counts it
    names exist at the default profile, where a fresh `make repro` leaves the user."""
    import yaml

    from multinav.cli import _parser
    from multinav.world.combinations import combination_counts

    profile = yaml.safe_load((README.parent / "profiles" / "default.yaml").read_text())
    grids = {split: profile["sample"][split] for split in ("train", "test")}
    commands = _commands()
    assert len(commands) >= 5
    for words in commands:
        args = _parser().parse_args(words)  # exits (fails the test) on a flag the CLI does not know
        for split, key, index in re.findall(r"\b(train|test)-(v\d+_o\d+)-(\d{6})\b", " ".join(words)):
            assert int(index) < grids[split].get(key, 0), f"{' '.join(words)}: no {split} scenario {key} #{index}"
        for key in getattr(args, "combinations", None) or []:
            combination_counts(key)
            assert key in grids["test"], f"{' '.join(words)}: {key} is not a default test combination"
        if getattr(args, "per_combination", None):
            assert args.per_combination <= min(grids["test"].values()), " ".join(words)
