"""The swarm runner: the coordinator's side of ``swarm run --transport zenoh``.

It opens the hub endpoint, launches one environment process and one process per agent as fresh
programs (``swarm env ...``, ``swarm agent --id I ...``; never a fork of this process), waits
until all of them have joined, starts the run, and collects every episode over the bus. A child
that dies or stops answering stops the run with a message naming it.
"""

from __future__ import annotations

import ctypes
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coordinator.outputs import atomic_write
from environment.metrics import episode_rows
from protocol.bus import Bus, BusTimeout, RunStopped, free_port
from protocol.config import RunConfig
from protocol.messages import AgentReport, Control, EpisodeData, Failure, Hello

_PR_SET_PDEATHSIG = 1


class SwarmError(RuntimeError):
    """The swarm cannot go on; the message names the process at fault."""


def _die_with_parent() -> None:  # runs in the child between fork and exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except OSError:
        pass


def swarm_command() -> list[str]:
    """How to start this program again: the ``swarm`` script beside the interpreter, else ``-m``."""
    script = Path(sys.executable).with_name("swarm")
    if script.exists():
        return [sys.executable, str(script)]
    found = shutil.which("swarm")
    return [sys.executable, found] if found else [sys.executable, "-m", "coordinator"]


@dataclass
class Child:
    role: str  # "env" or "agent/<i>"
    proc: subprocess.Popen
    log_path: Path

    @property
    def name(self) -> str:
        return "environment" if self.role == "env" else self.role.replace("/", " ")

    def describe_exit(self) -> str:
        code = self.proc.returncode
        how = f"was killed by signal {signal.Signals(-code).name}" if code < 0 else f"exited with code {code}"
        return f"{self.name} (pid {self.proc.pid}) {how}; see {self.log_path}"


class SwarmRunner:
    def __init__(self, cfg: RunConfig, out: Path) -> None:
        self.cfg = cfg
        self.out = Path(out)
        self.topology = cfg.resolve_topology()
        self.run_id = uuid.uuid4().hex[:12]
        self.hub = cfg.listen or f"tcp/127.0.0.1:{free_port()}"
        self.children: list[Child] = []

    # ------------------------------------------------------------- children
    def _spawn(self, role: str, args: list[str]) -> None:
        logs = self.out / "logs"
        logs.mkdir(parents=True, exist_ok=True)
        log_path = logs / f"{role.replace('/', '-')}.log"
        cmd = swarm_command() + args + ["--run-dir", str(self.out), "--run-id", self.run_id, "--hub", self.hub]
        with open(log_path, "ab") as log:
            proc = subprocess.Popen(
                cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                start_new_session=True, preexec_fn=_die_with_parent,
                env={**os.environ, "PYTHONUNBUFFERED": "1"},
            )
        self.children.append(Child(role, proc, log_path))

    def check_children(self) -> None:
        """Raise :class:`SwarmError` if any child has exited before the run is over."""
        for child in self.children:
            if child.proc.poll() is not None:
                raise SwarmError(child.describe_exit())

    def stop_children(self, grace: float = 5.0) -> None:
        """Terminate every child still running; kill what does not go within ``grace`` seconds."""
        for child in self.children:
            if child.proc.poll() is None:
                child.proc.terminate()
        deadline = time.monotonic() + grace
        for child in self.children:
            try:
                child.proc.wait(timeout=max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                child.proc.kill()
                child.proc.wait()

    # ------------------------------------------------------------------ run
    def run(self, on_episode: Callable[[list[dict], dict[str, np.ndarray]], None]) -> None:
        cfg = self.cfg
        roles = ["env", *(f"agent/{i}" for i in range(cfg.agents))]
        self.write_run_info()
        # Children first: this process must not fork once its Zenoh session is open.
        self._spawn("env", ["env"])
        for i in range(cfg.agents):
            self._spawn(f"agent/{i}", ["agent", "--id", str(i)])
        try:
            with Bus(self.run_id, "coordinator", listen=[self.hub], connect=[]) as bus:
                self._run(bus, roles, on_episode)
        finally:
            self.stop_children()

    def write_run_info(self) -> None:
        """``run.json``: where this run's bus listens and who coordinates it, for tools that join it."""
        info = {"run_id": self.run_id, "hub": self.hub, "coordinator_pid": os.getpid(), "key_prefix": f"swarm/{self.run_id}"}
        atomic_write(self.out / "run.json", json.dumps(info, indent=2) + "\n")

    def _watchdog(self) -> None:
        self.check_children()

    def _run(self, bus: Bus, roles: list[str], on_episode) -> None:
        cfg, keys = self.cfg, bus.keys
        bus.subscribe(keys.hello, Hello)
        bus.subscribe(keys.episode, EpisodeData)
        bus.subscribe(keys.report("*"), AgentReport)
        bus.subscribe(keys.failure, Failure)
        bus.announce()
        try:
            bus.gather(
                lambda m: isinstance(m, Hello),
                lambda m: "env" if m.role == "env" else f"agent/{m.agent}",
                roles, max(cfg.timeout, 60.0), "hello", self._watchdog,
            )
            bus.watch(*roles)
            bus.send(keys.control, Control(command="start"))
            for e in range(cfg.episodes):
                data = bus.take(lambda m: isinstance(m, EpisodeData) and m.episode == e, cfg.timeout,
                                f"episode {e} from the environment", self._watchdog)
                reports = bus.gather(
                    lambda m: isinstance(m, AgentReport) and m.episode == e, lambda m: m.agent,
                    range(cfg.agents), cfg.timeout, f"reports of episode {e}", self._watchdog,
                )
                behaviours = [reports[i].behaviour for i in range(cfg.agents)]
                rows = episode_rows(cfg, e, data.positions, data.rewards, data.terminated, behaviours, self.topology.name)
                predicted = np.stack([reports[i].predicted_rewards for i in range(cfg.agents)], axis=1)
                trajectory = {"positions": data.positions, "actions": data.actions, "rewards": data.rewards,
                              "predicted_rewards": predicted}
                on_episode(rows, trajectory)
            bus.unwatch()
            bus.send(keys.control, Control(command="finish"))
            self._await_exit()
        except RunStopped as exc:
            self._explain(str(exc))
        except BusTimeout as exc:
            self.check_children()
            raise SwarmError(f"{exc}; a process stopped answering (see {self.out / 'logs'})") from None
        except BaseException:
            bus.send(keys.control, Control(command="stop", reason="coordinator stopped"))
            raise

    def _explain(self, reason: str) -> None:
        time.sleep(0.2)  # let a dead child's exit status arrive
        self.check_children()
        raise SwarmError(reason.replace("coordinator: ", "") + f" (see {self.out / 'logs'})")

    def _await_exit(self, timeout: float = 30.0) -> None:
        deadline = time.monotonic() + timeout
        for child in self.children:
            try:
                child.proc.wait(timeout=max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                raise SwarmError(f"{child.name} (pid {child.proc.pid}) did not exit after the last episode") from None
            if child.proc.returncode != 0:
                raise SwarmError(child.describe_exit())
