"""The agent's side of an episode, as one generator that every transport drives.

Two rollouts, one learning:

* :func:`play` (lockstep) yields :class:`Act` (this agent's action for step t; it is then sent
  the next :class:`~environment.driver.Observation`), then its consensus rounds;
* :func:`learn` (environment rollout: the environment has played the episode with this agent's
  actor, :mod:`environment.rollout`) starts from the agent's :class:`~environment.rollout.Trajectory`
  and yields its consensus rounds only.

A consensus round is a :class:`Publish` (the parameters it publishes; it is then sent its
neighbours' parameters of that round, ``{j: Params}``). Both return the fields of the agent's
:class:`~protocol.messages.AgentReport`. The in-process runner hands the messages over directly;
the agent process carries them over Zenoh. Both run exactly this code, so both give the same
numbers, and the consensus rounds of every agent line up by construction.
"""

from __future__ import annotations

from collections.abc import Generator
from dataclasses import dataclass

import numpy as np

from consensus_swarm.agent.base import Learner
from consensus_swarm.agent.consensus import Params
from consensus_swarm.agent.rounds import ConsensusRound
from consensus_swarm.environment.driver import Observation
from consensus_swarm.environment.rollout import Trajectory


@dataclass(frozen=True)
class Act:
    t: int
    action: int


@dataclass(frozen=True)
class Publish:
    params: Params


AgentEpisode = Generator["Act | Publish", "Observation | dict[int, Params]", dict]


def rounds(update: ConsensusRound) -> Generator[Publish, dict[int, Params], int]:
    """Drive one learner update: each parameter set it publishes goes out as :class:`Publish`, the
    neighbours' answer goes back in; returns the number of rounds."""
    count = 0
    try:
        own = next(update)
        while True:
            received = yield Publish(own)
            count += 1
            own = update.send(received)
    except StopIteration:
        return count


def play(learner: Learner, episode: int, first: Observation) -> AgentEpisode:
    """One episode of ``learner`` from the start observation ``first``: act in lockstep, learn
    (every step on the ``step`` schedule, after the episode on the ``episode`` schedule, with its
    consensus rounds), and return the report of the episode."""
    step_schedule = learner.learns_every_step()
    me = learner.id
    width = learner.spaces.of(me).observation if learner.spaces.unlike else None  # (rows padded: its own values)
    own = (lambda o: o.of(me)) if width is None or first.observations is None else (lambda o: o.of(me)[:width])
    states, seen, positions, rewards, actions, predicted = [first.observation], [own(first)], [first.positions], [], [], []
    obs, count = first, 0
    learner.start_episode()
    while True:
        learner.note_entropy(own(obs))
        a = learner.act(own(obs), episode)
        nxt = yield Act(obs.t, a)
        if step_schedule:
            count += yield from rounds(learner.step_update(obs.observation, a, nxt.rewards, nxt.positions,
                                                           nxt.observation, nxt.terminated, own=own(obs)))
            predicted.append(learner.predicted_reward)
        states.append(nxt.observation)
        seen.append(own(nxt))
        positions.append(nxt.positions)
        rewards.append(nxt.rewards)
        actions.append(a)
        obs = nxt
        if nxt.last:
            break
    trajectory = Trajectory(np.stack(states), np.stack(positions), np.array(actions, dtype=np.int64),
                            np.stack(rewards).astype(np.float64), obs.terminated,
                            None if first.observations is None else np.stack(seen))
    if step_schedule:
        return report(learner, trajectory, np.asarray(predicted, dtype=np.float64), count)
    return (yield from train(learner, episode, trajectory))


def learn(learner: Learner, episode: int, trajectory: Trajectory) -> AgentEpisode:
    """One episode of ``learner`` (episode schedule) that the environment has played with its actor:
    the diagnostics of the states it visited, its update with its consensus rounds, its report."""
    learner.start_episode()
    learner.note_rollout(trajectory)
    return (yield from train(learner, episode, trajectory))


def train(learner: Learner, episode: int, trajectory: Trajectory) -> Generator[Publish, dict[int, Params], dict]:
    """The learner's update on ``trajectory`` (the episode schedule's steps 1-7, or ppo's round; two
    consensus rounds either way), then the report."""
    count = yield from rounds(learner.update(episode, trajectory))
    return report(learner, trajectory, learner.predicted_rewards, count)


def report(learner: Learner, trajectory: Trajectory, predicted: np.ndarray, rounds_played: int) -> dict:
    """The fields of the agent's report of the episode."""
    return {**learner.outcome(trajectory.positions[1:], trajectory.rewards),
            "predicted_rewards": np.asarray(predicted, dtype=np.float64), "consensus_rounds": rounds_played}
