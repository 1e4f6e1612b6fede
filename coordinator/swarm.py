"""The swarm runner: the coordinator's side of ``swarm run --transport zenoh`` and ``swarm resume``.

It opens the hub endpoint (or connects to a router), launches the environment process and one
process per agent as fresh programs (``swarm env ...``, ``swarm agent --id I ...``; never a fork
of this process) unless they run elsewhere (``--spawn``), admits each of them through its
``join`` queryable, waits until all have said hello, releases the episodes one by one and
collects each over the bus.

Between episodes it applies the changes in force (scheduled in the config, or injected at
runtime through its ``command`` queryable, :mod:`coordinator.commands`), checkpoints its own
progress, and, when a child dies or freezes, kills it, rewinds every other process to the
checkpoint at the start of the interrupted episode, restarts the child from its checkpoint and
replays the episode.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zenoh

from consensus_swarm.agent import sharing
from consensus_swarm.agent.behaviours import KINDS
from consensus_swarm.config import RunConfig
from consensus_swarm.config.deployment import STAR_ABOVE, Deployment
from consensus_swarm.config.plan import Plan
from consensus_swarm.coordinator.children import Child, ChildLost, SwarmError, child_env, launch, stop, swarm_command
from consensus_swarm.coordinator.commands import CommandHandling, describe, requester
from consensus_swarm.coordinator.outputs import EventLog
from consensus_swarm.coordinator.recovery import Recovery
from consensus_swarm.coordinator.results import EpisodeResult, after_episode, episode_result
from consensus_swarm.environment.registry import measures_of, spaces_of
from consensus_swarm.protocol.auth import Credentials, SecretError, load_secret, new_secret
from consensus_swarm.protocol.bus import Bus, BusAccess, BusTimeout, RunStopped, free_port
from consensus_swarm.protocol.messages import (
    AgentReport,
    Command,
    Control,
    EpisodeData,
    Hello,
    Join,
    Message,
    Phase,
    ProtocolError,
    Release,
)
from consensus_swarm.runtime import checkpoint, roles
from consensus_swarm.runtime.files import atomic_write
from consensus_swarm.runtime.forkserver import ForkServer, ForkServerGone, discard_prestarted
from consensus_swarm.runtime.lifecycle import become_subreaper, start_ticks
from consensus_swarm.runtime.stats import write_stats
from consensus_swarm.runtime.waits import Deadline

FAILURE_REPORT_SECONDS = 3.0  # how long a child that exited with an error is given to say why


@dataclass
class Progress:
    """Where the run is; the coordinator's checkpoint at every episode boundary."""

    next_episode: int = 0  # the first episode not yet collected
    rounds_before: int = 0  # consensus rounds of all episodes before ``next_episode``
    wall_time: float = 0.0  # seconds run before this coordinator started
    last_team_reward: float | None = None



class SwarmRunner(CommandHandling, Recovery):
    def __init__(self, cfg: RunConfig, out: Path, *, resume: bool = False, deployment: Deployment | None = None) -> None:
        self.cfg = cfg
        self.out = Path(out)
        self.deploy = d = deployment or Deployment()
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
        self.master = secret  # only this process holds it; every other gets its own role's credentials
        star = d.links == "star" or (d.links == "auto" and cfg.agents > STAR_ABOVE)
        self.access = BusAccess(self.credentials(roles.COORDINATOR), self.hub, embedded=d.connect is None,
                                base=Path(d.zenoh_config).absolute() if d.zenoh_config else None, star=star)
        self.credentials_dir = (self.out / "credentials").absolute()
        self.children: dict[str, Child] = {}
        self.fork_server: ForkServer | None = None
        self.roles = roles.roles_of_run(cfg.agents)
        self.local_roles = {"all": self.roles, "env": [roles.ENV], "none": []}[d.spawn]
        self.members: dict[str, dict] = {}  # role -> pid and host of the process admitted last, and its joins
        self.expecting: set[str] = set(self.roles)  # roles the join queryable admits now
        self.greeted: set[str] = set()  # roles whose hello of the current epoch has come
        self.config_data = cfg.resolved().model_dump(mode="json")
        self.reported: dict[str, dict] = {}  # role -> frames it dropped, by reason, as last reported
        self.events = EventLog(self.out / "events.jsonl")
        self.lock = threading.Lock()
        self.epoch = 0
        self.recoveries = 0
        self.faults_at: dict[int, int] = {}  # episode -> faults while it was played
        self.started = time.monotonic()
        self.resumed = resume
        self.suspected: set[int] = set()  # agents a cooperative agent has suspected (swarm status shows them)
        self.phases: dict[int, Phase] = {}  # agent -> what it said it is doing last (swarm status shows it)
        self.env_done = -1  # the last episode whose record came from the environment
        if resume:
            self.progress, self.plan = self._load_checkpoint()
        else:
            self.progress, self.plan = Progress(), Plan.from_config(cfg)
        self.first_episode = self.progress.next_episode
        self.join_episode = self.first_episode  # where a process admitted now starts
        self.released = self.first_episode - 1  # the last episode released
        self.bus: Bus | None = None
        self.spaces = spaces_of(cfg)
        self.shapes = cfg.learner_kind().published(cfg, self.spaces)
        if "actor" in sharing.networks(cfg.share):  # (agents of one actor shape: the config refuses others)
            self.shapes |= {f"actor/{k}": v for k, v in cfg.learner_kind().actor_tensors(cfg, self.spaces).items()}
        self.measure_names = [m.name for m in measures_of(cfg)]

    # ---------------------------------------------------------- credentials
    def credentials(self, role: str) -> Credentials:
        return Credentials.issue(self.master, self.run_id, role, self.cfg.agents)

    def credentials_file(self, role: str) -> Path:
        return self.credentials_dir / f"{roles.file_name(role)}.cred"

    def write_credentials(self) -> None:
        """``OUT/credentials/<role>.cred`` (mode 0600, in a directory of mode 0700) for every role
        of the run and for the operator: local children are started with theirs, remote ones get a
        copy of theirs, ``swarm status`` and the other operator commands use ``operator.cred``."""
        self.credentials_dir.mkdir(mode=0o700, exist_ok=True)
        os.chmod(self.credentials_dir, 0o700)
        for role in [*self.roles, roles.OPERATOR]:
            try:
                self.credentials(role).write(self.credentials_file(role), overwrite=True)
            except SecretError as exc:
                raise SwarmError(str(exc)) from None

    # ----------------------------------------------------------- checkpoint
    def _checkpoint_text(self) -> str:
        p = self.progress
        return json.dumps({
            "next_episode": p.next_episode, "rounds_before": p.rounds_before,
            "wall_time": p.wall_time + (time.monotonic() - self.started), "plan": self.plan.to_dict(),
            "suspected": sorted(self.suspected),
        })

    def save_checkpoint(self) -> None:
        """The coordinator's state at the start of ``next_episode`` (after its changes applied)."""
        text = self._checkpoint_text()
        checkpoint.save(self.out, roles.COORDINATOR, self.progress.next_episode, "json", lambda p: p.write_text(text))

    def _load_checkpoint(self) -> tuple[Progress, Plan]:
        episodes = checkpoint.episodes(self.out, roles.COORDINATOR, "json")
        if not episodes:
            raise SwarmError(f"{self.out}: no coordinator checkpoint to resume from")
        path = checkpoint.path_for(self.out, roles.COORDINATOR, episodes[-1], "json")
        try:
            state = json.loads(path.read_text())
            progress = Progress(int(state["next_episode"]), int(state["rounds_before"]), float(state["wall_time"]))
            self.suspected = {int(i) for i in state.get("suspected", [])}
            return progress, Plan.from_dict(state["plan"])
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            raise SwarmError(f"{path}: not a readable coordinator checkpoint ({type(exc).__name__}: {exc}); "
                             "the run cannot be resumed from it") from None

    # ------------------------------------------------------------- checks
    def _check_episode(self, m: Message) -> None:
        """Refuse episode data that is not one episode of this run's agents (on Zenoh's thread)."""
        assert isinstance(m, EpisodeData)
        n, steps = self.cfg.agents, len(m.actions)
        action = (self.spaces.actions,) if self.spaces.continuous else ()  # (Box actions under ppo: a vector per agent)
        if not (1 <= steps <= self.cfg.steps and m.positions.shape[:2] == (steps + 1, n)
                and m.actions.shape == (steps, n, *action) and m.rewards.shape == (steps, n)):
            raise ProtocolError(f"episode {m.episode}: arrays of shapes {list(m.positions.shape)}, {list(m.actions.shape)}, "
                                f"{list(m.rewards.shape)} are not one episode of {n} agents")
        if sorted(m.measures) != sorted(self.measure_names) or any(len(v) != n for v in m.measures.values()):
            raise ProtocolError(f"episode {m.episode}: measures {sorted(m.measures)} are not the world's "
                                f"{sorted(self.measure_names)}, a value per agent")

    def _on_phase(self, m: Message) -> None:
        assert isinstance(m, Phase)
        if 0 <= m.agent < self.cfg.agents:
            with self.lock:
                self.phases[m.agent] = m

    def _check_report(self, m: Message) -> None:
        """Refuse a report with an unknown behaviour or parameters that are not the shared networks."""
        if not isinstance(m, AgentReport):
            return
        if m.behaviour not in KINDS or m.predicted_rewards.ndim != 1 or len(m.predicted_rewards) > self.cfg.steps:
            raise ProtocolError(f"report of agent {m.agent}: behaviour {m.behaviour!r} or predictions of shape "
                                f"{list(m.predicted_rewards.shape)}")
        shapes = {k: v.shape for k, v in m.published.items()}
        if {k: v.shape for k, v in m.params.items()} != self.shapes or any(self.shapes.get(k) != v for k, v in shapes.items()):
            raise ProtocolError(f"report of agent {m.agent}: parameters that are not the shared networks of this run")

    def elapsed(self) -> float:
        return self.progress.wall_time + (time.monotonic() - self.started)

    # ------------------------------------------------------------- children
    def _spawn(self, role: str) -> None:
        log_path = self.out / "logs" / f"{roles.file_name(role)}.log"
        args = ["env"] if role == roles.ENV else ["agent", "--id", str(roles.agent_id(role))]
        # Its credentials travel as the path of a file only their owner may read, never on the command line.
        argv = args + [
            "--connect", self.hub, "--run", self.run_id, "--credentials", str(self.credentials_file(role)),
            "--state-dir", str(self.out.absolute()), "--join-timeout", str(max(self.cfg.timeout, 60.0)),
        ]
        if self.access.embedded:
            argv.append("--embedded-hub")
            if self.access.star:
                argv.append("--star")
        if self.access.base is not None:
            argv += ["--zenoh-config", str(self.access.base)]
        proc = self._start(argv, log_path)
        old = self.children.get(role)
        self.children[role] = Child(role, proc, log_path, old.restarts + 1 if old else 0)

    def _start(self, argv: list[str], log_path: Path):
        """Start ``swarm ARGV``: forked by the fork server if there is one, else as a fresh program."""
        if self.fork_server is not None:
            try:
                return self.fork_server.start(argv, log_path)
            except ForkServerGone as exc:
                print(f"warning: {exc}; starting the run's processes as fresh programs from now on", file=sys.stderr, flush=True)
                self.events("warning", episode=self.progress.next_episode, round=self.progress.rounds_before,
                            reason=f"fork server: {exc}")
                self.fork_server = None
        return launch(swarm_command() + argv, log_path)

    def check_children(self) -> None:
        """Raise if any child has exited before the run is over: :class:`ChildLost` if it was
        killed (the run recovers), :class:`SwarmError` if it failed on its own (see its log)."""
        for child in self.children.values():
            code = child.proc.poll()
            if code is not None:
                if code < 0:
                    raise ChildLost(child.role, child.describe_exit())
                if self.bus is not None:  # a child that fails says why before it exits: let that report speak
                    try:  # (a few seconds: on a loaded machine its last frame can trail its exit)
                        self.bus.take(
                            lambda m: False, FAILURE_REPORT_SECONDS, f"the failure report of {roles.describe(child.role)}"
                        )
                    except BusTimeout:
                        pass
                raise SwarmError(child.describe_exit())

    def stop_children(self, grace: float = 5.0) -> None:
        """Terminate every child still running; kill what does not go within ``grace`` seconds."""
        stop([c.proc for c in self.children.values()], grace)

    def write_run_info(self) -> None:
        """``run.json``: where this run's bus listens and who coordinates it, for tools that join it."""
        info = {
            "run_id": self.run_id,
            "hub": self.hub,
            "coordinator_pid": os.getpid(),
            "coordinator_started": start_ticks(),
            "key_prefix": f"swarm/{self.run_id}",
            "embedded_hub": self.access.embedded,
            "links": "star" if self.access.star else "mesh",
            "secret_file": str(self.secret_file),
            "operator_credentials": str(self.credentials_file(roles.OPERATOR)),
            "zenoh_config": str(self.access.base) if self.access.base else None,
            "spawn": self.deploy.spawn,
            "fork_server": self.deploy.fork_server,
            "join_timeout": self.deploy.join_timeout,
            "cwd": os.getcwd(),
        }  # where relative paths in the Zenoh config (certificates) resolve
        atomic_write(self.out / "run.json", json.dumps(info, indent=2) + "\n")

    # ------------------------------------------------------------------ run
    def run(self, on_episode: Callable[[EpisodeResult], None]) -> None:
        self.write_credentials()
        self.write_run_info()
        if not self.resumed:
            self.save_checkpoint()
            self.events("launch", episode=0, round=0, run_id=self.run_id, hub=self.hub, who=requester())
            if (warning := self.cfg.trim_warning()) is not None:
                self.events("warning", episode=0, round=0, reason=warning)
        else:
            self.events("resume", episode=self.first_episode, round=self.progress.rounds_before,
                        run_id=self.run_id, hub=self.hub, who=requester())
        # Children first (they start while the bus opens), from the fork server: a process that opens
        # no Zenoh session, so forking it is safe while this one holds one. It is the one forked for
        # this process before its command began (a study's run: runtime.forkserver.prestart), else a
        # fresh program.
        if self.deploy.fork_server and self.local_roles and become_subreaper():
            argv, log = ["fork-server", "--state-dir", str(self.out.absolute())], self.out / "logs" / "fork-server.log"
            self.fork_server = ForkServer.prestarted(log, " ".join(argv)) or ForkServer(swarm_command() + argv, log, child_env())
        else:
            discard_prestarted()
        for role in self.local_roles:
            self._spawn(role)
        far = [r for r in self.roles if r not in self.local_roles]
        if far:
            print(f"run {self.run_id} waits for {', '.join(far)} (up to {self.deploy.join_timeout:g} s); on their hosts: "
                  f"{self._join_command(far)}", file=sys.stderr, flush=True)
        try:
            with self._open_bus() as bus:
                self.bus = bus
                self._run(bus, on_episode)
        except KeyboardInterrupt:
            self.events("interrupted", episode=self.progress.next_episode, round=self.progress.rounds_before)
            raise
        except SwarmError as exc:
            self._failed(str(exc))
            raise
        except OSError as exc:  # the run's own files: a full disk, a directory gone
            why = f"cannot write {exc.filename or self.out}: {exc.strerror or exc}"
            self._failed(why)
            raise SwarmError(why) from None
        finally:
            self.bus = None
            self.stop_children()
            if self.fork_server is not None:
                self.fork_server.close()
            write_stats(self.out, roles.COORDINATOR, {"recoveries": self.recoveries, "epoch": self.epoch})

    def _failed(self, reason: str) -> None:
        try:
            self.events("failed", episode=self.progress.next_episode, round=self.progress.rounds_before, reason=reason)
        except OSError:  # the disk that stopped the run may not take the line either
            pass

    def _open_bus(self) -> Bus:
        """The coordinator's bus: it hosts the hub, or waits (up to the join timeout) for the router."""
        deadline = Deadline(self.deploy.join_timeout)
        while True:
            try:
                return self.access.bus(lease=self.cfg.liveness, hub=self.access.embedded)
            except zenoh.ZError as exc:
                if self.access.embedded:
                    raise SwarmError(f"cannot open the hub at {self.hub} ({str(exc).splitlines()[0]})") from None
                if deadline.expired:
                    raise SwarmError(f"--connect {self.hub}: no router answered within {self.deploy.join_timeout:g} s; "
                                     "start one with `swarm router`") from None
                self.check_children()
                deadline.sleep(0.5)

    def _run(self, bus: Bus, on_episode) -> None:
        cfg, keys = self.cfg, bus.keys
        bus.subscribe(keys.hello)
        bus.subscribe(keys.episode, check=self._check_episode)
        bus.subscribe(keys.report("*"), check=self._check_report)
        bus.handle(Phase, self._on_phase)
        bus.subscribe(keys.failure)
        bus.serve(keys.command, (Command,), self._on_command)
        bus.serve(keys.join, (Join,), self._on_join)
        bus.announce()
        waiting = list(self.roles)
        while waiting:
            try:
                self._await_hellos(bus, waiting)
                waiting = []
            except ChildLost as lost:  # killed while the run gathers its processes: started again
                self._restart_before_start(bus, lost)
                waiting = [r for r in waiting if r not in self.greeted or r == lost.role]
            except BusTimeout as exc:
                raise SwarmError(str(exc)) from None
        bus.watch(*self.roles)
        self.events("ready", episode=self.first_episode, round=self.progress.rounds_before, processes=len(self.roles),
                    seconds=round(time.monotonic() - self.started, 3))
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
            self.greeted.add(role)
            with self.lock:
                self.expecting.discard(role)
            return role

        try:
            bus.gather(lambda m: isinstance(m, Hello) and m.epoch == self.epoch, key, waiting, timeout,
                       f"hello in epoch {self.epoch}", self.check_children)
        except BusTimeout:
            missing = [r for r in waiting if r not in got]
            far = [r for r in missing if r not in self.children]
            hint = f"; start each on its host: {self._join_command(far)}" if far else ""
            raise BusTimeout(f"no hello from {', '.join(missing)} within {timeout:g} s{hint}") from None
        finally:
            with self.lock:
                self.expecting = set()

    def _join_command(self, far: list[str]) -> str:
        """The command that starts ``far`` roles on other hosts, for messages."""
        what, cred = ("env", "env") if far == [roles.ENV] else ("agent --id I", "agent-I")
        return (f"swarm {what} --connect {self.hub} --run {self.run_id} --credentials COPY-OF-{cred}.cred "
                f"(each role's credentials are in {self.credentials_dir})")

    def _next_release(self) -> Release | None:
        """Apply the changes due at the next episode, checkpoint, and build its release."""
        with self.lock:
            e = self.progress.next_episode
            if e >= self.cfg.episodes:
                return None
            if e > self.first_episode or self.first_episode == 0:
                for change in self.plan.advance(e):
                    self.events("applied", episode=e, round=self.progress.rounds_before, change=describe(change))
            self.save_checkpoint()
            self.released = e
            return Release(episode=e, epoch=self.epoch, behaviours=list(self.plan.behaviours),
                           topology_name=self.plan.topology_name, edges=list(self.plan.edges),
                           aggregator=self.plan.aggregator, rollout=self.plan.rollout)

    def _collect(self, bus: Bus, release: Release, on_episode) -> None:
        cfg, e = self.cfg, release.episode
        # An episode may last longer than any one wait (200 steps of 50 agents on the step schedule
        # took over 120 s here): every step of it is bounded by the children's own waits (each
        # fails the run after cfg.timeout), a frozen or hung child by liveliness and its watchdog.
        data = bus.take(lambda m: isinstance(m, EpisodeData) and m.episode == e, cfg.timeout * (cfg.steps + 1),
                        f"episode {e} from the environment", self.check_children)
        with self.lock:
            self.env_done = e
        reports = bus.gather(
            lambda m: isinstance(m, AgentReport) and m.episode == e, lambda m: m.agent,
            range(cfg.agents), cfg.timeout, f"reports of episode {e}", self.check_children,
        )
        self._note_rejections(e, {"coordinator": dict(bus.rejected), "env": data.rejected,
                                  **{f"agent/{i}": reports[i].rejected for i in range(cfg.agents)}})
        ordered = [reports[i] for i in range(cfg.agents)]
        result = episode_result(cfg, e, data.positions, data.actions, data.rewards, data.terminated,
                                release.topology_name, release.aggregator.label, ordered, data.measures,
                                data.scenery)
        on_episode(result)
        with self.lock:
            for event in after_episode(cfg, self.plan, result, ordered):
                self.events(event.pop("event"), round=self.progress.rounds_before, **event)
                if event.get("observer") is not None:
                    self.suspected.add(int(event["process"].split("/")[1]))
        with self.lock:
            self.progress.next_episode = e + 1
            self.progress.rounds_before += reports[0].consensus_rounds
            self.progress.last_team_reward = float(np.mean([r["reward"] for r in result.rows]))

    # ------------------------------------------------------------- recovery
    def _await_exit(self, timeout: float = 30.0) -> None:
        deadline = Deadline(timeout)
        for child in self.children.values():
            try:
                child.proc.wait(timeout=max(deadline.remaining, 0.1))
            except subprocess.TimeoutExpired:
                raise SwarmError(
                    f"{roles.describe(child.role)} (pid {child.proc.pid}) did not exit after the last episode"
                ) from None
            if child.proc.returncode != 0:  # all results are in: record it, the run stands
                self.events("fault", episode=self.cfg.episodes, round=self.progress.rounds_before,
                            process=child.role, reason=f"after the last episode: {child.describe_exit()}")
        # Processes elsewhere: stay on the bus until they have left it, so they all get the finish.
        for role in (r for r in self.roles if r not in self.children and self.bus is not None):
            try:
                self.bus.wait_gone(role, max(deadline.remaining, 0.1))
            except BusTimeout:
                self.events("fault", episode=self.cfg.episodes, round=self.progress.rounds_before,
                            process=role, reason="still on the bus after the last episode")
