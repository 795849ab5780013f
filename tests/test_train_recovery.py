"""The remedy a corrupt checkpoint, a corrupt label shard or a stale DVC lock names works when
followed literally, through the real ``dvc`` CLI."""

import re
import shlex
import subprocess

import yaml
from dvc_repo import git_dvc_repo, pipeline_project
from test_label_stage import REPO, make_inputs

from multinav.expert.labeling import run_labeling
from multinav.models.checkpoint import load_checkpoint


def test_a_corrupt_best_checkpoint_names_a_remedy_that_works(tmp_path):
    sh, dvc = git_dvc_repo(tmp_path)
    params_path, params, scenarios = make_inputs(tmp_path)
    run_labeling(params, scenarios, tmp_path / "labels", progress=False)
    raw = yaml.safe_load(params_path.read_text())
    raw["train"].update(max_epochs=2, batch_size=8)
    params_path.write_text(yaml.safe_dump(raw))
    (tmp_path / "dvc.yaml").write_text(yaml.safe_dump({"stages": {"train": {"foreach": ["mlp"], "do": {
        "cmd": f"PYTHONPATH={REPO / 'src'} python {REPO / 'pipeline/train.py'} --arch ${{item}} "
               "--params params.yaml --labels labels --out data/models/${item}",
        "deps": ["labels"], "params": ["train"], "outs": [{"data/models/${item}": {"persist": True}}]}}}}))  # fmt: skip
    (tmp_path / ".gitignore").write_text("mlflow.db\nmlruns/\n")
    sh("git", "add", "-A")
    sh("git", "commit", "-qm", "tiny training")
    sh(dvc, "repro", "-q", "train@mlp")
    best = tmp_path / "data/models/mlp/best.pt"
    best.write_bytes(b"\x00 not a checkpoint " * 200)

    failed = subprocess.run([dvc, "repro", "train@mlp"], cwd=tmp_path, capture_output=True, text=True)
    assert failed.returncode != 0
    (line,) = [ln for ln in failed.stderr.splitlines() if "not a readable weights-only checkpoint" in ln]
    assert "Traceback" not in failed.stderr
    remove, rerun = re.search(r"\(rm (\S+)\)", line).group(1), re.search(r"`(dvc repro [^`]+)`", line).group(1)
    assert remove == str(best.relative_to(tmp_path)) or remove == str(best)

    sh("rm", remove)  # the remedy, as written
    sh(*shlex.split(rerun.replace("ARCH", "mlp").replace("dvc", dvc, 1)))
    model, meta = load_checkpoint(best)
    assert meta["architecture"] == "mlp" and meta["extra"]["epoch"] >= 1
    assert "Running stage" not in sh(dvc, "repro", "train@mlp")  # and the stage is up to date


def test_a_corrupt_label_shard_names_a_remedy_that_works(tmp_path):
    sh, dvc = pipeline_project(tmp_path / "p")
    root = tmp_path / "p"
    sh(dvc, "repro", "-q", "train@mlp")
    shard = sorted((root / "data" / "labels").glob("v*_o*-*.parquet"))[0]
    good = shard.read_bytes()
    shard.write_bytes(good[: len(good) // 2])

    failed = subprocess.run([dvc, "repro", "--single-item", "--force", "train@mlp"], cwd=root,
                            capture_output=True, text=True)  # fmt: skip
    assert failed.returncode != 0
    assert "Traceback" not in failed.stderr
    (line,) = [ln for ln in failed.stderr.splitlines() if "unreadable label shard" in ln]
    assert shard.name in line
    rerun = re.search(r"`(dvc repro [^`]+)`", line).group(1)

    sh(*shlex.split(rerun.replace("dvc", dvc, 1)))  # the remedy, as written
    assert shard.read_bytes() == good
    sh(dvc, "repro", "-q", "--single-item", "--force", "train@mlp")
    assert "Running stage" not in sh(dvc, "repro", "train@mlp")


def test_a_stale_dvc_lock_clears_itself_and_a_live_one_names_a_remedy_that_works(tmp_path):
    """A run killed mid-stage (a lane of ``multinav repro``) leaves its pid in DVC's lock file:
    DVC drops a pid that no longer runs. A pid that runs but is not DVC's (reused) blocks, and
    the remedy DVC names, removing the lock file, works."""
    import json
    import os

    sh, dvc = git_dvc_repo(tmp_path)
    (tmp_path / "dvc.yaml").write_text(yaml.safe_dump({"stages": {"a": {"cmd": "echo a > out.txt",
                                                                         "outs": ["out.txt"]}}}))  # fmt: skip
    sh("git", "add", "-A")
    sh("git", "commit", "-qm", "one stage")
    rwlock = tmp_path / ".dvc" / "tmp" / "rwlock"
    finished = subprocess.Popen(["true"])
    finished.wait()
    dead = finished.pid  # a process that ran and ended
    for pid, cmd in ((dead, "dvc repro a"), (os.getpid(), "dvc repro a")):  # killed, then live but not DVC
        rwlock.write_text(json.dumps({"read": {}, "write": {str(tmp_path / "out.txt"): {"pid": pid, "cmd": cmd}}}))
        out = subprocess.run([dvc, "repro", "-f", "a"], cwd=tmp_path, capture_output=True, text=True)
        if pid == dead:
            assert out.returncode == 0 and "Auto removed it from the lock file" in out.stdout + out.stderr
            continue
        assert out.returncode != 0
        remedy = re.search(r"manually remove '([^']+)' and try again", out.stdout + out.stderr)
        assert remedy, out.stdout + out.stderr
        (tmp_path / remedy.group(1)).unlink()  # the remedy, literally
        assert subprocess.run([dvc, "repro", "-f", "a"], cwd=tmp_path, capture_output=True).returncode == 0
    assert (tmp_path / "out.txt").read_text() == "a\n"
