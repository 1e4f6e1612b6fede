"""Processes that the coordinator did not start (``--spawn env``), through a router (with per-role
access control in the first test), on loopback:
a remote agent that is killed and started again by hand rejoins, the episode is replayed, and
the numbers are those of the local run; a second process claiming the same agent id is refused."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import pytest
from swarmtools import SWARM, events, issue, run, wait_for_episodes

from consensus_swarm.protocol.bus import free_port

ARGS = ["--agents", "3", "--episodes", "60", "--steps", "40", "--seed", "3", "--no-progress", "--liveness", "2"]


def start(log: Path, *args: str) -> subprocess.Popen:
    with open(log, "a") as f:
        return subprocess.Popen([*SWARM, *args], stdout=f, stderr=subprocess.STDOUT, text=True)


def reap(procs: dict[str, subprocess.Popen]) -> None:
    for p in procs.values():
        if p.poll() is None:
            p.kill()
            p.wait()


def assert_equals_inproc(out: Path, ref: Path, args: list[str]) -> None:
    r = run("run", "--out", str(ref), *args, "--transport", "inproc")
    assert r.returncode == 0, r.stderr
    assert (out / "episodes.csv").read_text() == (ref / "episodes.csv").read_text()


@pytest.mark.long
def test_remote_agents_rejoin_after_a_kill(clean):
    key, port = clean / "run.key", free_port()
    hub = f"tcp/127.0.0.1:{port}"
    assert run("secret", str(key)).returncode == 0
    procs: dict[str, subprocess.Popen] = {}

    creds = {i: issue(key, "remote", 3, f"agent/{i}", clean / f"agent-{i}.cred") for i in range(3)}
    # the router admits each role as its own user and lets it send on its own keys only: a Zenoh
    # config that names no user makes every process log in as its role
    acl = run("credentials", "acl", "--secret-file", str(key), "--run", "remote", "--agents", "3",
              "--users", str(clean / "users.txt"), "-o", str(clean / "acl.json"))
    assert acl.returncode == 0, acl.stderr
    roles_config = clean / "client-roles.json5"
    roles_config.write_text('{ mode: "client" }\n')

    def agent(i: int) -> subprocess.Popen:
        return start(clean / f"agent-{i}.log", "agent", "--id", str(i), "--connect", hub, "--run", "remote",
                     "--credentials", str(creds[i]), "--state-dir", str(clean / f"host-{i}"), "--zenoh-config", str(roles_config))

    try:
        procs["router"] = start(clean / "router.log", "router", "--listen", hub, "--users", str(clean / "users.txt"),
                                "--acl", str(clean / "acl.json"))
        procs.update({f"agent/{i}": agent(i) for i in range(3)})
        out = clean / "run"
        procs["coordinator"] = coord = start(clean / "coordinator.log", "run", "--out", str(out), *ARGS, "--connect", hub,
                                             "--spawn", "env", "--run-id", "remote", "--secret-file", str(key),
                                             "--zenoh-config", str(roles_config))
        wait_for_episodes(out, 3, 3, coord)
        # an impostor with the same id is turned away while agent 1 is in the run
        impostor = subprocess.run(
            [
                *SWARM,
                "agent",
                "--id",
                "1",
                "--connect",
                hub,
                "--run",
                "remote",
                "--credentials",
                str(creds[1]),
                "--zenoh-config",
                str(roles_config),
                "--state-dir",
                str(clean / "impostor"),
                "--join-timeout",
                "3",
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert impostor.returncode == 1 and "agent/1 is not awaited now" in impostor.stderr, impostor.stderr
        procs["agent/1"].send_signal(signal.SIGKILL)
        procs["agent/1"].wait()
        time.sleep(0.5)
        procs["agent/1"] = agent(1)  # what systemd's Restart=on-failure does
        coord.wait(timeout=240)
        assert coord.returncode == 0, (clean / "coordinator.log").read_text()
        for i in range(3):
            assert procs[f"agent/{i}"].wait(timeout=30) == 0, (clean / f"agent-{i}.log").read_text()
    finally:
        reap(procs)
    assert_equals_inproc(out, clean / "ref", ARGS)
    log = events(out)
    assert [e["process"] for e in log if e["event"] == "recovery"] == ["agent/1"]
    assert sum(1 for e in log if e["event"] == "join" and e["process"] == "agent/1") == 2
    info = json.loads((out / "run.json").read_text())
    assert info["spawn"] == "env" and not info["embedded_hub"] and info["run_id"] == "remote"


@pytest.mark.long
def test_a_remote_run_resumes_after_its_coordinator_is_killed(clean):
    key, hub = clean / "run.key", f"tcp/127.0.0.1:{free_port()}"
    assert run("secret", str(key)).returncode == 0
    args = ["--agents", "2", "--episodes", "40", "--steps", "40", "--seed", "5", "--no-progress"]
    procs: dict[str, subprocess.Popen] = {}

    creds = {i: issue(key, "again", 2, f"agent/{i}", clean / f"agent-{i}.cred") for i in range(2)}

    def agent(i: int) -> subprocess.Popen:
        return start(clean / f"agent-{i}.log", "agent", "--id", str(i), "--connect", hub, "--run", "again",
                     "--credentials", str(creds[i]), "--state-dir", str(clean / f"host-{i}"))

    out = clean / "run"
    try:
        procs["router"] = start(clean / "router.log", "router", "--listen", hub)
        procs.update({f"agent/{i}": agent(i) for i in range(2)})
        procs["coordinator"] = coord = start(clean / "coordinator.log", "run", "--out", str(out), *args, "--connect", hub,
                                             "--spawn", "env", "--run-id", "again", "--secret-file", str(key))
        wait_for_episodes(out, 3, 2, coord)
        coord.send_signal(signal.SIGKILL)
        coord.wait()
        for i in range(2):  # the agents see the coordinator go, and stop (exit 3: systemd restarts them)
            assert procs[f"agent/{i}"].wait(timeout=60) == 3
        procs.update({f"agent/{i}": agent(i) for i in range(2)})
        procs["resumed"] = resumed = start(clean / "resume.log", "resume", str(out), "--no-progress")
        assert resumed.wait(timeout=240) == 0, (clean / "resume.log").read_text()
        for i in range(2):
            assert procs[f"agent/{i}"].wait(timeout=30) == 0, (clean / f"agent-{i}.log").read_text()
    finally:
        reap(procs)
    assert_equals_inproc(out, clean / "ref", args)
    assert json.loads((out / "run.json").read_text())["run_id"] == "again"
    assert [e["event"] for e in events(out)].count("resume") == 1
