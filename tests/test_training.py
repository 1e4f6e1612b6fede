"""A short in-process training run learns: the team ends up on the consensus cell more often.

Setup: 3 agents on a 4x4 grid (consensus cell 15), complete graph, Manhattan reward, the paper's
learner and "episode" schedule with its default hyper-parameters, 30 episodes of at most 100 steps.

The measure is reward-independent: the fraction of steps the agents stand on the consensus cell
(``time_on_target``), averaged over the team and over the last 10 episodes, compared with the
first 10 episodes and with the same agents left untrained.

Why the thresholds are honest: a uniformly random walk on the clipped 4x4 grid has the uniform
stationary distribution (its transition matrix is symmetric), so it spends about 1/16 = 0.0625 of
its steps on the target; the untrained actors of these seeds measure 0.03-0.08 (checked below, live,
for the very seeds of the test). Trained, over seeds 0-19 the last-10-episode value ranged from
0.13 to 0.53 (mean about 0.3), and it beat the first 10 episodes for every one of those seeds.
"""

from __future__ import annotations

import numpy as np
import pytest

from coordinator.inproc import InProcessRunner
from environment.grid import observe

try:
    from protocol.config import LearningConfig, RunConfig
except ImportError:  # the configs' older homes
    from agent.config import LearningConfig
    from coordinator.config import RunConfig

SEEDS = (0, 1)
EPISODES = 30
WINDOW = 10
THRESHOLD = 0.12  # about 2x a random walk, 1.5x the best untrained control we measured


def config(seed: int) -> RunConfig:
    return RunConfig(
        agents=3, grid_size=4, episodes=EPISODES, steps=100, reward="manhattan", seed=seed,
        transport="inproc", learning=LearningConfig(schedule="episode"),
    )


def trained(seed: int) -> dict[str, np.ndarray]:
    """Per-episode team means of time_on_target and final_distance of a training run."""
    runner = InProcessRunner(config(seed))
    on, dist = [], []
    for e in range(EPISODES):
        rows, _ = runner.run_episode(e)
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
        dist.append(np.mean(np.abs(rows - 3) + np.abs(cols - 3)))
    return {"time_on_target": np.array(on), "final_distance": np.array(dist)}


@pytest.fixture(scope="module")
def runs():
    return {seed: (trained(seed), untrained(seed)) for seed in SEEDS}


def first(x):
    return float(x[:WINDOW].mean())


def last(x):
    return float(x[-WINDOW:].mean())


def test_untrained_agents_fail_the_threshold(runs):
    """The control: the criterion below cannot be met without learning."""
    for seed, (_, control) in runs.items():
        assert last(control["time_on_target"]) < THRESHOLD, seed


def test_training_puts_the_team_on_the_consensus_cell(runs):
    trained_last = [last(t["time_on_target"]) for t, _ in runs.values()]
    trained_first = [first(t["time_on_target"]) for t, _ in runs.values()]
    control_last = [last(c["time_on_target"]) for _, c in runs.values()]
    report = f"trained first {trained_first} last {trained_last}; untrained last {control_last}"
    assert np.mean(trained_last) >= THRESHOLD, report
    for seed_first, seed_last in zip(trained_first, trained_last):
        assert seed_last > seed_first, report  # improvement within each run
    assert np.mean(trained_last) >= 2 * np.mean(control_last), report  # and against no learning


def test_training_brings_the_team_closer(runs):
    trained_last = np.mean([last(t["final_distance"]) for t, _ in runs.values()])
    trained_first = np.mean([first(t["final_distance"]) for t, _ in runs.values()])
    control_last = np.mean([last(c["final_distance"]) for _, c in runs.values()])
    assert trained_last < trained_first
    assert trained_last < 0.75 * control_last, (trained_first, trained_last, control_last)
