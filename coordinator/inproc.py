"""The in-process runner: the environment and every agent in one process.

It runs the very learner and consensus code of the swarm; only the message passing differs
(here a function call, there Zenoh), which is why both give identical numbers.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from agent.consensus import neighbours
from agent.learner import ConsensusRound, make_learner
from coordinator.results import EpisodeResult, episode_result
from environment.grid import make_world, observe
from environment.metrics import EpisodeRecord
from protocol.config import RunConfig
from protocol.messages import AgentReport
from protocol.plan import Plan

_DONE = object()


def _advance(update: ConsensusRound, message):
    try:
        return next(update) if message is None else update.send(message)
    except StopIteration:
        return _DONE


def drive_lockstep(updates: list[ConsensusRound], weights: np.ndarray) -> int:
    """Run every agent's update, handing each its neighbours' parameters at every consensus round."""
    published = [_advance(u, None) for u in updates]
    rounds = 0
    while not all(p is _DONE for p in published):
        if any(p is _DONE for p in published):
            raise RuntimeError("agents disagree on the number of consensus rounds")
        rounds += 1
        published = [
            _advance(u, {j: published[j] for j in neighbours(weights, i)}) for i, u in enumerate(updates)
        ]
    return rounds


class InProcessRunner:
    def __init__(self, cfg: RunConfig) -> None:
        self.cfg = cfg
        self.plan = Plan.from_config(cfg)
        self.weights = self.plan.topology.weights
        self.world = make_world(cfg)
        self.learners = [make_learner(cfg, self.weights, i) for i in range(cfg.agents)]
        self.first_episode = 0
        self.started = time.monotonic()
        # Seconds of the last episode spent acting and stepping the world vs. learning (benchmarks).
        self.last_timing = {"rollout": 0.0, "training": 0.0}

    def run_episode(self, e: int) -> EpisodeResult:
        """One episode and its learning updates."""
        cfg, world, learners = self.cfg, self.world, self.learners
        if self.plan.advance(e):  # changes take effect at the episode's first consensus round
            self.weights = self.plan.topology.weights
        for learner in learners:
            learner.configure(self.plan.behaviours, self.weights)
        step_schedule = cfg.learning.schedule == "step"
        record = EpisodeRecord(e)
        record.positions.append(world.reset())
        obs = observe(record.positions[-1], cfg.grid_size)
        predicted: list[list[float]] = []
        start = time.perf_counter()
        training = 0.0
        rounds = 0
        while True:
            actions = np.array([l.act(obs, e) for l in learners], dtype=np.int64)
            res = world.step(actions)
            next_obs = observe(res.positions, cfg.grid_size)
            record.actions.append(actions)
            record.rewards.append(res.rewards)
            record.positions.append(res.positions)
            if step_schedule:
                t0 = time.perf_counter()
                rounds += drive_lockstep(
                    [
                        l.step_update(obs, int(actions[i]), res.rewards, res.positions, next_obs, res.terminated)
                        for i, l in enumerate(learners)
                    ],
                    self.weights,
                )
                predicted.append([l.predicted_reward for l in learners])
                training += time.perf_counter() - t0
            obs = next_obs
            if res.terminated or res.truncated:
                record.terminated = res.terminated
                break
        positions, actions_arr, rewards = record.arrays()
        t0 = time.perf_counter()
        if not step_schedule:
            states = observe(positions, cfg.grid_size)
            rounds += drive_lockstep(
                [l.episode_update(e, states, positions, actions_arr[:, i], rewards) for i, l in enumerate(learners)],
                self.weights,
            )
            predicted_arr = np.stack([l.predicted_rewards for l in learners], axis=1)
        else:
            predicted_arr = np.asarray(predicted, dtype=np.float64)
        training += time.perf_counter() - t0
        self.last_timing = {"rollout": time.perf_counter() - start - training, "training": training}
        reports = [
            AgentReport(agent=i, episode=e, epoch=0, predicted_rewards=predicted_arr[:, i], consensus_rounds=rounds,
                        **l.outcome(positions[1:], rewards))
            for i, l in enumerate(learners)
        ]
        return episode_result(cfg, e, positions, actions_arr, rewards, record.terminated, self.plan.topology.name, reports)

    def elapsed(self) -> float:
        return time.monotonic() - self.started

    def run(self, on_episode: Callable[[EpisodeResult], None]) -> None:
        for e in range(self.cfg.episodes):
            on_episode(self.run_episode(e))
