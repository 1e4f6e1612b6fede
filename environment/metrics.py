"""What one episode leaves behind, and the reward-independent measures computed from it.

Whoever owns the world (the in-process runner or the environment process) fills an
:class:`EpisodeRecord` step by step and turns it into one metrics row per agent.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from environment.grid import manhattan_distance


@dataclass
class EpisodeRecord:
    """Positions s_0..s_T (cell indices), actions a_0..a_{T-1} and rewards r_1..r_T of all agents."""

    episode: int
    positions: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    rewards: list[np.ndarray] = field(default_factory=list)
    terminated: bool = False

    @property
    def length(self) -> int:
        return len(self.actions)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``positions`` (T+1, N) int64, ``actions`` (T, N) int64, ``rewards`` (T, N) float64."""
        return (
            np.stack(self.positions).astype(np.int64),
            np.stack(self.actions).astype(np.int64),
            np.stack(self.rewards).astype(np.float64),
        )


def episode_metrics(
    episode: int, positions: np.ndarray, rewards: np.ndarray, terminated: bool, target: int, grid_size: int
) -> list[dict]:
    """Per agent: cumulative reward, episode length, final Manhattan distance, fraction of steps on
    target, and the first step at which every agent stood on it.

    ``positions`` (T+1, N) and ``rewards`` (T, N) as in :meth:`EpisodeRecord.arrays`. The fraction
    counts the post-move positions s_1..s_T that stand on the consensus cell; ``all_on_target_step``
    is the first t in 1..T with every agent on it (None if none: the start cells are distinct).
    """
    length = len(rewards)
    final = manhattan_distance(positions[-1], target, grid_size)
    on_target = (positions[1:] == target).mean(axis=0) if length else np.zeros(positions.shape[1])
    together = np.flatnonzero((positions[1:] == target).all(axis=1))
    all_on_target_step = int(together[0]) + 1 if len(together) else None
    return [
        {
            "episode": episode,
            "agent": i,
            "reward": float(rewards[:, i].sum()),
            "steps": length,
            "terminated": terminated,
            "final_distance": int(final[i]),
            "time_on_target": float(on_target[i]),
            "all_on_target_step": all_on_target_step,
        }
        for i in range(positions.shape[1])
    ]


def episode_rows(
    cfg, episode: int, positions: np.ndarray, rewards: np.ndarray, terminated: bool, behaviours: list[str], topology: str,
    objectives: list[float],
) -> list[dict]:
    """The rows of ``episodes.csv`` for one episode of the run configured by ``cfg``.

    ``objectives``: each agent's cumulative reward of the objective it learns from (its own
    immediate reward but for the adversarial kind, see :mod:`agent.behaviours`)."""
    rows = episode_metrics(episode, positions, rewards, terminated, cfg.grid_size**2 - 1, cfg.grid_size)
    for row in rows:
        row["behaviour"] = behaviours[row["agent"]]
        row["topology"] = topology
        row["objective"] = objectives[row["agent"]]
    return rows
