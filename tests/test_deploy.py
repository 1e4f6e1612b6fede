"""deploy/run-or-resume.sh: starts a run, and on a second call sees it is complete."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import yaml
from swarmtools import assert_nothing_left

SCRIPT = Path(__file__).resolve().parents[1] / "deploy" / "run-or-resume.sh"
SWARM = str(Path(sys.executable).with_name("swarm"))


def call(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(SCRIPT), *args], capture_output=True, text=True, timeout=180,
                          env={"PATH": "/usr/bin:/bin", "SWARM": SWARM})


def test_run_then_already_complete(tmp_path):
    cfg = tmp_path / "exp.yaml"
    cfg.write_text(yaml.safe_dump({"agents": 2, "episodes": 2, "steps": 10}))
    out = tmp_path / "run"
    first = call(str(cfg), str(out))
    assert first.returncode == 0, first.stderr
    assert (out / "summary.json").exists() and (out / "checkpoints" / "coordinator").is_dir()
    again = call(str(cfg), str(out))
    assert again.returncode == 0 and "already complete" in again.stdout, again.stdout + again.stderr
    assert_nothing_left(tmp_path)


def test_usage():
    r = call()
    assert r.returncode == 2 and r.stderr.startswith("usage:")
