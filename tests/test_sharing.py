"""What the agents share (``--share``, ``--agent-index``): the actor through consensus, checked
against eq. (4) and each kind's definition (agent/behaviours.py), both learners, Box actions,
checkpoints, the bad inputs; the swarm against one process, and kill -9, under a shared actor."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import TINY, assert_one_line_error
from swarmtools import assert_same_files, kill_agent_then_env, run, start

from consensus_swarm.agent import sharing
from consensus_swarm.agent.behaviours import KINDS
from consensus_swarm.agent.policy import forward, layers_of, tanh_forward
from consensus_swarm.config import RunConfig
from consensus_swarm.coordinator.inproc import InProcessRunner

HERE = Path(__file__).parent
ALL = "actor,critic,reward"


def runner(share: str, **kw) -> InProcessRunner:
    base = dict(agents=3, episodes=2, steps=12, transport="inproc", share=share)
    if kw.get("env", "grid") == "grid":
        base["grid_size"] = 4
    return InProcessRunner(RunConfig(**{**base, **kw}))


def actor_of(learner) -> dict[str, np.ndarray]:
    return {k: v.copy() for k, v in learner.actor_params().items()}


def mean_of(row: np.ndarray, actors: dict[int, dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Eq. (4) on its own: ``sum_j w(i,j) theta_j`` over the agents given, in float64, rounded to float32."""
    names = next(iter(actors.values()))
    return {k: sum(row[j] * actors[j][k].astype(np.float64) for j in sorted(actors)).astype(np.float32) for k in names}


# (learner, run settings): the paper learner on the grid, ppo on the grid, ppo with Box actions (the log-std travels)
SETTINGS = {
    "paper": {},
    "paper-step": {"learning": {"schedule": "step"}},
    "ppo": {"learner": "ppo", "worlds": 2},
    "ppo-box": {"learner": "ppo", "worlds": 2, "env": "mpe:simple_spread", "continuous_actions": True, "steps": 6},
}


# every kind under both learners; Box actions (the log-std) for the kinds that change what is published
KIND_CASES = [(s, k) for s in ("paper", "ppo") for k in KINDS] + [("ppo-box", k) for k in ("cooperative", "byzantine", "faulty")]


@pytest.mark.parametrize("setting, kind", KIND_CASES)
def test_one_round_averages_the_actors_as_each_kind_says(setting, kind):
    """After one episode with Metropolis on the complete graph of 3, a cooperative agent's actor is
    ``sum_j w(i,j) theta_j`` over what each agent published, computed here from a run that keeps its
    actors private (the same episode up to the round: only the round differs); agent 0, of ``kind``,
    keeps its own (or, faulty, the actor it started with), and publishes as its kind says."""
    cfg = SETTINGS[setting]
    extra = {} if kind == "cooperative" else {"malicious": [f"0:{kind}"]}
    if kind == "silent":
        extra["round_timeout"] = 1.0
    private, shared = runner(sharing.DEFAULT, **cfg, **extra), runner(ALL, **cfg, **extra)
    start_actor = actor_of(shared.learners[0])
    private.run_episode(0)
    shared.run_episode(0)
    before = {j: actor_of(l) for j, l in enumerate(private.learners)}  # each agent's own, trained
    after = {j: actor_of(l) for j, l in enumerate(shared.learners)}
    if kind == "faulty":  # it trains nothing it shares: its actor is the one it started with
        before[0] = start_actor
    scale = shared.cfg.byzantine_scale
    published = {
        "byzantine": {0: {k: (v.astype(np.float64) * scale).astype(np.float32) for k, v in before[0].items()}},
        "silent": {},  # (its first round as silent was the reward network's: its actor never went out)
    }.get(kind, {0: before[0]})
    w = shared.weights
    for i in (1, 2):
        row = w[i].copy()
        if 0 not in published:  # an absent neighbour's weight goes to the agent's own
            row[i] += row[0]
        want = mean_of(row, {**published, 1: before[1], 2: before[2]})
        for k in want:
            np.testing.assert_array_equal(after[i][k], want[k], err_msg=f"agent {i} {k}")
    averages = kind == "cooperative"
    own = mean_of(w[0], {0: before[0], 1: before[1], 2: before[2]}) if averages else before[0]
    for k in own:
        np.testing.assert_array_equal(after[0][k], own[k], err_msg=f"agent 0 ({kind}) {k}")
    if setting == "ppo-box":
        assert "log_std" in after[1]
    # what agent 0 published last is what the others received
    sent = shared.learners[0].published
    if 0 in published:
        for k, v in published[0].items():
            np.testing.assert_array_equal(sent[f"actor/{k}"], v)
    else:
        assert not any(k.startswith("actor/") for k in sent)


def test_the_paper_sharing_keeps_every_actor_its_own():
    r = runner(sharing.DEFAULT)
    r.run_episode(0)
    actors = [actor_of(l) for l in r.learners]
    assert not np.array_equal(actors[0]["0.weight"], actors[1]["0.weight"])
    assert not any(k.startswith("actor/") for l in r.learners for k in l.published)


def test_rounds_of_each_sharing():
    assert sharing.rounds(sharing.DEFAULT, "episode") == [("reward",), ("critic",)]
    assert sharing.rounds(ALL, "episode") == [("reward",), ("critic", "actor")]
    assert sharing.rounds(ALL, "step") == [("reward", "critic", "actor")]
    assert sharing.rounds("actor", "episode") == [("actor",)]  # (Zhang and Zavlanos 2019: local critics)
    assert sharing.parse("reward, actor,critic") == ALL


@pytest.mark.parametrize("setting, share", [("paper", "actor"), ("paper-step", "actor,reward"), ("paper", "critic"),
                                            ("ppo", "actor")])
def test_every_subset_plays_its_rounds(share, setting):
    """A network not shared stays each agent's own; a round left empty is not played."""
    r = runner(share, **SETTINGS[setting])
    r.run_episode(0)
    names = {k.split("/")[0] for l in r.learners for k in l.published}
    assert names == sharing.networks(share)
    for net in ("actor", "critic"):
        same = np.array_equal(*(r.learners[i].shared_params((net,))[f"{net}/0.weight"] for i in (1, 2)))
        assert same == (net in sharing.networks(share)), net


@pytest.mark.parametrize("setting, aggregator", [("paper-step", a) for a in ("trimmed-mean", "median", "clipped", "projection",
                                                                            "none")] + [("ppo-box", "projection")])
def test_every_aggregator_takes_the_actor(setting, aggregator):
    """Under each aggregator the actors move towards one another, but for none (each keeps its own);
    the projection aggregator projects every action's output of the actor on the agent's inputs."""
    cfg = {**SETTINGS[setting], "agents": 4, "aggregator": aggregator, "trim": 1, "malicious": ["0:byzantine"]}
    private, shared = runner(sharing.DEFAULT, **cfg), runner(ALL, **cfg)
    private.run_episode(0)
    shared.run_episode(0)
    def spread(r, name):
        return np.std([r.learners[i].actor_params()[name] for i in (1, 2, 3)], axis=0).sum()

    for name in ("0.weight", "4.weight"):  # (a hidden layer; the output layer, which projection projects)
        if aggregator == "none":
            assert spread(shared, name) == spread(private, name)
        else:
            assert spread(shared, name) < spread(private, name), name
    for l in shared.learners:
        assert all(np.isfinite(v).all() for v in l.actor_params().values())


def test_agent_index_is_a_one_hot_after_the_observation():
    """The actor takes N more inputs; the policy it acts with folds its own column of them into its
    first bias, so that it acts on the observation alone as the full actor does on observation + one-hot."""
    for learner_name, fwd in (("paper", forward), ("ppo", tanh_forward)):
        r = runner(ALL, agent_index=True, learner=learner_name, worlds=2 if learner_name == "ppo" else 1)
        l = r.learners[2]
        params = l.actor_params()
        assert params["0.weight"].shape[1] == 3 + 3  # (the grid's observation: the 3 agents' cells)
        obs = np.array([0.1, -0.2, 0.05])
        full = fwd(layers_of(params), np.concatenate([obs, sharing.one_hot(2, 3)]))
        np.testing.assert_allclose(fwd(layers_of(params, (2, 3)), obs), full, rtol=1e-12, atol=1e-12)
    r = runner(ALL, agent_index=True)
    r.run_episode(0)
    r.run_episode(1)  # (it learns with it, and the agents keep one actor)
    a = [actor_of(l) for l in r.learners]
    assert all(np.array_equal(a[0][k], a[1][k]) for k in a[0])


@pytest.mark.parametrize("setting", ["paper-step", "ppo-box"])
def test_a_checkpoint_carries_the_shared_actor(setting):
    """A learner restored from its checkpoint (read as an agent process reads it) holds the shared
    actor, log-std included, and plays on as the one that never stopped."""
    a, b = runner(ALL, **SETTINGS[setting]), runner(ALL, **SETTINGS[setting])
    a.run_episode(0)
    b.run_episode(0)
    for la, lb in zip(a.learners, b.learners, strict=True):
        buffer = io.BytesIO()
        torch.save({"learner": la.state_dict()}, buffer)
        buffer.seek(0)
        lb.load_state_dict(torch.load(buffer, weights_only=True)["learner"])
        for k, v in la.actor_params().items():
            np.testing.assert_array_equal(lb.actor_params()[k], v)
    b.world.set_rng_state(a.world.get_rng_state())
    ra, rb = a.run_episode(1), b.run_episode(1)
    assert ra.rows == rb.rows and ra.consensus == rb.consensus


def test_consensus_csv_measures_a_shared_actor(swarm, tmp_path):
    swarm.ok("run", *TINY, "--share", ALL, "--out", tmp_path / "run")
    rows = [line.split(",") for line in (tmp_path / "run" / "consensus.csv").read_text().splitlines()[1:]]
    assert {r[3] for r in rows} == {"critic", "reward", "actor"}
    assert all(float(r[4]) == 0.0 for r in rows if r[3] == "actor")  # (complete graph, all cooperative: one actor)


@pytest.mark.parametrize("written", ["reward, actor,critic", ["critic", "actor", "reward"]])
def test_a_config_file_takes_share_as_text_or_a_list(swarm, tmp_path, written):
    import yaml

    path = tmp_path / "run.yaml"
    path.write_text(yaml.safe_dump({"share": written, "agent_index": True}))
    swarm.ok("run", *TINY, "--config", path, "--out", tmp_path / "run")
    resolved = yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())
    assert (resolved["share"], resolved["agent_index"]) == (ALL, True)
    path.write_text(yaml.safe_dump({"share": []}))
    assert_one_line_error(swarm("run", *TINY, "--config", path, "--out", tmp_path / "bad"), "share", "empty set")


def test_status_and_the_page_show_what_is_shared(swarm, tmp_path):
    from consensus_swarm.swarm.controlling import status_text
    from consensus_swarm.webview.state import RunView

    swarm.ok("run", *TINY, "--share", "reward,actor,critic", "--agent-index", "--out", tmp_path / "run")
    meta = RunView(tmp_path / "run").meta()
    assert (meta["share"], meta["agent_index"]) == (ALL, True)
    data = {"run_id": "r", "episode": 1, "completed": 1, "episodes": 2, "round": 2, "team_reward": None,
            "elapsed_seconds": 1.0, "epoch": 0, "topology": {"name": "complete-3", "version": 0, "edges": [[0, 1]]},
            "processes": {}, "pending": [], "share": ALL, "agent_index": True}
    assert "shared: actor,critic,reward, with the agent's index;" in status_text(data)
    assert "shared: critic,reward;" in status_text({**data, "share": sharing.DEFAULT, "agent_index": False})


@pytest.mark.parametrize("args, needles", [
    (["--share", "actor,policy"], ["--share", "'policy'", "actor, critic, reward"]),
    (["--share", ""], ["--share", "empty set"]),
    (["--share", ","], ["--share", "empty set"]),
    (["--agent-index"], ["--agent-index", "add actor to --share"]),
    (["--agent-index", "--share", "critic,reward"], ["--agent-index", "add actor to --share"]),
    (["--env", "worlds:unlike", "--learner", "ppo", "--share", ALL],
     ["share", "scout (", "walker (", "pusher (", "drop actor from --share"]),
])
def test_bad_sharing_is_one_line(swarm, tmp_path, monkeypatch, args, needles):
    monkeypatch.syspath_prepend(str(HERE))
    result = swarm("run", *TINY, *args, "--out", tmp_path / "run")
    assert result.exit_code == 2
    assert_one_line_error(result, *needles)


@pytest.mark.parametrize("args, needles", [
    (["--grid", "navigation", "--set", "share=[actor,nope]"], ["--set share", "'nope'"]),
    (["--grid", "resilience", "--set", f"share=[{ALL!r}]"], ["--set share", "not an axis of the resilience grid"]),
    (["--grid", "navigation", "--set", "agent-index=true"], ["--set agent-index", "add a share with actor"]),
])
def test_bad_sharing_in_reproduce_is_one_line(swarm, tmp_path, args, needles):
    result = swarm("reproduce", *args, "--quick", "--set", "transport=inproc", "--out", tmp_path / "study")
    assert result.exit_code == 2
    assert_one_line_error(result, *needles)


def test_reproduce_takes_sharing_as_an_axis():
    from consensus_swarm.experiments.running.grids import GridArguments
    from consensus_swarm.swarm.studies import study_arguments

    axes = ["aggregator=[metropolis, none]", f"share=[{sharing.DEFAULT!r}, {ALL!r}]", "agents=3"]
    args = study_arguments([], None, "navigation", [*axes, "malicious=[0:byzantine]"], quick=True)
    names = [c.name for c in args.configurations() if c.seed == 0]
    assert names == ["cooperative__metropolis__mpe-simple_spread-3__seed0",
                     "byzantine__metropolis__mpe-simple_spread-3__seed0",
                     "cooperative__metropolis__actor-critic-reward__mpe-simple_spread-3__seed0",
                     "byzantine__metropolis__actor-critic-reward__mpe-simple_spread-3__seed0",
                     "cooperative__none__mpe-simple_spread-3__seed0"]  # (none: sharing is moot, once)
    assert GridArguments.from_json(args.to_json()) == args
    assert "--share critic,reward --share actor,critic,reward" in args.flags()
    indexed = study_arguments([], None, "navigation", [*axes, "agent-index=true"], quick=True)
    assert {c.name: c.agent_index for c in indexed.configurations() if c.seed == 0 and c.mode == "cooperative"} == {
        "cooperative__metropolis__mpe-simple_spread-3__seed0": False,  # (a private actor: no index)
        "cooperative__metropolis__actor-critic-reward-index__mpe-simple_spread-3__seed0": True,
        "cooperative__none__mpe-simple_spread-3__seed0": False}
    plain = study_arguments([], None, "navigation", [], quick=True)
    assert "shares" not in plain.to_json() and "--share" not in plain.flags()  # (manifests as before)


# ----------------------------------------------------------------- the swarm against one process
SWARM_CASES = {
    # every kind crosses the bus under a shared actor, on the schedule and learner that carry it
    "episode": ["--schedule", "episode", "--agent-index", "--malicious", "1:greedy", "--malicious", "2:adversarial",
                "--malicious", "3:strategic"],
    "step": ["--schedule", "step", "--malicious", "1:faulty", "--malicious", "2:byzantine", "--aggregator", "trimmed-mean"],
    "ppo-box": ["--learner", "ppo", "--env", "mpe:simple_spread", "--continuous-actions", "--worlds", "3", "--steps", "6",
                "--malicious", "1:silent", "--malicious", "2:byzantine", "--round-timeout", "1", "--aggregator", "median"],
}


@pytest.mark.parametrize("case", [c if c == "episode" else pytest.param(c, marks=pytest.mark.long) for c in SWARM_CASES])
def test_swarm_equals_inproc_under_a_shared_actor(tmp_path, case):
    """Byte-identical files on both transports with the actor shared, for every kind."""
    grid = [] if case == "ppo-box" else ["--grid-size", "4"]
    args = ["--agents", "5", "--episodes", "2", "--steps", "10", "--seed", "4", "--no-progress", "--save-trajectories",
            *grid, "--share", ALL, *SWARM_CASES[case]]
    zen = run("run", "--out", str(tmp_path / "zenoh"), *args, timeout=240)
    assert zen.returncode == 0, zen.stderr
    inp = run("run", "--out", str(tmp_path / "inproc"), *args, "--transport", "inproc", timeout=240)
    assert inp.returncode == 0, inp.stderr
    assert_same_files(tmp_path / "zenoh", tmp_path / "inproc", "episodes.csv", "consensus.csv", "training.csv", "suspicion.csv")
    assert ",actor," in (tmp_path / "zenoh" / "consensus.csv").read_text()
    with np.load(tmp_path / "zenoh" / "trajectories.npz") as z, np.load(tmp_path / "inproc" / "trajectories.npz") as i:
        for key in ("positions", "actions", "rewards", "predicted_rewards"):
            np.testing.assert_array_equal(z[key], i[key])


KILL_CASES = {
    "ppo": ["--learner", "ppo", "--worlds", "4", "--malicious", "0:byzantine"],
    "step": ["--schedule", "step", "--agent-index", "--malicious", "0:adversarial"],
}


@pytest.mark.long
@pytest.mark.parametrize("case", KILL_CASES, ids=KILL_CASES)
def test_killed_children_under_a_shared_actor_give_the_same_numbers(tmp_path, case):
    """kill -9 of an agent, then of the environment, with the actor shared: the run replays their
    episodes from the checkpoints and ends with the numbers of a run in one process."""
    out, episodes = tmp_path / "run", 14 if case == "step" else 24
    budget = ["--agents", "3", "--steps", "40" if case == "ppo" else "20", "--no-progress", "--liveness", "2",
              "--share", ALL, *KILL_CASES[case]]
    proc = start("run", "--out", str(out), "--episodes", str(episodes), *budget)
    try:
        err = kill_agent_then_env(out, 3, proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    ref = run("run", "--out", str(tmp_path / "reference"), "--episodes", str(episodes), "--transport", "inproc", *budget)
    assert ref.returncode == 0, ref.stderr
    for name in ("episodes.csv", "consensus.csv"):
        assert (out / name).read_text() == (tmp_path / "reference" / name).read_text(), name

