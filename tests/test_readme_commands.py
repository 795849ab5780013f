"""Every line of the README's code blocks runs as written, in order, and succeeds.

The README runs them in ``runs/default/``. Here a tiny project of the real pipeline stands in for
it, its test grid holding every combination and count the lines name (that they exist at the
default profile is test_docs.py's check); the experiment lines (``dvc exp``, ``dvc queue``,
``multinav sweep``) run in a project of the real params, metrics and headline stage whose
evaluation is a stand-in of seconds, so that a queue of two experiments does not retrain seven
models twice. A server (``multinav explore``, ``mlflow ui``) must answer at the address its
comment gives, and is stopped. ``make repro`` and ``make test``, the set-up, are not rerun inside
the suite they start: CI runs the install and the tests, and the README's profile table records a
measured ``make repro``.
"""

import os
import re
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import yaml
from default_params import REPO
from dvc_repo import experiment_project, pipeline_project

from multinav.world.combinations import combination_counts

README = Path(__file__).resolve().parents[1] / "README.md"
SET_UP = ("make ",)
SERVERS = {"multinav explore": "http://127.0.0.1:8765/", "mlflow ui": "http://127.0.0.1:5000/"}


def readme_lines() -> list[str]:
    """The command lines of the README's ``bash`` blocks in order, comments dropped."""
    blocks = re.findall(r"```bash\n(.*?)```", README.read_text(), re.S)
    lines = [ln.split("  #")[0].strip() for block in blocks for ln in block.splitlines()]
    return [ln for ln in lines if ln and not ln.startswith("#")]


def _answers(url: str, proc: subprocess.Popen, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            with urllib.request.urlopen(url, timeout=2) as reply:
                return reply.status == 200
        except OSError:
            time.sleep(0.5)
    return False


def _serve(line: str, url: str, root: Path, env: dict) -> None:
    proc = subprocess.Popen(["bash", "-c", line], cwd=root, env=env, start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
    try:
        up = _answers(url, proc, 90)
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        out = proc.communicate(timeout=30)[0]
    assert up, f"{line}: no answer at {url}\n{out}"


def _wait_for_queue(sh, dvc: str) -> None:
    for _ in range(600):
        status = sh(dvc, "queue", "status")
        if not re.search(r"\b(Queued|Running)\b", status):
            break
        time.sleep(1)
    assert "Failed" not in status and "Success" in status, status


EXPERIMENTS = ("dvc exp ", "dvc queue ", "multinav sweep ")


def _tiny_pipeline(root: Path):
    """The real pipeline at tiny params, with every test combination a README line names at as
    many scenes as a line asks for, a scale grid of one layout each, and the committed variants
    (the report's and the study's inputs)."""
    sh, dvc = pipeline_project(root)
    raw = yaml.safe_load((root / "params.yaml").read_text())
    text = README.read_text()
    per = max(int(n) for n in re.findall(r"--per-combination (\d+)", text))
    counts = {f"v{c['vehicles']}_o{c['obstacles']}": c["scenarios"] for c in raw["sample"]["test"]}
    for key in re.findall(r"--combinations (v\d+_o\d+)|\btest-(v\d+_o\d+)-\d+", text):
        counts["".join(key)] = per
    raw["sample"]["test"] = [dict(zip(("vehicles", "obstacles"), combination_counts(k)), scenarios=n)
                             for k, n in counts.items()]  # fmt: skip
    raw["scale"].update(scenarios_per_combination=1)
    raw["scale"]["fixed"]["combinations"] = raw["scale"]["fixed"]["combinations"][:1]
    raw["scale"]["growing"]["combinations"] = raw["scale"]["growing"]["combinations"][:1]
    (root / "params.yaml").write_text(yaml.safe_dump(raw, sort_keys=False))
    shutil.copytree(REPO / "reports" / "variants", root / "reports" / "variants")
    sh("git", "add", "-A")
    sh("git", "commit", "-qm", "the pipeline at tiny params")
    return sh, dvc


def test_every_command_of_the_readme_runs_as_written(tmp_path):
    pipeline, experiments = tmp_path / "pipeline", tmp_path / "experiments"
    where = {pipeline: _tiny_pipeline(pipeline), experiments: experiment_project(experiments)}
    env = {k: v for k, v in os.environ.items() if k != "MLFLOW_TRACKING_URI"}
    env["PATH"] = f"{os.path.dirname(sys.executable)}:{env['PATH']}"

    ran = []
    for line in readme_lines():
        if line.startswith(SET_UP):
            continue
        root = experiments if line.startswith(EXPERIMENTS) else pipeline
        sh, dvc = where[root]
        server = next((url for cmd, url in SERVERS.items() if line.startswith(cmd)), None)
        if server:
            _serve(line, server, root, env)
        else:
            sh("bash", "-c", line)
        if "dvc queue start" in line:
            _wait_for_queue(sh, dvc)
        ran.append(line)

    assert len(ran) >= 15 and all(any(ln.startswith(cmd) for ln in ran) for cmd in SERVERS), ran
    assert (pipeline / "ep.gif").stat().st_size > 0
    sweep = (experiments / "reports" / "sweeps" / "data.md").read_text()
    assert re.search(r"^\| 0\.25 \|", sweep, re.M) and re.search(r"^\| 0\.5 \|", sweep, re.M), sweep
