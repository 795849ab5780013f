"""reports/README.md: our results beside the paper's, with the figures.

Inputs are the stage outputs: reports/metrics/{arch}.json (evaluate), data/eval/{arch}/*.parquet
(episodes, for the figures), data/models/{arch}/history.json (training), data/labels/summary.json
(labels) and params.yaml (the scale). No wall time enters it (they live in reports/timing/, outside
DVC's outputs), so a rerun of the same params on one machine writes the same bytes.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml

from multinav.evaluation.episodes import episode_states, read_episodes
from multinav.files import write_json
from multinav.params import TRAINABLE_ARCHITECTURES, ModelParams, Params, TrainParams
from multinav.reporting import figures, tables
from multinav.reporting.attention import attention_over_episode
from multinav.reporting.claims import claims_section
from multinav.reporting.failures import failure_breakdown, failure_table
from multinav.reporting.imitation_fit import (
    fit_table,
    obstacle_breakdown,
    proximity_breakdown,
    proximity_table,
    released_across_labels,
    training_batches,
    validation_losses,
)
from multinav.reporting.paper import DISPLAY, REPORT_ORDER, paper_results, scale_anchors
from multinav.reporting.variants import committed_scale, committed_variants, describe_run, scale_metrics, ship_models
from multinav.world.geometry import Footprint


def _load_json(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.exists() else None


def _episode(eval_dir: Path, arch: str, combination: str, index: int):
    path = eval_dir / arch / f"{combination}.parquet"
    if not path.exists():
        return None
    table = read_episodes(path)
    if index >= table.num_rows:
        return None
    targets = np.asarray(table["targets"][index].as_py(), float).reshape(-1, 3)
    obstacles = np.asarray(table["obstacles"][index].as_py(), float).reshape(-1, 3)
    return table["id"][index].as_py(), episode_states(table, index), targets, obstacles


def _scale(params: Params, labels: dict | None, histories: dict[str, dict], metrics: dict[str, dict]) -> str:
    train_traj = sum(c.scenarios for c in params.sample.train)
    lines = [
        f"- training mix: {train_traj} expert trajectories of up to {params.label.steps} steps "
        f"(paper: 20,961 of 120), MPC horizon {params.expert.horizon} (paper: 20), solver `{params.expert.solver}`",
    ]
    if labels and "total" in labels:
        total = labels["total"]
        lines.append(
            f"- labels: {total.get('samples', '?')} samples (paper: 2,515,320); expert reached every goal in "
            f"{total.get('goal_rate', float('nan')):.1%} of its trajectories"
        )
    if histories:
        epochs = ", ".join(f"{a} {len(h['val_loss'])}" for a, h in histories.items())
        lines.append(
            f"- training: at most {params.train.max_epochs} epochs (paper: 500), batch {params.train.batch_size}; "
            f"epochs run: {epochs}"
        )
    episodes = {m.get("episodes") for per in metrics.values() for m in per.values() if isinstance(m, dict)}
    episodes.discard(None)
    if episodes:
        counts = f"{min(episodes)}" if len(episodes) == 1 else f"{min(episodes)}–{max(episodes)}"
        lines.append(
            f"- evaluation: {counts} test scenarios per combination (paper: 4062), "
            f"at most {params.evaluate.max_steps} steps"
        )
    return "\n".join(lines)


TRAIN_DEVIATIONS = ("split", "proximity_weight", "augment", "data_fraction")
"""The ``train`` keys that are options beyond the paper (the others set its scale or optimiser)."""


def _yaml_value(value) -> str:
    """``value`` as params.yaml spells it (``true``, ``null``)."""
    return json.dumps(value) if value is None or isinstance(value, bool) else str(value)


def deviations(params: Params) -> str:
    """The run's options that differ from their defaults (README, Deviations): each model key, with
    the models it applies to, and each ``train`` option (which applies to every model)."""
    faithful = ModelParams().model_dump()
    models: dict[str, list[str]] = {}
    for arch in TRAINABLE_ARCHITECTURES:
        for key, value in params.model_for(arch).model_dump().items():
            if value != faithful[key]:
                models.setdefault(f"`model.{key}: {_yaml_value(value)}`", []).append(DISPLAY[arch])
    lines = [f"- {setting} for {', '.join(archs)}" for setting, archs in models.items()]
    default_train = TrainParams()
    lines += [
        f"- `train.{key}: {_yaml_value(getattr(params.train, key))}` for every model"
        for key in TRAIN_DEVIATIONS
        if getattr(params.train, key) != getattr(default_train, key)
    ]
    if not lines:
        return "- options: every one at its default (README, Deviations)"
    return "\n".join(["- options changed from their defaults (README, Deviations):", *(f"  {x}" for x in lines)])


def _gate_note(scale: dict) -> str:
    """A sentence naming the distance gate each controller's graph ran with on the scale grid, if
    any had one."""
    gates = {}
    for controller, arenas in scale.items():
        gated = sorted({row.get("radius") for rows in arenas.values() for row in rows.values()} - {None})
        gates[controller] = ", ".join(f"{g:g}" for g in gated) + " m" if gated else ""
    if not any(gates.values()):
        return ""
    if all(gates.values()) and len(set(gates.values())) == 1:
        return f" Every model's graph here was gated at {next(iter(gates.values()))} (`scale.radius`)."
    named = "; ".join(f"{tables._controller(c)} at {g}" for c, g in gates.items() if g)
    return f" Graphs gated by distance (`scale.radius`): {named}; the others dense."


def variant_imitation(variants_dir: Path) -> dict[str, dict]:
    """``{variant: its imitation.json}`` for the committed variants that have one, with the
    ``solver`` of its labels where its params file names it."""
    found = {}
    for path in sorted(Path(variants_dir).glob("*/imitation.json")):
        params = path.parent / "params.yaml"
        raw = yaml.safe_load(params.read_text()) if params.is_file() else None
        solver = (raw or {}).get("expert", {}).get("solver")
        found[path.parent.name] = {**json.loads(path.read_text()), "solver": solver}
    return found


def _variants_section(params: Params, metrics: dict, variants_dir: Path) -> list[str]:
    """This run beside the committed variants, model by model."""
    variants = committed_variants(variants_dir)
    if not (variants and metrics):
        return []
    chosen = {"expert": {"solver": params.expert.solver}, "train": {"max_epochs": params.train.max_epochs},
              "architectures": {a: o.model_dump(mode="json") for a, o in params.architectures.items()}}  # fmt: skip
    runs = {"this run": (chosen, metrics), **variants}
    shown = [m for m in REPORT_ORDER if any(m in run for _, run in runs.values())]
    return [
        "\n## This run beside the committed variants and the paper\n",
        "Each variant is a run of another configuration kept in `reports/variants/` "
        "(`multinav variant`). Per model and run: mean success-to-goal over all rows / over the "
        "rows with 3 or more vehicles / mean collisions per metre, each row counting once as in "
        "the paper's tables.\n",
        "\n".join(f"- {name}: {describe_run(raw)}" for name, (raw, _) in runs.items()) + "\n",
        tables.runs_table({name: run for name, (_, run) in runs.items()}, shown),
    ]


def _imitation_sections(params: Params, labels_dir: Path, histories: dict, models_dir: Path, variants_dir: Path,
                        out_dir: Path) -> list[str]:  # fmt: skip
    """Each model's validation loss beside the released checkpoint's, and where the fit differs,
    by distance to the nearest vehicle and obstacle; writes ``out_dir/imitation.json``."""
    from multinav.training.imitation_set import load_imitation_set

    data, labels_hash = load_imitation_set(labels_dir, seed=params.train.seed)
    losses = validation_losses(params, data, models_dir)
    proximity = proximity_breakdown(params, data, models_dir)
    near_obstacles = obstacle_breakdown(params, data, models_dir)
    sections = []
    if losses:
        sections += [
            "\n## Imitation: each model's validation loss beside the released checkpoint's\n",
            "The training objective on this run's validation trajectories (the same samples and "
            "obstacle headings for every model), beside the released weights, which the authors "
            "trained on the paper's 2.5 M samples of their own expert. The loss measures agreement "
            "with our expert on the states our expert visited; closed-loop success also depends on "
            "what a model does in the states it drives itself into, so read this table beside "
            "Table I, not alone. Training batches: each model's BatchNorm counter, saved with its "
            f"weights (this run's batches hold up to {params.train.batch_size:,} samples; the "
            "original's training code used 4,096).\n",
            fit_table(losses, histories, others := variant_imitation(variants_dir),
                      training_batches(params, models_dir)),
            "\n" + released_across_labels(losses, params.expert.solver, others) + "\n",
        ]
        write_json(out_dir / "imitation.json", {"losses": losses, "labels_sha256": labels_hash})
    if proximity:
        sections += [
            "\n### Where the fit differs: error by distance to the nearest vehicle\n",
            "Mean squared error of the steering / pedal label on the same validation vehicles, "
            "grouped by the distance from each vehicle to the nearest other vehicle of its scene "
            "(scenes with one vehicle are left out). Below 5 m the expert's vehicle-avoidance term "
            "acts, so this band is where a model has to have learnt to avoid the others.\n",
            proximity_table(proximity),
            "\n### Response to the other vehicles\n",
            "Mean absolute change of each vehicle's steering / pedal when the vehicle–vehicle edges "
            "are removed (the vehicle then sees only the obstacles), on the same vehicles and bands. "
            "A controller that avoids the others reacts most to the nearest ones; 0 means the other "
            "vehicles are ignored (the MLP has no edges).\n",
            proximity_table(proximity, prefix="response_"),
        ]
    if near_obstacles:
        sections += [
            "\n### Error by distance to the nearest obstacle\n",
            "Mean squared error of the steering / pedal label on the validation split's "
            "single-vehicle scenes with obstacles, grouped by the distance from the vehicle's centre "
            "to the nearest obstacle's edge. A lone vehicle meets no other vehicle, so the near bands "
            "are where the expert's obstacle avoidance (3 m margin) shows in the labels.\n",
            proximity_table(near_obstacles, nearest="nearest obstacle edge"),
        ]
    return sections


def _model_sections(metrics: dict, eval_dir: Path) -> list[str]:
    """Table I, why vehicles fail, the ablations and the A-GNN's step efficiency."""
    sections = ["\n## Table I: the five models\n", tables.table1(metrics)]
    breakdown = failure_breakdown(eval_dir, REPORT_ORDER)
    if breakdown:
        sections += [
            "\n### Why vehicles fail: reached the goal / ever collided\n",
            "Shares of all evaluated vehicles, by vehicle count (every obstacle count pooled). A "
            "vehicle succeeds when it reached its goal and never collided; where a model's reached "
            "share is high and its success low, collisions are what it misses.\n",
            failure_table(breakdown),
        ]
    return sections + [
        "\n## Ablations of U-Attention (supplementary Table II)\n",
        tables.ablation_table(metrics),
        "\n## Step efficiency of the A-GNN\n",
        "Lower bound of the steps needed to run the vehicles one at a time (each run alone, "
        "vehicle–vehicle edges removed) over the steps of the joint run, on episodes where every "
        "vehicle succeeds in both runs.\n",
        tables.step_efficiency_table(metrics),
    ]


def _fidelity_section(original: dict) -> list[str]:
    """The released checkpoint in our evaluator beside the authors' code and the paper; the
    prose's numbers come from ``paper_results.json``."""
    results = paper_results()
    keys = ("v1_o2", "v1_o3", "v1_o4")
    paper = ", ".join(f"{results['table1'][k]['agnn']['success_to_goal']:.3f}" for k in keys)
    both_sides = results["released_on_training_sampler"]
    ours = ", ".join(f"{both_sides['rows'][k]['success_to_goal']:.3f}" for k in keys)
    return [
        "\n## Fidelity: the released checkpoint in our evaluator\n",
        "The authors' released weights, evaluated by this pipeline, beside the authors' own "
        f"inference and metrics code on the same checkpoint "
        f"({results['original_code_on_checkpoint']['scenarios_per_combination']} scenarios per combination, "
        "run on this machine kind) and the paper's column. Test obstacles come from the released "
        "test-set sampler (one side of each route); the paper's lower one-vehicle rows with "
        f"obstacles ({paper}) are what the training sampler (both sides) gives: "
        f"{ours} on {both_sides['scenarios_per_combination']} scenarios each.\n",
        tables.fidelity_table(original),
    ]


def _scale_section(metrics_dir: Path, variants_dir: Path) -> list[str]:
    """The scale grid, 8 to 50 vehicles, with the committed variants' columns and the anchors."""
    scale = scale_metrics(metrics_dir / "scale") | committed_scale(variants_dir)
    if not scale:
        return []
    anchors = scale_anchors()
    return [
        "\n## Beyond the paper: 8 to 50 vehicles\n",
        "The scale grid (`sample_scale`, `scale@{arch}`): the collision-prone placement without a "
        "scene shift in a start square of the same size at every count (`scale.fixed`), and in an "
        "arena whose lengths grow with √(N / N0), the density N0 vehicles have at its base lengths "
        "(`scale.growing`); the table gives each row's start square and step budget "
        "(`multinav.world.arena`: 100 · ⌈1 + L / 30 m⌉ for a square of side L). "
        "Per controller: success-to-goal / share of episodes where every "
        "vehicle succeeds / collisions per metre. A column '+ safety filter' is the same controller "
        "behind the run-time safety filter (`scale.safety_filter`: each vehicle's control held "
        "and looked ahead, replaced where it would lose clearance); the controller alone keeps its "
        "own column; '(aids)' adds the filter's speed cap and goal horizon (`max_speed`, "
        "`goal_horizon`, as the variant's `params_aids.yaml` sets them). A column naming a "
        "variant is that committed variant's model "
        f"(`reports/variants/NAME/metrics/scale/`).{_gate_note(scale)} Published columns: {anchors['source']}.\n",
        tables.scale_table(scale, anchors),
    ]


def _figures_section(params: Params, eval_dir: Path, models_dir: Path, histories: dict, figs: Path) -> list[str]:
    """Every model on one scenario, a GIF of the A-GNN, its attention over time, the loss curves."""
    from multinav.models.policy import Policy

    cfg, footprint = params.report, Footprint.from_params(params.world)
    lines = ["\n## Figures\n"]
    trained = [a for a in REPORT_ORDER if a != "pursuit" and (eval_dir / a).exists()]
    panels, scene_id = {}, None
    for arch in trained:
        ep = _episode(eval_dir, arch, cfg.figure_combination, cfg.figure_index)
        if ep is not None:
            scene_id = ep[0]
            panels[DISPLAY.get(arch, arch)] = ep[1:]
    if panels:
        figures.trajectory_comparison(panels, footprint, figs / "trajectories.png", f"scenario {scene_id}")
        lines.append(f"Every model on test scenario `{scene_id}`; red dots mark states in collision.\n\n"
                     "![trajectories](figures/trajectories.png)\n")  # fmt: skip
    gif_arch = next((a for a in ("agnn", "original") if a in trained), None)
    if gif_arch:
        ep = _episode(eval_dir, gif_arch, cfg.figure_combination, cfg.figure_index)
        if ep is not None:
            figures.episode_gif(*ep[1:], footprint, figs / "episode.gif", title=f"{DISPLAY[gif_arch]}: {ep[0]}",
                                every=cfg.gif_every)  # fmt: skip
            lines.append(f"One episode of the {DISPLAY[gif_arch]}:\n\n![episode](figures/episode.gif)\n")
        ep = _episode(eval_dir, gif_arch, cfg.attention_combination, cfg.attention_index)
        source = "original" if gif_arch == "original" else models_dir / gif_arch / "best.pt"
        if ep is not None and (gif_arch == "original" or Path(source).exists()):
            scene, states, targets, obstacles = ep
            logits = attention_over_episode(Policy.load(source), states, targets, obstacles)
            times = np.linspace(0, len(states) - 1, 4).round().astype(int).tolist()
            figures.attention_heatmaps(states, targets, obstacles, logits, footprint, figs / "attention.png", times)
            lines.append(f"Attention logits of the {DISPLAY[gif_arch]} (mean over its four graph layers) on `{scene}`: "
                         "row i, column j is how much vehicle i attends to vehicle or obstacle j; darker is lower.\n\n"
                         "![attention](figures/attention.png)\n")  # fmt: skip
    for arch in histories:
        curve = models_dir / arch / "loss_curve.png"
        if curve.exists():
            (figs / f"loss_{arch}.png").write_bytes(curve.read_bytes())
    if histories:
        lines.append("Training curves: " + ", ".join(f"[{a}](figures/loss_{a}.png)" for a in histories) + "\n")
    return lines


def build_report(
    params: Params,
    metrics_dir: Path,
    eval_dir: Path,
    models_dir: Path,
    labels_dir: Path,
    out_dir: Path,
    variants_dir: Path = Path("reports/variants"),
) -> Path:
    """Write ``out_dir/README.md``, ``out_dir/imitation.json`` (the validation losses) and
    ``out_dir/models/`` (:func:`ship_models`) when there are models, and ``out_dir/figures/``;
    returns the README path. The README is its sections in order, each from its builder."""
    from multinav.evaluation.controllers import controller_names

    figs = out_dir / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    controllers = set(controller_names())
    metrics = {p.stem: json.loads(p.read_text()) for p in sorted(metrics_dir.glob("*.json")) if p.stem in controllers}
    histories = {p.parent.name: json.loads(p.read_text()) for p in sorted(models_dir.glob("*/history.json"))}
    labels = _load_json(labels_dir / "summary.json")
    sections = [
        "# multinav: results beside the paper\n",
        "Generated by `dvc repro` (stage `report`); every number below was measured by this "
        "pipeline at the scale listed here, and each cell reads **ours / paper**. Rows marked * "
        "are combinations the paper's training mix never contained. The best of our models in a "
        "row is in bold.\n",
        "## Scale of this run\n",
        _scale(params, labels, histories, metrics),
        deviations(params),
        "\n## The paper's claims, checked on this run\n",
        claims_section(metrics),
        *_variants_section(params, metrics, variants_dir),
    ]
    if labels and any(models_dir.glob("*/best.pt")):
        sections += _imitation_sections(params, labels_dir, histories, models_dir, variants_dir, out_dir)
    ship_models(models_dir, out_dir / "models")
    sections += _model_sections(metrics, eval_dir)
    if "original" in metrics:
        sections += _fidelity_section(metrics["original"])
    sections += [
        *_scale_section(metrics_dir, variants_dir),
        "\n## Runtime per control step\n",
        "The stage `runtime` measures it and writes [timing/runtime.md](timing/runtime.md), outside this "
        "report: wall times differ from run to run, and this report is the same bytes on every run.\n",
        *_figures_section(params, eval_dir, models_dir, histories, figs),
        f"\n_Paper numbers: {paper_results()['source']}._\n",
    ]
    readme = out_dir / "README.md"
    readme.write_text("\n".join(sections))
    return readme
