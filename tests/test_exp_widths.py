"""An experiment reads at a terminal's width, through the real ``dvc`` CLI: ``dvc exp show`` with the
README's options fits 120 columns and names the changed params and every model's success;
``dvc params diff`` and ``multinav sweep`` print no line over 200 characters, whatever the grids."""

import re
import sys

from default_params import REPO
from dvc_repo import MODELS, experiment_project

from multinav.reporting.dvc_metrics import short_name


def _readme_command(name: str) -> list[str]:
    """The README's documented ``dvc exp show`` line, as its words."""
    import shlex

    line = next(ln for ln in (REPO / "README.md").read_text().splitlines() if ln.startswith(f"dvc exp {name} "))
    return shlex.split(line.split("  #")[0])


def test_an_experiment_of_two_keys_reads_in_120_columns(tmp_path):
    sh, dvc = experiment_project(tmp_path)

    sh(dvc, "exp", "run", "-q", "-n", "two-keys", "-S", "train.lr=0.02", "-S", "sample.train.v1_o0=250")
    words = _readme_command("show")
    shown = sh(dvc, *words[1:])  # piped: DVC prints the whole table, at its natural width
    lines = shown.splitlines()
    assert max(map(len, lines)) <= 120, shown
    head = next(ln for ln in lines if "Experiment" in ln)
    assert {"train.lr", "sample.train.v1_o0"} <= set(head.split())
    assert {short_name(m) for m in MODELS[:7]} <= set(head.split())  # every trained model
    assert "…" not in shown and "two-keys" in shown

    changed = sh(dvc, "params", "diff")
    assert "sample.train.v1_o0" in changed and "train.lr" in changed
    assert max(map(len, changed.splitlines())) <= 200, changed
    sh(dvc, "exp", "run", "-q", "-n", "other-lr", "-S", "train.lr=0.05")
    table = sh(sys.executable, "-m", "multinav", "sweep", "train.lr", "--metric", "success_3plus")
    # success_3plus of the A-GNN (i = 0): (0.05 + 250 / 1e4 + 1 / 1e3) / 2, read from the experiment's commit
    assert re.search(r"\| 0\.05 \| .* \| other-lr \| 0\.038 \| ", table), table
    assert max(map(len, table.splitlines())) <= 200, table


def test_longer_names_and_keys_fit_once_the_ablations_columns_are_dropped(tmp_path):
    """The README's budget: the experiment's name and its changed keys add up to 37 characters
    within 120 columns; 50 do not, and fit once ``|no_.*`` joins ``--drop``."""
    sh, dvc = experiment_project(tmp_path)
    name, keys = "two-long-keys", ("train.data_fraction", "sample.train.v1_o0")  # 13 + 19 + 18 = 50
    sh(dvc, "exp", "run", "-q", "-n", name, "-S", f"{keys[0]}=0.5", "-S", f"{keys[1]}=250")
    words = _readme_command("show")
    drop = words.index("--drop") + 1
    wide = sh(dvc, *words[1:])
    assert max(map(len, wide.splitlines())) > 120
    words[drop] += "|no_.*"
    shown = sh(dvc, *words[1:])
    head = next(ln for ln in shown.splitlines() if "Experiment" in ln).split()
    assert max(map(len, shown.splitlines())) <= 120 and set(keys) <= set(head) and name in shown, shown
    assert {short_name(m) for m in MODELS[:5]} <= set(head) and not any(h.startswith("no_") for h in head)
