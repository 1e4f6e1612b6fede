"""One episode's results, assembled the same way whichever transport played it.

The in-process runner and the swarm's coordinator both hold, after an episode, what the world
recorded (positions, actions, rewards) and one :class:`~protocol.messages.AgentReport` per agent;
:func:`episode_result` turns them into the rows of ``episodes.csv``, the trajectory arrays and the
rows of ``consensus.csv``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from consensus_swarm.agent.consensus import consensus_measures
from consensus_swarm.config import Change
from consensus_swarm.environment.metrics import episode_rows
from consensus_swarm.protocol.messages import AgentReport

TRAINING_MEASURES = ("reward_loss", "critic_loss", "actor_loss", "entropy")


@dataclass
class EpisodeResult:
    rows: list[dict]  # episodes.csv, one per agent
    trajectory: dict[str, np.ndarray]  # positions, actions, rewards, predicted_rewards
    consensus: list[dict]  # consensus.csv, one per agent and shared network
    training: list[dict] = field(default_factory=list)  # training.csv, one per agent
    suspicion: list[dict] = field(default_factory=list)  # suspicion.csv, one per agent and neighbour it scored

    @property
    def episode(self) -> int:
        return self.rows[0]["episode"]


def episode_result(
    cfg, episode: int, positions: np.ndarray, actions: np.ndarray, rewards: np.ndarray, terminated: bool,
    topology: str, aggregator: str, reports: list[AgentReport], measures: dict[str, list], scenery: np.ndarray | None = None,
) -> EpisodeResult:
    behaviours = [r.behaviour for r in reports]
    rows = episode_rows(episode, rewards, terminated, behaviours, topology, [r.objective for r in reports], measures)
    for row in rows:
        row["aggregator"] = aggregator
    predicted = np.stack([r.predicted_rewards for r in reports], axis=1)
    trajectory = {"positions": positions, "actions": actions, "rewards": rewards, "predicted_rewards": predicted}
    if scenery is not None:
        trajectory["scenery"] = scenery
    consensus = consensus_measures(behaviours, {r.agent: r.params for r in reports}, {r.agent: r.published for r in reports})
    for row in consensus:
        row["episode"] = episode
        row["missing"] = reports[row["agent"]].missing
    training = [{"episode": episode, "agent": r.agent, "behaviour": r.behaviour,
                 **{k: r.training.get(k) for k in TRAINING_MEASURES}} for r in reports]
    suspicion = [{"episode": episode, "agent": r.agent, **row} for r in reports for row in r.suspicion]
    return EpisodeResult(rows, trajectory, consensus, training, suspicion)


def after_episode(cfg, plan, result: EpisodeResult, reports: list[AgentReport]) -> list[dict]:
    """What the agents' detection means for the run, the same on both transports: one ``suspect``
    event per agent a cooperative agent began to suspect in this episode and, with ``isolate``,
    the isolation of each suspect from the next episode on (or why it cannot be isolated)."""
    events = []
    e = result.episode
    for r in reports:
        for j in r.suspects:
            events.append({"event": "suspect", "episode": e, "observer": r.agent, "process": f"agent/{j}"})
            if not cfg.isolate:
                continue
            if any(c.isolate == j for c in plan.pending) or j in plan.isolated:
                continue
            why = plan.can_isolate(j)
            if why is None:
                plan.schedule(Change(episode=e + 1, isolate=j), cfg.agents)
                events.append({"event": "isolate", "episode": e + 1, "process": f"agent/{j}"})
            else:
                events.append({"event": "isolate-refused", "episode": e + 1, "process": f"agent/{j}", "reason": why})
    return events
