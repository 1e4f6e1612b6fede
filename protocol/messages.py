"""Every message of the swarm: pydantic models at the boundary, msgpack on the wire.

A payload is the msgpack map ``{"v": SCHEMA_VERSION, "kind": KIND, "body": {...}}``. numpy arrays
travel as ``{"dtype", "shape", "data"}`` with the raw bytes, so floats arrive bit for bit.
:func:`decode` turns bytes into a message or raises :class:`ProtocolError`: garbage on the bus,
a message of another schema version or of an unexpected kind is rejected, never half-read.
"""

from __future__ import annotations

from typing import Annotated, Any, ClassVar, Literal

import msgpack
import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, PlainSerializer, ValidationError

SCHEMA_VERSION = 1


class ProtocolError(ValueError):
    """A payload that is not a valid message of this schema."""


def encode_array(a: np.ndarray) -> dict:
    a = np.ascontiguousarray(a)
    return {"dtype": a.dtype.str, "shape": list(a.shape), "data": a.tobytes()}


def decode_array(value: Any) -> np.ndarray:
    if isinstance(value, np.ndarray):
        return value
    if not isinstance(value, dict) or set(value) != {"dtype", "shape", "data"}:
        raise ValueError("an array must be a map with dtype, shape and data")
    dtype = np.dtype(value["dtype"])
    if dtype.kind not in "biuf":
        raise ValueError(f"array dtype {dtype} is not numeric")
    shape = tuple(int(s) for s in value["shape"])
    data = value["data"]
    if not isinstance(data, bytes) or len(data) != dtype.itemsize * int(np.prod(shape, dtype=np.int64)):
        raise ValueError(f"array data does not hold {shape} values of {dtype}")
    return np.frombuffer(data, dtype=dtype).reshape(shape).copy()


Array = Annotated[np.ndarray, BeforeValidator(decode_array), PlainSerializer(encode_array)]


class Message(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, arbitrary_types_allowed=True)
    kind: ClassVar[str]


class Hello(Message):
    """A process is subscribed, sees its peers and is ready for ``epoch`` (role ``env`` or ``agent``)."""

    kind: ClassVar[str] = "hello"
    role: Literal["env", "agent"]
    agent: int = -1
    pid: int
    epoch: int


class Control(Message):
    """Coordinator to everyone: ``stop`` now; ``finish`` (all results are in: exit); or ``rewind``:
    go back to the checkpoint at the start of ``episode`` and wait there in ``epoch``, with
    ``restarted`` (a role) coming back as a new process."""

    kind: ClassVar[str] = "control"
    command: Literal["stop", "finish", "rewind"]
    reason: str = ""
    episode: int = 0
    epoch: int = 0
    restarted: str = ""


class Release(Message):
    """Coordinator to everyone: play ``episode`` in ``epoch`` under these behaviours and this graph."""

    kind: ClassVar[str] = "release"
    episode: int
    epoch: int
    behaviours: list[Literal["cooperative", "malicious"]]
    topology_name: str
    edges: list[tuple[int, int]]


class State(Message):
    """Environment to agents: the positions after step ``t`` of ``episode`` (t = 0: the start),
    with the rewards r_t of that step (none at t = 0) and whether the episode is over."""

    kind: ClassVar[str] = "state"
    epoch: int
    episode: int
    t: int
    positions: Array
    rewards: Array | None = None
    terminated: bool = False
    truncated: bool = False


class Action(Message):
    """Agent to environment: its action for step ``t`` of ``episode``."""

    kind: ClassVar[str] = "action"
    epoch: int
    agent: int
    episode: int
    t: int
    action: int


class Parameters(Message):
    """Agent to its neighbours: its critic and/or reward-network parameters of consensus ``round``."""

    kind: ClassVar[str] = "params"
    epoch: int
    agent: int
    episode: int
    round: int
    params: dict[str, Array]


class EpisodeData(Message):
    """Environment to coordinator: what happened in one episode (positions s_0..s_T, actions, rewards)."""

    kind: ClassVar[str] = "episode"
    epoch: int
    episode: int
    positions: Array
    actions: Array
    rewards: Array
    terminated: bool


class AgentReport(Message):
    """Agent to coordinator, after its update of ``episode``: its behaviour and predicted rewards."""

    kind: ClassVar[str] = "report"
    epoch: int
    agent: int
    episode: int
    behaviour: Literal["cooperative", "malicious"]
    predicted_rewards: Array
    consensus_rounds: int


class Command(Message):
    """A request to a running coordinator (``swarm status``, ``swarm inject``, ``swarm topology apply``)."""

    kind: ClassVar[str] = "command"
    op: Literal["status", "inject", "topology"]
    agent: int | None = None
    behaviour: Literal["cooperative", "malicious"] | None = None
    at_episode: int | None = None
    topology_name: str = ""
    edges: list[tuple[int, int]] = []
    requester: str = ""


class Reply(Message):
    """The coordinator's answer to a :class:`Command`: ``ok`` with data, or the error."""

    kind: ClassVar[str] = "reply"
    ok: bool
    error: str = ""
    data: dict = {}


class Failure(Message):
    """Any process to coordinator: it is stopping because of ``error``."""

    kind: ClassVar[str] = "failure"
    role: str
    error: str


KINDS: dict[str, type[Message]] = {
    m.kind: m for m in (Hello, Control, Release, State, Action, Parameters, EpisodeData, AgentReport, Command, Reply, Failure)
}


def encode(message: Message) -> bytes:
    return msgpack.packb(
        {"v": SCHEMA_VERSION, "kind": message.kind, "body": message.model_dump()}, use_bin_type=True
    )


def decode(payload: bytes, expected: tuple[type[Message], ...] | None = None) -> Message:
    """Parse one payload; raise :class:`ProtocolError` naming what is wrong with it."""
    try:
        envelope = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise ProtocolError(f"not msgpack ({exc.__class__.__name__})") from None
    if not isinstance(envelope, dict) or set(envelope) != {"v", "kind", "body"}:
        raise ProtocolError("not a message envelope {v, kind, body}")
    if envelope["v"] != SCHEMA_VERSION:
        raise ProtocolError(f"schema version {envelope['v']!r}, this build speaks {SCHEMA_VERSION}")
    cls = KINDS.get(envelope["kind"]) if isinstance(envelope["kind"], str) else None
    if cls is None or (expected and cls not in expected):
        raise ProtocolError(f"unexpected message kind {envelope['kind']!r}")
    try:
        return cls.model_validate(envelope["body"])
    except ValidationError as exc:
        err = exc.errors()[0]
        raise ProtocolError(f"bad {cls.kind} message: {'.'.join(map(str, err['loc']))}: {err['msg']}") from None
