"""Per-run measures: one number per run (so one value per seed of a configuration).

Reward measures are the paper's (average over the episodes of the cumulative reward per episode);
the others do not depend on the reward's scale (distance to the consensus cell, time on it, when
the agents first stood on it together) or measure consensus itself (consensus.csv). ``agents``
selects whose values are averaged (None: every agent).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from consensus_swarm.agent.consensus import SHARED_NETS
from consensus_swarm.coordinator.results import TRAINING_MEASURES
from consensus_swarm.experiments.store.data import RunData

Measure = Callable[[RunData], float]


def _cols(run: RunData, agents: Sequence[int] | None) -> list[int]:
    return list(range(run.config.agents)) if agents is None else list(agents)


def reward(agents: Sequence[int] | None = None) -> Measure:
    """Average over episodes of the mean cumulative reward of ``agents`` (the team's: every agent)."""
    return lambda run: float(run.rewards[:, _cols(run, agents)].mean())


def normalised_reward(agents: Sequence[int] | None = None) -> Measure:
    """The same after eq. (35) on each agent's per-episode vector (Tables III/IV)."""
    return lambda run: float(run.normalised_rewards()[:, _cols(run, agents)].mean())


def objective(agents: Sequence[int]) -> Measure:
    """Average cumulative reward of the objective the agents learned from (an adversary's own)."""
    return lambda run: float(run.objective[:, list(agents)].mean())


def final_distance(agents: Sequence[int] | None = None, last_quarter: bool = True) -> Measure:
    """Mean Manhattan distance to the consensus cell at episode end (over the last quarter of the episodes)."""
    def measure(run: RunData) -> float:
        rows = run.last_quarter() if last_quarter else slice(None)
        return float(run.final_distance[rows][:, _cols(run, agents)].mean())
    return measure


def time_on_target(agents: Sequence[int] | None = None, last_quarter: bool = True) -> Measure:
    """Mean fraction of the steps spent on the consensus cell."""
    def measure(run: RunData) -> float:
        rows = run.last_quarter() if last_quarter else slice(None)
        return float(run.time_on_target[rows][:, _cols(run, agents)].mean())
    return measure


def episode_length(run: RunData) -> float:
    return float(run.steps.mean())


def first_all_on_target(run: RunData) -> float:
    """1-based number of the first episode in which every agent stood on the cell at one step (NaN: never)."""
    hit = np.flatnonzero(~np.isnan(run.together))
    return float(hit[0] + 1) if len(hit) else float("nan")


def episodes_all_on_target(run: RunData) -> float:
    return float((~np.isnan(run.together)).sum())


def steps_to_all_on_target(run: RunData) -> float:
    """Mean first step with every agent on the cell, over the last quarter's episodes where it happened."""
    t = run.together[run.last_quarter()]
    t = t[~np.isnan(t)]
    return float(t.mean()) if len(t) else float("nan")


def disagreement(net: str, agents: Sequence[int] | None = None) -> Measure:
    """Mean L2 distance of the agents' ``net`` from the cooperative agents' mean, last quarter."""
    n = SHARED_NETS.index(net)

    def measure(run: RunData) -> float:
        values = run.disagreement[run.last_quarter()][:, _cols(run, agents), n]
        return float(np.nanmean(values)) if np.isfinite(values).any() else float("nan")
    return measure


def distance_to_malicious(net: str, agents: Sequence[int]) -> Measure:
    """Mean L2 distance of the agents' ``net`` to the malicious agent's published one, last quarter."""
    n = SHARED_NETS.index(net)

    def measure(run: RunData) -> float:
        values = run.to_malicious[run.last_quarter()][:, list(agents), n]
        return float(np.nanmean(values)) if np.isfinite(values).any() else float("nan")
    return measure


def detection_delay(run: RunData) -> float:
    """1-based episode in which a cooperative agent first suspected a malicious agent (NaN: never)."""
    times = [e for j, e in run.first_suspected.items() if j in run.malicious]
    return float(min(times) + 1) if times else float("nan")


def false_positives(run: RunData) -> float:
    """How many agents that were never malicious a cooperative agent suspected."""
    return float(sum(1 for j in run.first_suspected if j not in run.malicious))


def wall_time(run: RunData) -> float:
    return float(run.summary.get("wall_time_seconds", float("nan")))


def per_episode(run: RunData, field: str, agents: Sequence[int] | None = None, net: str | None = None) -> np.ndarray:
    """A per-episode curve (E,) of one field, averaged over ``agents`` (for consensus fields, of one
    net; for ``training``, of the measure named by ``net``)."""
    if field in ("disagreement", "to_malicious", "training"):
        index = TRAINING_MEASURES.index(net) if field == "training" else SHARED_NETS.index(net or "critic")
        values = getattr(run, field)[:, _cols(run, agents), index]
        out = np.full(len(values), np.nan)
        known = np.isfinite(values).any(axis=1)
        out[known] = np.nanmean(values[known], axis=1)
        return out
    return getattr(run, field)[:, _cols(run, agents)].mean(axis=1)


def late_reward(agents: Sequence[int] | None = None) -> Measure:
    """Mean cumulative reward per episode of ``agents`` over the last quarter of the episodes:
    the reward once the agents have learned (the run goes on well past its plateau)."""
    return lambda run: float(run.rewards[run.last_quarter()][:, _cols(run, agents)].mean())


def world_measure(name: str, agents: Sequence[int] | None = None, last_quarter: bool = True) -> Measure:
    """Mean of one of the world's own measures (episodes.csv's column ``name``), last quarter."""
    def measure(run: RunData) -> float:
        values = run.measure(name)[run.last_quarter() if last_quarter else slice(None)][:, _cols(run, agents)]
        return float(np.nanmean(values)) if np.isfinite(values).any() else float("nan")
    return measure


def mean_curve(runs, agents: Sequence[int] | None = None) -> np.ndarray:
    """The per-episode reward of ``agents`` (every agent: the team's), averaged over the runs (seeds)."""
    e = min(r.episodes for r in runs)
    return np.mean([r.rewards[:e][:, _cols(r, agents)].mean(axis=1) for r in runs], axis=0)


def plateau(curve: np.ndarray, window: int = 5, tolerance: float = 0.05) -> int | None:
    """The (1-based) episode from which a learning curve has reached its plateau: the first whose
    rolling mean over ``window`` episodes comes within ``tolerance`` of the whole rise of the
    curve's final level (the mean of its last quarter), the rise measured from its first
    ``window`` episodes. None for a curve too short or that never gets there."""
    curve = np.asarray(curve, dtype=np.float64)
    if len(curve) < 2 * window:
        return None
    final = curve[len(curve) - max(len(curve) // 4, 1):].mean()
    start = curve[:window].mean()
    bar = final - tolerance * abs(final - start) if final >= start else final + tolerance * abs(final - start)
    rolling = np.convolve(curve, np.ones(window) / window, mode="valid")
    hit = np.flatnonzero(rolling >= bar) if final >= start else np.flatnonzero(rolling <= bar)
    return int(hit[0]) + 1 if len(hit) else None
