"""``swarm reproduce`` and ``swarm report``: the studies (logic in the experiments package)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from consensus_swarm.swarm.app import RUN_PANEL, app, fail
from consensus_swarm.swarm.options import out_path

# The flags swarm reproduce took before studies were files, and the study key each sets (the
# command lines of the shipped reports' "Made by" lines, which still run): flag -> (key, takes a value).
LEGACY = {
    "--seeds": ("seeds", True), "--episodes": ("episodes", True), "--steps": ("steps", True),
    "--transport": ("transport", True), "--env": ("env", True), "--agents": ("agents", True),
    "--learner": ("learner", True), "--worlds": ("worlds", True), "--step-episodes": ("step-schedule.episodes", True),
    "--step-steps": ("step-schedule.steps", True), "--adversary": ("malicious", True), "--malicious-agent": ("malicious", True),
    "--aggregator": ("aggregator", True), "--share": ("share", True), "--reward": ("reward", True),
    "--episode-end": ("episode-end", True), "--ppo": ("ppo", True), "--attack-alone": ("attack-alone", False),
    "--agent-index": ("agent-index", False),
}


def _words(words: list[str]) -> tuple[Path | None, list[tuple[str, str]]]:
    """The study file among the command's other words, and the old flags given, (flag, value) in order."""
    study, old = None, []
    items = iter(words)
    for word in items:
        if not word.startswith("-"):
            if study is not None:
                fail(f"STUDY: one study file, not {study} and {word}")
            study = Path(word)
            continue
        flag, eq, value = word.partition("=")
        if flag not in LEGACY:
            fail(f"{flag}: no such option of swarm reproduce; a study's settings are --set KEY=VALUE (swarm reproduce --help)")
        if LEGACY[flag][1] and not eq:
            value = next(items, None)
            if value is None:
                fail(f"{flag}: needs a value")
        old.append((flag, value))
    return study, old


def _old_sets(old: list[tuple[str, str]], base: dict) -> list[tuple[str, object, str]]:
    """The old flags as the ``--set`` of the same keys: a repeated flag makes one axis (the aggregators
    and the rewards in their registries' order, as the old command put them; the others as given),
    ``--adversary KIND`` with ``--malicious-agent ID`` the axis ``malicious: [ID:KIND, ...]`` (``--adversary none``
    alone: no malicious agent, ``malicious: []``)."""
    from consensus_swarm.experiments.running.grids import EPISODE_ENDS, PAPER_GRID_REWARDS
    from consensus_swarm.experiments.running.study import parse_value
    from consensus_swarm.protocol.defence import AGGREGATORS

    lists: dict[str, list] = {}
    sets = []
    for flag, value in old:
        key = LEGACY[flag][0]
        if flag in ("--adversary", "--aggregator", "--share", "--reward"):
            lists.setdefault(flag, []).append(value)
        elif flag == "--episode-end":
            sets.append((key, list(EPISODE_ENDS.get(value, [value])), flag))
        elif flag == "--ppo":
            name, _, text = value.partition("=")
            sets.append(("ppo-" + name.strip().replace("_", "-"), parse_value(text), f"{flag} {name.strip()}"))
        elif flag != "--malicious-agent":
            sets.append((key, True if not LEGACY[flag][1] else parse_value(value), flag))
    order = {"--aggregator": AGGREGATORS, "--reward": PAPER_GRID_REWARDS}  # (the old flags' values went in this order)
    for flag, values in lists.items():
        if flag in order:
            values = [v for v in order[flag] if v in values] + [v for v in values if v not in order[flag]]
        if flag != "--adversary":
            sets.append((LEGACY[flag][0], list(dict.fromkeys(values)), flag))
    agent = next((v for f, v in reversed(old) if f == "--malicious-agent"), None)
    if "--adversary" in lists or agent is not None:
        kinds = lists.get("--adversary") or [str(m).partition(":")[2] for m in base.get("axes", {}).get("malicious", [])]
        sets.append(("malicious", [f"{agent or 0}:{k}" for k in dict.fromkeys(kinds) if k != "none"], "--adversary"))
    return sets


@app.command(rich_help_panel=RUN_PANEL, context_settings={"allow_extra_args": True, "ignore_unknown_options": True})
def reproduce(
    study: Optional[list[str]] = typer.Argument(
        None, metavar="STUDY", show_default=False,
        help="the study file (YAML: its grid, seeds, run: settings and axes:, docs/reproducing.md); default: --grid's, or, "
             "to continue it, the study of --out's reproduce.json, else the paper's grid",
    ),
    out: Path = typer.Option(
        ..., "--out", parser=out_path, help="directory of the study: runs/, records/, configs/, logs/, reproduce.json"
    ),
    grid: Optional[str] = typer.Option(
        None, "--grid", metavar="NAME",
        help="a shipped study by name: paper | attacks | resilience | navigation (each grid's own study, "
             "experiments/running/studies/) or a study of docs/ (navigation/ppo-vmas5: docs/navigation/ppo-vmas5/study.yaml)",
    ),
    settings: Optional[list[str]] = typer.Option(
        None, "--set", metavar="KEY=VALUE",
        help="one key of the study, as in its file (seeds=3, episodes=50, ppo-epochs=10, step-schedule.episodes=10; VALUE "
             "as JSON or YAML, an axis a list in brackets); repeatable, the last of a key wins",
    ),
    jobs: Optional[int] = typer.Option(
        None,
        "--jobs",
        help="configurations run side by side (default: local 1, a swarm run "
        "alone keeps 2 cores busy, use > 1 with inproc; ray: as many as "
        "the cluster's CPUs hold)",
    ),
    executor: str = typer.Option(
        "local",
        "--executor",
        help="local: the runs are children of this process | ray: every run a "
        "task on a Ray cluster (docs/cluster.md; pip install "
        "'consensus-swarm[ray]')",
    ),
    address: Optional[str] = typer.Option(
        None,
        "--address",
        help="ray: the cluster, auto (the one this host belongs to) or HOST:PORT (default: a new local Ray instance)",
    ),
    part: Optional[str] = typer.Option(
        None,
        "--part",
        metavar="K/M",
        help="run only part K of M of the grid (every M-th configuration from the K-th): a study split over machines, "
        "whose records together make the whole",
    ),
    quick: bool = typer.Option(
        False, "--quick", help="the study's quick preset, to try it out (its quick: keys; the paper's: 2 seeds of 6 episodes "
        "x 60 steps); --set overrides it"
    ),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="show the progress view"),
) -> None:
    """Run a study: the grid of configurations of a study file, each an ordinary run directory; rerun to continue."""
    from consensus_swarm.experiments.running.grids import ReproduceError
    from consensus_swarm.experiments.running.runner import Reproduction, parse_part

    if not str(out).strip():
        fail("--out: an empty path; name a directory")
    try:
        args = study_arguments(study or [], out, grid, settings or [], quick)
        code = Reproduction(out, args, parse_part(part)).run(jobs=jobs, show_progress=progress, executor=executor,
                                                             address=address)
    except ReproduceError as exc:
        fail(str(exc))
    raise typer.Exit(code)


def study_arguments(words: list[str], out: Path | None, grid: str | None, settings: list[str], quick: bool = False):
    """The :class:`experiments.running.grids.GridArguments` of a ``swarm reproduce`` command line:
    its study (a file, ``--grid NAME``, the study of ``OUT/reproduce.json``, else the paper's grid),
    its ``--quick``, its ``--set KEY=VALUE`` and the old flags, in that order."""
    from consensus_swarm.experiments.running import study as studies
    from consensus_swarm.experiments.running.grids import GridArguments
    from consensus_swarm.experiments.running.runner import MANIFEST
    from consensus_swarm.swarm.options import flag_names
    from consensus_swarm.swarm.running import RUN_FLAGS

    spelling = studies.Spelling(flag_names(RUN_FLAGS))
    path, old = _words(words)
    if path is not None and grid is not None:
        fail(f"--grid {grid} and {path}: give one study, a file or a name")
    base = None
    if path is None:
        path = studies.grid_file(grid) if grid is not None else None
    if path is None and out is not None:
        try:
            manifest = json.loads((Path(out) / MANIFEST).read_text())
            base = studies.to_study(GridArguments.from_json(manifest["arguments"]), spelling)
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            base = None  # (none, or not one this version reads: the runner says which)
    if path is None and base is None:
        path = studies.grid_file("paper")
    sets = []
    for item in settings:
        key, eq, text = item.partition("=")
        if not eq or not key.strip():
            fail(f"--set: {item!r} is not KEY=VALUE (seeds=3, episodes=50, ppo-epochs=10)")
        sets.append((key.strip(), studies.parse_value(text), f"--set {key.strip()}"))
    current = base if base is not None else studies.read_yaml(path)
    if not (current.get("axes") or {}).get("malicious") and current.get("grid") in studies.GRIDS:
        current = studies.read_yaml(studies.grid_file(current["grid"]))  # (the kinds --malicious-agent alone makes malicious)
    sets += _old_sets(old, current)
    return studies.load(path, sets, quick=quick, spelling=spelling, base=base)


@app.command(rich_help_panel=RUN_PANEL)
def report(
    directory: Path = typer.Argument(..., help="the --out directory of swarm reproduce (its run directories, or their records "
                                               "alone), a run directory, or any directory of runs"),
    figures: bool = typer.Option(True, "--figures/--no-figures", help="draw DIR/figures/*.png (--no-figures: the report's "
                                                                       "text alone, in a fraction of the time; DIR/figures "
                                                                       "is left as it is)"),
) -> None:
    """Write DIR/report.md and DIR/figures/*.png: the findings with their intervals over seeds, the paper's tables beside ours."""
    from consensus_swarm.experiments.reports.report import ReportError, write_report

    try:
        path = write_report(directory, figures)
    except ReportError as exc:
        fail(str(exc))
    typer.echo(f"report -> {path}")
