"""Golden numbers: fixed-seed runs give the numbers recorded in ``tests/golden/`` before the
episode-end and adversary-kind changes (commit "Golden files of today's numbers").

Each case is a small in-process run with ``--episode-end consensus`` (the only rule there was
then); every column of the recorded ``episodes.csv`` must come out the same (the malicious agent
of then is today's ``greedy`` kind) and every trajectory array (positions, actions, rewards, the
reward networks' predictions) must hash to the recorded digest. A change that breaks this test
changes the science: say which numbers and why.

The numbers are the same for every transport, every run and every x86-64 machine with AVX2: the
suite computes with the tool's portable arithmetic (tests/conftest.py pins it as the ``swarm``
command does, runtime/arithmetic.py), whose kernels do not depend on the CPU. So there is one set of
golden files, ``tests/golden/``, recorded under that arithmetic; ``python tests/test_golden.py
record`` writes it again (only when a change of science is meant: say which numbers and why).
"""

from __future__ import annotations

if __name__ == "__main__":  # recording: the portable arithmetic, pinned before numpy and torch are imported
    from consensus_swarm.runtime.arithmetic import pin

    pin("portable")

import csv
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

BASE = Path(__file__).parent / "golden"


GOLDEN = BASE
RING4 = "agents: 4\nedges: [[0, 1], [1, 2], [2, 3], [3, 0]]\n"

CASES = {
    "episode-complete-cooperative": ["--agents", "2", "--grid-size", "3", "--episodes", "16", "--steps", "60", "--seed", "1"],
    "episode-complete-malicious": [
        "--agents",
        "2",
        "--grid-size",
        "3",
        "--episodes",
        "16",
        "--steps",
        "60",
        "--seed",
        "1",
        "--malicious",
        "0",
    ],
    "step-ring-malicious": [
        "--agents",
        "4",
        "--grid-size",
        "3",
        "--episodes",
        "3",
        "--steps",
        "30",
        "--seed",
        "2",
        "--schedule",
        "step",
        "--topology",
        "RING4",
        "--malicious",
        "1",
    ],
    "step-complete-cooperative": [
        "--agents",
        "2",
        "--grid-size",
        "3",
        "--episodes",
        "4",
        "--steps",
        "30",
        "--seed",
        "4",
        "--schedule",
        "step",
    ],
    "episode-paper-malicious": ["--episodes", "15", "--steps", "150", "--seed", "0", "--malicious", "0", "--reward", "euclidean"],
}


def _case_run(swarm, tmp_path: Path, name: str) -> Path:
    ring = tmp_path / "ring-4.yaml"
    ring.write_text(RING4)
    args = [str(ring) if a == "RING4" else a for a in CASES[name]]
    out = tmp_path / "run"
    swarm.ok("run", "--transport", "inproc", "--no-progress", "--save-trajectories", "--episode-end", "consensus",
             "--out", out, *args)
    return out


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.long) if n == "episode-paper-malicious" else n for n in CASES]
)
def test_fixed_seed_runs_keep_their_golden_numbers(swarm, tmp_path, name):
    out = _case_run(swarm, tmp_path, name)
    with open(GOLDEN / f"{name}.csv", newline="") as f:
        recorded = list(csv.DictReader(f))
    with open(out / "episodes.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(recorded)
    for got, want in zip(rows, recorded):
        want["behaviour"] = want["behaviour"].replace("malicious", "greedy")
        assert {k: got[k] for k in want} == want
        # the new columns, for the kinds of then: the objective is the agent's own reward, and
        # under the consensus rule all agents first stand on the cell together at the last step
        assert got["objective"] == got["reward"]
        assert got["all_on_target_step"] == (got["steps"] if got["terminated"] == "True" else "")
    digests = json.loads((GOLDEN / "trajectories.json").read_text())[name]
    with np.load(out / "trajectories.npz") as z:
        got = {k: hashlib.sha256(np.ascontiguousarray(z[k]).tobytes()).hexdigest() for k in sorted(z.files)}
    assert got == digests


# Golden numbers of the adversary kinds and fixed episodes (recorded before the restructuring of
# the episode driver and the configuration: commit "Golden files of the adversary kinds").
KINDS_GOLDEN = GOLDEN / "kinds"
KIND_CASES = {
    f"{kind}-{schedule}": ["--agents", "3", "--grid-size", "4", "--episodes", "3" if schedule == "episode" else "2",
                           "--steps", "25", "--seed", "6", "--schedule", schedule, "--malicious", f"1:{kind}",
                           *(["--topology", "RING4"] if schedule == "step" else [])]
    for kind in ("greedy", "adversarial", "strategic", "faulty", "byzantine") for schedule in ("episode", "step")
}
KIND_CASES["cooperative-episode"] = ["--episodes", "4", "--steps", "200", "--seed", "3"]


def _kind_run(swarm, tmp_path: Path, name: str) -> Path:
    ring = tmp_path / "ring-4.yaml"
    ring.write_text(RING4.replace("agents: 4", "agents: 3").replace(", [2, 3], [3, 0]", ", [2, 0]"))
    args = [str(ring) if a == "RING4" else a for a in KIND_CASES[name]]
    out = tmp_path / "run"
    swarm.ok("run", "--transport", "inproc", "--no-progress", "--save-trajectories", "--out", out, *args)
    return out


def _digests(out: Path) -> dict:
    with np.load(out / "trajectories.npz") as z:
        return {k: hashlib.sha256(np.ascontiguousarray(z[k]).tobytes()).hexdigest() for k in sorted(z.files)}


@pytest.mark.parametrize("name", KIND_CASES)
def test_adversary_kinds_keep_their_golden_numbers(swarm, tmp_path, name):
    out = _kind_run(swarm, tmp_path, name)
    for file in ("episodes.csv", "consensus.csv"):  # every recorded column, value for value (new columns may come)
        with open(KINDS_GOLDEN / f"{name}.{file}", newline="") as f:
            recorded = list(csv.DictReader(f))
        with open(out / file, newline="") as f:
            rows = list(csv.DictReader(f))
        assert [{k: r[k] for k in want} for r, want in zip(rows, recorded)] == recorded and len(rows) == len(recorded), file
    assert _digests(out) == json.loads((KINDS_GOLDEN / "trajectories.json").read_text())[name]


# Golden numbers of the ppo learner: on the grid with three kinds, on VMAS with Box actions.
PPO_GOLDEN = GOLDEN / "ppo"
PPO_CASES = {
    "ppo-grid-kinds": ["--learner", "ppo", "--agents", "4", "--worlds", "3", "--steps", "10", "--episodes", "3", "--seed", "5",
                       "--malicious", "0:adversarial", "--malicious", "1:strategic", "--malicious", "2:byzantine"],
    "ppo-vmas-box": ["--learner", "ppo", "--env", "vmas:simple_spread", "--continuous-actions", "--agents", "3",
                     "--worlds", "4", "--steps", "8", "--episodes", "3", "--seed", "5", "--malicious", "2:greedy"],
}
PPO_FILES = ("episodes.csv", "consensus.csv", "training.csv")


def _ppo_run(swarm, tmp_path: Path, name: str) -> Path:
    out = tmp_path / "run"
    swarm.ok("run", "--transport", "inproc", "--no-progress", "--save-trajectories", "--out", out, *PPO_CASES[name])
    return out


@pytest.mark.parametrize("name", PPO_CASES)
def test_ppo_runs_keep_their_golden_numbers(swarm, tmp_path, name):
    out = _ppo_run(swarm, tmp_path, name)
    for file in PPO_FILES:
        assert (out / file).read_text() == (PPO_GOLDEN / f"{name}.{file}").read_text(), file
    assert _digests(out) == json.loads((PPO_GOLDEN / "trajectories.json").read_text())[name]


def test_the_suite_computes_with_the_portable_arithmetic():
    """The golden files are the portable arithmetic's: this process (every in-process run of the
    suite) computes with it, whatever the environment the suite was started from asked for."""
    from consensus_swarm.runtime.arithmetic import PORTABLE, in_force

    assert in_force() == "portable"
    assert {k: __import__("os").environ[k] for k in PORTABLE} == PORTABLE


if __name__ == "__main__":  # python tests/test_golden.py record: write the golden files under the portable arithmetic
    import sys
    import tempfile

    from conftest import Swarm

    assert sys.argv[1:] == ["record"], "usage: python tests/test_golden.py record"
    out_dir = BASE
    (out_dir / "kinds").mkdir(parents=True, exist_ok=True)
    digests = {}
    for case in CASES:  # the first cases keep the base's columns
        with tempfile.TemporaryDirectory() as tmp:
            run = _case_run(Swarm(), Path(tmp), case)
            with open(BASE / f"{case}.csv", newline="") as f:
                columns = csv.DictReader(f).fieldnames
            with open(run / "episodes.csv", newline="") as f, open(out_dir / f"{case}.csv", "w", newline="") as g:
                writer = csv.DictWriter(g, columns, extrasaction="ignore", lineterminator="\n")
                writer.writeheader()
                writer.writerows(csv.DictReader(f))
            digests[case] = _digests(run)
    (out_dir / "trajectories.json").write_text(json.dumps(digests, indent=2) + "\n")
    digests = {}
    for case in KIND_CASES:
        with tempfile.TemporaryDirectory() as tmp:
            run = _kind_run(Swarm(), Path(tmp), case)
            for file in ("episodes.csv", "consensus.csv"):
                (out_dir / "kinds" / f"{case}.{file}").write_text((run / file).read_text())
            digests[case] = _digests(run)
    (out_dir / "kinds" / "trajectories.json").write_text(json.dumps(digests, indent=2) + "\n")
    (out_dir / "ppo").mkdir(exist_ok=True)
    digests = {}
    for case in PPO_CASES:
        with tempfile.TemporaryDirectory() as tmp:
            run = _ppo_run(Swarm(), Path(tmp), case)
            for file in PPO_FILES:
                (out_dir / "ppo" / f"{case}.{file}").write_text((run / file).read_text())
            digests[case] = _digests(run)
    (out_dir / "ppo" / "trajectories.json").write_text(json.dumps(digests, indent=2) + "\n")
    print(f"recorded {out_dir}")
