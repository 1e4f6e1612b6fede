"""The ppo learner (agent/ppo.py) and its batched worlds (environment/batch.py, environment/vmas.py):
its equations against their definitions, its action choice against its distributions, learning
on a tiny world within seconds, and the bad input it refuses. (Both transports under ppo:
tests/test_swarm.py; kill -9 under ppo: tests/test_faults.py.)"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from conftest import TINY, Swarm, assert_one_line_error

from consensus_swarm.agent.policy import BatchPolicy
from consensus_swarm.agent.ppo import PPOLearner, gae, value_net
from consensus_swarm.config import RunConfig
from consensus_swarm.coordinator.inproc import InProcessRunner
from consensus_swarm.environment.batch import Copies, batch_rollout, copy_seed
from consensus_swarm.environment.parallel_world import EnvError
from consensus_swarm.environment.registry import make_batch
from consensus_swarm.topologies.weights import metropolis_weights


def gae_by_hand(rewards, values, lengths, terminals, gamma, lam):
    """Eq. 16 of Schulman et al. (2016), one copy at a time: A_t = sum_l (gamma lambda)^l delta_{t+l}."""
    T, B = rewards.shape
    adv = np.zeros((T, B))
    for b in range(B):
        L = lengths[b]
        for t in range(L):
            total = 0.0
            for k in range(t, L):
                nxt = 0.0 if (k == L - 1 and terminals[b]) else values[k + 1, b]
                delta = rewards[k, b] + gamma * nxt - values[k, b]
                total += (gamma * lam) ** (k - t) * delta
            adv[t, b] = total
    ret = np.where(np.arange(T)[:, None] < lengths, adv + values[:-1], 0.0)
    return adv, ret


def test_gae_is_the_sum_of_discounted_td_errors_within_each_copy():
    rng = np.random.default_rng(0)
    T, B = 7, 5
    rewards, values = rng.normal(size=(T, B)), rng.normal(size=(T + 1, B))
    lengths = np.array([7, 3, 1, 7, 5])
    terminals = np.array([False, True, False, True, False])
    rewards[np.arange(T)[:, None] >= lengths] = 0.0
    adv, ret = gae(rewards, values, lengths, terminals, 0.9, 0.8)
    want_adv, want_ret = gae_by_hand(rewards, values, lengths, terminals, 0.9, 0.8)
    assert np.allclose(adv, want_adv) and np.allclose(ret, want_ret)
    one_step, _ = gae(rewards, values, lengths, terminals, 0.9, 0.0)  # lambda 0: the TD error itself, eq. (1)
    assert np.isclose(one_step[0, 0], rewards[0, 0] + 0.9 * values[1, 0] - values[0, 0])


def test_standardise_keeps_the_outputs_when_its_statistics_move():
    net = value_net(4, 8, True, torch.Generator().manual_seed(0))
    x = torch.randn(20, 4, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        before = net(x).clone()
    targets = torch.tensor([-7.0, -5.0, -6.5, -4.0])
    net[5].rescale(net[4], targets, 0.01)
    with torch.no_grad():
        assert torch.allclose(net(x), before, atol=1e-5)
    assert math.isclose(float(net[5].mean), float(targets.mean()), rel_tol=1e-6)  # the first update takes the batch whole
    assert math.isclose(float(net[5].std()), float(targets.std(unbiased=False)), rel_tol=1e-5)
    assert torch.allclose(net[5].standardised(targets).mean(), torch.zeros(1), atol=1e-6)


def test_batch_policy_draws_from_the_actors_distributions():
    rng = np.random.default_rng(0)
    params = {"0.weight": rng.normal(size=(6, 3)), "0.bias": np.zeros(6), "2.weight": rng.normal(size=(6, 6)),
              "2.bias": np.zeros(6), "4.weight": rng.normal(size=(4, 6)), "4.bias": np.zeros(4)}
    obs = np.tile(rng.normal(size=(1, 3)), (40000, 1))
    h = np.tanh(np.tanh(obs[0] @ params["0.weight"].T) @ params["2.weight"].T) @ params["4.weight"].T
    pi = np.exp(h - h.max()) / np.exp(h - h.max()).sum()
    actions = BatchPolicy(params, np.random.default_rng(1), continuous=False).act(obs)
    assert np.abs(np.bincount(actions, minlength=4) / len(actions) - pi).max() < 0.01
    gauss = {**{k: v[:2] if k.startswith("4.") else v for k, v in params.items()}, "log_std": np.log([0.5, 2.0])}
    drawn = BatchPolicy(gauss, np.random.default_rng(2), continuous=True).act(obs)
    mean = h[:2]
    assert np.allclose(drawn.mean(axis=0), mean, atol=0.05) and np.allclose(drawn.std(axis=0), [0.5, 2.0], rtol=0.03)


def test_the_gaussian_log_probability_is_normals():
    cfg = RunConfig(env="worlds:continuous", agents=3, learner="ppo", worlds=2, steps=5)
    learner = make(cfg, 0)
    obs, a = torch.randn(9, 2), torch.randn(9, 1)
    with torch.no_grad():
        learner.log_std.fill_(-0.3)
        logp, ent = learner._distribution(obs, a)
        normal = torch.distributions.Normal(learner.actor(obs), torch.full((1,), -0.3).exp())
    assert torch.allclose(logp, normal.log_prob(a).sum(-1), atol=1e-5)
    assert torch.allclose(ent, normal.entropy().sum(-1), atol=1e-5)


def make(cfg, agent: int) -> PPOLearner:
    from consensus_swarm.agent.learners import make_learner

    return make_learner(cfg, metropolis_weights(cfg.agents, [(i, j) for i in range(cfg.agents) for j in range(i)]), agent)


def team_rewards(cfg: RunConfig) -> list[float]:
    runner = InProcessRunner(cfg)
    return [float(np.mean([row["reward"] for row in runner.run_episode(e).rows])) for e in range(cfg.episodes)]


@pytest.mark.parametrize("env", ["worlds:corridor", "worlds:continuous"])
def test_ppo_clearly_improves_a_tiny_world_within_seconds(env):
    """Three walkers on a corridor of 7 cells, rewarded by minus their distance to its far end
    (-6 to 0 per step), with Metropolis consensus: the team's return per 40-step episode rises from
    a random policy's (about -136) far towards 0, with Discrete and with Box actions."""
    cfg = RunConfig(env=env, agents=3, learner="ppo", worlds=32, steps=40, episodes=16, seed=1)
    rewards = team_rewards(cfg)
    assert rewards[0] < -100
    assert np.mean(rewards[-3:]) > -60, rewards


def test_copies_are_seeded_from_seed_episode_and_copy():
    cfg = RunConfig(env="grid", agents=3, learner="ppo", worlds=4, steps=5)
    world = make_batch(cfg)
    world.reset(2)
    starts = world.agent_positions().copy()
    for b in range(4):
        alone = np.random.default_rng(copy_seed(cfg.seed, 2, b)).choice(36, size=3, replace=False)
        assert (starts[b] == alone).all()
    world.reset(3)
    assert not (world.agent_positions() == starts).all()


def test_copies_whose_spaces_differ_are_refused():
    from consensus_swarm.environment.grid import GridWorld

    with pytest.raises(EnvError, match="copy 1 has the spaces"):
        Copies([GridWorld(n_agents=3), GridWorld(n_agents=4)], seed=0)


def test_a_round_of_copies_ending_at_different_steps_is_masked():
    """Grid copies whose episodes end at consensus: each copy's steps, rewards zero after its end,
    its last state held; the row's reward is the mean over the copies of each copy's return."""
    cfg = RunConfig(env="grid", agents=2, grid_size=2, learner="ppo", worlds=6, steps=30, episode_end="consensus")
    world = make_batch(cfg)
    learners = [make(cfg, i) for i in range(2)]
    played = batch_rollout(world, [l.batch_policy() for l in learners], 0)
    assert played.terminals.any() and len(set(played.lengths.tolist())) > 1
    for b, L in enumerate(played.lengths):
        assert (played.rewards[L:, b] == 0).all()
        assert (played.positions[L:, b] == played.positions[L, b]).all()
    _, _, mean = played.summary()
    assert np.allclose(mean.sum(axis=0), played.rewards.sum(axis=0).mean(axis=0))


def test_vmas_world_is_batched_and_seeded_per_round():
    cfg = RunConfig(env="vmas:simple_spread", agents=3, learner="ppo", worlds=5, steps=4)
    world = make_batch(cfg)
    assert (world.copies, world.spaces.agents, world.spaces.actions) == (5, 3, 9)
    world.reset(0)
    assert world.state().shape == (5, 3 * world.spaces.observation + 1)  # every observation, then t / steps
    state = world.state()
    assert (state[:, :-1] == world.observations().reshape(5, -1)).all() and (state[:, -1] == 0).all()
    first = world.agent_positions().copy()
    make_batch(cfg).reset(0)
    again = make_batch(cfg)
    again.reset(0)
    assert (again.agent_positions() == first).all()
    step = world.step(np.zeros((5, 3), dtype=np.int64), np.ones(5, dtype=bool))
    assert step.rewards.shape == (5, 3) and not step.truncated.any()
    assert (world.state()[:, -1] == np.float32(1 / 4)).all()  # (the critic's clock: the steps left under no bootstrap)


BAD = {
    "unknown learner": (["--learner", "sac"], "--learner"),
    "no worlds": (["--learner", "ppo", "--worlds", "0"], "--worlds: Input should be greater than or equal to 1"),
    "clip out of range": (["--learner", "ppo", "--ppo-clip", "2"], "--ppo-clip: Input should be less than or equal to 1"),
    "step schedule": (["--learner", "ppo", "--schedule", "step"], "the ppo learner updates once per round"),
    "lockstep": (["--learner", "ppo", "--rollout", "lockstep"], "lockstep rollouts are the paper learner's"),
    "worlds under paper": (["--worlds", "4"], "--worlds 4 needs --learner ppo"),
    "box under paper": (["--env", "worlds:continuous"], "the paper learner chooses among discrete actions: use --learner ppo"),
    "vmas under paper": (["--env", "vmas:simple_spread"], "add --learner ppo"),
    "minibatches": (["--learner", "ppo", "--worlds", "2", "--ppo-minibatches", "64"], "use at most 30"),
    "frames": (["--learner", "ppo", "--worlds", "60000"], "use at most --worlds"),
    "continuous on the grid": (["--continuous-actions"], "--continuous-actions: a setting of mpe:NAME and vmas:NAME"),
    "no such vmas scenario": (["--learner", "ppo", "--env", "vmas:no_such_one"], "no such VMAS scenario"),
}


@pytest.mark.parametrize("args, needle", BAD.values(), ids=BAD.keys())
def test_bad_ppo_input_gets_one_line_and_exit_2(tmp_path, args, needle):
    result = Swarm()("run", *TINY, *args, "--out", tmp_path / "never")
    assert_one_line_error(result, needle)
    assert result.exit_code == 2 and not (tmp_path / "never").exists()


def test_vmas_missing_is_one_line(tmp_path, monkeypatch):
    import builtins

    real = builtins.__import__

    def no_vmas(name, *args, **kwargs):
        if name == "vmas" or name.startswith("vmas."):
            raise ImportError("No module named 'vmas'")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_vmas)
    result = Swarm()("run", *TINY, "--learner", "ppo", "--env", "vmas:navigation", "--out", tmp_path / "never")
    assert_one_line_error(result, "the vmas package is not installed")
    assert result.exit_code == 2


def test_a_checkpoint_round_trip_gives_the_same_update():
    cfg = RunConfig(env="grid", agents=3, learner="ppo", worlds=4, steps=10, malicious=["0:strategic"])
    runner = InProcessRunner(cfg)
    runner.run_episode(0)
    copy = [make(cfg, i) for i in range(3)]
    for mine, theirs in zip(copy, runner.learners, strict=True):
        mine.load_state_dict(theirs.state_dict())
    twin = InProcessRunner(cfg)
    twin.learners = copy
    a, b = runner.run_episode(1), twin.run_episode(1)
    assert a.rows == b.rows and a.training == b.training


def test_annealed_learning_rates_decay_linearly_over_the_run():
    """ppo.anneal: round e of E trains every network at its rate x (1 - e / E), the strategic kind's
    private critic too; off (the default), the rates stay the settings'."""
    ppo = {"anneal": True, "actor_lr": 1e-3, "critic_lr": 2e-3, "reward_lr": 4e-3}
    cfg = RunConfig(env="grid", agents=3, learner="ppo", worlds=2, steps=5, episodes=4, malicious=["0:strategic"], ppo=ppo)
    runner = InProcessRunner(cfg)
    strategic = runner.learners[0]
    for e in range(cfg.episodes):
        runner.run_episode(e)
        scale = 1 - e / 4
        assert strategic.learning_rates(e) == {"actor": 1e-3 * scale, "critic": 2e-3 * scale, "reward": 4e-3 * scale}
        for opt, rate in ((strategic.actor_opt, 1e-3), (strategic.critic_opt, 2e-3), (strategic.reward_opt, 4e-3),
                          (strategic.private_opt, 2e-3)):
            assert opt.lr == rate * scale
    plain = InProcessRunner(cfg.model_copy(update={"ppo": cfg.ppo.model_copy(update={"anneal": False})}))
    plain.run_episode(0)
    plain.run_episode(1)
    assert plain.learners[1].learning_rates(1) == {"actor": 1e-3, "critic": 2e-3, "reward": 4e-3}
    assert plain.learners[1].actor_opt.lr == 1e-3


def test_the_grid_under_ppo_runs_every_kind():
    """The grid's kinds under ppo (the adversarial one pulls with the grid's targets), B = 3."""
    cfg = RunConfig(env="grid", agents=4, learner="ppo", worlds=3, steps=12, episodes=2,
                    malicious=["0:adversarial", "1:strategic", "2:byzantine"])
    runner = InProcessRunner(cfg)
    rows = runner.run_episode(0).rows
    assert [r["behaviour"] for r in rows] == ["adversarial", "strategic", "byzantine", "cooperative"]
    assert rows[0]["objective"] < 0 and rows[0]["objective"] != rows[0]["reward"]
