"""The speaker-listener study's lead table in normalised scores: random 0, scripted oracle 1.

    python docs/speaker-listener/scores.py      # from the repository's root: rewrites docs/speaker-listener/scores.md

From the committed records of the study and the yardsticks of its world in ``yardsticks.json``
(``benchmarks/yardsticks_sl.py --episodes 1000 --seed 0 --json``); what is computed is
:mod:`experiments.reports.scores`'. ``tests/test_studies.py`` checks that this script remakes the committed
``scores.md``.
"""

from __future__ import annotations

import json
from pathlib import Path

from consensus_swarm.experiments.reports.scores import scores_markdown

HERE = Path(__file__).resolve().parent

STUDIES = ("goal-per-copy", "goal-per-copy-listener", "ppo-vmas", "ppo-vmas-listener")


def build() -> str:
    sticks = json.loads((HERE / "yardsticks.json").read_text())
    yardsticks = {int(sticks["agents"]): (sticks["policies"]["random"]["mean"], sticks["policies"]["oracle"]["mean"])}
    return scores_markdown("The speaker-listener study in normalised scores", "python docs/speaker-listener/scores.py",
                           {name: HERE / name for name in STUDIES}, yardsticks, "yardsticks.json")


if __name__ == "__main__":
    (HERE / "scores.md").write_text(build())
    print(f"wrote {HERE / 'scores.md'}")
