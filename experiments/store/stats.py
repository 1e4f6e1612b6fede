"""Numbers over seeds: means with 95% confidence intervals, and differences that are called only
when their interval excludes 0.

A configuration run with K seeds gives K values of any measure (one per run). We report their
mean, sample standard deviation and the 95% confidence interval of the mean from Student's t
distribution with K-1 degrees of freedom. A comparison of two configurations run with the same
seeds (with vs without the malicious agent, fixed vs consensus episodes) is *paired*: seed s of
one is set against seed s of the other, which share their initial networks and first start
cells, and the interval is that of the mean paired difference. Without common seeds the
comparison is Welch's (unequal variances). One seed gives no interval: nothing is called.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

LEVEL = 0.95


@cache
def t_quantile(df: float) -> float:
    """The two-sided 95% quantile of Student's t with ``df`` degrees of freedom (scipy imported when
    first needed: a second of start-up for every program that imports this module)."""
    from scipy import stats

    return float(stats.t.ppf(0.5 + LEVEL / 2, df))


@dataclass(frozen=True)
class Stat:
    """Mean, sample standard deviation (ddof 1) and 95% CI half-width over ``n`` values."""

    mean: float
    std: float | None
    n: int

    @classmethod
    def of(cls, values) -> "Stat | None":
        v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=np.float64)
        if v.size == 0:
            return None
        return cls(float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else None, int(v.size))

    @property
    def half_width(self) -> float | None:
        if self.std is None:
            return None
        return t_quantile(self.n - 1) * self.std / np.sqrt(self.n)

    def text(self, digits: int) -> str:
        """``mean ± half-width`` of the 95% CI (the mean alone for one value)."""
        hw = self.half_width
        return f"{self.mean:.{digits}f}" + ("" if hw is None else f" ± {hw:.{digits}f}")


@dataclass(frozen=True)
class Difference:
    """``b - a`` over seeds, with its 95% confidence interval ``[low, high]``."""

    mean: float
    low: float | None
    high: float | None
    n: int
    paired: bool

    @property
    def called(self) -> bool:
        """Whether the interval excludes 0: only then is the difference a finding."""
        return self.low is not None and (self.low > 0 or self.high < 0)

    @property
    def sign(self) -> int:
        """+1 or -1 for a called difference, 0 within noise."""
        return 0 if not self.called else (1 if self.mean > 0 else -1)

    def text(self, digits: int) -> str:
        if self.low is None:
            return f"{self.mean:+.{digits}f} (one seed: no interval)"
        verdict = "" if self.called else ", within noise"
        return f"{self.mean:+.{digits}f} [{self.low:+.{digits}f}, {self.high:+.{digits}f}]{verdict}"


def difference(a: dict[int, float], b: dict[int, float]) -> Difference | None:
    """``b - a`` of two configurations' values by seed (``{seed: value}``)."""
    a = {s: v for s, v in a.items() if v is not None and np.isfinite(v)}
    b = {s: v for s, v in b.items() if v is not None and np.isfinite(v)}
    if not a or not b:
        return None
    common = sorted(set(a) & set(b))
    if len(common) >= 2:
        d = np.array([b[s] - a[s] for s in common])
        hw = t_quantile(len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d))
        return Difference(float(d.mean()), float(d.mean() - hw), float(d.mean() + hw), len(d), True)
    x, y = np.array(list(a.values())), np.array(list(b.values()))
    if len(x) < 2 or len(y) < 2:
        return Difference(float(y.mean() - x.mean()), None, None, min(len(x), len(y)), False)
    return welch(float(x.mean()), x.var(ddof=1), len(x), float(y.mean()), y.var(ddof=1), len(y))


def welch(mean_a: float, var_a: float, n_a: int, mean_b: float, var_b: float, n_b: int) -> Difference:
    """``b - a`` of two samples that share no seed, each given by its mean, sample variance and size
    (at least 2 each), with Welch's 95% interval."""
    mean = mean_b - mean_a
    va, vb = var_a / n_a, var_b / n_b
    se = np.sqrt(va + vb)
    if se == 0:
        return Difference(mean, mean, mean, min(n_a, n_b), False)
    df = (va + vb) ** 2 / (va**2 / (n_a - 1) + vb**2 / (n_b - 1))
    hw = t_quantile(df) * se
    return Difference(mean, mean - hw, mean + hw, min(n_a, n_b), False)
