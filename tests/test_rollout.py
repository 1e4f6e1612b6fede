"""Environment rollouts (the environment plays each episode whole with every agent's actor and random
state) against lockstep ones: the same action choice, the same random draws, the same numbers for
every adversary kind and aggregator; the messages that carry an actor and a trajectory, and what
their receivers refuse; the configuration's rules."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from consensus_swarm.agent.aggregators import AGGREGATORS
from consensus_swarm.agent.behaviours import KINDS
from consensus_swarm.agent.policy import Policy, actor_shapes, generator_from, layers_of, rng_state, set_rng_state
from consensus_swarm.config import ConfigError, RunConfig, build_config
from consensus_swarm.coordinator.inproc import InProcessRunner
from consensus_swarm.environment.grid import GridWorld
from consensus_swarm.environment.rollout import RolloutActor, rollout
from consensus_swarm.environment.world import Spaces
from consensus_swarm.protocol.messages import Actor, AgentTrajectory, ProtocolError, RandomState


def random_layers(n_in: int, rng: np.random.Generator, hidden: int = 30) -> list:
    dims = [(hidden, n_in), (hidden, hidden), (5, hidden)]
    return [(rng.normal(size=d) / np.sqrt(d[1]), rng.normal(size=d[0]) * 0.1) for d in dims]


def old_act(policy: Policy, rng: np.random.Generator, epsilon: float, obs: np.ndarray) -> int:
    """The action choice as the learner made it before agent/policy.py (searchsorted on the cdf)."""
    if rng.random() < epsilon:
        return int(rng.integers(5))
    cdf = np.cumsum(policy(obs))
    return int(min(np.searchsorted(cdf, rng.random() * cdf[-1], side="right"), 4))


@pytest.mark.parametrize("epsilon", [0.0, 0.01, 0.5, 1.0])
def test_the_action_choice_is_the_learners_of_before(epsilon):
    """bisect on the remembered cdf draws what np.searchsorted on a fresh cumsum drew, with the
    same random numbers, for peaked and flat policies alike."""
    rng = np.random.default_rng(7)
    for scale in (0.1, 1.0, 30.0):
        layers = [(w * scale, b) for w, b in random_layers(4, rng)]
        policy, mine, theirs = Policy(layers), np.random.default_rng(1), np.random.default_rng(1)
        states = [rng.normal(size=4).astype(np.float32) for _ in range(20)]
        for t in range(400):
            obs = states[t % len(states)]
            assert policy.act(mine, epsilon, obs) == old_act(Policy(layers), theirs, epsilon, obs)
        assert mine.bit_generator.state == theirs.bit_generator.state


def test_a_policy_remembers_its_states_and_refuses_another_kind():
    layers = random_layers(3, np.random.default_rng(0))
    policy = Policy(layers)
    obs = np.array([0.1, -0.2, 0.3], dtype=np.float32)
    pi = policy(obs)
    assert policy(obs.copy()) is pi and not pi.flags.writeable
    np.testing.assert_array_equal(pi, Policy(layers)(obs))
    assert abs(pi.sum() - 1) < 1e-12
    with pytest.raises(ValueError, match="this policy acts on float32"):
        policy(obs.astype(np.float64))
    with pytest.raises(ValueError, match="acts on float32"):
        policy(np.zeros(4, dtype=np.float32))


def test_a_random_state_travels_exactly():
    g = np.random.default_rng([3, 1, 4])
    g.random(7)
    g.integers(5, size=3)  # (leaves a buffered 32-bit word behind: has_uint32)
    copy = generator_from(RandomState(**rng_state(g)).model_dump())
    assert copy.bit_generator.state == g.bit_generator.state
    np.testing.assert_array_equal(copy.random(50), g.random(50))
    for bad in ({}, {"state": b"x", "inc": bytes(16), "has_uint32": 0, "uinteger": 0},
                {"state": bytes(16), "inc": bytes(16), "has_uint32": 2, "uinteger": 0}):
        with pytest.raises(ValueError, match="not a PCG64 state"):
            set_rng_state(copy, bad)
    with pytest.raises(ValueError, match="only PCG64"):
        rng_state(np.random.Generator(np.random.MT19937(0)))


def test_a_rollout_draws_what_each_agent_would_draw_acting_step_by_step():
    n, steps = 3, 60
    rng = np.random.default_rng(0)
    layers = [random_layers(n, rng) for _ in range(n)]
    played = rollout(GridWorld(n_agents=n, max_steps=steps, seed=5),
                     [RolloutActor(Policy(l), np.random.default_rng(i), 0.2) for i, l in enumerate(layers)], 0)
    world, gens = GridWorld(n_agents=n, max_steps=steps, seed=5), [np.random.default_rng(i) for i in range(n)]
    positions = [world.reset()]
    for t in range(steps):
        obs = world.observe()
        np.testing.assert_array_equal(played.states[t], obs)
        actions = [old_act(Policy(layers[i]), gens[i], 0.2, obs) for i in range(n)]
        np.testing.assert_array_equal(played.actions[t], actions)
        positions.append(world.step(np.array(actions)).positions)
    np.testing.assert_array_equal(played.positions, np.stack(positions))
    assert played.rewards.shape == (steps, n) and not played.terminated
    trajectory = played.trajectory(1)
    np.testing.assert_array_equal(trajectory.actions, played.actions[:, 1])


FEW_STEPS = {"reward_steps": 5, "critic_steps": 5, "actor_steps": 2}  # (what is compared does not need more)


def run_inproc(cfg: RunConfig) -> list:
    rows = []
    runner = InProcessRunner(cfg)
    runner.run(lambda result: rows.append((result.rows, result.consensus, result.training, result.suspicion,
                                           {k: v.tobytes() for k, v in result.trajectory.items()})))
    return rows


@pytest.mark.parametrize("aggregator", AGGREGATORS)
def test_both_rollouts_give_the_same_numbers_for_every_kind_and_aggregator(aggregator):
    """In one process, every adversary kind beside cooperative agents, under each aggregator:
    every row of every output and every trajectory array is the same under both rollouts."""
    kinds = [k for k in KINDS if k != "cooperative"]
    n = len(kinds) + 2
    base = dict(agents=n, grid_size=4, episodes=3, steps=15, seed=4, aggregator=aggregator, trim=1, round_timeout=1.0,
                malicious=[f"{i}:{k}" for i, k in enumerate(kinds, 1)], learning=FEW_STEPS)
    whole = run_inproc(RunConfig(**base, rollout="environment"))
    step_by_step = run_inproc(RunConfig(**base, rollout="lockstep"))
    assert whole == step_by_step


def test_a_rollout_change_mid_run_changes_no_number():
    base = dict(agents=3, grid_size=4, episodes=4, steps=20, seed=2, malicious=["0:adversarial"], learning=FEW_STEPS)
    switched = run_inproc(
        RunConfig(**base, changes=[{"episode": 1, "rollout": "lockstep"}, {"episode": 3, "rollout": "environment"}])
    )
    assert switched == run_inproc(RunConfig(**base))


def test_auto_is_environment_under_the_episode_schedule_and_lockstep_under_the_step_schedule():
    assert RunConfig().rollout_mode() == "environment"
    assert RunConfig(learning={"schedule": "step"}).rollout_mode() == "lockstep"
    assert RunConfig(rollout="lockstep").rollout_mode() == "lockstep"


@pytest.mark.parametrize("overrides, needle", [
    ({"learning.schedule": "step", "rollout": "environment"}, "rollout: environment rollouts need the episode schedule"),
    ({"rollout": "sideways"}, "rollout"),
    ({"agents": 36, "steps": 10000}, "steps: an episode of 10000 steps of 36 agents travels in frames of 8.3 MiB"),
])
def test_bad_rollout_settings_are_refused_naming_the_field(overrides, needle):
    with pytest.raises(ConfigError, match=needle):
        build_config(None, overrides)


def test_the_longest_episode_the_frames_carry():
    """Steps x agents is bounded by the frame limit: 1000 steps of 100 agents fit, with room."""
    RunConfig(agents=100, grid_size=10, steps=1000)
    RunConfig(agents=100, grid_size=10, steps=3466)
    with pytest.raises(ValueError, match="at most 3466 steps for 100 agents"):
        RunConfig(agents=100, grid_size=10, steps=3500)


def test_what_the_environment_and_an_agent_refuse_of_a_rollout():
    """The environment takes an actor only as the actor network of an agent of its run (names,
    shapes, float32); an agent a trajectory only of its own, of one episode of the run."""
    from consensus_swarm.processes.agent import AgentShell
    from consensus_swarm.processes.environment import EnvironmentShell

    rng = RandomState(**rng_state(np.random.default_rng(0)))
    shapes = actor_shapes(3, 30, 5)
    params = {k: np.zeros(s, dtype=np.float32) for k, s in shapes.items()}
    env = SimpleNamespace(cfg=SimpleNamespace(agents=3), actor_shapes=[shapes] * 3)
    good = Actor(epoch=0, agent=2, episode=0, params=params, epsilon=0.5, rng=rng)
    EnvironmentShell.check_actor(env, good)
    assert [w.shape for w, _ in layers_of(good.params)] == [(30, 3), (30, 30), (5, 30)]
    for bad in (good.model_copy(update={"agent": 3}),
                good.model_copy(update={"params": {**params, "4.bias": np.zeros(6, dtype=np.float32)}}),
                good.model_copy(update={"params": {**params, "0.weight": np.zeros((30, 3))}}),
                good.model_copy(update={"params": {k: v for k, v in params.items() if k != "2.bias"}})):
        with pytest.raises(ProtocolError, match="actor of agent"):
            EnvironmentShell.check_actor(env, bad)
    for value in (-0.1, 1.5):
        with pytest.raises(ValueError):
            Actor(epoch=0, agent=2, episode=0, params=params, epsilon=value, rng=rng)
    with pytest.raises(ValueError):
        RandomState(state=bytes(15), inc=bytes(16), has_uint32=0, uinteger=0)
    agent = SimpleNamespace(
        cfg=SimpleNamespace(agents=3, steps=10, batched=lambda: False), id=1, spaces=Spaces(3, 5, 3, 3, shared=True)
    )
    trajectory = AgentTrajectory(epoch=0, agent=1, episode=0, states=np.zeros((5, 3), dtype=np.float32),
                                 positions=np.zeros((5, 3), dtype=np.int64), actions=np.zeros(4, dtype=np.int64),
                                 rewards=np.zeros((4, 3)), terminated=False, rng=rng)
    AgentShell.check_trajectory(agent, trajectory)
    for bad in (trajectory.model_copy(update={"agent": 0}),
                trajectory.model_copy(update={"rewards": np.zeros((4, 2))}),
                trajectory.model_copy(update={"actions": np.zeros(5, dtype=np.int64)}),
                trajectory.model_copy(update={"observations": np.zeros((5, 3), dtype=np.float32)}),
                trajectory.model_copy(update={"states": np.zeros((12, 3), dtype=np.float32),
                                              "positions": np.zeros((12, 3), dtype=np.int64),
                                              "actions": np.zeros(11, dtype=np.int64), "rewards": np.zeros((11, 3))})):
        with pytest.raises(ProtocolError, match="trajectory of episode 0"):
            AgentShell.check_trajectory(agent, bad)
