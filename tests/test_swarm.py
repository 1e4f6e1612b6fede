"""The swarm end to end on loopback: same numbers as the in-process runner, clean shutdown,
failure detection, isolation of concurrent runs, garbage on the bus."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

SWARM = [sys.executable, "-m", "coordinator"]
SMALL = ["--agents", "4", "--episodes", "2", "--steps", "15", "--no-progress"]


def processes_mentioning(text: str) -> list[int]:
    """Pids of live processes whose command line contains ``text``."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = (entry / "stat").read_text().split(")")[-1].split()[0]
        except OSError:
            continue
        if text in cmdline and state != "Z":
            pids.append(int(entry.name))
    return pids


@pytest.fixture
def clean(tmp_path):
    """Fail the test if any process started for it outlives it (and kill such processes)."""
    yield tmp_path
    deadline = time.monotonic() + 10
    while processes_mentioning(str(tmp_path)) and time.monotonic() < deadline:
        time.sleep(0.2)
    left = processes_mentioning(str(tmp_path))
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert not left, f"processes left behind: {left}"


def swarm_run(out: Path, *args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*SWARM, "run", "--out", str(out), *SMALL, *args], capture_output=True, text=True, timeout=timeout
    )


@pytest.mark.parametrize("schedule", ["episode", "step"])
@pytest.mark.parametrize("topology", ["complete", "ring"])
@pytest.mark.parametrize("malicious", [False, True], ids=["cooperative", "malicious"])
def test_swarm_equals_inproc(clean, schedule, topology, malicious):
    """For the same config and seed both transports write byte-identical episodes.csv."""
    ring = clean / "ring-4.yaml"
    ring.write_text("agents: 4\nedges: [[0, 1], [1, 2], [2, 3], [3, 0]]\n")
    args = ["--schedule", schedule, "--seed", "3"]
    if topology == "ring":
        args += ["--topology", str(ring)]
    if malicious:
        args += ["--malicious", "0"]
    zen = swarm_run(clean / "zenoh", *args, "--transport", "zenoh")
    assert zen.returncode == 0, zen.stderr
    inp = swarm_run(clean / "inproc", *args, "--transport", "inproc")
    assert inp.returncode == 0, inp.stderr
    a = (clean / "zenoh" / "episodes.csv").read_text()
    b = (clean / "inproc" / "episodes.csv").read_text()
    assert a == b
    assert len(a.splitlines()) == 1 + 2 * 4
    behaviours = {line.split(",")[2] for line in a.splitlines()[1:] if line.split(",")[1] == "0"}
    assert behaviours == ({"malicious"} if malicious else {"cooperative"})
    logs = sorted(p.name for p in (clean / "zenoh" / "logs").glob("*.log"))
    assert logs == ["agent-0.log", "agent-1.log", "agent-2.log", "agent-3.log", "env.log"]


def test_trajectories_equal_across_transports(clean):
    import numpy as np

    for transport in ("zenoh", "inproc"):
        r = swarm_run(clean / transport, "--transport", transport, "--save-trajectories", "--malicious", "1")
        assert r.returncode == 0, r.stderr
    a = np.load(clean / "zenoh" / "trajectories.npz")
    b = np.load(clean / "inproc" / "trajectories.npz")
    for key in ("positions", "actions", "rewards", "predicted_rewards", "lengths"):
        np.testing.assert_array_equal(a[key], b[key])


def start_long_run(out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [*SWARM, "run", "--out", str(out), "--agents", "3", "--episodes", "500", "--steps", "200", "--no-progress", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def wait_for_episodes(out: Path, n: int, proc: subprocess.Popen, timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    csv = out / "episodes.csv"
    while time.monotonic() < deadline:
        if csv.exists() and len(csv.read_text().splitlines()) > n * 3:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.2)
    raise AssertionError(f"no {n} episodes within {timeout} s")


def child_pid(out: Path, role_args: str) -> int:
    pids = [p for p in processes_mentioning(f"--run-dir {out} ") if role_args in Path(f"/proc/{p}/cmdline").read_bytes().replace(b"\0", b" ").decode()]
    assert len(pids) == 1, pids
    return pids[0]


@pytest.mark.parametrize("victim", ["agent --id 1", "env"])
def test_dead_child_stops_the_run_naming_it(clean, victim):
    out = clean / "run"
    proc = start_long_run(out)
    try:
        wait_for_episodes(out, 2, proc)
        pid = child_pid(out, f" {victim} ")
        os.kill(pid, signal.SIGKILL)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1
    name = "agent 1" if victim.startswith("agent") else "environment"
    assert f"error: {name} (pid {pid}) was killed by signal SIGKILL" in err, err
    assert len(err.strip().splitlines()) == 1, err
    assert len((out / "episodes.csv").read_text().splitlines()) > 2 * 3  # what was collected is kept


def test_ctrl_c_stops_everything_and_keeps_results(clean):
    out = clean / "run"
    proc = start_long_run(out)
    try:
        wait_for_episodes(out, 2, proc)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "interrupted after" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["episodes"] >= 2


def test_two_concurrent_runs_do_not_interfere(clean):
    procs = {
        seed: subprocess.Popen([*SWARM, "run", "--out", str(clean / f"z{seed}"), *SMALL, "--seed", str(seed)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for seed in (1, 2)
    }
    for seed, proc in procs.items():
        _, err = proc.communicate(timeout=240)
        assert proc.returncode == 0, err
    for seed in (1, 2):
        r = swarm_run(clean / f"i{seed}", "--seed", str(seed), "--transport", "inproc")
        assert r.returncode == 0, r.stderr
        assert (clean / f"z{seed}" / "episodes.csv").read_text() == (clean / f"i{seed}" / "episodes.csv").read_text()
    assert (clean / "z1" / "episodes.csv").read_text() != (clean / "z2" / "episodes.csv").read_text()
    hubs = {json.loads((clean / f"z{s}" / "run.json").read_text())["hub"] for s in (1, 2)}
    assert len(hubs) == 2


def test_garbage_on_the_bus_is_dropped(clean):
    """Bytes that are not messages, on every key the run listens to, change nothing."""
    import zenoh

    from protocol.bus import zenoh_config
    from protocol.keys import Keys

    out = clean / "run"
    proc = start_long_run(out, "--episodes", "6", "--steps", "40")
    try:
        deadline = time.monotonic() + 60
        while not (out / "run.json").exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        info = json.loads((out / "run.json").read_text())
        keys = Keys(info["run_id"])
        targets = [keys.state, keys.control, keys.hello, keys.episode, keys.failure] + [
            k for i in range(3) for k in (keys.action(i), keys.params(i), keys.report(i))
        ]
        with zenoh.open(zenoh_config(listen=["tcp/127.0.0.1:0"], connect=[info["hub"]])) as session:
            wait_for_episodes(out, 1, proc)
            for n in range(20):
                for key in targets:
                    session.put(key, [b"\x00garbage", b"\x93\x01\x02\x03", b'{"v": 1}'][n % 3])
                time.sleep(0.05)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    ref = subprocess.run([*SWARM, "run", "--out", str(clean / "ref"), "--agents", "3", "--episodes", "6", "--steps", "40",
                          "--no-progress", "--transport", "inproc"], capture_output=True, text=True, timeout=120)
    assert ref.returncode == 0, ref.stderr
    assert (out / "episodes.csv").read_text() == (clean / "ref" / "episodes.csv").read_text()
    env_stats = json.loads((out / "logs" / "env.stats.json").read_text())
    assert env_stats["garbage_dropped"] > 0
