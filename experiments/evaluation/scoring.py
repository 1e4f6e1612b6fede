"""Yardsticks of a world's team return: what a uniform-random team and the best team score, so a
return can be read as a normalised score, (R - R_random) / (R_best - R_random): random 0, best 1.

* The grid: both are exact and per episode, from its start cells. An agent's reward depends on its
  own cell only, so each agent's best return over T steps is a dynamic programme over the cells
  (``V_t(s) = max_a r(T(s, a)) + V_{t+1}(T(s, a))``), and a uniform-random agent's expected return
  the same with the mean over the actions; the team's is the mean over its agents. With
  ``episode_end consensus`` the best return is the same (rewards are never positive, and 0 on the
  consensus cell), but a random team's is not: there the score is not given.
* Other worlds: the team return per episode of a uniform-random team and of a scripted oracle,
  recorded over 1000 episodes (``experiments/store/yardsticks.csv``, measured by
  :mod:`experiments.evaluation.spread` and :mod:`experiments.evaluation.speaker_listener`), for the
  settings they were measured in; in these worlds every agent gets the same reward each step, so
  they stand for any set of its agents.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from functools import cache
from importlib.resources import files

import numpy as np


@dataclass(frozen=True)
class Yardstick:
    """R_random and R_best of the team return per episode (arrays: one per episode; floats: recorded)."""

    random: np.ndarray | float
    best: np.ndarray | float
    best_name: str  # "optimum" (exact) or "oracle" (a scripted team)
    source: str

    def score(self, returns: np.ndarray) -> np.ndarray:
        return (np.asarray(returns, dtype=np.float64) - self.random) / (np.asarray(self.best) - self.random)


@cache
def recorded() -> dict[tuple, tuple[float, float, str]]:
    """(env, agents, steps, continuous_actions) -> (R_random, R_oracle, how it was measured), from
    ``yardsticks.csv`` (each row names the script that measured it and the record it is copied from)."""
    text = files("consensus_swarm.experiments.store").joinpath("yardsticks.csv").read_text()
    return {(r["env"], int(r["agents"]), int(r["steps"]), r["continuous_actions"] == "true"):
            (float(r["random"]), float(r["oracle"]), f"{r['made_by']}, {r['episodes']} episodes")
            for r in csv.DictReader(text.splitlines())}


def grid_values(cfg, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Per start cell, a grid agent's expected return acting uniformly at random and its best
    return, over ``steps`` steps of the run's grid (``cfg`` a RunConfig)."""
    from consensus_swarm.environment.grid import N_ACTIONS, offset_table, transitions
    from consensus_swarm.environment.rewards import make_reward

    cells = cfg.grid_size**2
    nxt = transitions(cfg.grid_size)  # (cells, actions)
    dx, dy = offset_table(cells - 1, cfg.grid_size)
    reward = np.asarray(make_reward(cfg.reward, cfg.n_norm)(dx, dy), dtype=np.float64)[nxt]  # r(T(s, a))
    best, mean = np.zeros(cells), np.zeros(cells)
    for _ in range(steps):
        best = (reward + best[nxt]).max(axis=1)
        mean = (reward + mean[nxt]).sum(axis=1) / N_ACTIONS
    return mean, best


def yardstick(cfg, starts: np.ndarray | None, agents: list[int] | None = None) -> Yardstick | None:
    """The yardsticks of episodes of the run's world (``cfg``) for the team of ``agents`` (all:
    None); ``starts``: the grid's start cells of each episode (E, N). None where none is known."""
    if cfg.env == "grid":
        if cfg.episode_end != "fixed" or starts is None:
            return None
        mean, best = grid_values(cfg, cfg.steps)
        team = slice(None) if agents is None else agents
        return Yardstick(mean[starts][:, team].mean(axis=1), best[starts][:, team].mean(axis=1), "optimum",
                         "exact, from each episode's start cells")
    if cfg.env_options:
        return None
    found = recorded().get((cfg.env, cfg.agents, cfg.steps, cfg.continuous_actions))
    if found is None:
        return None
    random, oracle, source = found
    return Yardstick(random, oracle, "oracle", source)
