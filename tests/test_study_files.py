"""A study is a file: ``swarm reproduce STUDY.yaml [--set KEY=VALUE]``.

Every shipped study (``docs/<study>/reproduce.json``) has its ``study.yaml`` beside it, and that
file makes the manifest the study was made with: the same arguments, grid and configurations, and
in a copy of the study's directory ``swarm reproduce`` would write its ``reproduce.json`` byte for
byte (so rerunning it continues it). The old flags still make the same arguments; bad keys and
values are one-line errors naming the key and where it was given.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import pytest
from conftest import Swarm, assert_one_line_error

from consensus_swarm.experiments.running.grids import GridArguments, ReproduceError
from consensus_swarm.experiments.running.runner import MANIFEST, Reproduction
from consensus_swarm.experiments.running.study import GRIDS
from consensus_swarm.swarm.studies import study_arguments

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted(p.parent.relative_to(ROOT) for p in (ROOT / "docs").glob("**/reproduce.json"))


def test_every_shipped_study_has_its_study_file():
    assert SHIPPED and all((ROOT / s / "study.yaml").exists() for s in SHIPPED), SHIPPED


@pytest.mark.parametrize("study", SHIPPED, ids=[str(s) for s in SHIPPED])
def test_a_study_file_reproduces_its_shipped_manifest(study, tmp_path):
    committed = json.loads((ROOT / study / MANIFEST).read_text())
    args = study_arguments([str(ROOT / study / "study.yaml")], None, None, [])
    assert args == GridArguments.from_json(committed["arguments"])
    fresh = Reproduction(tmp_path / "fresh", args).manifest(committed["jobs"])
    assert fresh == {**committed, "arguments": args.to_json()}  # the grid and every configuration, in order
    copy = tmp_path / "copy"
    copy.mkdir()
    shutil.copy(ROOT / study / MANIFEST, copy / MANIFEST)
    again = Reproduction(copy, study_arguments([str(ROOT / study / "study.yaml")], copy, None, []))
    again.check_manifest()
    again.write_manifest(committed["jobs"])
    assert (copy / MANIFEST).read_text() == (ROOT / study / MANIFEST).read_text()


@pytest.mark.parametrize("study", SHIPPED, ids=[str(s) for s in SHIPPED])
def test_grid_names_a_shipped_study_and_out_continues_its_own(study, tmp_path):
    """--grid attacks and --grid resilience are those grids' own studies, which the shipped ones run on inproc."""
    committed = GridArguments.from_json(json.loads((ROOT / study / MANIFEST).read_text())["arguments"])
    name = study.relative_to("docs").as_posix()
    assert study_arguments([], None, name, ["transport=inproc"] if name in GRIDS else []) == committed
    shutil.copytree(ROOT / study, tmp_path / "copy", ignore=shutil.ignore_patterns("records", "figures"))
    assert study_arguments([], tmp_path / "copy", None, []) == committed  # (no study given: the one of --out)


def test_the_old_flags_make_the_same_study_as_its_file():
    """The command line of a report's "Made by" line still runs, and makes its study's arguments."""
    for study in SHIPPED:
        args = GridArguments.from_json(json.loads((ROOT / study / MANIFEST).read_text())["arguments"])
        words = args.flags().split()
        if study.name == "n3":  # (its line gives the grid's default aggregators, which the old flags put in their order)
            args = replace(args, aggregators=("metropolis", "trimmed-mean", "none"))
        assert study_arguments(words[2:], None, words[1], []) == args, study
    running = ("--grid navigation --env vmas:simple_spread --agents 5 --learner ppo --worlds 512 --episodes 781 --seeds 5 "
               "--ppo epochs=10 --ppo actor_lr=0.001 --ppo critic_lr=0.002 --ppo reward_lr=0.002 --share critic,reward "
               "--share actor,critic,reward --agent-index --aggregator metropolis --aggregator none --aggregator trimmed-mean "
               "--adversary adversarial --adversary byzantine --attack-alone --transport zenoh").split()
    old = study_arguments(running[2:], None, running[1], [])
    assert old.aggregators == ("metropolis", "trimmed-mean", "none") and old.shares == ("critic,reward", "actor,critic,reward")
    assert old.ppo == (("actor_lr", 0.001), ("critic_lr", 0.002), ("epochs", 10), ("reward_lr", 0.002))
    new = study_arguments([], None, "navigation", [
        "env=vmas:simple_spread", "learner=ppo", "worlds=512", "episodes=781", "ppo-epochs=10", "ppo-actor-lr=0.001",
        "ppo-critic-lr=0.002", "ppo-reward-lr=0.002", 'share=["critic,reward", "actor,critic,reward"]', "agent-index=true",
        "aggregator=[metropolis, trimmed-mean, none]", "attack-alone=true"])
    assert new == old and GridArguments.from_json(json.loads(json.dumps(new.to_json()))) == new


def test_a_small_study_file_takes_the_rest_from_its_grid(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("grid: navigation\nseeds: 2\nrun:\n  agents: 3\n  episodes: 4\naxes:\n  aggregator: [none, metropolis]\n")
    args = study_arguments([str(path)], None, None, ["steps=8", "transport=inproc"])
    assert (args.seeds, args.agents, args.episodes, args.steps, args.env) == (2, 3, 4, 8, "mpe:simple_spread")
    assert args.adversaries == ("adversarial", "byzantine") and args.aggregators == ("none", "metropolis")
    quick = study_arguments([str(path)], None, None, ["seeds=3"], quick=True)
    assert (quick.seeds, quick.episodes, quick.steps) == (3, 6, 25)  # the grid's quick preset, then --set
    attacks = study_arguments([], None, "attacks", [], quick=True)
    assert (attacks.step_episodes, attacks.step_steps, attacks.transport) == (2, 30, "zenoh")
    listener = study_arguments([str(path)], None, None, ["malicious=[1:byzantine]"])
    assert (listener.malicious_agent, listener.adversaries) == (1, ("byzantine",))


BAD = {
    "unknown key": (["grid: paper", "seed: 3"], [], "seed", "not a setting of the paper grid"),
    "not an axis of the grid": (["grid: attacks", "axes: {aggregator: [median]}"], [], "axes.aggregator", "malicious"),
    "not a setting of the grid": (["grid: paper", "run: {hidden: 64}"], [], "run.hidden", "episodes, steps, transport"),
    "bad run value": (["grid: paper"], ["episodes=0"], "--set episodes", "greater than or equal to 1"),
    "bad seeds": (["grid: paper", "seeds: 0"], [], "seeds", "greater than or equal to 1"),
    "bad ppo value": (["grid: navigation", "run: {learner: ppo, env: 'vmas:simple_spread', agents: 3}"], ["ppo-epochs=0"],
                      "--set ppo-epochs", "greater than or equal to 1"),
    "ppo without ppo": (["grid: navigation"], ["ppo-epochs=10"], "--set ppo-epochs", "learner: ppo"),
    "bad ppo key": (["grid: navigation", "run: {learner: ppo}"], ["ppo-epoch=10"], "--set ppo-epoch", "not a setting"),
    "bad aggregator": (["grid: resilience", "axes: {aggregator: [mean]}"], [], "axes.aggregator", "unknown aggregator 'mean'"),
    "bad kind": (["grid: attacks"], ["malicious=[0:evil]"], "--set malicious", "unknown behaviour 'evil'"),
    "kind without agent": (["grid: attacks"], ["malicious=[greedy]"], "--set malicious", "ID:KIND"),
    "two agents": (["grid: navigation"], ["malicious=[0:greedy, 1:byzantine]"], "--set malicious", "the same agent"),
    "agent out of range": (["grid: navigation", "run: {agents: 2}"], ["malicious=[2:byzantine]"], "--set malicious",
                           "choose 0 to 1"),
    "agent on the paper grid": (["grid: paper"], ["malicious=[1:greedy]"], "--set malicious", "agent 0"),
    "bad episode end": (["grid: paper", "axes: {episode-end: [early]}"], [], "axes.episode-end", "fixed"),
    "bad reward": (["grid: paper"], ["reward=[manhatan]"], "--set reward", "unknown reward 'manhatan'"),
    "twice": (["grid: paper"], ["reward=[manhattan, manhattan]"], "--set reward", "twice"),
    "attack alone without none": (["grid: navigation", "axes: {aggregator: [metropolis]}", "attack-alone: true"], [],
                                  "attack-alone", "none"),
    "index without a shared actor": (["grid: navigation", "run: {agent-index: true}"], [], "run.agent-index", "share"),
    "bad share": (["grid: navigation"], ["share=[actors]"], "--set share", "actors"),
    "run refuses it": (["grid: navigation", "run: {env: 'vmas:simple_spread', agents: 3, learner: ppo, worlds: 4, steps: 5}"],
                       ["ppo-minibatches=1000"], "--set ppo-minibatches", "at most 20"),
    "the grid is the file's": (["grid: paper"], ["grid=attacks"], "--set grid", "--grid"),
    "not a mapping": (["[1, 2]"], [], "must be a mapping", "a study file"),
}


@pytest.mark.parametrize("case", BAD.values(), ids=BAD.keys())
def test_a_bad_study_is_a_one_line_error_naming_the_key(tmp_path, case):
    lines, sets, *named = case
    path = tmp_path / "study.yaml"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ReproduceError) as caught:
        study_arguments([str(path)], None, None, sets)
    message = str(caught.value)
    assert "\n" not in message and all(n in message for n in named), message
    if not any(s.partition("=")[0] in named[0] for s in sets) and lines[0] != "[1, 2]":
        assert message.startswith(f"{path}: "), message  # (a key of the file: the file named)


def test_the_command_line_refuses_in_one_line(tmp_path):
    swarm = Swarm()
    for args, named in ((["--set", "seeds"], "--set"), (["--seeds"], "--seeds"), (["--bogus", "1"], "--bogus"),
                        ([str(tmp_path / "none.yaml")], "cannot read"), (["--grid", "nowhere"], "unknown study"),
                        (["--grid", "paper", str(tmp_path / "x.yaml")], "give one study"),
                        (["--set", "episodes=0"], "--set episodes")):
        result = swarm("reproduce", *args, "--out", tmp_path / "out")
        assert_one_line_error(result, named)
        assert result.exit_code == 2, args


def test_the_commands_the_shipped_studies_were_made_with_make_their_manifests():
    """Every ``swarm reproduce`` of a study's README (the old flags) makes one shipped study's arguments."""
    import re
    import shlex

    manifests = [GridArguments.from_json(json.loads((ROOT / s / MANIFEST).read_text())["arguments"]) for s in SHIPPED]
    checked = 0
    for readme in sorted((ROOT / "docs").glob("*/**/README.md")):
        if readme.parent.name == "reproduction":  # (the first study of the paper's grid: no records, no manifest)
            continue
        for block in re.findall(r"```bash\n(.*?)```", readme.read_text(), re.DOTALL):
            for line in block.replace("\\\n", " ").splitlines():
                words = shlex.split(line.split("#")[0])
                if words[:2] != ["swarm", "reproduce"]:
                    continue
                grid = words[words.index("--grid") + 1] if "--grid" in words else None
                kept = [w for i, w in enumerate(words[2:], 2)
                        if w not in ("--out", "--jobs", "--grid") and words[i - 1] not in ("--out", "--jobs", "--grid")]
                assert study_arguments(kept, None, grid, []) in manifests, (readme, line)
                checked += 1
    assert checked >= len(SHIPPED)
