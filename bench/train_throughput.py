"""Training throughput of every architecture: optimiser steps over real label samples, CPU or GPU.

Runs ``--steps`` Adam steps (the training's fused Adam, and beside it the per-tensor Adam the loop
used before, on the same batches) of ``--batch`` samples (the loss of multinav.training.loop: vehicle
MSE + 0.1 x obstacle outputs), drawn from the label shards in ``--labels``, for each
architecture, after ``--warmup`` steps, and prints samples per second with the projected time of
one epoch and of a whole training at the paper's scale (2,012,256 training samples, i.e. 4/5 of
2,515,320; at most 500 epochs) and at the medium profile's (a tenth of that).

The last line is a JSON object: {arch: {"samples_per_s", "samples_per_s_per_thread",
"per_tensor_adam_samples_per_s", "paper_epoch_s", "medium_epoch_s"},
"_meta": {...}}.

    .venv/bin/python bench/train_throughput.py                 # after `dvc repro label`
    .venv/bin/python bench/train_throughput.py --batch 4096 --device cuda
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from multinav.models.registry import build_model
from multinav.params import TRAINABLE_ARCHITECTURES, load_params
from multinav.training.imitation_set import load_imitation_set
from multinav.training.loop import adam, imitation_loss, pick_device

PAPER_TRAIN_SAMPLES = 2_515_320 * 4 // 5


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--labels", default="data/labels")
    parser.add_argument("--archs", nargs="+", default=list(TRAINABLE_ARCHITECTURES))
    parser.add_argument("--batch", type=int, default=1024)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    params = load_params(args.params)
    data, _ = load_imitation_set(args.labels, seed=0)
    device = pick_device(args.device)
    rng = np.random.default_rng(0)
    batches = [rng.choice(len(data), size=min(args.batch, len(data)), replace=False)
               for _ in range(args.warmup + args.steps)]  # fmt: skip
    table = {}
    print(f"{len(data)} label samples, batch {args.batch}, {args.steps} steps, device {device}, "
          f"{torch.get_num_threads()} torch threads")  # fmt: skip
    for arch in args.archs:
        rates = {fused: _rate(arch, params, data, batches, device, args, fused) for fused in (False, True)}
        rate = rates[True]
        row = {"samples_per_s": round(rate, 1),
               "samples_per_s_per_thread": round(rate / torch.get_num_threads(), 1),
               "per_tensor_adam_samples_per_s": round(rates[False], 1),
               "paper_epoch_s": round(PAPER_TRAIN_SAMPLES / rate, 1),
               "medium_epoch_s": round(PAPER_TRAIN_SAMPLES / 10 / rate, 1)}  # fmt: skip
        table[arch] = row
        print(f"{arch:15} {rate:9.0f} samples/s ({rates[False]:7.0f} with per-tensor Adam, "
              f"x{rate / rates[False]:.2f})   paper epoch {row['paper_epoch_s'] / 60:7.1f} min   "
              f"medium epoch {row['medium_epoch_s'] / 60:6.1f} min", flush=True)  # fmt: skip
    table["_meta"] = {"batch": args.batch, "device": str(device), "threads": torch.get_num_threads(),
                      "label_samples": len(data)}  # fmt: skip
    print(json.dumps(table))


def _rate(arch, params, data, batches, device, args, fused: bool) -> float:
    """Samples per second of ``args.steps`` training steps after ``args.warmup``, the training's
    Adam fused or per tensor (the loop before it was fused)."""
    torch.manual_seed(0)
    model = build_model(arch, params.model_for(arch)).to(device).train()
    optimizer = adam(model, params.train, fused=fused)
    for i, index in enumerate(batches):
        if i == args.warmup:
            if device.type == "cuda":
                torch.cuda.synchronize()
            started = time.perf_counter()
        optimizer.zero_grad()
        loss, _ = imitation_loss(model, data, index, params.train.obstacle_weight, device)
        loss.backward()
        optimizer.step()
    if device.type == "cuda":
        torch.cuda.synchronize()
    return args.steps * len(batches[0]) / (time.perf_counter() - started)


if __name__ == "__main__":
    main()
