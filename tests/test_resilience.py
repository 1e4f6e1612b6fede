"""Resilient consensus: every aggregator against values computed by hand, graph robustness on known
graphs, detection, isolation, silent neighbours, and every bad input."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from conftest import TINY, Swarm, assert_one_line_error
from reports import check_figures, section, table_rows

from consensus_swarm.agent.aggregators import (
    Aggregator,
    aggregate,
    clipped,
    median,
    metropolis,
    projection,
    resilient_mean,
    trimmed_mean,
)
from consensus_swarm.agent.consensus import consensus_average
from consensus_swarm.agent.detection import Detection, Suspicion, scores
from consensus_swarm.config import RunConfig, load_config_file
from consensus_swarm.coordinator.inproc import InProcessRunner
from consensus_swarm.experiments.running.runner import MANIFEST
from consensus_swarm.topologies import GENERATORS, complete, ring
from consensus_swarm.topologies.robustness import is_robust, max_trim

ROW = np.array([0.4, 0.2, 0.2, 0.2])  # agent 0's Metropolis row: itself 0.4, three neighbours 0.2


def p(*values) -> dict:
    return {"critic/w": np.array(values, dtype=np.float32)}


def same(a: dict, b: dict) -> bool:
    return list(a) == list(b) and all(a[k].tobytes() == b[k].tobytes() for k in a)


# ----------------------------------------------------------------------- aggregators by hand
def test_metropolis_is_eq_4_and_folds_a_missing_neighbour_into_the_own_weight():
    own, got = p(1.0, 0.0), {1: p(2.0, 1.0), 2: p(4.0, 2.0), 3: p(8.0, 3.0)}
    out = metropolis(ROW, 0, own, got)
    np.testing.assert_allclose(out["critic/w"], [0.4 + 0.4 + 0.8 + 1.6, 0.2 + 0.4 + 0.6])  # 3.2, 1.2
    assert same(out, consensus_average(ROW, {**got, 0: own}))  # the very bits of eq. (4)
    # neighbour 3 silent: its 0.2 goes to agent 0's own weight (0.6)
    np.testing.assert_allclose(metropolis(ROW, 0, own, {1: got[1], 2: got[2]})["critic/w"], [0.6 + 0.4 + 0.8, 0.2 + 0.4])


def test_none_keeps_the_agents_own_parameters_whatever_it_receives():
    """No consensus (each agent alone): the new parameters are the agent's own, a copy of them."""
    own, got = p(1.0, 0.0), {1: p(2.0, 1.0), 2: p(400.0, 2.0)}
    out = aggregate(Aggregator(aggregator="none"), ROW, 0, own, got)
    assert same(out, own) and out["critic/w"] is not own["critic/w"]


def test_trimmed_mean_drops_the_extremes_around_the_own_value():
    """Own 5; neighbours 1, 6, 100 (coordinate 0) and 7, 8, 9 (coordinate 1), H = 1.
    Coordinate 0: 100 is the largest above 5 and 1 the smallest below: both dropped, 6 kept:
    (0.4 + 0.4) * 5 + 0.2 * 6 = 5.2. Coordinate 1: all above 5, the largest (9) dropped:
    (0.4 + 0.2) * 5 + 0.2 * 7 + 0.2 * 8 = 6.0."""
    own, got = p(5.0, 5.0), {1: p(1.0, 7.0), 2: p(6.0, 8.0), 3: p(100.0, 9.0)}
    np.testing.assert_allclose(trimmed_mean(ROW, 0, own, got, 1)["critic/w"], [5.2, 6.0], rtol=1e-6)
    # H = 0 is eq. (4); ties are broken by agent id, so the order of arrival cannot matter
    assert same(trimmed_mean(ROW, 0, own, got, 0), metropolis(ROW, 0, own, got))
    shuffled = {3: got[3], 1: got[1], 2: got[2]}
    assert same(trimmed_mean(ROW, 0, own, got, 1), trimmed_mean(ROW, 0, own, shuffled, 1))


def test_median_and_clipping():
    own, got = p(0.0, 0.0), {1: p(1.0, 10.0), 2: p(2.0, 20.0), 3: p(30.0, -5.0)}
    np.testing.assert_allclose(median(own, got)["critic/w"], [1.5, 5.0])  # medians of (0,1,2,30) and (0,10,20,-5)
    # tau = 5: neighbour 1's move (1, 10) has norm 10.05, clipped to 5; 2's (2, 20) to 5; 3's (30, -5) to 5
    out = clipped(ROW, 0, own, got, clip=5.0)["critic/w"]
    expected = sum(0.2 * 5 * np.array(v) / np.linalg.norm(v) for v in ((1, 10), (2, 20), (30, -5)))
    np.testing.assert_allclose(out, expected, rtol=1e-6)
    # a large tau is eq. (4)
    np.testing.assert_allclose(
        clipped(ROW, 0, own, got, clip=1e9)["critic/w"], metropolis(ROW, 0, own, got)["critic/w"], rtol=1e-6
    )


def test_resilient_mean_is_rpbcacs_aggregation():
    """Own 5 among 1, 6, 100 with H = 1: sorted (1, 5, 6, 100); bounds min(5, 5) = 5 and max(6, 5) = 6;
    clipped (5, 5, 6, 6): mean 5.5."""
    np.testing.assert_allclose(resilient_mean(np.array([5.0]), np.array([[1.0], [6.0], [100.0]]), 1), [5.5])
    np.testing.assert_allclose(resilient_mean(np.array([5.0]), np.array([[1.0], [6.0], [100.0]]), 0), [28.0])


def test_projection_by_hand_on_a_tiny_network():
    """One state, 2 inputs, hidden width 1, identity-like hidden layers; every agent's output layer
    differs. The hidden layers are averaged (H = 0: plain mean); the output layer takes one
    normalised step towards the mean estimate."""
    def net(w_out, b_out):
        return {"critic/0.weight": np.array([[1.0, 0.0]], np.float32), "critic/0.bias": np.zeros(1, np.float32),
                "critic/2.weight": np.array([[1.0]], np.float32), "critic/2.bias": np.zeros(1, np.float32),
                "critic/4.weight": np.array([[w_out]], np.float32), "critic/4.bias": np.array([b_out], np.float32)}
    own, got = net(1.0, 0.0), {1: net(3.0, 1.0), 2: net(5.0, 2.0)}
    states = np.array([[2.0, 7.0]])  # phi = relu(relu(2)) = 2
    out = projection(own, got, 0, states)
    # the hidden layers are the same everywhere, so their mean is too; the output layer is the own
    # one stepped towards the aggregated estimate: estimates 2*1+0 = 2, 2*3+1 = 7, 2*5+2 = 12;
    # target (H = 0) their mean, 7; error 2 - 7 = -5; scale 1 / (phi^2 + 1) = 0.2;
    # w <- 1 - (-5 * 0.2) * 2 = 3;  b <- 0 - (-5 * 0.2) = 1
    np.testing.assert_allclose(out["critic/4.weight"], [[3.0]], rtol=1e-6)
    np.testing.assert_allclose(out["critic/4.bias"], [1.0], rtol=1e-6)
    assert same(
        {k: out[k] for k in ("critic/0.weight", "critic/2.weight")}, {k: own[k] for k in ("critic/0.weight", "critic/2.weight")}
    )
    with pytest.raises(ValueError, match="states"):
        aggregate(Aggregator(aggregator="projection"), ROW[:3], 0, own, got)


def test_every_aggregator_is_deterministic_and_independent_of_arrival_order():
    rng = np.random.default_rng(0)
    shapes = {"critic/0.weight": (4, 3), "critic/0.bias": (4,), "critic/2.weight": (4, 4), "critic/2.bias": (4,),
              "critic/4.weight": (1, 4), "critic/4.bias": (1,)}
    params = {j: {k: rng.normal(size=s).astype(np.float32) for k, s in shapes.items()} for j in range(4)}
    states = rng.normal(size=(6, 3))
    for agg in (
        Aggregator(),
        Aggregator(aggregator="trimmed-mean", trim=1),
        Aggregator(aggregator="median"),
        Aggregator(aggregator="clipped", clip=0.3),
        Aggregator(aggregator="projection", trim=1),
    ):
        a = aggregate(agg, ROW, 0, params[0], {j: params[j] for j in (1, 2, 3)}, states)
        b = aggregate(agg, ROW, 0, params[0], {j: params[j] for j in (3, 1, 2)}, states)
        assert same(a, b), agg.name
        assert all(v.dtype == np.float32 for v in a.values())


# ----------------------------------------------------------------------------- robustness
@pytest.mark.parametrize("n", [2, 3, 4, 5, 6, 7, 8, 9, 10])
def test_the_complete_graph_is_ceil_n_over_2_robust(n):
    r = -(-n // 2)
    edges = complete(n).edges
    assert is_robust(n, edges, r) and not is_robust(n, edges, r + 1)
    assert max_trim(n, edges)[0] == (r - 1) // 2


@pytest.mark.parametrize("topo", [ring(5), ring(8), GENERATORS["line"](6)], ids=lambda t: t.name)
def test_rings_and_lines_are_one_robust(topo):
    assert is_robust(topo.n_agents, topo.edges, 1) and not is_robust(topo.n_agents, topo.edges, 2)
    assert max_trim(topo.n_agents, topo.edges) == (0, 0)


def test_above_ten_agents_only_the_degree_bound_is_given(swarm):
    assert max_trim(20, ring(20).edges) == (None, 0)
    shown = json.loads(swarm.ok("topology", "show", "complete-5", "--json").stdout)
    assert (shown["max_trim"], shown["max_trim_upper_bound"]) == (1, 1)
    text = swarm.ok("topology", "show", "ring-20").stdout
    assert "max_trim: not computed above 10 agents; at most 0" in text


# ------------------------------------------------------------------------------- detection
def test_scores_by_hand():
    """Own 0, neighbours 1, -1 and 100 (one coordinate). Each one's distance from the median of the
    others: own |0 - median(1, -1, 100)| = 1; 1: |1 - median(0, -1, 100)| = 1; -1: |-1 - median(0, 1,
    100)| = 2; 100: |100 - median(0, 1, -1)| = 100. The median distance is 1.5."""
    own = p(0.0)
    got = {1: p(1.0), 2: p(-1.0), 3: p(100.0)}
    s = scores(own, got)
    np.testing.assert_allclose([s[1], s[2], s[3]], [1 / 1.5, 2 / 1.5, 100 / 1.5])
    assert scores(own, {1: p(5.0)}) == {1: 0.0}  # one neighbour: nothing to compare it with


def test_suspicion_needs_consecutive_rounds_over_the_threshold():
    s = Suspicion(Detection(threshold=3.0, rounds=3))
    for score in (5.0, 5.0, 1.0, 5.0, 5.0):
        s.observe({7: score})
    assert s.suspected == set() and s.streak[7] == 2
    s.observe({7: 4.0})
    assert s.suspected == {7} and s.newly == [7]
    report = s.report()[0]
    assert (report["neighbour"], report["rounds_over"], report["suspected"]) == (7, 5, True)


def run_inproc(**fields) -> tuple[InProcessRunner, list]:
    cfg = RunConfig(transport="inproc", **fields).resolved()
    runner = InProcessRunner(cfg)
    return runner, [runner.run_episode(e) for e in range(cfg.episodes)]


@pytest.mark.long
def test_a_byzantine_agent_is_suspected_and_nobody_without_one():
    _, results = run_inproc(episodes=4, steps=30, malicious=["0:byzantine"], seed=2)
    suspected = {row["neighbour"] for r in results for row in r.suspicion if row["suspected"]}
    assert suspected == {0}
    for topology, seed in (("complete-5", 0), ("ring-5", 1), ("complete-5", 3)):
        _, results = run_inproc(episodes=8, steps=30, topology=topology, seed=seed)
        assert not any(row["suspected"] for r in results for row in r.suspicion), topology


def test_isolation_cuts_off_the_suspect_at_the_next_episode():
    runner, results = run_inproc(episodes=6, steps=20, malicious=["2:byzantine"], isolate=True, seed=2)
    first = min(r.episode for r in results for row in r.suspicion if row["suspected"])
    assert results[first].rows[0]["topology"] == "complete-5"
    later = [r for r in results if r.episode > first]
    assert later and all(r.rows[0]["topology"] == "complete-5-without-2" for r in later)
    assert runner.plan.isolated == [2] and all(2 not in e for e in runner.plan.edges)


@pytest.mark.long
def test_a_byzantine_agent_wrecks_learning_under_metropolis_and_not_under_trimming():
    """Complete graph of 5, agent 0 byzantine (its parameters times -10): the cooperative agents'
    reward networks stop fitting the rewards they see under eq. (4), not under W-MSR with H = 1.
    Measured (seed 1, episodes 8-11 of 12 x 100 steps): mean reward-network loss 463 under
    metropolis, 1.0 under trimmed-mean, and about 1 without an attack."""
    def loss(**fields) -> float:
        _, results = run_inproc(episodes=12, steps=100, seed=1, **fields)
        return float(np.mean([t["reward_loss"] for r in results[8:] for t in r.training if t["behaviour"] == "cooperative"]))

    honest = loss()
    wrecked = loss(malicious=["0:byzantine"])
    held = loss(malicious=["0:byzantine"], aggregator="trimmed-mean", trim=1)
    assert wrecked > 50 * held and held < 3 * honest


# ---------------------------------------------------------------------------- bad input
BAD = {
    "unknown aggregator": (["--aggregator", "mean-ish"], "--aggregator"),
    "negative trim": (["--aggregator", "trimmed-mean", "--trim", "-1"], "--trim"),
    "trim too large": (["--agents", "5", "--aggregator", "trimmed-mean", "--trim", "2"], "--trim"),
    "trim on a ring": (["--topology", "ring-5", "--agents", "5", "--aggregator", "projection", "--trim", "1"], "ring-5"),
    "clip zero": (["--aggregator", "clipped", "--clip", "0"], "--clip"),
    "isolate with nothing to detect": (["--no-detect", "--isolate"], "isolate"),
    "isolate where nobody can compare": (["--agents", "2", "--isolate"], "isolate"),
    "silent without a round timeout": (["--malicious", "1:silent"], "round_timeout"),
    "round timeout zero": (["--round-timeout", "0"], "--round-timeout"),
}


@pytest.mark.parametrize("args,needle", BAD.values(), ids=BAD.keys())
def test_bad_defence_flags_are_refused(swarm, tmp_path, args, needle):
    result = swarm("run", *TINY, "--out", str(tmp_path / "never"), *args)
    assert result.exit_code == 2
    assert_one_line_error(result, needle)


def test_defend_checks_its_flags_before_the_run(swarm, tmp_path):
    for args, needle in ((["--aggregator", "nope"], "--aggregator"), (["--aggregator", "clipped", "--clip", "-1"], "--clip"),
                         (["--aggregator", "trimmed-mean", "--trim", "-2"], "--trim")):
        assert_one_line_error(swarm("defend", "--run", str(tmp_path), *args), needle)


def test_aggregator_labels_in_episodes_csv():
    assert Aggregator().label == "metropolis" and Aggregator(aggregator="median").label == "median"
    assert (
        Aggregator(aggregator="clipped", clip=0.5).label == "clipped:0.5"
        and Aggregator(aggregator="trimmed-mean", trim=2).label == "trimmed-mean:2"
    )


BUDGET = ["--quick", "--set", "transport=inproc", "--set", "episodes=2", "--set", "steps=10", "--no-progress"]


@pytest.mark.long
def test_resilience_grid_and_its_report(tmp_path):
    """The resilience grid cut to one seed of byzantine vs no attack, metropolis vs trimmed-mean,
    on both graphs; its report says per graph whether each aggregator holds, and detection."""
    out = tmp_path / "resilience"
    Swarm().ok("reproduce", *BUDGET, "--grid", "resilience", "--set", "seeds=1", "--set", "malicious=[0:byzantine]",
               "--set", "aggregator=[metropolis, trimmed-mean]", "--jobs", "2", "--out", out)
    names = json.loads((out / MANIFEST).read_text())["configurations"]
    assert len(names) == 2 * 2 * 2 and "byzantine__trimmed-mean__circulant-10__seed0" in names
    cfg = RunConfig.model_validate(
        load_config_file(out / "runs" / "byzantine__trimmed-mean__circulant-10__seed0" / "config.yaml")
    )
    assert (cfg.agents, cfg.aggregator, cfg.trim, cfg.topology.name) == (10, "trimmed-mean", 1, "circulant-10")
    Swarm().ok("report", out)
    report = (out / "report.md").read_text()
    assert "Resilient consensus: which aggregator holds" in report
    rows = table_rows(section(report, "circulant-10"))
    assert {(r[0], r[1]) for r in rows} == {
        (k, a) for k in ("cooperative", "byzantine") for a in ("metropolis", "trimmed-mean:1")
    }
    assert all(r[10] != "—" for r in rows if r[0] == "byzantine")  # its detection is stated
    lead = table_rows(section(report, "Which defence holds against which attack"))
    assert sorted((r[0], r[1]) for r in lead) == [("byzantine", "circulant-10"), ("byzantine", "complete-5")]
    assert all(cell.startswith(("**hurts**", "within noise", "higher", "one seed")) for r in lead for cell in r[2:])
    learning = table_rows(section(report, "Learning"))
    assert {(r[0], r[1]) for r in learning} == {
        (t, a) for t in ("complete-5", "circulant-10") for a in ("metropolis", "trimmed-mean:1")
    }
    assert {r[1] for r in table_rows(section(report, "Detection"))} == {"cooperative", "byzantine"}
    assert len(table_rows(section(report, "What a defence costs"))) == 4
    assert {"resilience_complete-5.png", "resilience_circulant-10.png"} <= set(check_figures(out, report))


def test_a_parameter_set_beyond_the_limit_is_dropped_like_a_missing_one(swarm, tmp_path):
    """Finite values pass every message check; 3e38 would still make an honest network's outputs
    inf. A set with any value beyond --param-limit is dropped and counted as missing."""
    from consensus_swarm.agent.rounds import within_limit

    small = {"critic/w": np.ones((2, 2), np.float32)}
    assert within_limit(small, 1.0) and not within_limit(small, 0.5)
    assert not within_limit({"critic/w": np.array([3e38], np.float32)}, 1e6)
    assert within_limit({"critic/w": np.zeros((0,), np.float32)}, 1e6)
    runs = {}
    for name, extra in (("default", []), ("limited", ["--param-limit", "100"])):
        out = tmp_path / name
        swarm.ok("run", "--transport", "inproc", "--agents", "3", "--episodes", "3", "--steps", "15", "--no-progress",
                 "--malicious", "0:byzantine", "--byzantine-scale", "1000", *extra, "--out", str(out))
        with open(out / "consensus.csv", newline="") as f:
            runs[name] = [r for r in csv.DictReader(f) if r["behaviour"] == "cooperative"]
    assert {int(r["missing"]) for r in runs["default"]} == {0}
    # the cooperative agents went without the byzantine agent's set in both rounds (reward net,
    # critic) of every episode
    assert {int(r["missing"]) for r in runs["limited"]} == {2}
