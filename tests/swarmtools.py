"""Helpers of the end-to-end swarm tests: start runs as real processes, find and clean them up."""

from __future__ import annotations

import atexit
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from warm import Warm

SWARM = [sys.executable, "-m", "consensus_swarm"]


def processes_mentioning(text: str) -> list[int]:
    """Pids of live (non-zombie) processes whose command line contains ``text``."""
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


def assert_nothing_left(tmp_path: Path) -> None:
    """Fail if a process started for this test outlives it (killing any such process first)."""
    deadline = time.monotonic() + 10
    while processes_mentioning(str(tmp_path)) and time.monotonic() < deadline:
        time.sleep(0.2)
    left = processes_mentioning(str(tmp_path))
    for pid in left:
        try:
            os.kill(pid, signal.SIGCONT)
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert not left, f"processes left behind: {left}"


CONTROLS = ("status", "inject", "rollout", "topology", "defend")  # an operator's commands to a live run


def run(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    """``swarm ARGS`` as a fresh program; a run in one process (``run ... --transport inproc``, the
    reference a swarm run is held against) and an operator's command to a run (``status``,
    ``inject``, ...: each opens its own session on the run's bus and closes it) in this process
    instead: the same code through the CLI's own entry, without the half second or more a fresh
    program spends starting; a swarm run (``run``, ``resume``) forked from a warm process
    (tests/warm.py), without the 2 s more its fork server spends importing torch."""
    transports = [args[i + 1] for i, a in enumerate(args[:-1]) if a == "--transport"]
    if args[:1] == ("run",) and transports[-1:] == ["inproc"]:
        return in_this_process(*args)
    if args[:1] and args[0] in CONTROLS and "--watch" not in args:
        return in_this_process(*args)
    if args[:1] in (("run",), ("resume",)) and (done := WARM.run(args, timeout)) is not None:
        return done
    return subprocess.run([*SWARM, *args], capture_output=True, text=True, timeout=timeout)


WARM = Warm()  # this worker's warm process for `swarm run` and `swarm resume` (tests/warm.py)
atexit.register(WARM.close)


def in_this_process(*args: str) -> subprocess.CompletedProcess:
    """``swarm ARGS`` in this process (typer's test runner), as :func:`subprocess.run` reports it."""
    from typer.testing import CliRunner

    from consensus_swarm.swarm.cli import app

    result = CliRunner().invoke(app, [str(a) for a in args], catch_exceptions=False)
    return subprocess.CompletedProcess(["swarm", *args], result.exit_code, result.stdout, result.stderr)


def issue(key: Path, run_id: str, agents: int, role: str, out: Path) -> Path:
    """``swarm credentials issue``: what an operator runs for each host; the file it wrote."""
    r = run("credentials", "issue", "--secret-file", str(key), "--run", run_id, "--agents", str(agents), "--role", role,
            "-o", str(out))
    assert r.returncode == 0, r.stderr
    return out


def _interruptible() -> None:  # in the child: take Ctrl-C even if the test runner was started ignoring it
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(*args: str) -> subprocess.Popen:
    """``swarm ARGS`` going on, its stdout and stderr pipes (text); a run (``run``, ``resume``)
    forked from this worker's warm process (tests/warm.py), anything else a fresh program."""
    if args[:1] in (("run",), ("resume",)) and (proc := WARM.start(args)) is not None:
        return proc
    return subprocess.Popen([*SWARM, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_interruptible)


def episodes_done(out: Path, agents: int) -> int:
    csv = out / "episodes.csv"
    return max(len(csv.read_text().splitlines()) - 1, 0) // agents if csv.exists() else 0


def wait_for_episodes(out: Path, n: int, agents: int, proc: subprocess.Popen, timeout: float = 120) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        done = episodes_done(out, agents)
        if done >= n:
            return done
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.1)
    raise AssertionError(f"no {n} episodes within {timeout} s")


def child_pid(out: Path, role_args: str) -> int:
    """The pid of the child of the run in ``out`` whose command line holds ``role_args``."""
    pids = [
        p for p in processes_mentioning(f"--state-dir {out} ")
        if f" {role_args} " in Path(f"/proc/{p}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    ]
    assert len(pids) == 1, pids
    return pids[0]


def kill_agent_then_env(out: Path, agents: int, proc: subprocess.Popen) -> str:
    """kill -9 agent 1 once 3 episodes are done, the environment once 9 are, each inside a round,
    waiting for each recovery (60 s at most); then the run's stderr, once it ended."""
    for n, (role, count) in zip((3, 9), (("agent --id 1", 1), ("env", 2)), strict=True):
        wait_for_episodes(out, n, agents, proc)
        time.sleep(0.2)  # somewhere inside a round
        os.kill(child_pid(out, role), signal.SIGKILL)
        deadline = time.monotonic() + 60
        while sum(e["event"] == "recovery" for e in events(out)) < count:
            assert time.monotonic() < deadline, events(out)
            time.sleep(0.2)
    return finish(proc)


def finish(proc: subprocess.Popen, timeout: float = 180) -> str:
    """Wait for a started run; return its stderr (killing it if it overruns)."""
    try:
        _, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return err


def assert_same_files(a: Path, b: Path, *names: str) -> None:
    """Each of ``names`` byte for byte the same in run directories ``a`` and ``b`` (a swarm run and its
    in-process reference)."""
    for name in names:
        assert (a / name).read_text() == (b / name).read_text(), name


def events(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
