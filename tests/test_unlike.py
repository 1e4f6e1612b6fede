"""Agents of different kinds (issue 31): each agent its own observation and action space.

tests/worlds.py's ``Unlike`` world has three agents that observe 3, 1 and 2 values and act in
Discrete(3), Discrete(5) and Box(1). What is tested here: the spaces and the networks sized from
them (each actor its own, the critic and reward network on the one shared state), the arrays of a
round (padded observation rows, the joint action layout, each agent's own view), every adversary
kind and aggregator in one process, names for ids (--malicious, a config's scheduled changes,
swarm inject on a live swarm, a study's records and the figures made from them), the same numbers
on both transports with and without a malicious agent (the paper learner on
simple_speaker_listener: tests/test_worlds.py), and recovery from kill -9 (long)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import Swarm, assert_one_line_error
from swarmtools import child_pid, events, finish, kill_agent_then_env, run, start, wait_for_episodes

from consensus_swarm.agent.learners import make_learner
from consensus_swarm.config import RunConfig
from consensus_swarm.coordinator.inproc import InProcessRunner
from consensus_swarm.environment.batch import batch_rollout, joint_actions, own_actions
from consensus_swarm.environment.registry import make_batch, spaces_of
from consensus_swarm.topologies.weights import metropolis_weights

HERE = Path(__file__).parent
TABLES = ("episodes.csv", "consensus.csv", "training.csv", "suspicion.csv")


@pytest.fixture(autouse=True)
def _tests_on_the_path(monkeypatch):
    """``--env worlds:...`` imports this folder's worlds.py, here and in every process a run starts."""
    monkeypatch.syspath_prepend(str(HERE))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))


def config(env: str = "worlds:unlike", **kw) -> RunConfig:
    return RunConfig(env=env, agents=3, learner="ppo", worlds=3, steps=9, episodes=2, **kw)


def test_each_agent_has_its_own_space_and_actor_the_critics_share_the_state():
    spaces = spaces_of(config())
    assert spaces.names == ("scout", "walker", "pusher")
    assert [(a.observation, a.describe_actions()) for a in spaces.unlike] == [
        (3, "Discrete(3)"),
        (1, "Discrete(5)"),
        (2, "Box(1)"),
    ]
    # the state: the world's 4 values, then the elapsed fraction (the ppo learner's copies)
    assert (spaces.observation, spaces.state, spaces.continuous, spaces.actions, spaces.mixed) == (3, 4 + 1, True, 1, True)
    assert spaces.of(2).low == (-1.0,) and spaces.of(2).high == (1.0,)
    assert spaces_of(config("worlds:unlike_stateless")).state == 3 + 1 + 2 + 1  # every observation, in agent order
    cfg = config()
    weights = metropolis_weights(3, [(0, 1), (1, 2), (0, 2)])
    learners = [make_learner(cfg, weights, i, spaces) for i in range(3)]
    assert [(l.actor[0].in_features, l.actor[4].out_features) for l in learners] == [(3, 3), (1, 5), (2, 1)]
    assert [l.log_std is None for l in learners] == [True, True, False]
    assert {l.critic[0].in_features for l in learners} == {l.reward_net[0].in_features for l in learners} == {5}
    # what consensus averages is alike in every agent: the same names and shapes
    shapes = [{k: v.shape for k, v in l.shared_params().items()} for l in learners]
    assert shapes[0] == shapes[1] == shapes[2]
    assert spaces.agent_of("pusher") == 2 and spaces.agent_of("1") == 1
    with pytest.raises(ValueError, match="its agents are scout, walker, pusher"):
        spaces.agent_of("runner")


@pytest.mark.parametrize("env", ["worlds:unlike", "worlds:unlike_stateless"])
def test_a_round_pads_the_observations_and_gives_each_agent_its_own_arrays(env):
    cfg = config(env)
    spaces = spaces_of(cfg)
    weights = metropolis_weights(3, [(0, 1), (1, 2), (0, 2)])
    learners = [make_learner(cfg, weights, i, spaces) for i in range(3)]
    played = batch_rollout(make_batch(cfg), [l.batch_policy() for l in learners], 0)
    T, B = played.rewards.shape[:2]
    assert played.observations.shape == (T + 1, B, 3, 3) and played.actions.shape == (T, B, 3, 1)
    assert not played.observations[:, :, 1, 1:].any() and not played.observations[:, :, 2, 2:].any()  # padding
    mine = [played.trajectory(i) for i in range(3)]
    assert [t.observations.shape[-1] for t in mine] == [3, 1, 2]
    assert mine[0].actions.dtype == np.int64 and mine[0].actions.shape == (T, B) and set(np.unique(mine[0].actions)) <= {0, 1, 2}
    assert mine[1].actions.dtype == np.int64 and mine[1].actions.max() <= 4
    assert mine[2].actions.dtype == np.float64 and mine[2].actions.shape == (T, B, 1)
    if env == "worlds:unlike_stateless":  # the state is every agent's own observation, unpadded, in agent order
        np.testing.assert_array_equal(played.states[..., :-1], np.concatenate([t.observations for t in mine], axis=-1))
    else:
        assert played.states.shape == (T + 1, B, 4 + 1)
    # then the episode's elapsed fraction t / steps (a copy that ended keeps its last state)
    np.testing.assert_array_equal(played.states[:, 0, -1], np.arange(T + 1, dtype=np.float32) / cfg.steps)
    joint = joint_actions(spaces, [own_actions(spaces, played.actions[0], i) for i in range(3)])
    np.testing.assert_array_equal(joint, played.actions[0])


KINDS = [("greedy", "metropolis"), ("adversarial", "median"), ("strategic", "clipped"), ("faulty", "projection"),
         ("byzantine", "trimmed-mean"), ("silent", "none")]


@pytest.mark.parametrize("kind,aggregator", KINDS, ids=[k for k, _ in KINDS])
def test_every_kind_and_aggregator_runs_with_unlike_agents(kind, aggregator):
    """Each kind in each of the agents' places (the Box agent, a Discrete one) learns what its
    definition says, under an aggregator; the runs are deterministic."""
    extra = {"round_timeout": 1.0} if kind == "silent" else {}
    trim = {"trim": 0} if aggregator in ("trimmed-mean", "projection") else {}  # (3 agents: each has 2 neighbours)
    for who in (2, 0):
        cfg = config(malicious=[f"{who}:{kind}"], aggregator=aggregator, **extra, **trim)
        rows = [InProcessRunner(cfg).run_episode(e).rows for e in range(2)]
        again = [InProcessRunner(cfg).run_episode(0).rows]
        assert rows[0] == again[0]
        assert [r["behaviour"] for r in rows[1]] == [kind if i == who else "cooperative" for i in range(3)]
        if kind == "adversarial":  # off the grid: minus the mean reward of the others
            others = np.mean([r["reward"] for r in rows[0] if r["agent"] != who])
            assert rows[0][who]["objective"] == pytest.approx(-others)


def test_a_name_is_the_agent_it_names(tmp_path):
    """--malicious pusher:byzantine is --malicious 2:byzantine; episodes.csv names every agent; swarm
    inject resolves a name from the run's config."""
    from consensus_swarm.swarm.controlling import agent_of_run

    swarm = Swarm()
    common = ["run", "--transport", "inproc", "--no-progress", "--learner", "ppo", "--env", "worlds:unlike", "--agents", "3",
              "--worlds", "2", "--steps", "8", "--episodes", "2"]
    swarm.ok(*common, "--malicious", "pusher:byzantine", "--out", tmp_path / "named")
    swarm.ok(*common, "--malicious", "2:byzantine", "--out", tmp_path / "id")
    assert (tmp_path / "named" / "episodes.csv").read_bytes() == (tmp_path / "id" / "episodes.csv").read_bytes()
    lines = (tmp_path / "named" / "episodes.csv").read_text().splitlines()
    assert lines[0].startswith("episode,agent,name,behaviour,")
    assert [line.split(",")[2] for line in lines[1:4]] == ["scout", "walker", "pusher"]
    assert "malicious:\n- 2:byzantine" in (tmp_path / "named" / "config.yaml").read_text()
    assert agent_of_run(tmp_path / "named", "walker") == 1 and agent_of_run(tmp_path / "named", "0") == 0
    import typer

    with pytest.raises(typer.Exit):
        agent_of_run(tmp_path / "named", "runner")


def test_a_scheduled_change_names_its_agent_or_is_refused_in_one_line(tmp_path):
    """``changes: [{episode: 1, agent: walker, ...}]`` is ``agent: 1`` (config.yaml keeps the id); a
    name the world does not have, or a world without names, is refused naming the field and the choices."""
    swarm = Swarm()
    common = ["run", "--transport", "inproc", "--no-progress", "--learner", "ppo", "--env", "worlds:unlike", "--agents", "3",
              "--worlds", "2", "--steps", "8", "--episodes", "3"]
    for name, who in (("named", "walker"), ("id", 1)):
        (tmp_path / f"{name}.yaml").write_text(f"changes:\n- {{episode: 1, agent: {who}, behaviour: adversarial}}\n"
                                               f"- {{episode: 2, isolate: {'pusher' if who == 'walker' else 2}}}\n")
        swarm.ok(*common, "--config", tmp_path / f"{name}.yaml", "--out", tmp_path / name)
    assert (tmp_path / "named" / "episodes.csv").read_bytes() == (tmp_path / "id" / "episodes.csv").read_bytes()
    rows = [line.split(",") for line in (tmp_path / "named" / "episodes.csv").read_text().splitlines()[1:]]
    assert [(r[0], r[3]) for r in rows if r[2] == "walker"] == [("0", "cooperative"), ("1", "adversarial"), ("2", "adversarial")]
    assert {r[4] for r in rows if r[0] == "2"} == {"complete-3-without-2"}
    written = (tmp_path / "named" / "config.yaml").read_text()
    assert "agent: 1\n" in written and "isolate: 2\n" in written and "walker" not in written
    for field in ("agent", "isolate"):
        bad = tmp_path / f"bad-{field}.yaml"
        bad.write_text(f"changes:\n- {{episode: 1, {field}: runner{', behaviour: byzantine' if field == 'agent' else ''}}}\n")
        result = swarm(*common, "--config", bad, "--out", tmp_path / "bad")
        assert result.exit_code == 2
        assert_one_line_error(result, str(bad), f"changes.0.{field}", "'runner'", "scout, walker, pusher", "ids 0..2")
    result = swarm(*common[:4], "--agents", "3", "--episodes", "2", "--config", tmp_path / "named.yaml",
                   "--out", tmp_path / "grid")
    assert result.exit_code == 2
    assert_one_line_error(result, "changes.0.agent", "'walker'", "have no names", "0..2")
    (tmp_path / "odd.yaml").write_text("changes:\n- {episode: 1, agent: -1, behaviour: byzantine}\n")
    result = swarm(*common, "--config", tmp_path / "odd.yaml", "--out", tmp_path / "odd")
    assert result.exit_code == 2
    assert_one_line_error(result, "changes.0.agent", "-1 is not an agent")


def test_swarm_inject_by_name_on_a_live_swarm_takes_effect_at_the_episode_it_names(clean):
    """``swarm inject --agent walker`` on a running swarm of the Unlike world: the walker (agent 1) is
    adversarial in episodes.csv from the episode the command named, and the run equals one that
    scheduled the same change by name in its config. The environment is held (SIGSTOP, under a
    liveness bound long enough not to count as a fault) while the command goes in."""
    out, episodes = clean / "run", 12
    args = ["--learner", "ppo", "--env", "worlds:unlike", "--agents", "3", "--worlds", "2", "--steps", "8",
            "--episodes", str(episodes), "--seed", "3", "--no-progress"]
    proc = start("run", "--out", str(out), "--liveness", "120", *args)
    env = None
    try:
        wait_for_episodes(out, 2, 3, proc)
        env = child_pid(out, "env")
        os.kill(env, signal.SIGSTOP)
        time.sleep(1.5)  # every agent waits for the held environment, or is done with its round
        status = run("status", "--run", str(out), "--json")
        assert status.returncode == 0, status.stderr
        at = json.loads(status.stdout)["episode"] + 2
        assert at < episodes - 2
        r = run("inject", "--run", str(out), "--agent", "runner", "--behaviour", "adversarial")
        assert r.returncode == 2 and r.stderr.strip().splitlines() == [
            "error: --agent: 'runner' is not an agent of this world; its agents are scout, walker, pusher "
            "(or ids 0..2)"], r.stderr
        r = run("inject", "--run", str(out), "--agent", "walker", "--behaviour", "adversarial",
                "--at-episode", str(at))
        assert r.returncode == 0, r.stderr
        assert r.stdout.startswith(f"agent 1 becomes adversarial at episode {at} ("), r.stdout
        os.kill(env, signal.SIGCONT)
        err = finish(proc)
    finally:
        if env is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(env, signal.SIGCONT)
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    got = (out / "episodes.csv").read_text()
    rows = [line.split(",") for line in got.splitlines()[1:]]
    assert [r[3] for r in rows if r[2] == "walker"] == ["cooperative"] * at + ["adversarial"] * (episodes - at)
    assert {r[3] for r in rows if r[2] != "walker"} == {"cooperative"}
    scheduled = clean / "scheduled.yaml"
    scheduled.write_text(f"changes:\n- {{episode: {at}, agent: walker, behaviour: adversarial}}\n")
    ref = run("run", "--out", str(clean / "reference"), "--config", str(scheduled), *args, "--transport", "inproc")
    assert ref.returncode == 0, ref.stderr
    assert got == (clean / "reference" / "episodes.csv").read_text()
    assert [(e["event"], e["episode"], e["change"]) for e in events(out) if e["event"] in ("inject", "applied")] == [
        (event, at, {"agent": 1, "behaviour": "adversarial"}) for event in ("inject", "applied")]


def test_a_record_keeps_the_agents_names_and_its_figures_show_them_as_the_run_directorys_do(tmp_path, monkeypatch):
    """A study record of a world of unlike agents keeps their names (its ``name`` column); the paths
    figure made from the record labels the agents as the one made from the run directory; a record
    without the column (made before it existed) still loads, naming none, and a homogeneous world's
    record has no such column."""
    pytest.importorskip("mpe2")
    import pyarrow.parquet as pq

    from consensus_swarm.experiments.reports import trajectories
    from consensus_swarm.experiments.store.data import Group, load_recorded, load_run
    from consensus_swarm.experiments.store.records import write_record

    swarm = Swarm()
    common = ["run", "--transport", "inproc", "--no-progress", "--learner", "ppo", "--agents", "2", "--worlds", "2",
              "--steps", "10", "--episodes", "4", "--save-trajectories"]
    swarm.ok(*common, "--env", "mpe:simple_speaker_listener", "--malicious", "listener_0:byzantine", "--out", tmp_path / "sl")
    run = load_run(tmp_path / "sl")
    record = load_recorded(write_record(run, tmp_path / "records" / "sl.parquet"))
    assert run.names == record.names == ("speaker_0", "listener_0")
    assert [record.agent_label(i) for i in range(2)] == ["Agent 1 (speaker_0)", "Agent 2 (listener_0)"]
    drawn = []
    monkeypatch.setattr(trajectories, "save", lambda fig, path: drawn.append(fig) or path)
    for made_from in (run, record):
        trajectories.figure_paths([("sl", Group(made_from.setting, [made_from]))], "paths", tmp_path / "paths.png")
    legends = [[t.get_text() for t in fig.axes[-1].get_legend().get_texts()] for fig in drawn]
    assert legends[0] == legends[1] and {"Agent 1 (speaker_0)", "Agent 2 (listener_0) (malicious)"} <= set(legends[0])
    table = pq.read_table(tmp_path / "records" / "sl.parquet")
    old = table.drop_columns(["name"]).replace_schema_metadata(table.schema.metadata)
    pq.write_table(old, tmp_path / "records" / "old.parquet")
    unnamed = load_recorded(tmp_path / "records" / "old.parquet")
    assert unnamed.names == () and unnamed.agent_label(1) == "Agent 2"
    np.testing.assert_array_equal(unnamed.rewards, record.rewards)
    swarm.ok(*common, "--env", "mpe:simple_spread", "--out", tmp_path / "spread")
    path = write_record(load_run(tmp_path / "spread"), tmp_path / "records" / "spread.parquet")
    assert "name" not in pq.read_schema(path).names and load_recorded(path).names == ()


def test_a_checkpoint_round_trip_of_unlike_agents_gives_the_same_update():
    cfg = config(malicious=["2:strategic"])
    runner = InProcessRunner(cfg)
    runner.run_episode(0)
    spaces = spaces_of(cfg)
    copy = [make_learner(cfg, runner.weights, i, spaces) for i in range(3)]
    for mine, theirs in zip(copy, runner.learners, strict=True):
        mine.load_state_dict(theirs.state_dict())
    twin = InProcessRunner(cfg)
    twin.learners = copy
    a, b = runner.run_episode(1), twin.run_episode(1)
    assert a.rows == b.rows and a.training == b.training and a.consensus == b.consensus


@pytest.mark.parametrize("malicious", [[], ["--malicious", "pusher:strategic", "--malicious", "0:byzantine"]],
                         ids=["cooperative", "malicious"])
def test_unlike_agents_give_the_same_numbers_on_the_swarm_and_in_one_process(clean, malicious):
    """The ppo learner over 3 copies of the Unlike world: byte-identical tables and trajectories on
    both transports, with and without malicious agents (one of them the Box agent, named)."""
    args = ["--learner", "ppo", "--env", "worlds:unlike", "--agents", "3", "--worlds", "3", "--steps", "8", "--episodes", "2",
            "--seed", "4", "--no-progress", "--save-trajectories", *malicious]
    zen = run("run", "--out", str(clean / "zenoh"), *args, timeout=240)
    assert zen.returncode == 0, zen.stderr
    inp = run("run", "--out", str(clean / "inproc"), *args, "--transport", "inproc", timeout=240)
    assert inp.returncode == 0, inp.stderr
    for table in TABLES:
        assert (clean / "zenoh" / table).read_bytes() == (clean / "inproc" / table).read_bytes(), table
    with np.load(clean / "zenoh" / "trajectories.npz") as z, np.load(clean / "inproc" / "trajectories.npz") as i:
        assert sorted(z.files) == sorted(i.files)
        for key in z.files:
            np.testing.assert_array_equal(z[key], i[key])
        assert z["actions"].shape[-2:] == (3, 1)  # (the joint layout: a Discrete agent's index in column 0)


def test_vmas_speaker_listener_has_its_agents_spaces():
    pytest.importorskip("vmas")
    from consensus_swarm.environment.vmas import VmasWorld

    world = VmasWorld("simple_speaker_listener", copies=2, seed=0, max_steps=5, agents=2, continuous=False, options={})
    s = world.spaces
    assert s.names == ("speaker_0", "listener_0")
    assert [(a.observation, a.describe_actions()) for a in s.unlike] == [(3, "Discrete(27)"), (11, "Discrete(9)")]
    assert (s.observation, s.state, s.continuous) == (11, 15, False)  # 3 + 11 observed, then the time
    world.reset(0)
    assert world.observations().shape == (2, 2, 11) and world.state().shape == (2, 15)
    res = world.step(np.array([[26, 8], [0, 0]]), np.ones(2, dtype=bool))
    assert res.rewards.shape == (2, 2)
    box = VmasWorld("simple_speaker_listener", copies=2, seed=0, max_steps=5, agents=2, continuous=True, options={}).spaces
    assert [a.describe_actions() for a in box.unlike] == ["Box(5)", "Box(2)"] and box.actions == 5


def _goal_world(name: str, copies: int, **options):
    import vmas

    from consensus_swarm.environment.vmas_goals import SCENARIOS

    return vmas.make_env(SCENARIOS[name](), num_envs=copies, device="cpu", continuous_actions=False, seed=3, **options)


def _play(env, rounds: int = 2, steps: int = 6) -> list:
    import torch

    g, out = torch.Generator().manual_seed(0), []
    for r in range(rounds):
        out.append([o.clone() for o in env.reset(seed=r)])
        for _ in range(steps):
            obs, rewards, _, _ = env.step([torch.randint(0, space.n, (env.num_envs,), generator=g)
                                          for space in env.action_space])
            out.append([o.clone() for o in (*obs, *rewards)])
    return out


@pytest.mark.parametrize("name", ["simple_speaker_listener", "simple_reference"])
def test_vmas_goal_worlds_draw_their_goals_per_copy_and_vmas_own_on_request(name):
    """Every copy has its own goals: the agent holding a goal sees its copy's goal colour (the
    speaker's whole observation; a reference agent's values 8:11) and everyone's reward is minus
    the goals' distances (the speaker-listener's twice, VMAS's sum over its two agents);
    ``shared_goal`` gives VMAS's scenario (one goal for the whole batch) to the bit."""
    vmas = pytest.importorskip("vmas")
    import torch

    env, copies = _goal_world(name, 64), 64
    listener = name == "simple_speaker_listener"
    for r in range(2):
        obs = env.reset(seed=r)
        scenario, marks = env.scenario, env.world.landmarks
        colours = torch.stack([lm.color for lm in marks])
        for k, goal in enumerate(scenario.goals):
            assert len(set(goal.tolist())) == 3  # (64 copies: all three landmarks are someone's goal)
            seen = obs[0] if listener else obs[k][:, 8:11]
            assert torch.equal(seen, colours[goal])
        _, rewards, _, _ = env.step([torch.randint(0, space.n, (copies,)) for space in env.action_space])
        place = torch.stack([lm.state.pos for lm in marks], dim=1)
        gone = [torch.linalg.vector_norm(env.agents[1 - k].state.pos - place[torch.arange(copies), goal], dim=-1)
                for k, goal in enumerate(scenario.goals)]
        want = -2 * gone[0] if listener else -(gone[0] + gone[1])
        for reward in rewards:
            torch.testing.assert_close(reward, want)
    before = env.scenario.goals.clone()
    env.reset_at(5)  # (one copy alone: only its goals are drawn again)
    keep = torch.arange(copies) != 5
    assert torch.equal(before[:, keep], env.scenario.goals[:, keep])

    theirs = vmas.make_env(name, num_envs=8, device="cpu", continuous_actions=False, seed=3)
    for a, b in zip(_play(theirs), _play(_goal_world(name, 8, shared_goal=True)), strict=True):
        for x, y in zip(a, b, strict=True):
            assert torch.equal(x, y)


@pytest.mark.long
def test_killed_children_of_unlike_agents_are_restarted_and_the_result_is_unchanged(clean):
    """The ppo learner over 3 copies of the Unlike world with a strategic Box agent (named): kill -9
    of an agent (the Discrete(5) walker), then of the environment; the run replays their rounds and
    ends with the undisturbed run's numbers."""
    out, episodes = clean / "run", 24
    args = ["--learner", "ppo", "--env", "worlds:unlike", "--agents", "3", "--worlds", "3", "--steps", "30",
            "--episodes", str(episodes), "--seed", "5", "--liveness", "2", "--malicious", "pusher:strategic", "--no-progress"]
    proc = start("run", "--out", str(out), *args)
    try:
        err = kill_agent_then_env(out, 3, proc)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    faults = [e for e in events(out) if e["event"] == "fault"]
    assert [f["process"] for f in faults] == ["agent/1", "env"] and all("SIGKILL" in f["reason"] for f in faults)
    recoveries = [e for e in events(out) if e["event"] == "recovery"]
    assert [r["replayed_episode"] for r in recoveries] == [f["episode"] for f in faults]
    ref = run("run", "--out", str(clean / "reference"), *args, "--transport", "inproc", timeout=240)
    assert ref.returncode == 0, ref.stderr
    got = (out / "episodes.csv").read_text()
    assert got.splitlines()[0].startswith("episode,agent,name,behaviour,")
    assert got == (clean / "reference" / "episodes.csv").read_text()
