"""Worlds beyond the grid (``--env mpe:NAME``, ``--env MODULE:FACTORY``): PettingZoo's own API test
on what the tool wraps, the same numbers on both transports and both rollouts, simple_spread's
measures against their definition, the adversarial kind off the grid, and every env the tool
cannot run refused with one line before any process starts."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import Swarm, assert_one_line_error
from swarmtools import run

pytest.importorskip("mpe2")

HERE = Path(__file__).parent
TABLES = ("episodes.csv", "consensus.csv", "training.csv", "suspicion.csv")


@pytest.fixture(autouse=True)
def _tests_on_the_path(monkeypatch):
    """``--env worlds:...`` imports this folder's worlds.py, here and in every process a run starts."""
    monkeypatch.syspath_prepend(str(HERE))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))


def test_pettingzoo_parallel_api_of_every_world_wrapped():
    from pettingzoo.test import parallel_api_test
    from worlds import corridor

    from consensus_swarm.environment.mpe import factory

    parallel_api_test(factory("simple_spread", 3, 25, {})(), num_cycles=60)
    parallel_api_test(corridor(), num_cycles=60)


def test_a_world_of_mpe_gives_its_spaces_state_and_positions():
    from types import SimpleNamespace

    from consensus_swarm.environment.registry import make_world, spaces_of

    cfg = SimpleNamespace(env="mpe:simple_spread", env_options={}, agents=3, steps=25, seed=4, continuous_actions=False,
                          batched=lambda: False)  # (the paper learner's: one world per episode)
    spaces = spaces_of(cfg)
    assert (spaces.agents, spaces.actions, spaces.observation, spaces.state, spaces.shared) == (3, 5, 18, 54, False)
    world = make_world(cfg)
    world.reset(0)
    first = (world.state().copy(), world.agent_positions().copy(), world.scenery().copy())
    assert world.observations().shape == (3, 18) and first[1].shape == (3, 2) and first[2].shape == (3, 2)
    world.reset(0)  # an episode starts from the seed of the run and the episode: the same twice
    for a, b in zip(first, (world.state(), world.agent_positions(), world.scenery()), strict=True):
        np.testing.assert_array_equal(a, b)
    world.reset(1)
    assert not np.array_equal(first[1], world.agent_positions())


def test_the_ppo_learners_copies_of_a_pettingzoo_world_have_the_time_in_their_state():
    """Under ppo the state of an mpe (or any PettingZoo) world ends with t / steps, as a VMAS
    world's does; the paper learner's state is the world's own."""
    from types import SimpleNamespace

    from consensus_swarm.environment.registry import make_batch, make_world, spaces_of

    cfg = SimpleNamespace(env="mpe:simple_spread", env_options={}, agents=3, steps=25, seed=4, continuous_actions=False,
                          batched=lambda: True, worlds=2)  # (ppo's: rounds of copies)
    assert spaces_of(cfg).state == 54 + 1
    batch, alone = make_batch(cfg), make_world(SimpleNamespace(**{**vars(cfg), "batched": lambda: False}))
    batch.reset(0)
    for t in range(25):
        state = batch.state()
        assert state.shape == (2, 55) and state.dtype == np.float32
        np.testing.assert_array_equal(state[:, -1], np.float32(t / 25))
        batch.step(np.zeros((2, 3), dtype=np.int64), np.ones(2, dtype=bool))
    np.testing.assert_array_equal(batch.state()[:, -1], np.float32(1.0))
    # the rest of the state is the world's own
    batch.worlds[0].reset_seeded(7)
    alone.reset_seeded(7)
    np.testing.assert_array_equal(batch.worlds[0].state()[:-1], alone.state())


def runs(tmp_path: Path, name: str, args: list[str], swarm_rollout: str, inproc_rollout: str) -> tuple[Path, Path]:
    zen, inp = tmp_path / f"{name}-zenoh", tmp_path / f"{name}-inproc"
    common = ["--no-progress", "--save-trajectories", *args]
    r = run("run", "--out", str(zen), *common, "--rollout", swarm_rollout, timeout=300)
    assert r.returncode == 0, r.stderr
    r = run("run", "--out", str(inp), *common, "--transport", "inproc", "--rollout", inproc_rollout, timeout=300)
    assert r.returncode == 0, r.stderr
    for table in TABLES:
        assert (zen / table).read_bytes() == (inp / table).read_bytes(), table
    with np.load(zen / "trajectories.npz") as z, np.load(inp / "trajectories.npz") as i:
        assert sorted(z.files) == sorted(i.files)
        for key in z.files:
            np.testing.assert_array_equal(z[key], i[key])
    return zen, inp


SPREAD = ["--env", "mpe:simple_spread", "--agents", "4", "--episodes", "2", "--steps", "12", "--seed", "5"]


def test_simple_spread_gives_the_same_numbers_on_the_swarm_and_in_one_process(clean):
    """An adversarial agent under trimmed-mean, the swarm's environment rollout against lockstep
    in one process; a byzantine one under median, the swarm in lockstep against an environment rollout."""
    zen, _ = runs(clean, "adversarial", [*SPREAD, "--malicious", "0:adversarial", "--aggregator", "trimmed-mean"],
                  "environment", "lockstep")
    header = (zen / "episodes.csv").read_text().splitlines()[0]
    assert header.split(",")[7:9] == ["landmark_distance", "collisions"]
    runs(clean, "byzantine", [*SPREAD, "--malicious", "2:byzantine", "--aggregator", "median"], "lockstep", "environment")


def test_a_world_defined_in_a_test_file_runs_everywhere_with_the_same_numbers(clean):
    runs(clean, "corridor", ["--env", "worlds:corridor", "--agents", "3", "--episodes", "3", "--steps", "40",
                             "--malicious", "1:strategic"], "environment", "lockstep")


def test_simple_speaker_listener_under_the_paper_learner_gives_the_same_numbers_everywhere(clean):
    """Unlike agents (a speaker observing 3 values with Discrete(3), a listener observing 11 with
    Discrete(5)) under the paper learner, a malicious listener named by its world's name: the
    swarm's environment rollout against lockstep in one process; its names and goal_distance in
    episodes.csv, the mean over the steps of the listener's distance to the goal landmark."""
    zen, _ = runs(clean, "listener", ["--env", "mpe:simple_speaker_listener", "--agents", "2", "--episodes", "2", "--steps",
                                      "12", "--seed", "3", "--malicious", "listener_0:adversarial"], "environment", "lockstep")
    lines = (zen / "episodes.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[:3] == ["episode", "agent", "name"] and "goal_distance" in header
    rows = [dict(zip(header, line.split(","), strict=True)) for line in lines[1:]]
    assert [(r["name"], r["behaviour"]) for r in rows[:2]] == [("speaker_0", "cooperative"), ("listener_0", "adversarial")]
    with np.load(zen / "trajectories.npz") as z:
        positions, scenery = z["positions"][0], z["scenery"][0]  # episode 0: (T+1, 2, 2), the 3 landmarks
    from consensus_swarm.environment.mpe import factory
    from consensus_swarm.environment.world import episode_seed

    env = factory("simple_speaker_listener", 2, 12, {})()
    env.reset(seed=episode_seed(3, 0, 0))
    goal = env.unwrapped.world.agents[0].goal_b.state.p_pos
    expected = np.linalg.norm(positions[1:, 1] - goal, axis=-1).mean()
    assert float(rows[0]["goal_distance"]) == pytest.approx(expected, rel=1e-9)
    assert any(np.allclose(goal, mark) for mark in scenery)


def test_simple_spreads_measures_are_its_benchmark_data(swarm, tmp_path):
    """landmark_distance: the mean over the steps s_1..s_T of each landmark's distance to its
    nearest agent, from the run's own positions and landmarks; collisions: at most one per other agent and step."""
    out = tmp_path / "run"
    swarm.ok("run", *SPREAD, "--transport", "inproc", "--no-progress", "--save-trajectories", "--out", out)
    rows = [line.split(",") for line in (out / "episodes.csv").read_text().splitlines()[1:]]
    with np.load(out / "trajectories.npz") as z:
        for e in range(2):
            T = int(z["lengths"][e])
            agents, landmarks = z["positions"][e, 1:T + 1], z["scenery"][e]  # (T, N, 2), (L, 2)
            gaps = np.linalg.norm(agents[:, :, None, :] - landmarks[None, None, :, :], axis=-1)  # (T, N, L)
            expected = gaps.min(axis=1).mean()
            got = [float(r[7]) for r in rows if r[0] == str(e)]
            assert got == [got[0]] * 4 and abs(got[0] - expected) < 1e-9
            assert all(0 <= int(r[8]) <= 3 * T for r in rows if r[0] == str(e))


def test_simple_spreads_measures_equal_the_scenarios_own_benchmark_data():
    """The measures are computed from the world, not by mpe2's benchmark_data=True (a quarter of its
    step): the same sum of min distances, bit for bit, and the same collisions, at every step."""
    import mpe2.simple_spread.simple_spread as scenario

    from consensus_swarm.environment.mpe import _spread_step

    rng, collisions = np.random.default_rng(1), 0
    for n in (3, 5):
        env = scenario.parallel_env(N=n, max_cycles=25, continuous_actions=False, benchmark_data=True)
        for episode in range(8):
            env.reset(seed=episode)
            for _ in range(25):
                infos = env.step({a: int(rng.integers(0, 5)) for a in env.possible_agents})[4]
                data = [infos[a]["benchmark_data"] for a in env.possible_agents]  # (reward, collisions, min dists, occupied)
                assert _spread_step(env, infos) == (float(data[0][2]) / n, [int(d[1]) for d in data])
                collisions += sum(int(d[1]) for d in data)
    assert collisions > 0  # the comparison saw agents collide


def test_off_the_grid_the_adversarial_kind_learns_minus_the_others_reward():
    from consensus_swarm.agent.behaviours import AdversarySettings
    from consensus_swarm.agent.paper import PaperLearner
    from consensus_swarm.agent.settings import LearningConfig
    from consensus_swarm.environment.world import Spaces

    learner = PaperLearner(1, 3, LearningConfig(), seed=0, weights=np.full((3, 3), 1 / 3), behaviour="adversarial",
                      adversary=AdversarySettings(grid=False), spaces=Spaces(3, 5, 2, 6))
    rewards = np.array([[-1.0, -5.0, -3.0], [0.0, 2.0, -4.0]])
    np.testing.assert_array_equal(learner.objective(np.zeros((2, 3, 2)), rewards), [2.0, 2.0])
    assert [p.shape[1] for p in (learner.actor[0].weight, learner.critic[0].weight)] == [2, 6]


BAD_ENVS = {
    "not a parallel env": (["--env", "worlds:not_an_env", "--agents", "3"], "not a PettingZoo ParallelEnv"),
    "continuous actions": (
        ["--env", "worlds:continuous", "--agents", "3"],
        "the paper learner chooses among discrete actions: use --learner ppo",
    ),
    "dict observations": (["--env", "worlds:dictionary", "--agents", "3"], "observation space Dict('x'"),
    "agent count": (["--env", "worlds:corridor", "--agents", "4"], "it has 3 agents, the run 4"),
    "import fails": (["--env", "no_such_module_here:make"], "cannot import no_such_module_here (ModuleNotFoundError"),
    "no such factory": (["--env", "worlds:nothing", "--agents", "3"], "worlds has no callable nothing"),
    "factory fails": (["--env", "worlds:broken", "--agents", "3"], "the factory failed (RuntimeError: the corridor is closed)"),
    "agent leaves": (["--env", "worlds:leaving", "--agents", "3"], "left at step 3 while others went on"),
    "unknown scenario": (["--env", "mpe:simple_sprawl"], "no such MPE scenario"),
    "not an env": (["--env", "gym/CartPole"], "is not grid, mpe:NAME"),
    "grid setting": (
        ["--env", "mpe:simple_spread", "--agents", "3", "--reward", "euclidean"],
        "reward: a setting of the grid world",
    ),
    # unlike agents (tests/worlds.py's Unlike: Discrete(3), Discrete(5) and Box(1) agents)
    "mixed under paper": (
        ["--env", "worlds:unlike", "--agents", "3"],
        "Discrete and Box agents (Discrete(3), Discrete(5), Box(1)); the paper learner chooses among discrete actions: use "
        "--learner ppo",
    ),
    "state changes size": (
        ["--learner", "ppo", "--env", "worlds:unlike_state_change", "--agents", "3"],
        "its state has 5 values at step 1, 4 after reset",
    ),
    "unlike agent leaves": (
        ["--learner", "ppo", "--env", "worlds:unlike_leaving", "--agents", "3"],
        "agents ['walker'] left at step 3",
    ),
    "unknown agent name": (
        ["--learner", "ppo", "--env", "worlds:unlike", "--agents", "3", "--malicious", "runner:greedy"],
        "--malicious: 'runner' is not an agent of this world; its agents are scout, walker, pusher",
    ),
    "grid agent name": (
        ["--malicious", "scout:greedy", "--agents", "3"],
        "--malicious: 'scout': this world's agents have no names",
    ),
}


@pytest.mark.parametrize("args,needle", BAD_ENVS.values(), ids=BAD_ENVS.keys())
def test_an_env_the_tool_cannot_run_is_refused_with_one_line(tmp_path, args, needle):
    result = Swarm()("run", "--no-progress", "--episodes", "1", "--steps", "10", *args, "--out", tmp_path / "never")
    assert_one_line_error(result, needle)
    assert result.exit_code == 2 and not (tmp_path / "never").exists()


def test_mpe_options_come_from_the_config_file(tmp_path):
    cfg = tmp_path / "spread.yaml"
    cfg.write_text("env: mpe:simple_spread\nagents: 3\nenv_options: {local_ratio: 0.9, bogus: 1}\n")
    result = Swarm()("run", "--config", cfg, "--transport", "inproc", "--no-progress", "--episodes", "1", "--steps", "5",
                     "--out", tmp_path / "never")
    assert_one_line_error(result, "env_options ['bogus'] are not arguments of the scenario")
    cfg.write_text("env: mpe:simple_spread\nagents: 3\nenv_options: {local_ratio: 0.9}\n")
    Swarm().ok("run", "--config", cfg, "--transport", "inproc", "--no-progress", "--episodes", "1", "--steps", "5",
               "--out", tmp_path / "ok")
    assert sys.modules  # (the run made it)


@pytest.mark.long
def test_the_navigation_grid_and_its_report(tmp_path):
    """--grid navigation cut to seconds: no consensus, consensus, and an adversarial agent under
    metropolis and trimmed-mean, on 4 agents; the report answers both questions and pictures episodes."""
    from reports import section, table_rows

    out = tmp_path / "navigation"
    Swarm().ok("reproduce", "--grid", "navigation", "--quick", "--set", "agents=4", "--set", "episodes=3", "--set", "steps=8",
               "--set", "malicious=[0:adversarial]", "--set", "transport=inproc", "--jobs", "2", "--no-progress", "--out", out)
    names = sorted(p.stem for p in (out / "records").glob("*.parquet"))
    assert names == sorted(
        f"{mode}__{agg}__mpe-simple_spread-4__seed{s}"
        for s in range(2)
        for mode, agg in (
            ("cooperative", "none"),
            ("cooperative", "metropolis"),
            ("adversarial", "metropolis"),
            ("cooperative", "trimmed-mean"),
            ("adversarial", "trimmed-mean"),
        )
    )
    Swarm().ok("report", out)
    report = (out / "report.md").read_text()
    lead = table_rows(section(report, "Findings"))
    assert [r[1].split(":")[0] for r in lead] == [
        "consensus (metropolis) against each agent alone (none)", "a malicious agent (adversarial) under metropolis",
        "a malicious agent (adversarial) under trimmed-mean"]
    assert {r[1] for r in table_rows(section(report, "Learning"))} == {"none", "metropolis", "trimmed-mean"}
    assert "landmark_distance" in section(report, "1. Consensus")
    assert {"learning_4.png", "paths_4.png", "episode_4.gif"} <= {p.name for p in (out / "figures").iterdir()}
    assert (out / "figures" / "episode_4.gif").read_bytes()[:6] == b"GIF89a"
    # three agents: trimmed-mean (H = 1 needs 3 neighbours) is left out of the grid
    from consensus_swarm.swarm.studies import study_arguments

    small = study_arguments([], None, "navigation", ["agents=3", "transport=inproc"], quick=True)
    assert {c.aggregator for c in small.configurations()} == {"none", "metropolis"}


def test_the_checks_before_a_ppo_run_size_its_networks_with_the_time(tmp_path):
    """A faulty agent's parameters for a ppo run on mpe are checked against networks of the state
    the run plays (the world's 54 values and the time): 55 inputs pass, 54 are refused."""
    from consensus_swarm.agent.behaviours import shared_shapes
    from consensus_swarm.agent.learners import PPO
    from consensus_swarm.config import RunConfig
    from consensus_swarm.environment.world import Spaces

    def published(inputs: int) -> dict:
        return PPO.published(RunConfig(learner="ppo"), Spaces(agents=3, actions=5, observation=inputs, state=inputs,
                                                              shared=True))

    # (the paper learner's tensors, and the statistics of the standardised output, Standardise, after them)
    assert list(published(55)) == [f"{net}/{k}" for net in ("reward", "critic") for k in (
        *(k.split("/", 1)[1] for k in shared_shapes(55, 64) if k.startswith("reward/")), "5.mean", "5.mean_sq", "5.count")]

    def cfg(inputs: int) -> RunConfig:
        path = tmp_path / f"faulty-{inputs}.npz"
        np.savez(path, **{k: np.zeros(s, np.float32) for k, s in published(inputs).items()})
        return RunConfig(env="mpe:simple_spread", agents=3, steps=25, episodes=1, learner="ppo", worlds=2,
                         malicious=["0:faulty"], faulty_params=str(path))

    cfg(55).check_world()
    with pytest.raises(ValueError, match="faulty_params"):
        cfg(54).check_world()


@pytest.mark.parametrize("name,agents", [("simple_spread", 3), ("simple_speaker_listener", 2)])
def test_an_mpe_worlds_state_is_mpe2s_own_at_every_step(name, agents):
    """The state an mpe world gives (made from the step's observations) equals mpe2's ``state()``
    to the bit at every step, the last included, with and without the time."""
    from consensus_swarm.environment import mpe
    from consensus_swarm.environment.parallel_world import random_actions

    for timed in (False, True):
        world = mpe.wrap(name, mpe.factory(name, agents, 25, {})(), max_steps=25, seed=1, timed=timed)
        rng = np.random.default_rng(0)
        for episode in range(3):
            world.reset(episode)
            for t in range(26):
                want = np.asarray(world.env.state(), dtype=np.float32)
                if timed:
                    want = np.append(want, np.float32(t / 25))
                got = world.state()
                assert got.dtype == np.float32
                np.testing.assert_array_equal(got, want)
                if t < 25:
                    world.step(random_actions(world.spaces, rng))


def _scenarios() -> list[str]:
    from mpe2.all_modules import mpe_environments

    return sorted({k.split("/", 1)[1].rsplit("_v", 1)[0] for k in mpe_environments})


@pytest.mark.parametrize("continuous", [False, True])
def test_every_mpe_scenario_steps_as_mpe2s_parallel_env_does(continuous):
    """``mpe.CycledEnv`` (the scenario's own env stepped without PettingZoo's conversion) gives what
    mpe2's ``parallel_env`` gives: observations, rewards (and their types), ends, infos, state and
    agents, to the bit, over whole episodes of random actions of every scenario."""
    from consensus_swarm.environment import mpe

    for name in _scenarios():
        module = mpe._module(name)
        kwargs = {"max_cycles": 8, "continuous_actions": continuous}
        theirs, ours = module.parallel_env(**kwargs), mpe.CycledEnv(module.raw_env(**kwargs))
        rng = np.random.default_rng(0)
        for episode in range(2):
            got, want = ours.reset(seed=episode), theirs.reset(seed=episode)
            for _ in range(9):
                assert list(got[0]) == list(want[0]) and got[1] == want[1], name
                for a in want[0]:
                    np.testing.assert_array_equal(got[0][a], want[0][a])
                np.testing.assert_array_equal(ours.state(), theirs.state())
                assert ours.agents == theirs.agents, name
                if not theirs.agents:
                    break
                actions = {}
                for a in theirs.agents:
                    space = theirs.action_space(a)
                    actions[a] = (rng.uniform(space.low, space.high).astype(space.dtype) if continuous
                                  else int(rng.integers(space.n)))
                got, want = ours.step(actions), theirs.step(actions)
                for i in (1, 2, 3, 4):
                    assert got[i] == want[i], (name, i)
                assert [type(r) for r in got[1].values()] == [type(r) for r in want[1].values()], name
            assert not theirs.agents and not ours.agents, name


def test_an_mpe_worlds_action_outside_its_space_is_refused_or_clipped():
    from consensus_swarm.environment import mpe

    env = mpe.factory("simple_spread", 3, 25, {})()
    env.reset(seed=0)
    with pytest.raises(AssertionError, match=r"agent_0 is not in its action space Discrete\(5\)"):
        env.step({a: 5 for a in env.possible_agents})
    box = mpe.factory("simple_spread", 3, 25, {"continuous_actions": True})()
    box.reset(seed=0)
    wide = {a: np.full(5, 3.0, dtype=np.float32) for a in box.possible_agents}
    clipped = mpe.CycledEnv(mpe._module("simple_spread").raw_env(max_cycles=25, continuous_actions=True))
    clipped.reset(seed=0)
    got = box.step(wide)
    want = clipped.step({a: np.ones(5, dtype=np.float32) for a in box.possible_agents})
    for a in box.possible_agents:
        np.testing.assert_array_equal(got[0][a], want[0][a])
