"""Every shipped study's report is what its committed records make.

A study under ``docs/`` that ships ``reproduce.json`` and ``records/`` (the compact record of each of
its runs) is rebuilt from those alone, in a copy at the same relative path, and its ``report.md``
must come out unchanged: the report is data, and anyone can re-check it without re-running a run.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
STUDIES = sorted(p.parent.relative_to(ROOT) for p in (ROOT / "docs").glob("**/records") if (p.parent / "reproduce.json").exists())


def test_there_are_shipped_studies_with_records():
    assert STUDIES, "no docs/**/records with a reproduce.json"
    for study in STUDIES:
        assert (ROOT / study / "report.md").exists(), study
        assert any((ROOT / study / "records").glob("*.parquet")), study


@pytest.mark.long
@pytest.mark.parametrize("study", STUDIES, ids=[str(s) for s in STUDIES])
def test_a_shipped_report_is_rebuilt_from_its_records_unchanged(study, tmp_path, monkeypatch):
    from consensus_swarm.experiments.reports.report import write_report

    copy = tmp_path / study
    copy.mkdir(parents=True)
    shutil.copy(ROOT / study / "reproduce.json", copy / "reproduce.json")
    shutil.copytree(ROOT / study / "records", copy / "records")
    if (ROOT / study / "greedy.csv").exists():  # (its greedy scores: swarm evaluate DIR --csv, read by the report)
        shutil.copy(ROOT / study / "greedy.csv", copy / "greedy.csv")
    monkeypatch.chdir(tmp_path)
    os.environ.pop("COLUMNS", None)
    write_report(study)
    assert (copy / "report.md").read_text() == (ROOT / study / "report.md").read_text()


def test_the_attacks_studys_100_episode_baselines_begin_as_its_30_episode_runs():
    """docs/attacks/step-100 holds the step-schedule baseline run for 100 episodes instead of 30,
    to show whether the agents learn after the grid's 30: its first 30 episodes must be the grid's
    runs of the same seeds (the same configuration but the number of episodes), or it shows
    nothing about them. Every per-episode array of the records, NaN where both have none."""
    import numpy as np

    from consensus_swarm.experiments.store.data import load_recorded, load_results

    longer = sorted(load_results(ROOT / "docs" / "attacks" / "step-100").runs, key=lambda r: r.seed)
    assert [r.seed for r in longer] == list(range(5))
    for run in longer:
        grid = load_recorded(ROOT / "docs" / "attacks" / "records" / f"cooperative__step__complete-5__seed{run.seed}.parquet")
        assert run.episodes == 100 and grid.episodes == 30, run.seed
        assert run.config.model_copy(update={"episodes": 30}) == grid.config, run.seed
        for field in ("rewards", "objective", "steps", "terminated", "behaviours", "disagreement", "to_malicious", "training"):
            np.testing.assert_array_equal(getattr(run, field)[:30], getattr(grid, field), err_msg=f"seed {run.seed}: {field}")
        assert run.measures.keys() == grid.measures.keys()
        for name, values in run.measures.items():
            np.testing.assert_array_equal(values[:30], grid.measures[name], err_msg=f"seed {run.seed}: {name}")


GREEDY_TABLES = sorted(p.relative_to(ROOT) for p in (ROOT / "docs").glob("**/greedy.csv") if (p.parent / "records").is_dir())


@pytest.mark.parametrize("table", GREEDY_TABLES, ids=[str(t.parent) for t in GREEDY_TABLES])
def test_a_studys_greedy_table_is_of_its_finished_runs(table):
    """A study's committed ``greedy.csv`` (``swarm evaluate DIR --csv``, made where its runs ran: the
    networks are not in the records) names runs the study has records of, their networks those of
    each run's last episode, every row evaluated alike, its intervals around its means."""
    import csv

    from consensus_swarm.experiments.store.data import load_recorded

    rows = list(csv.DictReader((ROOT / table).open()))
    assert rows, table
    assert len({(r["episodes"], r["greedy"], r["evaluation_seed"]) for r in rows}) == 1, table
    for r in rows:
        record = ROOT / table.parent / "records" / f"{r['run']}.parquet"
        assert record.exists(), r["run"]
        assert int(r["networks_after"]) == load_recorded(record).config.episodes, r["run"]
        assert r["configuration"] + f"__seed{r['seed']}" == r["run"]
        for key in ("team_return", "score", "cooperative_score"):
            if r[f"{key}_low"] != "":
                assert float(r[f"{key}_low"]) <= float(r[key]) <= float(r[f"{key}_high"]), (r["run"], key)


SHARED_RUNS = {"goal-per-copy-listener": "goal-per-copy", "ppo-vmas-listener": "ppo-vmas"}  # study: whose runs it shares


@pytest.mark.parametrize("study", SHARED_RUNS, ids=SHARED_RUNS)
def test_a_speaker_listener_study_shares_the_runs_of_the_study_beside_it(study):
    """docs/speaker-listener's malicious-listener grids (``--malicious-agent 1``) run the same
    cooperative configurations as the malicious-speaker grids beside them (their other runs share
    names, not agents): the records of each must be the same in every column (NaN where the other
    has NaN) and in their summaries but for the wall time, or the studies do not share the runs
    their README says they share."""
    import json

    import pyarrow.parquet as pq

    base = ROOT / "docs" / "speaker-listener"
    other = SHARED_RUNS[study]
    shared = sorted(p.name for p in (base / study / "records").glob("cooperative__*.parquet"))
    assert len(shared) == 5, shared
    for name in shared:
        a, b = pq.read_table(base / study / "records" / name), pq.read_table(base / other / "records" / name)
        assert a.column_names == b.column_names, name
        assert [c for c in a.column_names if repr(a[c].to_pylist()) != repr(b[c].to_pylist())] == [], name
        summaries = [json.loads(x.schema.metadata[b"summary"]) for x in (a, b)]
        for s in summaries:
            s.pop("wall_time_seconds")
        assert summaries[0] == summaries[1], name


def readme_report_commands() -> list[tuple[str, str]]:
    """``(README, directory)`` of every ``swarm report DIR`` a study README gives for a directory
    shipped in the tree (a command for a directory that ``swarm reproduce`` makes first, such as
    ``runs/paper``, is not one of them)."""
    found = []
    for readme in sorted([*ROOT.glob("docs/*/README.md"), *ROOT.glob("docs/*/*/README.md")]):
        for directory in re.findall(r"swarm report ([^\s`]+)", readme.read_text()):
            if (ROOT / directory / "report.md").exists() and (str(readme.relative_to(ROOT)), directory) not in found:
                found.append((str(readme.relative_to(ROOT)), directory))
    return found


COMMANDS = readme_report_commands()


def test_the_study_readmes_give_report_commands():
    assert {d for _, d in COMMANDS} >= {str(s) for s in STUDIES}, COMMANDS


@pytest.mark.long
@pytest.mark.parametrize("readme,directory", COMMANDS, ids=[f"{r}:{d}" for r, d in COMMANDS])
def test_a_readmes_report_command_on_the_tree_as_shipped_remakes_its_report(readme, directory, tmp_path):
    """The command as a README gives it, run from the root of a copy of its directory as shipped
    (with every sub-study below it, such as docs/attacks/step-100): the committed report.md comes
    out unchanged."""
    shutil.copytree(ROOT / directory, tmp_path / directory, ignore=shutil.ignore_patterns("report.md", "figures"))
    env = {k: v for k, v in os.environ.items() if k != "COLUMNS"}
    result = subprocess.run([sys.executable, "-m", "consensus_swarm", "report", directory], cwd=tmp_path, env=env,
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / directory / "report.md").read_text() == (ROOT / directory / "report.md").read_text()


SCORE_PAGES = sorted(p.relative_to(ROOT) for p in (ROOT / "docs").glob("*/scores.py"))


def test_there_are_score_pages():
    assert {str(p) for p in SCORE_PAGES} >= {"docs/navigation/scores.py", "docs/speaker-listener/scores.py"}, SCORE_PAGES


@pytest.mark.parametrize("script", SCORE_PAGES, ids=[str(p) for p in SCORE_PAGES])
def test_a_score_page_is_what_its_records_make(script):
    """docs/*/scores.md (a study's lead table in normalised scores) is what its scores.py makes
    from the committed records and yardsticks."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"scores_{script.parent.name}", ROOT / script)
    scores = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(scores)
    assert scores.build() == (ROOT / script.parent / "scores.md").read_text()
