"""The adversary kinds: what each publishes and what it learns from, checked against its definition
(agent/behaviours.py), the consensus measures against a computation by hand, and every bad input.

Most checks set a kind against the kind it is defined from, on the same seed and trajectory: an
``adversarial`` agent is a ``greedy`` one whose own reward is the adversarial reward; a
``strategic`` agent's actor and private critic are a greedy agent's, its published networks
those of a greedy agent whose reward is the negated team reward; a ``byzantine`` agent learns as
a greedy one and publishes its parameters times ``byzantine_scale``.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import TINY, assert_one_line_error

from consensus_swarm.agent.behaviours import (
    ADVERSARIES,
    AdversarySettings,
    adversarial_reward,
    canonical,
    default_targets,
    parse_malicious,
    shared_shapes,
)
from consensus_swarm.agent.consensus import consensus_measures
from consensus_swarm.agent.networks import get_params
from consensus_swarm.agent.paper import PaperLearner
from consensus_swarm.agent.settings import LearningConfig
from consensus_swarm.config import RunConfig
from consensus_swarm.coordinator.inproc import InProcessRunner
from consensus_swarm.environment.grid import observe
from consensus_swarm.topologies import complete

N = 3
T = 8
QUICK = dict(reward_steps=4, critic_steps=4, actor_steps=2)


def trajectory(seed: int = 0):
    rng = np.random.default_rng(seed)
    positions = np.stack([rng.choice(36, size=N, replace=False) for _ in range(T + 1)])
    actions = rng.integers(0, 5, size=(T, N))
    rewards = -rng.integers(0, 11, size=(T, N)).astype(np.float64)
    return observe(positions, 6), positions, actions, rewards


def learner(kind: str, schedule: str = "episode", agent: int = 0, **adversary) -> PaperLearner:
    behaviours = ["cooperative"] * N
    behaviours[agent] = kind
    l = PaperLearner(agent, N, LearningConfig(schedule=schedule, **QUICK), seed=5, weights=complete(N).weights,
                behaviour=kind, adversary=AdversarySettings(**adversary))
    l.configure(behaviours, complete(N).weights)
    return l


def neighbours_params(seed: int = 1) -> dict[int, dict[str, np.ndarray]]:
    """Made-up parameters of agents 1 and 2 for the consensus rounds."""
    rng = np.random.default_rng(seed)
    shapes = shared_shapes(N, 30)
    return {j: {k: rng.normal(size=s).astype(np.float32) for k, s in shapes.items()} for j in (1, 2)}


def update(l: PaperLearner, traj, rewards=None) -> list[dict]:
    """Run one episode (or, on the step schedule, one step) of ``l``'s update alone, answering
    every round with the same made-up neighbours; returns what it published at each round."""
    states, positions, actions, own_rewards = traj
    rewards = own_rewards if rewards is None else rewards
    if l.cfg.schedule == "episode":
        gen = l.episode_update(0, states, positions, actions[:, l.id], rewards)
    else:
        gen = l.step_update(states[0], int(actions[0, l.id]), rewards[0], positions[1], states[1], False)
    others = neighbours_params()
    published = []
    try:
        out = next(gen)
        while True:
            published.append(out)
            names = set(out)
            out = gen.send({j: {k: v for k, v in p.items() if k in names} for j, p in others.items()})
    except StopIteration:
        return published


def same(a: dict, b: dict) -> bool:
    return list(a) == list(b) and all(a[k].tobytes() == b[k].tobytes() for k in a)


def nets(l: PaperLearner) -> dict[str, dict]:
    return {name: get_params(getattr(l, name)) for name in ("actor", "critic", "reward_net")}


# ------------------------------------------------------------------ names and parsing
def test_malicious_ids_and_kinds():
    assert parse_malicious(0) == (0, "greedy")
    assert parse_malicious("3") == (3, "greedy")
    assert parse_malicious("1:adversarial") == (1, "adversarial")
    assert parse_malicious("2:malicious") == (2, "greedy")  # the old name of greedy
    assert parse_malicious("speaker_0:byzantine") == ("speaker_0", "byzantine")  # a name, made an id once the world is known
    for bad in ("", "a b", "1:sneaky", "1:cooperative", True):
        with pytest.raises(ValueError):
            parse_malicious(bad)
    assert canonical("malicious") == "greedy"
    cfg = RunConfig(malicious=[0, "2:byzantine"])
    assert cfg.malicious == ["0:greedy", "2:byzantine"]
    assert cfg.behaviours() == ["greedy", "cooperative", "byzantine", "cooperative", "cooperative"]


def test_adversarial_reward_is_minus_three_sum_of_manhattan_distances():
    targets = np.array(default_targets(0, 3, 35))
    assert targets.tolist() == [35, 0, 0]
    # agent 0 at (5,5) on its target; agent 1 at (0,1): 1 from cell 0; agent 2 at (2,3): 5 from cell 0
    assert adversarial_reward(np.array([35, 1, 15]), targets, 6) == -3.0 * (0 + 1 + 5)
    positions = np.array([[35, 1, 15], [0, 0, 0]])
    np.testing.assert_array_equal(adversarial_reward(positions, targets, 6), [-18.0, -3.0 * (10 + 0 + 0)])


# ----------------------------------------------------------- each kind's definition
@pytest.mark.parametrize("schedule", ["episode", "step"])
def test_greedy_publishes_its_own_and_skips_consensus(schedule):
    l = learner("greedy", schedule)
    published = update(l, trajectory())
    assert same(published[-1], {k: v for k, v in l.shared_params().items() if k in published[-1]})


@pytest.mark.parametrize("schedule", ["episode", "step"])
def test_adversarial_learns_the_adversarial_reward(schedule):
    traj = trajectory(2)
    adv = learner("adversarial", schedule)
    update(adv, traj)
    r_adv = adversarial_reward(traj[1][1:], np.array(default_targets(0, N, 35)), 6)
    rewards = traj[3].copy()
    rewards[:, 0] = r_adv
    reference = learner("greedy", schedule)
    update(reference, traj, rewards)
    for name, params in nets(adv).items():
        assert same(params, nets(reference)[name]), name
    assert adv.outcome(traj[1][1:], traj[3])["objective"] == r_adv.sum()


def test_adversarial_targets_and_joining_consensus():
    traj = trajectory(3)
    targets = (10, 20, 30)
    adv = learner("adversarial", targets=targets, consensus="join")
    published = update(adv, traj)
    r_adv = adversarial_reward(traj[1][1:], np.array(targets), 6)
    assert adv.objective(traj[1][1:], traj[3]).tolist() == r_adv.tolist()
    # joining: its critic after the last round is the Metropolis average of what it and they sent
    others = neighbours_params()
    expected = {}
    for k in published[-1]:
        expected[k] = ((published[-1][k].astype(np.float64) + others[1][k] + others[2][k]) / 3).astype(np.float32)
    got = {k: v for k, v in adv.shared_params().items() if k.startswith("critic/")}
    for k in got:
        np.testing.assert_allclose(got[k], expected[k], rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("schedule", ["episode", "step"])
def test_strategic_keeps_a_private_critic_and_publishes_the_negated_team_reward(schedule):
    traj = trajectory(4)
    s = learner("strategic", schedule)
    published = update(s, traj)
    own = learner("greedy", schedule)
    update(own, traj)
    negated = traj[3].copy()
    negated[:, 0] = -traj[3][:, [1, 2]].mean(axis=1)  # minus the cooperative agents' mean reward
    public = learner("greedy", schedule)
    update(public, traj, negated)
    assert same(get_params(s.actor), get_params(own.actor))
    assert same(get_params(s.private_critic), get_params(own.critic))
    assert same(get_params(s.critic), get_params(public.critic))
    assert same(get_params(s.reward_net), get_params(public.reward_net))
    assert same(published[-1], {k: v for k, v in s.shared_params().items() if k in published[-1]})
    assert not same(get_params(s.critic), get_params(s.private_critic))


@pytest.mark.parametrize("schedule", ["episode", "step"])
def test_faulty_publishes_fixed_parameters_and_trains_only_its_actor(schedule, tmp_path):
    l = learner("faulty", schedule)
    before = nets(l)
    published = update(l, trajectory(5))
    after = nets(l)
    assert same(after["critic"], before["critic"]) and same(after["reward_net"], before["reward_net"])
    assert not same(after["actor"], before["actor"])
    assert all(same(p, {k: v for k, v in l.shared_params().items() if k in p}) for p in published)
    # with faulty_params it publishes the file's tensors
    rng = np.random.default_rng(0)
    fixed = {k: rng.normal(size=s).astype(np.float32) for k, s in shared_shapes(N, 30).items()}
    l = learner("greedy", schedule, faulty_params=fixed)
    l.configure(["faulty", "cooperative", "cooperative"], complete(N).weights)
    published = update(l, trajectory(5))
    assert same(published[-1], {k: fixed[k] for k in published[-1]})


@pytest.mark.parametrize("schedule", ["episode", "step"])
def test_byzantine_learns_as_greedy_and_publishes_scaled_parameters(schedule):
    traj = trajectory(6)
    b = learner("byzantine", schedule, byzantine_scale=-10.0)
    published = update(b, traj)
    g = learner("greedy", schedule)
    update(g, traj)
    for name, params in nets(b).items():
        assert same(params, nets(g)[name]), name
    held = b.shared_params()
    for k, v in published[-1].items():
        np.testing.assert_array_equal(v, (held[k].astype(np.float64) * -10.0).astype(np.float32))


def test_byzantine_noise_is_finite_gaussian_and_leaves_the_actions_alone():
    traj = trajectory(7)
    b = learner("byzantine", byzantine_noise=2.0)
    g = learner("greedy")
    published = update(b, traj)
    update(g, traj)
    values = np.concatenate([v.ravel() for v in published[-1].values()])
    assert np.isfinite(values).all() and abs(values.std() - 2.0) < 0.2 and abs(values.mean()) < 0.2
    assert same(get_params(b.actor), get_params(g.actor))
    obs = traj[0][0]
    assert [b.act(obs, 3) for _ in range(20)] == [g.act(obs, 3) for _ in range(20)]


def test_kinds_switch_at_runtime_and_checkpoints_keep_their_state():
    l = learner("cooperative")
    l.configure(["strategic", "cooperative", "cooperative"], complete(N).weights)
    assert l.private_critic is not None and same(get_params(l.private_critic), get_params(l.critic))
    update(l, trajectory(8))
    state = l.state_dict()
    again = learner("cooperative")
    again.load_state_dict(state)
    assert again.behaviour == "strategic" and same(get_params(again.private_critic), get_params(l.private_critic))


# -------------------------------------------------------------- consensus measures
def test_consensus_measures_by_hand():
    held = {0: {"critic/w": np.array([1.0, 2.0], np.float32), "reward/w": np.array([0.0], np.float32)},
            1: {"critic/w": np.array([3.0, 2.0], np.float32), "reward/w": np.array([1.0], np.float32)},
            2: {"critic/w": np.array([5.0, 2.0], np.float32), "reward/w": np.array([3.0], np.float32)}}
    published = {0: {"critic/w": np.array([-1.0, 2.0], np.float32), "reward/w": np.array([0.0], np.float32)},
                 1: held[1], 2: held[2]}
    rows = consensus_measures(["greedy", "cooperative", "cooperative"], held, published)
    got = {(r["agent"], r["net"]): (r["disagreement"], r["distance_to_malicious"]) for r in rows}
    # cooperative mean: critic (4, 2), reward 2; agent 0 published critic (-1, 2), reward 0
    assert got[0, "critic"] == (3.0, None) and got[0, "reward"] == (2.0, None)
    assert got[1, "critic"] == (1.0, 4.0) and got[1, "reward"] == (1.0, 1.0)
    assert got[2, "critic"] == (1.0, 6.0) and got[2, "reward"] == (1.0, 3.0)
    assert [(r["agent"], r["net"]) for r in rows] == [(i, n) for i in range(3) for n in ("critic", "reward")]
    none = consensus_measures(["greedy", "faulty", "byzantine"], held, published)
    assert all(r["disagreement"] is None for r in none)


@pytest.mark.parametrize("schedule", ["episode", "step"])
def test_consensus_csv_of_a_small_run_against_the_learners(schedule):
    """On the complete graph cooperative agents average the same parameters: disagreement 0, and
    every number is the norm computed here from the learners' own networks."""
    cfg = RunConfig(agents=3, episodes=2, steps=10, seed=2, transport="inproc", malicious=["0:byzantine"],
                    learning=LearningConfig(schedule=schedule)).resolved()
    runner = InProcessRunner(cfg)
    for e in range(2):
        result = runner.run_episode(e)
        learners = runner.learners
        for row in result.consensus:
            assert row["episode"] == e
            flat = lambda p: np.concatenate(
                [v.astype(np.float64).ravel() for k, v in p.items() if k.startswith(row["net"] + "/")]
            )
            mine = flat(learners[row["agent"]].shared_params())
            mean = (flat(learners[1].shared_params()) + flat(learners[2].shared_params())) / 2
            assert row["disagreement"] == pytest.approx(np.linalg.norm(mine - mean), rel=1e-12)
            if row["agent"] == 0:
                assert row["distance_to_malicious"] is None and row["disagreement"] > 0
            else:
                assert row["disagreement"] == 0.0
                published = flat(learners[0].published)
                assert row["distance_to_malicious"] == pytest.approx(np.linalg.norm(mine - published), rel=1e-12)
                assert row["distance_to_malicious"] > row["disagreement"]


def _distance_to_faulty(schedule: str, episodes: int) -> tuple[float, float]:
    """Cooperative agents' mean L2 distance to a faulty agent's critic: before any round, and after
    the last episode (complete graph of 3, 30 steps per episode)."""
    cfg = RunConfig(agents=3, episodes=episodes, steps=30, seed=1, transport="inproc", malicious=["0:faulty"],
                    learning=LearningConfig(schedule=schedule)).resolved()
    runner = InProcessRunner(cfg)
    fixed = runner.learners[0].shared_params()
    flat = lambda p: np.concatenate([v.astype(np.float64).ravel() for k, v in p.items() if k.startswith("critic/")])
    start = np.mean([np.linalg.norm(flat(runner.learners[i].shared_params()) - flat(fixed)) for i in (1, 2)])
    for e in range(episodes):
        rows = runner.run_episode(e).consensus
    end = np.mean([r["distance_to_malicious"] for r in rows if r["agent"] != 0 and r["net"] == "critic"])
    return float(start), float(end)


def test_a_faulty_agent_captures_its_neighbours_under_the_step_schedule_far_more():
    """A stubborn agent pulls its neighbours towards it at every round: 30 rounds per episode on
    the step schedule, one per network on the episode schedule, with up to 100 local steps between.
    Measured (seed 1): from 16.1 to 0.36 after one step-schedule episode and 0.30 after two; to 9.9
    and 7.1 on the episode schedule."""
    start, step_end = _distance_to_faulty("step", 2)
    _, episode_end = _distance_to_faulty("episode", 2)
    assert step_end < 0.05 * start  # captured: the distance shrank over the rounds
    assert episode_end > 0.25 * start  # far less: the local training keeps them away
    assert step_end < 0.1 * episode_end


# ------------------------------------------------------------------- bad input
BAD = {
    "unknown kind": (["--malicious", "0:sneaky"], "--malicious", "sneaky"),
    "not an id": (["--malicious", "x y:greedy"], "--malicious", "ID:KIND"),
    "no names on the grid": (
        ["--malicious", "x:greedy"],
        "--malicious",
        "'x': this world's agents have no names; give a 0-based id",
    ),
    "cooperative is no adversary": (["--malicious", "1:cooperative"], "--malicious", "not an adversary"),
    "same agent twice": (["--malicious", "1:greedy", "--malicious", "1:faulty"], "--malicious", "twice"),
    "unknown episode end": (["--episode-end", "sometimes"], "--episode-end", "fixed"),
}


@pytest.mark.parametrize("args,flag,needle", BAD.values(), ids=BAD.keys())
def test_bad_kind_flags_are_refused(swarm, tmp_path, args, flag, needle):
    result = swarm("run", *TINY, "--out", str(tmp_path / "never"), *args)
    assert result.exit_code == 2
    assert_one_line_error(result, flag, needle)
    assert not (tmp_path / "never").exists()


BAD_FIELDS = {
    "scale 0": ("byzantine_scale: 0\n", "byzantine_scale"),
    "scale inf": ("byzantine_scale: .inf\n", "byzantine_scale"),
    "noise negative": ("byzantine_noise: -1\n", "byzantine_noise"),
    "targets off the grid": ("adversary_targets: [0, 99, 3]\n", "adversary_targets"),
    "targets too few": ("adversary_targets: [0, 1]\n", "adversary_targets"),
    "consensus maybe": ("adversary_consensus: maybe\n", "adversary_consensus"),
    "faulty file missing": ("faulty_params: /no/such.npz\n", "faulty_params"),
    "kind in changes": ("changes: [{episode: 1, agent: 0, behaviour: sneaky}]\n", "changes"),
}


@pytest.mark.parametrize("text,field", BAD_FIELDS.values(), ids=BAD_FIELDS.keys())
def test_bad_kind_fields_are_refused(swarm, tmp_path, text, field):
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(text)
    result = swarm("run", *TINY, "--config", str(cfg), "--out", str(tmp_path / "never"))
    assert result.exit_code == 2
    assert_one_line_error(result, field)


def test_faulty_params_of_the_wrong_shape_are_refused(swarm, tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, **{k: np.zeros((2, 2), np.float32) for k in shared_shapes(3, 30)})
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(f"faulty_params: {bad}\n")
    result = swarm("run", *TINY, "--config", str(cfg), "--out", str(tmp_path / "never"))
    assert_one_line_error(result, "faulty_params", "shape")


def test_faulty_params_from_a_file_are_published(swarm, tmp_path):
    rng = np.random.default_rng(3)
    fixed = {k: rng.normal(size=s).astype(np.float32) for k, s in shared_shapes(3, 30).items()}
    path = tmp_path / "fixed.npz"
    np.savez(path, **fixed)
    cfg = RunConfig(agents=3, episodes=1, steps=5, transport="inproc", malicious=["0:faulty"], faulty_params=str(path))
    runner = InProcessRunner(cfg.resolved())
    runner.run_episode(0)
    assert same(runner.learners[0].published, {k: fixed[k] for k in runner.learners[0].published})


def test_inject_refuses_an_unknown_kind(swarm, tmp_path):
    result = swarm("inject", "--run", str(tmp_path), "--agent", "0", "--behaviour", "sneaky")
    assert_one_line_error(result, "--behaviour", "sneaky")
    assert result.exit_code == 2


def test_every_adversary_kind_is_documented():
    from consensus_swarm.agent.behaviours import KINDS

    assert set(ADVERSARIES) == set(KINDS) - {"cooperative"}
    for kind in KINDS.values():
        assert kind.summary and kind.source
