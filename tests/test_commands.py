"""Commands against a swarm run: status --watch to the run's end, and every command against an
ended run or a wrong directory (one error line, exit 2). Loopback only, nothing left running."""

from __future__ import annotations

import pytest
from swarmtools import finish, run, start, wait_for_episodes

AGENTS = 3
BUDGET = ["--agents", str(AGENTS), "--steps", "40", "--no-progress"]


@pytest.mark.long
def test_commands_against_ended_runs_and_wrong_directories(clean):
    r = run("run", "--out", str(clean / "done"), "--episodes", "1", "--agents", "2", "--steps", "5", "--no-progress")
    assert r.returncode == 0, r.stderr
    inproc = clean / "inproc"
    assert run("run", "--out", str(inproc), "--episodes", "1", "--agents", "2", "--steps", "5", "--no-progress",
               "--transport", "inproc").returncode == 0
    cases = [
        (["status", "--run", str(clean / "done")], "the run has finished"),
        (["inject", "--run", str(clean / "done"), "--agent", "0", "--behaviour", "greedy"], "the run has finished"),
        (["status", "--run", str(clean / "nowhere")], "no such directory"),
        (["status", "--run", str(inproc)], "not a swarm run directory"),
        (["topology", "apply", "ring-5", "--run", str(clean / "nowhere")], "no such directory"),
        (["inject", "--run", str(clean / "done"), "--agent", "0", "--behaviour", "evil"], "--behaviour"),
        (["resume", str(clean / "done")], "nothing to resume"),
    ]
    for args, needle in cases:
        r = run(*args)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], (args, r.stderr)


@pytest.mark.long
def test_status_watch_follows_the_run_to_its_end(clean):
    out = clean / "run"  # 40 episodes: under load 8 could end before the status process had started
    proc = start("run", "--out", str(out), "--episodes", "40", *BUDGET)
    try:
        wait_for_episodes(out, 1, AGENTS, proc)
        r = run("status", "--run", str(out), "--watch", "0.3", timeout=120)
        err = finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert r.returncode == 0, r.stderr
    assert "playing episode" in r.stdout and "the run has finished" in r.stdout


def test_the_shared_defend_action_names_bad_values_by_swarm_defends_own_options():
    """coordinator.client.change_aggregator (the CLI's and the page's) names a bad value by the
    option swarm defend makes from the Defence model."""
    from consensus_swarm.coordinator.client import DEFEND_OPTIONS
    from consensus_swarm.swarm.controlling import DEFEND_FLAGS
    from consensus_swarm.swarm.options import flag_names

    assert DEFEND_OPTIONS == flag_names(DEFEND_FLAGS)
