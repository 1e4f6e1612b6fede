"""The chaos test (tests/chaos.py), bounded for CI: 40 episodes, 10 random faults (start-up kills,
kill -9 and SIGSTOP of agents and of the environment, a kill during a recovery, a coordinator
kill and `swarm resume`), and `episodes.csv` byte-identical to an undisturbed in-process run."""

from __future__ import annotations

import pytest
from chaos import chaos
from swarmtools import events


@pytest.mark.long
def test_a_run_under_random_faults_equals_the_undisturbed_run(clean):
    lines: list[str] = []
    summary = chaos(clean / "run", episodes=40, faults=10, agents=3, steps=40, seed=7, say=lines.append)
    print("\n".join(lines))
    assert summary["faults"] == 10 and summary["resumes"] == 1
    assert {"startup", "startup-after-resume", "recovery", "coordinator"} <= set(summary["kinds"])
    assert summary["start_up_recoveries"] >= 2, summary  # children killed while the run gathered them
    log = [e for e in events(clean / "run") if e["event"] in ("fault", "recovery")]
    # a fault while the run recovered from another: two faults in a row at one episode, mid-run
    assert any(a["event"] == b["event"] == "fault" and a["episode"] == b["episode"] > 0 for a, b in zip(log, log[1:])), log
    # every fault is one of ours: no process failed on its own (a timeout, a wait that missed a rewind)
    assert not [e for e in log if e["event"] == "fault" and "exited with code" in e["reason"]], log
    assert summary["identical"], "episodes.csv differs from the undisturbed run"
