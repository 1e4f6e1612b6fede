"""What a crash, a kill or a hostile file can leave behind: torn CSV rows, a second coordinator
on the same run, checkpoints that would run code or cannot be read."""

from __future__ import annotations

import csv
import json

import pytest
import torch
from conftest import TINY, assert_one_line_error

from consensus_swarm.coordinator.outputs import RunWriter, TornFile
from consensus_swarm.processes.agent import load_checkpoint
from consensus_swarm.runtime.checkpoint import CheckpointError
from consensus_swarm.runtime.files import DirectoryLocked, lock_directory


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A tiny finished run of 3 episodes (3 agents)."""
    from conftest import Swarm

    out = tmp_path_factory.mktemp("crash") / "run"
    Swarm().ok("run", *TINY, "--episodes", "3", "--out", str(out))
    return out


def reopen(run, resume_at):
    return RunWriter(run, "", n_agents=3, max_steps=10, save_trajectories=False, resume_at=resume_at)


@pytest.mark.parametrize("cut", [1, 9, -2])
def test_a_torn_last_row_is_dropped_on_resume_and_the_rest_kept_exactly(finished, tmp_path, cut):
    """A kill or a full disk in the middle of a row leaves a cut-short last line; resume used to
    crash on it (float(None)). Now the row goes (its episode is played again), the rest stays."""
    import shutil

    run = tmp_path / "run"
    shutil.copytree(finished, run)
    lines = (run / "episodes.csv").read_text().splitlines(keepends=True)
    header, rows = lines[0], lines[1:]
    assert len(rows) == 9  # 3 episodes x 3 agents
    kept = [r for r in rows if int(r.split(",")[0]) < 2]
    torn = rows[-1][:cut]
    (run / "episodes.csv").write_text(header + "".join(rows[:-1]) + torn)
    with reopen(run, resume_at=2) as writer:
        assert [r["episode"] for r in writer.rows] == [0, 0, 0, 1, 1, 1]
    assert (run / "episodes.csv").read_text() == header + "".join(kept)


def test_a_bad_row_before_the_last_is_an_error_naming_the_line_and_the_file_is_kept(finished, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(finished, run)
    lines = (run / "episodes.csv").read_text().splitlines(keepends=True)
    lines[3] = "garbage\n"
    text = "".join(lines)
    (run / "episodes.csv").write_text(text)
    with pytest.raises(TornFile, match=r"episodes\.csv: line 4 is not a row"):
        reopen(run, resume_at=2)
    assert (run / "episodes.csv").read_text() == text  # nothing lost


def test_resume_rewrites_the_kept_rows_atomically(finished, tmp_path):
    """The kept rows are written to a temporary file renamed in place: the file is never empty."""
    import shutil

    run = tmp_path / "run"
    shutil.copytree(finished, run)
    with reopen(run, resume_at=1):
        pass
    assert not list(run.glob("*.tmp"))
    with open(run / "episodes.csv", newline="") as f:
        assert [int(r["episode"]) for r in csv.DictReader(f)] == [0, 0, 0]


def test_a_run_directory_is_locked_against_a_second_coordinator(swarm, tmp_path):
    out = tmp_path / "busy"
    out.mkdir()
    fd = lock_directory(out)
    try:
        with pytest.raises(DirectoryLocked, match="another coordinator"):
            lock_directory(out)
        result = swarm("run", *TINY, "--out", str(out))
        assert_one_line_error(result, str(out), "another coordinator", "run.lock")
        assert not (out / "episodes.csv").exists()
    finally:
        import os

        os.close(fd)
    swarm.ok("run", *TINY, "--out", str(out))  # free again once its holder is gone


class Payload:
    """A pickle that runs code when loaded, as a hostile checkpoint would."""

    def __reduce__(self):
        return (exec, ("open(__import__('os').environ['PWNED_FILE'], 'w').write('ran')",))


def test_an_agent_checkpoint_cannot_run_code_when_loaded(tmp_path, monkeypatch):
    marker = tmp_path / "pwned"
    monkeypatch.setenv("PWNED_FILE", str(marker))
    path = tmp_path / "e000001.pt"
    torch.save({"learner": Payload(), "round": 1, "episode": 1}, path)
    with pytest.raises(CheckpointError, match="not a readable agent checkpoint"):
        load_checkpoint(path)
    assert not marker.exists()
    path.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match=str(path)):
        load_checkpoint(path)


def test_an_agent_checkpoint_of_every_kind_loads_with_weights_only(tmp_path):
    from consensus_swarm.agent.paper import PaperLearner
    from consensus_swarm.config import LearningConfig
    from consensus_swarm.topologies import complete

    for kind in ("cooperative", "strategic", "faulty", "byzantine", "adversarial"):
        learner = PaperLearner(0, 5, LearningConfig(), seed=5, weights=complete(5).weights, behaviour=kind)
        path = tmp_path / f"{kind}.pt"
        torch.save({"learner": learner.state_dict(), "round": 3, "episode": 1}, path)
        state = load_checkpoint(path)
        twin = PaperLearner(0, 5, LearningConfig(), seed=6, weights=complete(5).weights, behaviour=kind)
        twin.load_state_dict(state["learner"])
        for a, b in zip(learner.critic.parameters(), twin.critic.parameters()):
            assert torch.equal(a, b)


def test_a_corrupt_coordinator_checkpoint_is_one_error_line(swarm, finished, tmp_path):
    import shutil

    from consensus_swarm.config import RunConfig
    from consensus_swarm.coordinator.children import SwarmError
    from consensus_swarm.coordinator.swarm import SwarmRunner

    run = tmp_path / "run"
    shutil.copytree(finished, run)
    (run / "checkpoints" / "coordinator").mkdir(parents=True)
    (run / "checkpoints" / "coordinator" / "e000002.json").write_text(json.dumps({"next_episode": "x"}))
    with pytest.raises(SwarmError, match="not a readable coordinator checkpoint"):
        SwarmRunner(RunConfig(agents=3, episodes=3, steps=10), run, resume=True)
