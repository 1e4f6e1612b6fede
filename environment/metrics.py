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


def episode_metrics(record: EpisodeRecord, target: int, grid_size: int) -> list[dict]:
    """Per agent: cumulative reward, episode length, final Manhattan distance, fraction of steps on target.

    The fraction counts the post-move positions s_1..s_T that stand on the consensus cell.
    """
    positions, _, rewards = record.arrays()
    final = manhattan_distance(positions[-1], target, grid_size)
    on_target = (positions[1:] == target).mean(axis=0) if record.length else np.zeros(positions.shape[1])
    return [
        {
            "episode": record.episode,
            "agent": i,
            "reward": float(rewards[:, i].sum()),
            "steps": record.length,
            "terminated": record.terminated,
            "final_distance": int(final[i]),
            "time_on_target": float(on_target[i]),
        }
        for i in range(positions.shape[1])
    ]
