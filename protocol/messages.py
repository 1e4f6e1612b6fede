"""Every message of the swarm: pydantic models at the boundary, msgpack on the wire.

A message's body is its pydantic model dumped to a map; :mod:`protocol.auth` wraps it in the
sealed envelope that travels. The wire knows nothing of the grid or the learner: what only the
receiving role can judge (an action inside the action space, a known behaviour, parameters that
fit its networks) is checked by that role's ``check`` on subscribing (:meth:`protocol.bus.Bus.subscribe`).
numpy arrays travel as ``{"dtype", "shape", "data"}`` with the raw
bytes, so floats arrive bit for bit; arrays of NaN or infinite floats are refused.
:func:`validate_body` turns a body into a message or raises :class:`ProtocolError`: a message of
an unexpected kind, or with a bad field, is rejected, never half-read.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, PlainSerializer, ValidationError, field_validator

from consensus_swarm.protocol.defence import AggregatorName, Clip, Defence, Trim

SCHEMA_VERSION = 4
MAX_FRAME = 8 * 1024 * 1024  # the largest frame a receiver looks at (an episode's record is the largest message)


class ProtocolError(ValueError):
    """A payload that is not a valid message of this schema."""


def encode_array(a: np.ndarray) -> dict:
    a = np.ascontiguousarray(a)
    return {"dtype": a.dtype.str, "shape": list(a.shape), "data": a.tobytes()}


_DTYPES: dict[str, np.dtype] = {}  # dtype strings seen already -> their numeric dtype (bounded)
_ARRAY_FIELDS = {"dtype", "shape", "data"}


def _numeric_dtype(name: Any) -> np.dtype | None:
    dtype = _DTYPES.get(name) if isinstance(name, str) else None
    if dtype is not None:
        return dtype
    try:  # a peer's garbage must fail as a ValueError (a counted rejection), never as a TypeError
        dtype = np.dtype(name) if isinstance(name, str) else None
    except (TypeError, ValueError):
        return None
    if dtype is None or dtype.kind not in "biuf":
        return None
    if len(_DTYPES) < 64:
        _DTYPES[name] = dtype
    return dtype


def decode_array(value: Any) -> np.ndarray:
    if isinstance(value, np.ndarray):
        return value
    if not isinstance(value, dict) or value.keys() != _ARRAY_FIELDS:
        raise ValueError("an array must be a map with dtype, shape and data")
    dtype = _numeric_dtype(value["dtype"])
    if dtype is None:
        raise ValueError(f"array dtype {str(value['dtype'])[:40]!r} is not a numeric dtype")
    raw_shape = value["shape"]
    if (not isinstance(raw_shape, (list, tuple)) or len(raw_shape) > 8
            or not all(type(s) is int and 0 <= s < 2**31 for s in raw_shape)):
        raise ValueError(f"array shape {str(raw_shape)[:40]} is not a list of at most 8 non-negative sizes")
    shape = tuple(raw_shape)
    data = value["data"]
    if type(data) is not bytes or len(data) != dtype.itemsize * math.prod(shape):
        raise ValueError(f"array data does not hold {shape} values of {dtype}")
    array = np.frombuffer(data, dtype=dtype).reshape(shape).copy()
    if dtype.kind == "f" and not np.isfinite(array).all():
        raise ValueError("array holds NaN or infinite values")
    return array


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
    behaviours: list[str]
    topology_name: str
    edges: list[tuple[int, int]]
    aggregator: Defence | None = None  # the defence in force (None: unchanged)
    rollout: Literal["environment", "lockstep"] = "lockstep"  # who plays the episode: environment.rollout or every agent

    @field_validator("aggregator", mode="before")
    @classmethod
    def _no_defence(cls, value):
        return None if value == {} else value  # ({}: no defence given, as None)


class State(Message):
    """Environment to agents: the world after step ``t`` of ``episode`` (t = 0: the start): the
    agents' positions, the world's state (``observation``: every critic's input), each agent's
    own observation (``observations``; none when it is the state, as on the grid), the rewards
    r_t of that step (none at t = 0) and whether the episode is over."""

    kind: ClassVar[str] = "state"
    epoch: int
    episode: int
    t: int
    positions: Array
    observation: Array
    rewards: Array | None = None
    terminated: bool = False
    truncated: bool = False
    observations: Array | None = None


class Action(Message):
    """Agent to environment: its action for step ``t`` of ``episode``."""

    kind: ClassVar[str] = "action"
    epoch: int
    agent: int
    episode: int
    t: int
    action: int = Field(ge=0)


class RandomState(BaseModel):
    """A PCG64 generator's state (:func:`agent.policy.rng_state`): 128-bit words as 16 bytes."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    state: bytes = Field(min_length=16, max_length=16)
    inc: bytes = Field(min_length=16, max_length=16)
    has_uint32: int = Field(ge=0, le=1)
    uinteger: int = Field(ge=0, lt=2**32)


class Actor(Message):
    """Agent to environment, at the start of an environment rollout: what its action choice needs
    for ``episode``: its actor's parameters, its exploration rate and its random stream's state."""

    kind: ClassVar[str] = "actor"
    epoch: int
    agent: int
    episode: int
    params: dict[str, Array]
    epsilon: float = Field(ge=0, le=1)
    rng: RandomState


class AgentTrajectory(Message):
    """Environment to one agent, after an environment rollout: the episode as that agent saw it
    (the world's states s_0..s_T, what it observed of them unless that is the state, every
    agent's positions and rewards r_1..r_T, its own actions) and its random stream's state after
    it; under the ppo learner the round of B copies (``lengths``, ``terminals``; positions only
    on the grid, where an objective needs them, else of size 0)."""

    kind: ClassVar[str] = "trajectory"
    epoch: int
    agent: int
    episode: int
    states: Array
    positions: Array
    actions: Array
    rewards: Array
    terminated: bool
    rng: RandomState
    observations: Array | None = None
    lengths: Array | None = None  # a round of B copies (the ppo learner): each copy's steps, (B,); the arrays are (T[+1], B, ...)
    terminals: Array | None = None  # ... and whether each copy ended by the world's own rule, (B,)


class Phase(Message):
    """Agent to coordinator: what it is doing now (``swarm status``): playing the episode
    (``rollout``), learning between consensus rounds (``training``), in consensus ``round``, or
    through with the episode, its report sent (``done``)."""

    kind: ClassVar[str] = "phase"
    epoch: int
    agent: int
    episode: int
    phase: Literal["rollout", "training", "consensus", "done"]
    round: int = 0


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
    rejected: dict[str, int] = {}  # frames the environment dropped so far, by reason
    measures: dict[str, list[int | float | None]] = {}  # the world's own measures of the episode, a value per agent
    scenery: Array | None = None  # what else the episode's pictures show (MPE's landmarks)


class AgentReport(Message):
    """Agent to coordinator, after its update of ``episode``: its behaviour, predicted rewards, the
    cumulative reward of its objective, the shared parameters it holds and those it last published
    (for the consensus measures)."""

    kind: ClassVar[str] = "report"
    epoch: int
    agent: int
    episode: int
    behaviour: str
    predicted_rewards: Array
    objective: float
    params: dict[str, Array]
    published: dict[str, Array]
    training: dict[str, float | None] = {}  # the episode's mean losses and policy entropy
    suspicion: list[dict] = []  # per neighbour scored: agent.detection.Suspicion.report()
    suspects: list[int] = []  # neighbours it began to suspect in this episode
    missing: int = 0  # neighbours' parameter sets that had not come within round_timeout, over the episode
    consensus_rounds: int
    rejected: dict[str, int] = {}  # frames this agent dropped so far, by reason (protocol.auth.REASONS)


class Command(Message):
    """A request to a running coordinator (``swarm status``, ``swarm inject``, ``swarm topology apply``)."""

    kind: ClassVar[str] = "command"
    op: Literal["status", "inject", "topology", "defend", "rollout"]
    agent: int | None = None
    behaviour: str | None = None
    aggregator: AggregatorName | None = None  # defend: the new aggregator, with its trim and clip (None: the run's)
    trim: Trim | None = None
    clip: Clip | None = None
    at_episode: int | None = None
    topology_name: str = ""
    edges: list[tuple[int, int]] = []
    rollout: Literal["environment", "lockstep"] | None = None
    requester: str = ""


class Join(Message):
    """A process (``env`` or ``agent/<i>``), started by the coordinator or on another host, asks to
    take its part in the run; the :class:`Reply` carries the run's configuration, the epoch and the
    episode to start from."""

    kind: ClassVar[str] = "join"
    role: str
    pid: int
    host: str = ""


class Reply(Message):
    """The coordinator's answer to a :class:`Command` or :class:`Join` (whose sequence number is
    ``answer_to``): ``ok`` with data, or the error."""

    kind: ClassVar[str] = "reply"
    answer_to: int = 0
    ok: bool
    error: str = ""
    data: dict = {}


class Failure(Message):
    """Any process to coordinator: it is stopping because of ``error``."""

    kind: ClassVar[str] = "failure"
    role: str
    error: str


KINDS: dict[str, type[Message]] = {
    m.kind: m for m in (
        Hello, Control, Release, State, Action, Actor, AgentTrajectory, Phase, Parameters, EpisodeData, AgentReport, Command,
        Join, Reply, Failure
    )
}


def validate_body(cls: type[Message], body: Any) -> Message:
    """The message of kind ``cls`` whose dumped fields are ``body``; raise :class:`ProtocolError` naming the bad field."""
    try:
        return cls.model_validate(body)
    except ValidationError as exc:
        err = exc.errors()[0]
        raise ProtocolError(f"bad {cls.kind} message: {'.'.join(map(str, err['loc']))}: {err['msg']}") from None
