"""The released checkpoint: integrity, shapes, parameter count, bounds, determinism, and its
outputs against a plain-loop re-implementation written here from the raw state_dict."""

import hashlib
import math
import subprocess
import sys

import numpy as np
import pytest
import torch

from multinav.models.checkpoint import (
    ORIGINAL_SHA256,
    CheckpointError,
    load_checkpoint,
    load_original,
    original_path,
    rename_original_key,
    save_checkpoint,
)
from multinav.models.graph import graph_from_batch
from multinav.models.registry import build_model
from multinav.params import ModelParams
from multinav.world.batch import SceneBatch
from multinav.world.scenarios import Scenario

# A fixed scene: 3 vehicles, 2 obstacles (positions in m, headings in rad, speeds in m/s).
STARTS = np.array([[-10.0, 2.0, 0.3, 0.0], [4.0, -6.0, 2.0, 1.5], [8.0, 9.0, -2.5, -0.5]])
TARGETS = np.array([[12.0, -3.0, 0.0], [-5.0, 10.0, 1.2], [-9.0, -8.0, -1.0]])
OBSTACLES = np.array([[1.0, 1.0, 2.0], [-3.0, -4.0, 1.5]])


@pytest.fixture(scope="module")
def raw():
    return torch.load(original_path(), map_location="cpu", weights_only=True)


@pytest.fixture(scope="module")
def original():
    return load_original()


def test_shipped_file_is_the_released_one(raw):
    assert hashlib.sha256(original_path().read_bytes()).hexdigest() == ORIGINAL_SHA256
    assert len(raw) == 230  # tensors (section 12 counts 232 archive entries)
    assert (original_path().parent / "NOTICE").read_text().count("Yining Ma, Qadeer Khan") == 1


def test_every_tensor_maps_onto_a_module_of_the_same_shape(raw, original):
    ours = original.state_dict()
    renamed = {rename_original_key(k): v for k, v in raw.items()}
    assert set(renamed) == set(ours) and len(renamed) == len(raw)
    for key, value in renamed.items():
        assert ours[key].shape == value.shape, key
        torch.testing.assert_close(ours[key], value, rtol=0, atol=0)
    trainable = sum(v.numel() for k, v in raw.items() if not _is_stat(k))
    assert trainable == original.num_parameters() == 473_846


def _is_stat(key):
    return key.endswith(("running_mean", "running_var", "num_batches_tracked"))


# ------------------------------------------------------------- independent plain-loop forward
def reference_forward(sd, starts, targets, obstacles):
    """The A-GNN of ORIGINAL_IMPLEMENTATION.md section 5, one node and one edge at a time, in
    float64, reading the original key names directly."""
    sd = {k: v.double() for k, v in sd.items()}

    def lin(p, v):
        return sd[p + ".weight"] @ v + sd[p + ".bias"]

    def bn(p, v):
        return (v - sd[p + ".running_mean"]) / torch.sqrt(sd[p + ".running_var"] + 1e-5) * sd[
            p + ".weight"
        ] + sd[p + ".bias"]

    def block(p, v, relu=True):
        out = bn(p + ".bn", lin(p + ".linear", v))
        return torch.relu(out) if relu else out

    nodes = [torch.tensor([*s[:3], s[3], *t, 0.0], dtype=torch.float64) for s, t in zip(starts, targets)]
    nodes += [torch.tensor([x, y, 0, 0, x, y, 0, r], dtype=torch.float64) for x, y, r in obstacles]
    nv, n = len(starts), len(nodes)
    neighbours = {i: [j for j in range(n) if j != i] if i < nv else [] for i in range(n)}

    def conv(p, xs):
        k = sd[p + ".unet.encoder_layer2.linear.weight"].shape[0]
        out = []
        for i, x_i in enumerate(xs):
            root = lin(p + ".lin_skip", x_i)
            logits, values = [], []
            for j in neighbours[i]:
                z = torch.cat([x_i, xs[j] - x_i])
                e1 = block(p + ".unet.encoder_layer1", z)
                e2 = block(p + ".unet.encoder_layer2", e1)
                d1 = block(p + ".unet.decoder1_layer2", e2)
                key = block(p + ".unet.decoder1_layer1", torch.cat([d1, e1]), relu=False)
                d2 = block(p + ".unet.decoder2_layer2", e2)
                values.append(block(p + ".unet.decoder2_layer1", torch.cat([d2, e1]), relu=False))
                logits.append(torch.dot(bn(p + ".query_bn", z), key) / math.sqrt(k))
            if logits:
                w = [math.exp(v - max(logits)) for v in logits]
                root = root + sum(wi / sum(w) * vi for wi, vi in zip(w, values))
            out.append(root)
        return out

    h = [block("block0", v) for v in nodes]
    for b in ("block1", "block2"):
        u = [torch.relu(bn(b + ".bn1", v)) for v in conv(b + ".conv1", h)]
        h = [torch.relu(bn(b + ".bn2", v) + r) for v, r in zip(conv(b + ".conv2", u), h)]
    bounds = torch.tensor([1.0, 0.8], dtype=torch.float64)
    return torch.stack([torch.tanh(block("block3", v, relu=False)) * bounds for v in h])


def fixed_batch():
    return SceneBatch.from_scenarios([Scenario(STARTS, TARGETS, OBSTACLES)])


def test_outputs_equal_the_plain_loop_reference(raw, original):
    want = reference_forward(raw, STARTS, TARGETS, OBSTACLES)
    g = graph_from_batch(fixed_batch())
    with torch.no_grad():
        got = original(g.x, g.edge_index).double()
    torch.testing.assert_close(got, want, rtol=1e-4, atol=2e-5)
    # a non-trivial check: the vehicles do not all get the same or saturated controls
    assert (got[:3, 0].max() - got[:3, 0].min()) > 1e-2


def test_outputs_within_bounds_and_deterministic(original):
    g = graph_from_batch(fixed_batch())
    with torch.no_grad():
        a = original(g.x, g.edge_index)
        b = original(g.x, g.edge_index)
        c = load_original()(g.x, g.edge_index)
    assert torch.equal(a, b) and torch.equal(a, c)
    assert a[:, 0].abs().max() <= 1.0 and a[:, 1].abs().max() <= 0.8 + 1e-7
    assert not original.training


def test_wrong_or_corrupt_file_is_a_clear_error(tmp_path):
    bad = tmp_path / "w.pth"
    bad.write_bytes(original_path().read_bytes()[:-10])
    with pytest.raises(CheckpointError, match="sha256"):
        load_original(bad)
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_original(tmp_path / "missing.pth")


def test_own_checkpoint_round_trip_and_mismatch(tmp_path):
    params = ModelParams(hidden=16, latent=8)
    model = build_model("agnn", params, bounds=(1.0, 0.6))
    path = tmp_path / "m" / "agnn.pt"
    save_checkpoint(path, model, architecture="agnn", params=params, extra={"epoch": 3})
    loaded, meta = load_checkpoint(path)
    assert meta["architecture"] == "agnn" and meta["extra"] == {"epoch": 3}
    assert meta["model_params"] == params and meta["bounds"] == pytest.approx([1.0, 0.6])
    for k, v in model.state_dict().items():
        assert torch.equal(loaded.state_dict()[k], v)
    # a checkpoint whose tensors do not fit the declared shape
    payload = torch.load(path, weights_only=True)
    payload["model_params"]["hidden"] = 20
    torch.save(payload, path)
    with pytest.raises(CheckpointError, match="shape mismatches"):
        load_checkpoint(path)
    torch.save({"state_dict": {}}, path)
    with pytest.raises(CheckpointError, match="not a multinav"):
        load_checkpoint(path)


def test_random_bytes_in_a_checkpoint_give_one_line_naming_the_file_and_the_remedy(tmp_path):
    path = tmp_path / "best.pt"
    path.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(CheckpointError) as caught:
        load_checkpoint(path)
    message = str(caught.value)
    assert "\n" not in message and message.startswith(f"{path}: not a readable weights-only checkpoint")
    assert f"delete it (rm {path}) and rerun" in message and "file an issue" not in message


def test_the_same_model_gives_the_same_bytes_under_any_name_and_in_any_process(tmp_path):
    params = ModelParams(hidden=16, latent=8)
    torch.manual_seed(0)
    model = build_model("agnn", params, bounds=(1.0, 0.8))
    save_checkpoint(tmp_path / "a" / "best.pt", model, architecture="agnn", params=params, extra={"epoch": 1})
    save_checkpoint(tmp_path / "b" / "last.pt", model, architecture="agnn", params=params, extra={"epoch": 1})
    script = ("import sys, torch; from multinav.params import ModelParams; from multinav.models.checkpoint import "
              "load_checkpoint, save_checkpoint; m, meta = load_checkpoint(sys.argv[1]); "
              "save_checkpoint(sys.argv[2], m, architecture='agnn', params=meta['model_params'], extra=meta['extra'])")
    subprocess.run([sys.executable, "-c", script, str(tmp_path / "a" / "best.pt"), str(tmp_path / "c.pt")], check=True)
    first = (tmp_path / "a" / "best.pt").read_bytes()
    assert (tmp_path / "b" / "last.pt").read_bytes() == first  # the file name leaves no trace
    assert (tmp_path / "c.pt").read_bytes() == first  # nor the process (its id names the temporary file)
