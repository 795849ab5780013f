"""Collision mining: retrain each architecture on expert labels of the states it collides in.

A deviation from the paper (:mod:`multinav.training.mining` has the method). Round r:

1. run the round r - 1 model (round 0: the pipeline's checkpoint) on ``--mine`` fresh scenarios
   per training combination, drawn like the training scenarios (split ``mine``);
2. take the scene ``--before`` steps ahead of the first contact of every episode with one, and
   label the expert's run of ``--steps`` steps from there (no state noise);
3. retrain the architecture from scratch, with the same ``train`` params, on the training split
   plus every round's mined samples (the validation split is unchanged);
4. evaluate it on the first ``--per-combination`` test scenarios of every combination, without
   the step-efficiency rerun.

With ``--mined-by ARCH --mined-in DIR`` no architecture mines for itself: every ``--archs`` model
trains on the samples of rounds 1..``--rounds`` that ARCH mined in an earlier run whose ``--out``
was DIR, so all of them see the same training set (the paper's comparison: one data set, five
architectures). Only the last round is trained; with no mining in between, earlier rounds would be
for show. ARCH's own rounds are read back from DIR and listed first (named "ARCH (DIR's name)"
when ``--archs`` retrains ARCH itself under other ``--params``), and ``results.json`` gains
``agnn_lead``: the rows with 3+ vehicles where the A-GNN has the best success, and the rows where
its collision rate is the lowest.

Outputs, under ``--out``: ``r0/{arch}.json`` (the starting checkpoint's metrics),
``r{r}/{arch}_mined.parquet`` (label rows, the label stage's schema), ``r{r}/{arch}_mined.json``
(what mining found), ``r{r}/{arch}/`` (the training run) and ``r{r}/{arch}.json``; then
``results.json`` and ``README.md``. Every finished step is kept and skipped on a rerun.

MLflow: the trainings go to the experiment ``multinav-collision-mining``.

    python experiments/collision_mining.py --params params.yaml --labels data/labels \\
        --models data/models --scenarios data/scenarios/test.parquet --out runs/collision_mining
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from multinav.config import TRAINABLE_ARCHITECTURES, load_params
from multinav.data.labels import trajectories_to_table
from multinav.data.scenarios import read_scenarios
from multinav.evaluation.runner import select_scenarios
from multinav.reporting.compare import lead
from multinav.reporting.paper import DISPLAY

sys.path.insert(0, str(Path(__file__).resolve().parent))
from data_scaling import evaluate_once, summarise, summary_cells  # noqa: E402

from multinav.world.geometry import Footprint

EXPERIMENT = "multinav-collision-mining"


def mine_round(arch, checkpoint, params, args, round_: int, folder: Path) -> dict:
    """Mine one round for ``arch`` into ``folder`` (skipped when its files exist); its stats."""
    stats_file = folder / f"{arch}_mined.json"
    if stats_file.is_file():
        return json.loads(stats_file.read_text())
    from multinav.evaluation.controllers import load_controller
    from multinav.training.mining import label_starts, mining_scenarios, mining_starts, run_policy

    started = time.perf_counter()
    policy, _ = load_controller(arch, checkpoint, params.world)
    rows = mining_scenarios(params, args.mine, round_ - 1)
    starts, episodes, contacts = [], 0, {}
    by_combo: dict[str, list] = {}
    for sid, _, scenario in rows:
        by_combo.setdefault(scenario.key, []).append((sid, scenario))
    for key, group in by_combo.items():
        ids = [sid for sid, _ in group]
        found = []
        offset = 0
        for part in run_policy(policy, [s for _, s in group], params):
            for e, step, scenario in mining_starts(part, Footprint.from_params(params.world), args.before):
                found.append((f"{ids[offset + e]}@{step}", scenario))
            offset += len(part.steps)
        episodes += len(group)
        contacts[key] = len(found) / len(group)
        starts += found
        print(f"mine r{round_} {arch} {key}: contact in {len(found)} of {len(group)} episodes", flush=True)
    rolled = time.perf_counter() - started
    trajectories = label_starts(params, starts, args.steps, args.n_jobs, progress=True)
    table = trajectories_to_table(trajectories)
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f".{arch}_mined.parquet.tmp"
    pq.write_table(table, tmp, compression="zstd")
    tmp.replace(folder / f"{arch}_mined.parquet")
    stats = {
        "episodes": episodes,
        "contact_share": len(starts) / episodes,
        "contact_share_by_combination": contacts,
        "trajectories": len(trajectories),
        "samples": table.num_rows,
        "expert_reached_goal": float(np.mean([t.success for t in trajectories])) if trajectories else None,
        "seconds_rollout": rolled,
        "seconds_expert": time.perf_counter() - started - rolled,
    }
    stats_file.write_text(json.dumps(stats, indent=2) + "\n")
    return stats


def shared_round(arch: str, folder: Path) -> dict:
    """The stats of a round that ``arch`` mined in an earlier run (``--mined-by``)."""
    return json.loads((folder / f"{arch}_mined.json").read_text())


def agnn_lead(final: dict[str, dict]) -> dict[str, str]:
    """In how many rows with 3+ vehicles the A-GNN has the best success and the lowest collision rate."""
    counts = lead(final, "agnn")
    won, rows = counts["success_best_3plus"]
    low, rated = counts["collisions_lowest"]
    return {
        "success_best_3plus": f"{won} of {rows}",
        "collisions_lowest": f"{low} of {rated}",
        "behind": counts["success_behind"],
    }


def summary_table(results: dict[str, list[dict]]) -> str:
    """Markdown: one line per (architecture, round)."""
    lines = [
        "| model | round | mined samples (total) | contact share when mined | success, all rows "
        "| rows with 3+ vehicles | 4–6 vehicles | collisions / m |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for arch, rounds in results.items():
        for entry in rounds:
            s = entry["summary"]
            share = f"{entry['contact_share']:.3f}" if entry.get("contact_share") is not None else "–"
            lines.append(
                f"| {DISPLAY.get(arch, arch)} | {entry['round']} | {entry['mined_samples']:,} | {share} "
                f"| {summary_cells(s)} |"
            )
    return "\n".join(lines)


def read_back(arch: str, folder: Path, rounds: int) -> list[dict] | None:
    """``arch``'s rounds 0..``rounds`` from an earlier run's ``results.json``; None when it lacks them."""
    file = folder / "results.json"
    entries = json.loads(file.read_text()).get(arch, []) if file.is_file() else []
    return entries[: rounds + 1] if len(entries) > rounds else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--params", type=Path, default=Path("params.yaml"))
    parser.add_argument("--labels", type=Path, default=Path("data/labels"))
    parser.add_argument("--models", type=Path, default=Path("data/models"), help="round-0 checkpoints")
    parser.add_argument("--scenarios", type=Path, default=Path("data/scenarios/test.parquet"))
    parser.add_argument("--out", type=Path, default=Path("runs/collision_mining"))
    parser.add_argument("--archs", nargs="+", default=["agnn", "mlp"])
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--mine", type=int, default=300, help="mining scenarios per training combination")
    parser.add_argument("--before", type=int, default=10, help="steps between the new start and the contact")
    parser.add_argument("--steps", type=int, default=40, help="expert steps from each new start")
    parser.add_argument("--per-combination", type=int, default=100, help="test scenarios per combination")
    parser.add_argument("--n-jobs", type=int, default=-1, help="expert worker processes (-1: every core)")
    parser.add_argument(
        "--mined-by",
        choices=TRAINABLE_ARCHITECTURES,
        default=None,
        help="train every --archs model on the samples this architecture mined (no new mining)",
    )
    parser.add_argument(
        "--mined-in",
        type=Path,
        default=None,
        help="the earlier run's --out that holds the --mined-by samples (not --out)",
    )
    args = parser.parse_args()

    # everything that can be wrong is checked before the first rollout
    unknown = [a for a in args.archs if a not in TRAINABLE_ARCHITECTURES]
    if unknown:
        parser.error(f"unknown architecture(s) {', '.join(unknown)}; choose from {', '.join(TRAINABLE_ARCHITECTURES)}")
    for name in ("rounds", "mine", "steps", "per_combination"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be at least 1, got {getattr(args, name)}")
    if args.before < 0:
        parser.error(f"--before must be at least 0, got {args.before}")
    if args.n_jobs == 0 or args.n_jobs < -1:
        parser.error(f"--n-jobs must be a positive count or -1, got {args.n_jobs}")
    if not args.params.is_file():
        parser.error(f"{args.params}: no such parameter file")
    params = load_params(args.params)
    if not args.labels.is_dir():
        parser.error(f"{args.labels}: no label folder (run `dvc repro label` first)")
    missing = [a for a in args.archs if not (args.models / a / "best.pt").is_file()]
    if missing:
        parser.error(f"{args.models}: no best.pt for {', '.join(missing)} (run `dvc repro train@ARCH` first)")
    if args.mined_by is not None:
        if args.mined_in is None or args.mined_in.resolve() == args.out.resolve():
            parser.error("--mined-by needs --mined-in, the earlier run's folder, and an --out of its own")
        source_rounds = read_back(args.mined_by, args.mined_in, args.rounds)
        samples = [args.mined_in / f"r{r}" / f"{args.mined_by}_mined.parquet" for r in range(1, args.rounds + 1)]
        absent = [str(f) for f in samples if not f.is_file()]
        if source_rounds is None or absent:
            what = ", ".join(absent) or "results.json"
            parser.error(f"--mined-by {args.mined_by}: {args.mined_in} lacks rounds 1-{args.rounds} ({what})")
    elif args.mined_in is not None:
        parser.error("--mined-in needs --mined-by")
    scenarios = read_scenarios(args.scenarios)
    evaluate_cfg = params.evaluate.model_copy(
        update={"scenarios_per_combination": args.per_combination, "step_efficiency": False}
    )
    select_scenarios(scenarios, evaluate_cfg.combinations, evaluate_cfg.scenarios_per_combination)  # fails early
    if args.n_jobs == -1:
        from multinav.expert.labeling import workers

        args.n_jobs = workers(params)

    from multinav.training.labels import imitation_set_from_table, load_imitation_set
    from multinav.training.run import run_training

    data, data_hash = load_imitation_set(args.labels, seed=params.train.seed)
    results: dict[str, list[dict]] = {}
    final: dict[str, dict] = {}  # each architecture's metrics after the last round
    for arch in args.archs:
        checkpoint = args.models / arch
        metrics = evaluate_once(arch, checkpoint, params, scenarios, evaluate_cfg, args.out / "r0" / f"{arch}.json",
                                desc=f"evaluate {arch} r0")  # fmt: skip
        rounds = [{"round": 0, "mined_samples": 0, "contact_share": None, "summary": summarise({arch: metrics}, arch)}]
        mined_tables = []
        for r in range(1, args.rounds + 1):
            folder = args.out / f"r{r}"
            if args.mined_by is None:
                stats = mine_round(arch, checkpoint, params, args, r, folder)
                mined_tables.append(pq.read_table(folder / f"{arch}_mined.parquet"))
            else:
                stats = shared_round(args.mined_by, args.mined_in / f"r{r}")
                mined_tables.append(pq.read_table(args.mined_in / f"r{r}" / f"{args.mined_by}_mined.parquet"))
                if r < args.rounds:
                    continue  # nothing mines with the models in between: only the last round's is trained
            extra, _ = imitation_set_from_table(pa.concat_tables(mined_tables), seed=params.train.seed + r)
            checkpoint = folder / arch
            if not (checkpoint / "history.json").is_file():
                run_training(arch, params, data, data_hash, checkpoint, labels_path=str(args.labels),
                             experiment=EXPERIMENT, extra=extra)  # fmt: skip
            metrics = evaluate_once(arch, checkpoint, params, scenarios, evaluate_cfg, folder / f"{arch}.json",
                                    desc=f"evaluate {arch} r{r}")  # fmt: skip
            rounds.append({"round": r, "mined_samples": len(extra), "contact_share": stats["contact_share"],
                           "mined": stats, "summary": summarise({arch: metrics}, arch)})  # fmt: skip
            print(f"{arch} r{r}: {rounds[-1]['summary']}", flush=True)
        results[arch] = rounds
        final[arch] = metrics

    lead, source = {}, ""
    if args.mined_by is not None:
        # the same architecture retrained here (other params) keeps its name; the source is renamed
        name = args.mined_by if args.mined_by not in args.archs else f"{args.mined_by} ({args.mined_in.name})"
        results = {name: source_rounds, **results}
        final[name] = json.loads((args.mined_in / f"r{args.rounds}" / f"{args.mined_by}.json").read_text())
        source = (f" Every model here trains on the samples that the {DISPLAY[args.mined_by]} mined "
                  f"(`{args.mined_in}`), whose rounds come first as `{name}`.")  # fmt: skip
    if "agnn" in final and len(final) > 1:
        lead = agnn_lead(final)
        source += (f" After round {args.rounds} the A-GNN has the best success in {lead['success_best_3plus']} rows "
                   f"with 3+ vehicles and the lowest collision rate in {lead['collisions_lowest']} rows.")  # fmt: skip

    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(
        json.dumps({**results, "agnn_lead": lead} if lead else results, indent=2) + "\n"
    )
    table = summary_table(results)
    (args.out / "README.md").write_text(
        "# Collision mining (experiments/collision_mining.py)\n\n"
        f"Labels: `{args.labels}` plus, per round, the expert's {args.steps}-step runs from {args.before} steps "
        f"before each contact of the previous model on {args.mine} fresh scenarios per training combination; "
        f"{args.per_combination} test scenarios per combination. The contact share is that of the model the "
        f"round mined with (round r mines with round r − 1's model).{source}\n\n" + table + "\n"
    )
    print(table)
    if lead:
        print(f"A-GNN: best success in {lead['success_best_3plus']} rows with 3+ vehicles, "
              f"lowest collision rate in {lead['collisions_lowest']}")  # fmt: skip


if __name__ == "__main__":
    main()
