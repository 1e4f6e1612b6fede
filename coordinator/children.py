"""Child processes: starting them as fresh programs, describing how they ended, stopping them.

The swarm runner supervises its environment and agent processes with these; ``swarm reproduce``
its ``swarm run`` children.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from consensus_swarm.runtime import roles
from consensus_swarm.runtime.lifecycle import parent_death_env
from consensus_swarm.runtime.waits import Deadline


class SwarmError(RuntimeError):
    """The swarm cannot go on; the message names the process at fault."""


class ChildLost(Exception):
    """A child died or froze; the run can recover by restarting it."""

    def __init__(self, role: str, why: str) -> None:
        super().__init__(why)
        self.role = role


def swarm_command() -> list[str]:
    """How to start this program again: the ``swarm`` script beside the interpreter, else ``-m``."""
    script = Path(sys.executable).with_name("swarm")
    if script.exists():
        return [sys.executable, str(script)]
    found = shutil.which("swarm")
    return [sys.executable, found] if found else [sys.executable, "-m", "consensus_swarm"]


def child_env(parent_death: signal.Signals = signal.SIGKILL) -> dict[str, str]:
    """The environment of a process this one starts: its own, unbuffered output, and ``parent_death``
    when this process dies."""
    return {**os.environ, "PYTHONUNBUFFERED": "1", **parent_death_env(parent_death)}


def launch(
    cmd: list[str], log_path: Path, parent_death: signal.Signals = signal.SIGKILL, append: bool = True
) -> subprocess.Popen:
    """Start ``cmd`` (a ``swarm`` command) as a fresh program in a session of its own, its output
    appended to ``log_path`` (or replacing it); it gets ``parent_death`` when this process dies.

    No ``preexec_fn``: Python then forks with vfork/posix_spawn and runs no Python code before
    the exec, which is safe while this process holds a Zenoh session (its threads). The child
    sets its parent-death signal itself (:func:`runtime.lifecycle.adopt_parent_death`)."""
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with open(log_path, "ab" if append else "wb") as log:
        return subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
            env=child_env(parent_death),
        )


def describe_exit(returncode: int) -> str:
    """``was killed by signal SIGKILL``, ``exited with code 1``."""
    return f"was killed by signal {signal.Signals(-returncode).name}" if returncode < 0 else f"exited with code {returncode}"


def stop(procs: list[subprocess.Popen], grace: float, sig: signal.Signals = signal.SIGTERM) -> None:
    """Send ``sig`` to every process still running; kill what has not gone within ``grace`` seconds."""
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(sig)
    deadline = Deadline(grace)
    for proc in procs:
        try:
            proc.wait(timeout=max(deadline.remaining, 0.1))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@dataclass
class Child:
    role: str  # "env" or "agent/<i>"
    proc: subprocess.Popen
    log_path: Path
    restarts: int = 0

    def describe_exit(self) -> str:
        said = last_error_line(self.log_path)
        return (f"{roles.describe(self.role)} (pid {self.proc.pid}) {describe_exit(self.proc.returncode)}"
                f"{f' ({said})' if said else ''}; see {self.log_path}")


def last_error_line(log_path: Path, tail: int = 8192) -> str | None:
    """The last ``error: ...`` line a child wrote to its log (its own one-line reason, e.g. a full
    disk), without the prefix; None if it wrote none or the log cannot be read."""
    try:
        with open(log_path, "rb") as f:
            f.seek(max(f.seek(0, 2) - tail, 0))
            text = f.read().decode("utf-8", "replace")
    except OSError:
        return None
    lines = [line.strip() for line in text.splitlines() if line.strip().startswith("error: ")]
    return lines[-1][len("error: "):][:300] if lines else None
