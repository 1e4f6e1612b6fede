"""Children that do not outlive the process that started them.

A child is started as a fresh program with no Python code run between fork and exec (so the
parent's threads, Zenoh's among them, cannot leave a lock held in it): the parent names the
signal and its own pid in the child's environment (:func:`parent_death_env`), and the child asks
the kernel for that signal as its first act (:func:`adopt_parent_death`, from the ``swarm`` entry
point).

And a block that Ctrl-C does not cut in two (:func:`interrupt_deferred`).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import threading
from collections.abc import Iterator

_PR_SET_PDEATHSIG = 1
_PR_SET_CHILD_SUBREAPER = 36
PARENT_DEATH_ENV = "SWARM_PARENT_DEATH"


def _prctl(option: int, value: int) -> int:
    """Linux ``prctl(option, value)``; raises OSError (or AttributeError) where there is none."""
    return ctypes.CDLL("libc.so.6", use_errno=True).prctl(option, value, 0, 0, 0)


def become_subreaper() -> bool:
    """Make this process adopt its orphaned descendants (Linux ``PR_SET_CHILD_SUBREAPER``): the
    fork server's children (:mod:`runtime.forkserver`); False where the kernel cannot."""
    try:
        return _prctl(_PR_SET_CHILD_SUBREAPER, 1) == 0
    except (OSError, AttributeError):
        return False


def parent_death_env(sig: signal.Signals = signal.SIGKILL) -> dict[str, str]:
    """The environment entry that makes a child started from this process get ``sig`` when it dies."""
    return {PARENT_DEATH_ENV: f"{int(sig)}:{os.getpid()}"}


def adopt_parent_death() -> None:
    """In a child: get the signal its parent asked for (:func:`parent_death_env`) when the parent
    dies (Linux ``PR_SET_PDEATHSIG``); if the parent died before this ran, take the signal now."""
    value = os.environ.pop(PARENT_DEATH_ENV, None)
    if not value:
        return
    try:
        sig, parent = (int(v) for v in value.split(":"))
    except ValueError:
        return
    try:
        _prctl(_PR_SET_PDEATHSIG, sig)
    except (OSError, AttributeError):  # not Linux: the children's own watch of the coordinator still applies
        return
    if os.getppid() != parent:  # orphaned already, between exec and the prctl
        os.kill(os.getpid(), sig)


def _stat_fields(pid: int | None) -> list[str] | None:
    """The fields of ``/proc/PID/stat`` after the command name (field 3, the state, first); None
    where ``/proc`` does not say (no such process, not Linux)."""
    try:
        with open(f"/proc/{pid or 'self'}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def is_zombie(pid: int) -> bool:
    """Whether ``pid`` has exited and waits for its parent to reap it (Linux): the pid answers
    signals but no program runs, as when its parent was killed too and nothing reaps orphans."""
    fields = _stat_fields(pid)
    return bool(fields) and fields[0] == "Z"


def start_ticks(pid: int | None = None) -> int | None:
    """When process ``pid`` (this one by default) started, in clock ticks since boot (Linux), so a
    pid reused by another process is told apart; None where ``/proc`` does not say."""
    fields = _stat_fields(pid)
    try:
        return int(fields[19])  # field 22, counted after the command name
    except (TypeError, ValueError, IndexError):
        return None


@contextlib.contextmanager
def interrupt_deferred() -> Iterator[None]:
    """Hold Ctrl-C (SIGINT) back until the block is done, then raise it (:class:`KeyboardInterrupt`).

    For a block that must happen whole or not at all, such as recording an episode in every one
    of a run's files and in what the run's summary counts. Outside the main thread, or where
    SIGINT is not Python's default handler, the block runs as it is."""
    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGINT) is not \
            signal.default_int_handler:
        yield
        return
    held: list[int] = []
    signal.signal(signal.SIGINT, lambda signum, frame: held.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if held:
        raise KeyboardInterrupt
