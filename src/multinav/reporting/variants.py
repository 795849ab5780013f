"""Variants: committed results of configurations other than the main run's (``multinav variant``).

The main run is what ``params.yaml`` and ``dvc.lock`` describe; its metrics are
``reports/metrics/`` and ``reports/summary/``. A variant (edge geometry, mining, the previous
labels) is a run of another configuration whose results are kept beside it:

    reports/variants/{name}/params.yaml         the params that produced it
    reports/variants/{name}/metrics/{arch}.json  per combination, as reports/metrics/
    reports/variants/{name}/metrics/scale/*.json the scale grid, as reports/metrics/scale/ (when run)
    reports/variants/{name}/metrics/curve/*.json success along a training, as reports/metrics/curve/
    reports/variants/{name}/summary/{arch}.json  the means over the rows, as reports/summary/
    reports/variants/{name}/imitation.json       its validation losses, as reports/imitation.json
    reports/variants/{name}/models/{arch}.pt     its weights, as reports/models (when given)
    reports/variants/{name}/params_{label}.yaml  an alternate params file of the same weights (when given)
    reports/variants/{name}/README.md            what it is and how to rerun it, generated from the above

Each ``summary`` folder is listed among dvc.yaml's top-level ``metrics``, so ``dvc metrics show``,
``dvc metrics diff`` and ``dvc exp show`` put every variant beside the main run.
"""

from __future__ import annotations

import json
import re
import shutil
import sys
from pathlib import Path

import yaml

from multinav.evaluation.metrics import headline
from multinav.files import METRIC_DIGITS, atomic_write, write_json
from multinav.params.stages import EXECUTION_KEYS
from multinav.world.combinations import combination_counts, combination_key

VARIANTS = Path("reports/variants")
NAME = re.compile(r"^[a-z0-9][a-z0-9_]*$")


def per_combination_metrics(metrics_dir: Path) -> dict[str, dict]:
    """``{controller: metrics}`` of every per-combination metrics JSON in ``metrics_dir`` (files
    whose keys are all ``v{N}_o{M}``; runtime and label timing files are left out)."""
    found = {}
    for path in sorted(Path(metrics_dir).glob("*.json")):
        content = json.loads(path.read_text())
        if not isinstance(content, dict) or not content:
            continue
        try:
            for key in content:
                combination_counts(key)
        except ValueError:
            continue
        found[path.stem] = content
    return found


def register(dvc_yaml: Path, entry: str) -> bool:
    """Add ``entry`` to the top-level ``metrics`` list of ``dvc_yaml`` (kept last in the file);
    False if it is listed already. The file is checked to parse with the entry before it is
    replaced."""
    text = dvc_yaml.read_text()
    listed = yaml.safe_load(text).get("metrics") or []
    if entry in listed:
        return False
    lines = text.rstrip("\n").splitlines()
    start = next((i for i, line in enumerate(lines) if line.startswith("metrics:")), None)
    if start is not None:
        if any(line.strip() and not line.lstrip().startswith(("- ", "#")) for line in lines[start + 1 :]):
            raise ValueError(f"{dvc_yaml}: the top-level metrics list must come last to add {entry}")
        new = text.rstrip("\n") + f"\n  - {entry}\n"
    else:
        head = "metrics:   # committed variants (multinav variant), beside the main run in `dvc metrics show`"
        new = text.rstrip("\n") + f"\n\n{head}\n  - {entry}\n"
    if entry not in (yaml.safe_load(new).get("metrics") or []):
        raise ValueError(f"{dvc_yaml}: could not add {entry} to its metrics")
    atomic_write(dvc_yaml, lambda tmp: tmp.write_text(new))
    return True


def save_variant(
    name: str, params_file: Path, metrics_dir: Path, root: Path = Path("."), imitation: Path | None = None,
    models: Path | None = None, labels: Path | None = None, alternates: dict[str, Path] | None = None,
    baseline: Path | None = Path("params.yaml"),
) -> Path:
    """Copy a run's params and per-combination metrics into ``reports/variants/{name}/``, write
    each controller's summary (:func:`multinav.evaluation.metrics.headline`), copy its
    ``imitation`` file (the report's validation losses) and ship the ``models`` folder's weights
    (``models/{arch}/best.pt``, :func:`ship_models`) when given, keep the scale grid's files of
    ``metrics_dir/scale/`` that hold results and the training curves of ``metrics_dir/curve/``
    (the ``curve`` stage's snapshots, when it evaluated any), and list the summary folder in dvc.yaml. With
    ``models``, ``training.json`` records what each training cost (:func:`training_budget`, the
    label set's size from ``labels``' summary). ``alternates`` (label: params file) are kept as
    ``params_{label}.yaml``. ``README.md`` is generated last (:func:`variant_readme`, its params
    against ``baseline``'s). A ``ValueError`` names bad input before anything is written."""
    if not NAME.match(name):
        raise ValueError(f"{name!r}: a variant's name is lower-case letters, digits and underscores")
    if not Path(params_file).is_file():
        raise ValueError(f"{params_file}: no such params file")
    metrics = per_combination_metrics(metrics_dir) if Path(metrics_dir).is_dir() else {}
    if not metrics:
        raise ValueError(f"{metrics_dir}: no per-combination metrics files")
    scale = scale_metrics(Path(metrics_dir) / "scale")
    curves = training_curves(Path(metrics_dir) / "curve")
    if imitation is not None and "losses" not in json.loads(Path(imitation).read_text()):
        raise ValueError(f"{imitation}: not the report's imitation.json (no losses)")
    if models is not None and not any(Path(models).glob("*/best.pt")):
        raise ValueError(f"{models}: no trained models ({{arch}}/best.pt)")
    if labels is not None and not (Path(labels) / "summary.json").is_file():
        raise ValueError(f"{labels}: no label summary (summary.json)")
    for label, path in (alternates or {}).items():
        if not NAME.match(label) or not Path(path).is_file():
            raise ValueError(f"{label}={path}: an alternate is a lower-case label and a params file")
    out = root / VARIANTS / name
    atomic_write(out / "params.yaml", lambda tmp: shutil.copyfile(params_file, tmp))
    if imitation is not None:
        atomic_write(out / "imitation.json", lambda tmp: shutil.copyfile(imitation, tmp))
    for controller, rows in metrics.items():
        write_json(out / "metrics" / f"{controller}.json", rows, METRIC_DIGITS)
        write_json(out / "summary" / f"{controller}.json", headline(rows), METRIC_DIGITS)
    for controller, arenas in scale.items():
        write_json(out / "metrics" / "scale" / f"{controller}.json", arenas, METRIC_DIGITS)
    for controller, snapshots in curves.items():
        write_json(out / "metrics" / "curve" / f"{controller}.json", snapshots, METRIC_DIGITS)
    if models is not None:
        ship_models(Path(models), out / "models")
        seed = yaml.safe_load(Path(params_file).read_text())["train"]["seed"]
        write_json(out / "training.json", training_budget(Path(models), labels, seed), METRIC_DIGITS)
    for label, path in (alternates or {}).items():
        if Path(path).resolve() != (out / f"params_{label}.yaml").resolve():
            atomic_write(out / f"params_{label}.yaml", lambda tmp, path=path: shutil.copyfile(path, tmp))
    register(root / "dvc.yaml", str(VARIANTS / name / "summary"))
    base = yaml.safe_load(Path(baseline).read_text()) if baseline and Path(baseline).is_file() else None
    atomic_write(out / "README.md", lambda tmp: tmp.write_text(variant_readme(out, base)))
    return out


def _grid(value: object) -> object:
    """A combination grid as params spell it today (``{v{N}_o{M}: count}``), from the older list of
    ``{vehicles, obstacles, scenarios}``; anything else unchanged."""
    if isinstance(value, list) and value and all(isinstance(c, dict) and "scenarios" in c for c in value):
        return {combination_key(c["vehicles"], c["obstacles"]): c["scenarios"] for c in value}
    return value


def _leaves(tree: dict, path: str = "") -> dict[str, object]:
    """``{dotted key: value}`` of every leaf of a params mapping (an empty mapping has none)."""
    found = {}
    for key, value in tree.items():
        dotted, value = f"{path}.{key}" if path else str(key), _grid(value)
        found |= _leaves(value, dotted) if isinstance(value, dict) else {dotted: value}
    return found


GRIDS = ("sample.train.", "sample.test.")
"""The combination grids: a combination only the baseline's grid holds is one the variant left out."""
REMOVED = object()
"""The value :func:`params_changes` gives a combination the variant's grid dropped."""


def params_changes(params: dict, baseline: dict) -> dict[str, tuple[object, object]]:
    """``{dotted key: (this value, the baseline's)}`` for the keys these params state with another
    value than the baseline, or that only they state (``profile``, a note, and the
    :data:`~multinav.params.stages.EXECUTION_KEYS`, which change no result, left out). A key only
    the baseline states is left out (a variant saved before the key existed ran without it), but
    for a combination of a grid (:data:`GRIDS`), which the variant dropped: its value is
    :data:`REMOVED`."""
    mine, theirs = _leaves(params), _leaves(baseline)
    ignored = {"profile", *EXECUTION_KEYS}
    dropped = {k for k in theirs if k not in mine and k.startswith(GRIDS)}
    return {k: (mine.get(k, REMOVED), theirs.get(k)) for k in sorted({*mine, *dropped})
            if k not in ignored and (k in dropped or mine[k] != theirs.get(k, object()))}  # fmt: skip


def _override(key: str, value: object) -> str:
    """The ``dvc exp run -S`` override that sets ``key`` to ``value`` (Hydra's ``~key`` removes it)."""
    return f"-S '~{key}'" if value is REMOVED else f"-S '{key}={json.dumps(value)}'"


def variant_readme(folder: Path, baseline: dict | None = None) -> str:
    """A variant's README from its own files: what it ran, its params against ``baseline`` (the
    committed run's) as the ``dvc exp run`` that reruns it, its summaries, its training record,
    and the files it holds."""
    folder = Path(folder)
    name, params = folder.name, yaml.safe_load((folder / "params.yaml").read_text())
    lines = [f"# Variant `{name}`", "",
             "Generated by `multinav variant` from this folder's files (edit those, or rerun the command).", ""]
    if {"expert", "train"} <= set(params):
        lines += [f"What it ran: {describe_run(params)}.", ""]
    if baseline is not None:
        changes = params_changes(params, baseline)
        if changes:
            sets = " ".join(_override(k, v) for k, (v, _) in changes.items() if v is not None)
            lines += ["Its params against the committed run's (`params.yaml` at the root):", "",
                      "| key | here | committed run |", "|---|---|---|",
                      *[f"| `{k}` | {'removed' if v is REMOVED else f'`{json.dumps(v)}`'} | "
                        f"{'–' if b is None else f'`{json.dumps(b)}`'} |" for k, (v, b) in changes.items()], "",
                      f"Rerun as a DVC experiment: `dvc exp run {sets}`.", ""]  # fmt: skip
    summaries = {p.stem: json.loads(p.read_text()) for p in sorted((folder / "summary").glob("*.json"))}
    if summaries:
        lines += ["| controller | rows | success | success 3+ | all succeed | collisions per m |",
                  "|---|---:|---:|---:|---:|---:|"]  # fmt: skip
        for arch, m in summaries.items():
            cells = [f"{m[k]:.3f}" if m.get(k) is not None else "–"
                     for k in ("success", "success_3plus", "all_success")]  # fmt: skip
            rate = "–" if m.get("collisions_per_m") is None else f"{m['collisions_per_m']:.2e}"
            lines.append(f"| {arch} | {m.get('rows', '–')} | {' | '.join(cells)} | {rate} |")
        lines.append("")
    record = folder / "training.json"
    if record.is_file():
        budget = json.loads(record.read_text())
        labels = budget.get("labels", {})
        if labels:
            lines += [f"Labels: {labels['samples']:,} samples from {labels['trajectories']:,} trajectories.", ""]
        for arch, run in budget.get("architectures", {}).items():
            passes = f", {run['sample_passes']:,} sample passes" if run.get("sample_passes") else ""
            wall = f", {run['seconds'] / 60:.0f} min" if run.get("seconds") else ""
            lines.append(f"- `{arch}`: {run['epochs']} epochs (best {run['best_epoch']}, validation loss "
                         f"{run['best_val_loss']:.4f}){passes}{wall}.")
        lines.append("")
        copy = budget.get("init", {})
        if copy.get("same_weights_as"):
            lines += [f"It started from `{copy['as_run']}`, a copy of `{copy['same_weights_as']}` (the same "
                      "weights) since gone: to rerun it, set `train.init` to the latter.", ""]
    held = [f"`{p.relative_to(folder)}`" for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != "README.md"]  # fmt: skip
    lines += ["Files: " + ", ".join(held) + ".", ""]
    models = sorted((folder / "models").glob("*.pt"))
    if models:
        lines += [f"Evaluate its weights: `multinav evaluate {VARIANTS / name / 'models' / models[0].name} "
                  f"--params {VARIANTS / name / 'params.yaml'}`.", ""]
    return "\n".join(lines)


def training_budget(models_dir: Path, labels: Path | None = None, seed: int = 0) -> dict:
    """What the trainings in ``models_dir`` consumed: the label set (samples and trajectories, i.e.
    distinct scenes, from ``labels/summary.json``, and how its samples sit in the released
    checkpoint's BatchNorm layers, :func:`~multinav.reporting.gap_batchnorm.labels_batchnorm` with
    the training ``seed``) and per architecture the epochs run, the
    training samples, the sample passes (epochs x training samples), the best epoch and
    validation loss, and the wall time and run id of its MLflow run. The run is looked up in this
    repository's store and in the store of the repository that holds ``models_dir`` (an
    experiment's worktree); a training whose run neither holds is said on stderr."""
    import mlflow

    from multinav import tracking
    from multinav.models.checkpoint import load_checkpoint
    from multinav.reporting.gap_batchnorm import labels_batchnorm
    from multinav.training.resume import read_run_id

    stores = dict.fromkeys([tracking.tracking_uri(), tracking.repository_store(Path(models_dir).resolve())])
    clients = [mlflow.MlflowClient(tracking_uri=uri) for uri in stores]
    budget: dict = {}
    if labels is not None:
        total = json.loads((Path(labels) / "summary.json").read_text())["total"]
        budget["labels"] = {"samples": total["samples"], "trajectories": total["trajectories"],
                            "batchnorm": labels_batchnorm(labels, seed)}
    for last in sorted(Path(models_dir).glob("*/last.pt")):
        extra = load_checkpoint(last)[1]["extra"]
        row = {"epochs": extra["epoch"], "best_epoch": extra["best_epoch"], "best_val_loss": extra["best_val_loss"]}
        run_id, run = read_run_id(last.parent, extra), None
        for client in clients if run_id else ():
            try:
                run = client.get_run(run_id)
                break
            except mlflow.exceptions.MlflowException:
                continue
        if run is None:
            print(f"{last.parent.name}: no MLflow run {run_id or '(none recorded)'} in {', '.join(stores)}: "
                  "training.json leaves out its sample passes and wall time", file=sys.stderr)
        else:
            samples = int(run.data.params["data.samples_train"])
            row.update(samples_train=samples, sample_passes=samples * extra["epoch"], mlflow_run_id=run_id,
                       seconds=(run.info.end_time - run.info.start_time) / 1e3 if run.info.end_time else None)
        budget.setdefault("architectures", {})[last.parent.name] = row
    return budget


def ship_models(models_dir: Path, out_dir: Path) -> list[Path]:
    """``out_dir/{arch}.pt`` for every ``models_dir/{arch}/best.pt``: the run's weights without the
    resuming state (:func:`~multinav.models.checkpoint.ship_checkpoint`), small enough for git;
    ``multinav evaluate out_dir/{arch}.pt`` reproduces the run's metrics without retraining."""
    from multinav.models.checkpoint import ship_checkpoint

    out_dir.mkdir(parents=True, exist_ok=True)
    shipped = []
    for best in sorted(models_dir.glob("*/best.pt")):
        shipped.append(out_dir / f"{best.parent.name}.pt")
        ship_checkpoint(best, shipped[-1])
    return shipped


def scale_metrics(scale_dir: Path) -> dict[str, dict]:
    """``{controller: {arena: {v{N}_o{M}: summary}}}`` of the scale grid's files in ``scale_dir``
    that hold results (``scale@{arch}`` writes ``{}`` for a controller it skips); a file of another
    shape is an error naming it."""
    found = {}
    for path in sorted(Path(scale_dir).glob("*.json")):
        content = json.loads(path.read_text())
        try:
            for rows in content.values():
                for key in rows:
                    combination_counts(key)
        except (AttributeError, ValueError):
            raise ValueError(f"{path}: not a scale grid's metrics ({{arena: {{v{{N}}_o{{M}}: ...}}}})") from None
        if content:
            found[path.stem] = content
    return found


def training_curves(curve_dir: Path) -> dict[str, dict]:
    """``{arch: {snapshot: entry}}`` of the ``curve`` stage's files in ``curve_dir`` that hold
    snapshots; a file whose entries lack an epoch, sample passes or success is an error naming it."""
    found = {}
    for path in sorted(Path(curve_dir).glob("*.json")):
        content = json.loads(path.read_text())
        if not isinstance(content, dict) or not all(
                isinstance(e, dict) and {"epoch", "sample_passes", "success"} <= set(e) for e in content.values()):
            raise ValueError(f"{path}: not a training curve ({{snapshot: {{epoch, sample_passes, success, ...}}}})")
        if content:
            found[path.stem] = content
    return found


def committed_scale(variants_dir: Path = VARIANTS) -> dict[str, dict]:
    """``{variant/controller: its scale grid}`` of every committed variant that ran the grid."""
    return {f"{folder.parent.parent.name}/{controller}": arenas
            for folder in sorted(Path(variants_dir).glob("*/metrics/scale"))
            for controller, arenas in scale_metrics(folder).items()}  # fmt: skip


def committed_variants(variants_dir: Path = VARIANTS) -> dict[str, tuple[dict, dict[str, dict]]]:
    """``{name: (its params as a mapping, its per-combination metrics)}`` of every committed
    variant under ``variants_dir`` with a params file and metrics, in name order."""
    found = {}
    for params in sorted(Path(variants_dir).glob("*/params.yaml")):
        metrics = per_combination_metrics(params.parent / "metrics")
        if metrics:
            found[params.parent.name] = (yaml.safe_load(params.read_text()), metrics)
    return found


def describe_run(params: dict) -> str:
    """What a run's params chose, in one line: the expert that labelled, the targets when they are
    not its labels (``train.teacher``), its collision-mining rounds (``mine``), the epochs, and
    every per-architecture option (``architectures``), grouped by option."""
    options: dict[str, list[str]] = {}
    for arch, overrides in (params.get("architectures") or {}).items():
        for key, value in (overrides or {}).items():
            if value is not None:
                options.setdefault(f"`{key}: {json.dumps(value)}`", []).append(arch)
    chosen = "; ".join(f"{option} for {', '.join(archs)}" for option, archs in options.items())
    teacher = params["train"].get("teacher", "expert")
    who = {"original": "the released checkpoint's"}.get(teacher, f"the `{teacher}` teacher's")
    targets = "" if teacher == "expert" else f"trained on {who} controls at those states, "
    mine = params.get("mine") or {}
    if mine.get("enabled"):
        rounds = mine.get("rounds", 1)
        where = ", ".join(mine.get("combinations") or []) or "the training combinations"
        arena = f" in the {mine['arena']} arena" if mine.get("arena") else ""
        targets += (f"plus {rounds} collision-mining round{'s' if rounds != 1 else ''} on {where}{arena} for "
                    f"{', '.join(mine.get('architectures') or [])}, ")  # fmt: skip
    return (f"labels by `{params['expert']['solver']}`, {targets}at most {params['train']['max_epochs']} epochs, "
            + (chosen or "every model as published"))  # fmt: skip
