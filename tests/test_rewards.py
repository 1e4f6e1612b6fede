"""The immediate rewards (8)-(12) of the paper and the true Chebyshev reward, against their equations.

The reference values are written here independently of ``environment.rewards``: scalar Python
math, one point at a time, from the equations as printed in the paper (docs/algorithm.md,
"Immediate rewards").
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from consensus_swarm.environment.rewards import (
    REWARDS,
    chebyshev,
    chebyshev_true,
    combined,
    euclidean,
    make_reward,
    manhattan,
    n_norm,
)

GRID = 6
TARGET_ROW, TARGET_COL = 5, 5  # cell 35, the consensus position x_des


def cell_offsets() -> tuple[np.ndarray, np.ndarray]:
    """|dx|, |dy| of all 36 cells of the 6x6 grid to cell 35, decoded by hand (row = s // 6)."""
    dx = np.array([abs(s // GRID - TARGET_ROW) for s in range(GRID * GRID)], dtype=np.float64)
    dy = np.array([abs(s % GRID - TARGET_COL) for s in range(GRID * GRID)], dtype=np.float64)
    return dx, dy


def float_offsets() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(20240611)
    dx = rng.uniform(0.0, 12.0, size=500)
    dy = rng.uniform(0.0, 12.0, size=500)
    # include exact zeros on either axis and both, where (11) as printed is 0
    dx[:20] = 0.0
    dy[20:40] = 0.0
    dx[40:45] = dy[40:45] = 0.0
    return dx, dy


POINTS = {"grid-cells": cell_offsets(), "random-floats": float_offsets()}


# The equations, one point at a time.
def eq8(dx, dy):
    return -(abs(dx) + abs(dy))


def eq9(dx, dy):
    return -math.sqrt(abs(dx) ** 2 + abs(dy) ** 2)


def eq10(dx, dy, n):
    return -((abs(dx) ** n + abs(dy) ** n) ** (1.0 / n))


def eq11_as_printed(dx, dy):
    return max(-abs(dx), -abs(dy))


def true_chebyshev(dx, dy):
    return -max(abs(dx), abs(dy))


def eq12(dx, dy, n):
    return max(eq8(dx, dy), eq9(dx, dy), eq10(dx, dy, n), eq11_as_printed(dx, dy))


def pointwise(fn, dx, dy, **kw) -> np.ndarray:
    return np.array([fn(float(a), float(b), **kw) for a, b in zip(dx, dy)])


CASES = [
    ("manhattan", manhattan, eq8),
    ("euclidean", euclidean, eq9),
    ("n-norm n=3", lambda dx, dy: n_norm(dx, dy, 3), lambda a, b: eq10(a, b, 3)),
    ("n-norm n=5", lambda dx, dy: n_norm(dx, dy, 5), lambda a, b: eq10(a, b, 5)),
    ("n-norm n=10", lambda dx, dy: n_norm(dx, dy, 10), lambda a, b: eq10(a, b, 10)),
    ("chebyshev as printed", chebyshev, eq11_as_printed),
    ("chebyshev-true", chebyshev_true, true_chebyshev),
    ("combined n=5", lambda dx, dy: combined(dx, dy, 5), lambda a, b: eq12(a, b, 5)),
]


@pytest.mark.parametrize("points", POINTS.values(), ids=POINTS.keys())
@pytest.mark.parametrize("name,fn,equation", CASES, ids=[c[0] for c in CASES])
def test_reward_matches_its_equation(name, fn, equation, points):
    dx, dy = points
    got = np.asarray(fn(dx, dy), dtype=np.float64)
    assert got.shape == dx.shape
    np.testing.assert_allclose(got, pointwise(equation, dx, dy), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(
    "dx,dy,expected",
    [
        # (manhattan, euclidean, chebyshev-true, chebyshev as printed)
        (3, 4, (-7, -5, -4, -3)),
        (0, 5, (-5, -5, -5, 0)),
        (5, 0, (-5, -5, -5, 0)),
        (0, 0, (0, 0, 0, 0)),
        (2, 2, (-4, -math.sqrt(8), -2, -2)),
    ],
)
def test_hand_values(dx, dy, expected):
    a, b = np.array([dx], float), np.array([dy], float)
    got = [float(f(a, b)[0]) for f in (manhattan, euclidean, chebyshev_true, chebyshev)]
    assert got == pytest.approx(list(expected), abs=1e-12)


def test_chebyshev_as_printed_is_zero_on_the_targets_row_and_column():
    dx, dy = cell_offsets()
    r = chebyshev(dx, dy)
    on_line = (dx == 0) | (dy == 0)
    assert on_line.sum() == 11  # row 5 and column 5 of the grid
    assert np.all(r[on_line] == 0)
    assert np.all(r[~on_line] < 0)


def test_every_reward_is_zero_exactly_on_target_and_negative_elsewhere():
    dx, dy = cell_offsets()
    at_target = (dx == 0) & (dy == 0)
    for name in ("manhattan", "euclidean", "n-norm", "chebyshev-true"):
        r = make_reward(name)(dx, dy)
        assert np.all(r[at_target] == 0), name
        assert np.all(r[~at_target] < 0), name


@pytest.mark.parametrize("n", [2.999, 2, 1, 0, -1])
def test_n_norm_rejects_n_below_3(n):
    dx, dy = cell_offsets()
    with pytest.raises(ValueError, match="n >= 3"):
        n_norm(dx, dy, n)
    for name in ("n-norm", "combined"):
        with pytest.raises(ValueError, match="n >= 3"):
            make_reward(name, n)


def test_n_norm_accepts_n_3_and_binds_n():
    dx, dy = float_offsets()
    np.testing.assert_allclose(make_reward("n-norm", 3)(dx, dy), pointwise(eq10, dx, dy, n=3), rtol=1e-12)
    np.testing.assert_allclose(make_reward("n-norm", 7.5)(dx, dy), pointwise(eq10, dx, dy, n=7.5), rtol=1e-12)
    np.testing.assert_allclose(make_reward("combined", 3)(dx, dy), pointwise(eq12, dx, dy, n=3), rtol=1e-12)
    # the default n is the paper's 5
    np.testing.assert_allclose(make_reward("n-norm")(dx, dy), pointwise(eq10, dx, dy, n=5), rtol=1e-12)


@pytest.mark.parametrize("points", POINTS.values(), ids=POINTS.keys())
def test_theorems_1_to_3_orderings_hold_pointwise(points):
    """Thm 1 + Remark: manhattan <= euclidean <= n-norm (growing n); Thm 2: <= Chebyshev."""
    dx, dy = points
    chain = [
        ("manhattan", manhattan(dx, dy)),
        ("euclidean", euclidean(dx, dy)),
        ("n-norm 3", n_norm(dx, dy, 3)),
        ("n-norm 5", n_norm(dx, dy, 5)),
        ("n-norm 10", n_norm(dx, dy, 10)),
        ("chebyshev-true", chebyshev_true(dx, dy)),
        ("chebyshev as printed", chebyshev(dx, dy)),
    ]
    tol = 1e-9
    for (lo_name, lo), (hi_name, hi) in zip(chain, chain[1:]):
        bad = np.flatnonzero(lo > hi + tol)
        assert bad.size == 0, f"{lo_name} > {hi_name} at offsets {list(zip(dx[bad], dy[bad]))[:3]}"
    # and the orderings are not vacuous: strict somewhere off the axes
    off_axes = (dx > 0) & (dy > 0)
    for (_, lo), (_, hi) in zip(chain, chain[1:]):
        assert np.any(hi[off_axes] > lo[off_axes] + 1e-6)


@pytest.mark.parametrize("n", [3, 5, 10])
@pytest.mark.parametrize("points", POINTS.values(), ids=POINTS.keys())
def test_theorem_3_combined_dominates_and_equals_chebyshev_as_printed(points, n):
    dx, dy = points
    c = combined(dx, dy, n)
    for r in (manhattan(dx, dy), euclidean(dx, dy), n_norm(dx, dy, n), chebyshev(dx, dy)):
        assert np.all(c >= r)
    # (11) as printed is the largest of the four, so (12) is (11) at every point (docs/algorithm.md)
    np.testing.assert_array_equal(c, chebyshev(dx, dy))


def test_orderings_carry_over_to_cumulative_team_rewards():
    """The theorems are about cumulative team rewards: sums over steps and means over agents."""
    rng = np.random.default_rng(3)
    cells = rng.integers(0, GRID * GRID, size=(40, 5))  # 40 steps, 5 agents
    dx = np.abs(cells // GRID - TARGET_ROW).astype(float)
    dy = np.abs(cells % GRID - TARGET_COL).astype(float)

    def team(fn):
        return fn(dx.ravel(), dy.ravel()).reshape(dx.shape).sum(axis=0).mean()

    values = [team(f) for f in (manhattan, euclidean, make_reward("n-norm"), chebyshev_true, chebyshev)]
    assert values == sorted(values)
    assert team(make_reward("combined")) == pytest.approx(max(values))


def test_registry_names_and_make_reward():
    assert set(REWARDS) == {"manhattan", "euclidean", "n-norm", "chebyshev", "chebyshev-true", "combined"}
    dx, dy = float_offsets()
    for name, equation in [
        ("manhattan", eq8),
        ("euclidean", eq9),
        ("chebyshev", eq11_as_printed),
        ("chebyshev-true", true_chebyshev),
    ]:
        np.testing.assert_allclose(make_reward(name)(dx, dy), pointwise(equation, dx, dy), rtol=1e-12)


@pytest.mark.parametrize("name", ["bogus", "Manhattan", "n_norm", "chebyshev_true", ""])
def test_make_reward_unknown_name(name):
    with pytest.raises(ValueError, match="unknown reward") as info:
        make_reward(name)
    assert repr(name) in str(info.value)
    assert "manhattan" in str(info.value)  # lists the valid choices
