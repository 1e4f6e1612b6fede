"""Who may speak on a run's bus: the per-run secret, sealed frames, and bus credentials.

Every frame on the bus is ``msgpack(envelope) || HMAC-SHA256(key, msgpack(envelope))`` where the
envelope ``{v, kind, run, from, inc, seq, body}`` names the run, the sender's role (``coordinator``,
``env``, ``agent/<i>``, ``tool``), the epoch it started in (``inc``) and a sequence number that
grows with every frame it sends. A receiver, in this order:

1. drops frames larger than :data:`MAX_FRAME` (``size``);
2. checks the tag under the run's secret before parsing anything (``auth``);
3. checks the run id (``run``) and that the sender may publish on that key, as itself (``sender``);
4. drops a frame whose sequence number is not above the last one seen from that sender
   incarnation on that key: a replay (``replay``);
5. validates the body against the schema (``schema``): kinds, fields, array shapes, dtypes, and
   finite floats.

The secret is 32 random bytes, written hex-encoded to a file of mode 0600 (``swarm secret``).
The coordinator hands it to the processes it starts through that file's path, never on a command
line; processes on other hosts get a copy of the file. Local runs also derive the Zenoh
user/password of their bus from it (:func:`bus_credentials`), so a process without the secret
cannot even connect to the hub.
"""

from __future__ import annotations

import hashlib
import hmac
import itertools
import os
import secrets
import stat
import time
from pathlib import Path
from typing import Any

import msgpack

from protocol.keys import Keys
from protocol.messages import KINDS, SCHEMA_VERSION, Message, ProtocolError, validate_body
from runtime.roles import is_role

SECRET_BYTES = 32
TAG_BYTES = 32
MAX_FRAME = 8 * 1024 * 1024  # the largest frame a receiver looks at; ours are far smaller
REASONS = ("size", "auth", "run", "sender", "replay", "schema", "overflow")


class SecretError(ValueError):
    """A secret file that cannot be used; the message is one line naming the file and the fix."""


class Rejected(ProtocolError):
    """A frame dropped by a receiver; ``reason`` is one of :data:`REASONS`."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


# ------------------------------------------------------------------ secrets
def new_secret(path: Path) -> bytes:
    """Write a new secret to ``path`` (mode 0600, never overwriting) and return it."""
    path = Path(path)
    secret = secrets.token_bytes(SECRET_BYTES)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise SecretError(f"{path}: exists already; remove it or choose another file") from None
    except OSError as exc:
        raise SecretError(f"{path}: cannot create the secret file ({exc.strerror})") from None
    with os.fdopen(fd, "w") as f:
        f.write(secret.hex() + "\n")
    return secret


def load_secret(path: Path) -> bytes:
    """The secret in ``path``; refuses files that others may read."""
    path = Path(path)
    try:
        mode = path.stat().st_mode
        text = path.read_text().strip()
    except FileNotFoundError:
        raise SecretError(f"--secret-file {path}: no such file; make one with `swarm secret {path}`") from None
    except OSError as exc:
        raise SecretError(f"--secret-file {path}: unreadable ({exc.strerror})") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise SecretError(f"--secret-file {path}: readable by others (mode {stat.filemode(mode)}); run `chmod 600 {path}`")
    try:
        secret = bytes.fromhex(text)
    except ValueError:
        raise SecretError(f"--secret-file {path}: not a hex secret; make one with `swarm secret FILE`") from None
    if len(secret) < 16:
        raise SecretError(f"--secret-file {path}: {len(secret)} bytes is too short (16 at least); make one with `swarm secret FILE`")
    return secret


def _derive(secret: bytes, purpose: str) -> bytes:
    return hmac.new(secret, b"swarm/" + purpose.encode(), hashlib.sha256).digest()


def bus_credentials(secret: bytes) -> tuple[str, str]:
    """The Zenoh usrpwd user and password of a run's embedded hub, derived from its secret."""
    return "swarm", _derive(secret, "zenoh-usrpwd").hex()


# ------------------------------------------------------------------ frames
def _speaker(body: Any, kind: str) -> str | None:
    """The role a message body says it comes from, if it says so."""
    if not isinstance(body, dict):
        return None
    if kind == "hello":
        return "env" if body.get("role") == "env" else f"agent/{body.get('agent')}"
    if kind in ("failure", "join"):
        return body.get("role")
    if kind in ("action", "params", "report"):
        return f"agent/{body.get('agent')}"
    return None


class Sealer:
    """Seals the frames one process sends and opens the ones it receives, for one run."""

    def __init__(self, secret: bytes, run_id: str, sender: str, incarnation: int = 0) -> None:
        if not is_role(sender):
            raise ValueError(f"sender {sender!r} is not a role of a run")
        self.run_id, self.sender, self.incarnation = run_id, sender, incarnation
        self.keys = Keys(run_id)
        self._key = _derive(secret, "message-hmac")
        # Above every number an earlier incarnation on this host used; next() is atomic, so
        # threads that seal at once (replies on Zenoh's thread) never share a number.
        self._seq = itertools.count(time.time_ns() + 1)
        self._last: dict[tuple[str, int, str], int] = {}

    def seal(self, message: Message) -> bytes:
        return self.seal_numbered(message)[0]

    def seal_numbered(self, message: Message) -> tuple[bytes, int]:
        """The sealed frame of ``message`` and its sequence number."""
        seq = next(self._seq)
        payload = msgpack.packb(
            {"v": SCHEMA_VERSION, "kind": message.kind, "run": self.run_id, "from": self.sender,
             "inc": self.incarnation, "seq": seq, "body": message.model_dump()},
            use_bin_type=True,
        )
        return payload + hmac.new(self._key, payload, hashlib.sha256).digest(), seq

    def open(
        self, frame: bytes, key: str, expected: tuple[type[Message], ...] | None = None, *,
        replay_check: bool = True, owner: str | None = None,
    ) -> tuple[Message, dict]:
        """The message in ``frame`` received on ``key`` and its envelope; raises :class:`Rejected`.

        ``owner`` overrides who may send on ``key`` (the coordinator, for replies to queries)."""
        if len(frame) > MAX_FRAME:
            raise Rejected("size", f"{len(frame)} bytes, more than {MAX_FRAME}")
        if len(frame) <= TAG_BYTES:
            raise Rejected("auth", "no authentication tag")
        payload, tag = frame[:-TAG_BYTES], frame[-TAG_BYTES:]
        if not hmac.compare_digest(tag, hmac.new(self._key, payload, hashlib.sha256).digest()):
            raise Rejected("auth", "bad authentication tag (not sealed with this run's secret)")
        try:
            env = msgpack.unpackb(payload, raw=False, strict_map_key=True)
        except Exception as exc:  # noqa: BLE001 - only a sealer with the secret can get here
            raise Rejected("schema", f"not msgpack ({exc.__class__.__name__})") from None
        if not isinstance(env, dict) or set(env) != {"v", "kind", "run", "from", "inc", "seq", "body"}:
            raise Rejected("schema", "not a message envelope")
        if env["v"] != SCHEMA_VERSION:
            raise Rejected("schema", f"schema version {env['v']!r}, this build speaks {SCHEMA_VERSION}")
        if env["run"] != self.run_id:
            raise Rejected("run", f"a message of run {env['run']!r}")
        sender, kind = env["from"], env["kind"]
        owner = owner or self.keys.owner(key)
        if not isinstance(sender, str) or not is_role(sender) or owner is None:
            raise Rejected("sender", f"{sender!r} on {key}")
        if owner not in ("*", sender) or (owner == "*" and sender == "tool"):
            raise Rejected("sender", f"{sender} may not publish on {key}")
        speaker = _speaker(env["body"], kind)
        if speaker is not None and speaker != sender:
            raise Rejected("sender", f"{sender} sent a {kind} message in the name of {speaker}")
        if not isinstance(env["inc"], int) or not isinstance(env["seq"], int):
            raise Rejected("schema", "incarnation and sequence number must be integers")
        if replay_check:
            slot = (sender, env["inc"], key)
            if env["seq"] <= self._last.get(slot, -1):
                raise Rejected("replay", f"{kind} #{env['seq']} from {sender} seen already")
        cls = KINDS.get(kind) if isinstance(kind, str) else None
        if cls is None or (expected and cls not in expected):
            raise Rejected("schema", f"unexpected message kind {kind!r} on {key}")
        try:
            message = validate_body(cls, env["body"])
        except ProtocolError as exc:
            raise Rejected("schema", str(exc)) from None
        if replay_check:
            self._last[(sender, env["inc"], key)] = env["seq"]
        return message, env
