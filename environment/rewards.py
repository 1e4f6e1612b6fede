"""Immediate reward functions of the paper, eqs. (8)-(12), plus the true Chebyshev reward.

Every function takes the absolute row and column offsets ``|dx|`` and ``|dy|`` of each agent to
the consensus cell (arrays of shape ``(N,)``, any float dtype) and returns the immediate reward of
each agent, vectorised over agents.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import numpy as np

RewardFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


def manhattan(dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """Eq. (8): ``-|dx| - |dy|``."""
    return -(dx + dy)


def euclidean(dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """Eq. (9): ``-(|dx|^2 + |dy|^2)^(1/2)``."""
    return -np.sqrt(dx**2 + dy**2)


def n_norm(dx: np.ndarray, dy: np.ndarray, n: float = 5.0) -> np.ndarray:
    """Eq. (10): ``-(|dx|^n + |dy|^n)^(1/n)`` with ``n >= 3``."""
    if n < 3:
        raise ValueError(f"n-norm reward needs n >= 3 (eq. 10), got {n=}")
    return -((dx**n + dy**n) ** (1.0 / n))


def chebyshev(dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """Eq. (11) exactly as printed: ``max(-|dx|, -|dy|)``, which is ``-min(|dx|, |dy|)``.

    It is 0 whenever the agent shares a row or a column with the consensus cell; the true
    Chebyshev reward is :func:`chebyshev_true`.
    """
    return np.maximum(-dx, -dy)


def chebyshev_true(dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """The true Chebyshev distance as a reward: ``-max(|dx|, |dy|)``."""
    return -np.maximum(dx, dy)


def combined(dx: np.ndarray, dy: np.ndarray, n: float = 5.0) -> np.ndarray:
    """Eq. (12): the pointwise max of (8), (9), (10) and (11) as printed.

    Since (11) as printed is the largest of the four at every point, this equals (11).
    """
    return np.maximum.reduce(
        [manhattan(dx, dy), euclidean(dx, dy), n_norm(dx, dy, n), chebyshev(dx, dy)]
    )


REWARDS: dict[str, Callable[..., np.ndarray]] = {
    "manhattan": manhattan,
    "euclidean": euclidean,
    "n-norm": n_norm,
    "chebyshev": chebyshev,
    "chebyshev-true": chebyshev_true,
    "combined": combined,
}
"""Registry of immediate rewards by the name used in configs and on the CLI."""

_TAKES_N = {"n-norm", "combined"}


def make_reward(name: str, n: float = 5.0) -> RewardFn:
    """The reward function registered as ``name``, with the n-norm's ``n`` bound where it applies."""
    try:
        fn = REWARDS[name]
    except KeyError:
        raise ValueError(f"unknown reward {name!r}; choose one of {', '.join(REWARDS)}") from None
    if name in _TAKES_N:
        if n < 3:
            raise ValueError(f"n-norm reward needs n >= 3 (eq. 10), got {n=}")
        return partial(fn, n=float(n))
    return fn
