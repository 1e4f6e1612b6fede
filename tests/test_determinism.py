"""Same seed, same bytes: ``swarm run --transport inproc`` is reproducible, and the seed matters."""

from __future__ import annotations

import pytest
from conftest import TINY

VARIANTS = {
    "episode": ["--schedule", "episode"],
    "episode-malicious": ["--schedule", "episode", "--malicious", "0"],
    "step": ["--schedule", "step"],
    "step-malicious": ["--schedule", "step", "--malicious", "0"],
}


def run(swarm, out, seed, extra):
    swarm.ok("run", *TINY, "--seed", str(seed), "--out", str(out), *extra)
    return (out / "episodes.csv").read_bytes()


@pytest.mark.parametrize("extra", VARIANTS.values(), ids=VARIANTS.keys())
def test_same_seed_gives_byte_identical_episodes(swarm, tmp_path, extra):
    a = run(swarm, tmp_path / "a", 7, extra)
    b = run(swarm, tmp_path / "b", 7, extra)
    assert a == b
    assert len(a.splitlines()) == 1 + 2 * 3  # header + episodes x agents
    assert (tmp_path / "a" / "config.yaml").read_bytes() == (tmp_path / "b" / "config.yaml").read_bytes()
    c = run(swarm, tmp_path / "c", 8, extra)
    assert c != a


def test_malicious_agent_changes_the_run(swarm, tmp_path):
    honest = run(swarm, tmp_path / "honest", 7, VARIANTS["episode"])
    attacked = run(swarm, tmp_path / "attacked", 7, VARIANTS["episode-malicious"])
    assert honest != attacked
    assert b"greedy" in attacked and b"greedy" not in honest


def test_same_seed_gives_identical_trajectories(swarm, tmp_path):
    import numpy as np

    for name in ("a", "b"):
        run(swarm, tmp_path / name, 3, ["--schedule", "step", "--save-trajectories"])
    a = np.load(tmp_path / "a" / "trajectories.npz")
    b = np.load(tmp_path / "b" / "trajectories.npz")
    assert sorted(a.files) == sorted(b.files)
    for key in a.files:
        np.testing.assert_array_equal(a[key], b[key])


def test_a_separate_process_gives_the_same_bytes(swarm, tmp_path):
    """Nothing process-wide (hash seeds, torch's global state, earlier runs) leaks into the numbers."""
    import subprocess
    import sys

    extra = VARIANTS["episode-malicious"]
    here = run(swarm, tmp_path / "here", 5, extra)
    env = {"PYTHONHASHSEED": "123", "PATH": "/usr/bin:/bin"}
    subprocess.run(
        [sys.executable, "-m", "consensus_swarm", "run", *TINY, "--seed", "5", "--out", str(tmp_path / "there"), *extra],
        check=True, capture_output=True, env=env, cwd=tmp_path, timeout=120,
    )
    assert (tmp_path / "there" / "episodes.csv").read_bytes() == here
