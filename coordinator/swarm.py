"""The swarm runner: the coordinator's side of ``swarm run --transport zenoh`` and ``swarm resume``.

It opens the hub endpoint (or connects to a router), launches the environment process and one
process per agent as fresh programs (``swarm env ...``, ``swarm agent --id I ...``; never a fork
of this process) unless they run elsewhere (``--spawn``), admits each of them through its
``join`` queryable, waits until all have said hello, releases the episodes one by one and
collects each over the bus.

Between episodes it applies the changes in force (scheduled in the config, or injected at
runtime through its ``command`` queryable), checkpoints its own progress, and, when a child dies
or freezes, kills it, rewinds every other process to the checkpoint at the start of the
interrupted episode, restarts the child from its checkpoint and replays the episode.
"""

from __future__ import annotations

import getpass
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import zenoh

from coordinator.lifecycle import die_with_parent
from coordinator.outputs import atomic_write
from coordinator.results import EpisodeResult, episode_result
from protocol import checkpoint
from protocol.auth import SecretError, load_secret, new_secret
from protocol.bus import Bus, BusAccess, BusTimeout, RunStopped, free_port
from protocol.config import ENDPOINT, Change, InlineTopology, RunConfig
from protocol.messages import AgentReport, Command, Control, EpisodeData, Failure, Hello, Join, Message, Release, Reply
from protocol.plan import Plan
from protocol.stats import write_stats
from topologies import TopologyError

MAX_RECOVERIES = 10
COMMAND_WINDOW_NS = 60 * 10**9  # commands older (or newer) than this are replays (or forgeries)
RUN_ID = re.compile(r"[A-Za-z0-9_-]{1,64}")


@dataclass(frozen=True)
class Deployment:
    """Where the run's processes are and how they meet (none of it changes the numbers).

    ``connect``: a router endpoint (None: the coordinator hosts the hub itself); ``spawn``: which
    processes the coordinator starts (``all``, ``env``, ``none``), the others join from elsewhere
    within ``join_timeout`` seconds; ``run_id``: the run's name on the bus (default: random);
    ``secret_file``: the per-run secret (default: RUN_DIR/secret, made if missing);
    ``zenoh_config``: a Zenoh config file for every session (TLS, user/password)."""

    connect: str | None = None
    spawn: str = "all"
    run_id: str | None = None
    secret_file: Path | None = None
    zenoh_config: Path | None = None
    join_timeout: float = 120.0

    def check(self) -> None:
        if self.spawn not in ("all", "env", "none"):
            raise SwarmError(f"--spawn: {self.spawn!r} is not one of all, env, none")
        if self.spawn != "all" and self.connect is None:
            raise SwarmError(f"--spawn {self.spawn}: processes on other hosts join through a router; "
                             "start `swarm router` and pass --connect ENDPOINT")
        check_meeting(self.connect, self.run_id, "--run-id", self.zenoh_config, self.join_timeout)


def check_meeting(connect: str | None, run_id: str | None, run_flag: str, zenoh_config: Path | None,
                  join_timeout: float) -> None:
    """The options by which a process finds its run's bus, for ``swarm run`` and the processes
    that join it; raises :class:`SwarmError` naming the flag (``run_flag`` for the run id)."""
    if run_id is not None and not RUN_ID.fullmatch(run_id):
        raise SwarmError(f"{run_flag}: {run_id!r} must be 1-64 letters, digits, '-' or '_'")
    if connect is not None and not ENDPOINT.fullmatch(connect):
        raise SwarmError(f"--connect: {connect!r} is not a Zenoh endpoint; write it like tcp/10.0.0.1:7447")
    if zenoh_config is not None and not Path(zenoh_config).is_file():
        raise SwarmError(f"--zenoh-config: {zenoh_config}: no such file")
    if join_timeout <= 0:
        raise SwarmError(f"--join-timeout: {join_timeout:g} must be > 0 seconds")


class SwarmError(RuntimeError):
    """The swarm cannot go on; the message names the process at fault."""


class ChildLost(Exception):
    """A child died or froze; the run can recover by restarting it."""

    def __init__(self, role: str, why: str) -> None:
        super().__init__(why)
        self.role = role


def swarm_command() -> list[str]:
    """How to start this program again: the ``swarm`` script beside the interpreter, else ``-m``."""
    script = Path(sys.executable).with_name("swarm")
    if script.exists():
        return [sys.executable, str(script)]
    found = shutil.which("swarm")
    return [sys.executable, found] if found else [sys.executable, "-m", "coordinator"]


def requester() -> str:
    """Who is asking, for the event log."""
    try:
        user = getpass.getuser()
    except (KeyError, OSError):
        user = str(os.getuid())
    return f"{user}@{socket.gethostname()} pid {os.getpid()}"


def role_name(role: str) -> str:
    return "environment" if role == "env" else role.replace("/", " ")


@dataclass
class Child:
    role: str  # "env" or "agent/<i>"
    proc: subprocess.Popen
    log_path: Path
    restarts: int = 0

    def describe_exit(self) -> str:
        code = self.proc.returncode
        how = f"was killed by signal {signal.Signals(-code).name}" if code < 0 else f"exited with code {code}"
        return f"{role_name(self.role)} (pid {self.proc.pid}) {how}; see {self.log_path}"


class EventLog:
    """``events.jsonl``: one JSON object per line (time, episode, round, event, details)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._lock = threading.Lock()

    def __call__(self, event: str, **details) -> dict:
        record = {"time": datetime.now(timezone.utc).isoformat(timespec="milliseconds"), "event": event, **details}
        with self._lock, open(self.path, "a") as f:
            f.write(json.dumps(record) + "\n")
        return record


@dataclass
class Progress:
    """Where the run is; the coordinator's checkpoint at every episode boundary."""

    next_episode: int = 0  # the first episode not yet collected
    rounds_before: int = 0  # consensus rounds of all episodes before ``next_episode``
    wall_time: float = 0.0  # seconds run before this coordinator started
    last_team_reward: float | None = None


class SwarmRunner:
    def __init__(self, cfg: RunConfig, out: Path, *, resume: bool = False, deployment: Deployment | None = None) -> None:
        self.cfg = cfg
        self.out = Path(out)
        self.deploy = d = deployment or Deployment()
        d.check()
        if d.connect is not None and cfg.listen is not None:
            raise SwarmError("--listen and --connect exclude each other: the hub is either this process or a router")
        self.run_id = d.run_id or uuid.uuid4().hex[:12]
        self.hub = d.connect or cfg.listen or f"tcp/127.0.0.1:{free_port()}"
        self.secret_file = Path(d.secret_file or self.out / "secret").absolute()
        self.out.mkdir(parents=True, exist_ok=True)
        try:
            secret = load_secret(self.secret_file) if self.secret_file.exists() else new_secret(self.secret_file)
        except SecretError as exc:
            raise SwarmError(str(exc)) from None
        self.access = BusAccess(self.run_id, secret, self.hub, embedded=d.connect is None,
                                base=Path(d.zenoh_config).absolute() if d.zenoh_config else None)
        self.children: dict[str, Child] = {}
        self.roles = ["env", *(f"agent/{i}" for i in range(cfg.agents))]
        self.local_roles = {"all": self.roles, "env": ["env"], "none": []}[d.spawn]
        self.members: dict[str, dict] = {}  # role -> pid and host of the process admitted last, and its joins
        self.expecting: set[str] = set(self.roles)  # roles the join queryable admits now
        self.config_data = cfg.resolved().model_dump(mode="json")
        self.reported: dict[str, dict] = {}  # role -> frames it dropped, by reason, as last reported
        self.events = EventLog(self.out / "events.jsonl")
        self.lock = threading.Lock()
        self.epoch = 0
        self.recoveries = 0
        self.started = time.monotonic()
        self.resumed = resume
        if resume:
            self.progress, self.plan = self._load_checkpoint()
        else:
            self.progress, self.plan = Progress(), Plan.from_config(cfg)
        self.first_episode = self.progress.next_episode
        self.join_episode = self.first_episode  # where a process admitted now starts
        self.released = self.first_episode - 1  # the last episode released
        self.bus: Bus | None = None

    # ----------------------------------------------------------- checkpoint
    def _checkpoint_text(self) -> str:
        p = self.progress
        return json.dumps({
            "next_episode": p.next_episode, "rounds_before": p.rounds_before,
            "wall_time": p.wall_time + (time.monotonic() - self.started), "plan": self.plan.to_dict(),
        })

    def save_checkpoint(self) -> None:
        """The coordinator's state at the start of ``next_episode`` (after its changes applied)."""
        text = self._checkpoint_text()
        checkpoint.save(self.out, "coordinator", self.progress.next_episode, "json", lambda p: p.write_text(text))

    def _load_checkpoint(self) -> tuple[Progress, Plan]:
        episodes = checkpoint.episodes(self.out, "coordinator", "json")
        if not episodes:
            raise SwarmError(f"{self.out}: no coordinator checkpoint to resume from")
        state = json.loads(checkpoint.path_for(self.out, "coordinator", episodes[-1], "json").read_text())
        progress = Progress(state["next_episode"], state["rounds_before"], state["wall_time"])
        return progress, Plan.from_dict(state["plan"])

    def elapsed(self) -> float:
        return self.progress.wall_time + (time.monotonic() - self.started)

    # ------------------------------------------------------------- children
    def _spawn(self, role: str) -> None:
        logs = self.out / "logs"
        logs.mkdir(parents=True, exist_ok=True)
        log_path = logs / f"{role.replace('/', '-')}.log"
        args = ["env"] if role == "env" else ["agent", "--id", role.split("/")[1]]
        # The secret travels as the path of a file only its owner may read; never on the command line.
        cmd = swarm_command() + args + [
            "--connect", self.hub, "--run", self.run_id, "--secret-file", str(self.secret_file),
            "--state-dir", str(self.out.absolute()), "--join-timeout", str(max(self.cfg.timeout, 60.0)),
        ]
        if self.access.embedded:
            cmd.append("--embedded-hub")
        if self.access.base is not None:
            cmd += ["--zenoh-config", str(self.access.base)]
        with open(log_path, "ab") as log:
            proc = subprocess.Popen(
                cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                start_new_session=True, preexec_fn=die_with_parent(signal.SIGKILL),
                env={**os.environ, "PYTHONUNBUFFERED": "1"},
            )
        old = self.children.get(role)
        self.children[role] = Child(role, proc, log_path, old.restarts + 1 if old else 0)

    def check_children(self) -> None:
        """Raise if any child has exited before the run is over: :class:`ChildLost` if it was
        killed (the run recovers), :class:`SwarmError` if it failed on its own (see its log)."""
        for child in self.children.values():
            code = child.proc.poll()
            if code is not None:
                if code < 0:
                    raise ChildLost(child.role, child.describe_exit())
                raise SwarmError(child.describe_exit())

    def stop_children(self, grace: float = 5.0) -> None:
        """Terminate every child still running; kill what does not go within ``grace`` seconds."""
        for child in self.children.values():
            if child.proc.poll() is None:
                child.proc.terminate()
        deadline = time.monotonic() + grace
        for child in self.children.values():
            try:
                child.proc.wait(timeout=max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                child.proc.kill()
                child.proc.wait()

    def write_run_info(self) -> None:
        """``run.json``: where this run's bus listens and who coordinates it, for tools that join it."""
        info = {"run_id": self.run_id, "hub": self.hub, "coordinator_pid": os.getpid(), "key_prefix": f"swarm/{self.run_id}",
                "embedded_hub": self.access.embedded, "secret_file": str(self.secret_file),
                "zenoh_config": str(self.access.base) if self.access.base else None, "spawn": self.deploy.spawn,
                "join_timeout": self.deploy.join_timeout,
                "cwd": os.getcwd()}  # where relative paths in the Zenoh config (certificates) resolve
        atomic_write(self.out / "run.json", json.dumps(info, indent=2) + "\n")

    # ------------------------------------------------------------------ run
    def run(self, on_episode: Callable[[EpisodeResult], None]) -> None:
        self.write_run_info()
        if not self.resumed:
            self.save_checkpoint()
            self.events("launch", episode=0, round=0, run_id=self.run_id, hub=self.hub, who=requester())
        else:
            self.events("resume", episode=self.first_episode, round=self.progress.rounds_before,
                        run_id=self.run_id, hub=self.hub, who=requester())
        # Children first: this process must not fork once its Zenoh session is open.
        for role in self.local_roles:
            self._spawn(role)
        far = [r for r in self.roles if r not in self.local_roles]
        if far:
            print(f"run {self.run_id} waits for {', '.join(far)} (up to {self.deploy.join_timeout:g} s); on their hosts: "
                  f"{self._join_command(far, f'COPY-OF-{self.secret_file.name}')}", file=sys.stderr, flush=True)
        try:
            with self._open_bus() as bus:
                self.bus = bus
                self._run(bus, on_episode)
        except KeyboardInterrupt:
            self.events("interrupted", episode=self.progress.next_episode, round=self.progress.rounds_before)
            raise
        except SwarmError as exc:
            self.events("failed", episode=self.progress.next_episode, round=self.progress.rounds_before, reason=str(exc))
            raise
        finally:
            self.bus = None
            self.stop_children()
            write_stats(self.out, "coordinator", {"recoveries": self.recoveries, "epoch": self.epoch})

    def _open_bus(self) -> Bus:
        """The coordinator's bus: it hosts the hub, or waits (up to the join timeout) for the router."""
        deadline = time.monotonic() + self.deploy.join_timeout
        while True:
            try:
                return self.access.bus("coordinator", lease=self.cfg.liveness, hub=self.access.embedded)
            except zenoh.ZError as exc:
                if self.access.embedded:
                    raise SwarmError(f"cannot open the hub at {self.hub} ({str(exc).splitlines()[0]})") from None
                if time.monotonic() > deadline:
                    raise SwarmError(f"--connect {self.hub}: no router answered within {self.deploy.join_timeout:g} s; "
                                     "start one with `swarm router`") from None
                self.check_children()
                time.sleep(0.5)

    def _run(self, bus: Bus, on_episode) -> None:
        cfg, keys = self.cfg, bus.keys
        bus.subscribe(keys.hello, Hello)
        bus.subscribe(keys.episode, EpisodeData)
        bus.subscribe(keys.report("*"), AgentReport)
        bus.subscribe(keys.failure, Failure)
        bus.serve(keys.command, (Command,), self._on_command)
        bus.serve(keys.join, (Join,), self._on_join)
        bus.announce()
        try:
            self._await_hellos(bus, self.roles)
        except (ChildLost, BusTimeout) as exc:
            raise SwarmError(str(exc)) from None
        bus.watch(*self.roles)
        release = self._next_release()
        while release is not None:
            try:
                bus.send(keys.control, release)
                self._collect(bus, release, on_episode)
                release = self._next_release()
            except ChildLost as lost:
                self._recover(bus, lost, release)
                release = release.model_copy(update={"epoch": self.epoch})
            except RunStopped as stopped:
                if stopped.role in self.roles and not stopped.failed:
                    self._recover(bus, self._lost(stopped.role), release)
                    release = release.model_copy(update={"epoch": self.epoch})
                else:
                    raise SwarmError(f"{stopped}; see {self.out / 'logs'}") from None
            except BusTimeout as exc:
                self._raise_if_child_lost()
                raise SwarmError(f"{exc}; a process stopped answering (see {self.out / 'logs'})") from None
            except BaseException:
                bus.send(keys.control, Control(command="stop", reason="coordinator stopped"))
                raise
        bus.unwatch()
        bus.send(keys.control, Control(command="finish"))
        self._await_exit()
        self.events("finish", episode=cfg.episodes, round=self.progress.rounds_before)

    def _lost(self, role: str) -> ChildLost:
        """Why ``role`` left the bus: its exit if it has died (given a moment), else a freeze."""
        if role not in self.children:
            who = self.members.get(role, {})
            return ChildLost(role, f"{role_name(role)} (pid {who.get('pid')} on {who.get('host')}) left the bus")
        child = self.children[role]
        try:
            child.proc.wait(timeout=0.5)
            return ChildLost(role, child.describe_exit())
        except subprocess.TimeoutExpired:
            return ChildLost(role, f"{role_name(role)} (pid {child.proc.pid}) stopped answering "
                                   f"(no liveliness for {self.cfg.liveness:g} s); killed it")

    def _raise_if_child_lost(self) -> None:
        try:
            self.check_children()
        except ChildLost as lost:
            raise SwarmError(str(lost)) from None

    def _await_hellos(self, bus: Bus, waiting: list[str]) -> None:
        """Wait for the hello of every role in ``waiting``, admitting them through ``join`` meanwhile."""
        with self.lock:
            self.expecting = set(waiting)
        remote = [r for r in waiting if r not in self.children]
        timeout = max(self.cfg.timeout, 60.0) if not remote else max(self.deploy.join_timeout, self.cfg.timeout)
        got: set[str] = set()

        def key(m: Message) -> str:
            role = "env" if m.role == "env" else f"agent/{m.agent}"
            got.add(role)
            with self.lock:
                self.expecting.discard(role)
            return role

        try:
            bus.gather(lambda m: isinstance(m, Hello) and m.epoch == self.epoch, key, waiting, timeout,
                       f"hello in epoch {self.epoch}", self.check_children)
        except BusTimeout:
            missing = [r for r in waiting if r not in got]
            far = [r for r in missing if r not in self.children]
            hint = f"; start each on its host: {self._join_command(far, 'FILE')}" if far else ""
            raise BusTimeout(f"no hello from {', '.join(missing)} within {timeout:g} s{hint}") from None
        finally:
            with self.lock:
                self.expecting = set()

    def _join_command(self, roles: list[str], secret_file: str) -> str:
        """The command that starts ``roles`` on another host, for messages."""
        what = "env" if roles == ["env"] else "agent --id I"
        return f"swarm {what} --connect {self.hub} --run {self.run_id} --secret-file {secret_file}"

    def _next_release(self) -> Release | None:
        """Apply the changes due at the next episode, checkpoint, and build its release."""
        with self.lock:
            e = self.progress.next_episode
            if e >= self.cfg.episodes:
                return None
            if e > self.first_episode or self.first_episode == 0:
                for change in self.plan.advance(e):
                    self.events("applied", episode=e, round=self.progress.rounds_before, change=_describe(change))
            self.save_checkpoint()
            self.released = e
            topo = self.plan.topology
            return Release(episode=e, epoch=self.epoch, behaviours=list(self.plan.behaviours),
                           topology_name=topo.name, edges=list(topo.edges))

    def _collect(self, bus: Bus, release: Release, on_episode) -> None:
        cfg, e = self.cfg, release.episode
        data = bus.take(lambda m: isinstance(m, EpisodeData) and m.episode == e, cfg.timeout,
                        f"episode {e} from the environment", self.check_children)
        reports = bus.gather(
            lambda m: isinstance(m, AgentReport) and m.episode == e, lambda m: m.agent,
            range(cfg.agents), cfg.timeout, f"reports of episode {e}", self.check_children,
        )
        self._note_rejections(e, {"coordinator": dict(bus.rejected), "env": data.rejected,
                                  **{f"agent/{i}": reports[i].rejected for i in range(cfg.agents)}})
        result = episode_result(cfg, e, data.positions, data.actions, data.rewards, data.terminated,
                                release.topology_name, [reports[i] for i in range(cfg.agents)])
        on_episode(result)
        with self.lock:
            self.progress.next_episode = e + 1
            self.progress.rounds_before += reports[0].consensus_rounds
            self.progress.last_team_reward = float(np.mean([r["reward"] for r in result.rows]))

    # ------------------------------------------------------------- recovery
    def _recover(self, bus: Bus, lost: ChildLost, release: Release) -> None:
        """Kill the lost child, rewind everyone to the start of the episode, restart it, rejoin."""
        e = release.episode
        self.recoveries += 1
        self.events("fault", episode=e, round=self.progress.rounds_before, process=lost.role, reason=str(lost))
        if self.recoveries > MAX_RECOVERIES:
            raise SwarmError(f"{lost} — giving up after {MAX_RECOVERIES} recoveries")
        child = self.children.get(lost.role)
        if child is not None:
            if child.proc.poll() is None:
                child.proc.kill()
            child.proc.wait()
        bus.unwatch(lost.role)
        bus.wait_gone(lost.role, self.cfg.liveness * 3 + 5)
        with self.lock:
            self.epoch += 1
            bus.epoch = self.epoch
            self.join_episode = e
        bus.send(bus.keys.control, Control(command="rewind", episode=e, epoch=self.epoch, restarted=lost.role))
        if lost.role in self.children:
            self._spawn(lost.role)
        try:
            self._await_hellos(bus, [lost.role])
        except (ChildLost, RunStopped, BusTimeout, SwarmError) as again:
            hint = ""
            if isinstance(again, RunStopped) and again.role in self.roles and not self.access.embedded:
                hint = f" (two processes left the bus together: is the router at {self.hub} still up?)"
            raise SwarmError(f"recovery from '{lost}' failed: {again}{hint}") from None
        bus.watch(lost.role)
        self.events("recovery", episode=e, round=self.progress.rounds_before, process=lost.role,
                    pid=self._process_status(lost.role)["pid"], epoch=self.epoch, replayed_episode=e)

    def _await_exit(self, timeout: float = 30.0) -> None:
        deadline = time.monotonic() + timeout
        for child in self.children.values():
            try:
                child.proc.wait(timeout=max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                raise SwarmError(f"{role_name(child.role)} (pid {child.proc.pid}) did not exit after the last episode") from None
            if child.proc.returncode != 0:  # all results are in: record it, the run stands
                self.events("fault", episode=self.cfg.episodes, round=self.progress.rounds_before,
                            process=child.role, reason=f"after the last episode: {child.describe_exit()}")
        # Processes elsewhere: stay on the bus until they have left it, so they all get the finish.
        for role in (r for r in self.roles if r not in self.children and self.bus is not None):
            try:
                self.bus.wait_gone(role, max(deadline - time.monotonic(), 0.1))
            except BusTimeout:
                self.events("fault", episode=self.cfg.episodes, round=self.progress.rounds_before,
                            process=role, reason="still on the bus after the last episode")

    # ------------------------------------------------------------- commands
    def _on_command(self, command: Message, envelope: dict) -> Reply | None:
        """Answer ``swarm status`` / ``inject`` / ``topology apply`` (runs on Zenoh's thread).

        A command's sequence number is its sender's clock: one outside the window is a replay."""
        assert isinstance(command, Command) and self.bus is not None
        if abs(time.time_ns() - envelope["seq"]) > COMMAND_WINDOW_NS:
            self.bus.rejected["replay"] += 1
            return None
        try:
            data = self._status() if command.op == "status" else self._schedule(command)
            return Reply(ok=True, data=data)
        except (ValueError, TopologyError) as exc:
            return Reply(ok=False, error=str(exc))

    def _on_join(self, join: Message, envelope: dict) -> Reply:
        """Admit a process that asks for a place in the run (runs on Zenoh's thread)."""
        assert isinstance(join, Join) and self.bus is not None
        role = envelope["from"]
        if role not in self.roles:
            return Reply(ok=False, error=f"{role}: this run has env and agent/0..agent/{self.cfg.agents - 1}",
                         data={"retry": False})
        with self.lock:
            if role not in self.expecting or self.bus.is_alive(role):
                where = self.members.get(role)
                taken = f" (pid {where['pid']} on {where['host']} has it)" if where and self.bus.is_alive(role) else ""
                return Reply(ok=False, error=f"{role} is not awaited now{taken}", data={"retry": True})
            joins = self.members.get(role, {}).get("joins", 0) + 1
            self.members[role] = {"pid": join.pid, "host": join.host, "joins": joins}
            data = {"config": self.config_data, "epoch": self.epoch, "first_episode": self.join_episode}
        self.events("join", episode=self.join_episode, round=self.progress.rounds_before, process=role,
                    pid=join.pid, host=join.host, epoch=data["epoch"])
        return Reply(ok=True, data=data)

    def _note_rejections(self, e: int, counts: dict[str, dict]) -> None:
        """Log, once per change, the frames each process has dropped (forged, malformed, replayed)."""
        for role, now in counts.items():
            now = {k: v for k, v in now.items() if v}
            if now and now != self.reported.get(role):
                self.reported[role] = now
                self.events("rejected", episode=e, round=self.progress.rounds_before, process=role, frames=now)

    def _status(self) -> dict:
        with self.lock:
            p = self.progress
            return {
                "run_id": self.run_id,
                "episode": self.released,
                "completed": p.next_episode,
                "episodes": self.cfg.episodes,
                "round": p.rounds_before,
                "team_reward": p.last_team_reward,
                "epoch": self.epoch,
                "elapsed_seconds": self.elapsed(),
                "behaviours": list(self.plan.behaviours),
                "topology": {**self.plan.topology.to_dict(), "version": self.plan.version},
                "pending": [_describe(c) for c in self.plan.pending],
                "processes": {role: self._process_status(role) for role in self.roles},
                "rejected": {role: counts for role, counts in
                             {**self.reported, "coordinator": dict(self.bus.rejected) if self.bus else {}}.items() if counts},
            }

    def _process_status(self, role: str) -> dict:
        alive = self.bus.is_alive(role) if self.bus else False
        child = self.children.get(role)
        if child is not None:
            return {"pid": child.proc.pid, "host": socket.gethostname(), "local": True,
                    "running": child.proc.poll() is None, "restarts": child.restarts, "alive_on_bus": alive}
        member = self.members.get(role, {})
        return {"pid": member.get("pid"), "host": member.get("host"), "local": False, "running": alive,
                "restarts": max(member.get("joins", 1) - 1, 0), "alive_on_bus": alive}

    def _schedule(self, command: Command) -> dict:
        cfg = self.cfg
        with self.lock:
            earliest = self.released + 1  # changes never reach into an episode already released
            at = earliest if command.at_episode is None else command.at_episode
            if at < earliest:
                raise ValueError(f"--at-episode {at}: episode {at} has already started; the earliest is {earliest}")
            if at >= cfg.episodes:
                raise ValueError(f"--at-episode {at}: the run has episodes 0..{cfg.episodes - 1}")
            if command.op == "inject":
                if command.agent is None or not 0 <= command.agent < cfg.agents:
                    raise ValueError(f"--agent {command.agent}: ids are 0..{cfg.agents - 1}")
                change = Change(episode=at, agent=command.agent, behaviour=command.behaviour)
            else:
                change = Change(episode=at, topology=InlineTopology(
                    name=command.topology_name or "applied", agents=cfg.agents, edges=[list(e) for e in command.edges]))
            change = self.plan.schedule(change, cfg.agents)
            self.save_checkpoint()
            # The episode's first consensus round: two rounds per episode on the episode schedule;
            # on the step schedule it depends on episode lengths to come (the event log has it).
            round_ = 2 * at if cfg.learning.schedule == "episode" else None
            self.events(command.op, episode=at, round=round_, change=_describe(change), who=command.requester)
            return {"episode": at, "round": round_, "change": _describe(change)}


def _describe(change: Change) -> dict:
    if change.topology is None:
        return {"agent": change.agent, "behaviour": change.behaviour}
    topo = change.topology
    assert isinstance(topo, InlineTopology)
    return {"topology": topo.name, "edges": topo.edges}
