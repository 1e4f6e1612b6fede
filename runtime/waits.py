"""Bounded waits: every wait of the project ends, and says what it waited for."""

from __future__ import annotations

import time
from collections.abc import Callable

from consensus_swarm.runtime import watchdog


class Deadline:
    """``timeout`` seconds from now: ``remaining``, ``expired``, and sleeping towards it."""

    def __init__(self, timeout: float) -> None:
        self.timeout = timeout
        self.end = time.monotonic() + timeout

    @property
    def remaining(self) -> float:
        return max(self.end - time.monotonic(), 0.0)

    @property
    def expired(self) -> bool:
        return time.monotonic() >= self.end

    def sleep(self, seconds: float) -> None:
        watchdog.tick()  # a bounded wait is progress
        time.sleep(min(seconds, self.remaining))


def wait_until(condition: Callable[[], bool], timeout: float, interval: float = 0.01,
               on_timeout: Callable[[], BaseException] | None = None) -> bool:
    """Poll ``condition`` every ``interval`` s until it holds (True) or ``timeout`` s have passed:
    then raise ``on_timeout()`` if given, else return False."""
    deadline = Deadline(timeout)
    while not condition():
        if deadline.expired:
            if on_timeout is not None:
                raise on_timeout()
            return False
        deadline.sleep(interval)
    return True
