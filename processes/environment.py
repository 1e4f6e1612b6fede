"""The environment process (``swarm env``): owns the grid world and its random state.

A thin shell around the environment's episode generator (:func:`environment.driver.serve`): it
publishes each observation, gathers every agent's action for that step, and at the end of an
episode checkpoints its random state and sends what happened to the coordinator.
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from environment.driver import finish
from environment.driver import serve as serve_episode
from environment.grid import N_ACTIONS, make_world
from protocol.bus import Bus, BusAccess
from protocol.membership import episode_loop, join_run, take_part
from protocol.messages import Action, EpisodeData, Hello, Message, ProtocolError, Release, State
from runtime import checkpoint, roles
from runtime.stats import latency_summary, write_stats

if TYPE_CHECKING:
    from config import RunConfig

log = logging.getLogger("swarm.env")


class EnvironmentShell:
    def __init__(self, bus: Bus, cfg: "RunConfig", run_dir: Path, first_episode: int = 0) -> None:
        self.bus, self.cfg, self.run_dir, self.first_episode = bus, cfg, run_dir, first_episode
        self.world = make_world(cfg)
        self.step_latency: list[float] = []
        bus.subscribe(bus.keys.control)
        bus.subscribe(bus.keys.action("*"), check=self.check_action)
        if first_episode == 0:
            self.save(0)
        else:
            self.restore(first_episode)

    def check_action(self, message: Message) -> None:
        """Refuse actions outside the action space or of agents the run does not have."""
        assert isinstance(message, Action)
        if not 0 <= message.action < N_ACTIONS or not 0 <= message.agent < self.cfg.agents:
            raise ProtocolError(f"action {message.action} of agent {message.agent}: actions are 0..{N_ACTIONS - 1}, "
                                f"agents 0..{self.cfg.agents - 1}")

    def save(self, episode: int) -> None:
        text = json.dumps({"episode": episode, "rng": self.world.get_rng_state()})
        checkpoint.save(self.run_dir, roles.ENV, episode, "json", lambda p: p.write_text(text))

    def restore(self, episode: int) -> None:
        state = json.loads(checkpoint.require(self.run_dir, roles.ENV, episode, "json").read_text())
        self.world.set_rng_state(state["rng"])

    def hello(self) -> Hello:
        return Hello(role="env", pid=os.getpid(), epoch=self.bus.epoch)

    def play(self, release: Release) -> None:
        bus, cfg = self.bus, self.cfg
        e, agents = release.episode, range(cfg.agents)
        episode = serve_episode(self.world, e)
        obs = next(episode)
        while True:
            bus.send(bus.keys.state, State(episode=e, t=obs.t, positions=obs.positions, observation=obs.observation,
                                          rewards=obs.rewards, epoch=bus.epoch, terminated=obs.terminated,
                                          truncated=obs.truncated))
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
        self.save(e + 1)
        positions, actions, rewards = record.arrays()
        bus.send(bus.keys.episode, EpisodeData(episode=e, positions=positions, actions=actions, rewards=rewards,
                                               terminated=record.terminated, epoch=bus.epoch, rejected=dict(bus.rejected)))
        log.info("episode %d: %d steps, team reward %.2f", e, record.length, float(rewards.sum(axis=0).mean()))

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
