"""A whole episode played by whoever owns the world, every agent's action chosen on the spot.

Under the episode schedule an agent's actor does not change during an episode, so its every action
is a function of its actor, the state and its own random stream. :func:`rollout` plays the episode
in one tight loop: the environment's own episode generator (:func:`environment.driver.serve`, the
code a lockstep rollout drives too) and, at every step, each agent's action drawn by
:meth:`agent.policy.Policy.act` from that agent's actor and random state. The in-process runner
passes the learners' own policies and generators; the environment process rebuilds them from the
``Actor`` messages the agents send (their float32 actor parameters, their generator's state) and
sends each agent its :class:`Trajectory` back, with its generator's state after the episode. Both
draw exactly the numbers the agents would have drawn acting step by step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from consensus_swarm.environment.driver import finish, serve
from consensus_swarm.environment.world import World
from consensus_swarm.runtime import watchdog


class Policy(Protocol):
    """An agent's action choice (:class:`agent.policy.Policy`)."""

    def act(self, rng: np.random.Generator, epsilon: float, obs: np.ndarray, state: bytes | None = None) -> int: ...


@dataclass
class RolloutActor:
    """What one agent's action choice needs: its policy, its random stream, its exploration rate."""

    policy: Policy
    rng: np.random.Generator
    epsilon: float


@dataclass(frozen=True)
class Trajectory:
    """One agent's view of an episode: what its learner trains on.

    ``states``: the world's states s_0..s_T, (T+1, state), what its critic and reward network see;
    ``positions``: every agent's position, (T+1, N, ...); ``actions``: this agent's a_0..a_{T-1};
    ``rewards``: every agent's r_1..r_T, (T, N); ``observations``: what its actor saw, (T+1, obs),
    or None when that is the state (the grid)."""

    states: np.ndarray
    positions: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminated: bool
    observations: np.ndarray | None = None

    @property
    def seen(self) -> np.ndarray:
        """What the actor acted on at s_0..s_T."""
        return self.states if self.observations is None else self.observations


@dataclass(frozen=True)
class Rollout:
    """What happened in an episode: every agent's arrays, as :meth:`environment.metrics.EpisodeRecord.arrays` gives them."""

    states: np.ndarray  # (T+1, state) float32: the world's states (the grid's observation every agent acted on)
    positions: np.ndarray  # (T+1, N, ...)
    actions: np.ndarray  # (T, N) int64
    rewards: np.ndarray  # (T, N) float64
    terminated: bool
    observations: np.ndarray | None = None  # (T+1, N, obs) float32: each agent's own; None: the states
    measures: dict | None = None  # the world's measures of the episode
    scenery: np.ndarray | None = None
    widths: tuple[int, ...] = ()  # each agent's own observation size, in a world of unlike agents (rows are padded)

    def trajectory(self, agent: int) -> Trajectory:
        own = None if self.observations is None else np.ascontiguousarray(
            self.observations[:, agent, :self.widths[agent]] if self.widths else self.observations[:, agent])
        return Trajectory(self.states, self.positions, np.ascontiguousarray(self.actions[:, agent]), self.rewards,
                          self.terminated, own)


def rollout(world: World, actors: list[RolloutActor], episode: int) -> Rollout:
    """Play ``episode`` of ``world`` to its end, each agent acting with its :class:`RolloutActor`
    (whose generator it advances, as the agent's own acting would)."""
    steps = serve(world, episode)
    obs = next(steps)
    states, observations = [obs.observation], [obs.observations]
    shared = obs.observations is None
    spaces = world.spaces
    widths = tuple(spaces.of(i).observation for i in range(spaces.agents)) if spaces.unlike else ()
    while not obs.last:
        watchdog.tick()
        if shared:  # every agent acts on the state: one key for them all
            o, state = obs.observation, obs.observation.tobytes()
            chosen = [a.policy.act(a.rng, a.epsilon, o, state) for a in actors]
        elif widths:  # each actor reads its own observation's values
            chosen = [a.policy.act(a.rng, a.epsilon, obs.observations[i, :widths[i]]) for i, a in enumerate(actors)]
        else:
            chosen = [a.policy.act(a.rng, a.epsilon, obs.observations[i]) for i, a in enumerate(actors)]
        obs = steps.send(np.array(chosen, dtype=np.int64))
        states.append(obs.observation)
        observations.append(obs.observations)
    record = finish(steps)
    return Rollout(np.stack(states), *record.arrays(), record.terminated, None if shared else np.stack(observations),
                   record.measures, record.scenery, widths)
