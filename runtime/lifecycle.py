"""Children that do not outlive the process that started them."""

from __future__ import annotations

import ctypes
import functools
import signal

_PR_SET_PDEATHSIG = 1


def _set_parent_death_signal(sig: int) -> None:  # runs in the child between fork and exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, sig)
    except OSError:  # not Linux: the children's own watch of the coordinator still applies
        pass


def die_with_parent(sig: signal.Signals = signal.SIGKILL):
    """A ``preexec_fn`` for ``subprocess.Popen``: the child gets ``sig`` when its parent dies."""
    return functools.partial(_set_parent_death_signal, int(sig))


def start_ticks(pid: int | None = None) -> int | None:
    """When process ``pid`` (this one by default) started, in clock ticks since boot (Linux), so a
    pid reused by another process is told apart; None where ``/proc`` does not say."""
    try:
        stat = open(f"/proc/{pid or 'self'}/stat").read()
        return int(stat.rsplit(")", 1)[1].split()[19])  # field 22, counted after the command name
    except (OSError, ValueError, IndexError):
        return None
