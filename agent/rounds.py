"""An agent's consensus round, shared by both learners: what it publishes, what it averages.

A round names the networks it is about (``reward``, ``critic``, ``actor``: :data:`agent.sharing.ROUNDS`);
those the run does not share (``share``) are left out, and a round left empty is not played. The
agent publishes its parameters of the rest (as its kind says: held, corrupted or nothing), scores
its neighbours (a cooperative agent with detection on), and, unless its kind skips consensus,
takes the aggregate of its own and its neighbours' by the aggregator in force. The critic and the
reward network are aggregated on the world's states (the projection aggregator evaluates them
there); the actor on the agent's own actor inputs, each network on its own input.
"""

from __future__ import annotations

from collections.abc import Generator

import numpy as np
import torch

from consensus_swarm.agent.aggregators import aggregate
from consensus_swarm.agent.behaviours import KINDS, applies_consensus
from consensus_swarm.agent.consensus import Params
from consensus_swarm.agent.detection import scores
from consensus_swarm.agent.networks import get_params, set_params
from consensus_swarm.topologies.weights import neighbours

ConsensusRound = Generator[Params, dict[int, Params], None]


class SharedNetworks:
    """The consensus part of every learner, :class:`agent.base.Learner` (its attributes: ``actor``,
    ``critic``, ``reward_net``, ``share``, ``behaviour``, ``weights``, ``aggregator``, ``suspicion``, ...)."""

    def _network(self, name: str) -> torch.nn.Module:
        return {"reward": self.reward_net, "critic": self.critic, "actor": self.actor}[name]

    def _consensus(self, names: tuple[str, ...], states: np.ndarray, inputs: np.ndarray | None = None) -> ConsensusRound:
        """One consensus round over the networks ``names`` that the run shares: publish (``None``:
        nothing, for a silent agent), receive what the neighbours sent (a silent or late one is
        absent), score them (cooperative agents), and aggregate (unless this agent's kind skips
        consensus, keeping its own). ``states``: the agent's states of the update, and ``inputs``
        its actor's inputs there (the projection aggregator's)."""
        names = tuple(n for n in names if n in self.share)
        if not names:
            return
        own = self.shared_params(names)
        published = self._publish(own)
        self.rounds_as_kind += 1
        if published is not None:
            self.published.update(published)
        received = yield published
        received = {j: p for j, p in received.items() if within_limit(p, self.param_limit)}
        if self.behaviour == "cooperative" and self.suspicion.detection.enabled:
            self.suspicion.observe(scores(own, received))
        if not applies_consensus(self.behaviour, self.adversary.consensus):
            return  # (what it went without does not matter to an agent that keeps its own)
        self.missing += sum(1 for j in neighbours(self.weights, self.id) if j not in received)
        row = self.weights[self.id]
        values = [n for n in names if n != "actor"]
        if values:
            part = lambda p: {k: v for k, v in p.items() if not k.startswith("actor/")}  # noqa: E731
            self._load_shared(aggregate(self.aggregator, row, self.id, part(own), {j: part(p) for j, p in received.items()},
                                        states, self.activation), values)
        if "actor" in names:
            part = lambda p: {k: v for k, v in p.items() if k.startswith("actor/")}  # noqa: E731
            self._load_shared(aggregate(self.aggregator, row, self.id, part(own), {j: part(p) for j, p in received.items()},
                                        inputs, self.activation), ("actor",))

    def actor_params(self) -> dict[str, np.ndarray]:
        """The actor's tensors (what an ``Actor`` message carries; ppo's Gaussian actor adds ``log_std``)."""
        return get_params(self.actor)

    def _set_actor(self, params: Params) -> None:
        set_params(self.actor, params)
        self._policy = None

    def shared_params(self, names: tuple[str, ...] | None = None) -> Params:
        """The parameters this agent holds of the networks ``names`` (default: those it shares, and
        the critic and reward network whatever it shares), named ``reward/...``, ``critic/...``,
        ``actor/...``."""
        names = names or self.held_networks()
        return {f"{n}/{k}": v for n in names
                for k, v in (self.actor_params() if n == "actor" else get_params(self._network(n))).items()}

    def held_networks(self) -> tuple[str, ...]:
        """The networks an agent reports it holds (``consensus.csv`` measures them): the critic and
        the reward network, and the actor when it is shared."""
        return ("reward", "critic", "actor") if "actor" in self.share else ("reward", "critic")

    def _load_shared(self, params: Params, names: tuple[str, ...] = ("reward", "critic")) -> None:
        for n in names:
            mine = {k.split("/", 1)[1]: v for k, v in params.items() if k.startswith(n + "/")}
            self._set_actor(mine) if n == "actor" else set_params(self._network(n), mine)

    def _publish(self, own: Params) -> Params | None:
        """What goes on the wire: the held parameters; for the ``byzantine`` kind their image under
        ``byzantine_scale`` (or fresh Gaussian noise of std ``byzantine_noise``); for the ``silent``
        kind nothing (None) after its first round as silent."""
        publishes = KINDS[self.behaviour].publishes
        if publishes == "held" or (publishes == "nothing" and self.rounds_as_kind == 0):
            return own
        if publishes == "nothing":
            return None
        noise = self.adversary.byzantine_noise
        if noise is not None:
            return {k: self.noise_rng.normal(0.0, noise, v.shape).astype(np.float32) for k, v in own.items()}
        return {k: (v.astype(np.float64) * self.adversary.byzantine_scale).astype(np.float32) for k, v in own.items()}

    def trains_actor(self) -> bool:
        """Whether this agent's actor learns: always, but for a kind that does not train what it
        shares (faulty) once the actor is shared: then the actor it acts with and publishes stays
        as it was when it turned faulty."""
        return KINDS[self.behaviour].trains_shared or "actor" not in self.share


def within_limit(params: Params, limit: float) -> bool:
    """Whether every value of a received parameter set lies within ``limit`` in magnitude. A set
    beyond it (an insider's 3e38: finite, so it passes every message check, yet enough to make a
    network's outputs inf) is dropped like a missing neighbour's, on both transports."""
    return all(float(np.max(np.abs(v), initial=0.0)) <= limit for v in params.values())
