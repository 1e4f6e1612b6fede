"""What the four reports (paper, attacks, resilience, world) share: their first lines (the line
that says how the runs were made, the runs' count), and the table of how the cooperative runs learned.

Each report module (:mod:`experiments.reports.paper_report`, :mod:`experiments.reports.attacks_report`,
:mod:`experiments.reports.resilience_report`, :mod:`experiments.reports.world_report`) builds its own sections
from these and from :mod:`experiments.reports.markdown`'s cells; :mod:`experiments.reports.report` chooses which
one a directory gets.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from consensus_swarm.experiments.reports.markdown import HOW_TO_READ, Table, plateau_cells
from consensus_swarm.experiments.store import measures as m
from consensus_swarm.experiments.store.data import Group, read_manifest


def manifest_line(directory: Path) -> str:
    """How the runs were made: the reproduce command of DIR, or of each study directory below it."""
    from consensus_swarm.experiments.running.grids import GridArguments

    def command(manifest_dir: Path) -> str | None:
        manifest = read_manifest(manifest_dir)
        try:
            args = GridArguments.from_json(manifest["arguments"])
        except (KeyError, TypeError, ValueError):  # (no manifest, or not one of this version)
            return None
        return f"`swarm reproduce --out {manifest_dir} {args.flags()}`"

    own = command(directory)
    if own:
        return f"Made by {own}."
    below = [c for c in (command(p.parent) for p in sorted(directory.glob("*/reproduce.json"))) if c]
    if below:
        return "Made by " + "; ".join(below) + "."
    return "Runs found under this directory (no `reproduce.json`: not made by `swarm reproduce`)."


def report_head(title: str, results, budget: str, rest: str, sep: str = "; ",
                key: Callable = lambda c: (c.episodes, c.steps)) -> list[str]:
    """A report's first lines: its title, how the runs were made, how many runs of how many
    configurations, their budgets (``budget`` formatted with each distinct ``key`` of a run's
    configuration, in order, joined by ``sep``) and ``rest``, then how to read it."""
    budgets = sep.join(budget.format(*k) for k in sorted({key(r.config) for r in results.runs}))
    return [f"# {title}", "", manifest_line(results.directory),
            f"{len(results.runs)} runs of {len(results.groups())} configurations; " + budgets + rest, "", HOW_TO_READ]


def learning_table(keys: tuple[str, str], rows: Iterable[tuple[str, str, Group | None]], *,
                   plateau: str = "plateau at episode", curve: Callable[[Group], np.ndarray] | None = None,
                   digits: int = 1) -> Table:
    """How the cooperative runs learned, a row per configuration that is here: its two ``keys``
    (``Graph``, ``Aggregator``), its seeds, then :func:`experiments.reports.markdown.plateau_cells` of its
    mean curve (``curve``: another curve of the group's runs)."""
    header = [*keys, "Seeds", "Team reward, first 5 episodes", "last quarter", plateau, "episodes run", "run / plateau"]
    curve = curve or (lambda g: m.mean_curve(g.runs))
    return header, [[a, b, str(len(g.runs)), *plateau_cells(curve(g), digits)] for a, b, g in rows if g is not None]
