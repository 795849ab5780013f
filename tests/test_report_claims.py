"""The claims section: verdicts against hand-built metrics and the paper's own table."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import yaml
from default_params import default_params_file, default_params_raw

from multinav.reporting.claims import best_in_rows, claims_section, gap_to_paper
from multinav.reporting.paper import paper_results


@pytest.fixture
def paper_as_ours() -> dict:
    """The paper's Table I and ablation columns, shaped like our evaluate metrics."""
    ours: dict = {}
    for table in ("table1", "ablation"):
        for key, row in paper_results()[table].items():
            for arch, values in row.items():
                ours.setdefault(arch, {})[key] = dict(values)
    return ours


def test_the_papers_own_numbers_satisfy_every_claim_with_no_gap(paper_as_ours):
    text = claims_section(paper_as_ours)
    assert "fails" not in text
    assert text.count("**holds**") == 4
    for arch in ("agnn", "gain", "agnn_no_unet"):
        n, mean, _, worst = gap_to_paper(paper_as_ours, arch, "table1" if arch == "gain" else "ablation")
        assert (n, mean, worst) == (25, 0.0, 0.0)


def test_a_baseline_ahead_in_one_row_is_named(paper_as_ours):
    ours = copy.deepcopy(paper_as_ours)
    ours["gain"]["v4_o1"]["success_to_goal"] = 0.99  # above the A-GNN's 0.955
    ours["mlp"]["v1_o2"]["success_to_goal"] = 0.99  # one vehicle: outside the claim
    rows, failures = best_in_rows(ours, "agnn", ["gain", "mlp"], "success_to_goal", higher_is_better=True,
                                  min_vehicles=3)  # fmt: skip
    assert len(rows) == 15
    assert failures == [("v4_o1", "gain", ours["agnn"]["v4_o1"]["success_to_goal"], 0.99)]
    assert "**fails** in 1 of 15 rows: v4_o1 (0.955 vs GAIN 0.990)" in claims_section(ours)


def test_a_success_tie_fails_but_a_collision_tie_at_zero_passes():
    ours = {
        "agnn": {"v3_o0": {"success_to_goal": 0.5, "collision_rate": 0.0}},
        "gain": {"v3_o0": {"success_to_goal": 0.5, "collision_rate": 0.0}},
    }
    _, fails = best_in_rows(ours, "agnn", ["gain"], "success_to_goal", higher_is_better=True)
    assert fails == [("v3_o0", "gain", 0.5, 0.5)]
    _, fails = best_in_rows(ours, "agnn", ["gain"], "collision_rate", higher_is_better=False, strict=False)
    assert fails == []
    ours["agnn"]["v3_o0"]["collision_rate"] = 1e-3
    _, fails = best_in_rows(ours, "agnn", ["gain"], "collision_rate", higher_is_better=False, strict=False)
    assert fails == [("v3_o0", "gain", 1e-3, 0.0)]


def test_gap_and_generalisation_are_the_hand_computed_means():
    paper = paper_results()["table1"]
    ours = {
        "agnn": {
            "v1_o0": {"success_to_goal": 0.8},
            "v3_o0": {"success_to_goal": 0.6},
            "v4_o0": {"success_to_goal": 0.5},
            "v6_o2": {"success_to_goal": 0.3},
        }
    }
    n, mean, worst, diff = gap_to_paper(ours, "agnn")
    diffs = {k: ours["agnn"][k]["success_to_goal"] - paper[k]["agnn"]["success_to_goal"] for k in ours["agnn"]}
    assert n == 4
    assert mean == pytest.approx(sum(diffs.values()) / 4)
    assert worst == "v6_o2" and diff == pytest.approx(0.3 - paper["v6_o2"]["agnn"]["success_to_goal"])
    text = claims_section(ours)
    expected_paper = (paper["v4_o0"]["agnn"]["success_to_goal"] + paper["v6_o2"]["agnn"]["success_to_goal"]) / 2
    assert "mean A-GNN success 0.400 over 2 rows, against 0.700 on 1–3 vehicles" in text
    assert f"the paper's mean over the same rows is {expected_paper:.3f}" in text
    assert "not checked" in text  # no baselines: nothing to compare against


def test_no_agnn_means_nothing_to_check():
    assert "nothing to check" in claims_section({"gain": {}})


def test_validation_losses_reproduce_the_checkpoints_own(tmp_path, repo_root, monkeypatch):
    import json

    from synthetic_labels import synthetic_set

    from multinav.models.checkpoint import load_checkpoint
    from multinav.params import parse_params
    from multinav.reporting.imitation_fit import fit_table, training_batches, validation_losses
    from multinav.training.run import run_training

    raw = default_params_raw(tmp_path)
    raw["train"] = {"max_epochs": 2, "batch_size": 16, "seed": 3}
    raw["model"] = {"hidden": 8}
    params = parse_params(raw)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    monkeypatch.chdir(tmp_path)
    data = synthetic_set(n_trajectories=12, steps=6)
    run_training("mlp", params, data, "x", tmp_path / "models" / "mlp", log=lambda _: None)
    history = json.loads((tmp_path / "models" / "mlp" / "history.json").read_text())

    losses = validation_losses(params, data, tmp_path / "models")
    assert set(losses) == {"mlp", "original"}
    assert losses["mlp"] == pytest.approx(history["best_val_loss"], rel=1e-6)
    assert 0 < losses["original"] < 10  # the released model on the synthetic rule: finite, not zero
    # BatchNorm's counter: one per training batch up to the best epoch (validation runs in eval
    # mode and counts none); the released weights say 66,056 batches
    batches = training_batches(params, tmp_path / "models")
    n_train = len(data.split(params.train.val_fraction, params.train.seed, by=params.train.split)[0])
    assert batches == {"mlp": history["best_epoch"] * math.ceil(n_train / 16), "original": 66056}
    table = fit_table(losses, {"mlp": history}, batches=batches)
    ratio = losses["mlp"] / losses["original"]
    assert (f"| No Graph (MLP) | {losses['mlp']:.4f} | {ratio:.2f} | 2 | {history['best_epoch']} "
            f"| {batches['mlp']:,} |") in table
    # a committed variant's losses on its own labels, as one more column
    (tmp_path / "variants" / "old").mkdir(parents=True)
    (tmp_path / "variants" / "old" / "imitation.json").write_text(json.dumps({"losses": {"original": 0.4078}}))
    from multinav.reporting.document import variant_imitation

    table = fit_table(losses, {"mlp": history}, variant_imitation(tmp_path / "variants"), batches)
    assert table.splitlines()[0].endswith("| best epoch | training batches | old (its labels) |")
    assert f"| released checkpoint | {losses['original']:.4f} | 1.00 | – | – | 66,056 | 0.4078 |" in table
    mlp_row = next(line for line in table.splitlines() if line.startswith("| No Graph (MLP) |"))
    assert mlp_row.endswith(" – |")  # the variant has no loss for it
    # the released checkpoint's loss on the variant's labels, named when another expert made them
    from multinav.reporting.imitation_fit import released_across_labels

    assert released_across_labels(losses, "slsqp_fd", variant_imitation(tmp_path / "variants")) == ""  # solver unknown
    (tmp_path / "variants" / "old" / "params.yaml").write_text(yaml.safe_dump({"expert": {"solver": "ipopt"}}))
    others = variant_imitation(tmp_path / "variants")
    assert ("agrees better with this run's `slsqp_fd` labels than with the `ipopt` labels of old: validation loss "
            "0.3711 against 0.4078 (0.91×).") in released_across_labels({"original": 0.3711}, "slsqp_fd", others)
    assert ("agrees no better with this run's `slsqp_fd` labels than with the `ipopt` labels of old: validation "
            "loss 0.4500 against 0.4078 (1.10×).") in released_across_labels({"original": 0.45}, "slsqp_fd", others)
    assert released_across_labels(losses, "ipopt", others) == ""  # the same expert: its labels, nothing to set beside

    # the obstacle bands: lone vehicles with obstacles only, each vehicle in the band of its gap
    from multinav.reporting.imitation_fit import OBSTACLE_BANDS, control_errors, obstacle_breakdown
    from multinav.training.dataset import nearest_obstacle_gap

    assert obstacle_breakdown(params, data, tmp_path / "models") == {}  # no lone vehicle meets an obstacle
    rng = np.random.default_rng(1)
    lone = synthetic_set(n_trajectories=10, steps=6)
    lone = lone.subset(np.flatnonzero(lone.vehicle_mask.sum(1) == 2))  # 2 vehicles, 1 obstacle
    lone.vehicle_mask[:, 1] = False
    lone.states[:, 0, :2] = lone.obstacles[:, 0, :2] + rng.uniform(-9, 9, (len(lone), 2))
    bands = obstacle_breakdown(params, lone, tmp_path / "models")
    assert set(bands) == {"mlp", "original"}
    val = lone.split(params.train.val_fraction, params.train.seed, by=params.train.split)[1]
    gap = nearest_obstacle_gap(val)[:, 0]
    assert [b["vehicles"] for b in bands["mlp"]] == [int(((gap >= lo) & (gap < hi)).sum()) for lo, hi in OBSTACLE_BANDS]
    model = load_checkpoint(tmp_path / "models" / "mlp" / "best.pt")[0]
    errors = control_errors(model, val)[:, 0]
    for band, (lo, hi) in zip(bands["mlp"], OBSTACLE_BANDS, strict=True):
        sel = (gap >= lo) & (gap < hi)
        expected = errors[sel, 1].mean() if sel.any() else None
        assert band["steer"] == (None if expected is None else pytest.approx(expected))


def test_report_from_metrics_alone_has_the_claims_and_tables(tmp_path, repo_root, paper_as_ours):
    import json

    from multinav.params import load_stage_params
    from multinav.reporting.document import build_report

    metrics = tmp_path / "metrics"
    metrics.mkdir()
    for arch, rows in paper_as_ours.items():
        (metrics / f"{arch}.json").write_text(json.dumps({k: {**v, "episodes": 7} for k, v in rows.items()}))
    empty = tmp_path / "empty"
    empty.mkdir()
    params = load_stage_params(default_params_file(tmp_path), "report")  # reads only what it declares
    readme = build_report(params, metrics, empty, empty, empty, tmp_path / "out", variants_dir=empty)
    text = readme.read_text()
    assert "## The paper's claims, checked on this run" in text
    assert "## This run beside the committed variants" not in text  # none committed
    assert text.count("**holds**") == 4
    assert "- evaluation: 7 test scenarios per combination" in text
    assert "## Imitation" not in text  # no labels, no checkpoints: nothing to compare
    assert "| 3* | 2* | **0.930** / 0.930 |" in text
    assert "## Beyond the paper" not in text  # no scale metrics yet

    (metrics / "scale").mkdir()
    row = {"success_to_goal": 0.6, "all_success_share": 0.2, "collision_rate": 0.001, "start_half_width": 25.0,
           "max_steps": 300, "radius": 10.0}  # fmt: skip
    (metrics / "scale" / "agnn.json").write_text(json.dumps({"fixed": {"v20_o0": row}}))
    (metrics / "scale" / "mlp.json").write_text("{}")
    variant = tmp_path / "variants" / "geometry"
    (variant / "metrics").mkdir(parents=True)
    (variant / "metrics" / "agnn.json").write_text((metrics / "agnn.json").read_text())
    chosen = {"expert": {"solver": "ipopt"}, "train": {"max_epochs": 5},
              "architectures": {"agnn": {"edge_geometry": True}}}  # fmt: skip
    (variant / "params.yaml").write_text(yaml.safe_dump(chosen))
    text = build_report(params, metrics, empty, empty, empty, tmp_path / "out", variants_dir=variant.parent).read_text()
    assert "## Beyond the paper: 8 to 50 vehicles" in text
    assert "Every model's graph here was gated at 10 m (`scale.radius`)." in text
    epochs = params.train.max_epochs
    assert f"- this run: labels by `slsqp_fd`, at most {epochs} epochs, every model as published" in text
    assert "- geometry: labels by `ipopt`, at most 5 epochs, `edge_geometry: true` for agnn" in text
    same = next(line for line in text.splitlines() if line.startswith("| A-GNN | ") and line.count("|") == 5)
    assert len(set(same.strip("| ").split(" | ")[1:])) == 1  # the paper's rows as ours: one mean thrice
    assert "| fixed | 20 | 0 | 50 m, 300 | 0.600 / 0.200 / 1.00e-03 | 0.16 | 0.38 |" in text  # with the anchors


def test_nearest_vehicle_distance_by_brute_force():
    from synthetic_labels import synthetic_set

    from multinav.training.dataset import nearest_vehicle_distance

    data = synthetic_set(n_trajectories=9, steps=4)
    nearest = nearest_vehicle_distance(data)
    for s in range(len(data)):
        real = np.flatnonzero(data.vehicle_mask[s])
        for i in real:
            others = [np.hypot(*(data.states[s, i, :2] - data.states[s, j, :2])) for j in real if j != i]
            assert nearest[s, i] == (pytest.approx(min(others)) if others else np.inf)
        assert np.isinf(nearest[s, ~data.vehicle_mask[s]]).all()


def test_nearest_obstacle_gap_by_brute_force():
    from synthetic_labels import synthetic_set

    from multinav.training.dataset import nearest_obstacle_gap

    data = synthetic_set(n_trajectories=9, steps=4)  # 0, 1 and 2 discs
    gap = nearest_obstacle_gap(data)
    for s in range(len(data)):
        discs = data.obstacles[s][data.obstacle_mask[s]]
        for i in np.flatnonzero(data.vehicle_mask[s]):
            edges = [np.hypot(*(data.states[s, i, :2] - d[:2])) - d[2] for d in discs]
            assert gap[s, i] == (pytest.approx(min(edges)) if edges else np.inf)
        assert np.isinf(gap[s, ~data.vehicle_mask[s]]).all()


def test_control_errors_add_up_to_the_vehicle_part_of_the_loss():
    import torch
    from synthetic_labels import synthetic_set

    from multinav.models.registry import build_model
    from multinav.params import ModelParams, TrainParams
    from multinav.reporting.imitation_fit import control_errors
    from multinav.training.loop import evaluate_loss

    data = synthetic_set(n_trajectories=12, steps=5)
    torch.manual_seed(0)
    model = build_model("agnn", ModelParams(hidden=8)).eval()
    errors = control_errors(model, data, batch_size=7)
    assert np.isnan(errors[~data.vehicle_mask]).all() and np.isfinite(errors[data.vehicle_mask]).all()
    loss = evaluate_loss(model, data, TrainParams(batch_size=1000, obstacle_weight=0.0), torch.device("cpu"))
    assert errors[data.vehicle_mask].sum(-1).mean() == pytest.approx(loss, rel=1e-5)

    class Zero(torch.nn.Module):
        def forward(self, x, edge_index):
            return torch.zeros(len(x), 2)

    assert np.allclose(control_errors(Zero(), data)[data.vehicle_mask], data.controls[data.vehicle_mask] ** 2)


def test_proximity_table_puts_bands_in_rows_and_models_in_columns():
    from multinav.reporting.imitation_fit import proximity_table

    entry = [{"band": [0.0, 5.0], "vehicles": 1200, "pedal": 0.25, "steer": 0.5, "response_pedal": 0.1,
              "response_steer": 0.2},
             {"band": [20.0, np.inf], "vehicles": 3, "pedal": None, "steer": None, "response_pedal": None,
              "response_steer": None}]  # fmt: skip
    table = proximity_table({"original": entry, "agnn": entry})
    lines = table.splitlines()
    assert lines[0] == "| nearest vehicle | vehicles | A-GNN | released checkpoint |"
    assert lines[2] == "| 0–5 m | 1,200 | 0.500 / 0.250 | 0.500 / 0.250 |"
    assert lines[3] == "| ≥ 20 m | 3 | – | – |"
    assert proximity_table({"agnn": entry}, prefix="response_").splitlines()[2] == "| 0–5 m | 1,200 | 0.200 / 0.100 |"


def test_interaction_response_is_zero_without_vehicle_edges_to_remove():
    import torch
    from synthetic_labels import synthetic_set

    from multinav.models.registry import build_model
    from multinav.params import ModelParams
    from multinav.reporting.imitation_fit import interaction_response

    data = synthetic_set(n_trajectories=9, steps=3)  # 1, 2 and 3 vehicles
    alone = data.vehicle_mask.sum(1) == 1
    torch.manual_seed(0)
    agnn = build_model("agnn", ModelParams(hidden=8)).eval()
    response = interaction_response(agnn, data, batch_size=5)
    assert np.isnan(response[~data.vehicle_mask]).all()
    assert np.allclose(response[alone][data.vehicle_mask[alone]], 0.0, atol=1e-6)  # nothing to remove
    assert response[~alone][data.vehicle_mask[~alone]].mean() > 1e-3  # the others do change its output
    mlp = build_model("mlp", ModelParams(hidden=8)).eval()  # no edges at all
    assert np.allclose(interaction_response(mlp, data)[data.vehicle_mask], 0.0, atol=1e-6)


def test_report_names_each_changed_option_and_the_models_it_applies_to(tmp_path):
    from multinav.params import load_params
    from multinav.reporting.document import deviations

    raw = default_params_raw(tmp_path)
    assert deviations(load_params(default_params_file(tmp_path))) == (
        "- options: every one at its default (README, Deviations)"
    )
    raw["architectures"] = {"agnn": {"edge_geometry": True}, "agnn_no_unet": {"edge_geometry": True}}
    raw["model"]["norm"] = "layer"
    raw["train"]["augment"] = True
    path = tmp_path / "changed.yaml"
    path.write_text(yaml.safe_dump(raw))
    lines = deviations(load_params(path)).splitlines()
    assert lines[0] == "- options changed from their defaults (README, Deviations):"
    assert sorted(lines[1:]) == sorted([
        "  - `model.norm: layer` for " + ", ".join(
            ["A-GNN", "GAIN", "TransformerConv", "EdgeConv", "No Graph (MLP)", "no concatenation", "no U-Net"]
        ),
        "  - `model.edge_geometry: true` for A-GNN, no U-Net",
        "  - `train.augment: true` for every model",
    ])


def test_band_means_count_and_average_each_band_leaving_out_inf():
    from multinav.reporting.imitation_fit import OBSTACLE_BANDS, band_means

    gap = np.array([[0.5, np.inf], [1.5, np.inf], [3.0, 9.0], [20.0, np.inf]])
    err = np.arange(16, dtype=float).reshape(4, 2, 2)  # (S, N, pedal/steer)
    bands = band_means({"": err}, gap, OBSTACLE_BANDS)
    assert [b["vehicles"] for b in bands] == [2, 1, 0, 2]
    assert (bands[0]["pedal"], bands[0]["steer"]) == ((0 + 4) / 2, (1 + 5) / 2)
    assert bands[2]["steer"] is None
    assert bands[3]["steer"] == (11 + 13) / 2  # 9 m and 20 m


def test_the_figure_selectors_pick_the_scenarios_the_report_draws(tmp_path):
    # report.figure_combination / figure_index choose the trajectory figure's and the GIF's episode,
    # attention_combination / attention_index the attention figure's
    import json

    from multinav.data.scenario_sets import draw_split
    from multinav.evaluation.controllers import evaluate_controller
    from multinav.evaluation.episodes import write_episodes
    from multinav.params import Combination, EvaluateParams, LayoutParams, parse_params
    from multinav.reporting.document import build_report

    rows = list(draw_split("test", [Combination(vehicles=v, obstacles=1, scenarios=3) for v in (2, 3)], 0,
                           LayoutParams()))  # fmt: skip
    eval_dir, metrics, empty = tmp_path / "eval", tmp_path / "metrics", tmp_path / "empty"
    metrics.mkdir(), empty.mkdir()
    cfg = EvaluateParams(max_steps=20, batch_size=3, n_jobs=1, step_efficiency=False)
    summaries = {}
    for result in evaluate_controller("original", None, cfg, parse_params(default_params_raw(tmp_path)).world, rows):
        write_episodes(result.episodes, eval_dir / "original" / f"{result.key}.parquet")
        summaries[result.key] = result.summary
    (metrics / "original.json").write_text(json.dumps(summaries))
    drawn = {}
    for figure, attention in ((("v2_o1", 0), ("v3_o1", 2)), (("v3_o1", 1), ("v2_o1", 1))):
        raw = default_params_raw(tmp_path)
        raw["report"].update(figure_combination=figure[0], figure_index=figure[1],
                             attention_combination=attention[0], attention_index=attention[1])  # fmt: skip
        params = parse_params(raw)
        text = build_report(params, metrics, eval_dir, empty, empty, tmp_path / "out", variants_dir=empty).read_text()
        trajectories = next(line for line in text.splitlines() if line.startswith("Every model on test scenario"))
        heatmaps = next(line for line in text.splitlines() if line.startswith("Attention logits"))
        drawn[figure, attention] = trajectories, heatmaps
        assert f"`test-{figure[0]}-{figure[1]:06d}`" in trajectories
        assert f"`test-{attention[0]}-{attention[1]:06d}`" in heatmaps
    assert len({t for t, _ in drawn.values()}) == len({h for _, h in drawn.values()}) == 2
