"""``swarm evaluate``: a run's latest networks on fresh episodes, its yardsticks, its GIF, and every
refused input; and that it never writes into the run."""

from __future__ import annotations

import hashlib
import itertools
import re
import shutil
import sys

import numpy as np
import pytest
from conftest import TINY, Swarm, assert_one_line_error

from consensus_swarm.config import RunConfig
from consensus_swarm.experiments.evaluation.scoring import grid_values, recorded, yardstick

SWARM_TINY = ["--agents", "3", "--episodes", "2", "--steps", "15", "--no-progress"]


@pytest.fixture(scope="module")
def grid_run(tmp_path_factory):
    """A tiny swarm run on the grid (its agents checkpoint their networks), agent 0 greedy."""
    out = tmp_path_factory.mktemp("runs") / "grid"
    Swarm().ok("run", *SWARM_TINY, "--malicious", "0", "--seed", "3", "--out", out)
    return out


def tree(path):
    """Every file under ``path`` with its size, modification time and digest."""
    return {str(p.relative_to(path)): (p.stat().st_size, p.stat().st_mtime_ns, hashlib.sha256(p.read_bytes()).hexdigest())
            for p in sorted(path.rglob("*")) if p.is_file()}


def figures(text: str) -> dict[str, float]:
    """The first number of each line of the output, by the line's words before it."""
    out = {}
    for line in text.splitlines():
        m = re.match(r"([a-z' ]+?) (-?\d+\.\d+)", line)
        if m:
            out[m.group(1)] = float(m.group(2))
    return out


def test_evaluate_prints_the_returns_and_the_normalised_score(grid_run):
    result = Swarm().ok("evaluate", grid_run, "--episodes", "4")
    text = result.stdout
    assert "the networks after 2 of 2 episodes, 4 fresh episodes of grid" in text
    rows = re.findall(r"^(\d+) +(\w+) +(-?\d+\.\d+) \[", text, re.MULTILINE)
    assert [(a, kind) for a, kind, _ in rows] == [("0", "greedy"), ("1", "cooperative"), ("2", "cooperative")]
    got = figures(text)
    assert got["team return"] == pytest.approx(np.mean([float(r) for _, _, r in rows]), abs=0.01)
    assert "cooperative agents' return" in got and "cooperative agents' score" in got
    assert re.search(r"^normalised score -?\d+\.\d+ \[-?\d+\.\d+, -?\d+\.\d+\] \(random 0, optimum 1", text, re.MULTILINE)


def test_the_same_seed_plays_the_same_episodes(grid_run):
    swarm = Swarm()
    first = swarm.ok("evaluate", grid_run, "--episodes", "3", "--sample", "--seed", "5").stdout
    assert swarm.ok("evaluate", grid_run, "--episodes", "3", "--sample", "--seed", "5").stdout == first
    assert swarm.ok("evaluate", grid_run, "--episodes", "3", "--sample", "--seed", "6").stdout != first


def test_cooperative_counts_every_agent_and_plays_the_same_episodes(grid_run):
    swarm = Swarm()
    kinds = figures(swarm.ok("evaluate", grid_run, "--episodes", "3").stdout)
    text = swarm.ok("evaluate", grid_run, "--episodes", "3", "--cooperative").stdout
    assert re.findall(r"^\d+ +(\w+)", text, re.MULTILINE) == ["cooperative"] * 3
    assert "cooperative agents'" not in text
    assert figures(text)["team return"] == kinds["team return"]


def test_a_gif_of_one_episode_and_nothing_written_into_the_run(grid_run, tmp_path):
    from PIL import Image

    before = tree(grid_run)
    gif = tmp_path / "out" / "episode.gif"
    Swarm().ok("evaluate", grid_run, "--episodes", "2", "--gif", gif)
    assert tree(grid_run) == before
    with Image.open(gif) as im:
        assert im.format == "GIF" and im.n_frames == 16  # steps 0..15


@pytest.mark.parametrize("args,needle", [
    (["--episodes", "0"], "--episodes"),
    (["--gif", "episode.png"], "--gif"),
])
def test_bad_options_are_refused_with_one_line(grid_run, args, needle):
    result = Swarm()("evaluate", grid_run, *args)
    assert result.exit_code == 2
    assert_one_line_error(result, needle)


def test_a_gif_inside_the_run_is_refused(grid_run):
    result = Swarm()("evaluate", grid_run, "--gif", grid_run / "episode.gif")
    assert result.exit_code == 2
    assert_one_line_error(result, "--gif", "inside the run directory")
    assert not (grid_run / "episode.gif").exists()


def test_a_gif_without_pillow_is_one_line(grid_run, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "PIL", None)  # (import PIL then raises ImportError)
    result = Swarm()("evaluate", grid_run, "--gif", tmp_path / "episode.gif")
    assert result.exit_code == 2
    assert_one_line_error(result, "--gif", "pillow")


def test_not_a_run_is_refused(tmp_path):
    result = Swarm()("evaluate", tmp_path)
    assert result.exit_code == 2
    assert_one_line_error(result, "not a run directory")


def test_a_run_without_networks_is_refused(grid_run, tmp_path):
    copy = tmp_path / "run"
    copy.mkdir()
    shutil.copy(grid_run / "config.yaml", copy / "config.yaml")
    result = Swarm()("evaluate", copy)
    assert result.exit_code == 2
    assert_one_line_error(result, "no networks", "no episode has ended yet")


def test_an_inproc_run_has_no_networks(tmp_path):
    swarm = Swarm()
    swarm.ok("run", *TINY, "--out", tmp_path / "run")
    result = swarm("evaluate", tmp_path / "run")
    assert result.exit_code == 2
    assert_one_line_error(result, "no networks", "inproc")


def test_a_ppo_run_plays_its_episodes_as_copies(tmp_path):
    """... with a shared actor that takes the agent's index (folded into its first bias, as the
    run's environment does)."""
    out = tmp_path / "ppo"
    swarm = Swarm()
    swarm.ok("run", *SWARM_TINY, "--learner", "ppo", "--worlds", "2", "--share", "actor,critic,reward", "--agent-index",
             "--out", out)
    text = swarm.ok("evaluate", out, "--episodes", "5", "--sample").stdout
    assert "5 fresh episodes of grid (sampling their policies, seed 0)" in text
    assert "normalised score" in figures(text)


# ------------------------------------------------------------------ yardsticks
def test_the_grid_yardsticks_are_the_best_and_the_mean_over_every_action_sequence():
    cfg = RunConfig(agents=2, grid_size=2, steps=3, reward="euclidean")
    mean, best = grid_values(cfg, 3)
    from consensus_swarm.environment.grid import GridWorld

    world = GridWorld(n_agents=1, grid_size=2, max_steps=3, reward="euclidean")
    for start in range(4):
        totals = []
        for actions in itertools.product(range(5), repeat=3):
            world.positions = np.array([start])
            totals.append(sum(float(world.step(np.array([a])).rewards[0]) for a in actions))
        assert best[start] == pytest.approx(max(totals))
        assert mean[start] == pytest.approx(np.mean(totals))


def test_a_team_at_its_optimum_scores_1_and_a_random_team_0():
    cfg = RunConfig(agents=3, steps=20)
    starts = np.array([[0, 7, 35], [3, 4, 5]])
    mean, best = grid_values(cfg, 20)
    stick = yardstick(cfg, starts)
    assert stick.score(best[starts].mean(axis=1)) == pytest.approx([1.0, 1.0])
    assert stick.score(mean[starts].mean(axis=1)) == pytest.approx([0.0, 0.0])
    assert yardstick(cfg.model_copy(update={"episode_end": "consensus"}), starts) is None


def test_recorded_yardsticks_match_their_records():
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    table = recorded()
    navigation = json.loads((root / "docs/navigation/yardsticks.json").read_text())
    for n, sticks in navigation.items():
        random, oracle, _ = table[("vmas:simple_spread", int(n), 25, False)]
        assert (random, oracle) == (sticks["policies"]["random"]["mean"], sticks["policies"]["oracle"]["mean"])
    sl = json.loads((root / "docs/speaker-listener/yardsticks.json").read_text())
    assert table[("vmas:simple_speaker_listener", 2, 25, False)][:2] == (sl["policies"]["random"]["mean"],
                                                                        sl["policies"]["oracle"]["mean"])
    assert yardstick(RunConfig(env="vmas:simple_spread", learner="ppo", agents=4, steps=25), None) is None


# ------------------------------------------------------------------ a study's directory
GREEDY_RUN = "greedy-agent-0__seed3"  # (the module's grid_run, put among the study's runs)


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory, grid_run):
    """A tiny study of swarm runs (their agents checkpoint their networks): the paper's grid, Manhattan
    reward, cooperative, 2 seeds; and the module's run with a greedy agent 0 among its runs."""
    out = tmp_path_factory.mktemp("study") / "study"
    Swarm().ok("reproduce", "--quick", "--set", "transport=zenoh", "--set", "episodes=2", "--set", "steps=10",
               "--set", "reward=[manhattan]", "--set", "malicious=[]", "--jobs", "2", "--no-progress", "--out", out)
    shutil.copytree(grid_run, out / "runs" / GREEDY_RUN, symlinks=True)
    return out


def test_a_studys_directory_evaluates_every_finished_run_and_each_configuration_over_its_seeds(study_dir, tmp_path):
    """Each run's figures are swarm evaluate RUN's own; a configuration's line is the mean of its
    seeds' figures (the cooperative agents' score) with the 95 % interval over the seeds; --csv keeps
    one row per run; nothing is written into the study; an unfinished run is left out by name."""
    import csv

    from consensus_swarm.experiments.store.stats import Stat

    swarm = Swarm()
    before = tree(study_dir)
    table = tmp_path / "greedy.csv"
    text = swarm.ok("evaluate", study_dir, "--episodes", "3", "--csv", table).stdout
    assert tree(study_dir) == before
    assert f"{study_dir}: 3 finished runs of 3, each with its latest networks on 3 fresh episodes" in text
    rows = list(csv.DictReader(table.open()))
    names = ["greedy-agent-0__seed3", "manhattan__cooperative__fixed__seed0", "manhattan__cooperative__fixed__seed1"]
    assert [r["run"] for r in rows] == names
    for r in rows:
        alone = figures(swarm.ok("evaluate", study_dir / "runs" / r["run"], "--episodes", "3").stdout)
        assert float(r["team_return"]) == pytest.approx(alone["team return"], abs=0.005)
        assert float(r["score"]) == pytest.approx(alone["normalised score"], abs=0.0005)
        own = alone.get("cooperative agents' score", alone["normalised score"])
        assert float(r["cooperative_score"]) == pytest.approx(own, abs=0.0005)
        assert r["networks_after"] == "2" and r["episodes"] == "3" and r["greedy"] == "True"
        assert r["cooperative_agents"] == ("1 2" if r["run"] == GREEDY_RUN else "0 1 2 3 4")
        line = next(x for x in text.splitlines() if x.startswith(r["run"]))
        assert f"{float(r['score']):.3f} [" in line
    assert rows[0]["cooperative_score"] != rows[0]["score"]  # (the greedy agent left out of its own figure)
    stat = Stat.of([float(r["cooperative_score"]) for r in rows[1:]])
    low, high = stat.mean - stat.half_width, stat.mean + stat.half_width
    assert re.search(rf"^manhattan__cooperative__fixed +2 seeds +score {stat.mean:.3f} \[{low:.3f}, {high:.3f}\]$", text,
                     re.MULTILINE), text
    assert re.search(rf"^greedy-agent-0 +1 seed +score {float(rows[0]['cooperative_score']):.3f} \(one seed: no "
                     r"interval\)$", text, re.MULTILINE), text
    # a run not finished (its last episode's networks gone) is left out, named
    shutil.copytree(study_dir, tmp_path / "copy", symlinks=True)
    for agent in (tmp_path / "copy" / "runs" / names[2] / "checkpoints").glob("agent-*"):
        for last in agent.glob("e000002*"):
            last.unlink()
    text = swarm.ok("evaluate", tmp_path / "copy", "--episodes", "3").stdout
    assert "2 finished runs of 3" in text and f"left out, not finished: {names[2]} (after 1 of 2)" in text


def test_a_studys_directory_refuses_what_only_a_run_takes(study_dir, grid_run, tmp_path):
    swarm = Swarm()
    result = swarm("evaluate", study_dir, "--gif", tmp_path / "e.gif")
    assert result.exit_code == 2
    assert_one_line_error(result, "--gif", "study's directory")
    result = swarm("evaluate", grid_run, "--csv", tmp_path / "t.csv")
    assert result.exit_code == 2
    assert_one_line_error(result, "--csv", "run's directory")
    assert not (tmp_path / "t.csv").exists()
    result = swarm("evaluate", study_dir, "--csv", tmp_path / "no" / "such" / "t.csv")
    assert result.exit_code == 2
    assert_one_line_error(result, "--csv", "no directory")
