"""The one-off commands: `multinav label` runs the label stage's expert on one scenario."""

import subprocess
import sys

import yaml
from default_params import default_params_raw

from multinav.data.scenario_sets import draw_split, scenarios_to_table, write_scenarios
from multinav.params import Combination, LayoutParams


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


def test_multinav_render_draws_paths_and_animations_of_any_controller(tmp_path):
    from PIL import Image

    raw = default_params_raw(tmp_path)
    raw["expert"]["horizon"] = 5
    raw["evaluate"] = {**raw["evaluate"], "max_steps": 12}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(raw))
    rows = draw_split("test", [Combination(vehicles=2, obstacles=1, scenarios=1)], 0, LayoutParams())
    write_scenarios(scenarios_to_table("test", rows), tmp_path / "test.parquet")

    def render(controller, out):
        files = ["--params", str(tmp_path / "params.yaml"), "--scenarios", str(tmp_path / "test.parquet")]
        cmd = [sys.executable, "-m", "multinav", "render", "test-v2_o1-000000", controller, "--out", tmp_path / out]
        return subprocess.run([*cmd, *files], capture_output=True, text=True)

    for controller, out in (("pursuit", "p.png"), ("original", "o.gif"), ("expert", "e.gif")):
        done = render(controller, out)
        assert done.returncode == 0, done.stderr
        assert f"{controller}: test-v2_o1-000000:" in done.stdout
    assert Image.open(tmp_path / "p.png").size[0] > 100
    assert Image.open(tmp_path / "o.gif").n_frames > 1 and Image.open(tmp_path / "e.gif").n_frames > 1
    bad = render("pursuit", "p.svg")
    assert bad.returncode == 2 and "write a .png" in bad.stderr and not (tmp_path / "p.svg").exists()


def test_multinav_evaluate_gates_the_graph_and_drives_through_the_safety_filter(tmp_path, capsys):
    import json

    from multinav.cli import main
    from multinav.data.scenario_sets import read_scenarios
    from multinav.evaluation.controllers import evaluate_controller
    from multinav.files import METRIC_DIGITS, rounded
    from multinav.params import load_params

    raw = default_params_raw(tmp_path)
    raw["evaluate"] = {**raw["evaluate"], "max_steps": 60, "step_efficiency": False, "n_jobs": 1}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(raw))
    rows = draw_split("test", [Combination(vehicles=4, obstacles=0, scenarios=4)], 0, LayoutParams())
    write_scenarios(scenarios_to_table("test", rows), tmp_path / "test.parquet")
    params = load_params(tmp_path / "params.yaml")

    def cli(controller, *flags):
        out = tmp_path / f"{controller}{''.join(flags)}.json"
        files = ["--params", str(tmp_path / "params.yaml"), "--scenarios", str(tmp_path / "test.parquet")]
        assert main(["evaluate", controller, *files, "--metrics", str(out), *flags]) == 0
        return json.loads(out.read_text())

    def direct(controller, **options):
        scenes = read_scenarios(tmp_path / "test.parquet")
        runs = evaluate_controller(controller, None, params.evaluate, params.world, scenes, **options)
        return rounded({r.key: r.summary for r in runs}, METRIC_DIGITS)  # as stored

    plain, filtered = cli("pursuit"), cli("pursuit", "--safety-filter")
    assert filtered == direct("pursuit", safety=params.scale.safety_filter) != plain
    dense, gated = cli("original"), cli("original", "--radius", "3")
    assert gated == direct("original", radius=3.0) != dense
    for controller, radius, said in (("original", "0", "not a distance > 0 m"), ("pursuit", "3", "pursuit has none")):
        out = tmp_path / "refused.json"
        code = main(["evaluate", controller, "--params", str(tmp_path / "params.yaml"), "--metrics", str(out),
                     "--radius", radius])  # fmt: skip
        assert code == 2 and said in capsys.readouterr().err and not out.exists()
