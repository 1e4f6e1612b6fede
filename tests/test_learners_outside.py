"""A learner defined outside the package (tests/learners_outside.py) runs by ``--learner
MODULE:FACTORY``, as ``--env`` takes a world: on the swarm and in one process, by either rollout,
with the same numbers; a spec that is not one is refused in one line."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from conftest import TINY, assert_one_line_error
from swarmtools import assert_same_files, run

HERE = Path(__file__).resolve().parent
OUTSIDE = "learners_outside:learner"


@pytest.fixture(autouse=True)
def _on_path(monkeypatch):
    """Every process a run starts imports the learner from this folder."""
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))


def test_an_outside_learner_gives_the_same_files_on_both_transports(tmp_path):
    config = tmp_path / "baseline.yaml"
    config.write_text("learner_options:\n  hidden: 6\n  steps: 2\n")
    args = ["--config", str(config), "--learner", OUTSIDE, "--agents", "3", "--grid-size", "3", "--episodes", "3",
            "--steps", "10", "--seed", "2", "--malicious", "1:greedy", "--no-progress"]
    zen = run("run", "--out", str(tmp_path / "zenoh"), *args, timeout=240)
    assert zen.returncode == 0, zen.stderr
    inp = run("run", "--out", str(tmp_path / "inproc"), *args, "--transport", "inproc")
    assert inp.returncode == 0, inp.stderr
    assert_same_files(tmp_path / "zenoh", tmp_path / "inproc", "episodes.csv", "consensus.csv", "training.csv",
                      "suspicion.csv")
    written = (tmp_path / "zenoh" / "config.yaml").read_text()
    assert f"learner: {OUTSIDE}" in written and "learner_options:\n  hidden: 6\n  steps: 2\n" in written
    assert len((tmp_path / "zenoh" / "episodes.csv").read_text().splitlines()) == 1 + 3 * 3
    # and a lockstep rollout (its actions step by step, the base learner's act) gives the same numbers
    lock = run("run", "--out", str(tmp_path / "lockstep"), *args, "--transport", "inproc", "--rollout", "lockstep")
    assert lock.returncode == 0, lock.stderr
    assert_same_files(tmp_path / "inproc", tmp_path / "lockstep", "episodes.csv", "consensus.csv", "training.csv")


@pytest.mark.parametrize("spec, options, needles", [
    ("sgd", "", ["learner: 'sgd' is not paper, ppo or PACKAGE.MODULE:FACTORY"]),
    ("no_such_module:learner", "", ["learner: no_such_module:learner: cannot import no_such_module"]),
    ("learners_outside:nothing", "", ["learners_outside has no callable nothing"]),
    ("learners_outside:not_a_learner", "", ["not_a_learner() returned a dict, not an agent.learners.LearnerKind"]),
    (OUTSIDE, "learner_options:\n  hidden: 0\n", ["learner_options.hidden:", "greater than or equal to 1"]),
    (OUTSIDE, "learner_options:\n  width: 3\n", ["learner_options.width: unknown field"]),
    ("paper", "learner_options:\n  hidden: 3\n", ["learner_options: the paper learner's settings are its learning section"]),
    (OUTSIDE, "learning:\n  schedule: step\n", ["schedule: the baseline learner learns once per episode", "--learner paper"]),
], ids=["unknown", "no module", "no factory", "not a description", "bad setting", "unknown setting", "paper's own",
        "step schedule"])
def test_a_learner_that_is_not_one_is_refused_in_one_line(swarm, tmp_path, spec, options, needles):
    config = tmp_path / "config.yaml"
    config.write_text(options or "{}\n")
    result = swarm("run", *TINY, "--config", config, "--learner", spec, "--out", tmp_path / "never")
    assert_one_line_error(result, *needles)
    assert not (tmp_path / "never").exists()


def test_the_configuration_looks_learners_up_without_importing_torch():
    """The learners' descriptions are plain data: reading a configuration (every command of the CLI
    does) imports no learner, so torch's second of import is paid only by a process that learns."""
    import subprocess
    import sys

    code = "import sys, config, swarm.cli; config.RunConfig(learner='ppo'); print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
