"""The one-off commands: `multinav label` runs the label stage's expert on one scenario."""

import subprocess
import sys

import yaml
from default_params import default_params_raw

from multinav.config import Combination, LayoutParams
from multinav.data.scenarios import draw_split, scenarios_to_table, write_scenarios


def _label(tmp_path, *args):
    return subprocess.run([sys.executable, "-m", "multinav", "label", *args, "--params", str(tmp_path / "params.yaml"),
                           "--scenarios", str(tmp_path / "train.parquet")], capture_output=True, text=True)  # fmt: skip


def _costs(stdout: str) -> list[str]:
    return [line.split()[3] for line in stdout.splitlines() if line.strip()[:1].isdigit()]


def test_multinav_label_prints_every_step_and_the_original_algorithm_twice_alike(tmp_path):
    raw = default_params_raw(tmp_path)
    raw["expert"]["horizon"] = 5
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(raw))
    rows = draw_split("train", [Combination(vehicles=2, obstacles=1, scenarios=1)], 0, LayoutParams())
    write_scenarios(scenarios_to_table("train", rows), tmp_path / "train.parquet")
    fast = _label(tmp_path, "train-v2_o1-000000", "--steps", "4")
    assert fast.returncode == 0, fast.stderr
    assert "2 vehicles, 1 obstacles, solver slsqp_fd" in fast.stdout
    assert len(_costs(fast.stdout)) == 4
    legacy = _label(tmp_path, "train-v2_o1-000000", "--steps", "4", "--solver", "legacy")
    assert "solver legacy" in legacy.stdout
    assert _costs(legacy.stdout) == _costs(fast.stdout)  # slsqp_fd is the original algorithm, bit for bit
    missing = _label(tmp_path, "train-v9_o9-000000")
    assert missing.returncode == 2 and "no scenario 'train-v9_o9-000000'" in missing.stderr
