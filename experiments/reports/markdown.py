"""Markdown pieces of the reports: tables, numbers with their intervals, figure links."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from consensus_swarm.experiments.store.data import Group
from consensus_swarm.experiments.store.stats import Difference, Stat, difference

NA = "n/a"
NO_PAPER = "—"  # the paper has no such value

Table = tuple[list[str], list[list[str]]]


def markdown_table(table: Table) -> str:
    header, rows = table
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def section(title: str, table: Table, *notes: str) -> list[str]:
    """A report's section: its heading, its table, then each note as a paragraph."""
    return [f"## {title}", "", markdown_table(table), "", *(x for note in notes for x in (note, ""))]


def stat(group: Group | None, measure) -> Stat | None:
    return None if group is None else Stat.of(group.by_seed(measure).values())


def fmt(s: Stat | None, digits: int) -> str:
    """``mean ± CI half-width`` (``n/a`` when there is nothing)."""
    return NA if s is None else s.text(digits)


def cell(group: Group | None, measure, digits: int) -> str:
    return fmt(stat(group, measure), digits)


def diff(a: Group | None, b: Group | None, measure) -> Difference | None:
    """``b - a`` of one measure over the seeds of two configurations (paired by seed)."""
    if a is None or b is None:
        return None
    return difference(a.by_seed(measure), b.by_seed(measure))


def fmt_diff(d: Difference | None, digits: int) -> str:
    return NA if d is None else d.text(digits)


def verdict(d: Difference | None, lower: str = "lower", higher: str = "higher") -> str:
    if d is None:
        return NA
    if d.low is None:
        return "one seed: not called"
    return {0: "within noise", 1: higher, -1: lower}[d.sign]


def fmt_value(x: float | None, digits: int, signed: bool = False) -> str:
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return NA
    return f"{x:+.{digits}f}" if signed else f"{x:.{digits}f}"


def outcome(d: Difference | None, digits: int) -> str:
    """A lead table's cell: ``hurts -123.4 [-200.0, -50.0]``, ``within noise (-1.2 [...])`` or ``higher +...``."""
    if d is None:
        return NA
    if d.low is None:
        return f"one seed: {d.mean:+.{digits}f}"
    interval = f"{d.mean:+.{digits}f} [{d.low:+.{digits}f}, {d.high:+.{digits}f}]"
    return {-1: f"**hurts** {interval}", 0: f"within noise ({interval})", 1: f"higher {interval}"}[d.sign]


PLATEAU_NOTE = ("*Plateau*: the first episode whose 5-episode mean comes within 5% of the curve's whole rise of its "
                "final level (the mean of its last quarter), on the mean curve over seeds; *after learning*: the last "
                "quarter of the episodes.")


def plateau_cells(curve: np.ndarray, digits: int = 1) -> list[str]:
    """first 5 episodes, last quarter, plateau episode, episodes run, run / plateau: a learning table's cells."""
    from consensus_swarm.experiments.store.measures import plateau

    p = plateau(curve)
    return [
        f"{curve[:5].mean():.{digits}f}",
        f"{curve[-max(len(curve) // 4, 1) :].mean():.{digits}f}",
        str(p) if p else "not reached",
        str(len(curve)),
        f"{len(curve) / p:.1f}x" if p else NA,
    ]


def seeds_text(group: Group | None) -> str:
    if group is None:
        return "0"
    return str(len(group.runs))


NOT_DRAWN = {"(not drawn)": None}  # the figures of a report written with swarm report --no-figures


def figure(figures: dict[str, Path | None], name: str, caption: str, directory: Path) -> str:
    path = figures.get(name)
    if path is None:
        return f"*{caption}*: {NA} ({'not drawn: swarm report --no-figures' if figures == NOT_DRAWN else 'no data'})\n"
    return f"![{caption}]({path.relative_to(directory).as_posix()})\n\n*{caption}*\n"


HOW_TO_READ = (
    "How to read the numbers: every value is the mean over the seeds ± the half-width of its 95% confidence "
    "interval (Student's t over seeds; no ± with one seed). Every comparison is a difference *b − a* with its 95% "
    "interval in brackets, paired by seed (seed s of one configuration against seed s of the other); a difference "
    "is called (higher, lower) only when its interval excludes 0, and is otherwise reported as *within noise*."
)
