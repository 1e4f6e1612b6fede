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
