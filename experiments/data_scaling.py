"""Learning curve: closed-loop success of each architecture against the amount of expert data.

Each architecture is trained on a share of the training split's trajectories (``train.data_fraction``,
drawn per combination so the mix stays the same; the validation split is the same for every share)
with the *same number of optimiser steps* at every share: a share f runs ``max_epochs / f`` epochs,
and the plateau and early-stop patiences are scaled alike. Every checkpoint is then evaluated on the
first K test scenarios of each combination, without the step-efficiency rerun.

It answers whether the A-GNN gains more from data than the baselines do, the question behind the
gap between a reduced-scale run and the paper. Outputs, under ``--out``:

- ``f{share}/{arch}/``: the training run (best.pt, last.pt, history.json; resumable),
- ``f{share}/{arch}.json``: the evaluate metrics per combination (a finished pair is not redone),
- ``results.json`` and ``README.md``: the summary table, and with two or more shares
  ``learning_curve.png`` (success against training samples, one line per architecture).

MLflow: the trainings go to the experiment ``multinav-data-scaling`` of the usual store.

    python experiments/data_scaling.py --params params.yaml --labels data/labels \\
        --scenarios data/scenarios/test.parquet --models data/models --out runs/data_scaling
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import torch
import yaml
from tqdm import tqdm

from multinav.config import TRAINABLE_ARCHITECTURES, Params, combination_counts, parse_params
from multinav.data.scenarios import read_scenarios
from multinav.evaluation.controllers import load_controller
from multinav.evaluation.runner import evaluate_policy, select_scenarios
from multinav.reporting.claims import best_in_rows
from multinav.reporting.paper import DISPLAY
from multinav.world.dynamics import BicycleModel
from multinav.world.geometry import Footprint

EXPERIMENT = "multinav-data-scaling"


def scaled_params(raw: dict, share: float) -> Params:
    """``raw`` params training on ``share`` of the trajectories for the same number of steps."""
    train = dict(raw.get("train", {}))
    base = parse_params(raw).train
    train.update(
        data_fraction=share,
        max_epochs=math.ceil(base.max_epochs / share),
        lr_patience=round(base.lr_patience / share),
        early_stop=round(base.early_stop / share),
    )
    return parse_params({**raw, "train": train}, source=f"params at data share {share}")


def evaluate_once(arch, checkpoint, params, scenarios, evaluate_cfg, metrics_file: Path, desc: str) -> dict:
    """The evaluate metrics per combination of ``checkpoint`` on the selected test scenarios,
    cached in ``metrics_file`` (a finished evaluation is read back, not redone)."""
    if not metrics_file.is_file():
        groups = select_scenarios(scenarios, evaluate_cfg.combinations, evaluate_cfg.scenarios_per_combination)
        torch.manual_seed(evaluate_cfg.seed)
        world = params.world
        policy, _ = load_controller(arch, checkpoint, world)
        with tqdm(total=sum(len(g) for g in groups.values()), desc=desc, unit="ep") as bar:
            model, footprint = BicycleModel.from_params(world), Footprint.from_params(world)
            rows = evaluate_policy(policy, scenarios, evaluate_cfg, model, footprint, progress=bar.update)
            summaries = {r.key: r.summary for r in rows}
        metrics_file.parent.mkdir(parents=True, exist_ok=True)
        metrics_file.write_text(json.dumps(summaries, indent=2) + "\n")
    return json.loads(metrics_file.read_text())


def summarise(metrics: dict[str, dict], arch: str) -> dict[str, float]:
    """Mean success over all rows, rows with 3+ vehicles and rows with 4-6; mean collision rate."""
    rows = metrics[arch]
    success = {k: v["success_to_goal"] for k, v in rows.items()}
    vehicles = {k: combination_counts(k)[0] for k in rows}
    rates = [v["collision_rate"] for v in rows.values() if v["collision_rate"] is not None]

    def mean(keys):
        keys = list(keys)
        return float(np.mean([success[k] for k in keys])) if keys else float("nan")

    return {
        "success_all": mean(success),
        "success_3plus": mean(k for k in success if vehicles[k] >= 3),
        "success_4to6": mean(k for k in success if vehicles[k] >= 4),
        "collision_rate": float(np.mean(rates)) if rates else float("nan"),
    }


def summary_cells(s: dict[str, float]) -> str:
    """The four columns of :func:`summarise` as markdown cells."""
    return f"{s['success_all']:.3f} | {s['success_3plus']:.3f} | {s['success_4to6']:.3f} | {s['collision_rate']:.2e}"


def summary_table(results: dict[str, dict[str, dict]], archs: list[str]) -> str:
    """Markdown: one line per (share, architecture)."""
    lines = [
        "| data share | samples | model | success, all rows | rows with 3+ vehicles | 4–6 vehicles "
        "| collisions / m | A-GNN best in 3+ rows |",
        "|---:|---:|---|---:|---:|---:|---:|---|",
    ]
    for share, entry in results.items():
        for arch in archs:
            s = entry["summary"][arch]
            best = entry.get("agnn_best_3plus", "–") if arch == "agnn" else ""
            lines.append(
                f"| {share} | {entry['samples'][arch]:,} | {DISPLAY.get(arch, arch)} | {summary_cells(s)} | {best} |"
            )
    return "\n".join(lines)


def plot_learning_curve(results: dict[str, dict], archs: list[str], path: Path) -> Path:
    """Success over all rows and over the rows with 3+ vehicles against the training samples."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9.6, 3.8), dpi=120, sharey=True)
    for ax, (metric, title) in zip(axes, (("success_all", "all rows"), ("success_3plus", "rows with 3+ vehicles"))):
        for arch in archs:
            samples = [entry["samples"][arch] for entry in results.values()]
            ax.plot(samples, [entry["summary"][arch][metric] for entry in results.values()], "o-",
                    label=DISPLAY.get(arch, arch))  # fmt: skip
        ax.set_xscale("log")
        ax.set_xlabel("training samples (same optimiser steps)")
        ax.set_title(title)
    axes[0].set_ylabel("mean success-to-goal")
    axes[1].legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    parser.add_argument("--labels", type=Path, default=Path("data/labels"))
    parser.add_argument("--scenarios", type=Path, default=Path("data/scenarios/test.parquet"))
    parser.add_argument("--models", type=Path, help="the pipeline's data/models: reused for share 1")
    parser.add_argument("--out", type=Path, default=Path("runs/data_scaling"))
    parser.add_argument("--archs", nargs="+", default=["agnn", "mlp", "transformer", "edgeconv"])
    parser.add_argument("--shares", nargs="+", type=float, default=[0.25, 0.5, 1.0])
    parser.add_argument("--per-combination", type=int, default=100, help="test scenarios per combination")
    args = parser.parse_args()

    # everything that can be wrong is checked before the first training starts
    unknown = [a for a in args.archs if a not in TRAINABLE_ARCHITECTURES]
    if unknown:
        parser.error(f"unknown architecture(s) {', '.join(unknown)}; choose from {', '.join(TRAINABLE_ARCHITECTURES)}")
    bad = [s for s in args.shares if not 0 < s <= 1]
    if bad:
        parser.error(f"data shares must be in (0, 1], got {', '.join(map(str, bad))}")
    if not args.params.is_file():
        parser.error(f"{args.params}: no such parameter file")
    raw = yaml.safe_load(args.params.read_text())
    runs = {share: scaled_params(raw, share) for share in sorted(set(args.shares))}
    if not args.labels.is_dir():
        parser.error(f"{args.labels}: no label folder (run `dvc repro label` first)")
    if args.models is not None:
        missing = [a for a in args.archs if not (args.models / a / "best.pt").is_file()]
        if missing and 1.0 in runs:
            parser.error(f"{args.models}: no best.pt for {', '.join(missing)}")
    scenarios = read_scenarios(args.scenarios)
    base = next(iter(runs.values()))
    evaluate_cfg = base.evaluate.model_copy(
        update={"scenarios_per_combination": args.per_combination, "step_efficiency": False}
    )
    select_scenarios(scenarios, evaluate_cfg.combinations, evaluate_cfg.scenarios_per_combination)  # fails early

    from multinav.training.labels import load_imitation_set
    from multinav.training.run import run_training

    data, data_hash = load_imitation_set(args.labels, seed=base.train.seed)
    results: dict[str, dict] = {}
    for share, params in runs.items():
        folder = args.out / f"f{share:g}"
        metrics = {}
        train_set = data.split(params.train.val_fraction, params.train.seed, by=params.train.split)[0]
        samples = dict.fromkeys(args.archs, len(train_set.keep_trajectories(share, params.train.seed)))
        for arch in args.archs:
            checkpoint = folder / arch
            if share == 1.0 and args.models is not None:
                checkpoint = args.models / arch
            elif not (checkpoint / "history.json").is_file():
                run_training(
                    arch, params, data, data_hash, checkpoint, labels_path=str(args.labels), experiment=EXPERIMENT
                )
            metrics[arch] = evaluate_once(
                arch, checkpoint, params, scenarios, evaluate_cfg, folder / f"{arch}.json",
                desc=f"evaluate {arch} at share {share:g}",
            )  # fmt: skip
            print(f"share {share:g} {arch}: {summarise(metrics, arch)}", flush=True)
        entry = {"samples": samples, "summary": {a: summarise(metrics, a) for a in args.archs}}
        if "agnn" in args.archs and len(args.archs) > 1:
            rivals = [a for a in args.archs if a != "agnn"]
            checked, failures = best_in_rows(
                metrics, "agnn", rivals, "success_to_goal", higher_is_better=True, min_vehicles=3
            )
            entry["agnn_best_3plus"] = f"{len(checked) - len(failures)} of {len(checked)}"
        results[f"{share:g}"] = entry

    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    table = summary_table(results, args.archs)
    figure = ""
    if len(results) > 1:
        plot = plot_learning_curve(results, args.archs, args.out / "learning_curve.png")
        figure = f"![learning curve]({plot.name})\n\n"
    (args.out / "README.md").write_text(
        "# Learning curve (experiments/data_scaling.py)\n\n"
        f"Labels: `{args.labels}`; {args.per_combination} test scenarios per combination; the same "
        "number of optimiser steps at every data share.\n\n" + figure + table + "\n"
    )
    print(table)


if __name__ == "__main__":
    main()
