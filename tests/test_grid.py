"""The grid world: moves, clipping, starts, episode ends, rewards, observations, PettingZoo API, metrics."""

from __future__ import annotations

import numpy as np
import pytest

from consensus_swarm.environment.grid import (
    DOWN,
    LEFT,
    RIGHT,
    STAY,
    UP,
    GridWorld,
    manhattan_distance,
    move,
    observation_scale,
    observe,
)
from consensus_swarm.environment.grid_parallel_env import GridWorldParallelEnv
from consensus_swarm.environment.metrics import EpisodeRecord, episode_rows

G = 6


def cell(row: int, col: int, g: int = G) -> int:
    return row * g + col


def expected_move(s: int, action: int, g: int = G) -> int:
    """The move written out case by case: row 0 is the top, moves stop at the border."""
    row, col = divmod(s, g)
    if action == LEFT and col > 0:
        col -= 1
    elif action == RIGHT and col < g - 1:
        col += 1
    elif action == UP and row > 0:
        row -= 1
    elif action == DOWN and row < g - 1:
        row += 1
    return row * g + col


def test_action_codes_are_the_reference_codes():
    assert (LEFT, DOWN, RIGHT, UP, STAY) == (0, 1, 2, 3, 4)


@pytest.mark.parametrize(
    "action,expected",
    [(LEFT, cell(2, 2)), (DOWN, cell(3, 3)), (RIGHT, cell(2, 4)), (UP, cell(1, 3)), (STAY, cell(2, 3))],
    ids=["LEFT", "DOWN", "RIGHT", "UP", "STAY"],
)
def test_every_action_from_an_interior_cell(action, expected):
    start = cell(2, 3)  # s = 15
    assert move(np.array([start]), np.array([action]), G).tolist() == [expected]
    world = GridWorld(n_agents=1, grid_size=G)
    world.reset()
    world.positions = np.array([start])
    assert world.step(np.array([action])).positions.tolist() == [expected]


BORDER_CASES = [
    # corners
    (cell(0, 0), LEFT, cell(0, 0)), (cell(0, 0), UP, cell(0, 0)), (cell(0, 0), RIGHT, cell(0, 1)), (cell(0, 0), DOWN, cell(1, 0)),
    (cell(0, 5), RIGHT, cell(0, 5)), (cell(0, 5), UP, cell(0, 5)), (cell(0, 5), LEFT, cell(0, 4)), (cell(0, 5), DOWN, cell(1, 5)),
    (cell(5, 0), LEFT, cell(5, 0)), (cell(5, 0), DOWN, cell(5, 0)), (cell(5, 0), RIGHT, cell(5, 1)), (cell(5, 0), UP, cell(4, 0)),
    (cell(5, 5), RIGHT, cell(5, 5)), (cell(5, 5), DOWN, cell(5, 5)), (cell(5, 5), LEFT, cell(5, 4)), (cell(5, 5), UP, cell(4, 5)),
    # edges, away from the corners: no wrap-around to the next or previous row
    (cell(2, 0), LEFT, cell(2, 0)), (cell(3, 5), RIGHT, cell(3, 5)), (cell(0, 3), UP, cell(0, 3)), (cell(5, 2), DOWN, cell(5, 2)),
    (cell(2, 0), UP, cell(1, 0)), (cell(3, 5), DOWN, cell(4, 5)), (cell(0, 3), LEFT, cell(0, 2)), (cell(5, 2), RIGHT, cell(5, 3)),
]


@pytest.mark.parametrize("start,action,expected", BORDER_CASES)
def test_clipping_at_borders_and_corners(start, action, expected):
    assert move(np.array([start]), np.array([action]), G).tolist() == [expected]


@pytest.mark.parametrize("g", [2, 4, 6])
def test_every_cell_and_action(g):
    cells = np.arange(g * g)
    for action in range(5):
        got = move(cells, np.full(g * g, action), g)
        assert got.tolist() == [expected_move(int(s), action, g) for s in cells]


def test_agents_may_share_a_cell():
    # two agents step onto the same cell: no blocking
    got = move(np.array([cell(1, 1), cell(1, 3)]), np.array([RIGHT, LEFT]), G)
    assert got.tolist() == [cell(1, 2), cell(1, 2)]


@pytest.mark.parametrize("n_agents,grid_size", [(5, 6), (3, 4), (36, 6), (4, 2)])
def test_starts_are_distinct_and_cover_the_grid(n_agents, grid_size):
    world = GridWorld(n_agents=n_agents, grid_size=grid_size, seed=11)
    seen = np.zeros(grid_size * grid_size, dtype=int)
    first = [world.reset() for _ in range(400)]
    for pos in first:
        assert len(set(pos.tolist())) == n_agents
        assert pos.min() >= 0 and pos.max() < grid_size * grid_size
        seen[pos] += 1
    assert np.all(seen > 0)  # every cell gets drawn
    # redrawn every episode
    assert len({tuple(p) for p in first}) > 1 or n_agents == grid_size * grid_size
    # roughly uniform: each cell is drawn about 400 * n / cells times
    expected = 400 * n_agents / grid_size**2
    assert np.all(np.abs(seen - expected) < 6 * np.sqrt(expected) + 1)


def test_same_seed_same_starts():
    a, b = GridWorld(seed=3), GridWorld(seed=3)
    for _ in range(20):
        assert a.reset().tolist() == b.reset().tolist()
    c = GridWorld(seed=4)
    assert [c.reset().tolist() for _ in range(5)] != [GridWorld(seed=3).reset().tolist() for _ in range(5)]


def test_consensus_end_terminates_exactly_when_all_agents_are_on_target():
    world = GridWorld(n_agents=3, grid_size=G, max_steps=100, episode_end="consensus")
    world.reset()
    world.positions = np.array([35, 34, 29])
    r = world.step(np.array([STAY, RIGHT, STAY]))  # agent 2 still at 29
    assert r.positions.tolist() == [35, 35, 29]
    assert not r.terminated and not r.truncated and not r.all_on_target
    r = world.step(np.array([STAY, STAY, DOWN]))
    assert r.positions.tolist() == [35, 35, 35]
    assert r.terminated and not r.truncated and r.all_on_target


def test_fixed_end_runs_every_step_and_reports_all_on_target():
    """The paper's episodes: all agents on the cell does not end the episode; the step budget does."""
    world = GridWorld(n_agents=2, grid_size=G, max_steps=4)
    assert world.episode_end == "fixed"
    world.reset()
    world.positions = np.array([34, 35])
    flags = [world.step(np.array([RIGHT, STAY])) for _ in range(4)]
    assert [r.all_on_target for r in flags] == [True] * 4
    assert [r.terminated for r in flags] == [False] * 4
    assert [r.truncated for r in flags] == [False, False, False, True]


def test_episode_end_must_be_known():
    with pytest.raises(ValueError, match="episode_end"):
        GridWorld(episode_end="sometimes")


@pytest.mark.parametrize("max_steps", [1, 5, 20])
def test_truncated_at_max_steps(max_steps):
    world = GridWorld(n_agents=2, grid_size=G, max_steps=max_steps, seed=0)
    world.reset()
    world.positions = np.array([0, 1])
    for t in range(1, max_steps + 1):
        r = world.step(np.array([STAY, STAY]))
        assert not r.terminated
        assert r.truncated == (t == max_steps), t


def test_termination_on_the_last_step_is_not_truncation():
    world = GridWorld(n_agents=2, grid_size=G, max_steps=2, episode_end="consensus")
    world.reset()
    world.positions = np.array([33, 35])
    assert not world.step(np.array([RIGHT, STAY])).truncated
    r = world.step(np.array([RIGHT, STAY]))
    assert r.terminated and not r.truncated


def test_rewards_are_computed_on_the_post_move_positions():
    world = GridWorld(n_agents=2, grid_size=G, reward="manhattan")
    world.reset()
    world.positions = np.array([34, 0])  # 1 and 10 cells from the target
    r = world.step(np.array([RIGHT, LEFT]))  # agent 0 reaches it, agent 1 is clipped
    assert r.rewards.tolist() == [0.0, -10.0]


@pytest.mark.parametrize("reward", ["manhattan", "euclidean", "n-norm", "chebyshev", "chebyshev-true", "combined"])
def test_rewards_follow_post_move_positions_on_random_walks(reward):
    from consensus_swarm.environment.rewards import make_reward

    fn = make_reward(reward)

    def by_hand(positions):
        rows, cols = np.divmod(positions, G)
        return fn(np.abs(rows - 5.0), np.abs(cols - 5.0))

    world = GridWorld(n_agents=4, grid_size=G, reward=reward, seed=5, max_steps=200)
    rng = np.random.default_rng(0)
    world.reset()
    differs_from_pre_move = 0
    for _ in range(200):
        before = world.positions.copy()
        r = world.step(rng.integers(0, 5, size=4))
        np.testing.assert_allclose(r.rewards, by_hand(r.positions))
        differs_from_pre_move += not np.allclose(r.rewards, by_hand(before))
        if r.terminated or r.truncated:
            break
    assert differs_from_pre_move > 50  # so the check above tells post-move from pre-move rewards


def test_manhattan_distance_helper():
    assert manhattan_distance(np.array([0, 35, 5, 30, 21]), 35, G).tolist() == [10, 0, 5, 5, 4]


def test_bad_actions_are_rejected():
    world = GridWorld(n_agents=2)
    world.reset()
    for bad in ([0], [0, 5], [-1, 0], [0, 1, 2]):
        with pytest.raises(ValueError):
            world.step(np.array(bad))


def test_bad_world_arguments_are_rejected():
    with pytest.raises(ValueError):
        GridWorld(n_agents=37, grid_size=6)
    with pytest.raises(ValueError):
        GridWorld(n_agents=0)
    with pytest.raises(ValueError):
        GridWorld(target=36)


def test_observation_scaling():
    centre, scale = observation_scale(6)
    assert centre == 17.5
    assert scale == pytest.approx(107.9167, abs=1e-4)  # variance of 0..35, (36^2 - 1) / 12
    s = np.arange(36)
    np.testing.assert_allclose(observe(s, 6), (s - 17.5) / 107.9167, rtol=1e-5)
    assert observe(s, 6).dtype == np.float32
    # other grid sizes: mean and variance of 0..G^2-1
    for g in (2, 4, 10):
        cells = np.arange(g * g)
        assert observation_scale(g) == pytest.approx((cells.mean(), cells.var()))


def test_world_observe_is_the_global_vector_of_all_positions():
    world = GridWorld(n_agents=5, seed=2)
    pos = world.reset()
    np.testing.assert_array_equal(world.observe(), observe(pos, 6))
    assert world.observe().shape == (5,)


def test_pettingzoo_parallel_api():
    from pettingzoo.test import parallel_api_test

    parallel_api_test(GridWorldParallelEnv(n_agents=3, grid_size=4, max_steps=30, seed=0), num_cycles=100)


def test_parallel_env_mirrors_the_world():
    env = GridWorldParallelEnv(n_agents=3, grid_size=G, max_steps=10)
    obs, infos = env.reset(seed=42)
    assert env.agents == ["agent_0", "agent_1", "agent_2"]
    start = env.world.positions.copy()
    for o in obs.values():
        np.testing.assert_array_equal(o, observe(start, G))
        assert env.observation_space("agent_0").contains(o)
    actions = {"agent_0": RIGHT, "agent_1": DOWN, "agent_2": STAY}
    obs, rewards, term, trunc, infos = env.step(actions)
    expected = [expected_move(int(s), a) for s, a in zip(start, (RIGHT, DOWN, STAY))]
    assert [infos[a]["position"] for a in env.possible_agents] == expected
    assert [rewards[a] for a in env.possible_agents] == [-float(manhattan_distance(np.array([p]), 35, G)[0]) for p in expected]
    # same seed, same start
    env2 = GridWorldParallelEnv(n_agents=3, grid_size=G, max_steps=10)
    env2.reset(seed=42)
    np.testing.assert_array_equal(env2.world.positions, start)


def test_parallel_env_ends_with_truncation():
    env = GridWorldParallelEnv(n_agents=2, grid_size=G, max_steps=3)
    env.reset(seed=0)
    for t in range(3):
        _, _, term, trunc, _ = env.step({a: STAY for a in env.agents})
    assert all(trunc.values()) and not any(term.values())
    assert env.agents == []


def hand_record() -> EpisodeRecord:
    """Three agents, four steps on the 6x6 grid, built by hand."""
    rec = EpisodeRecord(episode=7)
    rec.positions = [np.array(p) for p in ([33, 0, 28], [34, 1, 34], [35, 2, 35], [35, 2, 35], [35, 3, 29])]
    rec.actions = [np.array(a) for a in ([2, 2, 1], [2, 2, 2], [4, 4, 4], [4, 2, 3])]
    rec.rewards = [np.array(r, dtype=float) for r in ([-1, -9, -1], [0, -8, 0], [0, -8, 0], [0, -7, -1])]
    rec.terminated = False
    return rec


def test_episode_record_arrays():
    rec = hand_record()
    assert rec.length == 4
    positions, actions, rewards = rec.arrays()
    assert positions.shape == (5, 3) and positions.dtype == np.int64
    assert actions.shape == (4, 3) and actions.dtype == np.int64
    assert rewards.shape == (4, 3) and rewards.dtype == np.float64


def metrics(episode, positions, rewards, terminated) -> list[dict]:
    """episodes.csv's rows of a grid episode: the common columns and the grid's own measures."""
    measures = GridWorld(n_agents=positions.shape[1], grid_size=G).episode_measures(positions, rewards)
    n = positions.shape[1]
    return episode_rows(episode, rewards, terminated, ["cooperative"] * n, "complete", [0.0] * n, measures)


def test_episode_metrics_on_a_hand_built_record():
    rec = hand_record()
    positions, _, rewards = rec.arrays()
    rows = metrics(rec.episode, positions, rewards, rec.terminated)
    assert [r["agent"] for r in rows] == [0, 1, 2]
    assert all(r["episode"] == 7 and r["steps"] == 4 and r["terminated"] is False for r in rows)
    assert [r["reward"] for r in rows] == [-1.0, -32.0, -2.0]
    assert [r["final_distance"] for r in rows] == [0, 7, 1]  # cells 35, 3 = (0, 3), 29 = (4, 5)
    # post-move positions s_1..s_4 on cell 35: agent 0 three of four, agent 1 none, agent 2 two of four
    assert [r["time_on_target"] for r in rows] == [0.75, 0.0, 0.5]


def test_episode_metrics_of_a_terminated_episode():
    rec = EpisodeRecord(episode=0)
    rec.positions = [np.array([34, 29]), np.array([35, 35])]
    rec.actions = [np.array([2, 1])]
    rec.rewards = [np.array([0.0, 0.0])]
    rec.terminated = True
    positions, _, rewards = rec.arrays()
    rows = metrics(0, positions, rewards, True)
    assert [(r["steps"], r["terminated"], r["final_distance"], r["time_on_target"]) for r in rows] == [
        (1, True, 0, 1.0),
        (1, True, 0, 1.0),
    ]
