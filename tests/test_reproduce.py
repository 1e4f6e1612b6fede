"""``swarm reproduce`` and ``swarm report``: the paper's grid end to end, resumption, and the tables' arithmetic.

The end-to-end grid is the ``--quick`` preset cut further (1 seed, 3 episodes of at most 15
steps, in-process runs, 2 at a time): all 12 configurations run as real ``swarm run``
subprocesses, then the report is written from them. The arithmetic of Tables I-V is checked on
hand-made run directories whose averages, eq. (35) values and percent increases are computed by
hand below.
"""

from __future__ import annotations

import json
import re
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from conftest import Swarm, assert_one_line_error
from coordinator import experiments
from coordinator.experiments import GRID_REWARDS, MANIFEST, GridArguments, ReproduceError
from coordinator.outputs import RunWriter, normalise, percent_increase
from coordinator.results import EpisodeResult
from coordinator.paper_results import PAPER_REWARDS, load_paper_results
from coordinator.report import load_results, paper_percent_from_tables, percent_table, reward_table, write_report
from protocol.config import RunConfig, load_config_file

QUICK = ["--quick", "--transport", "inproc", "--episodes", "2", "--steps", "10", "--no-progress"]
KEYS = ["manhattan", "euclidean", "5-norm", "chebyshev", "combined", "chebyshev-true"]
NUMBER = r"-?\d+\.\d+(?: ± \d+\.\d+)?"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def names(seeds: int = 1) -> list[str]:
    return [f"{r}__{m}__seed{s}" for s in range(seeds) for r in GRID_REWARDS for m in ("cooperative", "malicious")]


@pytest.fixture(scope="module")
def grid(tmp_path_factory) -> Path:
    """A quick reproduction and its report, shared by the tests of this module (they only read it)."""
    out = tmp_path_factory.mktemp("repro") / "quick"
    swarm = Swarm()
    swarm.ok("reproduce", *QUICK, "--jobs", "2", "--out", out)
    swarm.ok("report", out)
    return out


def section(report: str, title: str) -> str:
    """The text under the heading that starts with ``title``, up to the next heading of any level."""
    match = re.search(rf"^#+ {re.escape(title)}.*?$(.*?)(?=^#)", report, re.S | re.M)
    assert match, f"no section {title!r} in the report"
    return match.group(1)


def table_rows(text: str) -> list[list[str]]:
    """The body rows of the first markdown table in ``text``, as lists of cells."""
    lines = [l for l in text.splitlines() if l.startswith("|")]
    assert len(lines) >= 3, f"no table in {text[:200]!r}"
    return [[c.strip() for c in l.strip("|").split("|")] for l in lines[2:]]


# ------------------------------------------------------------------------------ end to end
def test_reproduce_runs_every_configuration_as_a_run_directory(grid):
    manifest = json.loads((grid / MANIFEST).read_text())
    assert manifest["arguments"] == {"seeds": 1, "episodes": 2, "steps": 10, "transport": "inproc"}
    assert manifest["configurations"] == names()
    assert sorted(p.name for p in (grid / "runs").iterdir()) == sorted(names())
    for name in names():
        run = grid / "runs" / name
        assert json.loads((run / "summary.json").read_text())["episodes"] == 2
        assert (run / "trajectories.npz").exists()
        cfg = RunConfig.model_validate(load_config_file(run / "config.yaml"))
        reward, mode, _ = name.split("__")
        assert (cfg.reward, cfg.malicious, cfg.agents, cfg.n_norm) == (reward, ["0:greedy"] if mode == "malicious" else [], 5, 5.0)
        assert cfg.topology.name == "complete-5" and len(cfg.topology.edges) == 10


def test_report_has_every_table_with_a_number_in_every_cell(grid):
    report = (grid / "report.md").read_text()
    for title in ("Table I:", "Table II:", "Table III:", "Table IV:"):
        rows = table_rows(section(report, title))
        ours = [r for r in rows if r[1].startswith("ours")]
        paper = [r for r in rows if r[1].startswith("paper")]
        assert [r[0] for r in ours] == ["Manhattan", "Euclidean", "5-norm", "Chebyshev", "Combined", "true Chebyshev"]
        for row in ours:
            assert len(row) == 2 + 5 + 1
            assert all(re.fullmatch(NUMBER, c) for c in row[2:]), row
        for row in paper[:5]:
            assert all(re.fullmatch(NUMBER, c) for c in row[2:]), row
        assert paper[5][2:] == ["—"] * 6  # true Chebyshev is not in the paper
    for row in table_rows(section(report, "Table V:")):
        assert re.fullmatch(NUMBER, row[1]) and re.fullmatch(NUMBER, row[2]), row
    for row in table_rows(section(report, "Percent increase")):
        assert all(re.fullmatch(r"[+-]\d+\.\d+%", c) for c in row[1::2]), row
    measures = table_rows(section(report, "Reward-independent measures"))
    assert len(measures) == 12
    for row in measures:
        assert all(re.fullmatch(NUMBER, c) for c in row[3:7]), row
        assert re.fullmatch(NUMBER, row[8]) and (re.fullmatch(NUMBER + r"(?: \(\d/\d seeds\))?", row[7]) or row[7] == "never")
    agreement = section(report, "Orderings of the team reward")
    assert agreement.count("paper Manhattan < Euclidean < 5-norm < Chebyshev < Combined") == 4
    why = section(report, "Why the numbers differ")
    assert "-min(|dx|, |dy|)" in why and "identical, episode by episode, for 2 of 2" in why
    assert "n/a" not in section(report, "Table I:") + section(report, "Table V:")


def test_report_writes_every_figure_as_a_png(grid):
    report = (grid / "report.md").read_text()
    expected = [f"{kind}_{key}.png" for key in KEYS for kind in ("positions", "rewards", "rewards_normalised")]
    expected += ["normalised_averages.png", "reward_independent.png"]
    assert sorted(p.name for p in (grid / "figures").iterdir()) == sorted(expected)
    for name in expected:
        path = grid / "figures" / name
        assert path.read_bytes()[:8] == PNG_SIGNATURE
        assert path.stat().st_size > 10_000, name
        with Image.open(path) as image:
            image.verify()
        with Image.open(path) as image:
            assert min(image.size) > 300, (name, image.size)
        assert f"](figures/{name})" in report


def test_rerun_skips_completed_configurations(grid):
    stamps = {n: (grid / "runs" / n / "summary.json").stat().st_mtime_ns for n in names()}
    result = Swarm().ok("reproduce", *QUICK, "--out", grid)
    assert "skip  12 of 12 configurations already complete" in result.stderr
    assert {n: (grid / "runs" / n / "summary.json").stat().st_mtime_ns for n in names()} == stamps


def test_incomplete_configuration_is_deleted_and_rerun(grid, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(grid, copy)
    victim = copy / "runs" / "euclidean__malicious__seed0"
    summary = json.loads((victim / "summary.json").read_text())
    (victim / "summary.json").write_text(json.dumps({**summary, "episodes": 1}))  # as an interrupted run leaves it
    (victim / "stale-marker").write_text("from the interrupted run")
    others = {n: (copy / "runs" / n / "summary.json").stat().st_mtime_ns for n in names() if n != victim.name}
    result = Swarm().ok("reproduce", *QUICK, "--out", copy)
    assert "skip  11 of 12" in result.stderr and f"rerun {victim.name}" in result.stderr
    assert not (victim / "stale-marker").exists()
    assert json.loads((victim / "summary.json").read_text())["episodes"] == 2
    assert {n: (copy / "runs" / n / "summary.json").stat().st_mtime_ns for n in others} == others
    # the same seed on the same code gives the same numbers again
    assert (victim / "episodes.csv").read_bytes() == (grid / "runs" / victim.name / "episodes.csv").read_bytes()


@pytest.mark.parametrize("change", [["--episodes", "3"], ["--transport", "zenoh"], ["--seeds", "2"]])
def test_different_arguments_are_refused_with_one_line(grid, change):
    args = QUICK + change  # typer takes the last of a repeated option
    result = Swarm()("reproduce", *args, "--out", grid)
    line = assert_one_line_error(result, MANIFEST, "--episodes 2 --steps 10", "--out")
    assert "--seeds 1" in line


def test_failed_configuration_is_named_and_the_exit_is_non_zero(tmp_path, monkeypatch):
    """One configuration fails; the others (stand-ins that write a summary) complete."""
    failing = "euclidean__malicious__seed0"

    def fake(config_path: Path, run_dir: Path) -> list[str]:
        if run_dir.name == failing:
            return [sys.executable, "-c", "import sys; print('error: boom: the hub went away', file=sys.stderr); sys.exit(1)"]
        script = "import json, pathlib, sys; d = pathlib.Path(sys.argv[1]); d.mkdir(parents=True); (d / 'summary.json').write_text(json.dumps({'episodes': 2}))"
        return [sys.executable, "-c", script, str(run_dir)]

    monkeypatch.setattr(experiments, "run_command", fake)
    out = tmp_path / "failing"
    result = Swarm()("reproduce", *QUICK, "--jobs", "3", "--out", out)
    assert result.exit_code == 1
    errors = [l for l in result.stderr.splitlines() if l.startswith("error:")]
    assert errors == [
        f"error: configuration {failing} failed: boom: the hub went away "
        f"(run dir {out / 'runs' / failing}, log {out / 'logs' / (failing + '.log')})"
    ]
    assert result.stderr.count("done  ") == 11


def test_report_refuses_a_directory_without_runs(tmp_path):
    swarm = Swarm()
    assert_one_line_error(swarm("report", tmp_path), str(tmp_path), "no complete runs")
    assert swarm("report", tmp_path).exit_code == 2
    assert_one_line_error(swarm("report", tmp_path / "missing"), "no such directory")


def test_bad_reproduce_arguments_are_one_line_errors(tmp_path):
    swarm = Swarm()
    assert_one_line_error(swarm("reproduce", "--quick", "--transport", "carrier-pigeon", "--out", tmp_path / "a"), "--transport")
    assert_one_line_error(swarm("reproduce", "--quick", "--jobs", "0", "--out", tmp_path / "b"), "--jobs")
    assert_one_line_error(swarm("reproduce", "--quick", "--seeds", "0", "--out", tmp_path / "c"), "--seeds")
    (tmp_path / "d" / "runs").mkdir(parents=True)
    assert_one_line_error(swarm("reproduce", "--quick", "--out", tmp_path / "d"), MANIFEST)


def test_quick_preset_and_explicit_flags():
    assert GridArguments.resolve(seeds=None, episodes=None, steps=None, transport="zenoh", quick=False) == GridArguments(3, 200, 1000, "zenoh")
    assert GridArguments.resolve(seeds=None, episodes=None, steps=None, transport="inproc", quick=True) == GridArguments(1, 6, 60, "inproc")
    assert GridArguments.resolve(seeds=2, episodes=3, steps=None, transport="inproc", quick=True) == GridArguments(2, 3, 60, "inproc")
    with pytest.raises(ReproduceError, match="--steps"):
        GridArguments.resolve(seeds=None, episodes=None, steps=0, transport="inproc", quick=True)
    assert len(GridArguments(3, 200, 1000, "zenoh").configurations()) == 6 * 2 * 3


# ------------------------------------------------------------------------------ arithmetic
def test_normalisation_and_percent_increase_by_hand():
    """Eq. (35) and section IV-E's ``100 (final - initial) / |initial|``."""
    np.testing.assert_allclose(normalise(np.array([-10.0, -5.0, 0.0])), [-1.0, -0.5, 0.0])
    np.testing.assert_allclose(normalise(np.array([-30.0, -10.0, -20.0])), [-1.0, 0.0, -0.5])
    np.testing.assert_array_equal(normalise(np.array([-20.0, -20.0])), [0.0, 0.0])
    assert percent_increase(-12.5, -10.0) == pytest.approx(20.0)
    assert percent_increase(-10.0, -12.5) == pytest.approx(-25.0)
    # The paper: Euclidean vs Manhattan, team, Table I: 100 (-849.07 + 1641.68) / 1641.68 = +48.28 %
    assert percent_increase(-1641.68, -849.07) == pytest.approx(48.28, abs=0.005)


def test_paper_data_is_cited_and_its_percentages_follow_from_its_tables():
    paper = load_paper_results()
    cell = paper.cell(malicious=True, normalized=False, reward="manhattan", column="agent1")
    assert cell.value == -273.01 and cell.source == "Table II, row 'Manhattan Reward', column 'Agent 1'"
    assert paper.cell(malicious=False, normalized=True, reward="combined", column="team").value == -0.0409
    assert paper.timings["combined", False].value == 98.67 and paper.timings["combined", False].spread == 0.45
    assert paper.percent_increase["combined", True, True].value == 34.33
    assert len(paper.tables) == 4 * 5 * 6 and len(paper.percent_increase) == 16
    for (key, normalized, malicious), value in paper.percent_increase.items():
        recomputed = paper_percent_from_tables(paper, key, malicious=malicious, normalized=normalized)
        assert recomputed == pytest.approx(value.value, abs=0.01), (key, normalized, malicious)
    assert set(PAPER_REWARDS) == {k for k, _, _ in paper.percent_increase} | {"manhattan"}


def _hand_made_run(path: Path, reward: str, seed: int, rewards: list[list[float]]) -> None:
    """A two-agent run directory with the given per-episode cumulative rewards (rows: episodes)."""
    episodes = len(rewards)
    cfg = RunConfig(agents=2, episodes=episodes, steps=10, reward=reward, seed=seed).resolved()
    with RunWriter(path, cfg.to_yaml(), n_agents=2, max_steps=10, save_trajectories=False) as writer:
        for e, row in enumerate(rewards):
            writer.episode(EpisodeResult([
                {"episode": e, "agent": i, "behaviour": "cooperative", "topology": "complete-2", "reward": r,
                 "steps": 10, "terminated": e == episodes - 1, "final_distance": 2 - e, "time_on_target": 0.1 * e,
                 "all_on_target_step": 10 if e == episodes - 1 else None, "objective": r}
                for i, r in enumerate(row)
            ], {}, []))
        writer.finish(wall_time=4.0 + seed)


def test_tables_from_hand_made_runs(tmp_path):
    """Manhattan over two seeds and Euclidean over one, without a malicious agent only.

    Manhattan seed 0: agent 1 (-10, -5, 0): mean -5, eq. (35) (-1, -0.5, 0): mean -0.5;
                      agent 2 (-20, -20, -20): mean -20, constant: 0.   Team -12.5, normalised -0.25.
    Manhattan seed 1: agent 1 (-6, -6, -3): mean -5, normalised (-1, -1, 0): -2/3;
                      agent 2 (-30, -10, -20): mean -20, normalised -0.5. Team -12.5, normalised -7/12.
    Over seeds (sample std): agent 1 -5 ± 0, normalised -7/12 = -0.5833 ± (1/6)/sqrt(2) = 0.1179; agent 2
    normalised -0.25 ± 0.5/sqrt(2) = 0.3536; team normalised -5/12 = -0.4167 ± (1/3)/sqrt(2) = 0.2357.
    Euclidean seed 0: agent 1 (-10, -10, -10), agent 2 (-15, -5, -10): team -10, normalised (0 - 0.5)/2 = -0.25.
    Percent increase over Manhattan: 100 (-10 + 12.5) / 12.5 = +20 %; after eq. (35):
    100 (-0.25 + 5/12) / (5/12) = +40 %.
    """
    runs = tmp_path / "runs"
    _hand_made_run(runs / "m0", "manhattan", 0, [[-10, -20], [-5, -20], [0, -20]])
    _hand_made_run(runs / "m1", "manhattan", 1, [[-6, -30], [-6, -10], [-3, -20]])
    _hand_made_run(runs / "e0", "euclidean", 0, [[-10, -15], [-10, -5], [-10, -10]])
    results = load_results(tmp_path)
    paper = load_paper_results()

    _, rows = reward_table(results, paper, malicious=False, normalized=False)
    assert rows[0] == ["Manhattan", "ours (2 seeds)", "-5.00 ± 0.00", "-20.00 ± 0.00", "-12.50 ± 0.00"]
    assert rows[1] == ["", "paper (Table I)", "-1566.21", "-2011.39", "-1641.68"]
    assert rows[2] == ["Euclidean", "ours (1 seed)", "-10.00", "-10.00", "-10.00"]
    assert rows[4][:2] == ["5-norm", "ours"] and rows[4][2:] == ["n/a"] * 3
    _, rows = reward_table(results, paper, malicious=False, normalized=True)
    assert rows[0] == ["Manhattan", "ours (2 seeds)", "-0.5833 ± 0.1179", "-0.2500 ± 0.3536", "-0.4167 ± 0.2357"]
    assert rows[2][2:] == ["0.0000", "-0.5000", "-0.2500"]
    _, rows = reward_table(results, paper, malicious=True, normalized=False)
    assert rows[0][2:] == ["n/a"] * 3

    _, rows = percent_table(results, paper)
    euclidean = rows[0]
    assert euclidean[0] == "Euclidean"
    assert euclidean[1:3] == ["+20.00%", "+48.28%"] and euclidean[5:7] == ["+40.00%", "+0.97%"]
    assert euclidean[3] == "n/a" and euclidean[7] == "n/a"  # no runs with the malicious agent

    path = write_report(tmp_path)  # missing configurations and trajectories: n/a, no crash
    text = path.read_text()
    assert "n/a" in section(text, "Table II:") and "n/a (no data)" in text
    for name in ("rewards_manhattan", "rewards_normalised_euclidean", "normalised_averages", "reward_independent"):
        assert (tmp_path / "figures" / f"{name}.png").read_bytes()[:8] == PNG_SIGNATURE
    assert not (tmp_path / "figures" / "positions_manhattan.png").exists()
