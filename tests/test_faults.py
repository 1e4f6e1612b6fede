"""Runtime control and faults of a running swarm, each checked against an uninterrupted run.

inject and revert, a topology change (and a rejected bad file), kill -9 of an agent and of the
environment, a frozen agent, kill -9 of the coordinator followed by ``swarm resume``. Small
budgets, loopback only, nothing left running. (Commands against ended runs: test_commands.py.)
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import time

import pytest
import yaml
from swarmtools import (
    child_pid,
    episodes_done,
    events,
    finish,
    kill_agent_then_env,
    processes_mentioning,
    run,
    start,
    wait_for_episodes,
)

AGENTS = 3
BUDGET = ["--agents", str(AGENTS), "--steps", "40", "--no-progress"]


def config(tmp_path, name: str, changes: list[dict] | None = None) -> str:
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump({"changes": changes or []}))
    return str(path)


def reference(tmp_path, episodes: int, cfg: str | None = None, *extra: str) -> str:
    """episodes.csv of the same run, uninterrupted and in one process (with ``cfg``'s scheduled changes)."""
    cfg = cfg or config(tmp_path, "reference")
    r = run("run", "--config", cfg, "--out", str(tmp_path / "reference"), "--episodes", str(episodes),
            "--transport", "inproc", *BUDGET, *extra)
    assert r.returncode == 0, r.stderr
    return (tmp_path / "reference" / "episodes.csv").read_text()


def test_inject_revert_and_topology_at_runtime(clean):
    out, episodes = clean / "run", 13
    # The environment is held (SIGSTOP, with a liveness bound long enough not to count as a
    # fault) while the commands go in, so the test does not race the run.
    proc = start("run", "--out", str(out), "--episodes", str(episodes), "--liveness", "120", *BUDGET)
    env = None
    try:
        wait_for_episodes(out, 2, AGENTS, proc)
        env = child_pid(out, "env")
        os.kill(env, signal.SIGSTOP)
        time.sleep(1.5)  # every agent has sent the environment its actor by now and waits, or is done with the episode
        status = run("status", "--run", str(out), "--json")
        assert status.returncode == 0, status.stderr
        state = json.loads(status.stdout)
        assert state["episodes"] == episodes and state["pending"] == [] and state["rollout"] == "environment"
        assert set(state["processes"]) == {"env", "agent/0", "agent/1", "agent/2"}
        phases = {role: p["phase"] for role, p in state["processes"].items()}
        # (an agent whose trajectory came before the environment stopped trains and waits in a consensus round)
        assert phases["env"] == "rollout" and all(
            p in ("rollout", "training", "done") or p.startswith("consensus round ") for p in phases.values()), phases
        at = state["episode"] + 2
        r = run("rollout", "--run", str(out), "--mode", "lockstep", "--at-episode", str(at + 1))
        assert r.returncode == 0 and r.stdout.strip() == f"episodes are played by lockstep from episode {at + 1} on", r.stderr
        r = run("rollout", "--run", str(out), "--mode", "environment", "--at-episode", str(at + 4))
        assert r.returncode == 0, r.stderr
        r = run("rollout", "--run", str(out), "--mode", "sideways")
        assert r.returncode == 2 and r.stderr.strip() == ("error: --mode: unknown rollout 'sideways'; choose environment or "
                                                         "lockstep")
        r = run("inject", "--run", str(out), "--agent", "1", "--behaviour", "adversarial", "--at-episode", str(at))
        assert r.returncode == 0, r.stderr
        assert r.stdout.strip() == f"agent 1 becomes adversarial at episode {at} (consensus round {2 * at})"
        bad = clean / "bad.yaml"
        bad.write_text("agents: 3\nedges: [[0, 1], [0, 0]]\n")
        r = run("topology", "apply", str(bad), "--run", str(out))
        assert r.returncode == 2 and r.stderr.strip().splitlines() == [
            f"error: {bad}: edge #1 [0, 0] is a self loop; remove it"], r.stderr
        r = run("topology", "apply", "ring-5", "--run", str(out))
        assert r.returncode == 2 and "graph has 5 agents but the run has 3" in r.stderr, r.stderr
        line = clean / "line.yaml"
        line.write_text("name: line-3\nagents: 3\nedges: [[0, 1], [1, 2]]\n")
        r = run("topology", "apply", str(line), "--run", str(out), "--at-episode", str(at + 3))
        assert r.returncode == 0, r.stderr
        r = run("inject", "--run", str(out), "--agent", "1", "--behaviour", "cooperative", "--at-episode", str(at + 6))
        assert r.returncode == 0, r.stderr
        r = run("inject", "--run", str(out), "--agent", "1", "--behaviour", "byzantine", "--at-episode", str(at - 2))
        assert r.returncode == 2 and "has already started" in r.stderr, r.stderr
        state = json.loads(run("status", "--run", str(out), "--json").stdout)
        assert state["pending"] == [
            {"agent": 1, "behaviour": "adversarial"},
            {"rollout": "lockstep"},
            {"topology": "line-3", "edges": [[0, 1], [1, 2]]},
            {"rollout": "environment"},
            {"agent": 1, "behaviour": "cooperative"},
        ]
        text = run("status", "--run", str(out)).stdout
        assert "agent/1" in text and "topology complete-3" in text and "pending" in text
        os.kill(env, signal.SIGCONT)
        err = finish(proc)
    finally:
        if env is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(env, signal.SIGCONT)
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    got = (out / "episodes.csv").read_text()
    rows = [line.split(",") for line in got.splitlines()[1:]]
    assert {r[2] for r in rows if r[1] == "1" and int(r[0]) in range(at, at + 6)} == {"adversarial"}
    assert {r[2] for r in rows if r[1] == "1" and int(r[0]) not in range(at, at + 6)} == {"cooperative"}
    assert {r[3] for r in rows if int(r[0]) >= at + 3} == {"line-3"}
    assert {r[3] for r in rows if int(r[0]) < at + 3} == {"complete-3"}
    assert got == reference(clean, episodes, config(clean, "scheduled", [
        {"episode": at, "agent": 1, "behaviour": "adversarial"},
        {"episode": at + 3, "topology": str(line)},
        {"episode": at + 6, "agent": 1, "behaviour": "cooperative"},
    ]))
    log = events(out)
    kinds = [e["event"] for e in log]
    assert kinds.count("inject") == 2 and kinds.count("topology") == 1 and kinds.count("fault") == 0
    assert kinds.count("rollout") == 2
    applied = [e for e in log if e["event"] == "applied"]
    assert [(e["episode"], e["round"]) for e in applied] == [(at, 2 * at), (at + 1, 2 * at + 2), (at + 3, 2 * at + 6),
                                                             (at + 4, 2 * at + 8), (at + 6, 2 * at + 12)]
    assert all("who" in e for e in log if e["event"] in ("inject", "topology"))


@pytest.mark.long
def test_killed_and_frozen_children_are_restarted_and_the_result_is_unchanged(clean):
    out, episodes = clean / "run", 45
    proc = start("run", "--out", str(out), "--episodes", str(episodes), "--liveness", "2", *BUDGET)
    victims = []
    try:
        for n, role in ((3, "agent --id 1"), (10, "env"), (17, "agent --id 2")):
            wait_for_episodes(out, n, AGENTS, proc)
            time.sleep(0.3)  # somewhere inside an episode
            pid = child_pid(out, role)
            victims.append(pid)
            os.kill(pid, signal.SIGSTOP if role == "agent --id 2" else signal.SIGKILL)
            deadline = time.monotonic() + 60
            while sum(e["event"] == "recovery" for e in events(out)) < len(victims):
                assert time.monotonic() < deadline, events(out)
                time.sleep(0.2)
        err = finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    faults = [e for e in events(out) if e["event"] == "fault"]
    recoveries = [e for e in events(out) if e["event"] == "recovery"]
    assert [f["process"] for f in faults] == ["agent/1", "env", "agent/2"]
    assert "SIGKILL" in faults[0]["reason"] and "SIGKILL" in faults[1]["reason"]
    assert "stopped answering" in faults[2]["reason"]
    assert [r["replayed_episode"] for r in recoveries] == [f["episode"] for f in faults]
    assert not any(pid in processes_mentioning(str(out)) for pid in victims)
    assert (out / "episodes.csv").read_text() == reference(clean, episodes, None, "--liveness", "2")


@pytest.mark.long
def test_killed_children_under_ppo_are_restarted_and_the_result_is_unchanged(clean):
    """The ppo learner over 4 grid copies with a strategic agent: kill -9 of an agent, then of the
    environment; the run replays their rounds and ends with the undisturbed run's numbers."""
    out, episodes = clean / "run", 24
    ppo = ["--learner", "ppo", "--worlds", "4", "--malicious", "0:strategic"]
    proc = start("run", "--out", str(out), "--episodes", str(episodes), "--liveness", "2", *BUDGET, *ppo)
    try:
        err = kill_agent_then_env(out, AGENTS, proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert [f["process"] for f in events(out) if f["event"] == "fault"] == ["agent/1", "env"]
    assert (out / "episodes.csv").read_text() == reference(clean, episodes, None, "--liveness", "2", *ppo)


def test_a_child_killed_while_the_run_gathers_its_processes_is_started_again(clean):
    """Killed before it said hello (importing torch, joining): restarted like any other, and the
    run's numbers are those of an undisturbed one."""
    out, episodes = clean / "run", 3
    proc = start("run", "--out", str(out), "--episodes", str(episodes), *BUDGET)
    try:
        deadline = time.monotonic() + 30
        while True:
            assert time.monotonic() < deadline, "agent 1 never started"
            try:
                pid = child_pid(out, "agent --id 1")
                break
            except (AssertionError, OSError):
                time.sleep(0.02)
        assert not (out / "episodes.csv").exists() or episodes_done(out, AGENTS) == 0
        os.kill(pid, signal.SIGKILL)
        err = finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    faults = [e for e in events(out) if e["event"] == "fault"]
    recoveries = [e for e in events(out) if e["event"] == "recovery"]
    assert [(f["process"], f["episode"]) for f in faults] == [("agent/1", 0)] and "SIGKILL" in faults[0]["reason"]
    assert [r["process"] for r in recoveries] == ["agent/1"] and recoveries[0]["replayed_episode"] is None
    assert (out / "episodes.csv").read_text() == reference(clean, episodes)


@pytest.mark.long
def test_a_hung_python_main_thread_is_recovered_like_a_killed_process(clean, monkeypatch):
    """Zenoh's threads keep a hung process's liveliness token alive; its own watchdog ends it
    after --hang-timeout without progress, and the run recovers it and finishes unchanged."""
    monkeypatch.setenv("SWARM_FAULT_INJECTION", "1")  # SIGUSR1 blocks a child's main thread for ever
    out, episodes = clean / "run", 8
    proc = start("run", "--out", str(out), "--episodes", str(episodes), "--hang-timeout", "3", *BUDGET)
    try:
        wait_for_episodes(out, 2, AGENTS, proc)
        pid = child_pid(out, "agent --id 1")
        os.kill(pid, signal.SIGUSR1)
        deadline = time.monotonic() + 60
        while not any(e["event"] == "recovery" for e in events(out)):
            assert time.monotonic() < deadline, events(out)
            time.sleep(0.2)
        err = finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    (fault,) = [e for e in events(out) if e["event"] == "fault"]
    assert fault["process"] == "agent/1" and "SIGKILL" in fault["reason"]
    assert "hung" in (out / "logs" / "agent-1.log").read_text()
    assert (out / "episodes.csv").read_text() == reference(clean, episodes)


@pytest.mark.long
def test_coordinator_killed_then_resumed(clean):
    out, episodes = clean / "run", 30
    proc = start("run", "--out", str(out), "--episodes", str(episodes), "--save-trajectories", *BUDGET)
    try:
        wait_for_episodes(out, 8, AGENTS, proc)
        children = processes_mentioning(f"--state-dir {out} ")
        assert len(children) == AGENTS + 2  # the environment, the agents and the fork server
        proc.kill()
        proc.communicate()
        deadline = time.monotonic() + 10
        while processes_mentioning(str(out)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not processes_mentioning(str(out)), "children outlived their coordinator"
    finally:
        if proc.poll() is None:
            proc.kill()
    stopped_at = episodes_done(out, AGENTS)
    assert stopped_at < episodes
    r = run("status", "--run", str(out))
    assert r.returncode == 2 and "swarm resume" in r.stderr, r.stderr
    r = run("resume", str(out), "--no-progress")
    assert r.returncode == 0, r.stderr
    assert (out / "episodes.csv").read_text() == reference(clean, episodes, None, "--save-trajectories")
    import numpy as np

    got, want = np.load(out / "trajectories.npz"), np.load(clean / "reference" / "trajectories.npz")
    for key in want.files:
        np.testing.assert_array_equal(got[key], want[key])
    resumed = [e for e in events(out) if e["event"] == "resume"]
    assert len(resumed) == 1 and resumed[0]["episode"] <= stopped_at
    r = run("resume", str(out))
    assert r.returncode == 2 and "nothing to resume" in r.stderr
