"""The agent's side of an episode, as one generator that every transport drives.

:func:`play` yields :class:`Act` (this agent's action for step t; it is then sent the next
:class:`~environment.driver.Observation`) or :class:`Publish` (the parameters it publishes in a
consensus round; it is then sent its neighbours' parameters of that round, ``{j: Params}``), and
returns the fields of its :class:`~protocol.messages.AgentReport`. The in-process runner hands the
messages over directly; the agent process carries them over Zenoh. Both run exactly this code, so
both give the same numbers, and the consensus rounds of every agent line up by construction.
"""

from __future__ import annotations

from collections.abc import Generator
from dataclasses import dataclass

import numpy as np

from agent.consensus import Params
from agent.learner import ConsensusRound, Learner
from environment.driver import Observation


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
    step_schedule = learner.cfg.schedule == "step"
    states, positions, rewards, actions, predicted = [first.observation], [first.positions], [], [], []
    obs, count = first, 0
    learner.start_episode()
    while True:
        learner.note_entropy(obs.observation)
        a = learner.act(obs.observation, episode)
        nxt = yield Act(obs.t, a)
        if step_schedule:
            count += yield from rounds(learner.step_update(obs.observation, a, nxt.rewards, nxt.positions,
                                                           nxt.observation, nxt.terminated))
            predicted.append(learner.predicted_reward)
        states.append(nxt.observation)
        positions.append(nxt.positions)
        rewards.append(nxt.rewards)
        actions.append(a)
        obs = nxt
        if nxt.last:
            break
    cells, all_rewards = np.stack(positions), np.stack(rewards).astype(np.float64)
    if not step_schedule:
        count += yield from rounds(learner.episode_update(episode, np.stack(states), cells,
                                                          np.array(actions, dtype=np.int64), all_rewards))
        predicted = learner.predicted_rewards
    return {**learner.outcome(cells[1:], all_rewards), "predicted_rewards": np.asarray(predicted, dtype=np.float64),
            "consensus_rounds": count}
