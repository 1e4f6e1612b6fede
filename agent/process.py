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
from agent.networks import get_params
from environment.grid import observe
from protocol import checkpoint
from protocol.bus import Bus, BusAccess, episode_loop, join_run, take_part
from protocol.config import RunConfig
from protocol.messages import Action, AgentReport, Control, Hello, Message, Parameters, ProtocolError, Release, State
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
        self.spec = parameter_spec(self.learner, cfg.learning.schedule)
        bus.subscribe(keys.params("*"), Parameters, accept=lambda m: m.agent in self.neighbours, check=self.check_params)
        if first_episode == 0:
            self.save(0)
        else:
            self.restore(first_episode)

    def check_params(self, message: Message) -> None:
        """Refuse parameters that would not fit this agent's networks (names, shapes, dtypes)."""
        assert isinstance(message, Parameters)
        names = frozenset(message.params)
        if names not in self.spec["rounds"]:
            raise ProtocolError(f"parameters of agent {message.agent}: unexpected networks {sorted(names)[:3]}...")
        for name, value in message.params.items():
            shape, dtype = self.spec["arrays"][name]
            if value.shape != shape or value.dtype != dtype:
                raise ProtocolError(f"parameters of agent {message.agent}: {name} is {value.dtype}{list(value.shape)}, "
                                    f"expected {dtype}{list(shape)}")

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
        learner.configure(release.behaviours, weights)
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
            next_obs = observe(nxt.positions, cfg.grid_size)
            if step_schedule:
                rounds += self.consensus(
                    learner.step_update(obs, a, nxt.rewards, nxt.positions, next_obs, nxt.terminated), e)
                predicted.append(learner.predicted_reward)
            positions.append(nxt.positions)
            actions.append(a)
            rewards.append(nxt.rewards)
            obs = next_obs
            t += 1
            if nxt.terminated or nxt.truncated:
                break
        positions_arr, rewards_arr = np.stack(positions), np.stack(rewards).astype(np.float64)
        if not step_schedule:
            states = observe(positions_arr, cfg.grid_size)
            rounds += self.consensus(
                learner.episode_update(e, states, positions_arr, np.array(actions, dtype=np.int64), rewards_arr), e)
            predicted = learner.predicted_rewards
        self.save(e + 1)
        outcome = learner.outcome(positions_arr[1:], rewards_arr)
        bus.send(
            bus.keys.report(self.id),
            AgentReport(agent=self.id, episode=e, epoch=bus.epoch, predicted_rewards=np.asarray(predicted, dtype=np.float64),
                        consensus_rounds=rounds, rejected=dict(bus.rejected), **outcome),
        )
        log.info("episode %d: %d steps, reward %.2f, objective %.2f, %s, %d consensus rounds",
                 e, t, float(rewards_arr[:, self.id].sum()), outcome["objective"], learner.behaviour, rounds)

    def run(self) -> None:
        cfg, bus = self.cfg, self.bus
        peers = {"env", *(f"agent/{j}" for j in range(cfg.agents) if j != self.id)}
        join_run(bus, peers, self.hello, self.timeout)
        episode_loop(bus, self.first_episode, cfg.episodes, self.play, self.restore, self.hello, self.timeout)
        write_stats(self.run_dir, bus.role, {"consensus_round": latency_summary(self.round_seconds),
                                             "garbage_dropped": bus.garbage, "rejected": dict(bus.rejected)})


def parameter_spec(learner: Learner, schedule: str) -> dict:
    """What a neighbour's :class:`Parameters` may hold: the key set of each kind of consensus round
    and every array's shape and dtype."""
    nets = {"reward": learner.reward_net, "critic": learner.critic}
    arrays = {f"{p}/{k}": (v.shape, v.dtype) for p, net in nets.items() for k, v in get_params(net).items()}
    by_net = {p: frozenset(k for k in arrays if k.startswith(p + "/")) for p in nets}
    rounds = {by_net["reward"], by_net["critic"]} if schedule == "episode" else {by_net["reward"] | by_net["critic"]}
    return {"arrays": arrays, "rounds": rounds}


def serve(access: BusAccess, agent_id: int, state_dir: Path, join_timeout: float) -> None:
    """Join the run as agent ``agent_id`` and play it to the end (``swarm agent``)."""
    take_part(access, f"agent/{agent_id}", join_timeout,
              lambda bus, cfg, first: AgentShell(bus, cfg, agent_id, state_dir, first).run())
