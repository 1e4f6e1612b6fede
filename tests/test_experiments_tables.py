"""``swarm reproduce`` and ``swarm report`` beyond the paper's grid: the attacks grid end to end, runs
forked from the fork server, refused and failed configurations, the navigation grid's settings, the
statistics by hand and the tables' arithmetic on hand-made runs (the paper's grid:
tests/test_experiments.py).
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import Swarm, assert_one_line_error
from reports import check_figures, section, table_rows
from test_experiments import BUDGET, PNG_SIGNATURE, reproduced

from consensus_swarm.config import RunConfig, load_config_file
from consensus_swarm.coordinator.outputs import RunWriter, normalise, percent_increase
from consensus_swarm.coordinator.results import EpisodeResult
from consensus_swarm.experiments.reports.paper_tables import (
    PaperView,
    episode_end_table,
    paper_table,
    percent_table,
    with_without_table,
)
from consensus_swarm.experiments.reports.report import write_report
from consensus_swarm.experiments.running import executors
from consensus_swarm.experiments.running.grids import GridArguments, ReproduceError
from consensus_swarm.experiments.running.runner import MANIFEST
from consensus_swarm.experiments.store.data import load_results
from consensus_swarm.experiments.store.paper import PAPER_REWARDS, load_paper_results
from consensus_swarm.experiments.store.stats import Stat, difference
from consensus_swarm.swarm.studies import study_arguments


def grid(name: str, *sets: str, quick: bool = False):
    """The arguments of ``swarm reproduce --grid NAME --set KEY=VALUE ...``."""
    return study_arguments([], None, name, list(sets), quick)


ATTACKS = [*BUDGET, "--grid", "attacks", "--set", "seeds=1", "--set", "malicious=[0:byzantine]",
           "--set", "step-schedule.episodes=2", "--set", "step-schedule.steps=10"]


@pytest.fixture(scope="module")
def attack_grid(tmp_path_factory) -> Path:
    return reproduced(tmp_path_factory, "attacks", ATTACKS)


# ---------------------------------------------------------------------------- attacks grid
@pytest.mark.long
def test_attack_grid_and_its_report(attack_grid):
    manifest = json.loads((attack_grid / MANIFEST).read_text())
    assert manifest["arguments"]["grid"] == "attacks"
    names = manifest["configurations"]
    assert len(names) == 2 * 2 * 2 and "byzantine__step__ring-5__seed0" in names
    cfg = RunConfig.model_validate(load_config_file(attack_grid / "runs" / "byzantine__step__ring-5__seed0" / "config.yaml"))
    assert (cfg.learning.schedule, cfg.topology.name, cfg.episodes, cfg.steps) == ("step", "ring-5", 2, 10)
    assert cfg.malicious == ["0:byzantine"]
    report = (attack_grid / "report.md").read_text()
    assert "What each adversary kind does" in report
    for schedule in ("Episode schedule", "Step schedule"):
        rows = table_rows(section(report, schedule))
        assert {(r[0], r[1]) for r in rows} == {(k, g) for k in ("cooperative", "byzantine") for g in ("complete-5", "ring-5")}
        for row in rows:
            if row[0] != "cooperative":  # one seed: the difference is stated, not called
                assert row[5].endswith("(one seed: no interval)") and row[6] == "one seed: not called", row
    assert "no kind was run beside the cooperative baseline with two seeds or more" in section(report, "Findings")
    assert {"attacks_episode.png", "attacks_step.png"} <= set(check_figures(attack_grid, report))


@pytest.mark.long
def test_the_first_runs_of_a_study_get_its_own_report(attack_grid, tmp_path):
    """A study stopped after its first schedule and graph (one of each, which alone would read as a
    paper-grid directory) still gets the report of the grid its manifest names, and the rest is named missing."""
    first = tmp_path / "first"
    (first / "records").mkdir(parents=True)
    shutil.copy(attack_grid / MANIFEST, first / MANIFEST)
    kept = [p for p in (attack_grid / "records").glob("*__episode__complete-5__*.parquet")]
    assert len(kept) == 2
    for p in kept:
        shutil.copy(p, first / "records" / p.name)
    Swarm().ok("report", first)
    report = (first / "report.md").read_text()
    assert report.startswith("# What each adversary kind does")
    assert {(r[0], r[1]) for r in table_rows(section(report, "Episode schedule"))} == {
        ("cooperative", "complete-5"),
        ("byzantine", "complete-5"),
    }
    assert f"`{first}`: 6 of the grid's runs are not here" in section(report, "Runs missing")


def test_runs_forked_from_the_fork_server_give_the_bytes_of_fresh_programs(tmp_path, monkeypatch):
    """--executor local forks every run from a fork server that imported torch once, and each swarm
    run's own fork server from the run at once (runtime.forkserver.prestart), not as a fresh
    program importing torch again; where this process cannot be a subreaper, the runs and their
    fork servers start as fresh programs: the same files either way."""
    from consensus_swarm.runtime.forkserver import PRESTARTED_LINE

    args = [*BUDGET, "--set", "reward=[manhattan]", "--set", "seeds=1", "--set", "malicious=[0:greedy]", "--set",
            "transport=zenoh", "--jobs", "2"]
    Swarm().ok("reproduce", *args, "--out", tmp_path / "forked")
    monkeypatch.setattr("consensus_swarm.runtime.lifecycle.become_subreaper", lambda: False)
    Swarm().ok("reproduce", *args, "--out", tmp_path / "fresh")
    assert (tmp_path / "forked" / "logs" / "fork-server.log").exists()
    assert not (tmp_path / "fresh" / "logs" / "fork-server.log").exists()
    names = sorted(p.name for p in (tmp_path / "fresh" / "runs").iterdir())
    assert names == ["manhattan__cooperative__fixed__seed0", "manhattan__greedy__fixed__seed0"]
    for name in names:
        forked, fresh = tmp_path / "forked" / "runs" / name, tmp_path / "fresh" / "runs" / name
        assert (forked / "logs" / "fork-server.log").read_text().startswith(PRESTARTED_LINE)
        assert not (fresh / "logs" / "fork-server.log").read_text().startswith(PRESTARTED_LINE)
        for file in ("episodes.csv", "consensus.csv"):
            assert (forked / file).read_bytes() == (fresh / file).read_bytes()
        summaries = [{k: v for k, v in json.loads((d / "summary.json").read_text()).items() if k != "wall_time_seconds"}
                     for d in (forked, fresh)]
        assert summaries[0] == summaries[1]


# ----------------------------------------------------------------------- refused and failed
@pytest.mark.long
def test_failed_configuration_is_named_and_the_exit_is_non_zero(tmp_path, monkeypatch):
    """One configuration fails; the others (stand-ins that write a summary) complete."""
    failing = "manhattan__greedy__fixed__seed0"
    real = executors.run_command

    def fake(config_path: Path, run_dir: Path, resume: bool = False) -> list[str]:
        if run_dir.name == failing:
            return [sys.executable, "-c", "import sys; print('error: boom: the hub went away', file=sys.stderr); sys.exit(1)"]
        return real(config_path, run_dir, resume)

    monkeypatch.setattr(executors, "run_command", fake)
    out = tmp_path / "failing"
    result = Swarm()("reproduce", *BUDGET, "--set", "reward=[manhattan]", "--jobs", "3", "--out", out)
    assert result.exit_code == 1
    errors = [l for l in result.stderr.splitlines() if l.startswith("error:")]
    assert errors == [
        f"error: configuration {failing} failed: boom: the hub went away "
        f"(run dir {out / 'runs' / failing}, log {out / 'logs' / (failing + '.log')})"
    ]
    assert result.stderr.count("done  ") == 2 * 3 - 1


NAV = ["--grid", "navigation"]
PPO = [*NAV, "--set", "env=vmas:simple_spread", "--set", "agents=3", "--set", "learner=ppo", "--set", "worlds=4"]
BAD_ARGUMENTS = {
    "transport": (["--set", "transport=carrier-pigeon"], "--set transport"),
    "jobs": (["--jobs", "0"], "--jobs"),
    "seeds": (["--set", "seeds=0"], "--set seeds"),
    "grid": (["--grid", "everything"], "--grid"),
    "adversary": (["--set", "malicious=[0:sneaky]"], "--set malicious", "'sneaky'"),
    "adversary cooperative": (["--set", "malicious=[0:cooperative]"], "--set malicious", "not an adversary kind"),
    "reward": (["--set", "reward=[hamming]"], "--set reward", "'hamming'"),
    "episode end": (["--set", "episode-end=[sometimes]"], "--set episode-end"),
    "reward on attacks": (["--grid", "attacks", "--set", "reward=[manhattan]"], "--set reward", "(got ['manhattan'])"),
    "step steps": (["--grid", "attacks", "--set", "step-schedule.steps=0"], "--set step-schedule.steps"),
    "part 3 of 2": (["--part", "3/2"], "--part"),
    "part not a fraction": (["--part", "half"], "--part"),
    "executor": (["--executor", "slurm"], "--executor"),
    "ppo key": ([*PPO, "--set", "ppo-epoch=10"], "--set ppo-epoch", "not a setting of the navigation grid"),
    "ppo value": ([*PPO, "--set", "ppo-epochs=0"], "--set ppo-epochs"),
    "ppo without ppo": ([*NAV, "--set", "ppo-epochs=10"], "--set ppo-epochs", "learner: ppo"),
    "ppo minibatches": ([*PPO, "--set", "steps=5", "--set", "ppo-minibatches=1000"], "--set ppo-minibatches", "at most 20"),
    "address without ray": (["--address", "auto"], "--address"),
    "malicious agent out of range": ([*NAV, "--set", "agents=2", "--set", "malicious=[2:byzantine]"], "--set malicious",
                                     "choose 0 to 1"),
    "malicious agent on the paper grid": (["--set", "malicious=[1:greedy]"], "--set malicious", "agent 0"),
    "attack alone on the paper grid": (["--set", "attack-alone=true"], "--set attack-alone", "paper grid has no attack-alone"),
    "attack alone without none": ([*NAV, "--set", "aggregator=[metropolis]", "--set", "attack-alone=true"],
                                  "--set attack-alone", "aggregator none"),
    # the old flags: the key they set is named by the flag
    "old seeds": (["--seeds", "0"], "--seeds"),
    "old ppo key": ([*NAV, "--learner", "ppo", "--ppo", "epoch=10"], "--ppo epoch", "not a setting"),
    "old malicious agent": ([*NAV, "--agents", "2", "--malicious-agent", "2"], "choose 0 to 1"),
}


@pytest.mark.parametrize("case", BAD_ARGUMENTS.values(), ids=BAD_ARGUMENTS.keys())
def test_bad_reproduce_arguments_are_one_line_errors(tmp_path, case):
    args, *named = case
    result = Swarm()("reproduce", "--quick", *args, "--out", tmp_path / "a")
    assert_one_line_error(result, *named)
    assert result.exit_code == 2


def test_a_navigation_grid_takes_the_ppo_settings_it_is_given():
    """ppo-KEY: VALUE: in the manifest (and back), in the flags that remake the grid, in every
    run's configuration; a manifest from before it has the ppo defaults."""
    args = grid("navigation", "env=vmas:simple_spread", "agents=3", "learner=ppo", "worlds=4", "ppo-epochs=10",
                "ppo-actor-lr=1e-3", "ppo-normalise=false")
    assert args.ppo == (("actor_lr", 0.001), ("epochs", 10), ("normalise", False))
    assert GridArguments.from_json(json.loads(json.dumps(args.to_json()))) == args
    assert args.flags().endswith("--ppo actor_lr=0.001 --ppo epochs=10 --ppo normalise=false --transport zenoh")
    cfg = args.configurations()[0].run_config("inproc")
    assert (cfg.ppo.epochs, cfg.ppo.actor_lr, cfg.ppo.normalise, cfg.ppo.critic_lr) == (10, 0.001, False, 1e-3)
    old = {k: v for k, v in args.to_json().items() if k != "ppo"}
    assert GridArguments.from_json(old).ppo == () and GridArguments.from_json(old).configurations()[0].run_config(
        "inproc").ppo.epochs == 4


def test_a_navigation_grid_makes_the_agent_it_is_given_malicious():
    """malicious: [1:KIND]: every malicious configuration's run makes agent 1 malicious (and no
    other), in the manifest (and back) and in the flags; a manifest from before it: agent 0."""
    args = grid("navigation", "env=vmas:simple_speaker_listener", "agents=2", "learner=ppo", "worlds=4",
                "malicious=[1:byzantine]")
    runs = {c.mode: c.run_config("inproc") for c in args.configurations() if c.aggregator == "metropolis"}
    assert runs["byzantine"].malicious == ["1:byzantine"] and runs["cooperative"].malicious == []
    assert GridArguments.from_json(json.loads(json.dumps(args.to_json()))) == args
    assert args.describe()["malicious_agent"] == 1 and " --malicious-agent 1 --transport" in args.flags()
    old = {k: v for k, v in args.to_json().items() if k != "malicious_agent"}
    assert GridArguments.from_json(old).malicious_agent == 0
    before = [c for c in GridArguments.from_json(old).configurations() if c.mode == "byzantine"]
    assert [c.run_config("inproc").malicious for c in before] == [["0:byzantine"]] * len(before)
    assert "--malicious-agent" not in GridArguments.from_json(old).flags()


def test_a_navigation_grid_attacks_alone_on_request():
    """attack-alone: each adversary kind under the aggregator none as well (the harm without
    consensus), in the flags and the manifest (and back); without it, and in a manifest from before
    it, only the cooperative agents run under none, and the manifest is as it was."""
    given = ["env=vmas:simple_speaker_listener", "agents=2", "learner=ppo", "worlds=4", "malicious=[0:adversarial]",
             "aggregator=[metropolis, none]", "seeds=1"]
    plain, alone = grid("navigation", *given), grid("navigation", *given, "attack-alone=true")
    assert sorted(tuple(c.name.split("__")[:2]) for c in plain.configurations()) == [
        ("adversarial", "metropolis"), ("cooperative", "metropolis"), ("cooperative", "none")]
    assert sorted(tuple(c.name.split("__")[:2]) for c in alone.configurations()) == [
        ("adversarial", "metropolis"), ("adversarial", "none"), ("cooperative", "metropolis"), ("cooperative", "none")]
    run = next(c for c in alone.configurations() if c.name.startswith("adversarial__none")).run_config("inproc")
    assert (run.aggregator, run.malicious) == ("none", ["0:adversarial"])
    assert alone.flags().endswith(" --attack-alone --transport zenoh") and "--attack-alone" not in plain.flags()
    assert GridArguments.from_json(json.loads(json.dumps(alone.to_json()))) == alone
    assert "attack_alone" not in plain.to_json() and GridArguments.from_json(plain.to_json()) == plain
    assert alone.describe()["attack_alone"] is True and "attack_alone" not in plain.describe()


def test_a_directory_of_other_runs_or_another_manifest_is_refused(tmp_path):
    (tmp_path / "d" / "runs").mkdir(parents=True)
    assert_one_line_error(Swarm()("reproduce", "--quick", "--out", tmp_path / "d"), MANIFEST)
    (tmp_path / "e").mkdir()
    (tmp_path / "e" / MANIFEST).write_text(json.dumps({"version": 1, "arguments": {"seeds": 3}}))
    assert_one_line_error(Swarm()("reproduce", "--quick", "--out", tmp_path / "e"), "another version")


def test_report_refuses_a_directory_without_runs(tmp_path):
    swarm = Swarm()
    assert_one_line_error(swarm("report", tmp_path), str(tmp_path), "no complete runs")
    assert swarm("report", tmp_path).exit_code == 2
    assert_one_line_error(swarm("report", tmp_path / "missing"), "no such directory")


def test_presets_and_explicit_flags():
    paper = grid("paper")
    assert (paper.seeds, paper.episodes, paper.steps, paper.episode_end) == (5, 200, 1000, "fixed")
    assert paper.adversaries == ("greedy", "adversarial") and len(paper.configurations()) == 6 * 3 * 5
    quick = grid("paper", "transport=inproc", "seeds=3", quick=True)
    assert (quick.seeds, quick.episodes, quick.steps) == (3, 6, 60)
    both = grid("paper", "episode-end=[fixed, consensus]", "reward=[euclidean]", "malicious=[0:malicious]")
    assert both.adversaries == ("greedy",) and len(both.configurations()) == 2 * 2 * 5
    attacks = grid("attacks")
    assert (attacks.seeds, attacks.episodes, attacks.steps) == (5, 200, 1000)  # the shipped studies' sizes
    assert len(attacks.configurations()) == 6 * 2 * 2 * 5
    resilience = grid("resilience")
    assert (resilience.seeds, resilience.episodes, resilience.steps) == (5, 60, 1000)
    assert len(resilience.configurations()) == 7 * 5 * 2 * 5
    step = [c for c in attacks.configurations() if c.schedule == "step"][0]
    assert (step.episodes, step.steps) == (30, 200)
    assert GridArguments.from_json(json.loads(json.dumps(attacks.to_json()))) == attacks
    with pytest.raises(ReproduceError, match="--set steps"):
        grid("paper", "steps=0", quick=True)


# ------------------------------------------------------------------------------ statistics
def test_confidence_interval_by_hand():
    """Values 1, 2, 3: mean 2, s = 1, t(0.975, 2) = 4.302653, half-width 4.302653 / sqrt(3) = 2.484138."""
    s = Stat.of([1.0, 2.0, 3.0])
    assert (s.mean, s.std, s.n) == (2.0, 1.0, 3)
    assert s.half_width == pytest.approx(2.484138, abs=1e-6)
    assert s.text(2) == "2.00 ± 2.48"
    one = Stat.of([5.0])
    assert one.half_width is None and one.text(1) == "5.0"
    assert Stat.of([]) is None and Stat.of([float("nan")]) is None


def test_paired_difference_by_hand_and_when_it_is_called():
    """Paired by seed: differences (2, 3, 4): mean 3, s = 1, half-width 2.484138: [0.52, 5.48], called."""
    a = {0: 10.0, 1: 20.0, 2: 30.0}
    b = {0: 12.0, 1: 23.0, 2: 34.0}
    d = difference(a, b)
    assert d.paired and d.n == 3 and d.mean == pytest.approx(3.0)
    assert d.low == pytest.approx(3 - 2.484138, abs=1e-6) and d.high == pytest.approx(3 + 2.484138, abs=1e-6)
    assert d.called and d.sign == 1 and d.text(1) == "+3.0 [+0.5, +5.5]"
    # the same means, unpaired and noisy: differences (-8, 3, 14) straddle 0
    noisy = difference(a, {0: 2.0, 1: 23.0, 2: 44.0})
    assert noisy.mean == pytest.approx(3.0) and not noisy.called and noisy.sign == 0 and "within noise" in noisy.text(1)
    # identical runs (chebyshev and combined): difference exactly 0, not called
    same = difference(a, dict(a))
    assert (same.mean, same.low, same.high, same.called) == (0.0, 0.0, 0.0, False)
    # no common seeds: Welch's interval; x = (1, 3): var 2; y = (5, 7): var 2; se = sqrt(2/2 + 2/2) = sqrt 2, df = 2
    welch = difference({0: 1.0, 1: 3.0}, {5: 5.0, 6: 7.0})
    assert not welch.paired and welch.mean == 4.0
    assert welch.high - welch.mean == pytest.approx(4.302653 * np.sqrt(2), abs=1e-5)
    # the same from the two samples' means, variances and sizes (what compare.py reads off two reports)
    from consensus_swarm.experiments.store.stats import welch as from_summaries
    assert from_summaries(2.0, 2.0, 2, 6.0, 2.0, 2) == welch
    assert difference({0: 1.0}, {0: 2.0}).low is None  # one seed: no interval, nothing called


# ------------------------------------------------------------------------------ arithmetic
def test_normalisation_and_percent_increase_by_hand():
    np.testing.assert_allclose(normalise(np.array([-10.0, -5.0, 0.0])), [-1.0, -0.5, 0.0])
    np.testing.assert_allclose(normalise(np.array([-30.0, -10.0, -20.0])), [-1.0, 0.0, -0.5])
    np.testing.assert_array_equal(normalise(np.array([-20.0, -20.0])), [0.0, 0.0])
    assert percent_increase(-12.5, -10.0) == pytest.approx(20.0)
    # The paper: Euclidean vs Manhattan, team, Table I: 100 (-849.07 + 1641.68) / 1641.68 = +48.28 %
    assert percent_increase(-1641.68, -849.07) == pytest.approx(48.28, abs=0.005)


def test_paper_data_is_cited_and_its_percentages_follow_from_its_tables():
    paper = load_paper_results()
    cell = paper.cell(malicious=True, normalized=False, reward="manhattan", column="agent1")
    assert cell.value == -273.01 and cell.source == "Table II, row 'Manhattan Reward', column 'Agent 1'"
    assert paper.cell(malicious=False, normalized=True, reward="combined", column="team").value == -0.0409
    assert paper.timings["combined", False].value == 98.67 and paper.timings["combined", False].spread == 0.45
    assert len(paper.tables) == 4 * 5 * 6 and len(paper.percent_increase) == 16
    for (key, normalized, malicious), value in paper.percent_increase.items():
        base = paper.cell(malicious=malicious, normalized=normalized, reward="manhattan", column="team").value
        this = paper.cell(malicious=malicious, normalized=normalized, reward=key, column="team").value
        assert percent_increase(base, this) == pytest.approx(value.value, abs=0.01), (key, normalized, malicious)
    assert set(PAPER_REWARDS) == {k for k, _, _ in paper.percent_increase} | {"manhattan"}


def _hand_made_run(path: Path, reward: str, seed: int, rewards: list[list[float]], malicious: list[str] = (),
                   episode_end: str = "fixed", steps: int = 10) -> None:
    """A two-agent run directory with the given per-episode cumulative rewards (rows: episodes)."""
    episodes = len(rewards)
    cfg = RunConfig(agents=2, episodes=episodes, steps=10, reward=reward, seed=seed, malicious=list(malicious),
                    episode_end=episode_end).resolved()
    kinds = cfg.behaviours()
    with RunWriter(path, cfg.to_yaml(), n_agents=2, max_steps=10, save_trajectories=False) as writer:
        for e, row in enumerate(rewards):
            writer.episode(EpisodeResult([
                {"episode": e, "agent": i, "behaviour": kinds[i], "topology": "complete-2", "reward": r,
                 "steps": steps, "terminated": False, "final_distance": 2 - e, "time_on_target": 0.1 * e,
                 "all_on_target_step": 10 if e == episodes - 1 else None, "objective": r, "aggregator": "metropolis"}
                for i, r in enumerate(row)
            ], {}, [{"episode": e, "agent": i, "behaviour": kinds[i], "net": net, "disagreement": 0.0,
                     "distance_to_malicious": None, "missing": 0} for i in range(2) for net in ("critic", "reward")]))
        writer.finish(wall_time=4.0 + seed)


def test_tables_from_hand_made_runs(tmp_path):
    """Manhattan over two seeds and Euclidean over one, without a malicious agent; Manhattan with one.

    Manhattan seed 0: agent 1 (-10, -5, 0): mean -5, eq. (35) (-1, -0.5, 0): mean -0.5;
                      agent 2 (-20, -20, -20): mean -20, constant: 0.   Team -12.5, normalised -0.25.
    Manhattan seed 1: agent 1 (-6, -6, -3): mean -5, normalised (-1, -1, 0): -2/3;
                      agent 2 (-30, -10, -20): mean -20, normalised -0.5. Team -12.5, normalised -7/12.
    Over the two seeds (t(0.975, 1) = 12.7062): agent 1 normalised -7/12 = -0.5833, s = (1/6)/sqrt(2),
    half-width 12.7062 * s / sqrt(2) = 1.0589; team -12.5 ± 0 (no spread).
    Euclidean seed 0: team -10, normalised -0.25. Percent increase over Manhattan: 100 (-10 + 12.5) / 12.5 = +20 %.
    With the greedy agent 0, seeds 0, 1: team -10 and -11: differences +2.5, +1.5: mean +2, s = 0.7071,
    half-width 12.7062 * 0.7071 / sqrt(2) = 6.3531: [-4.35, +8.35], within noise.
    """
    runs = tmp_path / "runs"
    _hand_made_run(runs / "m0", "manhattan", 0, [[-10, -20], [-5, -20], [0, -20]])
    _hand_made_run(runs / "m1", "manhattan", 1, [[-6, -30], [-6, -10], [-3, -20]])
    _hand_made_run(runs / "e0", "euclidean", 0, [[-10, -15], [-10, -5], [-10, -10]])
    _hand_made_run(runs / "g0", "manhattan", 0, [[-10, -10], [-10, -10], [-10, -10]], ["0:greedy"])
    _hand_made_run(runs / "g1", "manhattan", 1, [[-11, -11], [-11, -11], [-11, -11]], ["0:greedy"])
    view = PaperView(load_results(tmp_path))
    paper = load_paper_results()
    _, rows = paper_table(view, paper, mode="cooperative", normalized=False)
    assert rows[0] == ["Manhattan", "ours (2 seeds)", "-5.00 ± 0.00", "-20.00 ± 0.00", "-12.50 ± 0.00"]
    assert rows[1] == ["", "paper (Table I)", "-1566.21", "-2011.39", "-1641.68"]
    assert rows[2] == ["Euclidean", "ours (1 seeds)", "-10.00", "-10.00", "-10.00"]
    _, rows = paper_table(view, paper, mode="cooperative", normalized=True)
    assert rows[0][2] == "-0.5833 ± 1.0589"
    _, rows = with_without_table(view, paper, "greedy")
    assert rows[0][:5] == ["Manhattan", "-12.5 ± 0.0", "-10.5 ± 6.4", "+2.0 [-4.4, +8.4], within noise", "within noise"]
    assert rows[0][7] == "-1641.68 → -2291.05"
    _, rows = percent_table(view, paper, "greedy")
    assert rows[0][0] == "Euclidean" and rows[0][1:3] == ["+20.00%", "+48.28%"]
    path = write_report(tmp_path)  # missing configurations and trajectories: n/a, no crash
    assert "n/a (no data)" in path.read_text()
    assert (tmp_path / "figures" / "rewards_manhattan.png").read_bytes()[:8] == PNG_SIGNATURE
    assert not (tmp_path / "figures" / "positions_manhattan.png").exists()


def _hand_made_world_run(path: Path, seed: int, share: str, aggregator: str, rewards: list[float],
                         malicious: list[str] = ()) -> None:
    """A two-agent run of mpe2's simple_spread whose agents earn ``rewards`` (one each) in every one of its 4 episodes."""
    from consensus_swarm.environment.mpe import SPREAD_MEASURES

    cfg = RunConfig(env="mpe:simple_spread", agents=2, episodes=4, steps=25, seed=seed, learner="ppo", share=share,
                    agent_index="actor" in share, aggregator=aggregator, malicious=list(malicious)).resolved()
    kinds = cfg.behaviours()
    with RunWriter(path, cfg.to_yaml(), n_agents=2, max_steps=25, save_trajectories=False,
                   measures=SPREAD_MEASURES) as writer:
        for e in range(4):
            writer.episode(EpisodeResult([
                {"episode": e, "agent": i, "behaviour": kinds[i], "topology": "complete-2", "reward": r, "steps": 25,
                 "terminated": False, "landmark_distance": 0.5, "collisions": 0, "objective": r, "aggregator": aggregator}
                for i, r in enumerate(rewards)
            ], {}, [{"episode": e, "agent": i, "behaviour": kinds[i], "net": net, "disagreement": 0.0,
                     "distance_to_malicious": None, "missing": 0} for i in range(2) for net in ("critic", "reward")]))
        writer.finish(wall_time=1.0)


def test_a_world_report_tells_the_sharings_apart_and_says_what_sharing_the_actor_does(tmp_path):
    """Private and shared actors under Metropolis, each cooperative and with an adversarial agent 0,
    and each agent alone (none), seeds 0 and 1 (t(0.975, 1) = 12.7062). The others' (agent 1's) reward:
    private, cooperative -10, -12; adversarial -15, -17 (harm -5, -5); shared, cooperative -8, -9
    (against private +2, +3: mean +2.5, s 0.7071, half-width 6.35, within noise); adversarial -20, -21
    (harm -12, -12: what sharing adds -7, -7, called); alone -11, -13 (consensus +1, +1 private,
    +3, +4 shared)."""
    from consensus_swarm.experiments.reports.world_report import WorldView, consensus_table, lead_table

    private, shared = "critic,reward", "actor,critic,reward"
    runs = tmp_path / "runs"
    for seed, (p, pa, sh, sha, alone) in enumerate([(-10, -15, -8, -20, -11), (-12, -17, -9, -21, -13)]):
        _hand_made_world_run(runs / f"p{seed}", seed, private, "metropolis", [p, p])
        _hand_made_world_run(runs / f"pa{seed}", seed, private, "metropolis", [0, pa], ["0:adversarial"])
        _hand_made_world_run(runs / f"s{seed}", seed, shared, "metropolis", [sh, sh])
        _hand_made_world_run(runs / f"sa{seed}", seed, shared, "metropolis", [0, sha], ["0:adversarial"])
        _hand_made_world_run(runs / f"n{seed}", seed, private, "none", [alone, alone])
    view = WorldView(load_results(tmp_path))
    _, rows = lead_table(view)
    found = {question: (d, answer) for _, question, d, answer in rows}
    assert found["consensus (metropolis, private actors) against each agent alone (none): team reward"] == (
        "+1.00 [+1.00, +1.00]", "consensus helps")
    assert found["consensus (metropolis, shared actors with the index) against each agent alone (none): team reward"] == (
        "+3.50 [-2.85, +9.85], within noise", "within noise")
    assert found["shared actors with the index against private actors under metropolis: team reward"] == (
        "+2.50 [-3.85, +8.85], within noise", "within noise")
    key = "a malicious agent (adversarial) under metropolis, {}: the other agents' reward, with minus without"
    assert found[key.format("private actors")] == ("-5.00 [-5.00, -5.00]", "it lowers it")
    assert found[key.format("shared actors with the index")] == ("-12.00 [-12.00, -12.00]", "it lowers it")
    assert found["a malicious agent (adversarial) under metropolis: its harm to the other agents' reward with shared "
                 "actors with the index minus its harm with private actors (what sharing the actor adds)"] == (
        "-7.00 [-7.00, -7.00]", "sharing adds to it")
    _, rows = consensus_table(view)
    assert [r[1] for r in rows] == ["none", "metropolis, private actors", "metropolis, shared actors with the index"]
    # the greedy scores of swarm evaluate DIR --csv DIR/greedy.csv: per configuration over its seeds
    columns = ["run", "configuration", "seed", "episodes", "greedy", "evaluation_seed", "team_return", "cooperative_score"]
    (tmp_path / "greedy.csv").write_text("\n".join([",".join(columns),
                                                    "p__seed0,p,0,50,True,0,-10.0,0.5", "p__seed1,p,1,50,True,0,-12.0,0.7",
                                                    "s__seed0,s,0,50,True,0,-8.0,0.9"]) + "\n")
    path = write_report(tmp_path)
    text = path.read_text()
    assert "metropolis, shared actors with the index" in text
    assert (tmp_path / "figures" / "learning_2.png").read_bytes()[:8] == PNG_SIGNATURE
    greedy = section(text, "3. Acting greedily")
    assert "| `p` | 2 | 0.600 ± 1.271 | -11.00 ± 12.71 |" in greedy and "| `s` | 1 | 0.900 | -8.00 |" in greedy  # 12.7062 * 0.1
    assert "same 50 fresh episodes (acting greedily, evaluation seed 0)" in greedy


def test_paper_findings_with_one_seed_call_nothing_and_say_why(tmp_path):
    """A study's first seed alone (a grid run in order of seeds, stopped early) has no interval:
    the findings must not count its differences as "within noise" nor test the paper's claim on it.
    Manhattan with two seeds: greedy lowers the team by 5 and 5.5 (called: [-8.4, -2.1]); Euclidean with one seed."""
    from consensus_swarm.experiments.reports.paper_findings import claim_findings, malicious_findings

    runs = tmp_path / "runs"
    _hand_made_run(runs / "m0", "manhattan", 0, [[-10, -10]])
    _hand_made_run(runs / "m1", "manhattan", 1, [[-10, -10]])
    _hand_made_run(runs / "g0", "manhattan", 0, [[-15, -15]], ["0:greedy"])
    _hand_made_run(runs / "g1", "manhattan", 1, [[-15.5, -15.5]], ["0:greedy"])
    _hand_made_run(runs / "e0", "euclidean", 0, [[-10, -10]])
    _hand_made_run(runs / "x0", "euclidean", 0, [[-20, -20]], ["0:greedy"])
    view = PaperView(load_results(tmp_path))
    assert claim_findings(view) == [
        "- The paper's claim holds for the greedy kind under 1 of 1 rewards (1 more with one seed: no interval, "
        "not tested) (section 3)."]
    (line,) = [x for x in malicious_findings(view, load_paper_results()) if x.startswith("- **greedy**")]
    assert (
        "the team reward is lower under 1, higher under 0, within noise under 0, without an interval (one seed) under 1;" in line
    )
    shutil.rmtree(runs / "m1")
    shutil.rmtree(runs / "g1")
    assert claim_findings(PaperView(load_results(tmp_path))) == [
        "- The paper's claim is not tested for the greedy kind: its 2 rewards have one seed, so no interval."]


def test_fixed_against_early_ending_episodes_by_hand(tmp_path):
    """Manhattan, seeds 0 and 1: fixed episodes give team -12 and -20, consensus-ending ones -4 and
    -5 (4 steps): ratios 3 and 4, mean 3.5; t(0.975, 1) = 12.7062, s = 0.7071, half-width 6.35."""
    runs = tmp_path / "runs"
    _hand_made_run(runs / "f0", "manhattan", 0, [[-12, -12]])
    _hand_made_run(runs / "f1", "manhattan", 1, [[-20, -20]])
    _hand_made_run(runs / "c0", "manhattan", 0, [[-4, -4]], episode_end="consensus", steps=4)
    _hand_made_run(runs / "c1", "manhattan", 1, [[-5, -5]], episode_end="consensus", steps=4)
    _, rows = episode_end_table(PaperView(load_results(tmp_path)))
    assert rows == [["Manhattan", "none", "-16.0 ± 50.8", "-4.5 ± 6.4", "3.50 ± 6.35", "4.0 ± 0.0",
                     "+0.00 [+0.00, +0.00], within noise", "+0.000 [+0.000, +0.000], within noise"]]
    text = write_report(tmp_path, figures=False).read_text()
    assert "4. What ending episodes at consensus does" in text and ("fixed episodes is 3.0x to 4.0x its value with episodes "
                                                                   "that end at consensus") in text


def test_early_ending_ratios_count_chebyshev_and_combined_once(tmp_path):
    """Chebyshev and combined runs that are identical (eq. (12) as printed) are one result: two seeds
    of each, with both episode ends, give two ratios (-12 / -4 and -20 / -5), not four."""
    runs = tmp_path / "runs"
    for key in ("chebyshev", "combined"):
        _hand_made_run(runs / f"{key}-f0", key, 0, [[-12, -12]])
        _hand_made_run(runs / f"{key}-f1", key, 1, [[-20, -20]])
        _hand_made_run(runs / f"{key}-c0", key, 0, [[-4, -4]], episode_end="consensus", steps=4)
        _hand_made_run(runs / f"{key}-c1", key, 1, [[-5, -5]], episode_end="consensus", steps=4)
    text = write_report(tmp_path, figures=False).read_text()
    assert ("fixed episodes is 3.0x to 4.0x its value with episodes that end at consensus (median 3.5x over 2 runs "
            "of every reward and mode (Chebyshev and combined counted once);") in text


def test_report_of_a_single_run(swarm, tmp_path):
    out = tmp_path / "one"
    swarm.ok("run", "--transport", "inproc", "--agents", "3", "--episodes", "3", "--steps", "10", "--malicious", "0:adversarial",
             "--no-progress", "--out", out)
    swarm.ok("report", out)
    text = (out / "report.md").read_text()
    assert "1 runs of 1 configurations" in text and "adversarial" in text



def test_report_names_the_reproduce_command_of_every_study_below_it(tmp_path):
    """A directory holding several studies (the paper's fixed and early-ending runs) names each command."""
    from consensus_swarm.experiments.reports.report_parts import manifest_line as _manifest_line

    made = {}
    for name, end in (("fixed", "fixed"), ("early", "consensus")):
        args = grid("paper", "seeds=3", f"episode-end=[{end}]", "transport=inproc")
        (tmp_path / name).mkdir()
        (tmp_path / name / MANIFEST).write_text(json.dumps({"arguments": args.to_json()}))
        made[name] = f"`swarm reproduce --out {tmp_path / name} {args.flags()}`"
    line = _manifest_line(tmp_path)
    assert line == f"Made by {made['early']}; {made['fixed']}."
    assert "--episode-end consensus" in made["early"] and "--episode-end fixed" in made["fixed"]
    assert _manifest_line(tmp_path / "fixed") == f"Made by {made['fixed']}."
    assert "not made by" in _manifest_line(tmp_path / "nothing-here")


def test_a_manifest_from_before_the_aggregators_reads_as_metropolis():
    args = grid("attacks", "transport=inproc", quick=True)
    old = {k: v for k, v in args.to_json().items() if k != "aggregators"}
    assert GridArguments.from_json(old) == args
    with pytest.raises(ValueError, match="fields"):
        GridArguments.from_json({**old, "bogus": 1})


def test_a_lead_tables_cell_states_each_verdict_once():
    from consensus_swarm.experiments.reports.markdown import NA, outcome
    from consensus_swarm.experiments.store.stats import difference

    noise = difference({0: 1.0, 1: 2.0, 2: 3.0}, {0: 1.5, 1: 1.5, 2: 3.5})
    assert outcome(noise, 1).startswith("within noise (+0.") and outcome(noise, 1).count("within noise") == 1
    assert outcome(difference({0: 1.0, 1: 2.0}, {0: -9.0, 1: -8.1}), 1).startswith("**hurts** -10.")
    assert outcome(difference({0: 1.0}, {0: 2.0}), 1) == "one seed: +1.0"
    assert outcome(None, 1) == NA


def test_a_normalised_score_puts_random_at_0_and_the_oracle_at_1():
    from consensus_swarm.experiments.reports.scores import normalised

    score = normalised(lambda r: r, random=-53.0, oracle=-32.0)
    assert score(-53.0) == 0.0 and score(-32.0) == 1.0 and abs(score(-42.5) - 0.5) < 1e-12


def test_what_consensus_adds_to_a_malicious_agents_harm_is_a_difference_of_paired_harms():
    """The world report's row of a kind run under none and under an aggregator (--attack-alone):
    (its harm under the aggregator) minus (its harm under none), each harm paired by seed, and the
    pair of harms paired by seed again; None where a group is missing."""
    from types import SimpleNamespace

    from consensus_swarm.experiments.reports.world_report import WorldView
    from consensus_swarm.experiments.store.stats import difference

    values = {("cooperative", "none"): [-31.0, -30.0, -32.0], ("adversarial", "none"): [-40.0, -39.0, -41.5],
              ("cooperative", "metropolis"): [-31.0, -31.5, -30.5], ("adversarial", "metropolis"): [-62.0, -65.0, -61.0]}

    class View(WorldView):
        def __init__(self, groups):
            self.groups = groups

        def group(self, mode, aggregator, agents, sharing=None):
            found = self.groups.get((mode, aggregator))
            return None if found is None else SimpleNamespace(by_seed=lambda measure, v=found: dict(enumerate(v)))

    d = View(values).harm_through_consensus("adversarial", "metropolis", 2, measure=None)
    alone = [a - c for a, c in zip(values[("adversarial", "none")], values[("cooperative", "none")])]
    together = [a - c for a, c in zip(values[("adversarial", "metropolis")], values[("cooperative", "metropolis")])]
    assert d == difference(dict(enumerate(alone)), dict(enumerate(together)))
    assert d.paired and d.n == 3 and abs(d.mean - (sum(together) - sum(alone)) / 3) < 1e-12 and d.high < 0
    assert View({k: v for k, v in values.items() if k != ("adversarial", "none")}).harm_through_consensus(
        "adversarial", "metropolis", 2, measure=None) is None
