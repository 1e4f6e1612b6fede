"""The client of a running coordinator: what ``swarm status``, ``swarm inject``, ``swarm topology
apply`` (:mod:`swarm.controlling`, the commands) and the live page's controls send it, and how.

The run directory's ``run.json`` says where the run's bus listens and where the operator's
credentials are (``credentials/operator.cred``); the command travels, sealed with them, as a Zenoh query to the coordinator's
``swarm/<run>/command`` queryable and comes back as a sealed reply.
"""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path
from typing import Optional

import zenoh

from consensus_swarm.protocol.auth import Credentials, Sealer, SecretError
from consensus_swarm.protocol.bus import BusAccess
from consensus_swarm.protocol.defence import Defence
from consensus_swarm.protocol.keys import Keys
from consensus_swarm.protocol.messages import Command
from consensus_swarm.protocol.session import ask
from consensus_swarm.runtime.lifecycle import is_zombie, start_ticks
from consensus_swarm.runtime.waits import wait_until


class ControlError(RuntimeError):
    """A command that cannot reach or be carried out by the run; the message is one line."""


# Opening a session changes the process's working directory for a moment (the run's certificate
# paths are relative to its coordinator's): one thread at a time (``swarm web`` opens them on many).
_CWD = threading.Lock()


def coordinator_alive(info: dict) -> bool:
    """Whether the coordinator ``run.json`` names is still running: its pid is alive and started
    when the run's did (a pid reused by any other process does not count, nor one that has exited
    and was never reaped)."""
    pid = info.get("coordinator_pid")
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    if is_zombie(pid):
        return False
    started = info.get("coordinator_started")
    return started is None or start_ticks(pid) in (None, started)


ENDINGS = ("finish", "failed", "interrupted")


def last_event(run_dir: Path) -> str | None:
    """The kind of the last event in the run's ``events.jsonl`` (None if none can be read); reads
    the file's last 64 KiB only (an event is a line of well under that), so it is cheap to ask often."""
    try:
        with open(Path(run_dir) / "events.jsonl", "rb") as f:
            f.seek(max(f.seek(0, os.SEEK_END) - 65536, 0))
            lines = f.read().decode(errors="replace").strip().splitlines()
        return json.loads(lines[-1]).get("event") if lines else None
    except (OSError, ValueError, AttributeError):
        return None


def run_info(run_dir: Path) -> dict:
    """``run.json`` of a swarm run directory, with one-line errors for the wrong directory."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ControlError(f"--run {run_dir}: no such directory")
    path = run_dir / "run.json"
    if not path.exists():
        raise ControlError(f"--run {run_dir}: not a swarm run directory (no run.json; inproc runs cannot be controlled)")
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ControlError(f"--run {run_dir}: unreadable run.json ({exc})") from None


def operator_credentials(run_dir: Path, info: dict, path: Path | None = None) -> Credentials:
    """The operator's credentials for the run in ``run_dir``: ``path``, else those its coordinator wrote."""
    path = Path(path or info.get("operator_credentials") or Path(run_dir) / "credentials" / "operator.cred")
    try:
        creds = Credentials.load(path)
    except SecretError as exc:
        raise ControlError(f"--run {run_dir}: {exc}") from None
    if creds.role != "operator" or creds.run_id != info.get("run_id"):
        raise ControlError(f"--run {run_dir}: {path} holds the credentials of {creds.role} in run {creds.run_id}, "
                           f"not of the operator of run {info.get('run_id')}; issue them with `swarm credentials issue --role "
                           "operator`")
    return creds


class Connection:
    """An operator's open session with the coordinator of the run in ``run_dir`` (with the
    credentials in ``credentials``, else the run's ``credentials/operator.cred``), for a client that
    asks many times (``swarm web``); :func:`send` opens one for a single command.
    Raises :class:`ControlError` when the run cannot be reached."""

    def __init__(self, run_dir: Path, credentials: Path | None = None) -> None:
        self.run_dir = run_dir
        self.info = info = run_info(run_dir)
        if not coordinator_alive(info):
            raise self.ended()
        keys = Keys(info["run_id"])
        self.key = keys.command
        self.creds = creds = operator_credentials(run_dir, info, credentials)
        base = info.get("zenoh_config")
        access = BusAccess(creds, info["hub"], embedded=info.get("embedded_hub", True),
                           base=Path(base) if base else None)
        try:
            with _CWD:
                here = os.getcwd()
                os.chdir(info.get("cwd") or here)  # relative certificate paths resolve as for the coordinator
                try:
                    self.session = access.client()
                finally:
                    os.chdir(here)
        except zenoh.ZError as exc:  # it may be ending while we connect
            if self._ending():
                raise self.ended() from None
            raise ControlError(
                f"--run {run_dir}: cannot reach the run's bus at {info['hub']} ({str(exc).splitlines()[0]})"
            ) from None
        self._new_sealer()
        self._asking = threading.Lock()

    # A command's sequence number is its sender's clock when its sealer was made, counted up by one per
    # command; the coordinator takes it within COMMAND_WINDOW_NS of its own clock. A session kept open
    # for long (swarm web's) seals with a sealer of its own renewed well within that window.
    SEALER_LIFE = 20.0  # seconds

    def _new_sealer(self) -> None:
        self.sealer = Sealer(self.creds, incarnation=time.time_ns())
        self._sealed_since = time.monotonic()

    def _ending(self) -> bool:
        """Whether the run has ended or is ending: its bus closes after it has logged the end of the
        run, and its coordinator is gone within moments."""
        return last_event(self.run_dir) in ENDINGS or wait_until(lambda: not coordinator_alive(self.info), 2.0)

    def ended(self) -> ControlError:
        done = (Path(self.run_dir) / "summary.json").exists() or last_event(self.run_dir) == "finish"
        how = "has finished" if done else "is not running (its coordinator is gone; see `swarm resume`)"
        return ControlError(f"--run {self.run_dir}: the run {how}")

    def ask(self, command: Command, timeout: float = 10.0) -> dict:
        """Send ``command`` to the coordinator; return its reply's data."""
        with self._asking:  # one command at a time: the coordinator takes a sender's numbers in order only
            return self._ask(command, timeout)

    def _ask(self, command: Command, timeout: float) -> dict:
        start = time.monotonic()
        if start - self._sealed_since > self.SEALER_LIFE:
            self._new_sealer()
        try:
            answer = ask(self.session, self.sealer, self.key, command, timeout)
        except zenoh.ZError as exc:  # it may have ended while we asked
            if self._ending():
                raise self.ended() from None
            why = (str(exc).splitlines() or [type(exc).__name__])[0]
            raise ControlError(f"--run {self.run_dir}: the query to the coordinator failed ({why})") from None
        if answer is not None:
            if not answer.ok:
                raise ControlError(answer.error)
            return answer.data
        # It may have ended while we asked: it stops answering once it has logged the end of the run,
        # and then takes a moment to see its processes out.
        if last_event(self.run_dir) in ENDINGS or not coordinator_alive(self.info):
            raise self.ended()
        if time.monotonic() - start < 0.9 * timeout:  # the query ended early: the coordinator took it and sent nothing
            raise ControlError(f"--run {self.run_dir}: the coordinator took the command and sent no answer (its standard "
                               "error says why)")
        raise ControlError(f"--run {self.run_dir}: the coordinator did not answer within {timeout:g} s")

    def close(self) -> None:
        self.session.close()

    def __enter__(self) -> "Connection":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def send(run_dir: Path, command: Command, timeout: float = 10.0, credentials: Path | None = None) -> dict:
    """Send ``command`` to the coordinator of the run in ``run_dir`` as its operator (with the
    credentials in ``credentials``, else the run's ``credentials/operator.cred``); return its reply's data."""
    with Connection(run_dir, credentials) as connection:
        return connection.ask(command, timeout)


# The control commands as functions: the CLI's commands (swarm/controlling.py) and the web page
# (webview/server.py) call these, so both refuse the same input with the same line and say the
# same thing when it is done.

# A bad value of swarm defend is named by its option, as swarm/controlling.py's DEFEND_FLAGS makes them.
DEFEND_OPTIONS = {name: "--" + name.replace("_", "-") for name in Defence.model_fields}


class Refused(Exception):
    """A control command refused: its one-line message, as the CLI prints it after ``error: ``."""


def _ask(run_dir: Path, command, credentials: Optional[Path] = None, connection: Optional[Connection] = None) -> dict:
    """The command's answer, over ``connection`` (a session kept open, as swarm web keeps one) or a
    session of its own."""
    try:
        if connection is not None:
            return connection.ask(command)
        return send(run_dir, command, credentials=credentials)
    except ControlError as exc:
        raise Refused(str(exc)) from None


def _takes_effect(data: dict) -> str:
    return "its first consensus round" if data["round"] is None else f"consensus round {data['round']}"


def inject_behaviour(run: Path, agent_id: int, behaviour: str, at_episode: Optional[int] = None,
                     credentials: Optional[Path] = None, connection: Optional[Connection] = None) -> str:
    """``swarm inject``: the line it prints; raises :class:`Refused`."""
    from consensus_swarm.agent.behaviours import canonical
    from consensus_swarm.coordinator.commands import requester

    try:
        behaviour = canonical(behaviour)
    except ValueError as exc:
        raise Refused(f"--behaviour: {exc}") from None
    data = _ask(run, Command(op="inject", agent=agent_id, behaviour=behaviour, at_episode=at_episode, requester=requester()),
                credentials, connection)
    return f"agent {agent_id} becomes {behaviour} at episode {data['episode']} ({_takes_effect(data)})"


def change_aggregator(run: Path, aggregator: str | None, trim: Optional[int] = None, clip: Optional[float] = None,
                      at_episode: Optional[int] = None, credentials: Optional[Path] = None,
                      connection: Optional[Connection] = None) -> str:
    """``swarm defend``: the line it prints; raises :class:`Refused`. The values are checked by
    the command message, whose fields are :class:`protocol.defence.Defence`'s, and a bad one is
    named by its option of ``swarm defend`` (:data:`DEFEND_OPTIONS`)."""
    from pydantic import ValidationError

    from consensus_swarm.config import describe_validation_error
    from consensus_swarm.coordinator.commands import requester

    if aggregator is None:
        raise Refused("Missing option '--aggregator'")
    try:
        command = Command(op="defend", aggregator=aggregator, trim=trim, clip=clip, at_episode=at_episode,
                          requester=requester())
    except ValidationError as exc:
        raise Refused(describe_validation_error(exc, DEFEND_OPTIONS)[1]) from None
    data = _ask(run, command, credentials, connection)
    return f"aggregator {aggregator} takes effect at episode {data['episode']} ({_takes_effect(data)})"


def switch_rollout(run: Path, mode: str, at_episode: Optional[int] = None, credentials: Optional[Path] = None,
                   connection: Optional[Connection] = None) -> str:
    """``swarm rollout``: the line it prints; raises :class:`Refused`."""
    from consensus_swarm.coordinator.commands import requester

    if mode not in ("environment", "lockstep"):
        raise Refused(f"--mode: unknown rollout {mode!r}; choose environment or lockstep")
    data = _ask(run, Command(op="rollout", rollout=mode, at_episode=at_episode, requester=requester()), credentials,
                connection)
    return (f"episodes are played by {'the environment' if mode == 'environment' else 'lockstep'} from episode "
           f"{data['episode']} on")


def apply_topology(run: Path, file: str, at_episode: Optional[int] = None, credentials: Optional[Path] = None,
                   connection: Optional[Connection] = None) -> str:
    """``swarm topology apply``: the line it prints; raises :class:`Refused`."""
    from consensus_swarm.config import ConfigError, load_config_file
    from consensus_swarm.coordinator.commands import requester
    from consensus_swarm.topologies import TopologyError, load_topology

    try:
        run_info(run)
        n_agents = int(load_config_file(run / "config.yaml")["agents"])
        topo = load_topology(file, n_agents)
    except (ControlError, TopologyError, ConfigError, KeyError) as exc:
        raise Refused(str(exc)) from None
    data = _ask(run, Command(op="topology", topology_name=topo.name, edges=list(topo.edges),
                             at_episode=at_episode, requester=requester()), credentials, connection)
    return f"topology {topo.name} takes effect at episode {data['episode']} ({_takes_effect(data)})"
