"""Detecting a malicious neighbour from the parameters it publishes.

At every consensus round an agent scores each neighbour j it received from: the L2 distance of
j's parameters from the coordinate-wise median of the others it holds (its own and the other
neighbours'), divided by the median of the same distance over everyone it holds (its own
included). The score is therefore free of the parameters' scale and of the number of
neighbours: about 1 for a neighbour as far from the rest as anyone is, much more for one far
from everyone. A neighbour whose score stays above ``threshold`` for ``rounds`` consecutive
rounds is suspected.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from consensus_swarm.agent.consensus import Params

HUGE = 1e9  # the score of a neighbour apart from others that all agree exactly


@dataclass(frozen=True)
class Detection:
    threshold: float = 3.0  # a score above this is suspicious
    rounds: int = 5  # ... for this many consecutive rounds: suspected
    enabled: bool = True


def _flat(params: Params, names: list[str]) -> np.ndarray:
    return np.concatenate([params[n].astype(np.float64).ravel() for n in names])


def _medians_of_the_others(values: np.ndarray) -> np.ndarray:
    """Row k: the coordinate-wise median of every row but k (from one sort per coordinate: the
    others' sorted values are the coordinate's sorted values without row k's rank)."""
    n, d = values.shape
    order = np.argsort(values, axis=0, kind="stable")
    ordered = np.take_along_axis(values, order, axis=0)
    rank = np.empty_like(order)
    rank[order, np.arange(d)] = np.arange(n)[:, None]  # rank[k, c]: where row k sits in coordinate c
    m = n - 1
    out = np.empty_like(values)
    for k in range(n):  # the q-th smallest of the others is ordered[q] below row k's rank, else ordered[q + 1]
        pick = lambda q: np.where(q < rank[k], ordered[q], ordered[q + 1])  # noqa: E731
        out[k] = pick(m // 2) if m % 2 else (pick(m // 2 - 1) + pick(m // 2)) / 2
    return out


def scores(own: Params, received: Mapping[int, Params]) -> dict[int, float]:
    """This round's score of every neighbour in ``received`` (needs two neighbours or more: with
    one, there is no "rest" to compare it with, and every score is 0)."""
    if len(received) < 2:
        return {j: 0.0 for j in received}
    names = sorted(own)
    ids = sorted(received)
    values = np.vstack([_flat(own, names)] + [_flat(received[j], names) for j in ids])  # row 0: own
    distance = np.linalg.norm(values - _medians_of_the_others(values), axis=1)
    scale = float(np.median(distance))
    out = {}
    for k, j in enumerate(ids, start=1):
        if scale > 0:
            out[j] = float(distance[k] / scale)
        else:
            out[j] = 0.0 if distance[k] == 0 else HUGE
    return out


@dataclass
class Suspicion:
    """One agent's running account of its neighbours: consecutive rounds over the threshold, the
    episode's scores, and whom it has suspected."""

    detection: Detection = field(default_factory=Detection)
    streak: dict[int, int] = field(default_factory=dict)
    suspected: set[int] = field(default_factory=set)
    episode_scores: dict[int, list[float]] = field(default_factory=dict)
    newly: list[int] = field(default_factory=list)

    def start_episode(self) -> None:
        self.episode_scores = {}
        self.newly = []

    def observe(self, round_scores: Mapping[int, float]) -> None:
        for j, score in sorted(round_scores.items()):
            self.episode_scores.setdefault(j, []).append(score)
            self.streak[j] = self.streak.get(j, 0) + 1 if score > self.detection.threshold else 0
            if self.streak[j] >= self.detection.rounds and j not in self.suspected:
                self.suspected.add(j)
                self.newly.append(j)

    def report(self) -> list[dict]:
        """Per neighbour scored this episode: mean and largest score, rounds over the threshold,
        the streak at the episode's end, and whether it is suspected."""
        return [{"neighbour": j, "suspicion": float(np.mean(s)), "max_suspicion": float(np.max(s)),
                 "rounds_over": int(sum(x > self.detection.threshold for x in s)), "streak": self.streak.get(j, 0),
                 "suspected": j in self.suspected}
                for j, s in sorted(self.episode_scores.items())]

    def state(self) -> dict:
        return {"streak": dict(self.streak), "suspected": sorted(self.suspected)}

    def load(self, state: dict) -> None:
        self.streak = {int(k): int(v) for k, v in state["streak"].items()}
        self.suspected = set(state["suspected"])
