"""Talking to a running coordinator: ``swarm status``, ``swarm inject``, ``swarm topology apply``.

The run directory's ``run.json`` says where the run's bus listens and where its secret is; the
command travels, sealed with the secret, as a Zenoh query to the coordinator's
``swarm/<run>/command`` queryable and comes back as a sealed reply.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import zenoh

from protocol.auth import SecretError, Sealer, load_secret
from protocol.bus import BusAccess, ask
from protocol.keys import Keys
from protocol.messages import Command


class ControlError(RuntimeError):
    """A command that cannot reach or be carried out by the run; the message is one line."""


def coordinator_alive(pid: int) -> bool:
    """Whether ``pid`` is a live process that looks like a swarm coordinator."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    cmdline = Path(f"/proc/{pid}/cmdline")
    return not cmdline.exists() or b"swarm" in cmdline.read_bytes() or b"coordinator" in cmdline.read_bytes()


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


def send(run_dir: Path, command: Command, timeout: float = 10.0) -> dict:
    """Send ``command`` to the coordinator of the run in ``run_dir``; return its reply's data."""
    info = run_info(run_dir)
    pid = int(info["coordinator_pid"])

    def ended() -> ControlError:
        how = "has finished" if (Path(run_dir) / "summary.json").exists() else "is not running (its coordinator is gone; see `swarm resume`)"
        return ControlError(f"--run {run_dir}: the run {how}")

    if not coordinator_alive(pid):
        raise ended()
    keys = Keys(info["run_id"])
    try:
        secret = load_secret(Path(info.get("secret_file") or Path(run_dir) / "secret"))
    except SecretError as exc:
        raise ControlError(f"--run {run_dir}: {exc}") from None
    base = info.get("zenoh_config")
    access = BusAccess(info["run_id"], secret, info["hub"], embedded=info.get("embedded_hub", True),
                       base=Path(base) if base else None)
    try:
        here = os.getcwd()
        os.chdir(info.get("cwd") or here)  # relative certificate paths resolve as for the coordinator
        try:
            session = access.client()
        finally:
            os.chdir(here)
    except zenoh.ZError as exc:
        if not coordinator_alive(pid):  # it ended while we connected
            raise ended() from None
        raise ControlError(f"--run {run_dir}: cannot reach the run's bus at {info['hub']} ({str(exc).splitlines()[0]})") from None
    with session:
        answer = ask(session, Sealer(secret, info["run_id"], "tool", incarnation=os.getpid()), keys.command, command, timeout)
        if answer is not None:
            if not answer.ok:
                raise ControlError(answer.error)
            return answer.data
    if not coordinator_alive(pid):
        raise ended()
    raise ControlError(f"--run {run_dir}: the coordinator did not answer within {timeout:g} s")
