"""Metropolis weights (eq. 7) and the consensus step (eq. 4)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from consensus_swarm.agent.consensus import consensus_average, consensus_row
from consensus_swarm.topologies import complete, line, load_topology, random_connected, ring, shipped_names, star
from consensus_swarm.topologies.weights import metropolis_weights, neighbours

SHIPPED = shipped_names()
GENERATED = {
    "complete-5": complete(5),
    "complete-3": complete(3),
    "ring-5": ring(5),
    "ring-12": ring(12),
    "line-6": line(6),
    "star-7": star(7),
    "random-8": random_connected(8, p=0.2, seed=1),
    "random-15": random_connected(15, p=0.1, seed=4),
    "pair": complete(2),
}


def all_graphs():
    graphs = {f"shipped:{n}": load_topology(n) for n in SHIPPED}
    graphs.update(GENERATED)
    return graphs


GRAPHS = all_graphs()


def test_every_shipped_topology_is_covered():
    assert len(SHIPPED) >= 8
    assert {"complete-5", "ring-5", "star-5", "line-5"} <= set(SHIPPED)


@pytest.mark.parametrize("topo", GRAPHS.values(), ids=GRAPHS.keys())
def test_metropolis_weights_formula(topo):
    n, edges = topo.n_agents, topo.edges
    w = metropolis_weights(n, edges)
    deg = [sum(1 for e in edges if i in e) for i in range(n)]  # degrees counted by hand
    edge_set = {frozenset(e) for e in edges}
    assert w.shape == (n, n)
    np.testing.assert_array_equal(w, w.T)  # symmetric
    np.testing.assert_allclose(w.sum(axis=1), 1.0, rtol=0, atol=1e-12)  # rows sum to 1
    np.testing.assert_allclose(w.sum(axis=0), 1.0, rtol=0, atol=1e-12)  # so doubly stochastic
    for i, j in itertools.product(range(n), repeat=2):
        if i == j:
            expected = 1.0 - sum(1.0 / (1 + max(deg[i], deg[k])) for k in range(n) if frozenset((i, k)) in edge_set)
            assert w[i, i] == pytest.approx(expected, abs=1e-12)
            assert w[i, i] > 0  # Metropolis self weights are strictly positive
        elif frozenset((i, j)) in edge_set:
            assert w[i, j] == pytest.approx(1.0 / (1 + max(deg[i], deg[j])), abs=1e-15)
        else:
            assert w[i, j] == 0.0
    # the Topology's own matrix is the same
    np.testing.assert_array_equal(topo.weights, w)


@pytest.mark.parametrize("n", [2, 3, 5, 7, 8, 20])
def test_complete_graph_weights_are_one_over_n(n):
    """Exactly the float 1/N, self weights included, so every agent applies the very same row."""
    w = metropolis_weights(n, complete(n).edges)
    np.testing.assert_array_equal(w, np.full((n, n), 1.0 / n))


def test_complete_5_is_0_2_everywhere():
    w = load_topology("complete-5").weights
    np.testing.assert_array_equal(w, np.full((5, 5), 0.2))


def test_hand_computed_weights_of_star_and_line():
    # star-5: centre 0 has degree 4, leaves degree 1: w(0, j) = 1/5, w(0,0) = 1/5, w(j,j) = 4/5
    w = load_topology("star-5").weights
    expected = np.zeros((5, 5))
    expected[0, :] = expected[:, 0] = 0.2
    expected[np.arange(1, 5), np.arange(1, 5)] = 0.8
    np.testing.assert_allclose(w, expected, atol=1e-15)
    # line-5: degrees 1 2 2 2 1, every edge touches a degree-2 vertex: all edge weights 1/3
    w = load_topology("line-5").weights
    expected = np.array(
        [
            [2 / 3, 1 / 3, 0, 0, 0],
            [1 / 3, 1 / 3, 1 / 3, 0, 0],
            [0, 1 / 3, 1 / 3, 1 / 3, 0],
            [0, 0, 1 / 3, 1 / 3, 1 / 3],
            [0, 0, 0, 1 / 3, 2 / 3],
        ]
    )
    np.testing.assert_allclose(w, expected, atol=1e-15)


CONNECTED = {k: GRAPHS[k] for k in ("shipped:ring-20", "shipped:line-5", "shipped:star-5", "shipped:random-20",
                                    "ring-12", "line-6", "star-7", "random-8", "random-15", "complete-5")}


@pytest.mark.parametrize("topo", CONNECTED.values(), ids=CONNECTED.keys())
def test_repeated_averaging_converges_to_the_mean(topo):
    w = topo.weights
    rng = np.random.default_rng(topo.n_agents)
    x = rng.normal(size=(topo.n_agents, 4)) * 10  # four scalars per agent
    mean = x.mean(axis=0)
    for _ in range(3000):
        x = w @ x
        np.testing.assert_allclose(x.mean(axis=0), mean, atol=1e-9)  # the mean is preserved at every step
    np.testing.assert_allclose(x, np.broadcast_to(mean, x.shape), atol=1e-8)


def test_averaging_does_not_converge_on_a_disconnected_graph():
    """Control for the test above: two components each settle on their own mean."""
    w = metropolis_weights(4, [(0, 1), (2, 3)])
    x = np.array([0.0, 2.0, 10.0, 20.0])
    for _ in range(200):
        x = w @ x
    np.testing.assert_allclose(x, [1.0, 1.0, 15.0, 15.0])


@pytest.mark.parametrize("topo", [GRAPHS["complete-5"], GRAPHS["shipped:ring-5"], GRAPHS["star-7"]], ids=str)
def test_consensus_row(topo):
    w = topo.weights
    for i in range(topo.n_agents):
        np.testing.assert_array_equal(consensus_row(w, i, True), w[i])
        e_i = np.zeros(topo.n_agents)
        e_i[i] = 1.0
        np.testing.assert_array_equal(consensus_row(w, i, False), e_i)


@pytest.mark.parametrize("topo", GRAPHS.values(), ids=GRAPHS.keys())
def test_neighbours_are_the_graph_neighbours(topo):
    for i in range(topo.n_agents):
        expected = sorted({j for e in topo.edges for j in e if i in e and j != i})
        assert neighbours(topo.weights, i) == expected


def random_params(rng, n_agents):
    shapes = {"0.weight": (30, 5), "0.bias": (30,), "4.weight": (1, 30), "4.bias": (1,)}
    return {
        j: {name: rng.normal(size=shape).astype(np.float32) * 3 for name, shape in shapes.items()}
        for j in range(n_agents)
    }


def test_malicious_row_returns_own_params_bit_for_bit():
    rng = np.random.default_rng(0)
    params = random_params(rng, 5)
    w = complete(5).weights
    for i in range(5):
        out = consensus_average(consensus_row(w, i, False), params)
        assert list(out) == list(params[i])
        for name in out:
            assert out[name].dtype == np.float32
            assert out[name].tobytes() == params[i][name].tobytes()


def test_consensus_average_equals_hand_computed_weighted_sum():
    params = {
        0: {"w": np.array([[1.0, 2.0], [3.0, 4.0]], np.float32), "b": np.array([1.0], np.float32)},
        1: {"w": np.array([[0.0, 0.0], [0.0, 8.0]], np.float32), "b": np.array([-2.0], np.float32)},
        2: {"w": np.array([[4.0, 4.0], [4.0, 4.0]], np.float32), "b": np.array([5.0], np.float32)},
    }
    row = np.array([0.5, 0.25, 0.25])
    out = consensus_average(row, params)
    np.testing.assert_allclose(out["w"], [[1.5, 2.0], [2.5, 5.0]], rtol=0, atol=1e-7)
    np.testing.assert_allclose(out["b"], [0.5 - 0.5 + 1.25], rtol=0, atol=1e-7)
    assert list(out) == ["w", "b"]
    assert all(v.dtype == np.float32 for v in out.values())


@pytest.mark.parametrize("topo", [GRAPHS["complete-5"], GRAPHS["shipped:random-10"], GRAPHS["star-7"]], ids=str)
def test_consensus_average_equals_weighted_sum_on_a_graph(topo):
    rng = np.random.default_rng(7)
    params = random_params(rng, topo.n_agents)
    w = topo.weights
    for i in range(topo.n_agents):
        out = consensus_average(w[i], params)
        for name in out:
            expected = sum(w[i, j] * params[j][name].astype(np.float64) for j in range(topo.n_agents))
            np.testing.assert_allclose(out[name], expected.astype(np.float32), rtol=1e-6, atol=1e-6)


def test_consensus_average_ignores_agents_with_zero_weight_and_needs_the_rest():
    rng = np.random.default_rng(1)
    params = random_params(rng, 5)
    w = ring(5).weights  # agent 0's neighbours: 1 and 4
    only_needed = {j: params[j] for j in (0, 1, 4)}
    a = consensus_average(w[0], params)
    b = consensus_average(w[0], only_needed)
    for name in a:
        assert a[name].tobytes() == b[name].tobytes()
    with pytest.raises(KeyError):
        consensus_average(w[0], {j: params[j] for j in (0, 1)})  # agent 4's parameters are missing


def test_consensus_average_is_independent_of_insertion_order():
    rng = np.random.default_rng(2)
    n = 6
    params = random_params(rng, n)
    # weights whose float sums are order-sensitive
    row = rng.dirichlet(np.ones(n)) * (1 + 1e-7 * rng.normal(size=n))
    reference = consensus_average(row, params)
    orders = [list(p) for p in itertools.permutations(range(n))][::37]
    assert len(orders) > 10
    for order in orders:
        shuffled = {j: params[j] for j in order}
        out = consensus_average(row, shuffled)
        for name in reference:
            assert out[name].tobytes() == reference[name].tobytes(), order


def test_consensus_average_sums_in_agent_id_order_whatever_the_arrival_order():
    """Values whose float sum depends on the order: 1e30 + 1 - 1e30 is 0 or 1 depending on it."""
    big = np.float32(1e30)
    params = {
        0: {"x": np.array([big], np.float32)},
        1: {"x": np.array([3.0], np.float32)},
        2: {"x": np.array([-big], np.float32)},
    }
    row = np.full(3, 1 / 3)
    results = set()
    for order in itertools.permutations(range(3)):
        results.add(consensus_average(row, {j: params[j] for j in order})["x"].tobytes())
    assert len(results) == 1
    # summed 0, 1, 2: (1e30 + 1) loses the 1, then - 1e30 gives 0
    assert consensus_average(row, {2: params[2], 1: params[1], 0: params[0]})["x"][0] == 0.0
