"""The facts the scripted oracles of experiments/evaluation/ rely on, checked against the worlds
themselves (the figures the benchmarks print are measured, never asserted), and the probes of
benchmarks/probes/ that reuse them."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import probe


def test_the_speaker_listener_oracle_reads_and_moves_as_its_docstring_says():
    """vmas:simple_speaker_listener: the speaker's message is its action % 3 and reaches the
    listener's last 3 observed values one step later as a one-hot; the listener's action
    3 * ix + iy pushes +x for ix = 2 and -y for iy = 1; the goal is the speaker's largest colour
    channel, and every agent's reward is -2 x the listener's distance to it."""
    pytest.importorskip("vmas")
    import torch
    import vmas

    from consensus_swarm.experiments.evaluation import speaker_listener as y

    env = vmas.make_env("simple_speaker_listener", num_envs=4, device="cpu", continuous_actions=False, seed=3,
                        max_steps=y.STEPS)
    speaker, listener = (o.numpy() for o in env.reset(seed=3))
    assert speaker.shape == (4, 3) and listener.shape == (4, 11)
    assert not listener[:, 8:11].any()  # no message before the first step
    message = np.array([0, 1, 2, 1])
    move = np.array([3 * 2 + 1] * 4)  # +x, -y
    obs, rewards, _, _ = env.step([torch.as_tensor(9 * 1 + message), torch.as_tensor(move)])
    speaker, listener = (o.numpy() for o in obs)
    np.testing.assert_array_equal(listener[:, 8:11].argmax(axis=1), message)
    assert (listener[:, 0] > 0).all() and (listener[:, 1] < 0).all()  # its velocity: +x, -y
    goal = speaker.argmax(axis=1)
    world = env.scenario.world
    listener_pos = world.agents[1].state.pos.numpy()
    landmarks = np.stack([lm.state.pos.numpy() for lm in world.landmarks], axis=1)
    distance = np.linalg.norm(landmarks[np.arange(4), goal] - listener_pos, axis=1)
    for r in rewards:
        np.testing.assert_allclose(r.numpy(), -2 * distance, rtol=1e-5)
    assert y.axis_choice(np.array([[1.0, -1.0], [0.0, 0.0], [-1.0, 1.0]]), 0.3).tolist() == [7, 0, 5]


def test_the_speaker_listener_oracle_beats_guessing_and_random():
    """On a few episodes (the benchmark's own seeds): oracle above guess above random."""
    pytest.importorskip("vmas")
    from consensus_swarm.experiments.evaluation import speaker_listener as y

    r = {p: y.episode_returns(p, 50, seed=1).mean() for p in ("random", "guess", "oracle")}
    assert r["oracle"] > r["guess"] > r["random"], r


def test_the_speaker_listener_yardsticks_on_mpe2_read_and_move_as_their_docstring_says():
    """mpe:simple_speaker_listener: the listener's Discrete(5) action is the nearest of mpe2's five
    forces (no force, -x, +x, -y, +y) to the PD rule's, and on a few episodes the oracle beats the
    deaf listener heading for the centre, which beats random."""
    pytest.importorskip("mpe2")
    from consensus_swarm.experiments.evaluation import speaker_listener as y

    still, right, down = np.zeros((1, 11)), np.zeros((1, 11)), np.zeros((1, 11))
    right[0, 2:8] = [1.0, 0.1] * 3  # every landmark to its right
    down[0, 2:8] = [0.1, -1.0] * 3
    assert [int(y.steer_mpe(o, None, y.MPE_GAINS)[0]) for o in (still, right, down)] == [0, 2, 3]
    r = {p: y.episode_returns(p, 40, seed=1, world="mpe:simple_speaker_listener").mean()
         for p in ("random", "centre", "oracle")}
    assert r["oracle"] > r["centre"] > r["random"], r


def test_the_oracle_ablations_change_the_part_they_name():
    """benchmarks/probes/oracle_ablations.py: ``nearest`` sends every agent to its nearest landmark (two may
    share one), ``by-index`` agent i to landmark i, the full oracle to the least-distance assignment;
    on a few VMAS episodes the full oracle beats ``nearest``, which beats random."""
    pytest.importorskip("vmas")
    from consensus_swarm.experiments.evaluation import spread as y

    ab = probe("oracle_ablations")

    spec = y.spec_of("vmas:simple_spread")
    pos = np.array([[[0.0, 0.0], [0.1, 0.0], [1.0, 1.0]]])  # agents 0 and 1 both nearest landmark 0
    landmarks = np.array([[[0.05, 0.0], [-1.0, 0.0], [1.0, 1.1]]])
    nearest = ab.NearestOracle(spec, np.random.default_rng(0), **y.ORACLE_GAINS[spec.name])
    nearest.act(pos, np.zeros_like(pos), landmarks)
    assert nearest.assignment.tolist() == [[0, 0, 2]]
    by_index = ab.ByIndexOracle(spec, np.random.default_rng(0), **y.ORACLE_GAINS[spec.name])
    by_index.act(pos, np.zeros_like(pos), landmarks)
    assert by_index.assignment.tolist() == [[0, 1, 2]]
    assert y.optimal_assignment(pos, landmarks)[0].tolist() in ([0, 1, 2], [1, 0, 2])
    r = {name: ab.returns_of(spec.name, cls, kwargs, 50, 1).mean() for name, (cls, kwargs) in ab.variants(spec.name).items()}
    random = y.episode_returns(spec.name, "random", 50, 1).mean()
    assert r["oracle"] > r["nearest"] > random, (r, random)


def test_the_shared_actors_probe_leaves_every_actor_the_mean():
    """benchmarks/ppo_spread.py --share-actors: from agent 0's actor at the start; after a round
    every actor holds the mean of the actors it was given."""
    import torch

    from consensus_swarm.config import RunConfig
    from consensus_swarm.coordinator.inproc import InProcessRunner
    from consensus_swarm.experiments.evaluation import learning as ppo_spread

    cfg = RunConfig(env="grid", agents=3, steps=5, episodes=1, learner="ppo", worlds=2, seed=0)
    learners = InProcessRunner(cfg).learners
    before = [[p.detach().clone() for p in learner.actor.parameters()] for learner in learners]
    ppo_spread.share_actors(learners)
    for k, p in enumerate(learners[2].actor.parameters()):
        torch.testing.assert_close(p, torch.stack([b[k] for b in before]).mean(0))
    ppo_spread.share_actors(learners, source=0)  # (equal already: stays so)
    with torch.no_grad():
        next(learners[1].actor.parameters()).add_(1.0)
    ppo_spread.share_actors(learners, source=0)
    for a, b in zip(learners[0].actor.parameters(), learners[1].actor.parameters()):
        assert torch.equal(a, b)


def test_who_goes_where_reads_the_landmark_each_agent_ends_at():
    """benchmarks/probes/spread_gap.py: copy 0's agents end at the landmarks of their index, which is
    also the least-distance assignment of their start; copy 1's end swapped (agents 0 and 1), against it."""
    spread_gap = probe("spread_gap")

    marks = np.array([[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]] * 2)
    start = marks + 0.1
    end = np.stack([marks[0] + 0.01, marks[0][[1, 0, 2]]])
    out = spread_gap.who_goes_where(start, end, marks)
    assert out["agent_ends_nearest_landmark"] == [[0.5, 0.5, 0.0], [0.5, 0.5, 0.0], [0.0, 0.0, 1.0]]
    assert out["copies_each_agent_at_its_index"] == 0.5
    assert out["copies_at_the_starts_least_distance_assignment"] == 0.5


def test_the_sorted_landmarks_probe_shows_each_agent_its_nearest_first(monkeypatch):
    """benchmarks/probes/ppo_spread_probes.py --sort-landmarks: every agent's landmark block (values 4:10) holds the
    same landmarks as mpe2 gives it, nearest first, and the state is those observations (mpe2's own
    state is its observations, as unsorted)."""
    pytest.importorskip("mpe2")
    from consensus_swarm.config import RunConfig
    from consensus_swarm.environment.parallel_world import ParallelWorld
    from consensus_swarm.environment.registry import make_batch

    cfg = RunConfig(env="mpe:simple_spread", agents=3, steps=5, episodes=1, learner="ppo", worlds=1, seed=0)
    world = make_batch(cfg).worlds[0]
    world.reset(0)
    raw, raw_state = world.observations().copy(), world.state()
    np.testing.assert_array_equal(raw_state[:-1], raw.reshape(-1))  # (the last value: the time)
    for name in ("_stack", "state"):
        monkeypatch.setattr(ParallelWorld, name, getattr(ParallelWorld, name))
    probe("ppo_spread_probes").sort_landmarks_probe()
    world.reset(0)
    seen = world.observations()
    for i in range(3):
        got, was = seen[i, 4:10].reshape(3, 2), raw[i, 4:10].reshape(3, 2)
        assert sorted(map(tuple, got.tolist())) == sorted(map(tuple, was.tolist()))
        assert np.all(np.diff(np.linalg.norm(got, axis=1)) >= 0)
    np.testing.assert_array_equal(np.delete(seen, np.s_[4:10], axis=1), np.delete(raw, np.s_[4:10], axis=1))
    np.testing.assert_array_equal(world.state()[:-1], seen.reshape(-1))


def test_the_evaluation_module_remakes_the_recorded_yardsticks():
    """experiments.evaluation on VMAS's worlds, 1000 episodes of seed 0 (a few seconds): simple_spread
    with 3 agents gives docs/navigation/yardsticks.json's figures to the last digit (means, spreads,
    intervals, normalised scores), which experiments/store/yardsticks.csv copies; simple_speaker_listener's
    random and oracle teams give docs/speaker-listener/yardsticks.json's to 1e-6 (VMAS sums its rewards
    in float32, and these differ from the record in the ninth digit)."""
    pytest.importorskip("vmas")
    import json
    from pathlib import Path

    from consensus_swarm.experiments.evaluation import speaker_listener, spread
    from consensus_swarm.experiments.evaluation.scoring import recorded

    docs = Path(__file__).resolve().parents[1] / "docs"
    record = json.loads((docs / "navigation/yardsticks.json").read_text())["3"]
    remade = spread.yardsticks("vmas:simple_spread", 1000, 0)
    assert (remade["policies"], remade["normalised"]) == (record["policies"], record["normalised"])
    random, oracle, _ = recorded()[("vmas:simple_spread", 3, 25, False)]
    assert (random, oracle) == (remade["policies"]["random"]["mean"], remade["policies"]["oracle"]["mean"])
    record = json.loads((docs / "speaker-listener/yardsticks.json").read_text())
    for policy in ("random", "oracle"):
        mean = speaker_listener.episode_returns(policy, 1000, 0).mean()
        assert mean == pytest.approx(record["policies"][policy]["mean"], rel=1e-6), policy
