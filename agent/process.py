"""The agent process: one agent's learner behind its own Zenoh session (``swarm agent --id I``).

A thin shell: it turns states from the environment into actions, and consensus rounds of the
learner's updates into messages to and from its neighbours. All the learning is in
:mod:`agent.learner`, the very code the in-process runner calls.
"""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path

import numpy as np

from agent.consensus import neighbours
from agent.learner import ConsensusRound, Learner, make_learner
from environment.grid import observe
from protocol.bus import Bus, join_run, leave_run
from protocol.config import RunConfig
from protocol.stats import latency_summary, write_stats
from protocol.messages import Action, AgentReport, Control, Hello, Parameters, State

log = logging.getLogger("swarm.agent")


class AgentShell:
    def __init__(self, bus: Bus, cfg: RunConfig, agent_id: int, run_dir: Path) -> None:
        self.bus, self.cfg, self.id, self.run_dir = bus, cfg, agent_id, run_dir
        self.round_seconds: list[float] = []
        self.weights = cfg.resolve_topology().weights
        self.learner: Learner = make_learner(cfg, self.weights, agent_id)
        self.neighbours = neighbours(self.weights, agent_id)
        self.round = 0
        self.timeout = cfg.timeout
        keys = bus.keys
        bus.subscribe(keys.control, Control)
        bus.subscribe(keys.state, State)
        for j in self.neighbours:
            bus.subscribe(keys.params(j), Parameters)

    def consensus(self, update: ConsensusRound, episode: int) -> int:
        """Drive one learner update over the bus: publish, gather the neighbours', hand them back."""
        rounds = 0
        try:
            own = next(update)
            while True:
                sent = time.perf_counter()
                self.bus.send(self.bus.keys.params(self.id), Parameters(agent=self.id, episode=episode, round=self.round, params=own))
                r = self.round
                got = self.bus.gather(
                    lambda m: isinstance(m, Parameters) and m.round == r,
                    lambda m: m.agent,
                    self.neighbours,
                    self.timeout,
                    f"parameters of consensus round {r} (episode {episode})",
                )
                self.round_seconds.append(time.perf_counter() - sent)
                self.round += 1
                rounds += 1
                own = update.send({j: got[j].params for j in sorted(got)})
        except StopIteration:
            return rounds

    def state(self, episode: int, t: int) -> State:
        return self.bus.take(
            lambda m: isinstance(m, State) and m.episode == episode and m.t == t,
            self.timeout,
            f"the environment's state of episode {episode} step {t}",
        )

    def run(self) -> None:
        cfg, learner, bus = self.cfg, self.learner, self.bus
        step_schedule = cfg.learning.schedule == "step"
        peers = {"env", *(f"agent/{j}" for j in range(cfg.agents) if j != self.id)}
        join_run(bus, peers, Hello(role="agent", agent=self.id, pid=os.getpid()), self.timeout)
        for e in range(cfg.episodes):
            state = self.state(e, 0)
            positions, actions, rewards, predicted = [state.positions], [], [], []
            obs = observe(state.positions, cfg.grid_size)
            rounds = 0
            t = 0
            while True:
                a = learner.act(obs, e)
                bus.send(bus.keys.action(self.id), Action(agent=self.id, episode=e, t=t, action=a))
                nxt = self.state(e, t + 1)
                reward = float(nxt.rewards[self.id])
                next_obs = observe(nxt.positions, cfg.grid_size)
                if step_schedule:
                    rounds += self.consensus(learner.step_update(obs, a, reward, next_obs, nxt.terminated), e)
                    predicted.append(learner.predicted_reward)
                positions.append(nxt.positions)
                actions.append(a)
                rewards.append(reward)
                obs = next_obs
                t += 1
                if nxt.terminated or nxt.truncated:
                    break
            if not step_schedule:
                states = observe(np.stack(positions), cfg.grid_size)
                update = learner.episode_update(e, states, np.array(actions, dtype=np.int64), np.array(rewards))
                rounds += self.consensus(update, e)
                predicted = learner.predicted_rewards
            bus.send(
                bus.keys.report(self.id),
                AgentReport(
                    agent=self.id,
                    episode=e,
                    behaviour=learner.behaviour,
                    predicted_rewards=np.asarray(predicted, dtype=np.float64),
                    consensus_rounds=rounds,
                ),
            )
            log.info("episode %d: %d steps, reward %.2f, %d consensus rounds", e, t, sum(rewards), rounds)
        write_stats(self.run_dir, bus.role, {"consensus_round": latency_summary(self.round_seconds)})
        leave_run(bus, self.timeout)


def serve(cfg: RunConfig, agent_id: int, run_dir: Path, run_id: str, hub: str) -> None:
    with Bus(run_id, f"agent/{agent_id}", listen=["tcp/127.0.0.1:0"], connect=[hub]) as bus:
        AgentShell(bus, cfg, agent_id, run_dir).run()
