"""This re-run beside the first study (../report.md, 5 seeds on another CPU family): do the two
studies' team rewards under fixed episodes differ beyond seed noise?

Both reports give each configuration's team reward as mean ± h, h the half-width of the 95%
interval of the mean over n seeds (t(n-1) * s / sqrt(n)), from which s is recovered. The studies
share no sample (another CPU family rounds torch's float kernels differently, so seed s here is
not seed s there), so the comparison is Welch's unpaired one: the 95% interval of
(re-run mean - first study mean), called only when it excludes 0. With one seed here there is no
s, and the seed is set against the 95% prediction interval for one more seed of the first study
(mean ± t(n-1) * s * sqrt(1 + 1/n)). Reads both reports' section 3; combined is left out (its runs
are Chebyshev's). From the repository's root: ``python docs/reproduction/rerun/compare.py``.
"""

from __future__ import annotations

import math
from pathlib import Path

from consensus_swarm.experiments.store.stats import t_quantile as t
from consensus_swarm.experiments.store.stats import welch

HERE = Path(__file__).resolve().parent
FIRST_SEEDS = 5


def team_rewards(report: Path) -> dict[tuple[str, str], str]:
    """``{(reward, none|greedy|adversarial): cell}`` of the team reward columns of section 3."""
    text = report.read_text()
    section = text[text.index("## 3. Without vs with"):text.index("## 4.")]
    out = {}
    for kind in ("greedy", "adversarial"):
        block = section[section.index(f"### The {kind}"):].splitlines()
        rows = [line for line in block if line.startswith("| ")][1:7]
        for line in rows:
            cells = [c.strip() for c in line.strip("|").split("|")]
            out[(cells[0], "none")], out[(cells[0], kind)] = cells[1], cells[2]
    return out


def mean_and_sd(cell: str, n: int) -> tuple[float, float | None]:
    """The mean and the sample s.d. behind a report cell ``mean ± h`` (``mean`` alone: one seed)."""
    parts = [float(x) for x in cell.split("±")]
    return parts[0], (parts[1] * math.sqrt(n) / t(n - 1) if len(parts) == 2 else None)


def seeds_here() -> int:
    """Seeds of the re-run's fixed-episode Manhattan runs without a malicious agent."""
    return len(list((HERE / "records").glob("manhattan__cooperative__fixed__seed*.parquet")))


def main() -> None:
    first, here = team_rewards(HERE.parent / "report.md"), team_rewards(HERE / "report.md")
    k = seeds_here()
    called = total = 0
    for key, cell in first.items():
        if key[0] == "Combined" or key not in here:
            continue
        m1, s1 = mean_and_sd(cell, FIRST_SEEDS)
        m2, s2 = mean_and_sd(here[key], k)
        total += 1
        if s2 is None:
            bound = t(FIRST_SEEDS - 1) * s1 * math.sqrt(1 + 1 / FIRST_SEEDS)
            out = abs(m2 - m1) > bound
            verdict = f"one more seed of the first study within ± {bound:6.1f}: {'OUTSIDE' if out else 'within'}"
        else:
            d = welch(m1, s1**2, FIRST_SEEDS, m2, s2**2, k)
            out = d.called
            verdict = f"here - first {d.mean:+8.1f} [{d.low:+8.1f}, {d.high:+8.1f}]{'' if out else ', within noise'}"
        called += out
        print(f"{key[0]:15s} {key[1]:12s} first study {cell:>16s}; here ({k} seeds) {here[key]:>16s}; {verdict}")
    what = "outside the prediction interval" if k == 1 else "differ beyond noise"
    print(f"{called} of {total} {what}")


if __name__ == "__main__":
    main()
