"""The run's weights shipped in git (``reports/models/{arch}.pt``): slim, stable, and evaluated
exactly as the training checkpoint they come from; the committed ones match the committed run."""

import json
from pathlib import Path

import pytest
import torch
import yaml
from default_params import default_params_raw
from synthetic_labels import synthetic_set

from multinav.cli import main
from multinav.data.scenario_sets import draw_split, scenarios_to_table, write_scenarios
from multinav.models.checkpoint import SHIPPED_EXTRA, CheckpointError, load_checkpoint, ship_checkpoint
from multinav.params import Combination, LayoutParams, load_params, parse_params
from multinav.reporting.document import ship_models
from multinav.reporting.variants import save_variant

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A two-epoch MLP trained by the training code, and its params file."""
    from multinav.training.run import run_training

    root = tmp_path_factory.mktemp("shipped")
    raw = default_params_raw(root)
    raw["train"] = {"max_epochs": 2, "batch_size": 32, "seed": 3}
    raw["model"] = {"hidden": 8}
    raw["evaluate"] = {"max_steps": 30, "batch_size": 4, "scenarios_per_combination": 3}
    (root / "params.yaml").write_text(yaml.safe_dump(raw))
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{root / 'm.db'}")
        run_training("mlp", parse_params(raw), synthetic_set(n_trajectories=12, steps=6), "labels-x",
                     root / "models" / "mlp", log=lambda _: None)  # fmt: skip
    return root


def test_a_shipped_checkpoint_keeps_the_model_and_the_runs_identity_only(trained, tmp_path):
    best = trained / "models" / "mlp" / "best.pt"
    (shipped,) = ship_models(trained / "models", tmp_path / "models")
    assert shipped == tmp_path / "models" / "mlp.pt"
    raw, slim = (torch.load(p, weights_only=True) for p in (best, shipped))
    assert "optimizer_state" in raw["extra"] and set(slim["extra"]) == set(SHIPPED_EXTRA)
    assert slim["extra"]["data_hash"] == "labels-x" and slim["extra"]["train_config"] == raw["extra"]["train_config"]
    assert shipped.stat().st_size < best.stat().st_size
    for key in ("format", "architecture", "model_params", "bounds"):
        assert slim[key] == raw[key]
    assert slim["state_dict"].keys() == raw["state_dict"].keys()
    assert all(torch.equal(slim["state_dict"][k], raw["state_dict"][k]) for k in raw["state_dict"])
    first = shipped.read_bytes()
    ship_checkpoint(best, shipped)
    assert shipped.read_bytes() == first  # a rerun of the report leaves git clean
    model, meta = load_checkpoint(shipped)
    assert meta["architecture"] == "mlp" and meta["extra"]["epoch"] == raw["extra"]["epoch"]
    torch.save({"format": "other"}, tmp_path / "x.pt")
    with pytest.raises(CheckpointError, match="not a multinav.model/1 checkpoint"):
        ship_checkpoint(tmp_path / "x.pt", tmp_path / "y.pt")


def test_multinav_evaluate_on_the_shipped_file_gives_the_training_checkpoints_metrics(trained, tmp_path):
    (shipped,) = ship_models(trained / "models", tmp_path / "models")
    combos = [Combination(vehicles=v, obstacles=o, scenarios=3) for v, o in [(1, 1), (2, 0)]]
    table = scenarios_to_table("test", draw_split("test", combos, 0, LayoutParams()))
    write_scenarios(table, tmp_path / "test.parquet")
    outputs = {}
    for name, model in (("best", trained / "models" / "mlp" / "best.pt"), ("shipped", shipped)):
        code = main(["evaluate", str(model), "--params", str(trained / "params.yaml"),
                     "--scenarios", str(tmp_path / "test.parquet"), "--metrics", str(tmp_path / f"{name}.json")])
        assert code == 0
        outputs[name] = (tmp_path / f"{name}.json").read_bytes()
    assert outputs["shipped"] == outputs["best"]
    assert set(json.loads(outputs["best"])) == {"v1_o1", "v2_o0"}


def _assert_ships_the_run(shipped: list[Path], metrics_dir: Path, params, labels: str | None) -> None:
    """Every trained architecture with metrics in ``metrics_dir`` is shipped, each file slim and
    carrying the run's label hash, train block and model settings."""
    from multinav.params import TRAINABLE_ARCHITECTURES, TrainParams
    from multinav.training.loop import RESUMABLE_KEYS

    # what a checkpoint records of the run's identity: the keys a run resumes across (max_epochs,
    # snapshot_every) are at whatever value the run had when it saved these weights
    wanted = params.train.model_dump(mode="json", exclude=set(RESUMABLE_KEYS))
    defaults = TrainParams().model_dump(mode="json")

    evaluated = {p.stem for p in metrics_dir.glob("*.json")} & set(TRAINABLE_ARCHITECTURES)
    assert {p.stem for p in shipped} == evaluated
    for path in shipped:
        _, meta = load_checkpoint(path)
        assert set(meta["extra"]) == set(SHIPPED_EXTRA), path
        assert labels is None or meta["extra"]["data_hash"] == labels, path
        assert meta["model_params"] == params.model_for(path.stem), path
        saved = {k: v for k, v in meta["extra"]["train_config"].items() if k not in RESUMABLE_KEYS}
        assert saved == {k: v for k, v in wanted.items() if k in saved}, path
        # keys that came after the training (train.init) are at the value that changes nothing
        assert all(wanted[k] == defaults[k] for k in set(wanted) - set(saved)), path


def test_the_committed_shipped_models_are_the_committed_runs():
    # Every shipped file loads and carries the committed run's label hash (reports/imitation.json)
    # and its params (params.yaml's train block and the architecture's model settings); once any
    # is shipped, every trained architecture of reports/metrics is.
    shipped = sorted((REPO / "reports" / "models").glob("*.pt"))
    if not shipped:
        return  # the committed run predates shipping (the relabel of issue 14 brings it)
    labels = json.loads((REPO / "reports" / "imitation.json").read_text())["labels_sha256"]
    _assert_ships_the_run(shipped, REPO / "reports" / "metrics", load_params(REPO / "params.yaml"), labels)


def test_the_committed_variants_shipped_models_are_their_runs():
    # A variant that ships weights (reports/variants/{name}/models/{arch}.pt) ships them for every
    # trained architecture it has metrics for, each with the variant's label hash and params; a
    # variant trained on mined samples too carries the hash of labels and samples together
    from multinav.training.mined import combined_hash

    for folder in sorted((REPO / "reports" / "variants").glob("*/models")):
        variant = folder.parent
        shipped = sorted(folder.glob("*.pt"))
        assert shipped, variant.name
        if (variant / "imitation.json").is_file():
            imitation = json.loads((variant / "imitation.json").read_text())
            labels = combined_hash(imitation["labels_sha256"], imitation.get("mined_sha256", ""))
        else:  # no report stage ran for it (a study point): its training record, and no label hash to check
            assert (variant / "training.json").is_file(), variant.name
            labels = None
        _assert_ships_the_run(shipped, variant / "metrics", load_params(variant / "params.yaml"), labels)


def test_multinav_variant_ships_the_runs_weights_beside_its_metrics(trained, tmp_path):
    metrics = tmp_path / "metrics"
    metrics.mkdir()
    (metrics / "mlp.json").write_text(json.dumps({"v1_o1": {"success_to_goal": 0.5, "collision_rate": 0.01}}))
    (tmp_path / "dvc.yaml").write_text("stages: {}\n")
    with pytest.raises(ValueError, match="no trained models"):
        save_variant("v", trained / "params.yaml", metrics, root=tmp_path, models=tmp_path / "metrics")
    assert not (tmp_path / "reports").exists()
    out = save_variant("v", trained / "params.yaml", metrics, root=tmp_path, models=trained / "models")
    (expected,) = ship_models(trained / "models", tmp_path / "direct")
    assert (out / "models" / "mlp.pt").read_bytes() == expected.read_bytes()
