"""Training loop: the loss falls, a tiny set is fitted, resume continues exactly, checkpoints
are checked, the split is by trajectory."""

import numpy as np
import pytest
import torch
from synthetic_labels import synthetic_set

from multinav.models.registry import TRAINABLE, build_model
from multinav.params import ModelParams, TrainParams
from multinav.training.dataset import ImitationSet
from multinav.training.loop import evaluate_loss, pick_device, train_model
from multinav.training.resume import CheckpointError, load_training_checkpoint

SMALL = ModelParams(hidden=16)


def cfg(**kw) -> TrainParams:
    base = dict(max_epochs=6, batch_size=32, lr=0.01, lr_patience=15, early_stop=50, seed=0)
    return TrainParams(**{**base, **kw})


def _train(arch, tmp_path, data, **kw):
    torch.manual_seed(0)
    model = build_model(arch, SMALL)
    train, val = data.split(0.25, seed=0)
    return model, train_model(
        model, train, val, cfg(**kw), tmp_path, arch=arch, model_params=SMALL,
        data_hash="synthetic", log=lambda _: None,
    )  # fmt: skip


@pytest.mark.parametrize("arch", TRAINABLE)
def test_every_architecture_learns(arch, tmp_path):
    data = synthetic_set()
    _, state = _train(arch, tmp_path, data)
    losses = state.history["train_loss"]
    assert len(losses) == 6
    assert losses[-1] < 0.7 * losses[0], losses
    assert (tmp_path / "best.pt").exists() and (tmp_path / "last.pt").exists()


def test_overfits_a_handful_of_samples(tmp_path):
    data = synthetic_set(n_trajectories=4, steps=2, seed=3)
    torch.manual_seed(0)
    model = build_model("agnn", ModelParams(hidden=32, norm="none"))
    config = cfg(max_epochs=250, batch_size=8, lr=3e-3, weight_decay=0.0, obstacle_weight=0.0)
    train_model(model, data, data, config, tmp_path, arch="agnn", model_params=SMALL, data_hash="x",
                log=lambda _: None)  # fmt: skip
    model.eval()
    assert evaluate_loss(model, data, config, torch.device("cpu")) < 1e-3


class Interrupt(Exception):
    pass


def test_resume_continues_exactly(tmp_path):
    data = synthetic_set(seed=1)
    train, val = data.split(0.25, seed=0)
    _, full = _train("agnn", tmp_path / "full", data, max_epochs=4)

    def stop_after_two(state):
        if state.epoch == 2:
            raise Interrupt

    torch.manual_seed(0)
    with pytest.raises(Interrupt):
        train_model(build_model("agnn", SMALL), train, val, cfg(max_epochs=4), tmp_path / "cut", arch="agnn",
                    model_params=SMALL, data_hash="synthetic", on_epoch=stop_after_two,
                    log=lambda _: None)  # fmt: skip
    assert load_training_checkpoint(tmp_path / "cut" / "last.pt")[1]["extra"]["epoch"] == 2

    logs = []
    torch.manual_seed(123)  # a resumed run must not depend on the fresh initialisation
    resumed = train_model(build_model("agnn", SMALL), train, val, cfg(max_epochs=4), tmp_path / "cut",
                          arch="agnn", model_params=SMALL, data_hash="synthetic",
                          log=logs.append)  # fmt: skip
    assert "resuming agnn" in logs[0] and "at epoch 2" in logs[0]
    np.testing.assert_allclose(resumed.history["train_loss"], full.history["train_loss"], rtol=1e-6)
    np.testing.assert_allclose(resumed.history["val_loss"], full.history["val_loss"], rtol=1e-6)
    a = load_training_checkpoint(tmp_path / "full" / "last.pt")[0].state_dict()
    b = load_training_checkpoint(tmp_path / "cut" / "last.pt")[0].state_dict()
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=1e-5, atol=1e-6)


def test_same_seed_same_weights(tmp_path):
    data = synthetic_set(seed=2)
    _train("gain", tmp_path / "a", data, max_epochs=2)
    _train("gain", tmp_path / "b", data, max_epochs=2)
    a = load_training_checkpoint(tmp_path / "a" / "best.pt")[0].state_dict()
    b = load_training_checkpoint(tmp_path / "b" / "best.pt")[0].state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_optimiser_keys_reach_adam_and_the_plateau_rule_and_the_seed_the_weights(tmp_path):
    data = synthetic_set(seed=2)
    keys = dict(lr=0.003, weight_decay=0.1, lr_factor=0.5, lr_patience=3, min_lr=1e-3)
    _, state = _train("mlp", tmp_path / "a", data, max_epochs=2, **keys)
    assert state.history["lr"][0] == pytest.approx(0.003)
    saved = load_training_checkpoint(tmp_path / "a" / "last.pt")[1]["extra"]
    (group,) = saved["optimizer_state"]["param_groups"]
    assert group["weight_decay"] == 0.1
    plateau = saved["scheduler_state"]
    assert (plateau["factor"], plateau["patience"], plateau["min_lrs"]) == (0.5, 3, [1e-3])
    _train("mlp", tmp_path / "b", data, max_epochs=2, seed=1, **keys)
    a = load_training_checkpoint(tmp_path / "a" / "best.pt")[0].state_dict()
    b = load_training_checkpoint(tmp_path / "b" / "best.pt")[0].state_dict()
    assert not all(torch.equal(a[k], b[k]) for k in a)  # another seed, other weights


def test_train_device_picks_the_cpu_and_refuses_a_missing_gpu(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert pick_device("cpu") == pick_device("auto") == torch.device("cpu")
    with pytest.raises(RuntimeError, match="train.device is 'cuda' but no CUDA device"):
        pick_device("cuda")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert pick_device("auto") == torch.device("cuda")


def test_finished_run_is_not_retrained(tmp_path):
    data = synthetic_set(seed=4)
    _train("mlp", tmp_path, data, max_epochs=2)
    logs = []
    model = build_model("mlp", SMALL)
    train, val = data.split(0.25, seed=0)
    state = train_model(model, train, val, cfg(max_epochs=2), tmp_path, arch="mlp",
                        model_params=SMALL, data_hash="synthetic", log=logs.append)  # fmt: skip
    assert state.finished and state.epoch == 2
    assert not any("epoch" in line and "train" in line for line in logs[1:])


def test_stale_checkpoint_restarts_and_foreign_or_corrupt_ones_fail(tmp_path):
    data = synthetic_set(seed=5)
    _train("mlp", tmp_path, data, max_epochs=1)
    logs = []
    model = build_model("mlp", SMALL)
    train, val = data.split(0.25, seed=0)
    train_model(model, train, val, cfg(max_epochs=1), tmp_path, arch="mlp", model_params=SMALL,
                data_hash="other labels", log=logs.append)  # fmt: skip
    assert "different data_hash; starting afresh" in logs[0]
    logs.clear()
    train_model(build_model("mlp", SMALL), train, val, cfg(max_epochs=1), tmp_path, arch="mlp", model_params=SMALL,
                data_hash="other labels", code="edited training code", log=logs.append)  # fmt: skip
    assert "different code; starting afresh" in logs[0]
    with pytest.raises(CheckpointError, match="architecture 'mlp', expected 'agnn'"):
        train_model(build_model("agnn", SMALL), train, val, cfg(max_epochs=1), tmp_path, arch="agnn",
                    model_params=SMALL, data_hash="x", log=lambda _: None)  # fmt: skip
    (tmp_path / "last.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable weights-only checkpoint"):
        load_training_checkpoint(tmp_path / "last.pt")
    torch.save({"weights": torch.zeros(2)}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="not a multinav.model/1 checkpoint"):
        load_training_checkpoint(tmp_path / "foreign.pt")


def test_split_is_by_trajectory():
    data = synthetic_set(n_trajectories=40, steps=5)
    train, val = data.split(0.2, seed=0)
    assert not set(train.trajectory) & set(val.trajectory)
    assert len(train) + len(val) == len(data)
    assert val.n_trajectories == 8
    # The original's step split leaks: most held-out steps have a sibling in training.
    train_s, val_s = data.split(0.2, seed=0, by="step")
    assert set(train_s.trajectory) & set(val_s.trajectory)


def test_non_finite_labels_are_refused():
    data = synthetic_set(n_trajectories=2, steps=2)
    controls = data.controls.copy()
    controls[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="controls: non-finite"):
        ImitationSet(**{**data.__dict__, "controls": controls})


def test_data_fraction_keeps_whole_trajectories_in_the_same_mix():
    data = synthetic_set(n_trajectories=60, steps=3)  # 20 trajectories of each of 3 combinations
    combo = data.vehicle_mask.sum(1) * 10 + data.obstacle_mask.sum(1)

    def per_combination(subset, mask):
        return {c: len(np.unique(subset.trajectory[mask == c])) for c in np.unique(mask)}

    half = data.keep_trajectories(0.5, seed=0)
    half_combo = half.vehicle_mask.sum(1) * 10 + half.obstacle_mask.sum(1)
    assert per_combination(half, half_combo) == {10: 10, 21: 10, 32: 10}
    assert len(half) == 30 * 3  # every kept trajectory keeps all of its steps
    assert set(half.trajectory) <= set(data.trajectory)
    assert np.array_equal(data.keep_trajectories(0.5, seed=0).trajectory, half.trajectory)
    assert not np.array_equal(data.keep_trajectories(0.5, seed=1).trajectory, half.trajectory)
    assert data.keep_trajectories(1.0, seed=0) is data
    tiny = data.keep_trajectories(0.01, seed=0)
    assert per_combination(tiny, tiny.vehicle_mask.sum(1)) == {1: 1, 2: 1, 3: 1}
    assert per_combination(data, combo) == {10: 20, 21: 20, 32: 20}
    with pytest.raises(ValueError, match="fraction must be in"):
        data.keep_trajectories(0.0, seed=0)


def test_proximity_weight_is_a_weighted_mean_of_the_vehicle_errors():
    from multinav.training.dataset import nearest_vehicle_distance
    from multinav.training.loop import imitation_loss

    data = synthetic_set(n_trajectories=12, steps=4)
    torch.manual_seed(0)
    model = build_model("agnn", SMALL).eval()
    index = np.arange(len(data))
    cpu = torch.device("cpu")
    with torch.no_grad():
        plain, _ = imitation_loss(model, data, index, 0.0, cpu)
        weighted, _ = imitation_loss(model, data, index, 0.0, cpu, proximity=(3.0, 6.0))
        unit, _ = imitation_loss(model, data, index, 0.0, cpu, proximity=(0.0, 6.0))
        from multinav.reporting.imitation_fit import control_errors

        errors = control_errors(model, data)[data.vehicle_mask].sum(-1)
    near = nearest_vehicle_distance(data)[data.vehicle_mask] < 6.0
    assert 0 < near.sum() < len(near)  # both kinds of vehicle are present
    w = 1 + 3.0 * near
    assert weighted.item() == pytest.approx((w * errors).sum() / w.sum(), rel=1e-5)
    assert unit.item() == pytest.approx(plain.item(), rel=1e-6)
    assert weighted.item() != pytest.approx(plain.item(), rel=1e-3)


def test_the_distillation_teacher_makes_the_released_checkpoints_controls_the_targets():
    from multinav.models.checkpoint import load_original
    from multinav.reporting.imitation_fit import control_errors
    from multinav.training.imitation_set import with_teacher

    data = synthetic_set(n_trajectories=9, steps=3)
    assert with_teacher(data, "expert", (1.0, 0.8)) is data
    distilled = with_teacher(data, "original", (1.0, 0.8))
    original = load_original()
    # the checkpoint imitates its own controls exactly, the goal-seeking labels it does not
    assert np.nanmax(control_errors(original, distilled)) == 0.0
    assert np.nanmean(control_errors(original, data)) > 1e-3
    np.testing.assert_array_equal(distilled.controls[~data.vehicle_mask], data.controls[~data.vehicle_mask])
    np.testing.assert_array_equal(distilled.states, data.states)
    with pytest.raises(ValueError, match="unknown teacher"):
        with_teacher(data, "oracle", (1.0, 0.8))


@pytest.mark.parametrize("early_stop", [2, 4])
def test_training_stops_after_early_stop_epochs_without_a_better_validation_loss(early_stop, tmp_path):
    # a step size far below float32's resolution leaves every weight as it was (and there is no
    # BatchNorm to move), so the validation loss of epoch 1 is never beaten and the run ends after
    # 1 + early_stop epochs, well before max_epochs
    data = synthetic_set(seed=2)
    train, val = data.split(0.25, seed=0)
    params = ModelParams(hidden=16, norm="none")
    torch.manual_seed(0)
    model = build_model("agnn", params)
    before = [p.detach().clone() for p in model.parameters()]
    config = cfg(max_epochs=20, lr=1e-30, min_lr=0.0, weight_decay=0.0, early_stop=early_stop)
    state = train_model(model, train, val, config, tmp_path, arch="agnn", model_params=params, data_hash="x",
                        log=lambda _: None)  # fmt: skip
    assert all(torch.equal(a, b) for a, b in zip(before, model.parameters()))
    assert len(set(state.history["val_loss"])) == 1
    assert state.finished and state.epoch == 1 + early_stop and state.best_epoch == 1


def test_max_epochs_raised_trains_on_and_lowered_to_a_reached_epoch_ends_there(tmp_path):
    """A run of 2 epochs taken on to 4 is the run of 4 (same losses and weights); one of 4 asked for
    3 afterwards is a fresh run, for it cannot be untrained; one killed at epoch 3 of 5 ends at 3."""
    data = synthetic_set(seed=6)
    _, full = _train("agnn", tmp_path / "full", data, max_epochs=4)
    _train("agnn", tmp_path / "ext", data, max_epochs=2)
    logs = []
    model = build_model("agnn", SMALL)
    train, val = data.split(0.25, seed=0)
    longer = train_model(model, train, val, cfg(max_epochs=4), tmp_path / "ext", arch="agnn",
                         model_params=SMALL, data_hash="synthetic", log=logs.append)  # fmt: skip
    assert "resuming agnn" in logs[0] and "at epoch 2" in logs[0]
    assert longer.epoch == 4 and longer.finished
    np.testing.assert_allclose(longer.history["val_loss"], full.history["val_loss"], rtol=1e-6)
    a = load_training_checkpoint(tmp_path / "full" / "last.pt")[0].state_dict()
    b = load_training_checkpoint(tmp_path / "ext" / "last.pt")[0].state_dict()
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=1e-5, atol=1e-6)

    logs.clear()
    shorter = train_model(build_model("agnn", SMALL), train, val, cfg(max_epochs=3), tmp_path / "ext", arch="agnn",
                          model_params=SMALL, data_hash="synthetic", log=logs.append)  # fmt: skip
    assert "train.max_epochs (it trained 4 epochs, more than 3); starting afresh" in logs[0]
    assert shorter.epoch == 3

    def stop_after_three(state):
        if state.epoch == 3:
            raise Interrupt

    with pytest.raises(Interrupt):
        train_model(build_model("agnn", SMALL), train, val, cfg(max_epochs=5), tmp_path / "cut", arch="agnn",
                    model_params=SMALL, data_hash="synthetic", on_epoch=stop_after_three,
                    log=lambda _: None)  # fmt: skip
    logs.clear()
    ended = train_model(build_model("agnn", SMALL), train, val, cfg(max_epochs=3), tmp_path / "cut", arch="agnn",
                        model_params=SMALL, data_hash="synthetic", log=logs.append)  # fmt: skip
    assert "at epoch 3" in logs[0] and ended.finished and ended.epoch == 3
    assert not any("epoch    4" in line for line in logs)
