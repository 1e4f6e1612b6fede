"""The agent process: one agent's learner behind its own Zenoh session (``swarm agent --id I``).

A thin shell around the agent's episode generators (:mod:`agent.driver`). In an environment
rollout it sends the environment its ``Actor`` (actor parameters, exploration rate, random state)
and hands :func:`agent.driver.learn` the trajectory that comes back; in a lockstep rollout it turns
each action of :func:`agent.driver.play` into an ``Action`` message and hands it the environment's
states. Either way each consensus round becomes its ``Parameters`` to and from its neighbours. All
the learning is in its learner (:mod:`agent.learners`), the very code the in-process runner calls.
"""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path

import torch

from consensus_swarm.agent import sharing
from consensus_swarm.agent.base import Learner
from consensus_swarm.agent.behaviours import KINDS
from consensus_swarm.agent.consensus import Params
from consensus_swarm.agent.driver import Act, learn, play
from consensus_swarm.agent.learners import make_learner
from consensus_swarm.agent.policy import rng_state, set_rng_state
from consensus_swarm.config import RunConfig
from consensus_swarm.environment.batch import BatchTrajectory
from consensus_swarm.environment.driver import Observation
from consensus_swarm.environment.registry import spaces_of
from consensus_swarm.environment.rollout import Trajectory
from consensus_swarm.protocol.bus import Bus, BusAccess
from consensus_swarm.protocol.membership import episode_loop, join_run, take_part
from consensus_swarm.protocol.messages import (
    Action,
    Actor,
    AgentReport,
    AgentTrajectory,
    Hello,
    Message,
    Parameters,
    Phase,
    ProtocolError,
    RandomState,
    Release,
    State,
)
from consensus_swarm.runtime import checkpoint, roles
from consensus_swarm.runtime.errors import first_line
from consensus_swarm.runtime.stats import latency_summary, write_stats
from consensus_swarm.topologies.weights import metropolis_weights, neighbours

log = logging.getLogger("swarm.agent")


class AgentShell:
    def __init__(self, bus: Bus, cfg: RunConfig, agent_id: int, run_dir: Path, first_episode: int = 0) -> None:
        self.bus, self.cfg, self.id, self.run_dir = bus, cfg, agent_id, run_dir
        self.round_seconds: list[float] = []
        self.missing = 0  # neighbours' parameter sets that did not come within round_timeout
        weights = cfg.resolve_topology().weights
        self.spaces = spaces_of(cfg)
        self.learner: Learner = make_learner(cfg, weights, agent_id, self.spaces)
        self.neighbours = frozenset(neighbours(weights, agent_id))
        self.round = 0
        self.first_episode = first_episode
        self.timeout = cfg.timeout
        keys = bus.keys
        bus.subscribe(keys.control, check=self.check_release)
        bus.subscribe(keys.state, check=self.check_state)
        bus.subscribe(keys.trajectory(agent_id), check=self.check_trajectory)
        # Every agent's parameters, filtered on arrival: the graph may change while the run goes on.
        self.spec = parameter_spec(self.learner, cfg.learning.schedule, cfg.share)
        bus.subscribe(keys.params("*"), accept=lambda m: m.agent in self.neighbours, check=self.check_params)
        if first_episode == 0:
            self.save(0)
        else:
            self.restore(first_episode)

    # ------------------------------------------------------------ checks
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

    def check_release(self, message: Message) -> None:
        """Refuse a release whose behaviours or graph are not of this run's agents."""
        if not isinstance(message, Release):
            return
        n = self.cfg.agents
        if len(message.behaviours) != n or any(b not in KINDS for b in message.behaviours):
            raise ProtocolError(f"release of episode {message.episode}: behaviours {message.behaviours[:n + 1]} are not "
                                f"{n} of {', '.join(KINDS)}")
        if any(not (0 <= i < n and 0 <= j < n) or i == j for i, j in message.edges):
            raise ProtocolError(f"release of episode {message.episode}: edges outside agents 0..{n - 1}")

    def check_state(self, message: Message) -> None:
        """Refuse states that are not of this run's world: its state, a position, a reward and an
        observation (unless the state is it) per agent."""
        assert isinstance(message, State)
        n, spaces = self.cfg.agents, self.spaces
        arrays = {"positions": (message.positions, (n,)), "observation": (message.observation, (spaces.state,)),
                  "rewards": (message.rewards, (n,)),
                  "observations": (message.observations, None if spaces.shared else (n, spaces.observation))}
        for name, (a, shape) in arrays.items():
            if (a is None) != (shape is None) and not (name == "rewards" and message.t == 0):
                raise ProtocolError(f"state of episode {message.episode} step {message.t}: {name} "
                                    f"{'missing' if a is None else 'not of this world'}")
            got = a.shape[:1] if a is not None and name == "positions" else getattr(a, "shape", None)  # (positions: (N, ...))
            if a is not None and shape is not None and got != shape:
                raise ProtocolError(f"state of episode {message.episode} step {message.t}: {name} has shape "
                                    f"{list(a.shape)}, expected {list(shape)}")

    def check_trajectory(self, message: Message) -> None:
        """Refuse a trajectory that is not one episode of this agent in this run."""
        assert isinstance(message, AgentTrajectory)
        if self.cfg.batched():
            return self.check_round(message)
        n, steps, spaces = self.cfg.agents, len(message.actions), self.spaces
        shapes = {"states": (steps + 1, spaces.state), "positions": (steps + 1, n), "actions": (steps,), "rewards": (steps, n)}
        wrong = {
            k: list(getattr(message, k).shape) for k, shape in shapes.items() if getattr(message, k).shape[: len(shape)] != shape
        }
        own = message.observations  # (its own observation's values: of its own size in a world of unlike agents)
        if (own is None) != spaces.shared or (own is not None and own.shape != (steps + 1, spaces.of(self.id).observation)):
            wrong["observations"] = None if own is None else list(own.shape)
        if message.agent != self.id or not 1 <= steps <= self.cfg.steps or wrong:
            raise ProtocolError(f"trajectory of episode {message.episode} for agent {message.agent}: not {steps} steps of "
                                f"agent {self.id} among {n} (shapes {wrong or 'fine'})")

    def check_round(self, m: AgentTrajectory) -> None:
        """Refuse a trajectory that is not one round of this run's B copies for this agent."""
        cfg, spaces, own = self.cfg, self.spaces, self.spaces.of(self.id)  # (its own observation and actions)
        n, B, steps = cfg.agents, cfg.worlds, len(m.actions)
        action = (own.actions,) if own.continuous else ()
        shapes = {"states": (steps + 1, B, spaces.state), "actions": (steps, B, *action), "rewards": (steps, B, n),
                  "positions": (steps + 1, B, n), "lengths": (B,), "terminals": (B,),
                  "observations": None if spaces.shared else (steps + 1, B, own.observation)}
        wrong = {}
        for name, shape in shapes.items():
            a = getattr(m, name)
            if (a is None) != (shape is None) or (a is not None and a.shape[:len(shape)] != shape):
                wrong[name] = None if a is None else list(a.shape)
        kinds = {"lengths": "iu", "terminals": "b", "actions": "f" if own.continuous else "iu"}
        wrong |= {
            k: getattr(m, k).dtype.str for k, want in kinds.items() if k not in wrong and getattr(m, k).dtype.kind not in want
        }
        if not wrong and (m.lengths.min(initial=1) < 1 or m.lengths.max(initial=1) > steps):
            wrong["lengths"] = "outside 1..T"
        if not wrong and not own.continuous and len(m.actions) and (m.actions.min() < 0 or m.actions.max() >= own.actions):
            wrong["actions"] = f"outside 0..{own.actions - 1}"
        if m.agent != self.id or not 1 <= steps <= cfg.steps or wrong:
            raise ProtocolError(f"trajectory of round {m.episode} for agent {m.agent}: not {steps} steps of {B} copies for "
                                f"agent {self.id} among {n} ({wrong or 'fine'})")

    # ----------------------------------------------------------- checkpoints
    def save(self, episode: int) -> None:
        state = {"learner": self.learner.state_dict(), "round": self.round, "episode": episode}
        checkpoint.save(self.run_dir, self.bus.role, episode, "pt", lambda p: torch.save(state, p))

    def restore(self, episode: int) -> None:
        state = load_checkpoint(checkpoint.require(self.run_dir, self.bus.role, episode, "pt"))
        self.learner.load_state_dict(state["learner"])
        self.round = state["round"]

    def hello(self) -> Hello:
        return Hello(role="agent", agent=self.id, pid=os.getpid(), epoch=self.bus.epoch)

    # ------------------------------------------------------------- messages
    def exchange(self, own: Params | None, episode: int) -> dict[int, Params]:
        """One consensus round over the bus: publish (unless ``own`` is None: a silent agent),
        gather the neighbours' of the same round; with ``round_timeout``, go on with those that
        came within it."""
        bus, r, patience = self.bus, self.round, self.cfg.round_timeout
        sent = time.perf_counter()
        if own is not None:
            bus.send(bus.keys.params(self.id), Parameters(agent=self.id, episode=episode, round=r, params=own, epoch=bus.epoch))
        got = bus.gather(lambda m: isinstance(m, Parameters) and m.round == r, lambda m: m.agent, self.neighbours,
                         patience or self.timeout, f"parameters of consensus round {r} (episode {episode})",
                         partial=patience is not None)
        self.round_seconds.append(time.perf_counter() - sent)
        self.missing += len(self.neighbours) - len(got)
        if patience is not None:  # what comes after its round is over is of no use
            bus.discard(lambda m: isinstance(m, Parameters) and m.round <= r)
        self.round += 1
        return {j: got[j].params for j in sorted(got)}

    def phase(self, episode: int, phase: str, round_: int = 0) -> None:
        """Tell the coordinator what this agent is doing now (``swarm status`` shows it)."""
        bus = self.bus
        bus.send(bus.keys.report(self.id), Phase(epoch=bus.epoch, agent=self.id, episode=episode, phase=phase, round=round_))

    def trajectory(self, episode: int) -> Trajectory:
        """An environment rollout: send the environment this agent's actor, take its trajectory back."""
        learner, bus = self.learner, self.bus
        bus.send(bus.keys.actor(self.id), Actor(
            epoch=bus.epoch, agent=self.id, episode=episode, params=learner.actor_params(),
            epsilon=learner.exploration(episode), rng=RandomState(**rng_state(learner.rng))))
        start = time.perf_counter()
        # the environment gathers every agent's actor (each within --timeout), then plays the episode
        m = bus.take(lambda m: isinstance(m, AgentTrajectory) and m.episode == episode, 2 * self.timeout,
                     f"the environment's trajectory of episode {episode}")
        bus.times.add("wait_trajectory", time.perf_counter() - start)
        set_rng_state(learner.rng, m.rng.model_dump())  # as if it had drawn its actions itself
        if m.lengths is not None:
            return BatchTrajectory(m.states, m.positions, m.actions, m.rewards, m.lengths, m.terminals, m.observations)
        return Trajectory(m.states, m.positions, m.actions, m.rewards, m.terminated, m.observations)

    def state(self, episode: int, t: int) -> Observation:
        start = time.perf_counter()
        m = self.bus.take(lambda m: isinstance(m, State) and m.episode == episode and m.t == t, self.timeout,
                          f"the environment's state of episode {episode} step {t}")
        self.bus.times.add("wait_state", time.perf_counter() - start)
        return Observation(m.t, m.observation, m.positions, m.rewards, m.terminated, m.truncated, m.observations)

    # -------------------------------------------------------------- episodes
    def play(self, release: Release) -> None:
        """One episode: play it (an environment or a lockstep rollout), learn (with consensus rounds),
        checkpoint, report."""
        learner, bus, e = self.learner, self.bus, release.episode
        weights = metropolis_weights(self.cfg.agents, release.edges)
        learner.configure(release.behaviours, weights, release.aggregator)
        self.neighbours = frozenset(neighbours(weights, self.id))
        # phases of every consensus round, but on the step schedule (a round per step: its rollout is all)
        phases = not learner.learns_every_step()
        self.phase(e, "rollout")
        if release.rollout == "environment":
            episode = learn(learner, e, self.trajectory(e))
            self.phase(e, "training")
        else:
            episode = play(learner, e, self.state(e, 0))
        start = time.perf_counter()
        step = next(episode)
        bus.times.add("act" if isinstance(step, Act) else "learn", time.perf_counter() - start)
        try:
            while True:
                if isinstance(step, Act):
                    bus.send(bus.keys.action(self.id), Action.model_construct(  # (its own action: nothing to validate)
                        agent=self.id, episode=e, t=step.t, action=step.action, epoch=bus.epoch))
                    observed = self.state(e, step.t + 1)
                    if phases and observed.last:
                        self.phase(e, "training")
                    start = time.perf_counter()
                    step = episode.send(observed)
                    # choosing the next action, or (at a consensus round or the episode's end) learning
                    bus.times.add("act" if isinstance(step, Act) else "learn", time.perf_counter() - start)
                else:
                    if phases:
                        self.phase(e, "consensus", self.round)
                    received = self.exchange(step.params, e)
                    if phases:
                        self.phase(e, "training")
                    start = time.perf_counter()
                    step = episode.send(received)
                    bus.times.add("learn", time.perf_counter() - start)
        except StopIteration as done:
            outcome = done.value
        self.save(e + 1)
        bus.send(bus.keys.report(self.id), AgentReport(agent=self.id, episode=e, epoch=bus.epoch,
                                                       rejected=dict(bus.rejected), **outcome))
        self.phase(e, "done")
        log.info("episode %d: %d steps, objective %.2f, %s, %d consensus rounds", e, len(outcome["predicted_rewards"]),
                 outcome["objective"], learner.behaviour, outcome["consensus_rounds"])

    def run(self) -> None:
        cfg, bus = self.cfg, self.bus
        peers = {roles.ENV, *(roles.agent(j) for j in range(cfg.agents) if j != self.id)}
        join_run(bus, peers, self.hello, self.timeout)
        episode_loop(bus, self.first_episode, cfg.episodes, self.play, self.restore, self.hello, self.timeout)
        write_stats(self.run_dir, bus.role, {"consensus_round": latency_summary(self.round_seconds), "missing": self.missing,
                                             "step_breakdown": bus.times.summary(),
                                             "garbage_dropped": bus.garbage, "rejected": dict(bus.rejected)})


def parameter_spec(learner: Learner, schedule: str, share: str) -> dict:
    """What a neighbour's :class:`Parameters` may hold: the key set of each kind of consensus round
    (the networks the run shares, :func:`agent.sharing.rounds`) and every array's shape and dtype."""
    arrays = {k: (v.shape, v.dtype) for k, v in learner.shared_params(sharing.NETWORKS).items()}
    by_net = {p: frozenset(k for k in arrays if k.startswith(p + "/")) for p in sharing.NETWORKS}
    rounds = {frozenset().union(*(by_net[n] for n in names)) for names in sharing.rounds(share, schedule)}
    return {"arrays": arrays, "rounds": rounds}


def load_checkpoint(path: Path) -> dict:
    """An agent checkpoint, read as tensors, numbers and containers only (``weights_only``): a
    checkpoint file cannot run code when it is loaded, whoever wrote it."""
    try:
        return torch.load(path, weights_only=True)
    except Exception as exc:  # torch raises pickle.UnpicklingError, RuntimeError, EOFError, ...
        first = first_line(exc)
        raise checkpoint.CheckpointError(f"{path}: not a readable agent checkpoint ({type(exc).__name__}: {first})") from None


def serve(access: BusAccess, agent_id: int, state_dir: Path, join_timeout: float, parse) -> None:
    """Join the run as agent ``agent_id`` and play it to the end (``swarm agent``); ``parse`` reads
    the run's configuration from the coordinator's admission."""
    take_part(access, roles.agent(agent_id), join_timeout, parse,
              lambda bus, cfg, first: AgentShell(bus, cfg, agent_id, state_dir, first).run())
