"""Report pieces: ours-beside-paper tables, the attention matrices, figures, the runtime timer."""

import json

import numpy as np
import pytest
import yaml

from multinav.evaluation.policies import GoalSeekingPolicy
from multinav.evaluation.timing import batch_policy_controller, time_closed_loop
from multinav.params import LayoutParams
from multinav.reporting import figures, tables
from multinav.reporting.attention import attention_over_episode
from multinav.reporting.paper import is_unseen, paper_results
from multinav.world.combinations import combination_order
from multinav.world.dynamics import BicycleModel
from multinav.world.geometry import Footprint
from multinav.world.scenarios import sample_scenario


def test_paper_tables_are_complete():
    paper = paper_results()
    for name in ("table1", "ablation", "runtime_seconds_per_step"):
        assert len(paper[name]) == 25
    assert paper["table1"]["v6_o2"]["agnn"] == {"success_to_goal": 0.8717, "collision_rate": 1.8932e-3,
                                                "step_efficiency": 2.835}  # fmt: skip
    assert paper["ablation"]["v6_o2"]["agnn_no_unet"]["success_to_goal"] == 0.1423
    assert paper["runtime_seconds_per_step"]["v1_o0"]["mpc_s"] == 0.6323
    assert is_unseen("v3_o1") and is_unseen("v6_o0") and not is_unseen("v3_o0") and not is_unseen("v2_o4")
    assert combination_order(["v2_o1", "v10_o0", "v1_o4"]) == ["v1_o4", "v2_o1", "v10_o0"]


def test_table_cells_and_bold_best():
    ours = {
        "agnn": {"v2_o1": {"success_to_goal": 0.91, "collision_rate": 1e-4}},
        "gain": {"v2_o1": {"success_to_goal": 0.95, "collision_rate": 3e-4}},
    }
    text = tables.table1(ours)
    row = next(line for line in text.splitlines() if line.startswith("| 2 | 1 |"))
    assert "0.910 / 0.963" in row and "**0.950** / 0.625" in row and "– / 0.622" in row
    rate_row = [line for line in text.splitlines() if line.startswith("| 2 | 1 |")][1]
    assert "**1.00e-04** / 1.60e-04" in rate_row
    assert "| 3* | 1* |" in text  # unseen rows are starred
    tie = tables.table1({a: {"v1_o0": {"success_to_goal": 0.0}} for a in ("agnn", "gain", "mlp")})
    row = next(line for line in tie.splitlines() if line.startswith("| 1 | 0 |"))
    assert "**" not in row and row.count("0.000 / ") == 3  # a tie is nobody's best


def test_fidelity_table_reports_the_difference():
    text = tables.fidelity_table({"v2_o2": {"success_to_goal": 0.9, "collision_rate": 2e-4, "episodes": 500}})
    row = next(line for line in text.splitlines() if line.startswith("| 2 | 2 |"))
    assert "| 0.900 | 0.888 | 0.868 | +0.012 |" in row


@pytest.fixture(scope="module")
def original_policy():
    from multinav.models.policy import Policy

    return Policy.load("original")


def test_attention_matrices_match_the_edges(original_policy):
    scenario = sample_scenario(np.random.default_rng(0), 3, 2, LayoutParams(), placement="test")
    states = np.stack([scenario.starts, scenario.starts + [1.0, 0.5, 0.1, 0.3]])
    logits = attention_over_episode(original_policy, states, scenario.targets, scenario.obstacles)
    assert logits.shape == (2, 3, 5)
    assert np.all(logits[:, np.arange(3), np.arange(3)] == 0)  # no self-loops
    # Every other entry is an edge of the dense graph and carries a logit.
    off = ~np.eye(3, 5, dtype=bool)
    assert np.all(logits[:, off] != 0)
    # Independent check of one state: the mean over layers of the per-edge logits.
    from multinav.world.batch import SceneBatch

    graph, layers = original_policy.attention(SceneBatch.from_scenarios([scenario]))
    src, dst = layers[0].edge_index.numpy()
    k = int(np.nonzero((dst == 1) & (src == 4))[0][0])  # obstacle node 4 -> vehicle 1
    expected = np.mean([layer.logits.numpy()[k] for layer in layers])
    assert logits[0, 1, 4] == pytest.approx(expected, rel=1e-5)


def test_figures_render(tmp_path):
    fp = Footprint.default()
    states = np.zeros((5, 2, 4))
    states[:, 0, 0] = np.linspace(0, 4, 5)
    states[:, 1, 0] = 4.0  # vehicle 0 drives into vehicle 1
    targets = np.array([[10.0, 0, 0], [10.0, 5, 0]])
    obstacles = np.array([[0.0, 6.0, 1.0]])
    hit = figures.collision_states(states, obstacles, fp)
    assert hit[:, 0].tolist() == [False, False, True, True, True]
    out = figures.trajectory_comparison({"a": (states, targets, obstacles)}, fp, tmp_path / "t.png")
    gif = figures.episode_gif(states, targets, obstacles, fp, tmp_path / "e.gif")
    att = figures.attention_heatmaps(states, targets, obstacles, np.zeros((5, 2, 3)), fp, tmp_path / "a.png", [0, 4])
    for path in (out, gif, att):
        assert path.stat().st_size > 1000
    assert gif.read_bytes()[:6] == b"GIF89a"
    from PIL import Image

    strided = figures.episode_gif(states, targets, obstacles, fp, tmp_path / "e2.gif", every=2)  # report.gif_every
    assert [Image.open(g).n_frames for g in (gif, strided)] == [5, 3]  # states 0, 2, 4


def test_runtime_timer_counts_calls_after_warmup_in_closed_loop():
    seen = []
    policy = GoalSeekingPolicy()

    def recording(batch):
        seen.append(batch.states.copy())
        return policy(batch)

    scenarios = [sample_scenario(np.random.default_rng(s), 2, 1, LayoutParams()) for s in range(3)]
    timing = time_closed_loop(batch_policy_controller(recording), scenarios, BicycleModel.default(), steps=7, warmup=2)
    assert timing.calls == 3 * 5 and timing.mean_s > 0
    assert len(seen) == 21
    assert not np.allclose(seen[0], seen[6])  # the controller drove the states forward
    with pytest.raises(ValueError, match="must exceed warmup"):
        time_closed_loop(batch_policy_controller(policy), scenarios, BicycleModel.default(), steps=2, warmup=2)


def test_runs_table_sets_each_runs_means_beside_the_papers(tmp_path):
    from multinav.reporting.variants import committed_variants, describe_run

    rows = {"v1_o1": {"success_to_goal": 0.9, "all_success_share": 0.9, "collision_rate": 1e-3},
            "v3_o0": {"success_to_goal": 0.5, "all_success_share": 0.2, "collision_rate": 3e-3},
            "v4_o2": {"success_to_goal": 0.2, "all_success_share": 0.1, "collision_rate": None}}  # fmt: skip
    variant = tmp_path / "geometry"
    (variant / "metrics").mkdir(parents=True)
    (variant / "metrics" / "agnn.json").write_text(json.dumps(rows))
    (variant / "params.yaml").write_text(yaml.safe_dump({
        "expert": {"solver": "ipopt"}, "train": {"max_epochs": 25},
        "architectures": {"agnn": {"edge_geometry": True}, "gain": {}, "transformer": {"edge_geometry": True}}}))
    (tmp_path / "empty").mkdir()  # no params, no metrics: not a variant
    found = committed_variants(tmp_path)
    assert list(found) == ["geometry"] and found["geometry"][1] == {"agnn": rows}
    assert describe_run(found["geometry"][0]) == (
        "labels by `ipopt`, at most 25 epochs, `edge_geometry: true` for agnn, transformer")
    distilled = {"expert": {"solver": "slsqp_fd"}, "train": {"max_epochs": 25, "teacher": "original"}}
    assert describe_run(distilled) == ("labels by `slsqp_fd`, trained on the released checkpoint's controls at "
                                       "those states, at most 25 epochs, every model as published")
    mined = {"expert": {"solver": "slsqp_fd"}, "train": {"max_epochs": 25},
             "mine": {"enabled": True, "rounds": 1, "combinations": ["v10_o0", "v20_o0"], "arena": "growing",
                      "architectures": ["agnn"]}}  # fmt: skip
    assert describe_run(mined) == ("labels by `slsqp_fd`, plus 1 collision-mining round on v10_o0, v20_o0 in the "
                                   "growing arena for agnn, at most 25 epochs, every model as published")
    assert describe_run({**mined, "mine": {**mined["mine"], "enabled": False}}).startswith("labels by `slsqp_fd`, at")
    text = tables.runs_table({"this run": {"gain": rows}, "geometry": found["geometry"][1]}, ["agnn", "gain"])
    head, _, agnn, gain = text.splitlines()
    assert head == "| model | this run | geometry | paper |"
    # success over all rows 1.6 / 3, over the 3+ vehicle rows 0.7 / 2, collisions over the rows that have one
    ours = "0.533 / 0.350 / 2.00e-03"
    paper = paper_results()["table1"]
    success = np.mean([paper[k]["agnn"]["success_to_goal"] for k in paper])
    crowd = np.mean([paper[k]["agnn"]["success_to_goal"] for k in paper if int(k[1]) >= 3])
    rates = [paper[k]["agnn"]["collision_rate"] for k in paper if paper[k]["agnn"]["collision_rate"] is not None]
    assert agnn == f"| A-GNN | – | {ours} | {success:.3f} / {crowd:.3f} / {np.mean(rates):.2e} |"
    assert gain.startswith(f"| GAIN | {ours} | – | ")
