"""The message bus every process of the swarm uses: one Zenoh session, typed messages, bounded waits.

Zenoh's callback thread only queues the frames that arrive (one C-level queue for every
subscription and the liveliness of watched peers, bounded in count and bytes); the process's main
thread opens them when it takes the messages it waits for with :meth:`Bus.take` /
:meth:`Bus.gather`, which never wait longer than their timeout and then name who is late. (The
callback thread holds the interpreter's lock for a few microseconds per frame, so it never
competes with the main thread for it on the lockstep path: docs/benchmarks.md.) Every frame is sealed with this process's
credentials (:mod:`protocol.auth`), for the roles that read its key; frames that fail authentication or validation are counted by
reason and logged, never delivered; messages of an abandoned epoch (after a rewind) are
dropped. Everything that must arrive is published reliable, with congestion control BLOCK.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable, Hashable, Iterable
from dataclasses import dataclass
from pathlib import Path

import zenoh

from consensus_swarm.protocol.auth import MAX_FRAME, Credentials, Rejected, Sealer, bus_credentials  # noqa: F401 (bus_credentials: re-exported)
from consensus_swarm.protocol.keys import Keys
from consensus_swarm.protocol.messages import KINDS, Control, Failure, Message, ProtocolError, Reply
from consensus_swarm.protocol.session import (  # noqa: F401 (re-exported)
    PLACEHOLDER,
    free_port,
    open_session,
    refuse_placeholder_passwords,
    zenoh_config,
)
from consensus_swarm.runtime import watchdog
from consensus_swarm.runtime.stats import PhaseTimes
from consensus_swarm.runtime.waits import Deadline, wait_until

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


MAX_QUEUED = 16384  # messages a process holds unread (queue) and unasked-for (stash), each
MAX_QUEUED_BYTES = 256 * 1024 * 1024  # and the frame bytes of all of them together


@dataclass(frozen=True)
class BusAccess:
    """How a process holding ``credentials`` (its role's, in one run) reaches that run's bus at ``endpoint``.

    ``embedded``: the endpoint is the coordinator's own hub, and the Zenoh user/password of every
    link are those of the credentials (derived from the run's master secret). With ``star``
    False (a *mesh*) every process joins the hub as a peer listening on loopback and gossip links
    every pair directly: one hop per message, N^2 links. With ``star`` the hub is a router and every
    process its client: two hops per message, N links (what a run of a hundred processes on one
    host needs: a mesh of that size spends the machine on its links). Otherwise the endpoint is a router (``swarm router``
    or ``zenohd``) and every process is its client, authenticated as ``base`` (a Zenoh config
    file: TLS, user/password) says; the router relays between hosts.
    """

    credentials: Credentials
    endpoint: str
    embedded: bool = True
    base: Path | None = None
    star: bool = False

    @property
    def run_id(self) -> str:
        return self.credentials.run_id

    @property
    def role(self) -> str:
        return self.credentials.role

    @property
    def role_login(self) -> tuple[str, str] | None:
        """This role's own Zenoh user at a router: used when a ``base`` config is given that names
        no usrpwd user of its own (per-role access control, :mod:`protocol.acl`)."""
        return None if self.embedded or self.base is None else self.credentials.router_login

    @property
    def login(self) -> tuple[str, str] | None:
        """The Zenoh user/password of the embedded hub (a router's are in ``base``)."""
        return bus_credentials(self.credentials.bus_password) if self.embedded else None

    def bus(self, *, lease: float | None, epoch: int = 0, hub: bool = False) -> "Bus":
        """The bus of this process; ``hub``: this process hosts the embedded hub."""
        if hub:
            listen, connect, mode = [self.endpoint], [], "router" if self.star else "peer"
        elif self.embedded and not self.star:
            listen, connect, mode = ["tcp/127.0.0.1:0"], [self.endpoint], "peer"
        else:
            listen, connect, mode = [], [self.endpoint], "client"
        return Bus(self.credentials, listen=listen, connect=connect, lease=lease, epoch=epoch,
                   mode=mode, base=self.base, login=self.login, role_login=self.role_login)

    def client(self) -> zenoh.Session:
        """A short-lived client session through the hub or router (for joining, and for tools)."""
        return open_session(listen=[], connect=[self.endpoint], mode="client", base=self.base, credentials=self.login,
                            role_login=self.role_login)


_GONE = object()  # marks a watched role's loss of liveliness in the inbox


class Bus:
    """One process's Zenoh session in the run and role of its ``credentials`` (``coordinator``, ``env``, ``agent/<i>``).

    ``epoch`` counts the run's recoveries: it starts at 0 and every rewind raises it; messages
    carrying another epoch are dropped.
    """

    def __init__(
        self, credentials: Credentials, *, listen: Iterable[str], connect: Iterable[str],
        lease: float | None = None, epoch: int = 0, mode: str = "peer", base: Path | None = None,
        login: tuple[str, str] | None = None, role_login: tuple[str, str] | None = None,
    ) -> None:
        self.keys = Keys(credentials.run_id)
        self.role = credentials.role
        self.epoch = epoch
        self.incarnation = epoch
        self.sealer = Sealer(credentials, epoch)
        self.rejected: Counter[str] = Counter()
        self.times = PhaseTimes()  # seal, put and open of every frame (the stats' step breakdown)
        self.session = open_session(listen=listen, connect=connect, lease=lease, mode=mode, base=base, credentials=login,
                                    role_login=role_login)
        # Bounded: an insider that floods authentic frames (no run sends a process more than a
        # few hundred at a time) makes the bus drop them, counted as "overflow", not grow.
        self._inbox: queue.SimpleQueue = queue.SimpleQueue()  # (sample, route) not opened yet, or (_GONE, role)
        self._pending = 0  # frames in the inbox
        self._stash: list[Message] = []
        self._sizes: dict[int, int] = {}  # id of a stashed message -> its frame's bytes
        self._held = 0  # frame bytes of the inbox and the stash
        self._held_lock = threading.Lock()
        self._gone: list[str] = []  # watched roles whose loss did not fit in the full inbox
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._handlers: dict[type[Message], Callable[[Message], None]] = {}
        self._subscribers: list = []
        self._alive: dict[str, set[str]] = {}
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
                if self._pending < MAX_QUEUED:
                    self._inbox.put((_GONE, role))
                elif role not in self._gone:  # under a flood: take() still sees it, in _gone
                    self._gone.append(role)

    @property
    def garbage(self) -> int:
        """Frames dropped so far, of every reason."""
        return sum(self.rejected.values())

    @property
    def pending(self) -> int:
        """Frames arrived and not opened yet."""
        return self._pending

    def _reject(self, key: str, exc: ProtocolError) -> None:
        reason = exc.reason if isinstance(exc, Rejected) else "schema"
        with self._held_lock:  # the callback thread counts overflow too
            self.rejected[reason] += 1
        n = self.garbage
        if n <= 10 or n % 1000 == 0:
            log.warning("%s: dropped a frame on %s (%s); %d dropped so far", self.role, key, exc, n)

    def _open(self, payload: zenoh.ZBytes, key: str, kinds, **kw) -> tuple[Message, dict] | None:
        if len(payload) > MAX_FRAME:  # do not even copy it
            self._reject(key, Rejected("size", f"{len(payload)} bytes, more than {MAX_FRAME}"))
            return None
        start = time.perf_counter()
        try:
            return self.sealer.open(payload.to_bytes(), key, kinds, **kw)
        except ProtocolError as exc:
            self._reject(key, exc)
            return None
        finally:
            self.times.add("open", time.perf_counter() - start)

    def _on_sample(self, sample: zenoh.Sample, kinds: tuple[type[Message], ...], accept, check) -> None:
        """Zenoh's thread: queue the frame as it is, if the bounds allow; :meth:`take` opens it."""
        size = len(sample.payload)
        with self._held_lock:
            full = self._pending >= MAX_QUEUED
            if not full and self._held + size <= MAX_QUEUED_BYTES:
                self._pending += 1
                self._held += size
                self._inbox.put((sample, (kinds, accept, check)))
                return
        self._reject(str(sample.key_expr), Rejected("overflow", f"more than {MAX_QUEUED} messages waiting" if full else
                                                    f"more than {MAX_QUEUED_BYTES >> 20} MiB of messages waiting"))

    def _admit(self, sample: zenoh.Sample, route) -> tuple[Message | None, int]:
        """Open a queued frame: the message (None if it is dropped) and its frame's size."""
        size = len(sample.payload)
        with self._held_lock:
            self._pending -= 1
            self._held -= size
        key = str(sample.key_expr)
        kinds, accept, check = route
        try:
            opened = self._open(sample.payload, key, kinds)
            if opened is None:
                return None, size
            message = opened[0]
            if check is not None:
                check(message)
        except ProtocolError as exc:
            self._reject(key, exc)
            return None, size
        except Exception as exc:  # a frame no check foresaw: counted and dropped, never a crash
            self._reject(key, Rejected("schema", f"unexpected {type(exc).__name__}: {str(exc)[:200]}"))
            return None, size
        return (message if accept is None or accept(message) else None), size

    def _hold(self, message: Message, size: int) -> bool:
        """Count ``message`` (its frame of ``size`` bytes) as held in the stash, if the byte budget allows."""
        with self._held_lock:
            if self._held + size > MAX_QUEUED_BYTES:
                return False
            self._held += size
            self._sizes[id(message)] = size
            return True

    def _release(self, message):
        """``message`` leaves the stash (taken, dropped or replaced)."""
        with self._held_lock:
            self._held -= self._sizes.pop(id(message), 0)
        return message

    def _keep(self, keep: Callable[[Message], bool]) -> None:
        """Keep in the stash only what ``keep`` says; release the rest."""
        kept = []
        for m in self._stash:
            (kept.append if keep(m) else self._release)(m)
        self._stash = kept

    # ------------------------------------------------------------------ api
    def subscribe(
        self, key_expr: str, accept: Callable[[Message], bool] | None = None,
        check: Callable[[Message], None] | None = None,
    ) -> None:
        """Deliver the messages other processes publish on ``key_expr`` (of the kinds its channel
        carries, :data:`protocol.keys.CHANNELS`) to :meth:`take`.

        Run by :meth:`take` on each opened message: ``check`` raises :class:`ProtocolError` for a message that is
        authentic but invalid here (an action outside the action space, parameters that do not
        fit this agent's networks), which is then counted and dropped; ``accept`` drops unwanted
        ones (not for us) silently."""
        kinds = tuple(KINDS[k] for k in self.keys.kinds(key_expr))
        self._subscribers.append(
            self.session.declare_subscriber(
                key_expr, lambda s: self._on_sample(s, kinds, accept, check), allowed_origin=zenoh.Locality.REMOTE
            )
        )

    def handle(self, kind: type[Message], handler: Callable[[Message], None]) -> None:
        """Hand every message of ``kind`` (of the current epoch) that a wait meets to ``handler``
        instead of keeping it for a later wait: notes that no wait asks for (an agent's phase)."""
        self._handlers[kind] = handler

    def serve(
        self, key_expr: str, kinds: tuple[type[Message], ...], handler: Callable[[Message, dict], Reply | None]
    ) -> None:
        """Answer queries on ``key_expr`` (on Zenoh's thread): ``handler(message, envelope)`` gets
        each authentic query of ``kinds`` and returns the reply, or None to send none. Queries that
        fail authentication or validation get no answer, and are counted."""

        def on_query(query: zenoh.Query) -> None:
            opened = self._open(query.payload if query.payload is not None else zenoh.ZBytes(b""), key_expr, kinds)
            if opened is None:
                return
            reply = handler(*opened)
            if reply is not None:
                answer = reply.model_copy(update={"answer_to": opened[1]["seq"]})
                query.reply(key_expr, self.sealer.seal(answer, key_expr, to=[opened[1]["from"]]))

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
        start = time.perf_counter()
        frame = self.sealer.seal(message, key)
        sealed = time.perf_counter()
        pub.put(frame)
        self.times.add("seal", sealed - start)
        self.times.add("put", time.perf_counter() - sealed)

    def wait_alive(self, roles: Iterable[str], timeout: float, incarnation: int | None = None,
                   interruptible: bool = False) -> None:
        """Wait until every role in ``roles`` has a liveliness token (of ``incarnation``, if given).

        ``interruptible``: meanwhile take the messages that arrive, as :meth:`take` does, so that a
        stop or a rewind of the coordinator raises (:class:`RunStopped`, :class:`Rewind`)."""
        roles = set(roles)

        def missing() -> list[str]:
            return sorted(r for r in roles if not self.is_alive(r, incarnation))

        def timed_out() -> BusTimeout:
            return BusTimeout(f"{self.role}: no sign of {missing()} within {timeout:g} s")

        if not interruptible:
            wait_until(lambda: not missing(), timeout, on_timeout=timed_out)
            return
        deadline = Deadline(timeout)
        while missing():
            if deadline.expired:
                raise timed_out()
            try:
                self.take(lambda m: False, min(0.05, max(deadline.remaining, 0.001)), "liveliness")
            except BusTimeout:
                pass

    def wait_gone(self, role: str, timeout: float) -> None:
        wait_until(lambda: not self.is_alive(role), timeout,
                   on_timeout=lambda: BusTimeout(f"{self.role}: {role} still visible after {timeout:g} s"))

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
        if self._stash:
            self._keep(lambda m: isinstance(m, Control) or getattr(m, "epoch", self.epoch) == self.epoch)
            for k, m in enumerate(self._stash):
                if match(m):
                    return self._release(self._stash.pop(k))
        deadline = Deadline(timeout)
        while True:
            watchdog.tick()
            try:
                got = (_GONE, self._gone.pop(0)) if self._gone else self._inbox.get(timeout=min(deadline.remaining, 0.5))
            except queue.Empty:
                if deadline.expired:
                    raise BusTimeout(f"{self.role}: waited {timeout:g} s for {what() if callable(what) else what}") from None
                if on_idle is not None:
                    on_idle()
                continue
            if got[0] is _GONE:
                if got[1] in self._watch_roles and not self.is_alive(got[1]):
                    raise RunStopped(f"{self.role}: {got[1]} vanished", got[1])
                continue
            item, size = self._admit(*got)
            if item is None:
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
            handler = self._handlers.get(type(item))
            if handler is not None:
                handler(item)
                continue
            if match(item):
                return item
            if not self._hold(item, size):  # kept for a later wait: held again, in the stash
                self.rejected["overflow"] += 1
                continue
            self._stash.append(item)
            if len(self._stash) > MAX_QUEUED:  # the oldest message that nothing has asked for goes
                self._release(self._stash.pop(0))
                self.rejected["overflow"] += 1

    def discard(self, stale: Callable[[Message], bool]) -> None:
        """Forget the kept messages that ``stale`` says no wait will ask for again (late ones)."""
        self._keep(lambda m: not stale(m))

    def gather(
        self,
        match: Callable[[Message], bool],
        key: Callable[[Message], Hashable],
        expected: Iterable[Hashable],
        timeout: float,
        what: str,
        on_idle: Callable[[], None] | None = None,
        partial: bool = False,
    ) -> dict:
        """One message per key in ``expected``; on timeout, the error names the missing keys (with
        ``partial``, the messages that came are returned instead)."""
        missing = set(expected)
        got: dict = {}
        deadline = Deadline(timeout)

        def want(m: Message) -> bool:
            return match(m) and key(m) in missing

        while missing:
            try:
                m = self.take(want, deadline.remaining, lambda: f"{what} from {sorted(missing)}", on_idle)
            except BusTimeout:
                if partial:
                    return got
                raise
            got[key(m)] = m
            missing.discard(key(m))
        return got
