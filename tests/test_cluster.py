"""``swarm reproduce --executor ray`` on a local Ray instance: the same numbers as ``--executor local``,
and a killed Ray worker's run retried with its numbers unchanged. (What a worker of another
version does: test_executors_refuse_a_worker_of_another_version, in the default suite.)"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from swarmtools import processes_mentioning

from consensus_swarm.experiments.running import executors

pytest.importorskip("ray")

GRID = ["--quick", "--set", "transport=inproc", "--set", "reward=[chebyshev]", "--set", "malicious=[0:greedy]", "--no-progress"]
TABLES = ("episodes.csv", "consensus.csv", "training.csv", "suspicion.csv")


def reproduce(out: Path, *args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "consensus_swarm", "reproduce", *GRID, *args, "--out", str(out)],
                          capture_output=True, text=True, timeout=timeout)


def same_runs(a: Path, b: Path) -> list[str]:
    names = sorted(p.name for p in (a / "runs").iterdir())
    assert names == sorted(p.name for p in (b / "runs").iterdir()) and names
    for name in names:
        for table in TABLES:
            assert (a / "runs" / name / table).read_bytes() == (b / "runs" / name / table).read_bytes(), (name, table)
    return names


@pytest.mark.long
def test_a_grid_on_ray_gives_the_numbers_of_the_local_executor(tmp_path):
    local = reproduce(tmp_path / "local", "--set", "episodes=3", "--set", "steps=20", "--jobs", "2")
    assert local.returncode == 0, local.stderr
    ray = reproduce(tmp_path / "ray", "--set", "episodes=3", "--set", "steps=20", "--executor", "ray")
    assert ray.returncode == 0, ray.stderr
    names = same_runs(tmp_path / "local", tmp_path / "ray")
    assert len(names) == 4
    assert sorted(p.stem for p in (tmp_path / "ray" / "records").glob("*.parquet")) == names
    assert (tmp_path / "ray" / "logs" / f"{names[0]}.log").read_text().startswith("# ran on ")


def ray_workers_running_a_run() -> list[int]:
    """Pids of Ray workers executing a run (Ray titles a worker after the task it runs)."""
    return [p for p in processes_mentioning("ray::run_task")]


@pytest.mark.long
def test_a_killed_ray_worker_has_its_run_retried_with_the_same_numbers(tmp_path):
    budget = ["--set", "seeds=1", "--set", "episodes=12", "--set", "steps=100"]
    local = reproduce(tmp_path / "local", *budget, "--jobs", "2")
    assert local.returncode == 0, local.stderr
    out = tmp_path / "ray"
    proc = subprocess.Popen([sys.executable, "-m", "consensus_swarm", "reproduce", *GRID, *budget, "--executor", "ray", "--out",
                             str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    killed = None
    try:
        deadline = time.monotonic() + 180
        while killed is None and time.monotonic() < deadline and proc.poll() is None:
            runs = processes_mentioning("swarm-chebyshev__")  # a run started by a task, in its temporary directory
            workers = ray_workers_running_a_run()
            if runs and workers:
                time.sleep(1.0)  # a few episodes into it
                killed = workers[0]
                os.kill(killed, signal.SIGKILL)
            time.sleep(0.1)
        assert killed is not None, "no Ray worker was seen running a run"
        _, err = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    same_runs(tmp_path / "local", out)
    deadline = time.monotonic() + 30
    while processes_mentioning(str(tmp_path)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not processes_mentioning("swarm-chebyshev__"), "a run of the killed worker outlived it"


def test_a_worker_of_another_version_refuses_the_task():
    """The task compares its worker's project (version and code digest) with the command's."""
    assert executors.fingerprint().startswith("consensus-swarm ") and ", code " in executors.fingerprint()
    answer = executors.run_task("x", "", "consensus-swarm 0.0.0, code 000000000000")
    assert answer["status"] == "version" and answer["worker"] == executors.fingerprint() and answer["host"]
