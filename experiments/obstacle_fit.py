"""Imitation error near obstacles: each checkpoint's squared steering / pedal error against the
expert on the validation split's single-vehicle scenes with obstacles, by the distance from the
vehicle's centre to the nearest obstacle's edge.

A lone vehicle meets no other vehicle, so the bands near an obstacle are where the expert's
avoidance shows in the labels; a model that has learnt it fits them as well as the far ones.

    python experiments/obstacle_fit.py --params params.yaml --labels data/labels \\
        --checkpoints agnn=data/models/agnn/best.pt mlp=data/models/mlp/best.pt released=original \\
        --out runs/obstacle_fit.md
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from multinav.config import load_params

BANDS = ((0.0, 2.0), (2.0, 4.0), (4.0, 8.0), (8.0, np.inf))
"""Distance from the vehicle's centre to the nearest obstacle's edge, in m (the expert's obstacle
margin is 3 m)."""


def obstacle_breakdown(errors: dict[str, np.ndarray], gap: np.ndarray) -> dict[str, list[dict]]:
    """Per checkpoint, the mean of its (S, 2) squared errors in every band of :data:`BANDS` of
    ``gap`` (S,), in the layout of :func:`multinav.reporting.imitation_fit.proximity_table`."""
    out = {}
    for name, err in errors.items():
        out[name] = []
        for lo, hi in BANDS:
            sel = (gap >= lo) & (gap < hi)
            entry = {"band": [lo, hi], "vehicles": int(sel.sum())}
            for column, key in enumerate(("pedal", "steer")):
                entry[key] = float(err[sel, column].mean()) if sel.any() else None
            out[name].append(entry)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    parser.add_argument("--labels", type=Path, default=Path("data/labels"))
    parser.add_argument("--checkpoints", nargs="+", required=True, metavar="NAME=PATH",
                        help="a best.pt, or `original` for the released weights")  # fmt: skip
    parser.add_argument("--out", type=Path, required=True, help="the markdown table to write")
    args = parser.parse_args()

    pairs = [c.split("=", 1) for c in args.checkpoints]
    bad = [c for c, p in zip(args.checkpoints, pairs) if len(p) != 2 or not p[0]]
    if bad:
        parser.error(f"--checkpoints takes NAME=PATH, got {', '.join(bad)}")
    missing = [path for _, path in pairs if path != "original" and not Path(path).is_file()]
    if missing:
        parser.error(f"no such checkpoint: {', '.join(missing)}")
    if not args.params.is_file():
        parser.error(f"{args.params}: no such parameter file")
    params = load_params(args.params)
    if not args.labels.is_dir():
        parser.error(f"{args.labels}: no label folder (run `dvc repro label` first)")

    from multinav.models.checkpoint import load_checkpoint, load_original
    from multinav.reporting.imitation_fit import control_errors, proximity_table
    from multinav.training.dataset import nearest_obstacle_gap
    from multinav.training.labels import load_imitation_set

    data = load_imitation_set(args.labels, seed=params.train.seed)[0]
    val = data.split(params.train.val_fraction, params.train.seed, by=params.train.split)[1]
    lone = val.subset(np.flatnonzero((val.vehicle_mask.sum(1) == 1) & val.obstacle_mask.any(1)))
    gap = nearest_obstacle_gap(lone)[:, 0]
    errors = {}
    for name, path in pairs:
        if path == "original":
            model = load_original(bounds=(params.world.pedal_max, params.world.steer_max))
        else:
            model = load_checkpoint(path)[0]
        errors[name] = control_errors(model, lone, params.train.batch_size)[:, 0]
    table = proximity_table(obstacle_breakdown(errors, gap), nearest="nearest obstacle edge")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        "# Imitation error near obstacles (experiments/obstacle_fit.py)\n\n"
        f"Squared steering / pedal error against the expert on the {len(lone):,} validation samples of "
        f"single-vehicle scenes with obstacles (`{args.labels}`), by the distance from the vehicle's "
        "centre to the nearest obstacle's edge. Checkpoints: "
        + ", ".join(f"{name} = `{path}`" for name, path in pairs) + ".\n\n" + table + "\n"
    )
    print(table)


if __name__ == "__main__":
    main()
