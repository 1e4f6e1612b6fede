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

from environment.grid import GridWorld
from environment.metrics import EpisodeRecord


@dataclass(frozen=True)
class Observation:
    """The state after step ``t`` of an episode (t = 0: the start), as every agent receives it."""

    t: int
    observation: np.ndarray  # (N,) float32: every agent's cell, scaled as the reference code does
    positions: np.ndarray  # (N,) int64 cell indices
    rewards: np.ndarray | None  # (N,) float64 r_t of every agent; None at t = 0
    terminated: bool = False  # the episode ended early (episode_end consensus)
    truncated: bool = False  # the step budget is spent

    @property
    def last(self) -> bool:
        return self.terminated or self.truncated


EnvironmentEpisode = Generator[Observation, np.ndarray, EpisodeRecord]


def serve(world: GridWorld, episode: int) -> EnvironmentEpisode:
    """Play one episode of ``world``: yield each step's :class:`Observation`, be sent the joint
    action (one per agent), return what happened."""
    record = EpisodeRecord(episode)
    record.positions.append(world.reset())
    actions = yield Observation(0, world.observe(), record.positions[-1].copy(), None)
    while True:
        res = world.step(actions)
        record.actions.append(np.asarray(actions, dtype=np.int64))
        record.rewards.append(res.rewards)
        record.positions.append(res.positions)
        state = Observation(world.t, world.observe(), res.positions, res.rewards, res.terminated, res.truncated)
        if state.last:
            record.terminated = res.terminated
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
