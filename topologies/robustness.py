"""How many adversaries a graph tolerates: r-robustness (LeBlanc et al. 2013) and ``max_trim``.

A graph is *r-robust* if for every pair of disjoint nonempty sets of agents S1, S2, at least one
of them holds an agent with at least r neighbours outside its set. W-MSR with parameter H reaches
consensus among the cooperative agents despite up to H adversaries in every neighbourhood when
the graph is (2H+1)-robust (the sufficient condition of LeBlanc et al., Theorem 2 for the
H-local model). ``max_trim`` is the largest such H.

The check is exact and exponential (every pair of disjoint subsets: 3^N), so it is run for graphs
of at most :data:`EXACT_UP_TO` agents; above that only the necessary condition, a minimum degree
of at least 2H+1, gives the upper bound ``floor((min degree - 1) / 2)``.
"""

from __future__ import annotations

import itertools

import numpy as np

EXACT_UP_TO = 10


def _labelings(n: int) -> np.ndarray:
    """Every assignment of agents to S1 (1), S2 (2) or neither (0) with both sets nonempty and the
    lowest labelled agent in S1 (the pair is unordered), as an (L, n) array."""
    grid = np.array(list(itertools.product((0, 1, 2), repeat=n)), dtype=np.int8).reshape(-1, n)
    labelled = grid != 0
    first = np.where(labelled.any(axis=1), labelled.argmax(axis=1), 0)
    keep = labelled.any(axis=1) & (grid[np.arange(len(grid)), first] == 1) & (grid == 2).any(axis=1)
    return grid[keep]


def is_robust(n: int, edges, r: int) -> bool:
    """Exact r-robustness of the graph on agents 0..n-1: for every pair of disjoint nonempty sets,
    one holds an agent with at least r neighbours outside it."""
    if r <= 0:
        return True
    adjacency = np.zeros((n, n), dtype=np.int64)
    for i, j in edges:
        adjacency[i, j] = adjacency[j, i] = 1
    if adjacency.sum(axis=1).min() < r:
        return False
    labels = _labelings(n)

    def reachable(members: np.ndarray) -> np.ndarray:
        outside = (~members).astype(np.int64) @ adjacency  # per labelling and agent: neighbours outside the set
        return ((outside >= r) & members).any(axis=1)

    return bool((reachable(labels == 1) | reachable(labels == 2)).all())


def max_trim(n: int, edges) -> tuple[int | None, int]:
    """(the largest H for which the graph is (2H+1)-robust, or None above :data:`EXACT_UP_TO`
    agents; and the upper bound floor((min degree - 1) / 2) from the degrees)."""
    degrees = np.zeros(n, dtype=np.int64)
    for i, j in edges:
        degrees[i] += 1
        degrees[j] += 1
    bound = max(int((degrees.min() - 1) // 2), 0) if n else 0
    if n > EXACT_UP_TO:
        return None, bound
    h = 0
    while h + 1 <= bound and is_robust(n, edges, 2 * (h + 1) + 1):
        h += 1
    return h, bound
