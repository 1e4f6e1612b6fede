"""The environment process (``swarm env``): owns the grid world and its random state.

A thin shell that plays each episode one of two ways, as the coordinator's release says:

* environment rollout: it gathers every agent's :class:`~protocol.messages.Actor` (its actor's
  parameters and random state), plays the whole episode with :func:`environment.rollout.rollout`
  (the in-process runner's very loop) and sends each agent its trajectory in one frame;
* lockstep: it drives the environment's episode generator (:func:`environment.driver.serve`),
  publishing each observation and gathering every agent's action for that step.

At the end of an episode it checkpoints its random state and sends what happened to the coordinator.
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path

import numpy as np

from consensus_swarm.agent.policy import BatchPolicy, Policy, generator_from, layers_of, rng_state
from consensus_swarm.config import RunConfig
from consensus_swarm.environment.batch import batch_rollout
from consensus_swarm.environment.driver import finish
from consensus_swarm.environment.driver import serve as serve_episode
from consensus_swarm.environment.registry import play_world, spaces_of
from consensus_swarm.environment.rollout import RolloutActor, rollout
from consensus_swarm.protocol.bus import Bus, BusAccess
from consensus_swarm.protocol.membership import episode_loop, join_run, take_part
from consensus_swarm.protocol.messages import (
    Action,
    Actor,
    AgentTrajectory,
    EpisodeData,
    Hello,
    Message,
    ProtocolError,
    RandomState,
    Release,
    State,
)
from consensus_swarm.runtime import checkpoint, roles
from consensus_swarm.runtime.stats import latency_summary, write_stats

log = logging.getLogger("swarm.env")


class EnvironmentShell:
    def __init__(self, bus: Bus, cfg: RunConfig, run_dir: Path, first_episode: int = 0) -> None:
        self.bus, self.cfg, self.run_dir, self.first_episode = bus, cfg, run_dir, first_episode
        self.world = play_world(cfg)
        self.step_latency: list[float] = []
        bus.subscribe(bus.keys.control)
        bus.subscribe(bus.keys.action("*"), check=self.check_action)
        bus.subscribe(bus.keys.actor("*"), check=self.check_actor)
        self.spaces = spaces = spaces_of(cfg)
        learner = cfg.learner_kind()
        self.actor_shapes = [learner.actor_tensors(cfg, spaces, i) for i in range(cfg.agents)]  # (each agent's own actor)
        if first_episode == 0:
            self.save(0)
        else:
            self.restore(first_episode)

    def index(self, agent: int) -> tuple[int, int] | None:
        """What an agent's actor takes besides its observation: its one-hot, with ``agent_index``."""
        return (agent, self.cfg.agents) if self.cfg.agent_index else None

    def check_action(self, message: Message) -> None:
        """Refuse actions outside the action space or of agents the run does not have."""
        assert isinstance(message, Action)
        if not 0 <= message.agent < self.cfg.agents:
            raise ProtocolError(f"action {message.action} of agent {message.agent}: agents are 0..{self.cfg.agents - 1}")
        n = self.spaces.of(message.agent).actions
        if not 0 <= message.action < n:
            raise ProtocolError(f"action {message.action} of agent {message.agent}: its actions are 0..{n - 1}")

    def check_actor(self, message: Message) -> None:
        """Refuse an actor that is not the actor network of one of this run's agents."""
        assert isinstance(message, Actor)
        if not 0 <= message.agent < self.cfg.agents:
            raise ProtocolError(f"actor of agent {message.agent}: agents are 0..{self.cfg.agents - 1}")
        got = {k: (v.shape, v.dtype.str) for k, v in message.params.items()}
        want = {k: (shape, np.dtype(np.float32).str) for k, shape in self.actor_shapes[message.agent].items()}
        if got != want:
            raise ProtocolError(f"actor of agent {message.agent}: tensors {sorted(got)} of shapes {list(got.values())[:2]}... "
                                f"are not the actor's {sorted(want)} (float32)")

    def save(self, episode: int) -> None:
        text = json.dumps({"episode": episode, "rng": self.world.get_rng_state()})
        checkpoint.save(self.run_dir, roles.ENV, episode, "json", lambda p: p.write_text(text))

    def restore(self, episode: int) -> None:
        state = json.loads(checkpoint.require(self.run_dir, roles.ENV, episode, "json").read_text())
        self.world.set_rng_state(state["rng"])

    def hello(self) -> Hello:
        return Hello(role="env", pid=os.getpid(), epoch=self.bus.epoch)

    def play(self, release: Release) -> None:
        if self.cfg.batched():
            self.play_round(release)
        elif release.rollout == "environment":
            self.play_whole(release)
        else:
            self.play_lockstep(release)

    def _actors(self, e: int) -> dict:
        bus, agents = self.bus, range(self.cfg.agents)
        return bus.gather(lambda m: isinstance(m, Actor) and m.episode == e, lambda m: m.agent, agents, self.cfg.timeout,
                          f"actors of episode {e}")

    def play_round(self, release: Release) -> None:
        """A round of a learner of rounds (ppo): every agent's actor in, B copies played whole, each agent's
        trajectory of them out (one frame each way per agent)."""
        bus, cfg = self.bus, self.cfg
        e, agents = release.episode, range(cfg.agents)
        got = self._actors(e)
        start = time.perf_counter()
        actors = [
            BatchPolicy(got[i].params, generator_from(got[i].rng.model_dump()), self.spaces.of(i).continuous, self.index(i))
            for i in agents
        ]
        played = batch_rollout(self.world, actors, e)
        bus.times.add("rollout", time.perf_counter() - start)
        # (positions only where an objective needs them: the grid's adversarial kind)
        positions = played.positions if cfg.env == "grid" else np.zeros(played.positions.shape[:3] + (0,))
        for i in agents:
            mine = played.trajectory(i)
            bus.send(bus.keys.trajectory(i), AgentTrajectory(
                epoch=bus.epoch, agent=i, episode=e, states=mine.states, observations=mine.observations,
                positions=positions, actions=mine.actions, rewards=mine.rewards, terminated=mine.terminated,
                lengths=mine.lengths, terminals=mine.terminals, rng=RandomState(**rng_state(actors[i].rng))))
        self.finish_episode(e, *played.summary(), played.terminated, played.measures, played.scenery)

    def play_whole(self, release: Release) -> None:
        """An environment rollout: every agent's actor in, the whole episode, each agent's trajectory out."""
        bus, cfg = self.bus, self.cfg
        e, agents = release.episode, range(cfg.agents)
        got = self._actors(e)
        start = time.perf_counter()
        actors = [RolloutActor(Policy(layers_of(got[i].params, self.index(i))), generator_from(got[i].rng.model_dump()),
                               got[i].epsilon) for i in agents]
        played = rollout(self.world, actors, e)
        bus.times.add("rollout", time.perf_counter() - start)
        for i in agents:
            mine = played.trajectory(i)
            bus.send(bus.keys.trajectory(i), AgentTrajectory(
                epoch=bus.epoch, agent=i, episode=e, states=mine.states, observations=mine.observations,
                positions=mine.positions, actions=mine.actions, rewards=mine.rewards, terminated=mine.terminated,
                rng=RandomState(**rng_state(actors[i].rng))))
        self.finish_episode(e, played.positions, played.actions, played.rewards, played.terminated, played.measures,
                            played.scenery)

    def play_lockstep(self, release: Release) -> None:
        """A lockstep rollout: each observation out, every agent's action of that step in."""
        bus, cfg = self.bus, self.cfg
        e, agents = release.episode, range(cfg.agents)
        episode = serve_episode(self.world, e)
        obs = next(episode)
        while True:
            # (model_construct: the world's own arrays need no validation; every receiver checks the frame)
            bus.send(bus.keys.state, State.model_construct(
                episode=e, t=obs.t, positions=obs.positions, observation=obs.observation, rewards=obs.rewards,
                epoch=bus.epoch, terminated=obs.terminated, truncated=obs.truncated, observations=obs.observations))
            if obs.last:
                break
            sent = time.perf_counter()
            got = bus.gather(lambda m, t=obs.t: isinstance(m, Action) and m.episode == e and m.t == t, lambda m: m.agent,
                             agents, cfg.timeout, f"actions of episode {e} step {obs.t}")
            arrived = time.perf_counter()
            if obs.t > 0:  # the first wait of an episode includes the agents' training
                self.step_latency.append(arrived - sent)
                bus.times.add("wait_actions", arrived - sent)
            obs = episode.send(np.array([got[i].action for i in agents], dtype=np.int64))
            bus.times.add("world_step", time.perf_counter() - arrived)
        record = finish(episode)
        self.finish_episode(e, *record.arrays(), record.terminated, record.measures, record.scenery)

    def finish_episode(self, e: int, positions: np.ndarray, actions: np.ndarray, rewards: np.ndarray,
                       terminated: bool, measures: dict, scenery: np.ndarray | None) -> None:
        """Checkpoint the world's random state at the start of the next episode; tell the coordinator what happened."""
        bus = self.bus
        self.save(e + 1)
        bus.send(bus.keys.episode, EpisodeData(episode=e, positions=positions, actions=actions, rewards=rewards,
                                               terminated=terminated, epoch=bus.epoch, rejected=dict(bus.rejected),
                                               measures=measures, scenery=scenery))
        log.info("episode %d: %d steps, team reward %.2f", e, len(actions), float(rewards.sum(axis=0).mean()))

    def run(self) -> None:
        bus, cfg = self.bus, self.cfg
        join_run(bus, roles.roles_of_run(cfg.agents)[1:], self.hello, cfg.timeout)
        episode_loop(bus, self.first_episode, cfg.episodes, self.play, self.restore, self.hello, cfg.timeout)
        write_stats(self.run_dir, roles.ENV, {"lockstep_step": latency_summary(self.step_latency),
                                              "step_breakdown": bus.times.summary(),
                                              "garbage_dropped": bus.garbage, "rejected": dict(bus.rejected)})


def serve(access: BusAccess, state_dir: Path, join_timeout: float, parse) -> None:
    """Join the run as its environment and serve it to the end (``swarm env``); ``parse`` reads
    the run's configuration from the coordinator's admission."""
    take_part(access, roles.ENV, join_timeout, parse,
              lambda bus, cfg, first: EnvironmentShell(bus, cfg, state_dir, first).run())
