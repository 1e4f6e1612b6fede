"""The message bus every process of the swarm uses: one Zenoh session, typed messages, bounded waits.

Incoming samples are decoded on Zenoh's callback thread and queued; the process's main thread
takes the messages it waits for with :meth:`Bus.take` / :meth:`Bus.gather`, which never wait
longer than their timeout and then name who is late. Garbage on the bus is counted and logged,
never delivered. Everything that must arrive is published with congestion control BLOCK.
"""

from __future__ import annotations

import json
import logging
import queue
import socket
import time
from collections.abc import Callable, Hashable, Iterable

import zenoh

from protocol.keys import Keys
from protocol.messages import Control, Failure, Message, ProtocolError, decode, encode

log = logging.getLogger("swarm.bus")


class BusTimeout(TimeoutError):
    """A bounded wait ran out; the message names what was awaited and from whom."""


class RunStopped(RuntimeError):
    """The coordinator stopped the run, or vanished."""


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def zenoh_config(*, listen: Iterable[str], connect: Iterable[str]) -> zenoh.Config:
    """Peer mode with explicit endpoints and multicast scouting off, so runs never see each other."""
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps("peer"))
    cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    return cfg


_GONE = "gone"


class Bus:
    """One process's Zenoh session for run ``run_id``, in role ``role`` (``coordinator``, ``env``, ``agent/<i>``)."""

    def __init__(self, run_id: str, role: str, *, listen: Iterable[str], connect: Iterable[str]) -> None:
        self.keys = Keys(run_id)
        self.role = role
        self.session = zenoh.open(zenoh_config(listen=listen, connect=connect))
        self._queue: queue.Queue = queue.Queue()
        self._stash: list[Message] = []
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._subscribers: list = []
        self.alive: set[str] = set()
        self.garbage = 0
        self._token = None
        self._watch_roles: set[str] = set()
        prefix = self.keys.alive("")
        self._liveliness = self.session.liveliness().declare_subscriber(
            self.keys.alive("**"), lambda s: self._on_liveliness(s, prefix), history=True
        )

    # ------------------------------------------------------------- plumbing
    def __enter__(self) -> "Bus":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        try:
            self.session.close()
        except Exception:  # closing twice, or a session already torn down by the runtime
            pass

    def _on_liveliness(self, sample: zenoh.Sample, prefix: str) -> None:
        role = str(sample.key_expr)[len(prefix):]
        if sample.kind == zenoh.SampleKind.PUT:
            self.alive.add(role)
        else:
            self.alive.discard(role)
            if role in self._watch_roles:
                self._queue.put((_GONE, role))

    def _on_sample(self, sample: zenoh.Sample, kinds: tuple[type[Message], ...]) -> None:
        try:
            self._queue.put(decode(sample.payload.to_bytes(), kinds))
        except ProtocolError as exc:
            self.garbage += 1
            if self.garbage <= 10 or self.garbage % 1000 == 0:
                log.warning("%s: dropped a bad payload on %s (%s); %d so far", self.role, sample.key_expr, exc, self.garbage)

    # ------------------------------------------------------------------ api
    def subscribe(self, key_expr: str, *kinds: type[Message]) -> None:
        """Deliver messages of ``kinds`` published on ``key_expr`` by other processes to :meth:`take`."""
        self._subscribers.append(
            self.session.declare_subscriber(
                key_expr, lambda s: self._on_sample(s, kinds), allowed_origin=zenoh.Locality.REMOTE
            )
        )

    def announce(self) -> None:
        """Declare this process's liveliness token: do it after subscribing, so peers that see the
        token also know the subscriptions (declarations travel in order on each link)."""
        self._token = self.session.liveliness().declare_token(self.keys.alive(self.role))

    def watch(self, *roles: str) -> None:
        """Make :meth:`take` raise as soon as one of ``roles`` loses its liveliness token."""
        self._watch_roles.update(roles)

    def unwatch(self) -> None:
        """Stop watching peers (their leaving is expected from now on)."""
        self._watch_roles.clear()

    def send(self, key: str, message: Message) -> None:
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._publishers[key] = self.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE, express=True
            )
        pub.put(encode(message))

    def wait_alive(self, roles: Iterable[str], timeout: float) -> None:
        """Wait until every role in ``roles`` has a liveliness token this session sees."""
        roles = set(roles)
        deadline = time.monotonic() + timeout
        while not roles <= self.alive:
            if time.monotonic() > deadline:
                raise BusTimeout(f"{self.role}: no sign of {sorted(roles - self.alive)} within {timeout:g} s")
            time.sleep(0.01)

    def take(
        self,
        match: Callable[[Message], bool],
        timeout: float,
        what: str | Callable[[], str],
        on_idle: Callable[[], None] | None = None,
    ) -> Message:
        """The first message satisfying ``match``; others are kept for later calls.

        Raises :class:`BusTimeout` after ``timeout`` seconds, naming ``what`` was awaited, and
        :class:`RunStopped` on a ``stop`` from the coordinator or the loss of a watched peer.
        ``on_idle`` runs about every half second while waiting (a watchdog hook).
        """
        for k, m in enumerate(self._stash):
            if match(m):
                return self._stash.pop(k)
        deadline = time.monotonic() + timeout
        while True:
            remaining = deadline - time.monotonic()
            try:
                item = self._queue.get(timeout=max(0.0, min(remaining, 0.5)))
            except queue.Empty:
                if time.monotonic() >= deadline:
                    raise BusTimeout(f"{self.role}: waited {timeout:g} s for {what() if callable(what) else what}") from None
                if on_idle is not None:
                    on_idle()
                continue
            if isinstance(item, tuple) and item[0] == _GONE:
                raise RunStopped(f"{self.role}: {item[1]} vanished")
            if isinstance(item, Failure):
                raise RunStopped(f"{item.role} failed: {item.error}")
            if isinstance(item, Control) and item.command == "stop":
                raise RunStopped(f"{self.role}: stopped by the coordinator ({item.reason or 'no reason given'})")
            if match(item):
                return item
            self._stash.append(item)

    def gather(
        self,
        match: Callable[[Message], bool],
        key: Callable[[Message], Hashable],
        expected: Iterable[Hashable],
        timeout: float,
        what: str,
        on_idle: Callable[[], None] | None = None,
    ) -> dict:
        """One message per key in ``expected``; on timeout, the error names the missing keys."""
        missing = set(expected)
        got: dict = {}
        deadline = time.monotonic() + timeout

        def want(m: Message) -> bool:
            return match(m) and key(m) in missing

        while missing:
            m = self.take(
                want, max(deadline - time.monotonic(), 0.0), lambda: f"{what} from {sorted(missing)}", on_idle
            )
            got[key(m)] = m
            missing.discard(key(m))
        return got


def join_run(bus: Bus, peers: Iterable[str], hello: Message, timeout: float) -> None:
    """A child's start-up handshake, after it has subscribed to everything it needs.

    Announce liveliness, wait until every peer it publishes to is visible (so its messages have a
    route), say hello to the coordinator and wait for ``start``. From then on the coordinator's
    disappearance stops the process.
    """
    bus.announce()
    bus.wait_alive({"coordinator", *peers}, timeout)
    bus.watch("coordinator")
    bus.send(bus.keys.hello, hello)
    bus.take(lambda m: isinstance(m, Control) and m.command == "start", timeout, "the coordinator's start")
    log.info("%s: joined run %s", bus.role, bus.keys.run_id)


def leave_run(bus: Bus, timeout: float) -> None:
    """After its last episode a child waits for the coordinator's ``finish``, so that it never
    vanishes before the coordinator has everything it sent."""
    bus.take(lambda m: isinstance(m, Control) and m.command == "finish", timeout, "the coordinator's finish")
    log.info("%s: finished", bus.role)
