"""Who may speak on a run's bus: the run's master secret, per-role credentials, sealed frames.

**Identity.** Only the coordinator holds the run's master secret (32 random bytes, hex in a file
of mode 0600: ``swarm secret``). Every other process holds the credentials of its own role alone
(:class:`Credentials`, ``swarm credentials issue``): the role's *receive key*
``R_b = HMAC(master, "swarm/receive/<run>/<b>")`` and, for each role ``b`` it sends to, the
directed key ``K_{a->b} = HMAC(R_b, "swarm/from/<a>")``. A receiver ``b`` derives the key of any
sender from its own receive key; nobody can compute ``K_{a->b}`` without ``R_b`` or the master, so
a process holding agent 1's credentials can seal frames that others accept as agent 1's and no
one else's. (Pairwise keys rather than signatures: an Ed25519 verification costs about 170 us
here, and the environment verifies N actions per step; a keyed BLAKE2b tag costs about 0.5 us.)

**Frames.** ``msgpack([from, payload, {recipient: tag}])`` where ``payload`` is
``msgpack({v, kind, run, from, key, inc, seq, body})`` (the key it is published on is under the
tag) and ``tag = BLAKE2b-128(SHA-256(payload), key=K_{from->recipient})`` (BLAKE2b in its keyed
mode, RFC 7693, a MAC by design: a quarter of the cost of an HMAC-SHA256 through OpenSSL here,
which counted, as the environment seals every state with one tag per agent), one per role that
reads the channel (:data:`protocol.keys.CHANNELS`). A receiver, in this order:

1. drops frames larger than :data:`MAX_FRAME` (``size``);
2. finds the tag sealed for it and checks it under the key of the sender the frame names, before
   parsing the payload (``auth``);
3. checks the run id (``run``), that the payload's sender is the authenticated one and may publish
   on that key, in its own name (``sender``);
4. drops a frame sealed for another key, or whose sequence number is not above the last one seen
   from that sender incarnation on that key (``replay``); this state is per authenticated sender,
   bounded (:data:`INCARNATIONS_KEPT` incarnations per sender and key);
5. validates the body against the schema (``schema``): kinds, fields, array shapes, dtypes, and
   finite floats.

Local runs also derive the Zenoh user/password of their bus from the master (:func:`bus_credentials`)
and hand it to every process in its credentials: a process without credentials cannot even
connect to the embedded hub.
"""

from __future__ import annotations

import hashlib
import hmac
import itertools
import json
import os
import secrets
import stat
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgpack

from consensus_swarm.protocol import lockstep
from consensus_swarm.protocol.acl import role_login
from consensus_swarm.protocol.keys import Keys
from consensus_swarm.protocol.messages import (
    KINDS,
    MAX_FRAME,
    SCHEMA_VERSION,
    Action,
    Message,
    ProtocolError,
    State,
    validate_body,
)
from consensus_swarm.runtime.files import fsync_directory
from consensus_swarm.runtime.roles import COORDINATOR, ENV, OPERATOR, agent, agent_id, is_role

SECRET_BYTES = 32
TAG_BYTES = 16  # keyed BLAKE2b, 128 bits
INCARNATIONS_KEPT = 8  # per sender and key, the incarnations whose last sequence number is kept
REASONS = ("size", "auth", "run", "sender", "replay", "schema", "overflow")
CREDENTIALS_FORMAT = "swarm-credentials/1"


class SecretError(ValueError):
    """A secret or credentials file that cannot be used; the message is one line naming the file and the fix."""


class Rejected(ProtocolError):
    """A frame dropped by a receiver; ``reason`` is one of :data:`REASONS`."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


# ------------------------------------------------------------------ files
def write_private(path: Path, text: str, *, overwrite: bool) -> None:
    """Write ``text`` to ``path`` with mode 0600 from its first byte; durable (fsync of the file
    and its directory); never overwriting unless ``overwrite`` (then through a rename)."""
    path = Path(path)
    target = path.with_name(path.name + ".tmp") if overwrite else path
    try:
        fd = os.open(target, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        if overwrite:  # a temporary file a crash left behind
            target.unlink()
            return write_private(path, text, overwrite=overwrite)
        raise SecretError(f"{path}: exists already; remove it or choose another file") from None
    except OSError as exc:
        raise SecretError(f"{path}: cannot create the file ({exc.strerror})") from None
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        if overwrite:
            os.replace(target, path)
    except OSError as exc:
        target.unlink(missing_ok=True)
        raise SecretError(f"{path}: cannot write the file ({exc.strerror})") from None
    fsync_directory(path.parent)


def _read_private(path: Path, option: str, make: str) -> str:
    path = Path(path)
    try:
        mode = path.stat().st_mode
        text = path.read_text()
    except FileNotFoundError:
        raise SecretError(f"{option} {path}: no such file; {make}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SecretError(f"{option} {path}: unreadable ({getattr(exc, 'strerror', None) or exc})") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise SecretError(f"{option} {path}: readable by others (mode {stat.filemode(mode)}); run `chmod 600 {path}`")
    return text


# ------------------------------------------------------------------ secrets
def new_secret(path: Path) -> bytes:
    """Write a new master secret to ``path`` (mode 0600, never overwriting) and return it."""
    secret = secrets.token_bytes(SECRET_BYTES)
    write_private(Path(path), secret.hex() + "\n", overwrite=False)
    return secret


def load_secret(path: Path) -> bytes:
    """The master secret in ``path``; refuses files that others may read."""
    text = _read_private(path, "--secret-file", f"make one with `swarm secret {path}`").strip()
    try:
        secret = bytes.fromhex(text)
    except ValueError:
        raise SecretError(f"--secret-file {path}: not a hex secret; make one with `swarm secret FILE`") from None
    if len(secret) < 16:
        raise SecretError(f"--secret-file {path}: {len(secret)} bytes is too short (16 at least); make one with `swarm secret "
                          "FILE`")
    return secret


def _mac(key: bytes, data: bytes) -> bytes:
    """HMAC-SHA256: the derivation of keys (once per key)."""
    return hmac.digest(key, data, "sha256")


def frame_tag(key: bytes, digest: bytes) -> bytes:
    """The tag of a frame whose payload has SHA-256 ``digest``, under the directed key ``key``."""
    return hashlib.blake2b(digest, key=key, digest_size=TAG_BYTES).digest()


def bus_credentials(password: str) -> tuple[str, str]:
    """The Zenoh usrpwd user and password of a run's embedded hub."""
    return "swarm", password


def _bus_password(master: bytes) -> str:
    return _mac(master, b"swarm/zenoh-usrpwd").hex()


def receive_key(master: bytes, run_id: str, role: str) -> bytes:
    """``R_role``: what ``role`` derives the key of every sender to it from."""
    return _mac(master, f"swarm/receive/{run_id}/{role}".encode())


def directed_key(receive: bytes, sender: str) -> bytes:
    """``K_{sender->b}`` from ``R_b``."""
    return _mac(receive, f"swarm/from/{sender}".encode())


def recipients_of(role: str, agents: int) -> list[str]:
    """The roles ``role`` may send frames to: what its credentials hold keys for."""
    everyone = [agent(i) for i in range(agents)]
    if role == COORDINATOR:
        return [ENV, OPERATOR, *everyone]
    if role == OPERATOR:
        return [COORDINATOR]
    return [r for r in (COORDINATOR, ENV, *everyone) if r != role]


# ------------------------------------------------------------------ credentials
@dataclass(frozen=True)
class Credentials:
    """What one process of run ``run_id`` holds to speak as ``role``, and nothing more."""

    run_id: str
    role: str
    agents: int  # the run's agent count (the roles it holds sending keys for)
    bus_password: str  # the embedded hub's Zenoh password (admits to the bus; authenticates nothing)
    receive: bytes = field(repr=False)
    send: dict[str, bytes] = field(repr=False)
    router_login: tuple[str, str] = field(default=("", ""), repr=False)  # this role's Zenoh user at a router (protocol.acl)

    @classmethod
    def issue(cls, master: bytes, run_id: str, role: str, agents: int) -> "Credentials":
        """The credentials of ``role`` in run ``run_id`` (of ``agents`` agents), from the master."""
        if not is_role(role):
            raise ValueError(f"--role {role!r}: not a role (coordinator, env, operator or agent/<i>)")
        i = agent_id(role)
        if i is not None and i >= agents:
            raise ValueError(f"--role {role}: the run has agents 0..{agents - 1}")
        send = {b: directed_key(receive_key(master, run_id, b), role) for b in recipients_of(role, agents)}
        return cls(run_id, role, agents, _bus_password(master), receive_key(master, run_id, role), send,
                   role_login(master, run_id, role))

    def to_json(self) -> str:
        return json.dumps({
            "format": CREDENTIALS_FORMAT, "run": self.run_id, "role": self.role, "agents": self.agents,
            "bus_password": self.bus_password, "receive": self.receive.hex(),
            "send": {b: k.hex() for b, k in self.send.items()},
            "router_user": self.router_login[0], "router_password": self.router_login[1],
        }, indent=1) + "\n"

    def write(self, path: Path, *, overwrite: bool = False) -> Path:
        """Write these credentials to ``path`` (mode 0600)."""
        write_private(Path(path), self.to_json(), overwrite=overwrite)
        return Path(path)

    @classmethod
    def load(cls, path: Path, option: str = "--credentials") -> "Credentials":
        """The credentials in ``path``; one-line errors for a file that is missing, readable by
        others, or not credentials."""
        make = "make one with `swarm credentials issue`"
        text = _read_private(path, option, make)
        bad = f"{option} {path}: not a swarm credentials file"
        try:
            d = json.loads(text)
        except ValueError:
            raise SecretError(f"{bad} (not JSON); {make}") from None
        if not isinstance(d, dict) or d.get("format") != CREDENTIALS_FORMAT:
            raise SecretError(f"{bad} (format is not {CREDENTIALS_FORMAT}); {make}")
        try:
            role, agents = d["role"], d["agents"]
            if not isinstance(role, str) or not is_role(role) or not isinstance(agents, int) or agents < 1:
                raise ValueError("role or agents")
            send = {str(b): bytes.fromhex(k) for b, k in d["send"].items()}
            if set(send) != set(recipients_of(role, agents)):
                raise ValueError("send keys")
            login = (d["router_user"], d["router_password"])
            if not all(isinstance(v, str) and v for v in login):
                raise ValueError("router_user")
            return cls(str(d["run"]), role, agents, str(d["bus_password"]), bytes.fromhex(d["receive"]), send, login)
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise SecretError(f"{bad} (field {exc.args[0] if exc.args else '?'}); {make}") from None


# ------------------------------------------------------------------ frames
def _speaker(body: Any, kind: str) -> str | None:
    """The role a message body says it comes from, if it says so."""
    if not isinstance(body, dict):
        return None
    if kind == "hello":
        return "env" if body.get("role") == "env" else f"agent/{body.get('agent')}"
    if kind in ("failure", "join"):
        return body.get("role")
    if kind in ("action", "actor", "params", "report", "phase"):
        return f"agent/{body.get('agent')}"
    return None


_ENVELOPE = {"v", "kind", "run", "from", "key", "inc", "seq", "body"}


class Sealer:
    """Seals the frames one process sends and opens the ones it receives, for one run, as the role
    its credentials name."""

    def __init__(self, credentials: Credentials, incarnation: int = 0, *, lockstep_layout: bool = True) -> None:
        self.credentials = c = credentials
        self.run_id, self.sender, self.incarnation = c.run_id, c.role, incarnation
        # State and Action in the binary layout of protocol/lockstep.py (False: in msgpack, as every other
        # message, which benchmarks/floor.py --layout msgpack measures against it)
        self.lockstep_layout = lockstep_layout
        self._code = lockstep.code(c.role)
        self.keys = Keys(c.run_id)
        self._agents = [r for r in c.send if agent_id(r) is not None]
        self._from: dict[str, bytes] = {}  # sender -> K_{sender->me}; senders are roles of the run
        self._readers: dict[str, list[str]] = {}  # key -> the roles its frames are sealed for
        self._lockstep_tags: dict[str, list[tuple[int, bytes]]] = {}  # key -> (reader code, K_{me->reader}) of each reader
        # Above every number an earlier incarnation on this host used; next() is atomic, so
        # threads that seal at once (replies on Zenoh's thread) never share a number.
        self._seq = itertools.count(time.time_ns() + 1)
        self._last: dict[tuple[str, str], dict[int, int]] = {}

    def readers(self, key: str) -> list[str]:
        """The roles that read ``key``, of those this process may send to (worked out once per key)."""
        found = self._readers.get(key)
        if found is None:
            found = []
            for r in self.keys.readers(key):
                found += self._agents if r == "agents" else [r]
            found = [r for r in found if r != self.sender and r in self.credentials.send]
            if len(self._readers) < 4096:  # the keys a process sends on are few; a bound all the same
                self._readers[key] = found
        return found

    def seal(self, message: Message, key: str, to: list[str] | None = None) -> bytes:
        return self.seal_numbered(message, key, to)[0]

    def seal_numbered(self, message: Message, key: str, to: list[str] | None = None) -> tuple[bytes, int]:
        """The sealed frame of ``message`` published on ``key`` for ``to`` (default: the roles that
        read ``key``), and its sequence number."""
        seq = next(self._seq)
        if self.lockstep_layout and isinstance(message, (State, Action)):
            tags = self._lockstep_tags.get(key) if to is None else None
            if tags is None:
                send = self.credentials.send
                tags = [(lockstep.code(r), send[r]) for r in (self.readers(key) if to is None else to)
                        if lockstep.code(r) is not None]
                if to is None and len(self._lockstep_tags) < 4096:
                    self._lockstep_tags[key] = tags
            return lockstep.pack(message, self._code, key, self.incarnation, seq, tags), seq
        payload = msgpack.packb(
            {"v": SCHEMA_VERSION, "kind": message.kind, "run": self.run_id, "from": self.sender, "key": key,
             "inc": self.incarnation, "seq": seq, "body": message.model_dump()},
            use_bin_type=True,
        )
        digest = hashlib.sha256(payload).digest()
        send = self.credentials.send
        tags = {r: frame_tag(send[r], digest) for r in (self.readers(key) if to is None else to)}
        return msgpack.packb([self.sender, payload, tags], use_bin_type=True), seq

    def _key_from(self, sender: str) -> bytes:
        k = self._from.get(sender)
        if k is None:
            k = directed_key(self.credentials.receive, sender)
            if len(self._from) < 4096:
                self._from[sender] = k
        return k

    def _authenticate(self, frame: bytes) -> tuple[str, bytes]:
        try:
            outer = msgpack.unpackb(frame, raw=False, strict_map_key=True, max_array_len=3, max_map_len=1 << 16,
                                    max_str_len=256, max_bin_len=MAX_FRAME, use_list=True)
        except Exception:  # noqa: BLE001 - anything that is not our outer shape
            raise Rejected("auth", "not a sealed frame") from None
        if not (isinstance(outer, list) and len(outer) == 3 and isinstance(outer[0], str)
                and isinstance(outer[1], bytes) and isinstance(outer[2], dict)):
            raise Rejected("auth", "not a sealed frame")
        sender, payload, tags = outer
        tag = tags.get(self.sender)
        if not isinstance(tag, bytes):
            raise Rejected("auth", f"not sealed for {self.sender}")
        if not is_role(sender):
            raise Rejected("auth", f"sealed by {sender[:40]!r}, no role of a run")
        expected = frame_tag(self._key_from(sender), hashlib.sha256(payload).digest())
        if not hmac.compare_digest(tag, expected):
            raise Rejected("auth", f"bad authentication tag (not sealed by {sender} of this run)")
        return sender, payload

    def open(
        self, frame: bytes, key: str, expected: tuple[type[Message], ...] | None = None, *,
        replay_check: bool = True, owner: str | None = None,
    ) -> tuple[Message, dict]:
        """The message in ``frame`` received on ``key`` and its envelope; raises :class:`Rejected`.

        ``owner`` overrides who may send on ``key`` (the coordinator, for replies to queries)."""
        if len(frame) > MAX_FRAME:
            raise Rejected("size", f"{len(frame)} bytes, more than {MAX_FRAME}")
        if self.lockstep_layout and lockstep.is_lockstep(frame):
            return self._open_lockstep(frame, key, expected, replay_check)
        sender, payload = self._authenticate(frame)
        try:
            env = msgpack.unpackb(payload, raw=False, strict_map_key=True)
        except Exception as exc:  # noqa: BLE001 - only a holder of credentials of the run gets here
            raise Rejected("schema", f"not msgpack ({exc.__class__.__name__})") from None
        if not isinstance(env, dict) or set(env) != _ENVELOPE:
            raise Rejected("schema", "not a message envelope")
        if env["v"] != SCHEMA_VERSION:
            raise Rejected("schema", f"schema version {env['v']!r}, this build speaks {SCHEMA_VERSION}")
        if env["run"] != self.run_id:
            raise Rejected("run", f"a message of run {env['run']!r}")
        if env["from"] != sender:
            raise Rejected("sender", f"sealed by {sender}, in the name of {env['from']!r}")
        if env["key"] != key:
            raise Rejected("replay", f"sealed for {env['key']!r}, received on {key}")
        kind = env["kind"]
        if self.lockstep_layout and kind in ("state", "action"):
            raise Rejected("schema", f"a {kind} travels in the lockstep layout, not in msgpack")
        owner = owner or self.keys.owner(key)
        if owner is None or owner not in ("*", sender) or (owner == "*" and sender == OPERATOR):
            raise Rejected("sender", f"{sender} may not publish on {key}")
        speaker = _speaker(env["body"], kind)
        if speaker is not None and speaker != sender:
            raise Rejected("sender", f"{sender} sent a {kind} message in the name of {speaker}")
        inc, seq = env["inc"], env["seq"]
        if not isinstance(inc, int) or not isinstance(seq, int):
            raise Rejected("schema", "incarnation and sequence number must be integers")
        self._check_sequence(sender, key, kind, inc, seq, replay_check, note=False)
        cls = KINDS.get(kind) if isinstance(kind, str) else None
        if cls is None or (expected and cls not in expected):
            raise Rejected("schema", f"unexpected message kind {kind!r} on {key}")
        try:
            message = validate_body(cls, env["body"])
        except ProtocolError as exc:
            raise Rejected("schema", str(exc)) from None
        if replay_check:
            self._note(sender, key, inc, seq)
        return message, env

    def _open_lockstep(self, frame: bytes, key: str, expected, replay_check: bool) -> tuple[Message, dict]:
        """A frame of the lockstep layout (:mod:`protocol.lockstep`), checked as :meth:`open` checks the others."""
        try:
            if self._code is None:
                raise lockstep.LockstepFrameError("auth", f"not sealed for {self.sender}")
            code, body, sealed = lockstep.split(frame, self._code)
            sender = lockstep.role_of(code)
            lockstep.check_tag(self._key_from(sender), body, sealed)
            fields, env = lockstep.header(body, key)
            if self.keys.owner(key) != sender:
                raise Rejected("sender", f"{sender} may not publish on {key}")
            self._check_sequence(sender, key, env["kind"], env["inc"], env["seq"], replay_check, note=False)
            message = lockstep.parse(body, fields)
        except lockstep.LockstepFrameError as exc:
            raise Rejected(exc.reason, str(exc).split(": ", 1)[1]) from None
        if expected and type(message) not in expected:
            raise Rejected("schema", f"unexpected message kind {env['kind']!r} on {key}")
        if replay_check:
            self._note(sender, key, env["inc"], env["seq"])
        return message, env

    def _check_sequence(self, sender: str, key: str, kind: str, inc: int, seq: int, replay_check: bool,
                        note: bool = True) -> None:
        """Refuse a sequence number not above the last one of ``sender``'s incarnation on ``key``;
        ``note`` it as the last one (else the caller does, once the frame has passed every check)."""
        seen = self._last.get((sender, key)) if replay_check else None
        if seen is not None:
            if seq <= seen.get(inc, -1):
                raise Rejected("replay", f"{kind} #{seq} from {sender} seen already")
            if inc not in seen and len(seen) >= INCARNATIONS_KEPT and inc < min(seen):
                raise Rejected("replay", f"{kind} of {sender}'s incarnation {inc}, older than the {INCARNATIONS_KEPT} kept")
        if replay_check and note:
            self._note(sender, key, inc, seq)

    def _note(self, sender: str, key: str, inc: int, seq: int) -> None:
        seen = self._last.setdefault((sender, key), {})
        seen[inc] = seq
        if len(seen) > INCARNATIONS_KEPT:  # incarnations grow (epochs, start times): the oldest goes
            del seen[min(seen)]
