"""The per-agent learner: update schedules, consensus rounds, what is shared, and its small formulas."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from consensus_swarm.agent.consensus import consensus_average, consensus_row
from consensus_swarm.agent.networks import get_params
from consensus_swarm.agent.paper import (
    PaperLearner,
    actor_steps,
    critic_steps,
    discounted_returns,
    epsilon,
    standardise,
    td_error,
)
from consensus_swarm.agent.settings import LearningConfig
from consensus_swarm.environment.grid import observe
from consensus_swarm.topologies import complete, ring
from consensus_swarm.topologies.weights import neighbours

N = 3
T = 6
# Few optimiser steps where a test is about consensus, not about the schedule's step counts.
QUICK = dict(reward_steps=3, critic_steps=3, actor_steps=2)


def fake_trajectory(seed: int = 0, n: int = N, steps: int = T):
    """Observations s_0..s_T, cells s_0..s_T, actions and per-agent rewards of a made-up episode on the 6x6 grid."""
    rng = np.random.default_rng(seed)
    positions = np.stack([rng.choice(36, size=n, replace=False) for _ in range(steps + 1)])
    states = observe(positions, 6)
    actions = rng.integers(0, 5, size=(steps, n))
    rewards = -rng.integers(0, 11, size=(steps, n)).astype(np.float64)
    return states, positions, actions, rewards


def make_learners(cfg=None, topo=None, behaviours=None, seed=0):
    cfg = cfg or LearningConfig(**QUICK)
    topo = topo or complete(N)
    behaviours = behaviours or ["cooperative"] * topo.n_agents
    return [
        PaperLearner(i, topo.n_agents, cfg, seed=seed, weights=topo.weights, behaviour=behaviours[i])
        for i in range(topo.n_agents)
    ]


def episode_updates(learners, e, traj):
    states, positions, actions, rewards = traj
    return [l.episode_update(e, states, positions, actions[:, i], rewards) for i, l in enumerate(learners)]


def step_updates(learners, traj, t):
    states, positions, actions, rewards = traj
    return [
        l.step_update(states[t], int(actions[t, i]), rewards[t], positions[t + 1], states[t + 1], t == T - 1)
        for i, l in enumerate(learners)
    ]


def drive_lockstep(updates, weights) -> int:
    """Run every agent's learner update, handing each its neighbours' parameters at every round."""
    done = object()

    def advance(update, message):
        try:
            return next(update) if message is None else update.send(message)
        except StopIteration:
            return done

    published = [advance(u, None) for u in updates]
    rounds = 0
    while not all(p is done for p in published):
        if any(p is done for p in published):
            raise RuntimeError("agents disagree on the number of consensus rounds")
        rounds += 1
        published = [advance(u, {j: published[j] for j in neighbours(weights, i)}) for i, u in enumerate(updates)]
    return rounds


def params_of(net):
    return get_params(net)


def same(a: dict, b: dict) -> bool:
    return list(a) == list(b) and all(a[k].tobytes() == b[k].tobytes() for k in a)


# ---------------------------------------------------------------- schedules
@pytest.mark.parametrize("e", [0, 5, 95, 150])
def test_episode_schedule_update_counts_and_rounds(e):
    learners = make_learners(LearningConfig())  # the paper's 100 / 100 / 10
    rounds = drive_lockstep(episode_updates(learners, e, fake_trajectory(e)), complete(N).weights)
    assert rounds == 2  # reward network, then critic
    expected = {"reward": 100, "critic": max(100 - e, 1), "actor": max(10 - e // 10, 1)}
    for l in learners:
        assert l.update_counts == expected


@pytest.mark.parametrize(
    "e,critic,actor", [(0, 100, 10), (5, 95, 10), (9, 91, 10), (10, 90, 9), (95, 5, 1), (99, 1, 1), (150, 1, 1)]
)
def test_step_count_formulas(e, critic, actor):
    cfg = LearningConfig()
    assert critic_steps(cfg, e) == critic
    assert actor_steps(cfg, e) == actor


def test_episode_schedule_counts_accumulate_over_episodes():
    cfg = LearningConfig(reward_steps=7, critic_steps=5, actor_steps=3)
    learners = make_learners(cfg)
    for e in range(12):
        drive_lockstep(episode_updates(learners, e, fake_trajectory(e)), complete(N).weights)
    critic = sum(max(5 - e, 1) for e in range(12))  # 5+4+3+2+1+1+...: 15 + 7
    actor = sum(max(3 - e // 10, 1) for e in range(12))  # 3 * 10 + 2 * 2
    assert (critic, actor) == (22, 34)
    assert learners[0].update_counts == {"reward": 84, "critic": 22, "actor": 34}


def test_step_schedule_one_of_each_and_one_round_per_step():
    learners = make_learners(LearningConfig(schedule="step"))
    traj = fake_trajectory(1)
    for t in range(T):
        rounds = drive_lockstep(step_updates(learners, traj, t), complete(N).weights)
        assert rounds == 1
        for l in learners:
            assert l.update_counts == {"reward": t + 1, "critic": t + 1, "actor": t + 1}


def fake_update(agent: int, rounds: int, inbox: list):
    """A stand-in for an update generator: ``rounds`` consensus rounds, recording what it receives."""
    for r in range(rounds):
        received = yield {"x": np.array([agent, r], dtype=np.float32)}
        inbox.append(received)


def test_drive_lockstep_delivers_the_neighbours_parameters_and_counts_rounds():
    topo = ring(5)
    inboxes = [[] for _ in range(5)]
    rounds = drive_lockstep([fake_update(i, 3, inboxes[i]) for i in range(5)], topo.weights)
    assert rounds == 3
    for i, inbox in enumerate(inboxes):
        assert len(inbox) == 3
        for r, received in enumerate(inbox):
            assert sorted(received) == sorted({(i - 1) % 5, (i + 1) % 5})  # its neighbours, not itself
            for j, msg in received.items():
                assert msg["x"].tolist() == [j, r]  # what j published in this very round


def test_agents_disagreeing_on_rounds_is_an_error():
    updates = [fake_update(0, 2, []), fake_update(1, 2, []), fake_update(2, 1, [])]
    with pytest.raises(RuntimeError, match="rounds"):
        drive_lockstep(updates, complete(N).weights)


# ---------------------------------------------------------------- consensus
def drive_recording(updates, weights):
    """Like drive_lockstep, but returns what every agent published at every round."""
    published = [next(u) for u in updates]
    log = []
    while True:
        log.append(published)
        nxt = []
        for i, u in enumerate(updates):
            try:
                nxt.append(u.send({j: published[j] for j in range(len(updates)) if j != i and weights[i, j] > 0}))
            except StopIteration:
                nxt.append(None)
        if all(p is None for p in nxt):
            return log
        assert all(p is not None for p in nxt)
        published = nxt


@pytest.mark.parametrize("schedule", ["episode", "step"])
def test_only_critic_and_reward_net_are_published(schedule):
    learners = make_learners(LearningConfig(schedule=schedule, **QUICK))
    traj = fake_trajectory(3)
    updates = episode_updates(learners, 0, traj) if schedule == "episode" else step_updates(learners, traj, 0)
    log = drive_recording(updates, complete(N).weights)
    prefixes = [sorted({k.split("/")[0] for k in round_[0]}) for round_ in log]
    if schedule == "episode":
        assert prefixes == [["reward"], ["critic"]]
    else:
        assert prefixes == [["critic", "reward"]]
    names = [k for round_ in log for k in round_[0]]
    assert not any("actor" in k for k in names)


@pytest.mark.parametrize("schedule", ["episode", "step"])
def test_consensus_makes_cooperative_agents_identical_on_the_complete_graph(schedule):
    learners = make_learners(LearningConfig(schedule=schedule, **QUICK))
    # they start different (own seeds per agent)
    assert not same(params_of(learners[0].critic), params_of(learners[1].critic))
    traj = fake_trajectory(4)
    if schedule == "episode":
        drive_lockstep(episode_updates(learners, 0, traj), complete(N).weights)
    else:
        drive_lockstep(step_updates(learners, traj, 0), complete(N).weights)
    for net in ("critic", "reward_net"):
        ref = params_of(getattr(learners[0], net))
        for l in learners[1:]:
            assert same(params_of(getattr(l, net)), ref), net
    # actors are never averaged: they stay each agent's own
    assert not same(params_of(learners[0].actor), params_of(learners[1].actor))
    assert not same(params_of(learners[1].actor), params_of(learners[2].actor))


@pytest.mark.parametrize("schedule", ["episode", "step"])
@pytest.mark.parametrize("topo", [complete(N), ring(4)], ids=["complete-3", "ring-4"])
def test_consensus_is_eq_4_and_the_malicious_agent_keeps_its_own(schedule, topo):
    n = topo.n_agents
    behaviours = ["greedy"] + ["cooperative"] * (n - 1)
    learners = make_learners(LearningConfig(schedule=schedule, **QUICK), topo, behaviours)
    traj = fake_trajectory(5, n=n)
    states, positions, actions, rewards = traj
    if schedule == "episode":
        updates = [l.episode_update(0, states, positions, actions[:, i], rewards) for i, l in enumerate(learners)]
    else:
        updates = [
            l.step_update(states[0], int(actions[0, i]), rewards[0], positions[1], states[1], False)
            for i, l in enumerate(learners)
        ]
    log = drive_recording(updates, topo.weights)
    last = log[-1]  # the critic's round (episode) or the only round (step)
    w = topo.weights
    for i, l in enumerate(learners):
        after = {f"critic/{k}": v for k, v in params_of(l.critic).items()}
        published = {k: v for k, v in last[i].items() if k.startswith("critic/")}
        if l.behaviour == "greedy":
            assert same(after, published)  # skipped consensus: row e_i, bit for bit
        else:
            expected = consensus_average(consensus_row(w, i, True), {j: last[j] for j in range(n)})
            expected = {k: v for k, v in expected.items() if k.startswith("critic/")}
            assert same(after, expected)
            # and the malicious agent's parameters were in it, with their normal weight
            if w[i, 0] > 0:
                assert not same(after, published)
    # the cooperative agents of the complete graph agree; the malicious one does not
    if topo.n_agents == N:
        assert same(params_of(learners[1].critic), params_of(learners[2].critic))
        assert not same(params_of(learners[0].critic), params_of(learners[1].critic))
        assert same(params_of(learners[1].reward_net), params_of(learners[2].reward_net))
        assert not same(params_of(learners[0].reward_net), params_of(learners[1].reward_net))


def test_reward_net_consensus_on_the_episode_schedule_is_eq_4():
    learners = make_learners()
    log = drive_recording(episode_updates(learners, 0, fake_trajectory(6)), complete(N).weights)
    first = log[0]
    expected = consensus_average(np.full(N, 1 / N), {j: first[j] for j in range(N)})
    for l in learners:
        got = {f"reward/{k}": v for k, v in params_of(l.reward_net).items()}
        assert same(got, expected)


def test_malicious_agent_trains_its_actor_on_its_own_rewards():
    """Same seed, same trajectory: the malicious agent's actor update differs from the cooperative one."""
    traj = fake_trajectory(7)
    finals = {}
    for behaviour in ("cooperative", "greedy"):
        learners = make_learners(behaviours=[behaviour, "cooperative", "cooperative"])
        drive_lockstep(episode_updates(learners, 0, traj), complete(N).weights)
        finals[behaviour] = params_of(learners[0].actor)
    assert not same(finals["cooperative"], finals["greedy"])


def test_updates_change_the_networks():
    learners = make_learners()
    before = [params_of(l.actor) for l in learners], [params_of(l.critic) for l in learners]
    drive_lockstep(episode_updates(learners, 0, fake_trajectory(8)), complete(N).weights)
    for i, l in enumerate(learners):
        assert not same(params_of(l.actor), before[0][i])
        assert not same(params_of(l.critic), before[1][i])
    assert learners[0].predicted_rewards.shape == (T,)


# ---------------------------------------------------------------- formulas
def test_epsilon_schedule():
    cfg = LearningConfig()
    for e in range(10):
        assert epsilon(cfg, e) == pytest.approx(0.5 / (e + 1))
    assert epsilon(cfg, 0) == 0.5
    for e in (10, 11, 50, 199):
        assert epsilon(cfg, e) == 0.01


def test_epsilon_one_gives_uniform_actions_and_zero_follows_the_actor():
    obs = observe(np.array([0, 10, 20]), 6)
    explore = PaperLearner(0, N, LearningConfig(epsilon_start=1.0, epsilon_episodes=5), seed=0, weights=complete(N).weights)
    counts = np.bincount([explore.act(obs, 0) for _ in range(5000)], minlength=5)
    assert np.all(np.abs(counts / 5000 - 0.2) < 0.03)
    greedy = PaperLearner(0, N, LearningConfig(epsilon_final=0.0, epsilon_episodes=0), seed=0, weights=complete(N).weights)
    pi = greedy.policy(obs)
    assert pi.sum() == pytest.approx(1.0)
    counts = np.bincount([greedy.act(obs, 3) for _ in range(5000)], minlength=5)
    np.testing.assert_allclose(counts / 5000, pi, atol=0.03)
    # the numpy policy is the torch actor's softmax
    with torch.no_grad():
        torch_pi = torch.softmax(greedy.actor(torch.from_numpy(obs)), -1).numpy()
    np.testing.assert_allclose(pi, torch_pi, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("gamma", [0.0, 0.5, 0.95])
def test_discounted_returns_against_a_hand_loop(gamma):
    rewards = np.array([-3.0, -2.0, 0.0, -1.0, -5.0, 4.0, -2.5])
    expected = []
    for t in range(len(rewards)):
        total = 0.0
        for k in range(t, len(rewards)):
            total += gamma ** (k - t) * rewards[k]
        expected.append(total)
    np.testing.assert_allclose(discounted_returns(rewards, gamma), expected, rtol=1e-12)


def test_standardise():
    x = np.array([1.0, 2.0, 3.0, 10.0])
    z = standardise(x)
    assert z.mean() == pytest.approx(0.0, abs=1e-12)
    assert z.std() == pytest.approx(1.0)
    np.testing.assert_allclose(z, (x - x.mean()) / x.std())
    np.testing.assert_array_equal(standardise(np.full(5, -3.0)), np.zeros(5))


@pytest.mark.parametrize("r,v,v_next,gamma", [(-1.0, 0.5, 2.0, 0.95), (0.0, -3.0, -1.0, 0.9), (-7.0, 0.0, 0.0, 0.5)])
def test_td_error_eq_1(r, v, v_next, gamma):
    assert td_error(r, v, v_next, gamma, terminal=False) == pytest.approx(r + gamma * v_next - v)
    assert td_error(r, v, v_next, gamma, terminal=True) == pytest.approx(r - v)


def test_learners_are_seeded():
    a = make_learners(seed=3)
    b = make_learners(seed=3)
    c = make_learners(seed=4)
    for x, y, z in zip(a, b, c):
        assert same(params_of(x.actor), params_of(y.actor))
        assert not same(params_of(x.actor), params_of(z.actor))
