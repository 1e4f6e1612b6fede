"""An agent's policy: its actor's forward pass in numpy (float64) and its epsilon-greedy action choice.

This is the only code that turns an actor and a random stream into actions. The agent's learner
runs it when it acts step by step (lockstep rollouts, and the step schedule, whose actor changes
every step); the environment runs it when it plays a whole episode for every agent (environment
rollouts, :mod:`environment.rollout`), on the very float64 weights and random state the agent
sent it. Both therefore draw the same actions. Numpy only: the environment process needs no torch.
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Mapping

import numpy as np

Layers = list[tuple[np.ndarray, np.ndarray]]  # (weight (out, in), bias (out,)) per Dense layer, float64
ACTOR_LAYERS = ("0", "2", "4")  # the Linear layers of agent.networks.mlp, by state_dict prefix


def actor_shapes(in_dim: int, hidden: int, n_actions: int) -> dict[str, tuple[int, ...]]:
    """Names and shapes of an actor's tensors (``agent.networks.mlp(in_dim, hidden, n_actions)``)."""
    dims = [(hidden, in_dim), (hidden, hidden), (n_actions, hidden)]
    return {name: shape for k, (out, inp) in zip(ACTOR_LAYERS, dims, strict=True)
            for name, shape in ((f"{k}.weight", (out, inp)), (f"{k}.bias", (out,)))}


def layers_of(params: Mapping[str, np.ndarray], index: tuple[int, int] | None = None) -> Layers:
    """The float64 layers of an actor given as its ``state_dict`` arrays (``0.weight``, ``0.bias``, ...).
    float32 to float64 is exact, so an actor sent as float32 acts as the agent's own does.

    ``index``: (agent, agents) for an actor whose input ends with a one-hot of its agent's index
    (``agent_index``): the one-hot's column is folded into the first layer's bias, so the layers
    act on the agent's observation alone, as every rollout gives it."""
    layers = [(np.asarray(params[f"{k}.weight"]).astype(np.float64), np.asarray(params[f"{k}.bias"]).astype(np.float64))
              for k in ACTOR_LAYERS]
    if index is not None:
        agent, agents = index
        w, b = layers[0]
        own = w.shape[1] - agents
        layers[0] = (np.ascontiguousarray(w[:, :own]), b + w[:, own + agent])
    return layers


def forward(layers: Layers, x: np.ndarray) -> np.ndarray:
    """The MLP in numpy (float64): Dense, ReLU, Dense, ReLU, Dense (linear output)."""
    h = x.astype(np.float64)
    for k, (w, b) in enumerate(layers):
        h = h @ w.T + b
        if k < len(layers) - 1:
            h = np.maximum(h, 0.0)
    return h


def softmax(logits: np.ndarray) -> np.ndarray:
    z = np.exp(logits - logits.max())
    pi = z / z.sum()
    pi.flags.writeable = False
    return pi


def entropy(pi: np.ndarray) -> float:
    """``-sum_a pi(a) log pi(a)`` (``max(pi, 1e-300)`` inside the log: np.clip costs 7 us a call)."""
    return float(-(pi * np.log(np.maximum(pi, 1e-300))).sum())


class Policy:
    """``pi_i(. | s)`` of one actor, remembered per state: within an episode the agents come back
    to the same states again and again (once they have learned, they stand on the consensus
    cell), and the same weights give the same pi, so each state's forward pass runs once.

    A policy is asked about the states of one agent: arrays of one dtype and shape (a state of
    another kind is refused, so that equal bytes can never stand for different states)."""

    MAX_STATES = 1 << 16  # remembered states (an episode visits at most steps + 1)

    def __init__(self, layers: Layers) -> None:
        self.layers = layers
        self.n_actions = int(layers[-1][1].shape[0])
        self._known: dict[bytes, list] = {}  # state -> [pi, its cdf, cdf[-1], its entropy (None until asked)]
        self._kind: tuple[np.dtype, tuple[int, ...]] | None = None

    def _of(self, obs: np.ndarray, state: bytes | None) -> list:
        if self._kind is None:
            self._kind = (obs.dtype, obs.shape)
        elif obs.dtype != self._kind[0] or obs.shape != self._kind[1]:
            raise ValueError(f"a state of {obs.dtype}{list(obs.shape)}: this policy acts on {self._kind[0]}{list(self._kind[1])}")
        key = obs.tobytes() if state is None else state
        known = self._known.get(key)
        if known is None:
            pi = softmax(forward(self.layers, obs))
            cdf = np.cumsum(pi).tolist()
            known = [pi, cdf, cdf[-1], None]
            if len(self._known) < self.MAX_STATES:
                self._known[key] = known
        return known

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self._of(obs, None)[0]

    def entropy(self, obs: np.ndarray) -> float:
        """:func:`entropy` of ``pi(. | obs)``, remembered with it."""
        known = self._of(obs, None)
        if known[3] is None:
            known[3] = entropy(known[0])
        return known[3]

    def act(self, rng: np.random.Generator, epsilon: float, obs: np.ndarray, state: bytes | None = None) -> int:
        """Epsilon-greedy over the actor: with probability ``epsilon`` a uniform action, else a
        sample of pi: the first action whose cumulative probability exceeds a uniform draw times
        the total (the policy is computed only when it is sampled). ``state``: ``obs.tobytes()``,
        if the caller has it already (a rollout asks every agent about the same state)."""
        n = self.n_actions
        if rng.random() < epsilon:
            return int(rng.integers(n))
        _, cdf, total, _ = self._of(obs, state)
        return min(bisect_right(cdf, rng.random() * total), n - 1)


class GreedyPolicy:
    """A :class:`Policy` acting without chance: its most probable action (the first of equals),
    whatever the exploration rate and the random stream (``swarm evaluate --greedy``)."""

    def __init__(self, policy: Policy) -> None:
        self.policy = policy

    def act(self, rng: np.random.Generator, epsilon: float, obs: np.ndarray, state: bytes | None = None) -> int:
        return int(np.argmax(self.policy._of(obs, state)[0]))


def tanh_forward(layers: Layers, x: np.ndarray) -> np.ndarray:
    """The ``ppo`` learner's MLP in numpy (float64): Dense, tanh, Dense, tanh, Dense (linear output)."""
    h = x.astype(np.float64)
    for k, (w, b) in enumerate(layers):
        h = h @ w.T + b
        if k < len(layers) - 1:
            h = np.tanh(h)
    return h


class BatchPolicy:
    """The ``ppo`` learner's actor acting on B copies at once (:func:`environment.batch.batch_rollout`),
    float64 like :class:`Policy`: Discrete actions sampled from the softmax (the first action whose
    cumulative probability exceeds a uniform draw times the total, one draw per copy), Box
    actions from the diagonal Gaussian ``mean(o) + exp(log_std) z``, ``z ~ N(0, 1)`` (unclipped:
    the world clips them). ``params``: the actor's tensors, with ``log_std`` for Box actions;
    ``index``: as :func:`layers_of`'s."""

    def __init__(self, params: Mapping[str, np.ndarray], rng: np.random.Generator, continuous: bool,
                 index: tuple[int, int] | None = None) -> None:
        self.layers = layers_of(params, index)
        self.rng = rng
        self.continuous = continuous
        self.std = np.exp(np.asarray(params["log_std"], dtype=np.float64)) if continuous else None

    def act(self, obs: np.ndarray) -> np.ndarray:
        out = tanh_forward(self.layers, obs)
        if self.continuous:
            return out + self.std * self.rng.standard_normal(out.shape)
        z = np.exp(out - out.max(axis=1, keepdims=True))
        cdf = np.cumsum(z, axis=1)
        u = self.rng.random(len(out)) * cdf[:, -1]
        return np.minimum((cdf <= u[:, None]).sum(axis=1), out.shape[1] - 1).astype(np.int64)


class GreedyBatchPolicy(BatchPolicy):
    """A :class:`BatchPolicy` acting without chance: the most probable action (Discrete), the
    Gaussian's mean (Box) (``swarm evaluate --greedy``)."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        out = tanh_forward(self.layers, obs)
        return out if self.continuous else out.argmax(axis=1).astype(np.int64)


# ------------------------------------------------------------ random state on the wire
def rng_state(rng: np.random.Generator) -> dict:
    """The state of a PCG64 generator as plain, msgpack-able data (128-bit words as 16 bytes)."""
    s = rng.bit_generator.state
    if s["bit_generator"] != "PCG64":
        raise ValueError(f"only PCG64 generators travel, not {s['bit_generator']}")
    return {"state": int(s["state"]["state"]).to_bytes(16, "big"), "inc": int(s["state"]["inc"]).to_bytes(16, "big"),
            "has_uint32": int(s["has_uint32"]), "uinteger": int(s["uinteger"])}


def set_rng_state(rng: np.random.Generator, data: Mapping) -> None:
    """Give ``rng`` (PCG64) the state :func:`rng_state` wrote; ValueError for data that is none."""
    try:
        state, inc = (int.from_bytes(data[k], "big") for k in ("state", "inc"))
        has, word = int(data["has_uint32"]), int(data["uinteger"])
        if len(data["state"]) != 16 or len(data["inc"]) != 16 or has not in (0, 1) or not 0 <= word < 2**32:
            raise ValueError
    except (KeyError, TypeError, ValueError):
        raise ValueError("not a PCG64 state (16-byte state and inc, has_uint32 0 or 1, a 32-bit uinteger)") from None
    rng.bit_generator.state = {"bit_generator": "PCG64", "state": {"state": state, "inc": inc},
                               "has_uint32": has, "uinteger": word}


def generator_from(data: Mapping) -> np.random.Generator:
    """A new PCG64 generator in the state :func:`rng_state` wrote."""
    rng = np.random.Generator(np.random.PCG64(0))
    set_rng_state(rng, data)
    return rng
