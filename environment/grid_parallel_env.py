"""The grid world as a PettingZoo ``ParallelEnv`` (checked by ``pettingzoo.test.parallel_api_test``)."""

from __future__ import annotations

import functools

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from consensus_swarm.environment.grid import N_ACTIONS, GridWorld, observation_scale


class GridWorldParallelEnv(ParallelEnv):
    """Every agent observes the global scaled vector of all positions and receives its own reward.

    Agents are named ``agent_0`` .. ``agent_{N-1}`` (0-based, as everywhere in this project).
    """

    metadata = {"name": "consensus_grid_v0", "render_modes": ["ansi"], "is_parallelizable": True}

    def __init__(self, *, render_mode: str | None = None, **world_kwargs) -> None:
        self.world = GridWorld(**world_kwargs)
        self.render_mode = render_mode
        self.possible_agents = [f"agent_{i}" for i in range(self.world.n_agents)]
        self.agents: list[str] = []
        centre, scale = observation_scale(self.world.grid_size)
        cells = self.world.grid_size**2
        self._obs_space = spaces.Box(
            low=np.float32(-centre / scale),
            high=np.float32((cells - 1 - centre) / scale),
            shape=(self.world.n_agents,),
            dtype=np.float32,
        )

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent: str) -> spaces.Space:
        return self._obs_space

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent: str) -> spaces.Space:
        return spaces.Discrete(N_ACTIONS)

    def _observations(self) -> dict[str, np.ndarray]:
        obs = self.world.observe()
        return {a: obs.copy() for a in self.agents}

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.world.rng = np.random.default_rng(seed)
        self.agents = list(self.possible_agents)
        self.world.reset()
        return self._observations(), {a: {} for a in self.agents}

    def step(self, actions: dict[str, int]):
        joint = np.array([actions[a] for a in self.possible_agents], dtype=np.int64)
        result = self.world.step(joint)
        rewards = {a: float(result.rewards[i]) for i, a in enumerate(self.possible_agents)}
        terminations = {a: result.terminated for a in self.agents}
        truncations = {a: result.truncated for a in self.agents}
        observations = self._observations()
        infos = {a: {"position": int(result.positions[i])} for i, a in enumerate(self.possible_agents)}
        if result.terminated or result.truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def render(self) -> str:
        g = self.world.grid_size
        grid = [["." for _ in range(g)] for _ in range(g)]
        tr, tc = divmod(self.world.target, g)
        grid[tr][tc] = "X"
        for i, p in enumerate(self.world.positions):
            r, c = divmod(int(p), g)
            grid[r][c] = str(i) if grid[r][c] in ".X" else "*"
        return "\n".join(" ".join(row) for row in grid)

    def close(self) -> None:
        pass
