"""Where the runs of ``swarm reproduce`` run: side by side on this machine, or as tasks on a Ray cluster.

Every run is ``swarm run --config FILE --out DIR --no-progress`` in a process of its own, whichever
executor starts it, so a run gives the same numbers on any of them.

* :class:`LocalExecutor` (``--executor local``): J runs at a time, as children of this process,
  writing straight into ``OUT/runs/<name>``. Each is forked from a fork server that imported
  torch and the project once (:mod:`runtime.forkserver`, as a swarm's coordinator starts its
  agents), so a run starts in milliseconds instead of the seconds that importing torch takes; where
  this process cannot be a subreaper, or the server is gone, a run starts as a fresh program.
* :class:`RayExecutor` (``--executor ray``): every run is a Ray task (1 CPU for a run in one
  process; N + 2 for a swarm run, whose processes all run on the task's node). The task runs
  the run in a directory of its own on its worker and returns the run directory, packed, so the
  results land under ``--out`` on the machine that runs ``swarm reproduce`` whether or not the
  workers share its disk. Ray retries a task whose worker dies (the run starts again from
  scratch: the same numbers). A worker whose installed project is not this one (another version,
  or changed code) refuses the task, and the study stops with one line naming the worker.
"""

from __future__ import annotations

import functools
import hashlib
import io
import os
import shutil
import signal
import socket
import subprocess
import sys
import tarfile
import tempfile
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from consensus_swarm.experiments.running.grids import Configuration, ReproduceError

PACKAGES = ("agent", "config", "coordinator", "environment", "experiments", "processes", "protocol", "runtime", "swarm",
            "topologies")
EXECUTORS = ("local", "ray")


SWARM = [sys.executable, "-m", "consensus_swarm"]


def run_command(config_path: Path, run_dir: Path, resume: bool = False) -> list[str]:
    """How one configuration runs: ``swarm run`` (as a fresh program, this command line), or
    ``swarm resume`` of its interrupted swarm run."""
    if resume:
        return [*SWARM, "resume", str(run_dir), "--no-progress"]
    return [*SWARM, "run", "--config", str(config_path), "--out", str(run_dir), "--no-progress"]


@functools.cache
def fingerprint() -> str:
    """The installed project: its version and a digest of its code (every ``.py`` file of its packages)."""
    from consensus_swarm import agent

    root = Path(agent.__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    try:
        version = metadata.version("consensus-swarm")
    except metadata.PackageNotFoundError:
        version = "not installed"
    return f"consensus-swarm {version}, code {digest.hexdigest()[:12]}"


@dataclass
class Finished:
    config: Configuration
    returncode: int  # 0: the run ended well (its summary then says whether it is whole)
    error: str = ""  # why it failed, one line (when returncode != 0)


@dataclass
class _Local:
    config: Configuration
    proc: subprocess.Popen  # or runtime.forkserver.AdoptedChild, which has the methods used here
    started: float


class LocalExecutor:
    """Runs side by side on this machine, ``jobs`` at a time, forked from a fork server for the
    study in ``out`` (its log ``OUT/logs/fork-server.log``), started with the first run where this
    process can be a subreaper (module docstring)."""

    remote = False

    def __init__(self, jobs: int, error_line, out: Path) -> None:
        self.capacity = jobs
        self._running: list[_Local] = []
        self._error_line = error_line
        self._out = out
        self._server = None
        self._forking = True  # until the server could not be started or is gone

    def _fork_server(self):
        """The study's fork server, started on first use (a study with nothing left to run starts none)."""
        if self._server is None and self._forking:
            from consensus_swarm.coordinator.children import child_env, swarm_command
            from consensus_swarm.runtime.forkserver import ForkServer
            from consensus_swarm.runtime.lifecycle import become_subreaper

            self._forking = become_subreaper()
            if self._forking:
                self._server = ForkServer(swarm_command() + ["fork-server", "--state-dir", str(self._out.absolute())],
                                          self._out / "logs" / "fork-server.log", child_env())
        return self._server

    def start(self, c: Configuration, config_path: Path, run_dir: Path, log_path: Path, resume: bool = False) -> None:
        """Start a run (``resume``: go on with its interrupted swarm run, its log appended to)."""
        from consensus_swarm.coordinator.children import launch
        from consensus_swarm.runtime.forkserver import ForkServerGone

        command = run_command(config_path, run_dir, resume)
        proc = None
        if command[:len(SWARM)] == SWARM and self._fork_server() is not None:  # (another program starts fresh)
            try:  # SIGTERM when this process dies: `swarm run` then stops its own children
                proc = self._server.start(command[len(SWARM):], log_path, signal.SIGTERM, append=resume, prestart=True)
            except ForkServerGone as exc:
                print(f"warning: {exc}; starting the study's runs as fresh programs from now on", file=sys.stderr, flush=True)
                self._server, self._forking = None, False
        if proc is None:
            proc = launch(command, log_path, signal.SIGTERM, append=resume)
        self._running.append(_Local(c, proc, time.monotonic()))

    def running(self) -> list[tuple[Configuration, float]]:
        return [(r.config, r.started) for r in self._running]

    def finished(self, log_path) -> list[Finished]:
        done = [r for r in self._running if r.proc.poll() is not None]
        for r in done:
            self._running.remove(r)
        return [Finished(r.config, r.proc.returncode,
                         self._error_line(log_path(r.config), r.proc.returncode) if r.proc.returncode else "") for r in done]

    def stop(self, grace: float) -> None:
        """Ctrl-C: every running ``swarm run`` stops as it would on Ctrl-C, within ``grace`` seconds."""
        for r in self._running:
            if r.proc.poll() is None:
                r.proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + grace
        for r in self._running:
            try:
                r.proc.wait(timeout=max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                r.proc.kill()
                r.proc.wait()
        self._running.clear()

    def close(self) -> None:
        if self._server is not None:
            self._server.close()
            self._server = None


# ------------------------------------------------------------------ Ray
def _pack(directory: Path) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        for path in sorted(directory.rglob("*")):
            if path.is_file() and path.name != "run.lock" and not path.name.endswith(".cred") and path.name != "secret":
                tar.add(path, arcname=str(path.relative_to(directory)))
    return buf.getvalue()


def _unpack(data: bytes, directory: Path) -> None:
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tar:
        tar.extractall(directory, filter="data")


def run_task(name: str, config_text: str, expected: str) -> dict:
    """A Ray task: one run on this worker, its directory packed; ``version`` when this worker's
    project is not the one ``expected``."""
    from consensus_swarm.coordinator.children import launch

    here = fingerprint()
    if here != expected:
        return {"status": "version", "worker": here, "host": socket.gethostname()}
    with tempfile.TemporaryDirectory(prefix=f"swarm-{name}-") as tmp:
        work = Path(tmp)
        (work / "config.yaml").write_text(config_text)
        log = work / "log.txt"
        proc = launch(run_command(work / "config.yaml", work / "run"), log, signal.SIGKILL, append=False)
        code = proc.wait()  # (the run dies with this worker: parent-death signal)
        return {"status": "ran", "returncode": code, "log": log.read_text(errors="replace")[-20000:],
                "run": _pack(work / "run") if (work / "run").is_dir() else b"", "host": socket.gethostname()}


@dataclass
class _Task:
    config: Configuration
    ref: object
    started: float
    run_dir: Path
    log_path: Path


class RayExecutor:
    """Runs as Ray tasks on a cluster (``address``: ``auto``, ``HOST:PORT``, or None: a new local instance)."""

    remote = True

    def __init__(self, address: str | None, jobs: int | None, cpus: int, error_line) -> None:
        try:
            import ray
        except ImportError:
            raise ReproduceError("--executor ray: Ray is not installed; pip install 'consensus-swarm[ray]' "
                                 "(the same on every node of the cluster)") from None
        self.ray = ray
        self._error_line = error_line
        if address is None:  # a local instance, with room for a swarm run's processes
            ray.init(num_cpus=max(os.cpu_count() or 1, cpus), include_dashboard=False, log_to_driver=False,
                     configure_logging=False)
        else:
            try:
                ray.init(address=address, include_dashboard=False, log_to_driver=False, configure_logging=False)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise ReproduceError(f"--address {address}: no Ray cluster answers ({str(exc).splitlines()[0][:200]}); "
                                     "start one with `ray start --head` (docs/cluster.md)") from None
        nodes = [n for n in ray.nodes() if n.get("Alive")]
        largest = max((int(n["Resources"].get("CPU", 0)) for n in nodes), default=0)
        if largest < cpus:
            self.close()
            raise ReproduceError(f"--executor ray: a run needs {cpus} CPUs on one node, the largest node of the cluster "
                                 f"has {largest}; start its nodes with more (ray start --num-cpus) or use --transport inproc")
        total = int(ray.cluster_resources().get("CPU", 1))
        self.capacity = jobs or max(total // cpus, 1)
        self.cpus = cpus
        self.expected = fingerprint()
        self._task = ray.remote(run_task).options(num_cpus=cpus, max_retries=3, retry_exceptions=False)
        self._tasks: list[_Task] = []

    def start(self, c: Configuration, config_path: Path, run_dir: Path, log_path: Path) -> None:
        ref = self._task.remote(c.name, config_path.read_text(), self.expected)
        self._tasks.append(_Task(c, ref, time.monotonic(), run_dir, log_path))

    def running(self) -> list[tuple[Configuration, float]]:
        return [(t.config, t.started) for t in self._tasks]

    def finished(self, log_path) -> list[Finished]:
        if not self._tasks:
            return []
        ready, _ = self.ray.wait([t.ref for t in self._tasks], num_returns=len(self._tasks), timeout=0)
        out = []
        for t in [t for t in self._tasks if t.ref in ready]:
            self._tasks.remove(t)
            try:
                result = self.ray.get(t.ref)
            except self.ray.exceptions.RayError as exc:  # its workers died more often than retried
                out.append(Finished(t.config, 1, f"Ray task failed: {type(exc).__name__}: {str(exc).splitlines()[0][:200]}"))
                continue
            if result["status"] == "version":
                raise ReproduceError(f"--executor ray: the worker on {result['host']} runs {result['worker']}, this command "
                                     f"{self.expected}; install the same version of the project on every node (docs/cluster.md)")
            if t.run_dir.exists():
                shutil.rmtree(t.run_dir)
            t.run_dir.mkdir(parents=True)
            if result["run"]:
                _unpack(result["run"], t.run_dir)
            t.log_path.write_text(f"# ran on {result['host']}\n{result['log']}")
            code = result["returncode"]
            out.append(Finished(t.config, code, self._error_line(t.log_path, code) if code else ""))
        return out

    def stop(self, grace: float) -> None:
        for t in self._tasks:
            self.ray.cancel(t.ref, force=True)
        self._tasks.clear()

    def close(self) -> None:
        self.ray.shutdown()
