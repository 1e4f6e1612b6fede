"""Children started without running Python between fork and exec, that still die with their parent;
a block that Ctrl-C does not cut in two."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from consensus_swarm.protocol.bus import free_port
from consensus_swarm.runtime.lifecycle import PARENT_DEATH_ENV, interrupt_deferred

ROOT = Path(__file__).resolve().parents[1]


def gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return True
    return state in ("Z", "X")  # a zombie no reaper has collected yet is dead too


def test_launch_passes_no_preexec_fn(monkeypatch, tmp_path):
    """A ``preexec_fn`` makes Python fork and run Python code in the child while the coordinator's
    Zenoh threads may hold locks; launch asks for the parent-death signal through the environment."""
    import consensus_swarm.coordinator.children as children

    seen = {}

    class Fake:
        def __init__(self, cmd, **kwargs):
            seen.update(kwargs, cmd=cmd)

    monkeypatch.setattr(children.subprocess, "Popen", Fake)
    children.launch(["swarm", "env"], tmp_path / "log", signal.SIGTERM)
    assert seen.get("preexec_fn") is None and seen["start_new_session"] is True
    assert seen["env"][PARENT_DEATH_ENV] == f"{int(signal.SIGTERM)}:{os.getpid()}"


def test_a_launched_child_dies_with_its_parent(clean):
    tmp_path = clean
    parent_code = (
        "import sys, time; from pathlib import Path; from consensus_swarm.coordinator.children import launch, swarm_command; "
        f"p = launch(swarm_command() + ['router', '--listen', 'tcp/127.0.0.1:{free_port()}'], Path(r'{tmp_path}') / "
        "'router.log'); "
        "print(p.pid, flush=True); time.sleep(600)"
    )
    parent = subprocess.Popen([sys.executable, "-c", parent_code], stdout=subprocess.PIPE, text=True, cwd=ROOT,
                              env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        child = int(parent.stdout.readline())
        deadline = time.monotonic() + 60
        while "router listening" not in (tmp_path / "router.log").read_text(errors="replace"):
            assert time.monotonic() < deadline and not gone(child), (tmp_path / "router.log").read_text()
            time.sleep(0.1)
        parent.kill()
        parent.wait()
        deadline = time.monotonic() + 10
        while not gone(child):
            assert time.monotonic() < deadline, "the child outlived its parent"
            time.sleep(0.05)
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()


def test_a_child_whose_parent_died_before_it_asked_takes_the_signal_at_once():
    code = "from consensus_swarm.runtime.lifecycle import adopt_parent_death; adopt_parent_death(); print('alive')"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60,
                       env={**os.environ, "PYTHONPATH": str(ROOT), PARENT_DEATH_ENV: f"{int(signal.SIGTERM)}:1"})
    assert r.returncode == -signal.SIGTERM and "alive" not in r.stdout


def test_a_child_that_dies_is_described_with_its_own_error_line(tmp_path):
    """A child's last ``error:`` line (a full disk, say) is in the coordinator's one line about it."""
    from consensus_swarm.coordinator.children import Child, last_error_line

    log = tmp_path / "agent-0.log"
    log.write_text("2026 agent/0 INFO joined\nTraceback (most recent call last):\n  ...\n"
                   "error: cannot write /run/x.pt: No space left on device\n")
    proc = subprocess.Popen([sys.executable, "-c", "raise SystemExit(1)"])
    proc.wait()
    line = Child("agent/0", proc, log).describe_exit()
    assert "exited with code 1 (cannot write /run/x.pt: No space left on device); see " in line, line
    assert last_error_line(tmp_path / "missing.log") is None
    log.write_text("no error line here\n")
    assert "exited with code 1; see" in Child("agent/0", proc, log).describe_exit()


def test_a_ctrl_c_inside_a_deferred_block_is_raised_once_the_block_is_done():
    """Recording an episode (coordinator/outputs.py) must not stop between two of its files: the
    Ctrl-C waits, then is raised as a KeyboardInterrupt; outside such a block it acts at once."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    done = []
    try:
        with pytest.raises(KeyboardInterrupt):
            with interrupt_deferred():
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)  # the handler has run by now: it held the signal back
                done.append("whole")
        assert done == ["whole"]
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        with interrupt_deferred():
            done.append("no signal")  # nothing raised
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
            done.append("not reached")
        assert done == ["whole", "no signal"]
    finally:
        signal.signal(signal.SIGINT, before)
