"""The environment process (``swarm env``): owns the grid world and its random state.

In lockstep: it publishes the state of step t, waits for every agent's action for step t,
steps the world, publishes the next state with every agent's reward, and at the end of an
episode sends what happened to the coordinator and starts the next one.
"""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path

import numpy as np

from environment.grid import make_world
from environment.metrics import EpisodeRecord
from protocol.bus import Bus, join_run, leave_run
from protocol.config import RunConfig
from protocol.stats import latency_summary, write_stats
from protocol.messages import Action, Control, EpisodeData, Hello, State

log = logging.getLogger("swarm.env")


def run_environment(bus: Bus, cfg: RunConfig, run_dir: Path) -> None:
    keys = bus.keys
    world = make_world(cfg)
    agents = range(cfg.agents)
    bus.subscribe(keys.control, Control)
    bus.subscribe(keys.action("*"), Action)
    join_run(bus, {f"agent/{i}" for i in agents}, Hello(role="env", pid=os.getpid()), cfg.timeout)
    step_latency: list[float] = []
    for e in range(cfg.episodes):
        record = EpisodeRecord(e)
        record.positions.append(world.reset())
        bus.send(keys.state, State(episode=e, t=0, positions=record.positions[-1]))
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
                step_latency.append(time.perf_counter() - sent)
            actions = np.array([got[i].action for i in agents], dtype=np.int64)
            res = world.step(actions)
            t += 1
            record.actions.append(actions)
            record.rewards.append(res.rewards)
            record.positions.append(res.positions)
            bus.send(
                keys.state,
                State(episode=e, t=t, positions=res.positions, rewards=res.rewards,
                      terminated=res.terminated, truncated=res.truncated),
            )
            if res.terminated or res.truncated:
                record.terminated = res.terminated
                break
        positions, actions_arr, rewards = record.arrays()
        bus.send(
            keys.episode,
            EpisodeData(episode=e, positions=positions, actions=actions_arr, rewards=rewards, terminated=record.terminated),
        )
        log.info("episode %d: %d steps, team reward %.2f", e, t, float(rewards.sum(axis=0).mean()))
    write_stats(run_dir, "env", {"lockstep_step": latency_summary(step_latency), "garbage_dropped": bus.garbage})
    leave_run(bus, cfg.timeout)


def serve(cfg: RunConfig, run_dir: Path, run_id: str, hub: str) -> None:
    with Bus(run_id, "env", listen=["tcp/127.0.0.1:0"], connect=[hub]) as bus:
        run_environment(bus, cfg, run_dir)
