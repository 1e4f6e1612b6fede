"""A short in-process training run learns: the team ends up on the consensus cell.

Setup: 2 agents on a 4x4 grid (consensus cell 15), complete graph, Manhattan reward, the paper's
learner and "episode" schedule with its default hyper-parameters, 30 episodes of at most 100
steps that end once both agents are on the cell (``episode_end: consensus``, the rule the
thresholds below were measured under), seeds 0, 1 and 2 (about 5 s each).

The measures are reward-independent: the fraction of steps the agents stand on the consensus
cell (``time_on_target``) and their Manhattan distance to it when the episode ends
(``final_distance``), team means over the first and the last 10 episodes. The same agents left
untrained (same world, same exploration schedule, no learning update) are the control, measured
live for the very seeds of the test.

How the thresholds were chosen (seeds 0-11 of this setup, measured before fixing them):

* trained, last 10 episodes: time_on_target 0.30-0.44 for 11 seeds, 0.095 for one (seed 10),
  and higher than over the first 10 episodes for all 12; final_distance 0 for 9 seeds, 1.05 and
  3.05 for the others;
* untrained: time_on_target 0.03-0.18, final_distance 0.75-3.1 (median 2.1). A uniformly random
  walk on the clipped grid spends 1/16 of its steps on the cell (its stationary law is uniform);
  the untrained values are higher than that only because an episode stops when both agents are
  on the cell, which random pairs manage fairly often on a 4x4 grid.

The criteria use the median over the three seeds, so one failed seed (1 in 12 above) does not fail
the test, two do. With 3 agents the improvement is as large on average but a quarter of the seeds
do not learn within 30 episodes; more episodes would not fit the time budget.
"""

from __future__ import annotations

import numpy as np
import pytest

from consensus_swarm.agent.settings import LearningConfig
from consensus_swarm.config import RunConfig
from consensus_swarm.coordinator.inproc import InProcessRunner
from consensus_swarm.environment.grid import observe

SEEDS = (0, 1, 2)
AGENTS = 2
GRID = 4
STEPS = 100
EPISODES = 30
WINDOW = 10
ON_TARGET = 0.25  # trained median must reach it; no untrained seed may
NEAR = 0.5  # trained median final distance must be at most this


def config(seed: int) -> RunConfig:
    return RunConfig(
        agents=AGENTS, grid_size=GRID, episodes=EPISODES, steps=STEPS, reward="manhattan", seed=seed,
        transport="inproc", learning=LearningConfig(schedule="episode"), episode_end="consensus",
    )


def trained(seed: int) -> dict[str, np.ndarray]:
    """Per-episode team means of time_on_target and final_distance of a training run."""
    runner = InProcessRunner(config(seed))
    on, dist = [], []
    for e in range(EPISODES):
        rows = runner.run_episode(e).rows
        on.append(np.mean([r["time_on_target"] for r in rows]))
        dist.append(np.mean([r["final_distance"] for r in rows]))
    return {"time_on_target": np.array(on), "final_distance": np.array(dist)}


def untrained(seed: int) -> dict[str, np.ndarray]:
    """The same agents and world, the same exploration schedule, but no learning updates."""
    cfg = config(seed)
    runner = InProcessRunner(cfg)
    world, learners = runner.world, runner.learners
    target = cfg.grid_size**2 - 1
    on, dist = [], []
    for e in range(EPISODES):
        positions = [world.reset()]
        while True:
            obs = observe(positions[-1], cfg.grid_size)
            res = world.step(np.array([l.act(obs, e) for l in learners]))
            positions.append(res.positions)
            if res.terminated or res.truncated:
                break
        p = np.stack(positions)
        on.append((p[1:] == target).mean())
        rows, cols = np.divmod(p[-1], cfg.grid_size)
        dist.append(np.mean(np.abs(rows - (GRID - 1)) + np.abs(cols - (GRID - 1))))
    return {"time_on_target": np.array(on), "final_distance": np.array(dist)}


def first(x) -> float:
    return float(x[:WINDOW].mean())


def last(x) -> float:
    return float(x[-WINDOW:].mean())


@pytest.fixture(scope="module")
def runs():
    out = {}
    for seed in SEEDS:
        t, c = trained(seed), untrained(seed)
        out[seed] = {
            key: {"first": first(t[key]), "last": last(t[key]), "control": last(c[key])}
            for key in ("time_on_target", "final_distance")
        }
    return out


def test_untrained_agents_fail_the_thresholds(runs):
    """The control: the criteria below cannot be met without learning."""
    assert all(r["time_on_target"]["control"] < ON_TARGET for r in runs.values()), runs
    assert np.median([r["final_distance"]["control"] for r in runs.values()]) > NEAR, runs


def test_training_puts_the_team_on_the_consensus_cell(runs):
    on = [r["time_on_target"] for r in runs.values()]
    assert np.median([r["last"] for r in on]) >= ON_TARGET, runs
    assert all(r["last"] > r["first"] for r in on), runs  # every run improves on its start
    assert np.median([r["last"] for r in on]) >= 2 * np.median([r["control"] for r in on]), runs


def test_training_brings_the_team_to_the_consensus_cell(runs):
    dist = [r["final_distance"] for r in runs.values()]
    assert np.median([r["last"] for r in dist]) <= NEAR, runs
    assert np.median([r["last"] for r in dist]) < np.median([r["first"] for r in dist]), runs
