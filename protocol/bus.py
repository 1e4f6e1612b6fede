"""The message bus every process of the swarm uses: one Zenoh session, typed messages, bounded waits.

Incoming samples are decoded on Zenoh's callback thread and queued; the process's main thread
takes the messages it waits for with :meth:`Bus.take` / :meth:`Bus.gather`, which never wait
longer than their timeout and then name who is late. Garbage on the bus is counted and logged,
never delivered; so are messages of an abandoned epoch (after a rewind). Everything that must
arrive is published reliable, with congestion control BLOCK.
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
from protocol.messages import Control, Failure, Hello, Message, ProtocolError, Release, decode, encode

log = logging.getLogger("swarm.bus")


class BusTimeout(TimeoutError):
    """A bounded wait ran out; the message names what was awaited and from whom."""


class RunStopped(RuntimeError):
    """The coordinator stopped the run, or vanished; or a watched peer vanished (``role`` set,
    ``failed`` False) or reported a failure (``failed`` True)."""

    def __init__(self, message: str, role: str = "", failed: bool = False) -> None:
        super().__init__(message)
        self.role = role
        self.failed = failed


class Rewind(Exception):
    """The coordinator asked this process to go back to the start of ``episode`` in ``epoch``."""

    def __init__(self, control: Control) -> None:
        super().__init__(f"rewind to episode {control.episode} (epoch {control.epoch})")
        self.episode, self.epoch, self.restarted = control.episode, control.epoch, control.restarted


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def zenoh_config(
    *, listen: Iterable[str], connect: Iterable[str], lease: float | None = None, mode: str = "peer"
) -> zenoh.Config:
    """Peer mode with explicit endpoints and multicast scouting off, so runs never see each other.

    ``lease`` (seconds) bounds how long a frozen peer keeps its links, and so its liveliness token.
    ``mode="client"`` makes a session that talks through the hub alone (no mesh links to the
    swarm's processes), for short-lived tools.
    """
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    if mode == "client":
        cfg.insert_json5("connect/timeout_ms", "5000")
    cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    # Shared memory would map a 16 MiB segment of every peer into every process (N^2 memory);
    # the swarm's messages are small, loopback TCP carries them well.
    cfg.insert_json5("transport/shared_memory/enabled", "false")
    if lease is not None:
        cfg.insert_json5("transport/link/tx/lease", str(int(lease * 1000)))
        cfg.insert_json5("transport/link/tx/keep_alive", "4")
    return cfg


_GONE = "gone"


class Bus:
    """One process's Zenoh session for run ``run_id``, in role ``role`` (``coordinator``, ``env``, ``agent/<i>``).

    ``epoch`` counts the run's recoveries: it starts at 0 and every rewind raises it; messages
    carrying another epoch are dropped.
    """

    def __init__(
        self, run_id: str, role: str, *, listen: Iterable[str], connect: Iterable[str],
        lease: float | None = None, epoch: int = 0,
    ) -> None:
        self.keys = Keys(run_id)
        self.role = role
        self.epoch = epoch
        self.incarnation = epoch
        self.session = zenoh.open(zenoh_config(listen=listen, connect=connect, lease=lease))
        self._queue: queue.Queue = queue.Queue()
        self._stash: list[Message] = []
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._subscribers: list = []
        self._alive: dict[str, set[str]] = {}
        self.garbage = 0
        self._token = None
        self._watch_roles: set[str] = set()
        self._prefix = f"{self.keys.root}/alive/"
        self._liveliness = self.session.liveliness().declare_subscriber(
            f"{self.keys.root}/alive/**", self._on_liveliness, history=True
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

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        role, _, incarnation = str(sample.key_expr)[len(self._prefix):].rpartition("/")
        live = self._alive.setdefault(role, set())
        if sample.kind == zenoh.SampleKind.PUT:
            live.add(incarnation)
        else:
            live.discard(incarnation)
            if role in self._watch_roles:
                self._queue.put((_GONE, role))

    def _on_sample(self, sample: zenoh.Sample, kinds: tuple[type[Message], ...], accept) -> None:
        try:
            message = decode(sample.payload.to_bytes(), kinds)
        except ProtocolError as exc:
            self.garbage += 1
            if self.garbage <= 10 or self.garbage % 1000 == 0:
                log.warning("%s: dropped a bad payload on %s (%s); %d so far", self.role, sample.key_expr, exc, self.garbage)
            return
        if accept is None or accept(message):
            self._queue.put(message)

    # ------------------------------------------------------------------ api
    def subscribe(self, key_expr: str, *kinds: type[Message], accept: Callable[[Message], bool] | None = None) -> None:
        """Deliver messages of ``kinds`` published on ``key_expr`` by other processes to :meth:`take`;
        ``accept`` (run on Zenoh's thread) drops unwanted ones before they are queued."""
        self._subscribers.append(
            self.session.declare_subscriber(
                key_expr, lambda s: self._on_sample(s, kinds, accept), allowed_origin=zenoh.Locality.REMOTE
            )
        )

    def serve(self, key_expr: str, handler: Callable[[bytes], bytes]) -> None:
        """Answer queries on ``key_expr`` with ``handler(payload)`` (on Zenoh's thread)."""

        def on_query(query: zenoh.Query) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            query.reply(key_expr, handler(payload))

        self._subscribers.append(self.session.declare_queryable(key_expr, on_query))

    def announce(self) -> None:
        """Declare this process's liveliness token: do it after subscribing, so peers that see the
        token also know the subscriptions (declarations travel in order on each link)."""
        self._token = self.session.liveliness().declare_token(self.keys.alive(self.role, self.incarnation))

    def is_alive(self, role: str, incarnation: int | None = None) -> bool:
        live = self._alive.get(role, set())
        return bool(live) if incarnation is None else str(incarnation) in live

    def watch(self, *roles: str) -> None:
        """Make :meth:`take` raise as soon as one of ``roles`` loses its (last) liveliness token."""
        self._watch_roles.update(roles)

    def unwatch(self, *roles: str) -> None:
        """Stop watching ``roles`` (all of them if none is given): their leaving is expected now."""
        if roles:
            self._watch_roles.difference_update(roles)
        else:
            self._watch_roles.clear()

    def send(self, key: str, message: Message) -> None:
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._publishers[key] = self.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE,
                express=True,
            )
        pub.put(encode(message))

    def wait_alive(self, roles: Iterable[str], timeout: float, incarnation: int | None = None) -> None:
        """Wait until every role in ``roles`` has a liveliness token (of ``incarnation``, if given)."""
        roles = set(roles)
        deadline = time.monotonic() + timeout
        while True:
            missing = sorted(r for r in roles if not self.is_alive(r, incarnation))
            if not missing:
                return
            if time.monotonic() > deadline:
                raise BusTimeout(f"{self.role}: no sign of {missing} within {timeout:g} s")
            time.sleep(0.01)

    def wait_gone(self, role: str, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while self.is_alive(role):
            if time.monotonic() > deadline:
                raise BusTimeout(f"{self.role}: {role} still visible after {timeout:g} s")
            time.sleep(0.01)

    def take(
        self,
        match: Callable[[Message], bool],
        timeout: float,
        what: str | Callable[[], str],
        on_idle: Callable[[], None] | None = None,
    ) -> Message:
        """The first message of the current epoch satisfying ``match``; others are kept for later.

        Raises :class:`BusTimeout` after ``timeout`` seconds, naming ``what`` was awaited;
        :class:`RunStopped` on a ``stop``, a :class:`Failure` report or the loss of a watched
        peer; :class:`Rewind` when the coordinator rewinds the run. ``on_idle`` runs about every
        half second while waiting (a watchdog hook).
        """
        self._stash = [m for m in self._stash if isinstance(m, Control) or getattr(m, "epoch", self.epoch) == self.epoch]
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
                if item[1] in self._watch_roles and not self.is_alive(item[1]):
                    raise RunStopped(f"{self.role}: {item[1]} vanished", item[1])
                continue
            if isinstance(item, Failure):
                raise RunStopped(f"{item.role} failed: {item.error}", item.role, failed=True)
            if isinstance(item, Control):
                if item.command == "stop":
                    raise RunStopped(f"{self.role}: stopped by the coordinator ({item.reason or 'no reason given'})")
                if item.command == "rewind":
                    raise Rewind(item)
            if not isinstance(item, Control) and getattr(item, "epoch", self.epoch) != self.epoch:
                continue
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


# ------------------------------------------------------------ child life cycle
def join_run(bus: Bus, peers: Iterable[str], hello: Callable[[], Hello], timeout: float) -> None:
    """A child's start-up handshake, after it has subscribed to everything it needs.

    Announce liveliness, wait until every peer it publishes to is visible (so its messages have a
    route), and say hello to the coordinator. From then on the coordinator's disappearance stops
    the process.
    """
    bus.announce()
    bus.wait_alive({"coordinator", *peers}, timeout)
    bus.watch("coordinator")
    bus.send(bus.keys.hello, hello())
    log.info("%s: joined run %s in epoch %d", bus.role, bus.keys.run_id, bus.epoch)


def episode_loop(
    bus: Bus,
    first: int,
    episodes: int,
    play: Callable[[Release], None],
    restore: Callable[[int], None],
    hello: Callable[[], Hello],
    timeout: float,
) -> None:
    """Play episodes ``first``..``episodes-1``, each once the coordinator releases it.

    On a rewind the process restores its checkpoint of the episode named, waits until the
    restarted peer is visible, says hello in the new epoch and goes on from there.
    """
    e = first
    while True:
        try:
            if e >= episodes:
                bus.take(lambda m: isinstance(m, Control) and m.command == "finish", timeout, "the coordinator's finish")
                log.info("%s: finished", bus.role)
                return
            release = bus.take(
                lambda m: isinstance(m, Release) and m.episode == e, timeout, f"the coordinator's release of episode {e}"
            )
            play(release)
            e += 1
        except Rewind as r:
            log.info("%s: %s", bus.role, r)
            bus.epoch = r.epoch
            restore(r.episode)
            if r.restarted and r.restarted != bus.role:
                bus.wait_alive([r.restarted], timeout, incarnation=r.epoch)
            bus.send(bus.keys.hello, hello())
            e = r.episode
