"""The `validate` stage guards every other stage: with bad params, the real `dvc repro` stops before
DVC removes a single output, whichever blocks the mistakes are in, and names every one of them."""

import hashlib
import os
import shutil
import subprocess
import sys

import pytest
import yaml

BAD_INPUTS = {  # class of mistake -> (edit of params.yaml, words the error must contain)
    "unknown combination": (lambda p: p["evaluate"].update(combinations=["v8_o8"]), "evaluate.combinations: v8_o8"),
    "figure not evaluated": (lambda p: p["report"].update(figure_combination="v9_o9"), "report.figure_combination"),
    "NaN": (lambda p: p["label"]["noise"].update(sigma=[0.25, float("nan"), 0.1, 0.25]), "finite number"),
    "crowd": (lambda p: p["sample"]["test"].update(v1000_o0=2),
              "v1000_o0: at most 34 vehicles"),
    "misspelt key": (lambda p: p["train"].update(lrr=0.1), "train.lrr: unknown key"),
    "wrong type": (lambda p: p["world"].update(dt="fast"), "world.dt"),
}
CROSS_BLOCK_MISTAKES = ("unknown combination", "figure not evaluated")
FIELD_MISTAKES = tuple(name for name in BAD_INPUTS if name not in CROSS_BLOCK_MISTAKES)


def _digests(root) -> dict[str, str]:
    files = [p for d in ("data", "reports/metrics", "reports/summary") for p in (root / d).rglob("*") if p.is_file()]
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


def test_bad_params_leave_every_output_byte_identical(repo_root, tmp_path):
    if not (repo_root / ".git").exists():
        pytest.skip("not a git checkout")
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", str(repo_root), str(clone)], check=True)
    env = {**os.environ, "PATH": f"{os.path.dirname(sys.executable)}:{os.environ['PATH']}"}
    dvc = shutil.which("dvc", path=env["PATH"])
    from multinav.profiles import apply_profile

    params_path = clone / "params.yaml"
    apply_profile("default", params_path, clone / "profiles")
    good = yaml.safe_load(params_path.read_text())
    good["evaluate"].update(scenarios_per_combination=1, step_efficiency=False)
    good["report"].update(figure_index=0, attention_index=0)
    good["sample"]["layout"]["widening_batch"] = 200  # a small reference batch: the draws are tested elsewhere
    params_path.write_text(yaml.safe_dump(good, sort_keys=False))
    # a cheap but real run: the scenarios and the pursuit baseline's episodes and metrics
    stage = "evaluate_reference@pursuit"
    run = subprocess.run([dvc, "repro", stage], cwd=clone, env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    before = _digests(clone)
    assert {"data/scenarios/test.parquet", "data/params.valid", "reports/metrics/pursuit.json",
            "reports/summary/pursuit.json"} <= set(before)

    # the mistakes in one field each are named all at once; those across blocks (checked once the
    # fields are valid) likewise
    for group in (FIELD_MISTAKES, CROSS_BLOCK_MISTAKES):
        bad = yaml.safe_load(yaml.safe_dump(good))
        for name in group:
            BAD_INPUTS[name][0](bad)
        params_path.write_text(yaml.safe_dump(bad, sort_keys=False))
        result = subprocess.run([dvc, "repro"], cwd=clone, env=env, capture_output=True, text=True)
        output = result.stdout + result.stderr
        assert result.returncode != 0, output
        missing = [name for name in group if BAD_INPUTS[name][1] not in output]
        assert not missing, f"not named: {missing}\n{output}"
        assert "Running stage 'validate'" in output and "Running stage 'sample'" not in output, group
        assert _digests(clone) == before, f"{group}: an output changed or vanished"

    params_path.write_text(yaml.safe_dump(good, sort_keys=False))
    again = subprocess.run([dvc, "repro", stage], cwd=clone, env=env, capture_output=True, text=True)
    assert again.returncode == 0, again.stdout + again.stderr
    assert "Running stage 'sample'" not in again.stdout and "Running stage 'evaluate" not in again.stdout
    assert _digests(clone) == before
