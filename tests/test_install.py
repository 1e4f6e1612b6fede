"""The tool is installed under one name, ``consensus_swarm``: a directory holding a ``config.py``, an
``agent/`` package and an ``environment.py`` of its own (common in research code) shadows none of it."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from swarmtools import assert_nothing_left

TINY = ["--agents", "3", "--episodes", "1", "--steps", "5", "--no-progress"]


@pytest.fixture
def crowded(tmp_path: Path) -> Path:
    """A working directory whose own modules have the names of the repository's folders."""
    (tmp_path / "config.py").write_text("raise ImportError('the user\\'s own config.py was imported')\n")
    (tmp_path / "environment.py").write_text("raise ImportError('the user\\'s own environment.py was imported')\n")
    (tmp_path / "agent").mkdir()
    (tmp_path / "agent" / "__init__.py").write_text("raise ImportError('the user\\'s own agent/ was imported')\n")
    return tmp_path


@pytest.mark.parametrize("how", ["swarm", "python -m consensus_swarm"])
def test_the_cli_runs_a_swarm_from_a_directory_with_modules_of_the_same_names(crowded, how):
    command = [shutil.which("swarm") or str(Path(sys.executable).parent / "swarm")] if how == "swarm" else \
        [sys.executable, "-m", "consensus_swarm"]
    try:
        proc = subprocess.run([*command, "run", *TINY, "--out", str(crowded / "run")], cwd=crowded, capture_output=True,
                              text=True, timeout=180)
        assert proc.returncode == 0, proc.stderr
        assert "team reward" in proc.stdout
        assert (crowded / "run" / "episodes.csv").exists()
        assert "Traceback" not in "".join(p.read_text() for p in (crowded / "run" / "logs").glob("*.log"))
    finally:
        assert_nothing_left(crowded)


def test_a_notebook_there_imports_the_tool(crowded):
    code = "import consensus_swarm.swarm.api as api; from consensus_swarm.config import RunConfig; print(RunConfig().agents)"
    proc = subprocess.run([sys.executable, "-c", code], cwd=crowded, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "5"
