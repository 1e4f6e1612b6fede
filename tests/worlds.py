"""Tiny PettingZoo worlds defined only here, for ``--env worlds:FACTORY`` (tests put this folder on
the path): one the tool runs, and one of each kind it must refuse."""

from __future__ import annotations

import functools

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv


class Corridor(ParallelEnv):
    """N agents on a corridor of ``length`` cells, each rewarded by minus its distance to the far
    end; an agent observes its own cell and the mean cell of all (2 values), moves -1, 0 or +1."""

    metadata = {"name": "corridor_v0"}

    def __init__(self, agents: int = 3, length: int = 7, max_steps: int = 40, leaver: bool = False,
                 continuous: bool = False, dict_obs: bool = False) -> None:
        self.possible_agents = [f"walker_{i}" for i in range(agents)]
        self.length, self.max_steps, self.leaver, self.continuous = length, max_steps, leaver, continuous
        self._action = spaces.Box(-1, 1, (1,)) if continuous else spaces.Discrete(3)
        box = spaces.Box(0.0, float(length), (2,), dtype=np.float32)
        self._obs = spaces.Dict({"x": box}) if dict_obs else box
        self.cells = np.zeros(agents, dtype=np.int64)
        self.t = 0
        self.agents: list[str] = []

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent):
        return self._obs

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent):
        return self._action

    def _observe(self):
        mean = float(self.cells.mean())
        return {a: np.array([self.cells[i], mean], dtype=np.float32) for i, a in enumerate(self.possible_agents)
                if a in self.agents}

    def reset(self, seed=None, options=None):
        rng = np.random.default_rng(seed)
        self.cells = rng.integers(0, self.length // 2, size=len(self.possible_agents))
        self.t = 0
        self.agents = list(self.possible_agents)
        return self._observe(), {a: {} for a in self.agents}

    def step(self, actions):
        for i, a in enumerate(self.possible_agents):
            if a in actions:
                move = (
                    int(np.clip(np.rint(float(np.asarray(actions[a]).reshape(-1)[0])), -1, 1))
                    if self.continuous
                    else int(actions[a]) - 1
                )
                self.cells[i] = min(max(self.cells[i] + move, 0), self.length - 1)
        self.t += 1
        rewards = {a: -float(self.length - 1 - self.cells[i]) for i, a in enumerate(self.possible_agents) if a in self.agents}
        done = self.t >= self.max_steps
        terminations = {a: False for a in self.agents}
        truncations = {a: done for a in self.agents}
        if self.leaver and self.t == 3:  # the first agent leaves early
            terminations[self.possible_agents[0]] = True
        observations = self._observe()
        self.agents = [] if done else [a for a in self.agents if not terminations[a]]
        return observations, rewards, terminations, truncations, {a: {} for a in rewards}


def corridor(agents: int = 3, length: int = 7, max_steps: int = 40) -> Corridor:
    return Corridor(agents, length, max_steps)


def leaving(agents: int = 3) -> Corridor:
    return Corridor(agents, leaver=True)


def continuous(agents: int = 3) -> Corridor:
    return Corridor(agents, continuous=True)


def dictionary(agents: int = 3) -> Corridor:
    return Corridor(agents, dict_obs=True)


def not_an_env(agents: int = 3) -> object:
    return object()


def broken(agents: int = 3) -> Corridor:
    raise RuntimeError("the corridor is closed")


class Unlike(ParallelEnv):
    """Three unlike agents on a corridor of ``length`` cells with a goal cell drawn at reset: a
    ``scout`` that sees its cell, the goal and the mean cell (3 values) and moves -1, 0 or +1; a
    ``walker`` that sees only its own cell (1 value) and moves -2..+2 (Discrete(5)); a ``pusher``
    that sees its cell and the mean cell (2 values) and moves by a force in Box(-1, 1, (1,))
    (rounded). Every agent is rewarded by minus the mean distance of the three to the goal.
    ``state()``: the three cells and the goal (4 values); ``stateless``: none (the critics then see
    the observations concatenated, 3 + 1 + 2 values). ``state_change``: ``state()`` grows by a value
    after the first step (refused); ``leaver``: the walker leaves at step 3 (refused)."""

    metadata = {"name": "unlike_v0"}

    def __init__(self, length: int = 7, max_steps: int = 40, state_change: bool = False, leaver: bool = False,
                 stateless: bool = False) -> None:
        self.possible_agents = ["scout", "walker", "pusher"]
        self.length, self.max_steps, self.state_change, self.leaver = length, max_steps, state_change, leaver
        self.stateless = stateless
        self._obs = {"scout": spaces.Box(0.0, float(length), (3,), dtype=np.float32),
                     "walker": spaces.Box(0.0, float(length), (1,), dtype=np.float32),
                     "pusher": spaces.Box(0.0, float(length), (2,), dtype=np.float32)}
        self._act = {"scout": spaces.Discrete(3), "walker": spaces.Discrete(5), "pusher": spaces.Box(-1.0, 1.0, (1,))}
        self.cells = np.zeros(3, dtype=np.int64)
        self.goal = 0
        self.t = 0
        self.agents: list[str] = []

    def observation_space(self, agent):
        return self._obs[agent]

    def action_space(self, agent):
        return self._act[agent]

    def _observe(self):
        c, mean = self.cells.astype(np.float32), np.float32(self.cells.mean())
        every = {"scout": np.array([c[0], self.goal, mean], dtype=np.float32), "walker": np.array([c[1]], dtype=np.float32),
                 "pusher": np.array([c[2], mean], dtype=np.float32)}
        return {a: every[a] for a in self.agents}

    def state(self):
        if self.stateless:
            raise NotImplementedError  # (PettingZoo's way of saying it has none)
        base = np.concatenate([self.cells.astype(np.float32), [np.float32(self.goal)]])
        return np.concatenate([base, [np.float32(0.0)]]) if self.state_change and self.t > 0 else base

    def reset(self, seed=None, options=None):
        rng = np.random.default_rng(seed)
        self.cells = rng.integers(0, self.length, size=3)
        self.goal = int(rng.integers(0, self.length))
        self.t = 0
        self.agents = list(self.possible_agents)
        return self._observe(), {a: {} for a in self.agents}

    def step(self, actions):
        moves = [int(actions["scout"]) - 1, int(actions["walker"]) - 2,
                 int(np.clip(np.rint(float(np.asarray(actions["pusher"]).reshape(-1)[0])), -1, 1))]
        self.cells = np.clip(self.cells + np.array(moves), 0, self.length - 1)
        self.t += 1
        reward = -float(np.abs(self.cells - self.goal).mean())
        rewards = {a: reward for a in self.agents}
        done = self.t >= self.max_steps
        terminations = {a: False for a in self.agents}
        truncations = {a: done for a in self.agents}
        if self.leaver and self.t == 3:
            terminations["walker"] = True
        observations = self._observe()
        self.agents = [] if done else [a for a in self.agents if not terminations[a]]
        return observations, rewards, terminations, truncations, {a: {} for a in rewards}


def unlike(length: int = 7, max_steps: int = 40) -> Unlike:
    return Unlike(length, max_steps)


def unlike_state_change() -> Unlike:
    return Unlike(state_change=True)


def unlike_leaving() -> Unlike:
    return Unlike(leaver=True)


def unlike_stateless(length: int = 7, max_steps: int = 40) -> Unlike:
    return Unlike(length, max_steps, stateless=True)
