"""The frames of a lockstep step, State and Action, in a fixed binary layout.

A lockstep step is one ``State`` from the environment to every agent and one ``Action`` from each
agent back: N + 1 frames, each sealed once and opened by every reader, every step. Through msgpack
and pydantic (:mod:`protocol.auth`) that cost about 25 to 55 us of Python per frame here, several
times the step's own work; in this layout a frame is packed and checked with one ``struct`` call
and a few slices. Every other message stays in msgpack.

``frame := body || tags || count``, little-endian:

* ``body := MAGIC kind flags n sender key inc seq epoch episode t payload``: ``MAGIC`` (``SWL``
  and the schema version), ``kind`` (1 state, 2 action), ``flags`` (state: rewards present,
  terminated, truncated), ``n`` (agents), ``sender`` (``-1`` the environment, ``i`` agent i), ``key``
  (the first 8 bytes of BLAKE2b of the key the frame is published on), the sender's incarnation
  and sequence number, the epoch, episode and step; then a state's shape (its state's size, its
  per-agent observations' size or 0 when every agent observes the state, its positions' second
  dimension or 0 for one position per agent, their dtype: int64 or float64) and its arrays: the
  positions, the state (float32), the observations (float32, if any) and the rewards (float64, if
  flagged); or the action (int64);
* ``tags``: per reader, its code (int32, as ``sender``) and ``BLAKE2b-128(body, key=K_{sender->reader})``:
  one keyed hash of the frame per reader (no SHA-256 first: the body is a few hundred bytes);
* ``count``: the number of tags (uint16).

A receiver checks, in the order and with the reasons of :class:`protocol.auth.Sealer`: the tag
sealed for it under the key of the sender the frame names (``auth``); that the frame was sealed
for the key it came on (``replay``), and by the key's owner in its own name (``sender``); its
sequence number against the last one of that sender, incarnation and key (``replay``, in the
sealer's bookkeeping); the exact length of the body and finite floats (``schema``).
"""

from __future__ import annotations

import functools
import hashlib
import hmac
import struct

import numpy as np

from consensus_swarm.protocol.messages import SCHEMA_VERSION, Action, Message, State

MAGIC = b"SWL" + bytes([SCHEMA_VERSION])
KINDS = {"state": 1, "action": 2}
_HEADER = struct.Struct("<4sBBHi8sQQqqq")  # magic kind flags n sender key inc seq epoch episode t
_TAG = struct.Struct("<i16s")
_COUNT = struct.Struct("<H")
_ACTION = struct.Struct("<q")
_SHAPE = struct.Struct("<IIHB")  # state size, observation size (0: none), positions' second dimension (0: none), dtype
POSITION_DTYPES = (np.dtype("<i8"), np.dtype("<f8"))
TAG_BYTES = 16
HAS_REWARDS, TERMINATED, TRUNCATED = 1, 2, 4
ENV_CODE = -1


class LockstepFrameError(ValueError):
    """A frame of this layout that a receiver drops; ``reason`` as :data:`protocol.auth.REASONS`."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


def is_lockstep(frame: bytes) -> bool:
    return frame[:3] == MAGIC[:3]


def code(role: str) -> int | None:
    """The sender/reader code of a role that speaks this layout (the environment, an agent)."""
    if role == "env":
        return ENV_CODE
    head, _, tail = role.partition("/")
    return int(tail) if head == "agent" and tail.isdigit() and str(int(tail)) == tail else None


def role_of(value: int) -> str:
    return "env" if value == ENV_CODE else f"agent/{value}"


@functools.lru_cache(maxsize=4096)
def key_digest(key: str) -> bytes:
    return hashlib.blake2b(key.encode(), digest_size=8).digest()


def tag(key: bytes, body: bytes) -> bytes:
    return hashlib.blake2b(body, key=key, digest_size=TAG_BYTES).digest()


def pack(message: Message, sender: int, key: str, inc: int, seq: int, tag_keys: list[tuple[int, bytes]]) -> bytes:
    """The frame of a :class:`State` or :class:`Action` published on ``key``, with a tag for each
    ``(reader code, K_{sender->reader})``."""
    if isinstance(message, State):
        positions = np.asarray(message.positions)
        n = len(positions)
        flags = (HAS_REWARDS if message.rewards is not None else 0) | (TERMINATED if message.terminated else 0) | (
            TRUNCATED if message.truncated else 0)
        head = _HEADER.pack(MAGIC, KINDS["state"], flags, n, sender, key_digest(key), inc, seq, message.epoch,
                            message.episode, message.t)
        kind = 1 if positions.dtype.kind == "f" else 0
        own = message.observations
        shape = _SHAPE.pack(np.asarray(message.observation).size, 0 if own is None else np.asarray(own).shape[-1],
                            positions.shape[1] if positions.ndim > 1 else 0, kind)
        parts = [head, shape, np.ascontiguousarray(positions, dtype=POSITION_DTYPES[kind]).tobytes(),
                 np.ascontiguousarray(message.observation, dtype="<f4").tobytes()]
        if own is not None:
            parts.append(np.ascontiguousarray(own, dtype="<f4").tobytes())
        if message.rewards is not None:
            parts.append(np.ascontiguousarray(message.rewards, dtype="<f8").tobytes())
        body = b"".join(parts)
    elif isinstance(message, Action):
        body = _HEADER.pack(MAGIC, KINDS["action"], 0, 0, sender, key_digest(key), inc, seq, message.epoch,
                            message.episode, message.t) + _ACTION.pack(message.action)
    else:
        raise TypeError(f"only State and Action travel in the lockstep layout, not {type(message).__name__}")
    return b"".join([body, *(_TAG.pack(r, tag(k, body)) for r, k in tag_keys), _COUNT.pack(len(tag_keys))])


def split(frame: bytes, reader: int) -> tuple[int, bytes, bytes]:
    """``(sender code, body, the tag sealed for reader)`` of a frame; ``auth`` if it has no such tag."""
    if len(frame) < _HEADER.size + _COUNT.size or frame[:4] != MAGIC:
        raise LockstepFrameError("auth" if frame[:3] != MAGIC[:3] else "schema",
                                 "not a lockstep frame of this schema version")
    (count,) = _COUNT.unpack_from(frame, len(frame) - _COUNT.size)
    end = len(frame) - _COUNT.size - count * _TAG.size
    if end < _HEADER.size:
        raise LockstepFrameError("auth", "not a sealed frame")
    for k in range(count):
        who, sealed = _TAG.unpack_from(frame, end + k * _TAG.size)
        if who == reader:
            break
    else:
        raise LockstepFrameError("auth", f"not sealed for {role_of(reader)}")
    sender = _HEADER.unpack_from(frame)[4]
    return sender, frame[:end], sealed


def check_tag(expected_key: bytes, body: bytes, sealed: bytes) -> None:
    if not hmac.compare_digest(tag(expected_key, body), sealed):
        raise LockstepFrameError("auth", "bad authentication tag")


def header(body: bytes, key: str) -> tuple[tuple, dict]:
    """The header fields of an authenticated body received on ``key`` and its envelope (``from``,
    ``inc``, ``seq``, ``kind``); ``replay`` for a frame sealed for another key."""
    fields = _HEADER.unpack_from(body)
    _, kind, _, _, sender, digest, inc, seq = fields[:8]
    if digest != key_digest(key):
        raise LockstepFrameError("replay", f"sealed for another key than {key}")
    name = "action" if kind == KINDS["action"] else "state" if kind == KINDS["state"] else f"kind {kind}"
    return fields, {"from": role_of(sender), "inc": inc, "seq": seq, "kind": name}


def parse(body: bytes, fields: tuple) -> Message:
    """The message of a body with these :func:`header` fields; ``schema`` for one whose length or values are wrong."""
    _, kind, flags, n, sender, _, _, _, epoch, episode, t = fields
    rest = memoryview(body)[_HEADER.size:]
    if kind == KINDS["action"]:
        if len(rest) != _ACTION.size or flags or n:
            raise LockstepFrameError("schema", "an action frame of the wrong length")
        (action,) = _ACTION.unpack_from(rest)
        if action < 0:
            raise LockstepFrameError("schema", f"action {action} is negative")
        return Action.model_construct(epoch=epoch, agent=sender, episode=episode, t=t, action=action)
    if kind != KINDS["state"] or flags & ~(HAS_REWARDS | TERMINATED | TRUNCATED) or len(rest) < _SHAPE.size:
        raise LockstepFrameError("schema", f"unknown lockstep frame kind {kind} or flags {flags}")
    state_size, obs_size, dims, dtype = _SHAPE.unpack_from(rest)
    if dtype >= len(POSITION_DTYPES):
        raise LockstepFrameError("schema", f"positions of unknown dtype {dtype}")
    per = max(dims, 1)
    sizes = [n * per * 8, state_size * 4, n * obs_size * 4, n * 8 if flags & HAS_REWARDS else 0]
    if len(rest) != _SHAPE.size + sum(sizes):
        raise LockstepFrameError("schema", f"a state of {n} agents in {len(rest)} bytes, not {_SHAPE.size + sum(sizes)}")
    own = bytearray(rest[_SHAPE.size:])  # one copy, so that the arrays are the receiver's own (writable) memory
    offsets = np.cumsum([0, *sizes])
    positions = np.frombuffer(own, dtype=POSITION_DTYPES[dtype], count=n * per)
    positions = positions.reshape(n, dims) if dims else positions
    observation = np.frombuffer(own, dtype="<f4", count=state_size, offset=int(offsets[1]))
    observations = (np.frombuffer(own, dtype="<f4", count=n * obs_size, offset=int(offsets[2])).reshape(n, obs_size)
                    if obs_size else None)
    rewards = np.frombuffer(own, dtype="<f8", count=n, offset=int(offsets[3])) if flags & HAS_REWARDS else None
    floats = [observation, *(a for a in (observations, rewards) if a is not None), *([positions] if dtype else [])]
    if not all(np.isfinite(a).all() for a in floats):
        raise LockstepFrameError("schema", "a state holds NaN or infinite values")
    return State.model_construct(epoch=epoch, episode=episode, t=t, positions=positions, observation=observation,
                                 rewards=rewards, terminated=bool(flags & TERMINATED), truncated=bool(flags & TRUNCATED),
                                 observations=observations)
