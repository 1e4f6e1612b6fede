"""Agents of different kinds (issue 31): each agent its own observation and action space.

tests/worlds.py's ``Unlike`` world has three agents that observe 3, 1 and 2 values and act in
Discrete(3), Discrete(5) and Box(1). What is tested here: the spaces and the networks sized from
them (each actor its own, the critic and reward network on the one shared state), the arrays of a
round (padded observation rows, the joint action layout, each agent's own view), every adversary
kind and aggregator in one process, names for ids, and the same numbers on both transports with
and without a malicious agent (the paper learner on simple_speaker_listener: tests/test_worlds.py)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from conftest import Swarm
from swarmtools import run

from agent.learners import make_learner
from config import RunConfig
from coordinator.inproc import InProcessRunner
from environment.batch import batch_rollout, joint_actions, own_actions
from environment.worlds import make_batch, spaces_of
from topologies.weights import metropolis_weights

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
    assert (spaces.observation, spaces.state, spaces.continuous, spaces.actions, spaces.mixed) == (3, 4, True, 1, True)
    assert spaces.of(2).low == (-1.0,) and spaces.of(2).high == (1.0,)
    assert spaces_of(config("worlds:unlike_stateless")).state == 3 + 1 + 2  # every observation, in agent order
    cfg = config()
    weights = metropolis_weights(3, [(0, 1), (1, 2), (0, 2)])
    learners = [make_learner(cfg, weights, i, spaces) for i in range(3)]
    assert [(l.actor[0].in_features, l.actor[4].out_features) for l in learners] == [(3, 3), (1, 5), (2, 1)]
    assert [l.log_std is None for l in learners] == [True, True, False]
    assert {l.critic[0].in_features for l in learners} == {l.reward_net[0].in_features for l in learners} == {4}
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
        np.testing.assert_array_equal(played.states, np.concatenate([t.observations for t in mine], axis=-1))
    else:
        assert played.states.shape == (T + 1, B, 4)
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
    from swarm.control import agent_of_run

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
    from environment.vmas import VmasWorld

    world = VmasWorld("simple_speaker_listener", copies=2, seed=0, max_steps=5, agents=2, continuous=False, options={})
    s = world.spaces
    assert s.names == ("speaker_0", "listener_0")
    assert [(a.observation, a.describe_actions()) for a in s.unlike] == [(3, "Discrete(27)"), (11, "Discrete(9)")]
    assert (s.observation, s.state, s.continuous) == (11, 14, False)
    world.reset(0)
    assert world.observations().shape == (2, 2, 11) and world.state().shape == (2, 14)
    res = world.step(np.array([[26, 8], [0, 0]]), np.ones(2, dtype=bool))
    assert res.rewards.shape == (2, 2)
    box = VmasWorld("simple_speaker_listener", copies=2, seed=0, max_steps=5, agents=2, continuous=True, options={}).spaces
    assert [a.describe_actions() for a in box.unlike] == ["Box(5)", "Box(2)"] and box.actions == 5
