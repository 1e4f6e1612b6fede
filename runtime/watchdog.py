"""A hung Python process is a dead one: the application-level heartbeat of every swarm child.

Zenoh's liveliness token is kept alive by Zenoh's own (Rust) threads, so a process whose Python
main thread is stuck (a deadlock, a wait outside the bus, an endless loop) would keep its token
and never be recovered. Every wait of the bus and every training step of a learner calls
:func:`tick`; a child started with :func:`start` runs a thread that kills its own process
(SIGKILL) once no tick has come for ``timeout`` seconds, so that the coordinator sees it die and
recovers it like any killed process. In process (``--transport inproc``) nothing starts it and
:func:`tick` is a store of one float.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading
import time

log = logging.getLogger(__name__)

_last = [time.monotonic()]


def tick() -> None:
    """The calling process's main loop is making progress."""
    _last[0] = time.monotonic()


def silent_for() -> float:
    return time.monotonic() - _last[0]


def start(timeout: float, what: str) -> threading.Thread:
    """Watch this process: no :func:`tick` for ``timeout`` seconds and it is killed."""
    tick()

    def watch() -> None:
        while True:
            time.sleep(min(1.0, timeout / 4))
            quiet = silent_for()
            if quiet > timeout:
                message = f"{what}: no progress for {quiet:.0f} s (hang_timeout {timeout:g} s): hung; killing itself"
                log.error(message)
                print(f"error: {message}", file=sys.stderr, flush=True)
                os.kill(os.getpid(), signal.SIGKILL)

    thread = threading.Thread(target=watch, name="hang-watchdog", daemon=True)
    thread.start()
    return thread


def install_test_hang() -> None:
    """Fault injection for the tests (``SWARM_FAULT_INJECTION=1``): SIGUSR1 blocks the main thread
    for ever, as a deadlock would, while Zenoh's threads (and the liveliness token) go on."""
    if os.environ.get("SWARM_FAULT_INJECTION") != "1":
        return

    def hang(signum, frame) -> None:
        threading.Event().wait()

    signal.signal(signal.SIGUSR1, hang)
