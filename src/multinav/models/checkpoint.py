"""Checkpoints: the authors' released A-GNN weights, and this project's own model files.

The released file (``weights/original_IterGNN_UAttentionConv.pth``, MIT, see ``weights/NOTICE``)
is a plain state_dict of 230 tensors saved from ``cuda:0`` (ORIGINAL_IMPLEMENTATION.md section
12). :func:`load_original` checks its sha256, renames its keys onto :class:`GraphController`
with :func:`UAttention` layers (K = C_out, BatchNorm), checks that every tensor is present with
the right shape and nothing is left over, and returns the model in eval mode.

Own checkpoints (:func:`save_checkpoint` / :func:`load_checkpoint`) are dicts of plain values
and tensors, readable with ``torch.load(weights_only=True)``, that carry the architecture name,
its :class:`~multinav.params.ModelParams` and the control bounds, so a model is rebuilt from the
file alone.
"""

from __future__ import annotations

import hashlib
import json
import re
from importlib.resources import files
from pathlib import Path
from typing import Any

import torch

from multinav.files import atomic_write
from multinav.models.backbone import GraphController
from multinav.params import ModelParams

ORIGINAL_FILE = "original_IterGNN_UAttentionConv.pth"
SNAPSHOTS = "snapshots"
"""The folder of a training's ``train.snapshot_every`` weights, inside its output folder."""
ORIGINAL_SHA256 = "3fa683bfc579c896f41bd3424bc7c9fede52f6540cb8e936575cac9188df6969"
ORIGINAL_PARAMETERS = 473_846
FORMAT = "multinav.model/1"

# original key fragment -> ours, applied in order
_RENAMES: tuple[tuple[str, str], ...] = (
    (r"^block0\.", "encoder."),
    (r"^block3\.", "decoder."),
    (r"^block1\.", "blocks.0."),
    (r"^block2\.", "blocks.1."),
    (r"\.bn(\d)\.", r".norm\1."),
    (r"\.lin_skip\.", ".lin_root."),
    (r"\.query_bn\.", ".query_norm."),
    (r"\.encoder_layer1\.", ".encoder1."),
    (r"\.encoder_layer2\.", ".encoder2."),
    (r"\.decoder1_layer2\.", ".key_hidden."),
    (r"\.decoder1_layer1\.", ".key_out."),
    (r"\.decoder2_layer2\.", ".value_hidden."),
    (r"\.decoder2_layer1\.", ".value_out."),
    (r"\.bn\.", ".norm."),
)


class CheckpointError(ValueError):
    """A checkpoint that is missing, corrupt, or does not match its model."""


def original_path() -> Path:
    """Path of the released checkpoint shipped inside the package."""
    return Path(str(files("multinav.models").joinpath("weights", ORIGINAL_FILE)))


def checkpoint_file(path: str | Path) -> Path:
    """A checkpoint path; for a folder, its ``best.pt`` (a training run's) or its only ``*.pt``/``*.pth``."""
    path = Path(path)
    if path.is_dir():
        if (path / "best.pt").is_file():
            return path / "best.pt"
        found = sorted(path.glob("*.pt")) + sorted(path.glob("*.pth"))
        if len(found) != 1:
            raise ValueError(f"{path}: expected one checkpoint (*.pt, *.pth), found {len(found)}")
        return found[0]
    if not path.is_file():
        raise ValueError(f"{path}: no such checkpoint")
    return path


def save_bytes(payload: Any, path: Path) -> None:
    """``torch.save`` through a file object: the archive's record names are then fixed
    (``archive/...``), where a path would lend them its file name, and the temporary name of an
    atomic write holds the process id. The same payload gives the same bytes in any process."""
    with Path(path).open("wb") as f:
        torch.save(payload, f)


def sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def rename_original_key(key: str) -> str:
    """Map a key of the released state_dict onto this package's module names."""
    for pattern, repl in _RENAMES:
        key = re.sub(pattern, repl, key)
    return key


def original_architecture(bounds: tuple[float, float] = (1.0, 0.8)) -> GraphController:
    """An untrained ``agnn`` of exactly the released checkpoint's shape."""
    from multinav.models.registry import build_model

    return build_model("original", bounds=bounds)


def _read(path: Path) -> Any:
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many types for corrupt or unsafe files
        first = (str(err).strip().splitlines() or [type(err).__name__])[0][:120]
        raise CheckpointError(
            f"{path}: not a readable weights-only checkpoint ({first}); the file is corrupt or not a "
            f"checkpoint: delete it (rm {path}) and rerun the stage that writes it (for "
            "data/models/ARCH: `dvc repro train@ARCH`, which starts that training afresh)") from None


def _load_into(model: torch.nn.Module, state: dict[str, torch.Tensor], source: str) -> None:
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    wrong = [
        f"{k}: {tuple(state[k].shape)} vs {tuple(v.shape)}"
        for k, v in expected.items()
        if k in state and state[k].shape != v.shape
    ]
    problems = []
    if missing:
        problems.append(f"missing {len(missing)} tensors, e.g. {missing[:3]}")
    if unexpected:
        problems.append(f"{len(unexpected)} unexpected tensors, e.g. {unexpected[:3]}")
    if wrong:
        problems.append(f"{len(wrong)} shape mismatches, e.g. {wrong[:3]}")
    if problems:
        raise CheckpointError(f"{source}: does not match the model: " + "; ".join(problems))
    model.load_state_dict(state)


def load_original(
    path: str | Path | None = None, *, bounds: tuple[float, float] = (1.0, 0.8)
) -> GraphController:
    """The released A-GNN (registry name ``original``), in eval mode, on the CPU."""
    path = Path(path) if path is not None else original_path()
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    digest = sha256(path)
    if digest != ORIGINAL_SHA256:
        raise CheckpointError(f"{path}: sha256 {digest} is not the released {ORIGINAL_SHA256}")
    raw = _read(path)
    state = {rename_original_key(k): v for k, v in raw.items()}
    model = original_architecture(bounds)
    _load_into(model, state, str(path))
    if model.num_parameters() != ORIGINAL_PARAMETERS:  # guards the architecture, not the file
        raise CheckpointError(f"expected {ORIGINAL_PARAMETERS} parameters, got {model.num_parameters()}")
    return model.eval()


# ---------------------------------------------------------------------------- own checkpoints
def save_checkpoint(
    path: str | Path,
    model: GraphController,
    *,
    architecture: str,
    params: ModelParams,
    extra: dict[str, Any] | None = None,
) -> None:
    """Write ``model`` with what is needed to rebuild it; ``extra`` holds plain values or tensors
    (epoch, validation loss, optimiser state, ...), returned by :func:`load_checkpoint`."""
    from multinav.models.registry import TRAINABLE

    if architecture not in TRAINABLE:
        raise ValueError(f"architecture {architecture!r} is not one of {TRAINABLE}")
    payload = {
        "format": FORMAT,
        "architecture": architecture,
        "model_params": params.model_dump(mode="json"),
        "bounds": [float(b) for b in model.bounds.tolist()],
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "extra": extra or {},
    }
    atomic_write(path, lambda tmp: save_bytes(payload, tmp))  # never a half-written checkpoint


def _read_own(path: Path) -> dict[str, Any]:
    """The raw contents of a file :func:`save_checkpoint` wrote; raises on any other file."""
    raw = _read(path)
    if not isinstance(raw, dict) or raw.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a {FORMAT} checkpoint")
    return raw


SHIPPED_EXTRA = ("train_config", "data_hash", "epoch", "val_loss")
"""What a shipped checkpoint keeps of a training checkpoint's ``extra``: the run's identity."""


def ship_checkpoint(source: str | Path, target: str | Path) -> None:
    """Write ``target``: the model of checkpoint ``source`` (weights, architecture, model params,
    bounds) and of its ``extra`` only :data:`SHIPPED_EXTRA`, without what resuming needs
    (optimiser and scheduler state, history). It loads and evaluates exactly as ``source`` does,
    and the same source gives the same bytes."""
    raw = _read_own(Path(source))
    extra = raw.get("extra") or {}
    slim = {**raw, "extra": {key: extra[key] for key in SHIPPED_EXTRA if key in extra}}
    atomic_write(target, lambda tmp: save_bytes(slim, tmp))


def load_checkpoint(path: str | Path) -> tuple[GraphController, dict[str, Any]]:
    """Rebuild a model written by :func:`save_checkpoint`; returns (model in eval mode, metadata
    with ``architecture``, ``model_params``, ``bounds`` and ``extra``)."""
    from multinav.models.registry import build_model

    path = Path(path)
    raw = _read_own(path)
    try:
        params = ModelParams.model_validate_json(json.dumps(raw["model_params"]))
        model = build_model(raw["architecture"], params, bounds=tuple(raw["bounds"]))
    except (KeyError, ValueError) as err:
        raise CheckpointError(f"{path}: bad model description ({err})") from None
    _load_into(model, raw["state_dict"], str(path))
    meta = {k: raw[k] for k in ("architecture", "bounds", "extra")}
    meta["model_params"] = params
    return model.eval(), meta
