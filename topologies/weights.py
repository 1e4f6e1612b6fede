"""Degrees, Metropolis weights (eq. 7) and neighbourhoods of an undirected communication graph."""

from __future__ import annotations

from collections.abc import Iterable
from fractions import Fraction

import numpy as np


def degrees(n_agents: int, edges: Iterable[tuple[int, int]]) -> np.ndarray:
    """Degree of every vertex of the undirected graph."""
    d = np.zeros(n_agents, dtype=np.int64)
    for i, j in edges:
        d[i] += 1
        d[j] += 1
    return d


def metropolis_weights(n_agents: int, edges: Iterable[tuple[int, int]]) -> np.ndarray:
    """Eq. (7): ``w(i,j) = 1 / (1 + max(d_i, d_j))`` on every edge, ``w(i,i) = 1 - sum_k w(i,k)``.

    ``edges`` are undirected pairs of distinct vertices. The result is symmetric and doubly
    stochastic; on the complete graph every entry is ``1/N``.
    """
    edges = [(int(i), int(j)) for i, j in edges]
    d = degrees(n_agents, edges)
    w = np.zeros((n_agents, n_agents), dtype=np.float64)
    # The self weights in exact rational arithmetic, then rounded once: on the complete graph
    # w(i,i) is then the same float as w(i,j) (1 - 4 * 0.2 would be 0.19999999999999996), so
    # every agent applies the very same row and agents that average the same parameters agree
    # bit for bit.
    self_weight = [Fraction(1)] * n_agents
    for i, j in edges:
        share = Fraction(1, 1 + int(max(d[i], d[j])))
        w[i, j] = w[j, i] = float(share)
        self_weight[i] -= share
        self_weight[j] -= share
    w[np.diag_indices(n_agents)] = [float(x) for x in self_weight]
    return w


def neighbours(weights: np.ndarray, agent: int) -> list[int]:
    """The agents whose parameters ``agent`` receives: every ``j != agent`` with ``w(agent, j) > 0``."""
    return [j for j in range(weights.shape[0]) if j != agent and weights[agent, j] > 0]
