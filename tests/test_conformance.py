"""Conformance: every scenario the installed VMAS and mpe2 list runs two short episodes, or is
refused in one ``error:`` line with exit 2 for a reason docs/algorithm.md gives
("Other worlds than the grid", which scenarios run).

The scenarios are read from the packages when the tests are collected (VMAS's ``scenarios``,
``mpe_scenarios`` and ``debug_scenarios``; mpe2's ``mpe_environments``), so a scenario of a later
release is covered without anyone writing its name. Each runs through the CLI in this process with
its own count of agents, read from the package when the test runs (a VMAS env of one copy, an
mpe2 env of its default arguments; at least 2, so that a scenario of one agent meets the world's
refusal rather than the option's), at the smallest sizes that still play and update: 2 episodes
of 5 steps, 2 copies for ppo, every network 8 wide and updated once a round.

Where each case runs:

* the default suite: every VMAS scenario with Box actions (VMAS's own default) under ppo, and
  every mpe2 scenario with Discrete actions under ppo and under the paper learner, 66 cases with
  the tests below: 15.5 s in all by ``pytest --durations``, 16 s of CPU, on an AMD EPYC;
* the long tests (``pytest -m long -n 0``): VMAS's Discrete actions, mpe2's Box actions under ppo
  and the paper learner's refusal of them, and the VMAS scenarios of 2 to 8 s a case (road_traffic,
  20 agents; sampling; pollock, 15 agents), 68 cases, 43 s.
"""

from __future__ import annotations

import csv
import re

import pytest
from conftest import assert_one_line_error

vmas = pytest.importorskip("vmas")
mpe_modules = pytest.importorskip("mpe2.all_modules")

SLOW = {"road_traffic", "sampling", "pollock"}  # (VMAS scenarios of over a second a run here: the long tests)
# The learners' networks 8 wide, each updated once a round (ppo: one pass of one minibatch).
LEARNERS = ("ppo: {epochs: 1, minibatches: 1, reward_epochs: 1, hidden: 8}\n"
            "learning: {reward_steps: 1, critic_steps: 1, actor_steps: 1, hidden: 8}\n")
SIZES = ["--transport", "inproc", "--episodes", "2", "--steps", "5", "--no-progress"]

# Why a scenario or a case may be refused, as each refusal's line says it (docs/algorithm.md, which scenarios run).
REFUSALS = ("a scenario of one agent cannot be run here",
            "the paper learner chooses among discrete actions")


def _vmas_scenarios() -> list[str]:
    return sorted(set(vmas.scenarios) | set(vmas.mpe_scenarios) | set(vmas.debug_scenarios))


def _mpe_scenarios() -> list[str]:
    return sorted({k.split("/", 1)[1].rsplit("_v", 1)[0] for k in mpe_modules.mpe_environments})


def _cases():
    for name in _vmas_scenarios():
        for continuous in (True, False):
            long = name in SLOW or not continuous
            yield pytest.param("vmas", name, "ppo", continuous, id=f"vmas:{name}-ppo-{'box' if continuous else 'discrete'}",
                               marks=[pytest.mark.long] if long else [])
    for name in _mpe_scenarios():
        for learner in ("ppo", "paper"):
            for continuous in (False, True):
                yield pytest.param("mpe", name, learner, continuous,
                                   id=f"mpe:{name}-{learner}-{'box' if continuous else 'discrete'}",
                                   marks=[pytest.mark.long] if continuous else [])


def _own_agents(kind: str, name: str) -> int:
    """The scenario's own count of agents, as the package makes it by default."""
    if kind == "vmas":
        return len(vmas.make_env(name, num_envs=1, device="cpu", seed=0).agents)
    versions = sorted((k for k in mpe_modules.mpe_environments if k.rsplit("_v", 1)[0] == f"mpe/{name}"),
                      key=lambda k: int(k.rsplit("_v", 1)[1]))
    return len(mpe_modules.mpe_environments[versions[-1]].raw_env().possible_agents)


@pytest.mark.parametrize(("kind", "name", "learner", "continuous"), list(_cases()))
def test_every_scenario_runs_or_is_refused_in_one_line(swarm, tmp_path, kind, name, learner, continuous):
    agents = max(_own_agents(kind, name), 2)
    config = tmp_path / "learners.yaml"
    config.write_text(LEARNERS)
    out = tmp_path / "run"
    args = ["run", "--config", config, "--env", f"{kind}:{name}", "--agents", str(agents), "--learner", learner, *SIZES,
            "--out", out]
    if learner == "ppo":
        args += ["--worlds", "2"]
    if continuous:
        args.append("--continuous-actions")
    result = swarm(*args)
    if result.exit_code != 0:
        assert result.exit_code == 2, result.stderr
        line = assert_one_line_error(result)
        assert any(reason in line for reason in REFUSALS), f"refused for a reason docs/algorithm.md does not give: {line}"
        return
    with open(out / "episodes.csv") as f:
        rows = list(csv.DictReader(f))
    assert sorted({int(r["episode"]) for r in rows}) == [0, 1]
    assert len(rows) == 2 * agents


def test_a_world_of_one_agent_is_refused_in_one_line(swarm, tmp_path):
    """--agents 1 is refused by the option (a run's agents are at least 2), so a world of one agent
    says itself that it cannot be run rather than asking for --agents 1."""
    for env, learner in (("vmas:goal", "ppo"), ("mpe:simple", "paper")):
        result = swarm("run", "--env", env, "--agents", "2", "--learner", learner, *SIZES, "--out", tmp_path / "never")
        assert result.exit_code == 2
        assert_one_line_error(result, f"env {env}: it has 1 agent", "a scenario of one agent cannot be run here")


def test_simple_adversarys_agents_are_its_n_good_ones_and_its_adversary():
    """mpe2's simple_adversary makes N good agents and 1 adversary: a run of ``agents`` is its
    N = agents - 1 (with N = agents it had one agent more than the run, whatever --agents said)."""
    from consensus_swarm.environment.mpe import factory

    for agents in (3, 4):
        assert len(factory("simple_adversary", agents, 5, {})().possible_agents) == agents


def test_a_vmas_worlds_rewards_are_read_as_one_number_a_copy():
    """VMAS's wheel gives every agent its shared reward as a column (B, 1); the world reads it as
    (B,) like any scenario's, and refuses any other shape in one line naming the world, the agent
    and the shapes."""
    import numpy as np

    from consensus_swarm.environment.batch import step_rewards
    from consensus_swarm.environment.parallel_world import EnvError

    column, flat = np.arange(3.0).reshape(3, 1), np.arange(3.0)
    assert (step_rewards("vmas:wheel", ("a", "b"), [column, flat], 3) == np.stack([flat, flat], axis=1)).all()
    for bad in (np.zeros((3, 2)), np.zeros(()), np.zeros(2)):
        with pytest.raises(EnvError, match="env vmas:wheel: agent b's reward has the shape " + re.escape(str(bad.shape))):
            step_rewards("vmas:wheel", ("a", "b"), [flat, bad], 3)


def test_a_vmas_scenario_of_rewards_of_another_shape_is_refused_before_the_run(swarm, tmp_path, monkeypatch):
    """A scenario whose rewards are not one number a copy is refused in one line, by the check of
    the world before any process starts, not by a learner's broadcast error."""
    from vmas.scenarios import load

    from consensus_swarm.environment import vmas as world

    wheel = load("wheel.py").Scenario

    class Wider(wheel):
        def reward(self, agent):
            return super().reward(agent).expand(-1, 3)

    monkeypatch.setattr(world, "_scenario", lambda name: Wider())
    result = swarm("run", "--env", "vmas:wheel", "--agents", "4", "--learner", "ppo", "--worlds", "2", *SIZES,
                   "--out", tmp_path / "never")
    assert result.exit_code == 2
    assert_one_line_error(result, "env vmas:wheel: agent agent_0's reward has the shape (2, 3)")
    assert not (tmp_path / "never").exists()
