"""``swarm run``: the run directory it writes, the numbers in it, and every refused input."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
import yaml
from conftest import TINY, assert_one_line_error
from scipy.io import loadmat

from consensus_swarm.coordinator.outputs import normalise, percent_increase
from consensus_swarm.environment.rewards import make_reward

REQUIRED_COLUMNS = ["episode", "agent", "behaviour", "reward", "steps", "final_distance"]


def read_csv(path):
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        return reader.fieldnames, list(reader)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """One tiny run with trajectories: 3 agents, 3 episodes, at most 15 steps, agent 0 malicious."""
    from conftest import Swarm

    out = tmp_path_factory.mktemp("runs") / "tiny"
    Swarm().ok("run", *TINY, "--episodes", "3", "--seed", "4", "--malicious", "0", "--save-trajectories",
               "--out", str(out))
    return out


# ------------------------------------------------------------------ outputs
def test_run_directory_files(tiny_run):
    names = {p.name for p in tiny_run.iterdir()}
    assert {"config.yaml", "episodes.csv", "summary.json", "trajectories.npz", "trajectories.mat"} <= names


def test_episodes_csv(tiny_run):
    columns, rows = read_csv(tiny_run / "episodes.csv")
    assert columns[: 2] == ["episode", "agent"]
    assert set(REQUIRED_COLUMNS) <= set(columns)
    assert {"terminated", "time_on_target", "topology"} <= set(columns)
    assert len(rows) == 3 * 3
    assert [(int(r["episode"]), int(r["agent"])) for r in rows] == [(e, i) for e in range(3) for i in range(3)]
    assert [r["behaviour"] for r in rows[:3]] == ["greedy", "cooperative", "cooperative"]
    for r in rows:
        steps = int(r["steps"])
        assert 1 <= steps <= 15
        assert float(r["reward"]) <= 0  # Manhattan rewards are never positive
        assert float(r["reward"]) >= -10 * steps  # nor below the farthest cell's every step
        assert 0 <= int(r["final_distance"]) <= 10
        assert 0.0 <= float(r["time_on_target"]) <= 1.0


def test_config_yaml_records_the_run(tiny_run):
    cfg = yaml.safe_load((tiny_run / "config.yaml").read_text())
    assert cfg["agents"] == 3 and cfg["episodes"] == 3 and cfg["steps"] == 15
    assert cfg["seed"] == 4 and cfg["malicious"] == ["0:greedy"] and cfg["transport"] == "inproc"
    assert cfg["reward"] == "manhattan" and cfg["learning"]["schedule"] == "episode"
    # the topology is inlined, so the file alone reproduces the run
    assert cfg["topology"]["agents"] == 3
    assert sorted(map(tuple, cfg["topology"]["edges"])) == [(0, 1), (0, 2), (1, 2)]


def test_config_yaml_reproduces_the_run(swarm, tiny_run, tmp_path):
    again = tmp_path / "again"
    swarm.ok("run", "--config", str(tiny_run / "config.yaml"), "--out", str(again), "--no-progress")
    assert (again / "episodes.csv").read_bytes() == (tiny_run / "episodes.csv").read_bytes()
    assert yaml.safe_load((again / "config.yaml").read_text()) == yaml.safe_load((tiny_run / "config.yaml").read_text())


def test_config_file_with_flag_overrides(swarm, tmp_path):
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("agents: 4\nepisodes: 2\nsteps: 10\nseed: 1\ntransport: inproc\nlearning:\n  critic_steps: 5\n")
    out = tmp_path / "out"
    swarm.ok("run", "--config", str(cfg), "--agents", "3", "--schedule", "step", "--out", str(out), "--no-progress")
    written = yaml.safe_load((out / "config.yaml").read_text())
    assert written["agents"] == 3  # the flag wins
    assert written["steps"] == 10 and written["seed"] == 1  # the file's values stay
    assert written["learning"]["critic_steps"] == 5 and written["learning"]["schedule"] == "step"


def test_summary_json(tiny_run):
    summary = json.loads((tiny_run / "summary.json").read_text())
    _, rows = read_csv(tiny_run / "episodes.csv")
    assert summary["episodes"] == 3
    assert isinstance(summary["wall_time_seconds"], float) and summary["wall_time_seconds"] > 0
    assert [a["agent"] for a in summary["agents"]] == [0, 1, 2]
    for a in summary["agents"]:
        mine = np.array([float(r["reward"]) for r in rows if int(r["agent"]) == a["agent"]])
        assert a["mean_reward"] == pytest.approx(mine.mean())
        lo, hi = mine.min(), mine.max()
        by_hand = np.zeros(3) if hi == lo else (mine - lo) / (hi - lo) - 1
        assert a["mean_normalized_reward"] == pytest.approx(by_hand.mean())
        assert -1.0 <= a["mean_normalized_reward"] <= 0.0
    team = summary["team"]
    assert team["mean_reward"] == pytest.approx(np.mean([a["mean_reward"] for a in summary["agents"]]))
    assert team["mean_normalized_reward"] == pytest.approx(np.mean([a["mean_normalized_reward"] for a in summary["agents"]]))
    assert summary["agents"][0]["behaviour"] == "greedy"


def test_trajectories(tiny_run):
    E, T, N = 3, 15, 3
    npz = np.load(tiny_run / "trajectories.npz")
    mat = loadmat(tiny_run / "trajectories.mat")
    _, rows = read_csv(tiny_run / "episodes.csv")
    assert npz["positions"].shape == (E, T + 1, N)
    for key in ("actions", "rewards", "predicted_rewards"):
        assert npz[key].shape == (E, T, N), key
    assert npz["lengths"].shape == (E,)
    for key in ("positions", "actions", "rewards", "predicted_rewards"):
        np.testing.assert_array_equal(mat[key], npz[key])
    np.testing.assert_array_equal(np.ravel(mat["lengths"]), npz["lengths"])
    check_trajectories(npz, rows, grid=6, n=N)


def check_trajectories(npz, rows, grid, n):
    """Trajectory arrays agree with episodes.csv and the world's rules; padding is -1 / NaN."""
    reward = make_reward("manhattan")
    target = grid * grid - 1
    for e, length in enumerate(npz["lengths"]):
        mine = [r for r in rows if int(r["episode"]) == e]
        assert int(mine[0]["steps"]) == length
        pos, act = npz["positions"][e], npz["actions"][e]
        rew, pred = npz["rewards"][e], npz["predicted_rewards"][e]
        # inside the episode: real cells, actions, rewards on the post-move positions
        assert np.all((pos[: length + 1] >= 0) & (pos[: length + 1] < grid * grid))
        assert np.all((act[:length] >= 0) & (act[:length] < 5))
        rows_, cols = np.divmod(pos[1 : length + 1], grid)
        np.testing.assert_allclose(rew[:length], reward(np.abs(rows_ - (grid - 1.0)), np.abs(cols - (grid - 1.0))))
        assert np.all(np.isfinite(pred[:length]))
        for r in mine:
            i = int(r["agent"])
            assert float(r["reward"]) == pytest.approx(rew[:length, i].sum())
            row_i, col_i = divmod(int(pos[length, i]), grid)
            assert int(r["final_distance"]) == abs(row_i - (grid - 1)) + abs(col_i - (grid - 1))
            assert float(r["time_on_target"]) == pytest.approx(np.mean(pos[1 : length + 1, i] == target))
        # past the end: padding
        assert np.all(pos[length + 1 :] == -1)
        assert np.all(act[length:] == -1)
        assert np.all(np.isnan(rew[length:])) and np.all(np.isnan(pred[length:]))


@pytest.mark.parametrize("schedule", ["episode", "step"])
def test_trajectories_of_episodes_that_end_early_are_padded(swarm, tmp_path, schedule):
    """Two agents on a 2x2 grid reach the consensus cell together within a few steps."""
    out = tmp_path / "early"
    swarm.ok("run", "--transport", "inproc", "--agents", "2", "--grid-size", "2", "--episodes", "4", "--steps", "30",
             "--seed", "0", "--schedule", schedule, "--save-trajectories", "--no-progress", "--out", str(out),
             "--episode-end", "consensus")
    npz = np.load(out / "trajectories.npz")
    _, rows = read_csv(out / "episodes.csv")
    assert npz["positions"].shape == (4, 31, 2)
    assert np.any(npz["lengths"] < 30), npz["lengths"]  # so the padding below is exercised
    for e, length in enumerate(npz["lengths"]):
        if length < 30:
            assert np.all(npz["positions"][e, length] == 3)  # ended because both are on cell 3
            assert all(r["terminated"] == "True" for r in rows if int(r["episode"]) == e)
            assert all(r["all_on_target_step"] == str(length) for r in rows if int(r["episode"]) == e)
    check_trajectories(npz, rows, grid=2, n=2)


def test_fixed_episodes_run_every_step(swarm, tmp_path):
    """The default, the paper's setting: the same 2x2 world runs all 30 steps of every episode
    and records when both agents first stood on the cell together."""
    out = tmp_path / "fixed"
    swarm.ok("run", "--transport", "inproc", "--agents", "2", "--grid-size", "2", "--episodes", "4", "--steps", "30",
             "--seed", "0", "--save-trajectories", "--no-progress", "--out", str(out))
    npz = np.load(out / "trajectories.npz")
    _, rows = read_csv(out / "episodes.csv")
    assert npz["lengths"].tolist() == [30] * 4
    assert {r["steps"] for r in rows} == {"30"} and {r["terminated"] for r in rows} == {"False"}
    together = [r for r in rows if r["all_on_target_step"]]
    assert together  # 2 agents on 4 cells meet on the cell within 30 steps
    for r in together:
        e, t = int(r["episode"]), int(r["all_on_target_step"])
        assert np.all(npz["positions"][e, t] == 3) and not np.any(np.all(npz["positions"][e, 1:t] == 3, axis=1))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["first_episode_all_on_target"] == min(int(r["episode"]) for r in together)


def test_no_trajectories_unless_asked(swarm, tmp_path):
    out = tmp_path / "plain"
    swarm.ok("run", *TINY, "--out", str(out))
    assert not (out / "trajectories.npz").exists() and not (out / "trajectories.mat").exists()


# ---------------------------------------------------------------- equations
@pytest.mark.parametrize(
    "r,expected",
    [
        ([-10.0, -5.0, 0.0], [-1.0, -0.5, 0.0]),
        ([-300.0, -100.0, -200.0, -400.0], [-2 / 3, 0.0, -1 / 3, -1.0]),  # min -400, spread 300
        ([2.0, 6.0], [-1.0, 0.0]),
        ([-7.0, -7.0, -7.0], [0.0, 0.0, 0.0]),  # no spread: all 0 (documented choice)
    ],
)
def test_normalise_eq_35(r, expected):
    np.testing.assert_allclose(normalise(np.array(r)), expected, atol=1e-15)


def test_normalise_maps_into_minus_one_zero():
    r = np.random.default_rng(0).normal(-500, 100, size=200)
    z = normalise(r)
    assert z.min() == -1.0 and z.max() == 0.0
    np.testing.assert_allclose(z, (r - r.min()) / (r.max() - r.min()) - 1)


@pytest.mark.parametrize(
    "initial,final,expected",
    [(-100.0, -50.0, 50.0), (-200.0, -250.0, -25.0), (10.0, 15.0, 50.0), (4.0, 1.0, -75.0), (-3.0, -3.0, 0.0)],
)
def test_percent_increase(initial, final, expected):
    assert percent_increase(initial, final) == pytest.approx(expected)
    assert math.isclose(percent_increase(initial, final), 100 * (final - initial) / abs(initial))


# ------------------------------------------------------------ refused input
def out_args(tmp_path):
    return ["--out", str(tmp_path / "never")]


BAD_FLAGS = {
    "agents 1": (["--agents", "1"], "--agents"),
    "episodes 0": (["--episodes", "0"], "--episodes"),
    "steps 0": (["--steps", "0"], "--steps"),
    "reward bogus": (["--reward", "bogus"], "--reward"),
    "n-norm 2": (["--reward", "n-norm", "--n-norm", "2"], "--n-norm"),
    "malicious 7 of 5": (["--agents", "5", "--malicious", "7"], "malicious"),
    "malicious twice": (["--malicious", "1", "--malicious", "1"], "malicious"),
    "schedule bogus": (["--schedule", "bogus"], "--schedule"),
    "transport bogus": (["--transport", "carrier-pigeon"], "--transport"),
    "grid too small": (["--agents", "5", "--grid-size", "2"], "agents"),
    "unknown topology": (["--topology", "no-such-graph"], "no-such-graph"),
    "n-norm inf": (["--reward", "n-norm", "--n-norm", "inf"], "--n-norm"),
    "liveness inf": (["--liveness", "inf"], "--liveness"),
    "timeout nan": (["--timeout", "nan"], "--timeout"),
    "rollout bogus": (["--rollout", "sideways"], "--rollout"),
    "environment rollout, step schedule": (["--schedule", "step", "--rollout", "environment"], "--rollout"),
}


@pytest.mark.parametrize("args,field", BAD_FLAGS.values(), ids=BAD_FLAGS.keys())
def test_bad_flags_are_refused_with_one_line(swarm, tmp_path, args, field):
    base = ["run", "--transport", "inproc", "--no-progress", "--episodes", "1", "--steps", "5"]
    result = swarm(*base, *args, *out_args(tmp_path))
    assert_one_line_error(result, field)
    assert not (tmp_path / "never").exists()


def test_an_empty_out_path_is_refused(swarm, tmp_path, monkeypatch):
    """``--out ''`` would otherwise write the run into the current directory."""
    monkeypatch.chdir(tmp_path)
    for command in (["run", "--transport", "inproc", "--no-progress", "--episodes", "1", "--steps", "5"],
                    ["reproduce", "--quick", "--set", "transport=inproc"]):
        assert_one_line_error(swarm(*command, "--out", ""), "--out", "empty path")
    assert list(tmp_path.iterdir()) == []


def test_topology_with_the_wrong_agent_count(swarm, tmp_path):
    graph = tmp_path / "four.yaml"
    graph.write_text("agents: 4\nedges:\n  - [0, 1]\n  - [1, 2]\n  - [2, 3]\n")
    result = swarm("run", *TINY, "--topology", str(graph), *out_args(tmp_path))
    assert_one_line_error(result, str(graph), "4 agents", "3")
    assert not (tmp_path / "never").exists()
    # and the same graph is fine for 4 agents
    swarm.ok("run", *TINY, "--agents", "4", "--topology", str(graph), "--out", str(tmp_path / "ok"))


BAD_CONFIGS = {
    "malformed YAML": ("agents: [3\nepisodes: 2\n", "not valid YAML"),
    "unknown key": ("agents: 3\nbogus_key: 1\n", "bogus_key"),
    "unknown learning key": ("learning:\n  critic_lr: 0.01\n  momentum: 0.9\n", "momentum"),
    "bad value": ("agents: 3\nepisodes: -1\n", "episodes"),
    "not a mapping": ("- agents\n- 3\n", "mapping"),
    "learning a word": ("learning: abc\n", "learning: must be a mapping"),
    "learning a list": ("learning: [1, 2]\n", "learning: must be a mapping"),
    "inline graph of wrong size": ("agents: 3\ntopology:\n  agents: 4\n  edges: [[0, 1], [1, 2], [2, 3]]\n", "4 agents"),
}


@pytest.mark.parametrize("text,needle", BAD_CONFIGS.values(), ids=BAD_CONFIGS.keys())
def test_bad_config_files_are_refused_with_one_line(swarm, tmp_path, text, needle):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(text)
    result = swarm("run", "--config", str(cfg), "--transport", "inproc", "--no-progress", *out_args(tmp_path))
    line = assert_one_line_error(result, needle)
    if needle != "4 agents":
        assert str(cfg) in line  # names the file
    assert not (tmp_path / "never").exists()


def test_missing_config_file(swarm, tmp_path):
    result = swarm("run", "--config", str(tmp_path / "nope.yaml"), "--transport", "inproc", *out_args(tmp_path))
    assert_one_line_error(result, "nope.yaml")


def test_an_out_directory_holding_a_run_is_refused_and_untouched(swarm, tmp_path):
    out = tmp_path / "run"
    swarm.ok("run", *TINY, "--seed", "1", "--save-trajectories", "--out", str(out))
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in out.iterdir() if p.is_file()}
    assert "episodes.csv" in before and "summary.json" in before
    for extra in ([], ["--seed", "2"], ["--schedule", "step", "--agents", "4"]):
        result = swarm("run", *TINY, *extra, "--out", str(out))
        assert_one_line_error(result, "--out", str(out))
    after = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in out.iterdir() if p.is_file()}
    assert after == before


def test_an_out_path_that_is_a_file_is_refused(swarm, tmp_path):
    path = tmp_path / "file"
    path.write_text("keep me")
    assert_one_line_error(swarm("run", *TINY, "--out", str(path)), "--out")
    assert path.read_text() == "keep me"


def test_an_empty_out_directory_is_used(swarm, tmp_path):
    out = tmp_path / "empty"
    out.mkdir()
    swarm.ok("run", *TINY, "--out", str(out))
    assert (out / "episodes.csv").exists()


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["run", "--agents", "abc"], "--agents"),
        (["run", "--episodes", "1.5"], "--episodes"),
        (["run", "--bogus"], "--bogus"),
        (["topology", "show"], "file"),
    ],
)
def test_usage_errors_of_the_swarm_script_are_one_line(monkeypatch, capsys, argv, needle):
    """Errors the command-line parser itself catches (types, unknown flags) go through ``main``."""
    from consensus_swarm.swarm.cli import main

    monkeypatch.setattr("sys.argv", ["swarm", *argv])
    with pytest.raises(SystemExit) as info:
        main()
    assert info.value.code != 0
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], lines


def test_the_liveness_bound_grows_with_the_swarm_unless_given():
    """5 s up to 20 agents; N/4 above (a hundred processes on two cores stay silent longer than 5 s
    when they all train at once); a given bound is kept, and survives config.yaml."""
    from consensus_swarm.config import RunConfig

    assert RunConfig(agents=20).liveness == 5.0
    big = RunConfig(agents=100, grid_size=15)
    assert big.liveness == 25.0 and RunConfig.model_validate(big.model_dump()).liveness == 25.0
    assert RunConfig(agents=100, grid_size=15, liveness=3).liveness == 3.0
