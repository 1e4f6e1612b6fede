"""What one episode leaves behind, and its rows of ``episodes.csv``.

Whoever owns the world (the in-process runner or the environment process) fills an
:class:`EpisodeRecord` step by step, with the world's own measures of the episode at its end;
:func:`episode_rows` turns it into one row per agent: the reward, the length, and the world's
measures (the grid's reward-independent ones: :data:`environment.grid.GRID_MEASURES`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class EpisodeRecord:
    """Positions s_0..s_T, actions a_0..a_{T-1} and rewards r_1..r_T of all agents; the world's
    measures of the episode; what else its pictures show (MPE's landmarks)."""

    episode: int
    positions: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    rewards: list[np.ndarray] = field(default_factory=list)
    terminated: bool = False
    measures: dict[str, list] = field(default_factory=dict)
    scenery: np.ndarray | None = None

    @property
    def length(self) -> int:
        return len(self.actions)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``positions`` (T+1, N, ...) in the world's dtype (int64 cells on the grid), ``actions``
        (T, N) int64, ``rewards`` (T, N) float64."""
        return (
            np.stack(self.positions),
            np.stack(self.actions).astype(np.int64),
            np.stack(self.rewards).astype(np.float64),
        )


def episode_rows(
    episode: int, rewards: np.ndarray, terminated: bool, behaviours: list[str], topology: str, objectives: list[float],
    measures: dict[str, list],
) -> list[dict]:
    """The rows of ``episodes.csv`` for one episode: per agent its cumulative reward, the
    episode's length and whether it ended early, its behaviour, the graph, the cumulative reward
    of the objective it learned from (its own immediate reward but for the adversarial kind, see
    :mod:`agent.behaviours`) and the world's ``measures`` (name -> a value per agent)."""
    return [
        {"episode": episode, "agent": i, "reward": float(rewards[:, i].sum()), "steps": len(rewards), "terminated": terminated,
         **{name: values[i] for name, values in measures.items()},
         "behaviour": behaviours[i], "topology": topology, "objective": objectives[i]}
        for i in range(len(behaviours))
    ]
