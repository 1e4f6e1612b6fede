"""examples/: each one runs as its docstring says (with tiny budgets): the world of one's own, the
annotated configuration, reading results with pandas, and the Python entry point (consensus_swarm.swarm.api)."""

from __future__ import annotations

import csv
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from conftest import TINY

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
FAST = ["--transport", "inproc", "--episodes", "2", "--no-progress"]  # (given after a command's own options, they win)


@pytest.fixture
def root_on_path(monkeypatch):
    """``--env examples.meeting:meeting`` imports from the repository's root, as the docstring's PYTHONPATH=. does."""
    monkeypatch.syspath_prepend(str(ROOT))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))


def documented_command(path: Path) -> list[str]:
    """The ``swarm ...`` command a docstring shows, as arguments after ``swarm``."""
    line = next(line for line in path.read_text().splitlines() if re.match(r"\s+(PYTHONPATH=\. )?swarm ", line))
    return shlex.split(line.strip().removeprefix("PYTHONPATH=. "))[1:]


def test_the_meeting_world_is_a_parallel_env_the_tool_runs(swarm, tmp_path, root_on_path):
    from pettingzoo.test import parallel_api_test

    from examples.meeting import meeting

    parallel_api_test(meeting(), num_cycles=60)
    world = meeting(agents=4, length=5)
    first = world.reset(seed=3)[0]
    assert all((world.reset(seed=3)[0][a] == first[a]).all() for a in first)  # an episode is its seed's
    world.cells[:] = 2
    assert world.spread() == 0.0 and world.step({a: 1 for a in world.agents})[1]["walker_0"] == 0.0
    with pytest.raises(ValueError, match="agents 1"):
        meeting(agents=1)
    args = documented_command(EXAMPLES / "meeting.py")
    assert args[:3] == ["run", "--env", "examples.meeting:meeting"]
    swarm.ok(*args, *FAST, "--out", tmp_path / "meeting")
    with open(tmp_path / "meeting" / "episodes.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * 3 and all(float(r["reward"]) <= 0 for r in rows)


def test_the_annotated_configuration_validates_and_runs(swarm, tmp_path):
    from consensus_swarm.config import RunConfig, build_config

    path = EXAMPLES / "config.yaml"
    cfg = build_config(path, {})
    fields = yaml.safe_load(path.read_text())
    assert set(fields) <= set(RunConfig.model_fields) and cfg.agents == fields["agents"]
    for line in path.read_text().splitlines():  # every field says what it is
        if re.match(r"[a-z_]+:", line):
            assert "#" in line, f"examples/config.yaml: {line!r} has no comment"
    swarm.ok("run", "--config", path, *FAST, "--steps", "10", "--out", tmp_path / "run")
    written = yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())
    kept = ("agents", "aggregator", "detect", "learner", "share")
    assert {k: written[k] for k in kept} == {k: fields[k] for k in kept}


def test_reading_a_run_and_a_study_with_pandas(swarm, tmp_path):
    run = tmp_path / "run"
    swarm.ok("run", *TINY, "--out", run)
    out = tmp_path / "figures"
    r = subprocess.run([sys.executable, str(EXAMPLES / "read_results.py"), str(run), "--study",
                        str(ROOT / "docs" / "attacks" / "records"), "--match", "*__episode__complete-5__seed0", "--out",
                        str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "2 episodes" in r.stdout and "6 records, 6 configurations" in r.stdout
    for name in ("run.png", "study.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_python_entry_point_is_swarm_run(swarm, tmp_path, monkeypatch):
    """consensus_swarm.swarm.api.run writes what `swarm run` writes, byte for byte; bad input is one line; the
    example script runs; a process that imported numpy first is refused in one line."""
    import consensus_swarm.swarm.api as api

    config = {"agents": 3, "episodes": 2, "steps": 15, "transport": "inproc", "seed": 3}
    result = api.run(config, tmp_path / "api", malicious=["0:byzantine"])
    swarm.ok("run", *TINY, "--seed", "3", "--malicious", "0:byzantine", "--out", tmp_path / "cli")
    for name in ("episodes.csv", "consensus.csv"):
        assert (tmp_path / "api" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes()
    assert result.directory == tmp_path / "api" and result.config.malicious == ["0:byzantine"]
    assert len(result.episodes) == 6 and result.episodes[0]["behaviour"] == "byzantine"
    assert result.summary == api.load(tmp_path / "cli").summary | {"wall_time_seconds": result.summary["wall_time_seconds"]}
    assert result.table("consensus").shape[0] == 2 * 3 * 2
    for bad, needle in (({**config, "agents": 1}, "agents: Input should be greater than or equal to 2"),
                        ({**config, "sneaky": 1}, "sneaky"),
                        (config, "already holds a run")):
        with pytest.raises(api.RunError, match=needle) as refused:
            api.run(bad, tmp_path / "api")
        assert "\n" not in str(refused.value)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["from_python.py", "--episodes", "2", "--out", str(tmp_path / "example")])
    import runpy

    runpy.run_path(str(EXAMPLES / "from_python.py"), run_name="__main__")
    assert (tmp_path / "example" / "byzantine" / "summary.json").exists()
    from consensus_swarm.runtime.arithmetic import PORTABLE

    unpinned = {k: v for k, v in os.environ.items() if not k.startswith("SWARM_") and k not in PORTABLE}  # (a fresh shell's)
    late = subprocess.run([sys.executable, "-c", "import numpy, consensus_swarm.swarm.api as api\ntry:\n"
                           "    api.run({'agents': 3, 'episodes': 1, 'steps': 5, 'transport': 'inproc'}, 'x')\n"
                           "except api.RunError as e:\n    print(e)"],
                          capture_output=True, text=True, timeout=60, cwd=tmp_path, env=unpinned)
    assert late.stdout.startswith("arithmetic: this process computes with the native arithmetic (numpy imported before "
                                  "consensus_swarm.swarm.api)"), late.stdout + late.stderr
    assert not (tmp_path / "x").exists()
