"""Per-step inference latency of every architecture, CPU, eval mode, one thread.

For each architecture of the registry (fresh weights; ``original`` = the released checkpoint) and
a fixed test-like scene of 6 vehicles and 2 obstacles:

* ``step_ms``: one control step at batch 1 through :class:`multinav.models.policy.Policy`, i.e.
  SceneBatch -> graph -> forward -> (B, N, 2) controls (the folded fast path where it applies);
* ``forward_ms``: the module's own forward alone on a prebuilt graph, under
  ``torch.inference_mode`` (the straightforward implementation);
* ``b1024_us_per_scene``: one control step of 1024 such scenes in one batch, in microseconds per
  scene-step;
* ``crowd``: the A-GNN's batch-1 step on 50 vehicles and 25 obstacles, dense graph against the
  distance gate ``model.radius`` (``--radius``), edges and milliseconds of each and their ratio;
* ``edge_geometry``: the edge-geometry A-GNN's forward folded against its module, beside the
  plain A-GNN folded, on the 6v2o scene and the gated crowd scene;
* ``dense_layout``: the released checkpoint's folded forward on a chunk of 32 scenes of one
  combination (what the closed loop hands it) on the dense graph, edges listed against the
  :class:`~multinav.models.inference.DenseLayout` that never lists them, at 6v2o and 50v25o.

Times are medians over rounds of CPU time of this process (``time.process_time``: robust to other
processes on a shared machine; one thread), after warm-up. The released checkpoint's module
forward also runs once with ``torch.set_flush_denormal(True)``, since half of its weights are
float32 subnormals (see multinav.models.inference). For scale, the authors' own model code with
this checkpoint took 9.3 ms per forward for 6v2o on a machine of this kind (not re-measured here).

The last line printed is a JSON object:
{"unit": "ms", "threads": 1, "scene": "v6_o2", "step_ms": {arch: ms}, "forward_ms": {...},
 "b1024_us_per_scene": {...}, "original_forward_ms_flush_denormal": ms, "speedup_agnn": x}

    OMP_NUM_THREADS=1 .venv/bin/python bench/inference_latency.py          # about a minute
    .venv/bin/python bench/inference_latency.py --quick                     # a quick look
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from multinav.models.graph import graph_from_batch  # noqa: E402
from multinav.models.policy import Policy  # noqa: E402
from multinav.models.registry import ARCHITECTURES, build_model  # noqa: E402
from multinav.params import LayoutParams, ModelParams  # noqa: E402
from multinav.world.batch import SceneBatch  # noqa: E402
from multinav.world.combinations import combination_key  # noqa: E402
from multinav.world.scenarios import sample_scenario  # noqa: E402


def cpu_ms(fn: Callable[[], object], calls: int, rounds: int, warmup: int) -> float:
    """Median over ``rounds`` of the CPU milliseconds per call of ``fn``."""
    for _ in range(warmup):
        fn()
    per_call = []
    for _ in range(rounds):
        start = time.process_time()
        for _ in range(calls):
            fn()
        per_call.append((time.process_time() - start) / calls * 1e3)
    return statistics.median(per_call)


def crowd_gate(radius: float, calls: int, rounds: int) -> dict:
    """The A-GNN's batch-1 step on 50 vehicles and 25 obstacles in the growing arena (start
    half-width 15 m and target reach 20 m, both times sqrt(50 / 6)), on the dense graph and with the
    distance gate ``model.radius``, same weights, same run: the gate's edges and speed-up."""
    grow = (50 / 6) ** 0.5
    layout = LayoutParams(start_half_width=15.0 * grow, target_reach=20.0 * grow)
    scene = SceneBatch.from_scenarios([sample_scenario(np.random.default_rng(50), 50, 25, layout, placement="test")])
    torch.manual_seed(0)
    dense = build_model("agnn").eval()
    gated = build_model("agnn", ModelParams(radius=radius)).eval()
    gated.load_state_dict(dense.state_dict())
    out = {"scene": "v50_o25", "radius_m": radius}
    for name, model in (("dense", dense), ("gated", gated)):
        policy = Policy(model)
        out[f"{name}_edges"] = policy.graph(scene).num_edges
        out[f"{name}_step_ms"] = round(cpu_ms(lambda p=policy: p(scene), max(calls // 10, 3), rounds, warmup=3), 3)
    out["speedup"] = round(out["dense_step_ms"] / out["gated_step_ms"], 2)
    print(f"agnn v50_o25: dense {out['dense_edges']} edges {out['dense_step_ms']:.2f} ms, gate {radius:g} m "
          f"{out['gated_edges']} edges {out['gated_step_ms']:.2f} ms: {out['speedup']:.1f}x", flush=True)  # fmt: skip
    return out


def geometry_fold(scenes: dict[str, SceneBatch], radius: float, calls: int, rounds: int) -> dict:
    """The edge-geometry A-GNN's forward on a prebuilt graph, folded (what the policy runs) against
    the module itself, beside the plain A-GNN folded, same weights otherwise, same run; the crowd
    scene with the distance gate."""
    from multinav.models.inference import compile_controller

    out = {}
    for key, scene in scenes.items():
        gate = radius if key == "v50_o25" else None
        torch.manual_seed(0)
        plain = build_model("agnn", ModelParams(radius=gate)).eval()
        torch.manual_seed(0)
        geometry = build_model("agnn", ModelParams(radius=gate, edge_geometry=True)).eval()
        graph = Policy(geometry).graph(scene)
        n = max(calls // (10 if gate else 4), 3)
        forwards = {"folded_ms": compile_controller(geometry), "module_ms": geometry,
                    "plain_folded_ms": compile_controller(plain)}  # fmt: skip
        row: dict = {"edges": graph.num_edges}
        with torch.inference_mode():
            for name, forward in forwards.items():
                row[name] = cpu_ms(lambda f=forward, g=graph: f(g.x, g.edge_index), n, rounds, warmup=3)
        row = {k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}
        row["module_over_folded"] = round(row["module_ms"] / row["folded_ms"], 2)
        row["folded_over_plain"] = round(row["folded_ms"] / row["plain_folded_ms"], 2)
        out[key] = row
        print(f"agnn + edge geometry {key}: folded {row['folded_ms']:.3f} ms, module {row['module_ms']:.3f} ms "
              f"({row['module_over_folded']:.1f}x), plain A-GNN folded {row['plain_folded_ms']:.3f} ms", flush=True)
    return out


def dense_layout(models: dict, calls: int, rounds: int) -> dict:
    """The released checkpoint's folded forward on 32 scenes of one combination, dense graph, its
    edges listed against the dense layout, same run."""
    from multinav.models.inference import compile_controller

    forward, grow = compile_controller(models["original"]), (50 / 6) ** 0.5
    crowd = LayoutParams(start_half_width=15.0 * grow, target_reach=20.0 * grow)
    out = {}
    for nv, no, layout, n in ((6, 2, LayoutParams(), calls), (50, 25, crowd, 3)):
        rng = np.random.default_rng(nv)
        chunk = SceneBatch.from_scenarios([sample_scenario(rng, nv, no, layout, placement="test") for _ in range(32)])
        policy = Policy(models["original"])
        graph, hint = policy.graph(chunk), policy.dense_layout(chunk)
        row = {"edges": graph.num_edges}
        row["listed_ms"] = cpu_ms(lambda g=graph: forward(g.x, g.edge_index), n, rounds, warmup=2)
        row["dense_ms"] = cpu_ms(lambda g=graph, h=hint: forward(g.x, g.edge_index, h), n, rounds, warmup=2)
        row = {k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}
        row["speedup"] = round(row["listed_ms"] / row["dense_ms"], 2)
        out[combination_key(nv, no)] = row
        print(f"original, 32 scenes v{nv}_o{no}: edges listed {row['listed_ms']:.2f} ms, dense layout "
              f"{row['dense_ms']:.2f} ms: {row['speedup']:.2f}x", flush=True)  # fmt: skip
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    parser.add_argument("--big-batch", type=int, default=1024)
    parser.add_argument("--radius", type=float, default=10.0, help="the crowd scene's distance gate (m)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    warnings.filterwarnings("ignore")
    calls, rounds = (20, 3) if args.quick else (100, 7)

    rng = np.random.default_rng(2023)
    scene = sample_scenario(rng, 6, 2, LayoutParams(), placement="test")
    one = SceneBatch.from_scenarios([scene])
    big = SceneBatch.from_scenarios(
        [sample_scenario(rng, 6, 2, LayoutParams(), placement="test") for _ in range(args.big_batch)]
    )
    graph = graph_from_batch(one)

    step, forward, big_step = {}, {}, {}
    models = {}
    for name in ARCHITECTURES:
        torch.manual_seed(0)
        model = build_model(name).eval()
        models[name] = model
        policy = Policy(model)
        step[name] = cpu_ms(lambda p=policy: p(one), calls, rounds, warmup=calls)
        with torch.inference_mode():
            forward[name] = cpu_ms(
                lambda m=model: m(graph.x, graph.edge_index), max(calls // 4, 5), rounds, warmup=10
            )
        big_step[name] = cpu_ms(lambda p=policy: p(big), 1, max(rounds // 2, 2), warmup=1) * 1e3
        big_step[name] /= args.big_batch
        print(
            f"{name:<15} step {step[name]:7.3f} ms   module forward {forward[name]:7.3f} ms   "
            f"batch {args.big_batch}: {big_step[name]:7.2f} us/scene-step",
            flush=True,
        )

    crowd = crowd_gate(args.radius, calls, rounds)
    grow = (50 / 6) ** 0.5
    layout = LayoutParams(start_half_width=15.0 * grow, target_reach=20.0 * grow)
    crowd_scene = SceneBatch.from_scenarios([sample_scenario(np.random.default_rng(50), 50, 25, layout,
                                                             placement="test")])  # fmt: skip
    geometry = geometry_fold({"v6_o2": one, "v50_o25": crowd_scene}, args.radius, calls, rounds)
    dense = dense_layout(models, calls, rounds)

    torch.set_flush_denormal(True)
    with torch.inference_mode():
        model = models["original"]
        flushed = cpu_ms(lambda: model(graph.x, graph.edge_index), max(calls // 4, 5), rounds, 10)
    torch.set_flush_denormal(False)
    speedup = forward["agnn"] / step["agnn"]
    print(f"original module forward with flush-denormal: {flushed:.3f} ms")
    print(f"agnn: policy step / module forward = 1 / {speedup:.1f} (same run, same weights kind)")
    print(
        json.dumps(
            {
                "unit": "ms",
                "threads": 1,
                "scene": "v6_o2",
                "step_ms": {k: round(v, 4) for k, v in step.items()},
                "forward_ms": {k: round(v, 4) for k, v in forward.items()},
                "b1024_us_per_scene": {k: round(v, 2) for k, v in big_step.items()},
                "original_forward_ms_flush_denormal": round(flushed, 4),
                "speedup_agnn": round(speedup, 2),
                "crowd": crowd,
                "edge_geometry": geometry,
                "dense_layout": dense,
            }
        )
    )


if __name__ == "__main__":
    main()
