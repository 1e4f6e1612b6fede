"""The fork server: children forked from one process that imported torch once, adopted by the
coordinator as if it had started them itself, and a run that outlives the fork server."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from swarmtools import child_pid, processes_mentioning, run, start, wait_for_episodes

from consensus_swarm.protocol.bus import free_port

ROOT = Path(__file__).resolve().parents[1]

# In a process of its own (a subreaper adopts every orphan below it: not the test runner's business).
SCRIPT = r"""
import json, os, signal, subprocess, sys, time
from pathlib import Path
from consensus_swarm.coordinator.children import swarm_command
from consensus_swarm.runtime.forkserver import ForkServer, ForkServerGone
from consensus_swarm.runtime.lifecycle import become_subreaper

tmp, port, port2 = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
assert become_subreaper()
server = ForkServer(swarm_command() + ["fork-server", "--state-dir", str(tmp)], tmp / "fork-server.log",
                    {**os.environ, "SWARM_PARENT_DEATH": f"9:{os.getpid()}"})
out = {}
quick = server.start(["secret", str(tmp / "secret")], tmp / "secret.log")
out["quick"] = quick.wait(timeout=60)
out["secret_mode"] = oct((tmp / "secret").stat().st_mode & 0o777)
bad = server.start(["run", "--agents", "0"], tmp / "bad.log")
out["bad"] = bad.wait(timeout=60)
router = server.start(["router", "--listen", f"tcp/127.0.0.1:{port}"], tmp / "router.log")
deadline = time.monotonic() + 60


def listening(log):  # (the forked child opens its log itself: it may not be there yet)
    return log.exists() and "router listening" in log.read_text(errors="replace")


while not listening(tmp / "router.log") and time.monotonic() < deadline:
    time.sleep(0.05)
stat = Path(f"/proc/{router.pid}/stat").read_text().rsplit(")", 1)[1].split()
out["router_parent"], out["me"] = int(stat[1]), os.getpid()
out["router_session_leader"] = int(stat[3]) == router.pid
out["router_cmdline"] = Path(f"/proc/{router.pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
out["router_running"] = router.poll() is None
server.proc.kill()  # the fork server dies: its children are not its own
server.proc.wait()
time.sleep(0.5)
out["router_outlives_server"] = router.poll() is None
try:
    server.start(["secret", str(tmp / "other")], tmp / "other.log")
    out["gone"] = None
except ForkServerGone as exc:
    out["gone"] = str(exc)
router.send_signal(signal.SIGTERM)
try:
    out["router_exit"] = router.wait(timeout=30)
except subprocess.TimeoutExpired:
    router.kill()
    out["router_exit"] = router.wait()
server = ForkServer(swarm_command() + ["fork-server", "--state-dir", str(tmp)], tmp / "fork-server.log",
                    {**os.environ, "SWARM_PARENT_DEATH": f"9:{os.getpid()}"})
orphan = server.start(["router", "--listen", f"tcp/127.0.0.1:{port2}"], tmp / "orphan.log")
while not listening(tmp / "orphan.log") and time.monotonic() < deadline + 60:
    time.sleep(0.05)
out["orphan"] = orphan.pid
print(json.dumps(out), flush=True)
os.kill(os.getpid(), signal.SIGKILL)  # the coordinator dies: its forked children die with it
"""


def gone(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except OSError:
        return True


@pytest.mark.long
def test_fork_server_children_are_the_coordinators_own(clean):
    """A forked child: set up as a fresh program (own session, its log, its command line in ps,
    the parent-death signal of the coordinator), adopted by the coordinator, which reads its exit
    code (0, a usage error's 2, a signal's) and signals it; it outlives the fork server (a server
    that is gone says so), not the coordinator."""
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(clean), str(free_port()), str(free_port())],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=180,
    )
    assert proc.returncode == -9, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    deadline = time.monotonic() + 10
    while not gone(out["orphan"]) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert gone(out["orphan"]), "a forked child outlived the coordinator"
    assert out["quick"] == 0 and out["secret_mode"] == "0o600"
    assert out["bad"] == 2 and "error: --agents" in (clean / "bad.log").read_text()
    assert out["router_parent"] == out["me"] and out["router_session_leader"] and out["router_running"]
    assert "/swarm router --listen tcp/127.0.0.1:" in out["router_cmdline"]
    assert out["router_outlives_server"] and "the fork server has exited" in out["gone"]
    assert out["router_exit"] == 0 or out["router_exit"] < 0


@pytest.mark.long
def test_a_run_outlives_its_fork_server(clean):
    """Kill the fork server, then an agent: the run restarts the agent as a fresh program, says so,
    and its numbers are those of the in-process runner."""
    out = clean / "zenoh"
    # (30 episodes: the agent is killed well before the run's end; with 6, a run that had started
    # quickly could be done before the kill, and never need the fork server)
    args = ["--agents", "2", "--episodes", "30", "--steps", "60", "--no-progress", "--seed", "4"]
    proc = start("run", "--out", str(out), *args)
    try:
        wait_for_episodes(out, 1, 2, proc)
        agent = child_pid(out, "agent --id 1")
        assert int(Path(f"/proc/{agent}/stat").read_text().rsplit(")", 1)[1].split()[1]) == proc.pid
        (server,) = processes_mentioning(f"fork-server --state-dir {out.absolute()}")
        os.kill(server, 9)
        time.sleep(0.3)
        os.kill(agent, 9)
        _, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "fork server has exited" in err
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    assert any(e["event"] == "recovery" and e["process"] == "agent/1" for e in events)
    assert any(e["event"] == "warning" and "fork server" in e["reason"] for e in events)
    inproc = run("run", "--out", str(clean / "inproc"), *args, "--transport", "inproc")
    assert inproc.returncode == 0, inproc.stderr
    assert (out / "episodes.csv").read_text() == (clean / "inproc" / "episodes.csv").read_text()
