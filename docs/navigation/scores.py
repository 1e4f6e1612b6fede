"""The ppo navigation studies' lead table in normalised scores: random 0, scripted oracle 1.

    python docs/navigation/scores.py            # from the repository's root: rewrites docs/navigation/scores.md

From the committed records of the studies below and the yardsticks of their world in
``yardsticks.json`` (``benchmarks/yardsticks.py --worlds vmas:simple_spread --agents N --json``: the
team return per episode of a uniform-random and of a scripted-oracle team, 1000 episodes); what is
computed is :mod:`experiments.reports.scores`'. ``tests/test_studies.py`` checks that this script remakes
the committed ``scores.md``.
"""

from __future__ import annotations

import json
from pathlib import Path

from consensus_swarm.experiments.reports.scores import scores_markdown

HERE = Path(__file__).resolve().parent

STUDIES = ("ppo-vmas3", "ppo-vmas5")


def build() -> str:
    sticks = json.loads((HERE / "yardsticks.json").read_text())
    yardsticks = {int(n): (s["policies"]["random"]["mean"], s["policies"]["oracle"]["mean"]) for n, s in sticks.items()}
    return scores_markdown("The ppo navigation studies in normalised scores", "python docs/navigation/scores.py",
                           {name: HERE / name for name in STUDIES}, yardsticks, "yardsticks.json")


if __name__ == "__main__":
    (HERE / "scores.md").write_text(build())
    print(f"wrote {HERE / 'scores.md'}")
