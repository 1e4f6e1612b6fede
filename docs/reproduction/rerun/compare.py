"""Each seed of this re-run beside the first study (../report.md, 5 seeds on another CPU family):
does its team reward lie within the 95% prediction interval for one more seed of the first study?

The first study's report gives each configuration's team reward as mean ± h, h the half-width of
the 95% interval of the mean over n = 5 seeds (t * s / sqrt(n)); one more seed falls within
mean ± t * s * sqrt(1 + 1/n) = mean ± h * sqrt(n + 1) with 95% probability. Reads both reports'
section 3 (fixed episodes); combined is left out (its runs are Chebyshev's). From the repository's
root: ``python docs/reproduction/rerun/compare.py``. It compares single seeds: while this re-run
has one seed per configuration, its report's cell is that seed's value.
"""

from __future__ import annotations

import math
from pathlib import Path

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


def main() -> None:
    first, here = team_rewards(HERE.parent / "report.md"), team_rewards(HERE / "report.md")
    inside = total = 0
    for key, cell in first.items():
        if key[0] == "Combined" or key not in here:
            continue
        mean, half = (float(x) for x in cell.split("±"))
        value = float(here[key].split("±")[0])
        bound = half * math.sqrt(FIRST_SEEDS + 1)
        ok = abs(value - mean) <= bound
        inside, total = inside + ok, total + 1
        print(f"{key[0]:15s} {key[1]:12s} first study {mean:8.1f} ± {half:6.1f} (one more seed: ± {bound:6.1f}); "
              f"here {value:8.1f}  {'within' if ok else 'OUTSIDE'}")
    print(f"{inside} of {total} within")


if __name__ == "__main__":
    main()
