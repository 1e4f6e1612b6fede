"""The environment process (``swarm env``): owns the grid world and its random state.

In lockstep: it publishes the state of step t, waits for every agent's action for step t,
steps the world, publishes the next state with every agent's reward, and at the end of an
episode checkpoints its random state and sends what happened to the coordinator.
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path

import numpy as np

from environment.grid import make_world
from environment.metrics import EpisodeRecord
from protocol import checkpoint
from protocol.bus import Bus, BusAccess, episode_loop, join_run, take_part
from protocol.config import RunConfig
from protocol.messages import Action, Control, EpisodeData, Hello, Release, State
from protocol.stats import latency_summary, write_stats

log = logging.getLogger("swarm.env")


class EnvironmentShell:
    def __init__(self, bus: Bus, cfg: RunConfig, run_dir: Path, first_episode: int = 0) -> None:
        self.bus, self.cfg, self.run_dir, self.first_episode = bus, cfg, run_dir, first_episode
        self.world = make_world(cfg)
        self.step_latency: list[float] = []
        bus.subscribe(bus.keys.control, Control, Release)
        bus.subscribe(bus.keys.action("*"), Action)
        if first_episode == 0:
            self.save(0)
        else:
            self.restore(first_episode)

    def save(self, episode: int) -> None:
        text = json.dumps({"episode": episode, "rng": self.world.get_rng_state()})
        checkpoint.save(self.run_dir, "env", episode, "json", lambda p: p.write_text(text))

    def restore(self, episode: int) -> None:
        state = json.loads(checkpoint.require(self.run_dir, "env", episode, "json").read_text())
        self.world.set_rng_state(state["rng"])

    def hello(self) -> Hello:
        return Hello(role="env", pid=os.getpid(), epoch=self.bus.epoch)

    def play(self, release: Release) -> None:
        bus, cfg, world = self.bus, self.cfg, self.world
        e, agents = release.episode, range(cfg.agents)
        record = EpisodeRecord(e)
        record.positions.append(world.reset())
        bus.send(bus.keys.state, State(episode=e, t=0, positions=record.positions[-1], epoch=bus.epoch))
        t = 0
        while True:
            sent = time.perf_counter()
            got = bus.gather(
                lambda m: isinstance(m, Action) and m.episode == e and m.t == t,
                lambda m: m.agent,
                agents,
                cfg.timeout,
                f"actions of episode {e} step {t}",
            )
            if t > 0:  # the first wait of an episode includes the agents' training
                self.step_latency.append(time.perf_counter() - sent)
            actions = np.array([got[i].action for i in agents], dtype=np.int64)
            res = world.step(actions)
            t += 1
            record.actions.append(actions)
            record.rewards.append(res.rewards)
            record.positions.append(res.positions)
            bus.send(
                bus.keys.state,
                State(episode=e, t=t, positions=res.positions, rewards=res.rewards, epoch=bus.epoch,
                      terminated=res.terminated, truncated=res.truncated),
            )
            if res.terminated or res.truncated:
                record.terminated = res.terminated
                break
        self.save(e + 1)
        positions, actions_arr, rewards = record.arrays()
        bus.send(
            bus.keys.episode,
            EpisodeData(episode=e, positions=positions, actions=actions_arr, rewards=rewards,
                        terminated=record.terminated, epoch=bus.epoch, rejected=dict(bus.rejected)),
        )
        log.info("episode %d: %d steps, team reward %.2f", e, t, float(rewards.sum(axis=0).mean()))

    def run(self) -> None:
        bus, cfg = self.bus, self.cfg
        join_run(bus, {f"agent/{i}" for i in range(cfg.agents)}, self.hello, cfg.timeout)
        episode_loop(bus, self.first_episode, cfg.episodes, self.play, self.restore, self.hello, cfg.timeout)
        write_stats(self.run_dir, "env", {"lockstep_step": latency_summary(self.step_latency),
                                          "garbage_dropped": bus.garbage, "rejected": dict(bus.rejected)})


def serve(access: BusAccess, state_dir: Path, join_timeout: float) -> None:
    """Join the run as its environment and serve it to the end (``swarm env``)."""
    take_part(access, "env", join_timeout, lambda bus, cfg, first: EnvironmentShell(bus, cfg, state_dir, first).run())
