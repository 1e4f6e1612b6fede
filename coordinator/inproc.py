"""The in-process runner: the environment and every agent in one process.

It runs the very code the swarm's processes run: an environment rollout plays the episode with
:func:`environment.rollout.rollout` on the learners' own policies and random generators (one tight
loop) and hands each agent's :func:`agent.driver.learn` its trajectory; a lockstep rollout drives
the episode generators (:mod:`environment.driver`, :func:`agent.driver.play`) step by step. Only
the message passing differs (here a function call, there Zenoh), which is why both give
identical numbers.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from consensus_swarm.agent.driver import Act, AgentEpisode, Publish, learn, play
from consensus_swarm.agent.learners import make_learner
from consensus_swarm.config import RunConfig
from consensus_swarm.config.plan import Plan
from consensus_swarm.coordinator.results import EpisodeResult, after_episode, episode_result
from consensus_swarm.environment.batch import batch_rollout
from consensus_swarm.environment.driver import finish, serve
from consensus_swarm.environment.registry import play_world, spaces_of
from consensus_swarm.environment.rollout import RolloutActor, rollout
from consensus_swarm.protocol.messages import AgentReport
from consensus_swarm.topologies.weights import neighbours


def _advance(episode: AgentEpisode, message) -> object:
    """The agent's next step, or its report (a dict) once its episode is over."""
    try:
        return next(episode) if message is None else episode.send(message)
    except StopIteration as done:
        return done.value


def drive_lockstep(episodes: list[AgentEpisode], weights: np.ndarray, on_act: Callable[[np.ndarray], object] | None,
                   timing: dict[str, float] | None = None) -> list[dict]:
    """Drive every agent's episode in lockstep: the joint action of every :class:`Act` step goes
    to ``on_act``, whose answer (the next observation) goes to every agent; at every consensus
    round each agent gets its neighbours' published parameters (a silent one's are absent, as on
    the swarm with ``round_timeout``). Returns the agents' reports.
    ``timing`` adds up the seconds of the moves that led to actions (``rollout``) and of those
    that led to consensus rounds or the end (``training``)."""
    timing = {"rollout": 0.0, "training": 0.0} if timing is None else timing
    t0 = time.perf_counter()
    steps = [_advance(e, None) for e in episodes]
    while True:
        t1 = time.perf_counter()
        timing["rollout" if all(isinstance(s, Act) for s in steps) else "training"] += t1 - t0
        t0 = t1
        if all(isinstance(s, dict) for s in steps):
            return steps
        kinds = {type(s) for s in steps}
        if kinds == {Act} and on_act is not None:
            answer = on_act(np.array([s.action for s in steps], dtype=np.int64))
            steps = [_advance(e, answer) for e in episodes]
        elif kinds == {Publish}:
            steps = [_advance(e, {j: steps[j].params for j in neighbours(weights, i) if steps[j].params is not None})
                     for i, e in enumerate(episodes)]
        else:
            raise RuntimeError(f"agents out of step: {sorted(k.__name__ for k in kinds)}")


class InProcessRunner:
    def __init__(self, cfg: RunConfig) -> None:
        self.cfg = cfg
        self.plan = Plan.from_config(cfg)
        self.weights = self.plan.weights
        self.world = play_world(cfg)
        spaces = spaces_of(cfg)
        self.learners = [make_learner(cfg, self.weights, i, spaces) for i in range(cfg.agents)]
        self.first_episode = 0
        self.started = time.monotonic()
        # Seconds of the last episode spent acting and stepping the world vs. learning (benchmarks).
        self.last_timing = {"rollout": 0.0, "training": 0.0}

    def run_episode(self, e: int) -> EpisodeResult:
        """One episode and its learning updates."""
        cfg, learners = self.cfg, self.learners
        self.plan.advance(e)  # changes take effect at the episode's first consensus round
        self.weights = self.plan.weights
        for learner in learners:
            learner.configure(self.plan.behaviours, self.weights, self.plan.aggregator)
        self.last_timing = {"rollout": 0.0, "training": 0.0}
        if cfg.batched():  # a learner of rounds: B copies, played whole (the swarm's environment process does the same)
            start = time.perf_counter()
            played = batch_rollout(self.world, [l.batch_policy() for l in learners], e)
            self.last_timing["rollout"] = time.perf_counter() - start
            agents = [learn(l, e, played.trajectory(i)) for i, l in enumerate(learners)]
            outcomes = drive_lockstep(agents, self.weights, None, self.last_timing)
            (positions, actions, rewards), terminated = played.summary(), played.terminated
            measures, scenery = played.measures, played.scenery
        elif self.plan.rollout == "environment":
            start = time.perf_counter()
            actors = [RolloutActor(l.current_policy(), l.rng, l.exploration(e)) for l in learners]
            played = rollout(self.world, actors, e)
            self.last_timing["rollout"] = time.perf_counter() - start
            agents = [learn(l, e, played.trajectory(i)) for i, l in enumerate(learners)]
            outcomes = drive_lockstep(agents, self.weights, None, self.last_timing)
            positions, actions, rewards, terminated = played.positions, played.actions, played.rewards, played.terminated
            measures, scenery = played.measures, played.scenery
        else:
            world = serve(self.world, e)
            first = next(world)
            outcomes = drive_lockstep([play(l, e, first) for l in learners], self.weights, world.send, self.last_timing)
            record = finish(world)
            (positions, actions, rewards), terminated = record.arrays(), record.terminated
            measures, scenery = record.measures, record.scenery
        reports = [AgentReport(agent=i, episode=e, epoch=0, **outcome) for i, outcome in enumerate(outcomes)]
        result = episode_result(cfg, e, positions, actions, rewards, terminated, self.plan.topology_name,
                                self.plan.aggregator.label, reports, measures, scenery)
        after_episode(cfg, self.plan, result, reports)
        return result

    def elapsed(self) -> float:
        return time.monotonic() - self.started

    def run(self, on_episode: Callable[[EpisodeResult], None]) -> None:
        for e in range(self.cfg.episodes):
            on_episode(self.run_episode(e))
