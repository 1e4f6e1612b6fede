"""Team returns summarised: the mean with its 95 % Student-t interval (over episodes, or over
seeds as text), the normalised score (R - R_random) / (R_oracle - R_random) with a paired bootstrap interval, and what every
yardstick script does around them (seeding the global generators, printing and writing its figures)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from consensus_swarm.experiments.store.stats import Stat, t_quantile


def summary(returns: np.ndarray) -> dict:
    """Mean, standard deviation, 95 % Student-t interval of the mean and count of ``returns``."""
    r = np.asarray(returns, dtype=np.float64)
    n = len(r)
    mean = float(r.mean())
    std = float(r.std(ddof=1)) if n > 1 else float("nan")
    half = t_quantile(n - 1) * std / math.sqrt(n) if n > 1 else float("nan")
    return {"mean": mean, "std": std, "ci95": [mean - half, mean + half], "episodes": n}


def normalised(r: float, r_random: float, r_oracle: float) -> float:
    """(R - R_random) / (R_oracle - R_random)."""
    return float((r - r_random) / (r_oracle - r_random))


def bootstrap_normalised(still: np.ndarray, random: np.ndarray, oracle: np.ndarray, seed: int, draws: int = 2000) -> list[float]:
    """Paired bootstrap 95 % interval of the normalised score of ``still``'s returns (every policy
    meets the same initial configurations, episode by episode)."""
    rng = np.random.default_rng(seed)
    n = len(still)
    idx = rng.integers(0, n, size=(draws, n))
    s, r, o = still[idx].mean(1), random[idx].mean(1), oracle[idx].mean(1)
    v = (s - r) / (o - r)
    return [float(np.quantile(v, 0.025)), float(np.quantile(v, 0.975))]


def interval(values: list[float]) -> str:
    """``mean [low, high]``: the 95 % Student-t interval over the values (seeds)."""
    stat = Stat.of(values)
    hw = stat.half_width
    return f"{stat.mean:.3f}" + ("" if hw is None else f" [{stat.mean - hw:.3f}, {stat.mean + hw:.3f}]")


def seed_everything(seed: int) -> None:
    """numpy's and torch's global generators (what the scripted policies and the peer draw from)."""
    import torch

    np.random.seed(seed)
    torch.manual_seed(seed)


def finish(text: str, results: dict, path: Path | None) -> int:
    """Print a benchmark's figures, write them as JSON to ``path`` if given; the exit status."""
    print(text)
    if path:
        path.write_text(json.dumps(results, indent=2))
    return 0
