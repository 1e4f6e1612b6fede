"""The environment's side of an episode, as one generator that every transport drives.

:func:`serve` yields an :class:`Observation` (what every agent is told) and is sent the joint
action of that step, until the episode ends; it then returns the :class:`EpisodeRecord`. The
in-process runner sends it the actions directly; the environment process sends it the actions it
gathered from the bus and publishes what it yields. Both run exactly this code.
"""

from __future__ import annotations

from collections.abc import Generator
from dataclasses import dataclass

import numpy as np

from consensus_swarm.environment.metrics import EpisodeRecord
from consensus_swarm.environment.world import World


@dataclass(frozen=True)
class Observation:
    """The world after step ``t`` of an episode (t = 0: the start), as every agent receives it."""

    t: int
    observation: np.ndarray  # (state,) float32: the world's state, what every critic sees (the grid: every agent's cell, scaled)
    positions: np.ndarray  # where the agents are: (N,) cells on the grid, (N, 2) coordinates in MPE
    rewards: np.ndarray | None  # (N,) float64 r_t of every agent; None at t = 0
    terminated: bool = False  # the episode ended early (the grid's episode_end consensus, an env's own end)
    truncated: bool = False  # the step budget is spent
    observations: np.ndarray | None = None  # (N, obs) float32: each agent's own observation; None: the state (the grid)

    @property
    def last(self) -> bool:
        return self.terminated or self.truncated

    def of(self, agent: int) -> np.ndarray:
        """What agent ``agent``'s actor acts on."""
        return self.observation if self.observations is None else self.observations[agent]


EnvironmentEpisode = Generator[Observation, np.ndarray, EpisodeRecord]


def serve(world: World, episode: int) -> EnvironmentEpisode:
    """Play one episode of ``world``: yield each step's :class:`Observation`, be sent the joint
    action (one per agent), return what happened."""
    record = EpisodeRecord(episode)
    world.reset(episode)
    record.positions.append(world.agent_positions())
    record.scenery = world.scenery()
    actions = yield Observation(0, world.state(), record.positions[-1].copy(), None, observations=world.observations())
    t = 0
    while True:
        res = world.step(actions)
        t += 1
        positions = world.agent_positions()
        record.actions.append(np.asarray(actions, dtype=np.int64))
        record.rewards.append(res.rewards)
        record.positions.append(positions)
        state = Observation(t, world.state(), positions, res.rewards, res.terminated, res.truncated, world.observations())
        if state.last:
            record.terminated = res.terminated
            positions, _, rewards = record.arrays()
            record.measures = world.episode_measures(positions, rewards)
            yield state
            return record
        actions = yield state


def finish(episode: EnvironmentEpisode) -> EpisodeRecord:
    """The record of an episode whose last observation has been taken."""
    try:
        next(episode)
    except StopIteration as done:
        return done.value
    raise RuntimeError("the environment's episode has not ended")
