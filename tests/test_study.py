"""The training-gap study: points from committed variants, the comparisons they allow, the figure."""

import json
import math
import subprocess
import sys
from pathlib import Path

import yaml

from multinav.reporting.gap_findings import comparisons, partial_findings
from multinav.reporting.gap_points import references, study_points
from multinav.reporting.training_gap import write_study

REPO_PARAMS = {"expert": {"solver": "policy", "policy": "original"}, "label": {"keep_every": 1},
               "train": {"teacher": "expert", "init": None}, "architectures": {"agnn": {}},
               "mine": {"enabled": False}, "evaluate": {"scenarios_per_combination": 200},
               "sample": {"test": {"v1_o0": 500}, "train": {"v1_o0": 1500, "v2_o1": 596}}}  # fmt: skip


def variant(root, name, success, samples, scenes, keep=1, arch_options=None, epochs=20):
    folder = root / name
    params = json.loads(json.dumps(REPO_PARAMS))
    params["label"]["keep_every"] = keep
    if arch_options:
        params["architectures"]["agnn"] = arch_options
    (folder / "summary").mkdir(parents=True)
    (folder / "params.yaml").write_text(yaml.safe_dump(params))
    (folder / "summary" / "agnn.json").write_text(json.dumps(
        {"success": success, "success_3plus": success - 0.1, "collisions_per_m": 0.01}))  # fmt: skip
    (folder / "training.json").write_text(json.dumps({
        "labels": {"samples": samples, "trajectories": scenes},
        "architectures": {"agnn": {"epochs": epochs, "sample_passes": epochs * samples * 4 // 5, "seconds": 600.0}}}))


def summaries(root):
    for name, success in {"original": 0.91, "agnn": 0.42, "gain": 0.40, "mlp": 0.42}.items():
        (root / f"{name}.json").write_text(json.dumps({"success": success, "success_3plus": success - 0.1,
                                                       "collisions_per_m": 0.02}))  # fmt: skip


def test_points_are_the_published_agnn_variants(tmp_path):
    variant(tmp_path, "few_scenes", 0.40, 250_000, 2_000)
    variant(tmp_path, "many_scenes", 0.60, 252_000, 20_000, keep=10)
    variant(tmp_path, "geometry", 0.94, 250_000, 2_000, arch_options={"edge_geometry": True})  # a deviation
    (tmp_path / "no_summary" / "summary").mkdir(parents=True)
    variant(tmp_path, "distilled", 0.36, 0, 0)
    (tmp_path / "distilled" / "training.json").unlink()  # a variant without its training record
    raw = yaml.safe_load((tmp_path / "distilled" / "params.yaml").read_text())
    raw["expert"]["solver"], raw["train"]["teacher"] = "slsqp_fd", "original"
    (tmp_path / "distilled" / "params.yaml").write_text(yaml.safe_dump(raw))
    points = study_points(tmp_path)
    assert [p.name for p in points] == ["distilled", "few_scenes", "many_scenes"]
    assert points[2].keep_every == 10 and points[2].per_row == 200 and points[2].labels.startswith("teacher")
    assert (points[0].scenes, points[0].samples, points[0].epochs) == (1500 + 596, None, None)  # its params' grid

    (tmp_path / "s").mkdir()
    summaries(tmp_path / "s")
    lines = comparisons(points, references(tmp_path / "s"))
    assert any("10x the distinct scenes" in line and "0.600 against 0.400" in line and "+0.200" in line
               for line in lines)  # fmt: skip
    assert any("`many_scenes`, reaches 0.600, above every baseline" in line for line in lines)
    # the same targets (the released controls) from 10x the scenes, but driven by another: said so
    (pair,) = [line for line in lines if "`many_scenes`" in line and "`distilled`" in line]
    assert "0.600 (3+ rows 0.500) against 0.360 (0.260)" in pair and "+0.240" in pair
    assert "does not tell scenes from state distribution apart" in pair


def test_the_same_scenes_driven_by_teacher_or_expert_tell_the_state_distribution_apart(tmp_path):
    variant(tmp_path, "teacher", 0.30, 250_000, 2_096)
    variant(tmp_path, "distilled", 0.36, 0, 0)
    (tmp_path / "distilled" / "training.json").unlink()  # its scenes: its params' grid, 1500 + 596
    raw = yaml.safe_load((tmp_path / "distilled" / "params.yaml").read_text())
    raw["expert"]["solver"], raw["train"]["teacher"] = "slsqp_fd", "original"
    (tmp_path / "distilled" / "params.yaml").write_text(yaml.safe_dump(raw))
    variant(tmp_path, "teacher_fewer", 0.20, 250_000, 1_000)  # other scenes: no pair with distilled
    (tmp_path / "s").mkdir()
    summaries(tmp_path / "s")
    lines = comparisons(study_points(tmp_path), references(tmp_path / "s"))
    (pair,) = [line for line in lines if "state distribution alone" in line]
    assert "`teacher`" in pair and "`distilled`" in pair and "`teacher_fewer`" not in pair
    assert "On the same 2,096 scenes" in pair and "0.300 (3+ rows 0.200) against 0.360 (0.260)" in pair
    assert "-0.060" in pair


def test_teacher_labels_trained_like_the_committed_run_tell_labels_from_training(tmp_path):
    from multinav.reporting.gap_points import CommittedRun, schedule_of

    variant(tmp_path, "teacher", 0.43, 250_000, 2_096)
    variant(tmp_path, "teacher_other_schedule", 0.43, 250_000, 2_096)
    raw = yaml.safe_load((tmp_path / "teacher_other_schedule" / "params.yaml").read_text())
    raw["train"]["max_epochs"] = 50
    (tmp_path / "teacher_other_schedule" / "params.yaml").write_text(yaml.safe_dump(raw))
    variant(tmp_path, "other_teacher", 0.43, 250_000, 2_096)  # rollouts of another controller: not the released one
    raw = yaml.safe_load((tmp_path / "other_teacher" / "params.yaml").read_text())
    raw["expert"]["policy"] = "reports/models/mlp.pt"
    (tmp_path / "other_teacher" / "params.yaml").write_text(yaml.safe_dump(raw))
    (tmp_path / "s").mkdir()
    summaries(tmp_path / "s")  # the committed A-GNN: 0.42
    committed = CommittedRun(scenes=2_096, keep_every=1, schedule=schedule_of(REPO_PARAMS["train"]))
    lines = comparisons(study_points(tmp_path), references(tmp_path / "s"), committed)
    (line,) = [ln for ln in lines if "committed A-GNN on the expert's labels" in ln]
    assert "`teacher`" in line and "0.430 (3+ rows 0.330) against 0.420 (0.320)" in line
    assert "within seed noise" in line and "not in the labels but in the training" in line
    assert not any("committed A-GNN on the expert's labels" in ln
                   for ln in comparisons(study_points(tmp_path), references(tmp_path / "s")))  # no committed run given


def test_a_difference_within_seed_noise_separates_nothing(tmp_path):
    variant(tmp_path, "few_scenes", 0.420, 250_000, 2_000)
    variant(tmp_path, "many_scenes", 0.425, 250_000, 20_000, keep=10)
    (tmp_path / "s").mkdir()
    summaries(tmp_path / "s")
    lines = comparisons(study_points(tmp_path), references(tmp_path / "s"))
    assert any("within seed noise" in line for line in lines)
    assert any("on the baselines' level" in line for line in lines)


def test_the_stage_writes_the_table_and_the_figure(tmp_path):
    variant(tmp_path / "v", "few_scenes", 0.40, 250_000, 2_000)
    (tmp_path / "s").mkdir()
    summaries(tmp_path / "s")
    text = write_study(tmp_path / "v", tmp_path / "s", tmp_path / "r" / "study" / "README.md",
                       tmp_path / "r" / "figures" / "gap.png")  # fmt: skip
    assert "](../figures/gap.png)" in text and (tmp_path / "r" / "figures" / "gap.png").stat().st_size > 10_000
    assert "| `few_scenes` | teacher (released checkpoint) rollouts | 250,000 | 2,000 | all | scratch |" in text
    assert "| released checkpoint (committed run) |" in text
    script = Path(__file__).resolve().parents[1] / "pipeline" / "study.py"
    bad = subprocess.run([sys.executable, str(script), "--variants", str(tmp_path / "nowhere")],
                         capture_output=True, text=True)  # fmt: skip
    assert bad.returncode == 2 and "nowhere: no such folder" in bad.stderr


def test_a_training_that_kept_snapshots_adds_its_budget_curve(tmp_path):
    from multinav.reporting.gap_points import RELEASED_SAMPLE_PASSES

    variant(tmp_path / "v", "long", 0.50, 250_000, 2_096, epochs=30)
    curve = {f"epoch_{e:03d}": {"epoch": e, "sample_passes": e * 200_000, "val_loss": 0.3 - e / 1000,
                                "success": s, "success_3plus": s - 0.1, "train_loss": 0.2}
             for e, s in [(20, 0.42), (10, 0.40), (30, 0.55)]}  # fmt: skip
    (tmp_path / "v" / "long" / "metrics" / "curve").mkdir(parents=True)
    (tmp_path / "v" / "long" / "metrics" / "curve" / "agnn.json").write_text(json.dumps(curve))
    variant(tmp_path / "v", "short", 0.42, 250_000, 2_096)  # no snapshots: no curve
    (tmp_path / "s").mkdir()
    summaries(tmp_path / "s")
    points = {p.name: p for p in study_points(tmp_path / "v")}
    assert [s.epoch for s in points["long"].curve] == [10, 20, 30] and points["short"].curve == ()
    lines = comparisons(list(points.values()), references(tmp_path / "s"))
    (line,) = [ln for ln in lines if "Along `long`'s training" in ln]
    share = 30 * 200_000 / RELEASED_SAMPLE_PASSES
    assert "3 snapshots, epochs 10-30" in line and f"{share:.1%} of the released checkpoint's budget" in line
    assert "from 0.400 to 0.550, with its peak 0.550 at epoch 30: a rise of +0.150" in line
    text = write_study(tmp_path / "v", tmp_path / "s", tmp_path / "r" / "README.md", tmp_path / "r" / "gap.png")
    assert "## Success along a training" in text and "| `long` | 20 | 4.00 M | " in text
    assert "`short` | 10" not in text


def test_the_same_data_under_another_schedule_is_a_pair_naming_the_keys_that_differ(tmp_path):
    variant(tmp_path, "short", 0.42, 250_000, 2_096, epochs=20)
    variant(tmp_path, "long", 0.43, 250_000, 2_096, epochs=60)
    raw = yaml.safe_load((tmp_path / "long" / "params.yaml").read_text())
    raw["train"].update(split="step", lr_patience=10)
    (tmp_path / "long" / "params.yaml").write_text(yaml.safe_dump(raw))
    raw = yaml.safe_load((tmp_path / "short" / "params.yaml").read_text())
    raw["train"].update(split="trajectory", lr_patience=3)
    (tmp_path / "short" / "params.yaml").write_text(yaml.safe_dump(raw))
    variant(tmp_path, "other_scenes", 0.30, 250_000, 1_000, epochs=60)  # other scenes: no pair
    (tmp_path / "s").mkdir()
    summaries(tmp_path / "s")
    lines = [ln for ln in comparisons(study_points(tmp_path), references(tmp_path / "s")) if "the schedule of" in ln]
    assert len(lines) == 1 and "`long`" in lines[0] and "`short`" in lines[0]
    assert "`lr_patience` 3 → 10, `split` trajectory → step; 60 epochs" in lines[0]
    assert "0.430 (3+ rows 0.330) against 0.420 (0.320)" in lines[0] and "within seed noise" in lines[0]

    (tmp_path / "long" / "training.json").unlink()  # no training record: its params' scenes pair it,
    (tmp_path / "long" / "metrics" / "curve").mkdir(parents=True)  # its snapshots bound its budget
    snapshot = {"epoch": 40, "sample_passes": 8_000_000, "success": 0.43, "success_3plus": 0.33, "val_loss": 0.2}
    (tmp_path / "long" / "metrics" / "curve" / "agnn.json").write_text(json.dumps({"epoch_0040": snapshot}))
    lines = [ln for ln in comparisons(study_points(tmp_path), references(tmp_path / "s")) if "the schedule of" in ln]
    assert len(lines) == 1 and "the schedule of `long`" in lines[0] and "for `short` (20 epochs, 4.00 M)" in lines[0]
    assert "; – epochs, at least 8.00 M (its last snapshot) sample passes)" in lines[0]


def test_training_on_from_a_points_own_weights_is_read_against_that_point(tmp_path):
    def curve(name, losses):
        (tmp_path / name / "metrics" / "curve").mkdir(parents=True)
        (tmp_path / name / "metrics" / "curve" / "agnn.json").write_text(json.dumps({
            f"epoch_{e:04d}": {"epoch": e, "sample_passes": e * 200_000, "val_loss": loss, "success": 0.42,
                               "success_3plus": 0.32} for e, loss in losses.items()}))  # fmt: skip

    def retrain(name, **train):
        raw = yaml.safe_load((tmp_path / name / "params.yaml").read_text())
        raw["train"].update(train)
        (tmp_path / name / "params.yaml").write_text(yaml.safe_dump(raw))

    variant(tmp_path, "base", 0.426, 250_000, 2_096, epochs=20)
    record = json.loads((tmp_path / "base" / "training.json").read_text())
    record["architectures"]["agnn"].update(samples_train=200_000, best_epoch=16)  # its weights: 3.2 M passes
    (tmp_path / "base" / "training.json").write_text(json.dumps(record))
    curve("base", {8: 0.25, 16: 0.1944, 20: 0.23})
    retrain("base", lr=0.01, max_epochs=20)
    variant(tmp_path, "lower", 0.415, 250_000, 2_096, epochs=4)
    curve("lower", {2: 0.1644, 4: 0.1594})
    retrain("lower", lr=0.002, max_epochs=4, init="reports/variants/base/models/agnn.pt")
    variant(tmp_path, "elsewhere", 0.30, 250_000, 2_096, epochs=4)  # from other weights: no pair
    retrain("elsewhere", lr=0.002, max_epochs=4, init="original")
    variant(tmp_path, "copied", 0.40, 250_000, 2_096, epochs=4)  # it ran from a copy of base's weights, since gone
    retrain("copied", lr=0.002, max_epochs=4, init="/tmp/gone.pt")
    record = json.loads((tmp_path / "copied" / "training.json").read_text())
    record["init"] = {"as_run": "/tmp/gone.pt", "same_weights_as": "reports/variants/base/models/agnn.pt"}
    (tmp_path / "copied" / "training.json").write_text(json.dumps(record))
    (tmp_path / "s").mkdir()
    summaries(tmp_path / "s")
    lines = [ln for ln in comparisons(study_points(tmp_path), references(tmp_path / "s")) if "on from its own" in ln]
    assert len(lines) == 2 and "; `copied`, 800,000 more" in lines[0] and "mean success 0.400" in lines[0]
    assert lines[1:] == ["Training `base` on from its own weights (`lr` 0.01 → 0.002, `max_epochs` 20 → 4; `lower`, "
                     "800,000 more sample passes, 4.00 M in all) lowers the best snapshot validation loss from "
                     "0.1944 to 0.1594 and gives mean success 0.415 (3+ rows 0.315) against 0.426 (0.326): "
                     "within seed noise: the lower loss does not drive better."]  # fmt: skip
    (along,) = [ln for ln in comparisons(study_points(tmp_path), references(tmp_path / "s")) if "`lower`'s" in ln]
    assert "400,000 to 800,000 sample passes counted from its starting weights, reports/variants/base/" in along


def test_more_scenes_under_the_same_schedule_is_a_volume_pair(tmp_path):
    variant(tmp_path, "one", 0.42, 250_000, 2_000, epochs=20)
    variant(tmp_path, "three", 0.55, 750_000, 6_000, epochs=20)
    variant(tmp_path, "ten_fewer_epochs", 0.60, 2_500_000, 20_000, epochs=2)
    raw = yaml.safe_load((tmp_path / "ten_fewer_epochs" / "params.yaml").read_text())
    raw["train"]["max_epochs"] = 2  # the same schedule, stopped earlier: the budget it reached is stated
    (tmp_path / "ten_fewer_epochs" / "params.yaml").write_text(yaml.safe_dump(raw))
    variant(tmp_path, "three_kept", 0.50, 75_000, 6_000, keep=10)  # other kept states: no pair
    variant(tmp_path, "three_other", 0.50, 750_000, 6_000)
    raw = yaml.safe_load((tmp_path / "three_other" / "params.yaml").read_text())
    raw["train"]["lr_patience"] = 10  # another schedule: no volume pair
    (tmp_path / "three_other" / "params.yaml").write_text(yaml.safe_dump(raw))
    (tmp_path / "s").mkdir()
    summaries(tmp_path / "s")
    lines = [ln for ln in comparisons(study_points(tmp_path), references(tmp_path / "s")) if "the scenes from" in ln]
    assert len(lines) == 3, lines
    one_three = next(ln for ln in lines if "`three`" in ln and "`one`" in ln)
    assert one_three.startswith("Under the same schedule, 3x the scenes")
    assert "0.550 (3+ rows 0.450) against 0.420 (0.320)" in one_three and "a change of +0.130" in one_three
    ten = [ln for ln in lines if "`ten_fewer_epochs`" in ln]
    assert len(ten) == 2 and all("`max_epochs` (None → 2)" in ln for ln in ten)
    assert any("10x the scenes" in ln and "4.00 M sample passes in 2 epochs" in ln for ln in ten)
    assert not any("three_kept" in ln or "three_other" in ln for ln in lines)


def test_a_point_on_part_of_the_rows_is_read_against_the_same_rows_only(tmp_path):
    variant(tmp_path / "v", "full", 0.42, 250_000, 2_096)
    variant(tmp_path / "v", "alone", 0.80, 300_000, 2_500, epochs=100)
    raw = yaml.safe_load((tmp_path / "v" / "alone" / "params.yaml").read_text())
    raw["sample"]["test"] = {"v1_o0": 500, "v1_o1": 500, "v3_o0": 500}
    raw["sample"]["train"] = {"v1_o0": 1000, "v1_o1": 1500}
    raw["evaluate"]["combinations"] = ["v1_o1", "v1_o0"]
    (tmp_path / "v" / "alone" / "params.yaml").write_text(yaml.safe_dump(raw))
    curve = {f"epoch_{e:03d}": {"epoch": e, "sample_passes": e * 240_000, "success": s, "success_3plus": None}
             for e, s in [(10, 0.70), (50, 0.78), (100, 0.80)]}  # fmt: skip
    (tmp_path / "v" / "alone" / "metrics" / "curve").mkdir(parents=True)
    (tmp_path / "v" / "alone" / "metrics" / "curve" / "agnn.json").write_text(json.dumps(curve))
    (tmp_path / "v" / "full" / "metrics").mkdir()
    (tmp_path / "v" / "full" / "metrics" / "agnn.json").write_text(json.dumps(
        {k: {"success_to_goal": s} for k, s in [("v1_o0", 0.99), ("v1_o1", 0.65), ("v3_o0", 0.4)]}))
    (tmp_path / "s").mkdir()
    summaries(tmp_path / "s")
    (tmp_path / "m").mkdir()
    for name, rows in {"original": (1.0, 0.96, 0.99), "agnn": (0.97, 0.71, 0.47)}.items():
        per_row = {k: {"success_to_goal": s} for k, s in zip(["v1_o0", "v1_o1", "v3_o0"], rows)}
        (tmp_path / "m" / f"{name}.json").write_text(json.dumps(per_row))

    points = {p.name: p for p in study_points(tmp_path / "v")}
    assert points["alone"].partial and points["alone"].rows == ("v1_o0", "v1_o1") and not points["full"].partial
    lines = comparisons(list(points.values()), references(tmp_path / "s"))
    assert not any("alone" in ln for ln in lines)  # its means are over other rows: no pair, not the best point
    assert any("The best point, `full`" in ln for ln in lines)
    (line,) = partial_findings(list(points.values()), tmp_path / "m")
    assert "On the rows `v1_o0`, `v1_o1` alone, `alone`" in line and "trained on `v1_o0`, `v1_o1` only" in line
    assert "the released checkpoint 0.980; the committed A-GNN 0.840" in line  # the means over those two rows
    assert "The point trained on every combination, `full`, reaches 0.820 there." in line
    assert "from 0.700 to 0.800, its peak 0.800 at epoch 100: a rise of +0.100" in line
    assert "stays 0.180 below the released checkpoint on these rows, -0.040 from the committed A-GNN" in line
    x = [math.log2(e * 240_000) for e in (10, 50, 100)]  # the least-squares line, by its normal equations
    y, mx = [0.70, 0.78, 0.80], sum(x) / 3
    slope = sum((a - mx) * (b - sum(y) / 3) for a, b in zip(x, y)) / sum((a - mx) ** 2 for a in x)
    passes = 2 ** (mx + (0.98 - sum(y) / 3) / slope)
    hours = passes * 600.0 / 24_000_000 / 3600  # at the point's own 600 s for 24 M passes
    assert f"rises {slope:+.3f} per doubling of the sample passes" in line
    assert f"reaches 0.980 at about {passes / 1e6:.2f} M" in line
    assert f", {hours:.0f} h at this training's own rate: an extrapolation" in line
    text = write_study(tmp_path / "v", tmp_path / "s", tmp_path / "r" / "README.md", tmp_path / "r" / "gap.png",
                       metrics_dir=tmp_path / "m")  # fmt: skip
    assert "## On part of the test rows" in text and "| `alone` | teacher" in text
    assert "| 0.800 | 0.980 | 0.840 |" in text
    assert "| `alone` | 100 | 24.00 M |" in text  # its curve, with the other curves


def test_the_weights_footprint_counts_zeroed_units_subnormal_values_and_steps():
    import torch

    from multinav.models.checkpoint import original_path
    from multinav.reporting.gap_weights import footprint, footprint_finding, state_dict_of

    w = torch.ones(4, 3)
    w[1] = 0.0
    w[2] = 1e-7  # below 1e-6 throughout: zeroed
    w[3, 0] = 1e-40  # subnormal, in a live row
    state = {"lin.weight": w, "lin.bias": torch.tensor([0.0, 1e-39, 1.0, 1.0]),
             "bn.running_var": torch.tensor([1e-40]), "bn.num_batches_tracked": torch.tensor(17)}  # fmt: skip
    f = footprint(state)
    assert (f.batches, f.units, f.zeroed_units, f.parameters, f.subnormal) == (17, 4, 2, 16, 2)

    released = footprint(state_dict_of(original_path()))  # the counter section 5.3 reads, and the pruned units
    assert released.batches == 66_056 and released.parameters == 473_846
    assert 0.3 < released.zeroed_share < 0.5 and released.subnormal_share > 0.4
    line = footprint_finding(released, {"`short`": f})
    assert "66,056 training steps" in line
    assert "the most zeroed is `short`, with 50.0% of its units after 17 steps" in line
    assert "near the released training's share" in line


def test_the_study_reads_the_weights_of_the_released_checkpoint_and_the_points(tmp_path):
    from multinav.models.checkpoint import original_path

    variant(tmp_path / "v", "few_scenes", 0.40, 250_000, 2_000)
    (tmp_path / "s").mkdir()
    summaries(tmp_path / "s")
    text = write_study(tmp_path / "v", tmp_path / "s", tmp_path / "r" / "README.md", tmp_path / "r" / "gap.png",
                       released=original_path())  # fmt: skip
    assert "## What the weights record of their training" in text
    assert "| the released checkpoint | 66,056 |" in text and "`few_scenes`" not in text.split("## What the weights")[1]
    assert "## What the weights" not in write_study(tmp_path / "v", tmp_path / "s", tmp_path / "r" / "README.md",
                                                    tmp_path / "r" / "gap.png")  # fmt: skip


def test_the_budget_projection_is_the_least_squares_line_in_log_passes():
    from multinav.reporting.gap_findings import budget_projection
    from multinav.reporting.gap_points import Snapshot

    on_line = tuple(Snapshot(epoch=e, sample_passes=2**k, val_loss=None, success=0.05 * k - 0.5, success_3plus=None)
                    for e, k in [(1, 20), (2, 21), (3, 23)])  # fmt: skip
    slope, passes = budget_projection(on_line, target=0.9)
    assert abs(slope - 0.05) < 1e-12 and abs(passes / 2**28 - 1) < 1e-9  # 0.05 k - 0.5 = 0.9 at k = 28
    falling = tuple(Snapshot(e, 2**k, None, 0.9 - 0.01 * k, None) for e, k in [(1, 20), (2, 21), (3, 22)])
    assert budget_projection(falling, 0.95) is None and budget_projection(on_line[:2], 0.9) is None


def test_a_trend_that_would_need_beyond_ten_released_budgets_is_said_to_not_close_the_gap(tmp_path):
    from multinav.reporting.gap_findings import _projected
    from multinav.reporting.gap_points import Snapshot, study_points

    variant(tmp_path, "flat", 0.68, 360_000, 3_000, epochs=150)
    (point,) = study_points(tmp_path)
    curve = tuple(Snapshot(e, e * 288_000, None, 0.60 + 0.02 * math.log2(e / 10), None) for e in (10, 20, 40, 80))
    line = _projected(point.__class__(**{**point.__dict__, "curve": curve}), 0.95)
    doublings = (0.95 - 0.60) / 0.02 - 3  # past the last snapshot, at epoch 80 = 10 * 2**3
    assert "rises +0.020 per doubling" in line and f"lies {doublings:.1f} doublings past its last snapshot" in line
    assert "more of this training does not close the gap" in line


def test_more_scenes_on_the_same_rows_are_compared_at_equal_sample_passes(tmp_path):
    from dataclasses import replace

    from multinav.reporting.gap_findings import equal_budget_volume_findings
    from multinav.reporting.gap_points import Snapshot, study_points

    variant(tmp_path, "base", 0.68, 360_000, 3_000, epochs=150)
    (p,) = study_points(tmp_path)

    def curve(per_epoch, points):
        return tuple(Snapshot(e, e * per_epoch, None, s, None) for e, s in points)

    small = replace(p, name="three", rows=("v1_o0", "v1_o1"), scenes=3_000, samples=360_000,
                    schedule=(("lr", 0.01), ("max_epochs", 150)),
                    curve=curve(288_000, [(40, 0.66), (80, 0.68), (150, 0.68)]))  # 11.52, 23.04, 43.20 M
    big = replace(small, name="ten", scenes=10_000, samples=1_200_000, schedule=(("lr", 0.01), ("max_epochs", 36)),
                  curve=curve(1_150_000, [(9, 0.66), (18, 0.73), (36, 0.75)]))  # 10.35, 20.70, 41.40 M
    other_rows = replace(big, name="elsewhere", rows=("v1_o2",))
    other_lr = replace(big, name="faster", schedule=(("lr", 0.02), ("max_epochs", 36)))
    (line,) = equal_budget_volume_findings([small, big, other_rows, other_lr])
    assert "3.3x the scenes (`ten`: 10,000 scenes, 1.20 M samples) against `three` (3,000 scenes" in line
    assert ("0.660 against 0.660 at 10.35 M / 11.52 M; 0.730 against 0.680 at 20.70 M / 23.04 M; "
            "0.750 against 0.680 at 41.40 M / 43.20 M") in line
    assert "`ten`'s best is 0.750 against 0.680, the best of `three` over all of it: a change of +0.070" in line
    flat = replace(big, curve=curve(1_150_000, [(9, 0.65), (36, 0.69)]))
    assert "within seed noise" in equal_budget_volume_findings([small, flat])[0]
    (everywhere,) = equal_budget_volume_findings([replace(small, rows=()), replace(big, rows=()), other_rows])
    assert everywhere.startswith("On all rows, under the same labels and schedule, 3.3x the scenes")
    assert "0.730 against 0.680 at 20.70 M / 23.04 M" in everywhere


def test_the_claim_counts_the_three_plus_rows_where_a_point_beats_every_baseline(tmp_path):
    from multinav.reporting.training_gap import ahead_of_baselines, baseline_success

    rows = {"v1_o0": 0.1, "v3_o0": 0.5, "v3_o1": 0.5, "v4_o0": 0.5}
    for name in ("gain", "transformer", "edgeconv", "mlp"):
        own = {**rows, "v3_o1": 0.6 if name == "mlp" else 0.4, "v4_o0": 0.5 if name == "gain" else 0.3}
        (tmp_path / f"{name}.json").write_text(json.dumps({k: {"success_to_goal": v} for k, v in own.items()}))
    point = (("v1_o0", 0.0), ("v3_o0", 0.9), ("v3_o1", 0.55), ("v4_o0", 0.5))
    # v1_o0 is not a 3+ row; v3_o0 ahead; v3_o1 behind mlp; v4_o0 a tie with gain, which fails "beats"
    assert ahead_of_baselines(point, baseline_success(tmp_path)) == (1, 3)
    assert ahead_of_baselines((), baseline_success(tmp_path)) is None
    assert ahead_of_baselines(point, baseline_success(tmp_path / "none")) is None


def test_a_point_on_more_combinations_is_read_at_equal_passes_over_the_samples_of_the_shared_ones(tmp_path):
    from dataclasses import replace

    from multinav.reporting.gap_findings import partial_findings
    from multinav.reporting.gap_points import Snapshot

    variant(tmp_path, "base", 0.5, 300_000, 2_500)
    (p,) = study_points(tmp_path)
    v1 = ("v1_o0", "v1_o1")
    alone = replace(p, name="alone", rows=v1, trained_on=v1, trajectories=(1000, 1500),
                    curve=tuple(Snapshot(e, e * 1_000_000, None, s, None) for e, s in [(10, .6), (20, .7), (40, .9)]))
    # a quarter of its samples from v1_o0 and v1_o1: 4 M passes in all are 1 M over theirs
    mixed = replace(p, name="mixed", trained_on=(*v1, "v2_o0"), trajectories=(1000, 1500, 7500),
                    curve=tuple(Snapshot(e, e * 4_000_000, None, 0.4, None, (("v1_o0", a), ("v1_o1", b), ("v2_o0", 0)))
                                for e, a, b in [(10, 0.70, 0.50), (20, 0.80, 0.60), (80, 1.0, 0.80)]))  # fmt: skip
    (line,) = partial_findings([alone, mixed], tmp_path / "none")
    # 40 M and 80 M passes are 10 M and 20 M over v1's samples; 320 M is 80 M, no snapshot of `alone` within a quarter
    assert ("(`mixed` draws 25.0% of its samples from them), `mixed` reaches 0.600 against 0.600 at 10.00 M / 10.00 M; "
            "0.700 against 0.700 at 20.00 M / 20.00 M for `alone`: at the last pair, within seed noise") in line
    assert "lagged" not in line
    worse = replace(mixed, curve=mixed.curve[:2] + (replace(mixed.curve[1], epoch=40, sample_passes=160_000_000),))
    assert "0.700 against 0.900 at 40.00 M / 40.00 M for `alone`: at the last pair, a change of -0.200: at equal " \
           "passes over these samples, training on the others as well costs success here" \
           in partial_findings([alone, worse], tmp_path)[0]
    late = replace(mixed, curve=(replace(mixed.curve[0], row_success=(("v1_o0", 0.5), ("v1_o1", 0.5))),
                                 *mixed.curve[1:]))  # 0.500 against 0.600 at the first pair, then level
    assert "at the last pair, within seed noise: by then the other combinations cost nothing beyond the passes " \
           "they take from these; before it, `mixed` lagged by up to 0.100" \
           in partial_findings([alone, late], tmp_path)[0]
    other_scenes = replace(mixed, trajectories=(300, 450, 2250))  # the same share, from 30 % of the scenes
    assert "At equal sample passes" not in partial_findings([alone, other_scenes], tmp_path / "none")[0]
    unmixed = replace(mixed, curve=tuple(replace(s, row_success=()) for s in mixed.curve))
    assert "At equal sample passes" not in partial_findings([alone, unmixed], tmp_path / "none")[0]


def test_a_points_training_mix_reads_the_older_list_form_of_the_grid_too(tmp_path):
    variant(tmp_path, "listed", 0.4, 250_000, 2_000)
    raw = yaml.safe_load((tmp_path / "listed" / "params.yaml").read_text())
    raw["sample"]["train"] = [{"vehicles": 1, "obstacles": 0, "scenarios": 30}, {"vehicles": 2, "obstacles": 1,
                                                                                  "scenarios": 10}]  # fmt: skip
    (tmp_path / "listed" / "params.yaml").write_text(yaml.safe_dump(raw))
    (point,) = study_points(tmp_path)
    assert (point.trained_on, point.trajectories) == (("v1_o0", "v2_o1"), (30, 10))
    assert point.share_from(("v1_o0",)) == 0.75 and point.share_from(("v3_o0",)) is None
