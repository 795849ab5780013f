"""``multinav`` command line: small one-off tools (``multinav --help``).

Each subcommand is a function taking the parsed arguments; add one with a parser in
``_parser()`` and an entry in ``COMMANDS``. Heavy imports happen inside the commands.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from multinav.scene_commands import add_scene_parsers, controller_spec, explore_command, label_command, render_command


def params_command(args: argparse.Namespace) -> int:
    """Print the trainable parameter count of every architecture."""
    from multinav.models.registry import ARCHITECTURES, build_model
    from multinav.params import ModelParams, load_params

    params = load_params(args.params) if args.params else None
    counts = {
        name: build_model(name, params.model_for(name) if params else ModelParams()).num_parameters()
        for name in ARCHITECTURES
    }
    width = max(map(len, counts))
    for name, count in counts.items():
        print(f"{name:<{width}}  {count:>9,}")
    return 0


def profile_command(args: argparse.Namespace) -> int:
    """Switch params.yaml to a scale profile of profiles/ (default, medium, paper)."""
    from multinav.params import ConfigError
    from multinav.profiles import apply_profile

    try:
        changed = apply_profile(args.name, args.params, args.profiles)
    except ConfigError as err:
        print(err, file=sys.stderr)
        return 2
    print(f"{args.params}: profile {args.name}; {len(changed)} value(s) changed")
    for key in changed:
        print(f"  {key}")
    return 0


VALID_STAMP = "params.yaml passed multinav validate\n"
"""The stamp's whole text: the same for every valid params.yaml, so a params change reruns only
the stages that declare the changed keys."""


def validate_command(args: argparse.Namespace) -> int:
    """Check the whole params.yaml (every block and the references between them); exit 2 on errors."""
    from multinav.files import atomic_write
    from multinav.params import ConfigError, load_params

    try:
        params = load_params(args.params, complete=True)
    except ConfigError as err:
        print(err, file=sys.stderr)
        return 2
    if args.stamp:
        atomic_write(args.stamp, lambda tmp: tmp.write_text(VALID_STAMP))
    train, test = params.sample.train, params.sample.test
    print(f"{args.params}: valid (profile {params.profile}; {len(train)} training and {len(test)} test combinations)")
    return 0


def evaluate_command(args: argparse.Namespace) -> int:
    """Evaluate a checkpoint (file or folder), `original` or `pursuit` in closed loop and print
    its table; writes files only where --metrics or --summary names them. --radius gates the
    model's graph, --safety-filter drives it through scale.safety_filter's filter."""
    import json

    from tqdm import tqdm

    from multinav.data.scenario_sets import read_scenarios
    from multinav.evaluation.controllers import evaluate_controller, summary_lines
    from multinav.evaluation.metrics import headline
    from multinav.evaluation.runner import select_scenarios
    from multinav.files import METRIC_DIGITS, write_json
    from multinav.models.checkpoint import CheckpointError
    from multinav.params import ConfigError, load_params

    if args.radius is not None and not args.radius > 0:
        print(f"multinav evaluate: --radius {args.radius:g} is not a distance > 0 m", file=sys.stderr)
        return 2
    if args.radius is not None and args.controller == "pursuit":
        print("multinav evaluate: --radius gates a model's graph; pursuit has none", file=sys.stderr)
        return 2
    try:
        params = load_params(args.params)
        update = {"step_efficiency": False} if args.no_step_efficiency else {}
        if args.combinations:
            update["combinations"] = args.combinations
        if args.per_combination:
            update["scenarios_per_combination"] = args.per_combination
        chosen = {**params.evaluate.model_dump(mode="json"), **update}
        evaluate = params.evaluate.model_validate_json(json.dumps(chosen))
        name, checkpoint = controller_spec(args.controller)
        rows = read_scenarios(args.scenarios)
        safety = params.scale.safety_filter if args.safety_filter else None
        total = sum(map(len, select_scenarios(rows, evaluate.combinations, evaluate.scenarios_per_combination)
                        .values()))  # fmt: skip
        with tqdm(total=total, desc=f"evaluate {args.controller}", unit="ep", file=sys.stderr) as bar:
            runs = evaluate_controller(name, checkpoint, evaluate, params.world, rows, safety=safety,
                                       radius=args.radius, progress=bar.update)  # fmt: skip
            summaries = {r.key: r.summary for r in runs}
    except (ConfigError, CheckpointError, ValueError, OSError) as err:
        print(f"multinav evaluate: {err}", file=sys.stderr)
        return 2
    print(f"{args.controller} ({name}):")
    print("\n".join(summary_lines(summaries)))
    summary = headline(summaries)
    print("  mean: " + "  ".join(f"{k} {v:.4g}" for k, v in summary.items() if v is not None))
    for path, content in ((args.metrics, summaries), (args.summary, summary)):
        if path:
            write_json(path, content, METRIC_DIGITS)
    return 0


def compare_command(args: argparse.Namespace) -> int:
    """Put metrics files (NAME=FILE) side by side row by row and count the rows a model leads."""
    from multinav.files import atomic_write, write_json
    from multinav.reporting.compare import comparison, parse_pairs

    try:
        text, result = comparison(parse_pairs(args.metrics), args.lead, args.paper)
    except ValueError as err:
        print(f"multinav compare: {err}", file=sys.stderr)
        return 2
    print(text)
    if args.out is not None:
        atomic_write(args.out, lambda tmp: tmp.write_text(text))
        write_json(args.out.with_suffix(".json"), result)
    return 0


def sweep_command(args: argparse.Namespace) -> int:
    """Table (and figure) of a sweep: DVC experiments grouped by one params key, one column per
    model's summary metric; reads `dvc exp show --json` (or a saved copy of it)."""
    import json

    from multinav.files import atomic_write, write_json
    from multinav.reporting.figures import sweep_curve
    from multinav.reporting.paper import DISPLAY
    from multinav.reporting.sweep import dvc_experiments, read_points, sweep, sweep_json, sweep_table

    try:
        listing = json.loads(args.listing.read_text()) if args.listing else dvc_experiments()
        result = sweep(read_points(listing, baseline=not args.no_baseline), args.key, args.metric, args.models)
        if args.figure:
            sweep_curve(result, args.figure, DISPLAY)
    except (ValueError, OSError) as err:
        print(f"multinav sweep: {err}", file=sys.stderr)
        return 2
    text = f"{args.metric} by {args.key}\n\n" + sweep_table(result, DISPLAY) + "\n"
    if result["unchanged"]:
        text += f"\nLeft out, the same summary in every experiment (not rerun): {', '.join(result['unchanged'])}\n"
    print(text, end="")
    if args.out is not None:
        atomic_write(args.out, lambda tmp: tmp.write_text(text))
        write_json(args.out.with_suffix(".json"), sweep_json(result))
    return 0


def variant_command(args: argparse.Namespace) -> int:
    """Keep a run's params and metrics as a committed variant in reports/variants/NAME/, listed
    in dvc.yaml's metrics so `dvc metrics show` and `dvc exp show` put it beside the main run."""
    from multinav.reporting.variants import save_variant

    try:
        if args.imitation is not None and not args.imitation.is_file():
            raise ValueError(f"{args.imitation}: no such file")
        alternates = {a.split("=", 1)[0]: Path(a.split("=", 1)[-1]) for a in args.alternate}
        if len(alternates) != len(args.alternate) or not all("=" in a for a in args.alternate):
            raise ValueError(f"--alternate takes distinct LABEL=PARAMS, got {args.alternate}")
        out = save_variant(args.name, args.params, args.metrics, imitation=args.imitation, models=args.models,
                           labels=args.labels, alternates=alternates)
    except (ValueError, OSError) as err:
        print(f"multinav variant: {err}", file=sys.stderr)
        return 2
    print(f"{args.name}: {args.params} and {args.metrics} -> {out} (listed in dvc.yaml's metrics)")
    return 0


def checkout_command(args: argparse.Namespace) -> int:
    """Create or update runs/PROFILE, a checkout of this commit at that profile: the committed run stays put."""
    from multinav.params import ConfigError
    from multinav.runs import checkout

    try:
        path = checkout(args.name, args.root)
    except ConfigError as err:
        print(err, file=sys.stderr)
        return 2
    where = path.relative_to(Path(args.root).resolve())
    print(f"{path}: profile {args.name}; run it with `cd {where} && multinav repro`")
    return 0


def repro_command(args: argparse.Namespace) -> int:
    """dvc repro here, with stages run side by side, one per CPU: the same results, sooner."""
    from multinav.runs import repro

    if args.jobs is not None and args.jobs < 1:
        print(f"--jobs {args.jobs}: give a count of 1 or more", file=sys.stderr)
        return 2
    return repro(args.path, args.jobs, commit_run=args.commit)


COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {
    "checkout": checkout_command,
    "repro": repro_command,
    "render": render_command,
    "label": label_command,
    "explore": explore_command,
    "compare": compare_command,
    "sweep": sweep_command,
    "variant": variant_command,
    "evaluate": evaluate_command,
    "params": params_command,
    "profile": profile_command,
    "validate": validate_command,
}


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="multinav", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("params", help=params_command.__doc__)
    p.add_argument("--params", default=None, help="params.yaml whose model block to use")
    p = sub.add_parser("profile", help=profile_command.__doc__)
    p.add_argument("name", help="a file name in profiles/ without .yaml")
    p.add_argument("--params", default="params.yaml")
    p.add_argument("--profiles", default="profiles")
    p = sub.add_parser("checkout", help=checkout_command.__doc__)
    p.add_argument("name", help="a file name in profiles/ without .yaml")
    p.add_argument("--root", default=".", help="the repository (default: here)")
    p = sub.add_parser("repro", help=repro_command.__doc__)
    p.add_argument("--jobs", type=int, default=None, help="stages at once (default: one per CPU)")
    p.add_argument("--path", default=".", help="the checkout (default: here)")
    p.add_argument("--commit", action="store_true", help="in runs/PROFILE: commit the run there (make repro)")
    p = sub.add_parser("compare", help=compare_command.__doc__)
    p.add_argument("metrics", nargs="+", help="NAME=FILE pairs of per-combination metrics JSON")
    p.add_argument("--lead", default="agnn", help="the model checked against all the others")
    p.add_argument("--paper", nargs="*", default=[], help="the paper's Table I columns to add (agnn, gain, ...)")
    p.add_argument("--out", type=Path, help="also write the markdown here (and the counts beside it as .json)")
    p = sub.add_parser("sweep", help=sweep_command.__doc__)
    p.add_argument("key", help="the params key the experiments vary, e.g. train.data_fraction or train.seed")
    p.add_argument("--metric", default="success", help="a key of reports/summary/{arch}.json (default: success)")
    p.add_argument("--models", nargs="+", default=[], help="columns (default: every summary found)")
    p.add_argument("--from", dest="listing", type=Path, help="a saved `dvc exp show --json` instead of running it")
    p.add_argument("--no-baseline", action="store_true", help="leave out the commit the experiments start from")
    p.add_argument("--out", type=Path, help="also write the markdown here (and the numbers beside it as .json)")
    p.add_argument("--figure", type=Path, help="draw the metric against the key (numbers only) as a .png")
    p = sub.add_parser("variant", help=variant_command.__doc__)
    p.add_argument("name", help="lower-case letters, digits and underscores, e.g. edge_geometry")
    p.add_argument("--params", type=Path, default=Path("params.yaml"), help="the params of the run")
    p.add_argument("--metrics", type=Path, default=Path("reports/metrics"), help="its per-combination metrics")
    p.add_argument("--imitation", type=Path, default=None,
                   help="its validation losses (reports/imitation.json of a run whose report stage ran)")
    p.add_argument("--models", type=Path, default=None,
                   help="its training folders ({arch}/best.pt, e.g. data/models): weights shipped to the variant")
    p.add_argument("--labels", type=Path, default=None,
                   help="its label folder (data/labels): the label set's size goes into training.json")
    p.add_argument("--alternate", action="append", default=[], metavar="LABEL=PARAMS",
                   help="another params file of the same weights, kept as params_LABEL.yaml (repeatable)")
    p = sub.add_parser("evaluate", help=evaluate_command.__doc__)
    p.add_argument("controller", help="a checkpoint file or folder (data/models/agnn), original or pursuit")
    p.add_argument("--params", default="params.yaml", help="its evaluate and world blocks are used")
    p.add_argument("--scenarios", type=Path, default=Path("data/scenarios/test.parquet"))
    p.add_argument("--combinations", nargs="+", metavar="vN_oM", help="default: evaluate.combinations")
    p.add_argument("--per-combination", type=int, help="first K scenarios of each (default: the params')")
    p.add_argument("--no-step-efficiency", action="store_true", help="skip the one-vehicle-at-a-time rerun")
    p.add_argument("--radius", type=float, help="gate the model's graph at this many m (default: its own)")
    p.add_argument("--safety-filter", action="store_true", help="behind the filter of scale.safety_filter")
    p.add_argument("--metrics", type=Path, help="write the per-combination metrics JSON here")
    p.add_argument("--summary", type=Path, help="write the summary JSON here")
    add_scene_parsers(sub)
    p = sub.add_parser("validate", help=validate_command.__doc__)
    p.add_argument("--params", default="params.yaml")
    p.add_argument("--stamp", type=Path, help="write this file when valid (the `validate` stage's output)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    return COMMANDS[args.command](args)


if __name__ == "__main__":
    raise SystemExit(main())
