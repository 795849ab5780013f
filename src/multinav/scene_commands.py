"""The commands that run one scene: ``label`` (the expert), ``render`` (a picture of an episode)
and ``explore`` (the episode and attention explorer in the browser)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def label_command(args: argparse.Namespace) -> int:
    """Run the MPC expert on one scenario as the label stage does; print each step's solver status,
    iterations, cost and time. Writes nothing."""
    from multinav.expert.labeling import label_one
    from multinav.params import ConfigError, load_params, parse_params

    try:
        params = load_params(args.params)
        update = {k: v for k, v in (("steps", args.steps),) if v is not None}
        expert = {"solver": args.solver} if args.solver else {}
        params = parse_params({**params.model_dump(mode="json"),
                               "label": {**params.label.model_dump(mode="json"), **update},
                               "expert": {**params.expert.model_dump(mode="json"), **expert}}, "options")  # fmt: skip
        sid, seed, scenario = scenario_row(args.scenarios, args.scenario)
    except (ConfigError, ValueError, OSError) as err:
        print(f"multinav label: {err}", file=sys.stderr)
        return 2
    traj = label_one(params, sid, seed, scenario)
    print(f"{sid}: {scenario.n_vehicles} vehicles, {scenario.n_obstacles} obstacles, solver {params.expert.solver}")
    print(" step  status           iterations        cost        ms")
    for t in range(traj.n_samples):
        ms = 1e3 * traj.seconds[t]
        print(f"{t:5d}  {traj.status[t]:<15}  {traj.iterations[t]:10d}  {traj.cost[t]:10.3f}  {ms:8.1f}")
    print(f"reached every goal: {traj.success}; stopped early: {traj.stopped_early}; "
          f"{traj.n_samples} samples in {traj.seconds.sum():.1f} s")  # fmt: skip
    return 0


def scenario_row(path: Path, scenario_id: str):
    """The ``(id, seed, Scenario)`` row of ``scenario_id`` in a scenario table; ValueError if absent."""
    from multinav.data.scenario_sets import read_scenarios

    found = next((row for row in read_scenarios(path) if row[0] == scenario_id), None)
    if found is None:
        raise ValueError(f"{path}: no scenario {scenario_id!r}")
    return found


def controller_spec(spec: str) -> tuple[str, object]:
    """(controller name, checkpoint) of ``original``, ``pursuit`` or a checkpoint file or folder."""
    from multinav.evaluation.controllers import PURSUIT
    from multinav.models.checkpoint import checkpoint_file, load_checkpoint

    if spec in ("original", PURSUIT):
        return spec, None
    checkpoint = checkpoint_file(spec)
    return load_checkpoint(checkpoint)[1]["architecture"], checkpoint


def render_command(args: argparse.Namespace) -> int:
    """Draw one scenario driven by a checkpoint, original, pursuit or the expert: the paths (.png)
    or an animation (.gif), with red marks at collisions."""
    import numpy as np

    from multinav.models.checkpoint import CheckpointError
    from multinav.params import ConfigError, load_params
    from multinav.reporting import figures
    from multinav.world.geometry import Footprint

    try:
        if args.out.suffix not in (".png", ".gif"):
            raise ValueError(f"{args.out}: write a .png (paths) or a .gif (animation)")
        params = load_params(args.params)
        sid, seed, scenario = scenario_row(args.scenarios, args.scenario)
        controller = None if args.controller == "expert" else controller_spec(args.controller)
    except (ConfigError, CheckpointError, ValueError, OSError) as err:
        print(f"multinav render: {err}", file=sys.stderr)
        return 2
    if controller is None:  # the expert's own closed loop, without the label stage's state noise
        from multinav.expert.labeling import label_one
        from multinav.mining import mined_label_params

        traj = label_one(mined_label_params(params, params.evaluate.max_steps), sid, seed, scenario)
        states = np.concatenate([traj.states, traj.final_state[None]])
    else:
        from multinav.evaluation.closed_loop import rollout
        from multinav.evaluation.controllers import load_controller
        from multinav.world.batch import SceneBatch
        from multinav.world.dynamics import BicycleModel
        from multinav.world.stopping import StopRule

        policy, _ = load_controller(*controller, params.world)
        run = rollout(policy, SceneBatch.from_scenarios([scenario]), BicycleModel.from_params(params.world),
                      params.evaluate.max_steps, StopRule.from_params(params.evaluate))  # fmt: skip
        states = run.states[0, : run.steps[0] + 1, : scenario.n_vehicles]
    footprint, title = Footprint.from_params(params.world), f"{args.controller}: {sid}"
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if args.out.suffix == ".gif":
        figures.episode_gif(states, scenario.targets, scenario.obstacles, footprint, args.out, title=title,
                            every=params.report.gif_every)  # fmt: skip
    else:
        figures.trajectory_comparison({args.controller: (states, scenario.targets, scenario.obstacles)}, footprint,
                                      args.out, sid)  # fmt: skip
    print(f"{title}: {len(states) - 1} steps -> {args.out}")
    return 0


def explore_command(args: argparse.Namespace) -> int:
    """Serve the episode and attention explorer on 127.0.0.1: any scenario and controller of the run
    here, played, inspected, edited and compared side by side."""
    import logging

    from multinav.explorer.server import serve
    from multinav.params import ConfigError, load_params

    try:
        params = load_params(args.params)
        server = serve(args.root, params, args.host, args.port)
    except (ConfigError, OSError) as err:
        print(f"multinav explore: {err}", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    host, port = server.server_address[:2]
    print(f"multinav explore: http://{host}:{port}/ (Ctrl-C stops)", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
    return 0


def add_scene_parsers(sub) -> None:
    """The parsers of ``label``, ``render`` and ``explore`` on ``sub`` (argparse subparsers)."""
    p = sub.add_parser("label", help=label_command.__doc__)
    p.add_argument("scenario", help="a scenario id, e.g. train-v2_o1-000003")
    p.add_argument("--scenarios", type=Path, default=Path("data/scenarios/train.parquet"))
    p.add_argument("--params", default="params.yaml")
    p.add_argument("--steps", type=int, help="default: label.steps")
    p.add_argument("--solver", help="default: expert.solver")
    p = sub.add_parser("render", help=render_command.__doc__)
    p.add_argument("scenario", help="a scenario id, e.g. test-v6_o2-000000")
    p.add_argument("controller", help="a checkpoint file or folder, original, pursuit or expert")
    p.add_argument("--out", type=Path, required=True, help="a .png (paths) or .gif (animation)")
    p.add_argument("--scenarios", type=Path, default=Path("data/scenarios/test.parquet"))
    p.add_argument("--params", default="params.yaml", help="its world, evaluate and report blocks are used")
    p = sub.add_parser("explore", help=explore_command.__doc__)
    p.add_argument("--params", default="params.yaml", help="its world, evaluate, scale and sample blocks are used")
    p.add_argument("--root", type=Path, default=Path("."), help="the run whose data/ and reports/ it shows")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8765, help="0: any free port")
