"""``swarm report DIR``: ``DIR/report.md`` and ``DIR/figures/*.png`` from the runs under DIR.

The report is the one of the grid that ``DIR/reproduce.json`` names, so that a study still in
parts gets its own report from its first runs. Without a manifest it is the world report when the
runs are of another world than the grid (``--grid navigation``, any runs with ``--env``), the
resilience report when they span aggregators (``--grid resilience``), the attacks report when they
span schedules or graphs (``--grid attacks``), the paper report otherwise (``swarm reproduce``, any
directory of runs, one run).
"""

from __future__ import annotations

from pathlib import Path

from consensus_swarm.experiments.reports import attacks_report, paper_report, resilience_report, world_report
from consensus_swarm.experiments.reports.markdown import NOT_DRAWN
from consensus_swarm.experiments.reports.paper_tables import PaperView
from consensus_swarm.experiments.store.data import ReportError, load_results, read_manifest
from consensus_swarm.experiments.store.paper import load_paper_results
from consensus_swarm.runtime.files import atomic_write

__all__ = ["ReportError", "write_report"]


def write_report(directory: Path, figures: bool = True) -> Path:
    """Write ``DIR/report.md`` and ``DIR/figures/*.png`` from the runs under ``directory``; without
    ``figures`` the report alone (every figure's place says it was not drawn; ``DIR/figures`` is
    left as it is)."""
    directory = Path(directory)
    results = load_results(directory)
    out = directory / "figures"
    grid = _grid(directory)

    def drawn(write, *args) -> dict:
        return write(*args, out) if figures else dict(NOT_DRAWN)

    if grid == "navigation" or (grid is None and any(r.config.env != "grid" for r in results.runs)):
        text = world_report.build(results, drawn(world_report.write_figures, world_report.WorldView(results)))
    elif grid == "resilience" or (grid is None and len(results.values("aggregator")) > 1):
        text = resilience_report.build(results, drawn(resilience_report.write_figures, resilience_report.ResilienceView(results)))
    elif grid == "attacks" or (grid is None and (len(results.values("schedule")) > 1
                                                 or len(results.values("topology")) > 1)):
        text = attacks_report.build(results, drawn(attacks_report.write_figures, attacks_report.AttackView(results)))
    else:
        paper = load_paper_results()
        text = paper_report.build(results, paper, drawn(paper_report.write_figures, PaperView(results), paper))
    path = directory / "report.md"
    atomic_write(path, text)
    return path


def _grid(directory: Path) -> str | None:
    """The grid named by ``DIR/reproduce.json`` (None: no readable manifest there)."""
    arguments = (read_manifest(directory) or {}).get("arguments")
    grid = arguments.get("grid") if isinstance(arguments, dict) else None
    return grid if isinstance(grid, str) else None
