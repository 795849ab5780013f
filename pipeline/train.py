"""Stage `train@{arch}`: imitation training of one architecture on the expert labels.

Writes data/models/{arch}/best.pt, last.pt, loss_curve.png and history.json, and logs one MLflow
run. An interrupted run resumes from last.pt (the output is declared `persist: true`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from multinav.config import TRAINABLE_ARCHITECTURES, load_stage_params
from multinav.training.labels import load_imitation_set, with_teacher
from multinav.training.run import run_training


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--arch", required=True, choices=TRAINABLE_ARCHITECTURES)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--labels", type=Path, default=Path("data/labels"))
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()

    params = load_stage_params(args.params, "train", arch=args.arch)
    data, data_hash = load_imitation_set(args.labels, seed=params.train.seed)
    data = with_teacher(data, params.train.teacher, (params.world.pedal_max, params.world.steer_max))
    run_training(args.arch, params, data, data_hash, args.out, labels_path=str(args.labels))


if __name__ == "__main__":
    main()
