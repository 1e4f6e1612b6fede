"""What the environment process hosts: a world of N agents that act together, step by step.

A :class:`World` is the grid of the paper (:mod:`environment.grid`), an MPE scenario
(:mod:`environment.mpe`) or any PettingZoo ``ParallelEnv`` (:mod:`environment.parallel_world`). The rest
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
class AgentSpace:
    """One agent's own sizes: its name in the world, its observation and its action space."""

    name: str
    observation: int  # its own observation, flattened (the first ``observation`` values of its padded row)
    actions: int  # Discrete(actions), or with ``continuous`` the size of a Box action
    continuous: bool = False
    low: tuple[float, ...] = ()
    high: tuple[float, ...] = ()

    def describe_actions(self) -> str:
        return f"Box({self.actions})" if self.continuous else f"Discrete({self.actions})"


@dataclass(frozen=True)
class Spaces:
    """The sizes a world gives its agents' networks.

    A world of like agents (the grid, simple_spread) has one observation size and one action
    space, the fields below, and no ``unlike``. A world of unlike agents (simple_speaker_listener,
    a world of different robots) lists every agent's own :class:`AgentSpace` in ``unlike``, in
    agent order; then ``observation`` is the largest observation (the width of the padded
    observation rows that travel: each actor reads only its own first values), and the joint
    action array is Discrete indices (B, N) when every agent is Discrete (``actions``: the largest
    count) or, when any agent's actions are a Box, floats (B, N, ``actions``) with ``actions`` the
    widest action (a Discrete agent's index in column 0, padding 0). :meth:`of` gives agent i's
    own space either way. ``names``: the world's names of its agents (empty: it has none, the grid)."""

    agents: int
    actions: int  # Discrete(actions), or with ``continuous`` the size of a Box action
    observation: int  # an agent's own observation, flattened
    state: int  # the critics' and reward networks' input
    shared: bool = False  # every agent observes the state itself
    continuous: bool = False  # Box actions: a vector of ``actions`` values in [low, high]
    low: tuple[float, ...] = ()  # a Box action's bounds, per value (actions are clipped to them)
    high: tuple[float, ...] = ()
    names: tuple[str, ...] = ()  # the world's names of its agents, in agent order
    unlike: tuple[AgentSpace, ...] = ()  # every agent's own space, when they differ

    def describe_actions(self) -> str:
        if self.unlike:
            return ", ".join(a.describe_actions() for a in self.unlike)
        return f"Box({self.actions})" if self.continuous else f"Discrete({self.actions})"

    def of(self, agent: int) -> AgentSpace:
        """Agent ``agent``'s own observation size and action space."""
        if self.unlike:
            return self.unlike[agent]
        name = self.names[agent] if self.names else str(agent)
        return AgentSpace(name, self.observation, self.actions, self.continuous, self.low, self.high)

    @property
    def mixed(self) -> bool:
        """Discrete and Box agents in one world."""
        return bool(self.unlike) and len({a.continuous for a in self.unlike}) > 1

    def name(self, agent: int) -> str:
        return self.names[agent] if self.names else str(agent)

    def agent_of(self, text: str | int) -> int:
        """The id of the agent named ``text`` (or given by its 0-based id); ValueError naming the choices."""
        if isinstance(text, int) or str(text).lstrip("-").isdigit():
            return int(text)
        if text in self.names:
            return self.names.index(text)
        if not self.names:
            raise ValueError(f"{text!r}: this world's agents have no names; give a 0-based id (0..{self.agents - 1})")
        raise ValueError(f"{text!r} is not an agent of this world; its agents are {', '.join(self.names)} "
                         f"(or ids 0..{self.agents - 1})")


def joint_space(name: str, agents: list[AgentSpace], state: int) -> Spaces:
    """The :class:`Spaces` of a world whose agents have these spaces: the homogeneous fields
    where they are all alike (``unlike`` empty), else padded widths and ``unlike``."""
    first = agents[0]
    names = tuple(a.name for a in agents)
    alike = all((a.observation, a.actions, a.continuous, a.low, a.high) ==
                (first.observation, first.actions, first.continuous, first.low, first.high) for a in agents)
    if alike:
        return Spaces(agents=len(agents), actions=first.actions, observation=first.observation, state=state,
                      continuous=first.continuous, low=first.low, high=first.high, names=names)
    continuous = any(a.continuous for a in agents)
    width = max((a.actions if a.continuous else 1) for a in agents) if continuous else max(a.actions for a in agents)
    return Spaces(agents=len(agents), actions=width, observation=max(a.observation for a in agents), state=state,
                  continuous=continuous, names=names, unlike=tuple(agents))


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
