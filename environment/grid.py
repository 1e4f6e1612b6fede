"""The grid world of the paper (docs/algorithm.md, "Environment").

``GridWorld`` is the simulation itself: pure numpy, owned by whichever process serves the
environment. ``GridWorldParallelEnv`` wraps it as a PettingZoo ``ParallelEnv`` so that any other
algorithm can be plugged into the same world.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from consensus_swarm.environment.rewards import RewardFn, make_reward
from consensus_swarm.environment.world import Measure, Spaces

LEFT, DOWN, RIGHT, UP, STAY = 0, 1, 2, 3, 4
ACTION_NAMES = ("LEFT", "DOWN", "RIGHT", "UP", "STAY")
N_ACTIONS = 5
# (row, col) offset of each action, in the reference code's order.
MOVES = np.array([[0, -1], [1, 0], [0, 1], [-1, 0], [0, 0]], dtype=np.int64)


def observation_scale(grid_size: int) -> tuple[float, float]:
    """Centre and scale of the observation: mean and *variance* of the cell indices 0..G^2-1.

    For the 6x6 grid this is ``(17.5, 107.92)``, as the reference code divides by the variance.
    """
    cells = grid_size * grid_size
    return (cells - 1) / 2.0, (cells * cells - 1) / 12.0


def observe(positions: np.ndarray, grid_size: int) -> np.ndarray:
    """The global observation every agent sees: all cell indices, ``(s - mean) / variance``."""
    centre, scale = observation_scale(grid_size)
    return ((positions.astype(np.float64) - centre) / scale).astype(np.float32)


def offsets(positions: np.ndarray, target: int, grid_size: int) -> tuple[np.ndarray, np.ndarray]:
    """``|dx|`` (row offset) and ``|dy|`` (column offset) of every agent to the target cell."""
    rows, cols = np.divmod(positions, grid_size)
    trow, tcol = divmod(target, grid_size)
    return np.abs(rows - trow).astype(np.float64), np.abs(cols - tcol).astype(np.float64)


def manhattan_distance(positions: np.ndarray, target: int, grid_size: int) -> np.ndarray:
    """Reward-independent measure: Manhattan distance of every agent to the target, in cells."""
    dx, dy = offsets(positions, target, grid_size)
    return (dx + dy).astype(np.int64)


def move(positions: np.ndarray, actions: np.ndarray, grid_size: int) -> np.ndarray:
    """Apply one action per agent, clipped at the borders; agents may share a cell."""
    rows, cols = np.divmod(positions, grid_size)
    delta = MOVES[actions]
    last = grid_size - 1  # (np.minimum/np.maximum: np.clip costs 7 us a call on arrays this small)
    rows = np.minimum(np.maximum(rows + delta[:, 0], 0), last)
    cols = np.minimum(np.maximum(cols + delta[:, 1], 0), last)
    return rows * grid_size + cols


@functools.lru_cache(maxsize=64)
def transitions(grid_size: int) -> np.ndarray:
    """``T[s, a]``: the cell that action ``a`` leads to from cell ``s`` (:func:`move` of every pair,
    computed once per grid: a step is then one lookup)."""
    cells = np.arange(grid_size * grid_size, dtype=np.int64)
    table = np.stack([move(cells, np.full(len(cells), a), grid_size) for a in range(N_ACTIONS)], axis=1)
    table.flags.writeable = False
    return table


@functools.lru_cache(maxsize=64)
def observation_table(grid_size: int) -> np.ndarray:
    """:func:`observe` of every cell (float32): an observation is then one lookup, element for
    element what the formula gives."""
    table = observe(np.arange(grid_size * grid_size, dtype=np.int64), grid_size)
    table.flags.writeable = False
    return table


@functools.lru_cache(maxsize=256)
def offset_table(target: int, grid_size: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`offsets` of every cell to ``target`` (float64, exact: they are small integers)."""
    dx, dy = offsets(np.arange(grid_size * grid_size, dtype=np.int64), target, grid_size)
    dx.flags.writeable = dy.flags.writeable = False
    return dx, dy


@dataclass(frozen=True)
class StepResult:
    positions: np.ndarray  # (N,) cell indices after the move
    rewards: np.ndarray  # (N,) immediate rewards r_{t+1} on the post-move positions
    terminated: bool  # the episode ends early: every agent stands on the consensus cell (episode_end consensus)
    truncated: bool  # the step budget is spent
    all_on_target: bool  # every agent stands on the consensus cell (whether or not that ends the episode)


GRID_MEASURES = (
    Measure("final_distance", int, description="Manhattan distance to the consensus cell at the episode's end"),
    Measure("time_on_target", float, description="fraction of the steps s_1..s_T on the consensus cell"),
    Measure("all_on_target_step", int, per_agent=False, description="first step with every agent on the cell (empty: never)"),
)


class GridWorld:
    """N agents on a ``grid_size`` x ``grid_size`` grid, all heading for one consensus cell.

    ``episode_end``: ``fixed`` runs every episode for ``max_steps`` steps, as the paper does (its
    episodes hold 1000 time steps); ``consensus`` ends an episode as soon as every agent stands on
    the consensus cell (a variant: the agents then never practise staying there).

    The random state (distinct start cells, redrawn every episode) lives here and nowhere else,
    so whichever process owns the world owns its randomness.
    """

    def __init__(
        self,
        *,
        n_agents: int = 5,
        grid_size: int = 6,
        max_steps: int = 1000,
        reward: str | RewardFn = "manhattan",
        n_norm: float = 5.0,
        target: int | None = None,
        seed: int | np.random.SeedSequence | None = None,
        episode_end: str = "fixed",
    ) -> None:
        cells = grid_size * grid_size
        if not 1 <= n_agents <= cells:
            raise ValueError(f"n_agents must be in 1..{cells} for a {grid_size}x{grid_size} grid, got {n_agents}")
        self.n_agents = n_agents
        self.grid_size = grid_size
        self.max_steps = max_steps
        if episode_end not in ("fixed", "consensus"):
            raise ValueError(f"episode_end must be fixed or consensus, got {episode_end!r}")
        self.episode_end = episode_end
        self.target = cells - 1 if target is None else target
        if not 0 <= self.target < cells:
            raise ValueError(f"target must be a cell in 0..{cells - 1}, got {self.target}")
        self.reward_fn = make_reward(reward, n_norm) if isinstance(reward, str) else reward
        self.rng = np.random.default_rng(seed)
        self._transitions = transitions(grid_size)
        self._observations = observation_table(grid_size)
        self._offsets = offset_table(self.target, grid_size)
        self.positions = np.zeros(n_agents, dtype=np.int64)
        self.t = 0

    # ----------------------------------------------------- the World interface (environment/world.py)
    name = "grid"
    measures = GRID_MEASURES

    @property
    def spaces(self) -> Spaces:
        """Every agent observes the global vector of all cells (the state itself)."""
        return Spaces(agents=self.n_agents, actions=N_ACTIONS, observation=self.n_agents, state=self.n_agents, shared=True)

    def state(self) -> np.ndarray:
        return self.observe()

    def observations(self) -> None:
        return None

    def scenery(self) -> None:
        return None

    def episode_measures(self, positions: np.ndarray, rewards: np.ndarray) -> dict[str, list]:
        """The reward-independent measures of an episode: each agent's Manhattan distance to the
        consensus cell at its end and fraction of the steps s_1..s_T on it, and the first step t
        in 1..T with every agent on it (None if none: the start cells are distinct)."""
        length = len(rewards)
        final = manhattan_distance(positions[-1], self.target, self.grid_size)
        on = positions[1:] == self.target
        on_target = on.mean(axis=0) if length else np.zeros(positions.shape[1])
        together = np.flatnonzero(on.all(axis=1))
        first = int(together[0]) + 1 if len(together) else None
        return {"final_distance": [int(d) for d in final], "time_on_target": [float(x) for x in on_target],
                "all_on_target_step": [first] * positions.shape[1]}

    def reset(self, episode: int | None = None) -> np.ndarray:
        """Start an episode: N distinct cells drawn uniformly at random (from the world's own
        random state: the episode's number does not enter)."""
        cells = self.grid_size * self.grid_size
        self.positions = self.rng.choice(cells, size=self.n_agents, replace=False).astype(np.int64)
        self.t = 0
        return self.positions.copy()

    def reset_seeded(self, seed: int) -> np.ndarray:
        """Start an episode from a random state seeded with ``seed`` (a copy of a batched world,
        :mod:`environment.batch`)."""
        self.rng = np.random.default_rng(seed)
        return self.reset()

    def rewards_at(self, positions: np.ndarray) -> np.ndarray:
        dx, dy = self._offsets
        return np.asarray(self.reward_fn(dx[positions], dy[positions]), dtype=np.float64)

    def step(self, actions: np.ndarray) -> StepResult:
        actions = np.asarray(actions, dtype=np.int64)
        if actions.shape != (self.n_agents,) or actions.min() < 0 or actions.max() >= N_ACTIONS:
            raise ValueError(f"need one action in 0..{N_ACTIONS - 1} per agent, got {actions.tolist()}")
        self.positions = self._transitions[self.positions, actions]
        self.t += 1
        all_on_target = bool((self.positions == self.target).all())
        terminated = all_on_target and self.episode_end == "consensus"
        return StepResult(
            positions=self.positions.copy(),
            rewards=self.rewards_at(self.positions),
            terminated=terminated,
            truncated=not terminated and self.t >= self.max_steps,
            all_on_target=all_on_target,
        )

    def observe(self) -> np.ndarray:
        return self._observations[self.positions]

    def agent_positions(self) -> np.ndarray:
        return self.positions.copy()

    # Random state as plain data, for checkpoints.
    def get_rng_state(self) -> dict:
        return self.rng.bit_generator.state

    def set_rng_state(self, state: dict) -> None:
        self.rng.bit_generator.state = state


ENV_STREAM = 0  # SeedSequence stream of the environment; agents use 1


def make_world(cfg) -> GridWorld:
    """The world of a run (``cfg`` a ``protocol.config.RunConfig``), seeded from the run's seed."""
    return GridWorld(
        n_agents=cfg.agents,
        grid_size=cfg.grid_size,
        max_steps=cfg.steps,
        reward=cfg.reward,
        n_norm=cfg.n_norm,
        seed=np.random.SeedSequence([cfg.seed, ENV_STREAM]),
        episode_end=cfg.episode_end,
    )
