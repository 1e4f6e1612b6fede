"""The numbers the paper reports, as data, each with the place in the paper it comes from.

Three CSV files ship inside this package:

* ``paper_tables.csv``: Tables I-IV (average cumulative reward of each agent and the team over 200
  episodes; I without and II with the malicious agent; III and IV the same after eq. (35)),
  copied from the paper's tables.
* ``paper_timings.csv``: Table V, the execution time of each reward and its spread, in its two
  rows ("Algorithm Execution Time (seconds)" and the same "(Normalized)").
* ``paper_percent_increase.csv``: the percent increases of the team reward over Manhattan's and
  the execution-time ratios that section IV-E states in its text (1 "Before Normalization",
  2 "After Normalization"); Table V itself lists only the times.

Rewards are keyed as the paper names them: ``manhattan``, ``euclidean``, ``5-norm`` (eq. 10 with
n = 5), ``chebyshev`` (eq. 11 as printed), ``combined`` (eq. 12).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from functools import cache
from importlib.resources import files

PAPER_REWARDS: tuple[str, ...] = ("manhattan", "euclidean", "5-norm", "chebyshev", "combined")
PAPER_AGENTS = 5

# The paper's row labels ("Manhattan Reward", ...), used in citations and in the report.
REWARD_LABELS: dict[str, str] = {
    "manhattan": "Manhattan",
    "euclidean": "Euclidean",
    "5-norm": "5-norm",
    "chebyshev": "Chebyshev",
    "combined": "Combined",
}

# (malicious agent present, normalised with eq. 35) -> table of the paper.
TABLES: dict[tuple[bool, bool], str] = {
    (False, False): "I",
    (True, False): "II",
    (False, True): "III",
    (True, True): "IV",
}


@dataclass(frozen=True)
class PaperValue:
    """One number of the paper; ``spread`` is its ``±`` where the paper gives one."""

    value: float
    source: str
    spread: float | None = None


@dataclass(frozen=True)
class PaperResults:
    # (table "I".."IV", reward, column "agent1".."agent5" | "team")
    tables: dict[tuple[str, str, str], PaperValue]
    # (reward, normalized row of Table V)
    timings: dict[tuple[str, bool], PaperValue]
    # (reward, normalized, malicious) -> percent increase of the team reward over Manhattan's
    percent_increase: dict[tuple[str, bool, bool], PaperValue]
    # (reward, normalized) -> execution time as a multiple of Manhattan's, as section IV-E states it
    time_ratio: dict[tuple[str, bool], PaperValue]

    def cell(self, *, malicious: bool, normalized: bool, reward: str, column: str) -> PaperValue | None:
        """A cell of Tables I-IV, or None where the paper has no such row or column."""
        return self.tables.get((TABLES[malicious, normalized], reward, column))


def _yes(flag: str) -> bool:
    return {"yes": True, "no": False}[flag]


def _column_label(column: str) -> str:
    return "Team" if column == "team" else f"Agent {column.removeprefix('agent')}"


def _rows(name: str) -> list[dict[str, str]]:
    with files("consensus_swarm.experiments.store").joinpath(name).open(newline="") as f:
        return list(csv.DictReader(f))


@cache
def load_paper_results() -> PaperResults:
    """Read the package's copies of the paper's Tables I-V and section IV-E figures."""
    tables: dict[tuple[str, str, str], PaperValue] = {}
    for row in _rows("paper_tables.csv"):
        for column in [f"agent{i}" for i in range(1, PAPER_AGENTS + 1)] + ["team"]:
            source = f"Table {row['table']}, row '{REWARD_LABELS[row['reward']]} Reward', column '{_column_label(column)}'"
            tables[row["table"], row["reward"], column] = PaperValue(float(row[column]), source)
    timings: dict[tuple[str, bool], PaperValue] = {}
    for row in _rows("paper_timings.csv"):
        label = f"{REWARD_LABELS[row['reward']]} Reward"
        timings[row["reward"], False] = PaperValue(
            float(row["seconds"]), f"Table V, row 'Algorithm Execution Time(seconds)', column '{label}'", float(row["spread"])
        )
        timings[row["reward"], True] = PaperValue(
            float(row["seconds_normalized"]),
            f"Table V, row 'Algorithm Execution Time(seconds) (Normalized)', column '{label}'",
            float(row["spread_normalized"]),
        )
    percent: dict[tuple[str, bool, bool], PaperValue] = {}
    ratio: dict[tuple[str, bool], PaperValue] = {}
    for row in _rows("paper_percent_increase.csv"):
        normalized = _yes(row["normalized"])
        where = "section IV-E.2 'After Normalization'" if normalized else "section IV-E.1 'Before Normalization'"
        label = REWARD_LABELS[row["reward"]]
        for malicious, column in ((False, "without_malicious"), (True, "with_malicious")):
            mode = "with" if malicious else "without"
            percent[row["reward"], normalized, malicious] = PaperValue(
                float(row[column]), f"{where}, {label} vs Manhattan, {mode} a malicious agent"
            )
        ratio[row["reward"], normalized] = PaperValue(float(row["time_ratio"]), f"{where}, {label} execution time vs Manhattan")
    return PaperResults(tables, timings, percent, ratio)
