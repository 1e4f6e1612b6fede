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

from environment.driver import finish, serve
from environment.grid import GridWorld
from runtime import watchdog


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

    ``observations``: s_0..s_T as the agent observes them, (T+1, obs); ``positions``: every agent's
    cell, (T+1, N); ``actions``: this agent's a_0..a_{T-1}; ``rewards``: every agent's r_1..r_T, (T, N)."""

    observations: np.ndarray
    positions: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminated: bool


@dataclass(frozen=True)
class Rollout:
    """What happened in an episode: every agent's arrays, as :meth:`environment.metrics.EpisodeRecord.arrays` gives them."""

    observations: np.ndarray  # (T+1, obs) float32: the observation every agent acted on (the grid's is global)
    positions: np.ndarray  # (T+1, N) int64
    actions: np.ndarray  # (T, N) int64
    rewards: np.ndarray  # (T, N) float64
    terminated: bool

    def trajectory(self, agent: int) -> Trajectory:
        return Trajectory(self.observations, self.positions, np.ascontiguousarray(self.actions[:, agent]), self.rewards,
                          self.terminated)


def rollout(world: GridWorld, actors: list[RolloutActor], episode: int) -> Rollout:
    """Play ``episode`` of ``world`` to its end, each agent acting with its :class:`RolloutActor`
    (whose generator it advances, as the agent's own acting would)."""
    steps = serve(world, episode)
    obs = next(steps)
    observations = [obs.observation]
    while not obs.last:
        watchdog.tick()
        o = obs.observation
        state = o.tobytes()
        obs = steps.send(np.array([a.policy.act(a.rng, a.epsilon, o, state) for a in actors], dtype=np.int64))
        observations.append(obs.observation)
    record = finish(steps)
    return Rollout(np.stack(observations), *record.arrays(), record.terminated)
