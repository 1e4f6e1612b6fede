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
import torch

from agent.consensus import metropolis_weights, neighbours
from agent.learner import ConsensusRound, Learner, make_learner
from environment.grid import observe
from protocol import checkpoint
from protocol.bus import Bus, episode_loop, join_run
from protocol.config import RunConfig
from protocol.messages import Action, AgentReport, Control, Hello, Parameters, Release, State
from protocol.stats import latency_summary, write_stats

log = logging.getLogger("swarm.agent")


class AgentShell:
    def __init__(self, bus: Bus, cfg: RunConfig, agent_id: int, run_dir: Path, first_episode: int = 0) -> None:
        self.bus, self.cfg, self.id, self.run_dir = bus, cfg, agent_id, run_dir
        self.round_seconds: list[float] = []
        weights = cfg.resolve_topology().weights
        self.learner: Learner = make_learner(cfg, weights, agent_id)
        self.neighbours = frozenset(neighbours(weights, agent_id))
        self.round = 0
        self.first_episode = first_episode
        self.timeout = cfg.timeout
        keys = bus.keys
        bus.subscribe(keys.control, Control, Release)
        bus.subscribe(keys.state, State)
        # Every agent's parameters, filtered on arrival: the graph may change while the run goes on.
        bus.subscribe(keys.params("*"), Parameters, accept=lambda m: m.agent in self.neighbours)
        if first_episode == 0:
            self.save(0)
        else:
            self.restore(first_episode)

    # ----------------------------------------------------------- checkpoints
    def save(self, episode: int) -> None:
        state = {"learner": self.learner.state_dict(), "round": self.round, "episode": episode}
        checkpoint.save(self.run_dir, self.bus.role, episode, "pt", lambda p: torch.save(state, p))

    def restore(self, episode: int) -> None:
        state = torch.load(checkpoint.require(self.run_dir, self.bus.role, episode, "pt"), weights_only=False)
        self.learner.load_state_dict(state["learner"])
        self.round = state["round"]

    def hello(self) -> Hello:
        return Hello(role="agent", agent=self.id, pid=os.getpid(), epoch=self.bus.epoch)

    # ------------------------------------------------------------- messages
    def consensus(self, update: ConsensusRound, episode: int) -> int:
        """Drive one learner update over the bus: publish, gather the neighbours', hand them back."""
        bus, rounds = self.bus, 0
        try:
            own = next(update)
            while True:
                sent = time.perf_counter()
                r = self.round
                bus.send(bus.keys.params(self.id), Parameters(agent=self.id, episode=episode, round=r, params=own, epoch=bus.epoch))
                got = bus.gather(
                    lambda m, r=r: isinstance(m, Parameters) and m.round == r,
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

    # -------------------------------------------------------------- episodes
    def play(self, release: Release) -> None:
        """One episode: act in lockstep, learn (with consensus rounds), checkpoint, report."""
        cfg, learner, bus = self.cfg, self.learner, self.bus
        e = release.episode
        weights = metropolis_weights(cfg.agents, release.edges)
        learner.configure(release.behaviours[self.id], weights)
        self.neighbours = frozenset(neighbours(weights, self.id))
        step_schedule = cfg.learning.schedule == "step"
        state = self.state(e, 0)
        positions, actions, rewards, predicted = [state.positions], [], [], []
        obs = observe(state.positions, cfg.grid_size)
        rounds = t = 0
        while True:
            a = learner.act(obs, e)
            bus.send(bus.keys.action(self.id), Action(agent=self.id, episode=e, t=t, action=a, epoch=bus.epoch))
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
            rounds += self.consensus(learner.episode_update(e, states, np.array(actions, dtype=np.int64), np.array(rewards)), e)
            predicted = learner.predicted_rewards
        self.save(e + 1)
        bus.send(
            bus.keys.report(self.id),
            AgentReport(agent=self.id, episode=e, behaviour=learner.behaviour, epoch=bus.epoch,
                        predicted_rewards=np.asarray(predicted, dtype=np.float64), consensus_rounds=rounds),
        )
        log.info("episode %d: %d steps, reward %.2f, %s, %d consensus rounds", e, t, sum(rewards), learner.behaviour, rounds)

    def run(self) -> None:
        cfg, bus = self.cfg, self.bus
        peers = {"env", *(f"agent/{j}" for j in range(cfg.agents) if j != self.id)}
        join_run(bus, peers, self.hello, self.timeout)
        episode_loop(bus, self.first_episode, cfg.episodes, self.play, self.restore, self.hello, self.timeout)
        write_stats(self.run_dir, bus.role, {"consensus_round": latency_summary(self.round_seconds), "garbage_dropped": bus.garbage})


def serve(cfg: RunConfig, agent_id: int, run_dir: Path, run_id: str, hub: str, first_episode: int, epoch: int) -> None:
    with Bus(run_id, f"agent/{agent_id}", listen=["tcp/127.0.0.1:0"], connect=[hub], lease=cfg.liveness, epoch=epoch) as bus:
        AgentShell(bus, cfg, agent_id, run_dir, first_episode).run()
