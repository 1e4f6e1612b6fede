"""Optional TensorBoard event files of a run (``swarm run --tensorboard DIR``; the ``tensorboard``
extra installs tensorboardX). One scalar per episode and measure, namespaced as CleanRL and
Stable-Baselines3 users expect: ``charts/``, ``losses/``, ``consensus/``, ``measures/``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from consensus_swarm.coordinator.results import TRAINING_MEASURES, EpisodeResult


class TensorBoardError(RuntimeError):
    """TensorBoard output was asked for but cannot be written; the message says how to fix it."""


def _mean(values) -> float | None:
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


class TensorBoardLog:
    def __init__(self, directory: Path, run_name: str) -> None:
        try:
            from tensorboardX import SummaryWriter
        except ImportError:
            raise TensorBoardError("--tensorboard: tensorboardX is not installed; pip install -e '.[tensorboard]'") from None
        self.writer = SummaryWriter(logdir=str(Path(directory) / run_name))

    def episode(self, result: EpisodeResult) -> None:
        e, rows = result.episode, result.rows
        coop = [r for r in rows if r["behaviour"] == "cooperative"]
        scalars = {
            "charts/team_reward": _mean(r["reward"] for r in rows),
            "charts/cooperative_reward": _mean(r["reward"] for r in coop),
            "charts/entropy": _mean(t["entropy"] for t in result.training),
            "measures/final_distance": _mean(r["final_distance"] for r in rows),
            "measures/time_on_target": _mean(r["time_on_target"] for r in rows),
            **{f"agent_{r['agent']}/reward": r["reward"] for r in rows},
            **{f"losses/{k}": _mean(t[k] for t in result.training) for k in TRAINING_MEASURES if k != "entropy"},
        }
        for net in ("critic", "reward"):
            mine = [c for c in result.consensus if c["net"] == net]
            scalars[f"consensus/disagreement_{net}"] = _mean(c["disagreement"] for c in mine)
            scalars[f"consensus/distance_to_malicious_{net}"] = _mean(c["distance_to_malicious"] for c in mine)
        for tag, value in scalars.items():
            if value is not None:
                self.writer.add_scalar(tag, value, e)
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()
