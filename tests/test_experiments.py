"""``swarm reproduce`` and ``swarm report`` on the paper's grid end to end: its runs, records, report,
resumption, parts and refused arguments (the other grids, the statistics by hand and the tables'
arithmetic on hand-made runs: tests/test_experiments_tables.py, a file of its own so that another
worker takes it beside this one's module-scoped grid).

The end-to-end grids are cut to seconds (2 seeds, 2 episodes of 10 steps, in-process runs, 2 at a
time, a few rewards and kinds); every configuration runs as a real ``swarm run`` subprocess, then
the report is written from them.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import Swarm, assert_one_line_error
from reports import INTERVAL, check_figures, section, table_rows

from consensus_swarm.config import RunConfig, load_config_file
from consensus_swarm.experiments.running.runner import MANIFEST

BUDGET = ["--quick", "--set", "transport=inproc", "--set", "episodes=2", "--set", "steps=10", "--no-progress"]
PAPER = [*BUDGET, "--set", "reward=[chebyshev, combined]", "--set", "malicious=[0:greedy]"]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def paper_names() -> list[str]:
    return [f"{r}__{m}__fixed__seed{s}" for s in range(2) for r in ("chebyshev", "combined") for m in ("cooperative", "greedy")]


def reproduced(tmp_path_factory, name: str, args: list[str]) -> Path:
    """A grid's directory after ``swarm reproduce ARGS --jobs 2`` and ``swarm report``."""
    out = tmp_path_factory.mktemp("repro") / name
    Swarm().ok("reproduce", *args, "--jobs", "2", "--out", out)
    Swarm().ok("report", out)
    return out


@pytest.fixture(scope="module")
def paper_grid(tmp_path_factory) -> Path:
    return reproduced(tmp_path_factory, "paper", PAPER)


# ------------------------------------------------------------------------------ paper grid
def test_paper_grid_runs_every_configuration(paper_grid):
    manifest = json.loads((paper_grid / MANIFEST).read_text())
    assert manifest["arguments"]["grid"] == "paper" and manifest["arguments"]["seeds"] == 2
    assert manifest["arguments"]["episode_end"] == "fixed" and manifest["arguments"]["adversaries"] == ["greedy"]
    assert manifest["configurations"] == paper_names()
    assert sorted(p.name for p in (paper_grid / "runs").iterdir()) == sorted(paper_names())
    for name in paper_names():
        run = paper_grid / "runs" / name
        cfg = RunConfig.model_validate(load_config_file(run / "config.yaml"))
        reward, mode, end, _ = name.split("__")
        assert (cfg.reward, cfg.episode_end, cfg.agents) == (reward, end, 5)
        assert cfg.malicious == ([] if mode == "cooperative" else ["0:greedy"])
        assert cfg.topology.name == "complete-5" and (run / "consensus.csv").exists()


def test_paper_report_states_every_comparison_with_its_interval(paper_grid):
    report = (paper_grid / "report.md").read_text()
    findings = section(report, "Findings")
    assert "within noise" in findings and "counted once" in findings
    rows = table_rows(section(report, "The greedy malicious agent"))
    assert [r[0] for r in rows] == ["Chebyshev", "Combined"]
    for row in rows:
        assert re.fullmatch(INTERVAL, row[3]), row
        assert row[4] in ("within noise", "higher", "lower")
        assert re.fullmatch(INTERVAL, row[5]) and re.fullmatch(INTERVAL, row[6]), row
    measures = table_rows(section(report, "1. Behaviour"))
    assert len(measures) == 2 * 2 and {r[2] for r in measures} == {"fixed (paper)"}
    consensus = table_rows(section(report, "2. Consensus"))
    assert all(r[3].startswith("0.0000") for r in consensus)  # complete graph: cooperative agents agree exactly
    assert all(r[5] == "—" for r in consensus if r[1] == "none") and all(r[5] != "—" for r in consensus if r[1] == "greedy")
    table = table_rows(section(report, "average cumulative reward, no malicious agent"))
    assert [r[1] for r in table][:2] == ["ours (2 seeds)", "paper (Table I)"]
    why = section(report, "8. Where we agree")
    assert "-min(|dx|, |dy|)" in why and "identical, episode by episode, in 2 of 2 configurations" in why
    names = check_figures(paper_grid, report)
    for key in ("chebyshev", "combined"):
        for kind in ("positions", "rewards", "rewards_normalised", "consensus", "training"):
            assert f"{kind}_{key}.png" in names
    assert {"reward_independent_cooperative.png", "reward_independent_greedy.png"} <= set(names)


def test_rerun_skips_completed_configurations(paper_grid):
    stamps = {n: (paper_grid / "runs" / n / "summary.json").stat().st_mtime_ns for n in paper_names()}
    result = Swarm().ok("reproduce", *PAPER, "--out", paper_grid)
    assert f"skip  {len(stamps)} of {len(stamps)} configurations already complete" in result.stderr
    assert {n: (paper_grid / "runs" / n / "summary.json").stat().st_mtime_ns for n in paper_names()} == stamps


def test_every_run_leaves_its_record_and_the_report_of_the_records_alone_is_the_same(paper_grid, tmp_path):
    """records/<run>.parquet for every run; swarm report of a directory holding only the manifest
    and the records writes the very report the run directories gave (but the directory's name)."""
    assert sorted(p.stem for p in (paper_grid / "records").glob("*.parquet")) == sorted(paper_names())
    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copy(paper_grid / MANIFEST, alone / MANIFEST)
    shutil.copytree(paper_grid / "records", alone / "records")
    Swarm().ok("report", alone)
    assert (alone / "report.md").read_text().replace(str(alone), "DIR") == (paper_grid / "report.md").read_text().replace(
        str(paper_grid), "DIR"
    )
    assert sorted(p.name for p in (alone / "figures").iterdir()) == sorted(p.name for p in (paper_grid / "figures").iterdir())


def test_a_record_holds_what_the_report_reads_of_its_run(paper_grid):
    from consensus_swarm.experiments.store.data import load_recorded, load_run

    for name in paper_names()[:2]:
        run, record = load_run(paper_grid / "runs" / name), load_recorded(paper_grid / "records" / f"{name}.parquet")
        assert record.config == run.config and record.summary == run.summary and record.first_suspected == run.first_suspected
        for field in ("rewards", "objective", "steps", "terminated", "together", "final_distance", "time_on_target",
                      "disagreement", "to_malicious", "training"):
            np.testing.assert_array_equal(getattr(record, field), getattr(run, field), err_msg=field)
        assert (record.behaviours == run.behaviours).all()
        for episode in (1, 2):
            np.testing.assert_array_equal(record.episode_positions(episode), run.episode_positions(episode))


@pytest.mark.long
def test_a_grid_in_parts_makes_the_whole_and_a_missing_part_is_named(paper_grid, tmp_path):
    """--part 1/2 and 2/2 in two directories (two machines): their records together give the
    report of the whole grid; the report of part 1 alone names the runs of part 2 as missing."""
    parts = [tmp_path / f"part{k}" for k in (1, 2)]
    for k, out in enumerate(parts, 1):
        result = Swarm().ok("reproduce", *PAPER, "--part", f"{k}/2", "--jobs", "2", "--out", out)
        assert f"configurations of part {k}/2 complete" in result.stderr
    names = [sorted(p.stem for p in (out / "records").glob("*.parquet")) for out in parts]
    assert sorted(names[0] + names[1]) == sorted(paper_names()) and not set(names[0]) & set(names[1])
    whole = tmp_path / "whole"
    shutil.copytree(parts[0], whole, ignore=shutil.ignore_patterns("runs", "logs", "configs"))
    for record in (parts[1] / "records").glob("*.parquet"):
        shutil.copy(record, whole / "records")
    Swarm().ok("report", whole)

    def numbers(report: Path, directory: Path) -> str:  # (the runs' wall times, section 6, are another run's)
        text = report.read_text().replace(str(directory), "DIR")
        return re.sub(r"## 6\. Execution time.*?(?=^## 7\.)", "", text, flags=re.S | re.M)

    assert numbers(whole / "report.md", whole) == numbers(paper_grid / "report.md", paper_grid)
    Swarm().ok("report", parts[0])
    missing = section((parts[0] / "report.md").read_text(), "Runs missing")
    assert f"{len(names[1])} of the grid's runs are not here (part 2/2 of swarm reproduce --part)" in missing
    # and the part's command, run again, sees its part complete: it never runs the other part
    assert (
        "skip  4 of 4 configurations already complete"
        in Swarm().ok("reproduce", *PAPER, "--part", "1/2", "--out", parts[0]).stderr
    )


def test_incomplete_configuration_is_deleted_and_rerun(paper_grid, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(paper_grid, copy)
    victim = copy / "runs" / "combined__greedy__fixed__seed0"
    summary = json.loads((victim / "summary.json").read_text())
    (victim / "summary.json").write_text(json.dumps({**summary, "episodes": 1}))  # as an interrupted run leaves it
    (victim / "stale-marker").write_text("from the interrupted run")
    result = Swarm().ok("reproduce", *PAPER, "--out", copy)
    assert f"skip  {len(paper_names()) - 1} of {len(paper_names())}" in result.stderr and f"rerun {victim.name}" in result.stderr
    assert not (victim / "stale-marker").exists()
    # the same seed on the same code gives the same numbers again
    assert (victim / "episodes.csv").read_bytes() == (paper_grid / "runs" / victim.name / "episodes.csv").read_bytes()


def test_a_damaged_record_is_named_unreadable_and_run_again(paper_grid, tmp_path):
    """A record that cannot be read is here but unusable: the report names it with the reader's
    reason (never as "not here"), and swarm reproduce on the same --out runs it again."""
    copy = tmp_path / "copy"
    shutil.copytree(paper_grid, copy, ignore=shutil.ignore_patterns("runs", "logs", "configs"))
    victim = copy / "records" / "combined__greedy__fixed__seed0.parquet"
    victim.write_bytes(victim.read_bytes()[: len(victim.read_bytes()) // 2])  # as a disk or a copy cut short leaves it
    Swarm().ok("report", "--no-figures", copy)  # (the text alone: what this test reads)
    report = (copy / "report.md").read_text()
    unused = section(report, "Runs not used")
    assert f"{victim}: unreadable record, not Parquet (" in unused and "Runs missing" not in report
    assert "n/a (not drawn: swarm report --no-figures)" in report
    result = Swarm().ok("reproduce", *PAPER, "--out", copy)
    assert f"rerun {victim.stem}: {victim}: unreadable record, not Parquet (" in result.stderr
    assert f"skip  {len(paper_names()) - 1} of {len(paper_names())}" in result.stderr
    Swarm().ok("report", "--no-figures", copy)
    assert "Runs not used" not in (copy / "report.md").read_text()


@pytest.mark.parametrize("change", [["episodes=3"], ["transport=zenoh"], ["seeds=3"], ["episode-end=[fixed, consensus]"]])
def test_different_arguments_are_refused_with_one_line(paper_grid, change):
    result = Swarm()("reproduce", *PAPER, "--set", *change, "--out", paper_grid)  # (the last --set of a key wins)
    assert_one_line_error(result, MANIFEST, "--episodes 2 --steps 10", "--out", "--seeds 2")
