"""Shared helpers of the test suite: running the ``swarm`` CLI in-process and checking its errors."""

from __future__ import annotations

from consensus_swarm.runtime.arithmetic import pin

pin("portable")  # first, before anything imports torch: the suite computes as a `swarm` command does by default

import pytest  # noqa: E402
from swarmtools import WARM, assert_nothing_left  # noqa: E402
from typer.testing import CliRunner  # noqa: E402

from consensus_swarm.coordinator import swarm as swarm_coordinator  # noqa: E402
from consensus_swarm.runtime import forkserver  # noqa: E402
from consensus_swarm.swarm.cli import app  # noqa: E402


class WarmForkServer(forkserver.ForkServer):
    """A study or a swarm run in this process (``swarm reproduce``, ``swarm run`` through typer's
    runner) starts its fork server as a fresh program importing torch again; here it is forked from
    this worker's warm process instead (tests/warm.py), the same server loop on the same pipes, this process's child
    as the fresh one would be. Anything the warm process cannot stand in for starts fresh."""

    def __init__(self, cmd: list[str], log_path, env: dict[str, str]) -> None:
        proc = WARM.fork_server(cmd[cmd.index("fork-server"):], log_path, env) if "fork-server" in cmd else None
        if proc is None:
            super().__init__(cmd, log_path, env)
        else:
            self._hold(proc)


# What a study's executor looks up when it starts its server, and a swarm run's coordinator in this process.
forkserver.ForkServer = swarm_coordinator.ForkServer = WarmForkServer

# Tiny budgets every CLI run of the suite uses unless a test says otherwise.
TINY = ["--transport", "inproc", "--agents", "3", "--episodes", "2", "--steps", "15", "--no-progress"]


class Swarm:
    """``swarm ARGS`` in this process, returning typer's ``Result`` (exit code, stdout, stderr)."""

    def __init__(self) -> None:
        self.runner = CliRunner()

    def __call__(self, *args: str):
        return self.runner.invoke(app, [str(a) for a in args], catch_exceptions=False)

    def ok(self, *args: str):
        result = self(*args)
        assert result.exit_code == 0, f"swarm {' '.join(map(str, args))} failed: {result.stderr}"
        return result


# The files whose tests take longest (a run of `pytest --durations=0`), longest first. `--dist
# loadfile` hands each worker a whole file, in collection order (pyproject's addopts turn off
# xdist's own order, by number of tests): started first, they end together with the short files
# instead of leaving a worker alone on a long file at the end.
LONGEST_FILES = ("test_swarm.py", "test_experiments.py", "test_web_browser.py", "test_faults.py", "test_unlike.py",
                 "test_worlds.py", "test_experiments_tables.py", "test_web.py", "test_training.py", "test_golden.py",
                 "test_cli.py", "test_determinism.py", "test_ppo.py", "test_conformance.py", "test_evaluate.py",
                 "test_examples.py")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    rank = {name: i for i, name in enumerate(LONGEST_FILES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: each file's own order kept


@pytest.fixture
def swarm() -> Swarm:
    return Swarm()


def assert_one_line_error(result, *needles: str) -> str:
    """A refused command: non-zero exit, nothing but one ``error: ...`` line on stderr naming ``needles``."""
    assert result.exit_code != 0, f"expected a failure, got exit 0 with stdout {result.stdout!r}"
    lines = result.stderr.splitlines()
    assert len(lines) == 1, f"expected a one-line error, got {result.stderr!r}"
    line = lines[0]
    assert line.startswith("error: "), line
    for needle in needles:
        assert needle in line, f"{needle!r} not named in {line!r}"
    assert "Traceback" not in result.stderr + result.stdout
    return line


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread():
    """One intra-op thread, as every runner of the project uses (and faster for these tiny nets)."""
    import torch

    torch.set_num_threads(1)


def probe(name: str):
    """The script ``benchmarks/probes/NAME.py`` as a module: the probes are scripts, no package, so a
    test loads one from its file (under the name ``probes.NAME``)."""
    import importlib.util
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "probes" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"probes.{name}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # (what dataclasses and pickling look a module up by)
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def clean(tmp_path):
    """Fail the test if any process started for it outlives it (and kill such processes)."""
    yield tmp_path
    assert_nothing_left(tmp_path)
