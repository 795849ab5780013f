"""Stage `mine@{arch}`: collision mining rounds (a deviation, off by default: `mine.enabled`).

Writes data/mined/{arch}/: per round r{k}/samples.parquet (the label stage's schema) and
r{k}/stats.json, the models the rounds mined with (r{k}/model/), settings.json and summary.json,
which `train@{arch}` reads (multinav.mining). Finished steps survive a rerun (`persist`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from multinav.params import TRAINABLE_ARCHITECTURES, load_stage_params
from multinav.training.mined import write_unmined


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--arch", required=True, choices=TRAINABLE_ARCHITECTURES)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--labels", type=Path, default=Path("data/labels"))
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()

    params = load_stage_params(args.params, "mine", arch=args.arch)
    if not (params.mine.enabled and args.arch in params.mine.architectures):
        write_unmined(args.out)  # before torch is imported: a stage that is off costs its start-up alone
        print(f"mine {args.arch}: off (mine.enabled, mine.architectures)")
        return
    from multinav.mining import mine_rounds
    from multinav.training.imitation_set import teacher_set

    bounds = (params.world.pedal_max, params.world.steer_max)
    data, data_hash = teacher_set(args.labels, params.train.seed, params.train.teacher, bounds)
    summary = mine_rounds(args.arch, params, data, data_hash, args.out)
    for entry in summary["rounds"]:
        print(f"mine {args.arch} round {entry['round']}: {entry['samples']} samples, contact share "
              f"{entry['contact_share']:.3f}")  # fmt: skip


if __name__ == "__main__":
    main()
