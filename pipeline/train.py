"""Stage `train@{arch}`: imitation training of one architecture on the expert labels.

Writes data/models/{arch}/best.pt, last.pt, loss_curve.png and history.json, and logs one MLflow
run. With ``mine.enabled`` (a deviation) the mined samples of ``mine@{arch}`` join the training
side. An interrupted run resumes from last.pt (the output is declared `persist: true`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from multinav.data.labels import LabelError
from multinav.models.checkpoint import CheckpointError
from multinav.params import TRAINABLE_ARCHITECTURES, load_stage_params
from multinav.training.run import run_training, training_inputs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--arch", required=True, choices=TRAINABLE_ARCHITECTURES)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--labels", type=Path, default=Path("data/labels"))
    parser.add_argument("--mined", type=Path, default=None, help="mine@{source}'s folder (used when mine.enabled)")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()

    params = load_stage_params(args.params, "train", arch=args.arch)
    try:
        data, data_hash, extra = training_inputs(params, args.arch, args.labels, args.mined)
        run_training(args.arch, params, data, data_hash, args.out, labels_path=str(args.labels), extra=extra)
    except (CheckpointError, LabelError) as err:  # one line that names the file and the remedy
        parser.exit(1, f"train@{args.arch}: {err}\n")


if __name__ == "__main__":
    main()
