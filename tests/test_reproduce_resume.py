"""``swarm reproduce`` goes on with an interrupted swarm run from its checkpoints instead of running
it again: a study of hour-long runs loses at most an episode when the machine stops under it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from conftest import Swarm
from swarmtools import SWARM, assert_nothing_left, assert_same_files, processes_mentioning

from consensus_swarm.experiments.running.runner import resumable
from consensus_swarm.runtime import checkpoint, roles
from consensus_swarm.runtime.lifecycle import start_ticks

CONFIG = "transport: zenoh\nseed: 3\n"


def interrupted_run(tmp_path: Path, config: str = CONFIG, pid: int = 999_999_999, started: int | None = None) -> Path:
    """A run directory as a swarm run leaves it when every process of it is killed after episode 2."""
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "config.yaml").write_text(config)
    (run_dir / "run.json").write_text(json.dumps({"coordinator_pid": pid, "coordinator_started": started}))
    checkpoint.save(run_dir, roles.COORDINATOR, 2, "json", lambda p: p.write_text("{}"))
    return run_dir


def test_an_interrupted_swarm_run_of_the_same_configuration_is_resumable(tmp_path):
    assert resumable(interrupted_run(tmp_path), CONFIG) == 2


@pytest.mark.parametrize("case", ["other configuration", "no checkpoint", "in one process", "still going", "no run"])
def test_what_is_not_resumable_is_run_again(tmp_path, case):
    if case == "no run":
        assert resumable(tmp_path / "nothing", CONFIG) is None
        return
    run_dir = interrupted_run(tmp_path, pid=os.getpid() if case == "still going" else 999_999_999,
                              started=start_ticks(os.getpid()) if case == "still going" else None)
    if case == "no checkpoint":
        for path in (run_dir / "checkpoints").rglob("*.json"):
            path.unlink()
    if case == "in one process":
        (run_dir / "run.json").unlink()  # (a run in one process writes no run.json and no checkpoints)
    assert resumable(run_dir, CONFIG.replace("3", "4") if case == "other configuration" else CONFIG) is None


@pytest.mark.long
def test_a_study_killed_mid_run_resumes_it_to_the_numbers_of_one_never_stopped(tmp_path):
    """Every process of the study killed at once (as when the machine stops); the same command
    resumes the run from its last checkpoint, and its files equal an uninterrupted run's."""
    out = tmp_path / "study"
    args = ["reproduce", "--grid", "paper", "--seeds", "1", "--episodes", "12", "--steps", "40", "--reward", "chebyshev",
            "--adversary", "greedy", "--transport", "zenoh", "--jobs", "1", "--no-progress", "--out", str(out)]
    name = "chebyshev__cooperative__fixed__seed0"
    coordinator = out / "runs" / name / "checkpoints" / roles.COORDINATOR
    study = subprocess.Popen([*SWARM, *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not [e for e in checkpoint.episodes(coordinator.parent.parent, roles.COORDINATOR,
                                                                                  "json") if e >= 3]:
            time.sleep(0.05)
        assert study.poll() is None, "the study ended before it could be interrupted"
        os.killpg(study.pid, signal.SIGKILL)
        study.wait()
        for pid in processes_mentioning(str(tmp_path)):  # (the swarm's children, in sessions of their own)
            os.kill(pid, signal.SIGKILL)
        time.sleep(0.5)
        stopped_at = checkpoint.episodes(coordinator.parent.parent, roles.COORDINATOR, "json")[-1]
        assert stopped_at < 12
        result = Swarm().ok(*args)
        assert f"resume {name} at episode {stopped_at + 1} of 12" in result.stderr
        reference = tmp_path / "reference"
        Swarm().ok("run", "--config", str(out / "configs" / f"{name}.yaml"), "--transport", "inproc", "--out", str(reference),
                   "--no-progress")
        assert_same_files(out / "runs" / name, reference, "episodes.csv", "consensus.csv", "training.csv")
        assert (out / "records" / f"{name}.parquet").exists()
    finally:
        if study.poll() is None:
            os.killpg(study.pid, signal.SIGKILL)
        assert_nothing_left(tmp_path)


def test_a_coordinator_that_exited_unreaped_is_not_going():
    """A killed coordinator whose parent died too stays a zombie where nothing reaps orphans: its
    pid answers signals, but the run is not going (``swarm resume`` and the study resume it)."""
    from consensus_swarm.coordinator.client import coordinator_alive

    child = subprocess.Popen(["true"])
    try:
        deadline = time.monotonic() + 10
        while Path(f"/proc/{child.pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z" and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not coordinator_alive({"coordinator_pid": child.pid, "coordinator_started": start_ticks(child.pid)})
    finally:
        child.wait()
    assert coordinator_alive({"coordinator_pid": os.getpid(), "coordinator_started": start_ticks(os.getpid())})
