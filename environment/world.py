"""What the environment process hosts: a world of N agents that act together, step by step.

A :class:`World` is the grid of the paper (:mod:`environment.grid`), an MPE scenario
(:mod:`environment.mpe`) or any PettingZoo ``ParallelEnv`` (:mod:`environment.parallel`). The rest
of the tool sees only this interface: the episode drivers (:mod:`environment.driver`,
:mod:`environment.rollout`), the learner's network sizes (:class:`Spaces`), the measures of an
episode and the pictures of it.

What an agent is given: its own observation (its actor's input) and the world's *state* (the
input of its critic and reward network, which consensus averages and so must be the same for
every agent: ``env.state()`` where the env has one, else every agent's observation concatenated
in agent order). On the grid every agent observes the state itself (``Spaces.shared``), so an
observation travels once.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class Spaces:
    """The sizes a world gives its agents' networks."""

    agents: int
    actions: int  # Discrete(actions), or with ``continuous`` the size of a Box action
    observation: int  # an agent's own observation, flattened
    state: int  # the critics' and reward networks' input
    shared: bool = False  # every agent observes the state itself
    continuous: bool = False  # Box actions: a vector of ``actions`` values in [low, high]
    low: tuple[float, ...] = ()  # a Box action's bounds, per value (actions are clipped to them)
    high: tuple[float, ...] = ()

    def describe_actions(self) -> str:
        return f"Box({self.actions})" if self.continuous else f"Discrete({self.actions})"


@dataclass(frozen=True)
class Measure:
    """One of a world's own per-episode measures: a column of ``episodes.csv``."""

    name: str
    kind: type  # int or float
    per_agent: bool = True  # False: one value for the episode, on every agent's row (may be None)
    description: str = ""


class World(Protocol):
    """One world: reset it, read what the agents see, step it with every agent's action."""

    name: str
    spaces: Spaces
    max_steps: int
    measures: tuple[Measure, ...]

    def reset(self, episode: int) -> None:
        """Start episode ``episode`` (the world's randomness is its own, or seeded from the episode)."""

    def state(self) -> np.ndarray:
        """(state,) float32: what every agent's critic and reward network see."""

    def observations(self) -> np.ndarray | None:
        """(N, observation) float32: what each agent's actor sees; None when it is the state."""

    def agent_positions(self) -> np.ndarray:
        """Where the agents are: (N,) or (N, d), the world's own dtype (the figures, the grid's objectives)."""

    def scenery(self) -> np.ndarray | None:
        """What else the pictures of an episode show (MPE's landmarks, (L, 2)), or None."""

    def step(self, actions: np.ndarray):
        """Apply one action per agent; the result has ``rewards`` (N,) float64, ``terminated``, ``truncated``."""

    def episode_measures(self, positions: np.ndarray, rewards: np.ndarray) -> dict[str, list]:
        """The values of :attr:`measures` for the episode just played (per agent, or one for all)."""

    def get_rng_state(self) -> dict:
        """The world's random state, for checkpoints (empty for a world seeded per episode)."""

    def set_rng_state(self, state: dict) -> None: ...


def episode_seed(seed: int, stream: int, episode: int) -> int:
    """The seed of episode ``episode`` of a world seeded per episode (a 31-bit integer)."""
    return int(np.random.SeedSequence([seed, stream, episode]).generate_state(1)[0] >> 1)
