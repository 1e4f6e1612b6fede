"""The processes of a run that are not its coordinator: ``swarm agent``, ``swarm env``, and the
``swarm router``, ``swarm secret`` and ``swarm credentials issue`` that runs across hosts need."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Optional

import typer

from consensus_swarm.config import ConfigError, RunConfig, check_endpoint
from consensus_swarm.config.deployment import Meeting, build
from consensus_swarm.swarm.app import PARTS_PANEL, app, credentials_app, fail


def _child_main(role: str, body) -> None:
    """Run a child's body; log a failure in its log file and exit non-zero. A process that cannot
    join its run (no router, no coordinator, refused) says why in one ``error:`` line."""
    import logging

    from consensus_swarm.protocol.bus import BusTimeout, RunStopped
    from consensus_swarm.protocol.membership import JoinRefused

    logging.basicConfig(level=logging.INFO, format=f"%(asctime)s {role} %(levelname)s %(message)s")
    try:
        body()
    except KeyboardInterrupt:
        raise typer.Exit(130)
    except (JoinRefused, BusTimeout) as exc:
        fail(str(exc), code=1)
    except RunStopped as exc:
        logging.getLogger("swarm").info("%s", exc)
        raise typer.Exit(3)
    except OSError as exc:  # a full disk, a directory gone: its one line for the coordinator's error (children.py)
        logging.getLogger("swarm").exception("%s failed", role)
        where = f"cannot write {exc.filename}: {exc.strerror}" if exc.filename and exc.strerror else str(exc)
        fail(where.splitlines()[0] if where else type(exc).__name__, code=1)
    except Exception:
        logging.getLogger("swarm").exception("%s failed", role)
        raise typer.Exit(1)


CHILD_OPTIONS = dict(
    connect=typer.Option(..., "--connect", help="the run's router (or the coordinator's hub), e.g. tcp/10.0.0.1:7447"),
    run_id=typer.Option(..., "--run", help="the run id to join (swarm run --run-id, or run.json)"),
    credentials=typer.Option(..., "--credentials", help="this role's credentials in the run (mode 0600; `swarm credentials "
                                                        "issue`, or the coordinator's OUT/credentials/ROLE.cred)"),
    state_dir=typer.Option(None, "--state-dir", help="where this process keeps its checkpoints, stats and log (default: "
                                                     "./swarm-state/RUN)"),
    zenoh_config=typer.Option(None, "--zenoh-config", help="a Zenoh JSON5 config file for the session (TLS, user/password)"),
    join_timeout=typer.Option(300.0, "--join-timeout", help="seconds to wait for the router and the coordinator"),
    embedded_hub=typer.Option(False, "--embedded-hub", hidden=True, help="--connect is the coordinator's own hub (a local run)"),
    star=typer.Option(False, "--star", hidden=True, help="the embedded hub is a router and this process its client (swarm run "
                                                         "--links)"),
)


def _child(role: str, connect: str, run_id: str, credentials: Path, state_dir: Optional[Path], zenoh_config: Optional[Path],
           embedded_hub: bool, star: bool, join_timeout: float, serve) -> None:
    """Check a child's options, then run it: ``serve(access, state_dir, join_timeout, parse)``."""
    from consensus_swarm.protocol.auth import Credentials, SecretError
    from consensus_swarm.protocol.bus import BusAccess

    try:
        build(Meeting, {"connect": connect, "run_id": run_id, "zenoh_config": zenoh_config, "join_timeout": join_timeout},
              {"connect": "--connect", "run_id": "--run", "zenoh_config": "--zenoh-config", "join_timeout": "--join-timeout"})
        creds = Credentials.load(credentials)
    except (ConfigError, SecretError) as exc:
        fail(str(exc))
    if creds.role != role or creds.run_id != run_id:
        fail(f"--credentials {credentials}: the credentials of {creds.role} in run {creds.run_id}, not of {role} in run "
             f"{run_id}; "
             f"issue them with `swarm credentials issue --run {run_id} --role {role}`")
    state_dir = Path(state_dir or Path("swarm-state") / run_id)
    state_dir.mkdir(parents=True, exist_ok=True)
    access = BusAccess(creds, connect, embedded=embedded_hub, base=zenoh_config.absolute() if zenoh_config else None,
                       star=star)
    _child_main(role, lambda: serve(access, state_dir, join_timeout, RunConfig.model_validate))


@app.command("agent", rich_help_panel=PARTS_PANEL)
def agent_cmd(
    agent_id: int = typer.Option(..., "--id", help="0-based agent id"),
    connect: str = CHILD_OPTIONS["connect"],
    run_id: str = CHILD_OPTIONS["run_id"],
    credentials: Path = CHILD_OPTIONS["credentials"],
    state_dir: Optional[Path] = CHILD_OPTIONS["state_dir"],
    zenoh_config: Optional[Path] = CHILD_OPTIONS["zenoh_config"],
    join_timeout: float = CHILD_OPTIONS["join_timeout"],
    embedded_hub: bool = CHILD_OPTIONS["embedded_hub"],
    star: bool = CHILD_OPTIONS["star"],
) -> None:
    """One agent of a swarm run: joins the run (from any host) and learns until it ends."""
    from consensus_swarm.processes.agent import serve

    if agent_id < 0:
        fail(f"--id: {agent_id} is not an agent id (ids are 0-based)")
    _child(f"agent/{agent_id}", connect, run_id, credentials, state_dir, zenoh_config, embedded_hub, star, join_timeout,
           lambda access, d, t, parse: serve(access, agent_id, d, t, parse))


@app.command("env", rich_help_panel=PARTS_PANEL)
def env_cmd(
    connect: str = CHILD_OPTIONS["connect"],
    run_id: str = CHILD_OPTIONS["run_id"],
    credentials: Path = CHILD_OPTIONS["credentials"],
    state_dir: Optional[Path] = CHILD_OPTIONS["state_dir"],
    zenoh_config: Optional[Path] = CHILD_OPTIONS["zenoh_config"],
    join_timeout: float = CHILD_OPTIONS["join_timeout"],
    embedded_hub: bool = CHILD_OPTIONS["embedded_hub"],
    star: bool = CHILD_OPTIONS["star"],
) -> None:
    """The environment of a swarm run: joins the run (from any host) and serves the run's world until it ends."""
    from consensus_swarm.processes.environment import serve

    _child("env", connect, run_id, credentials, state_dir, zenoh_config, embedded_hub, star, join_timeout, serve)


# What a fork server imports before it forks the run's processes (all of them need these).
PRELOAD = ("numpy", "torch", "zenoh", "msgpack", "pydantic", "consensus_swarm.processes.agent",
           "consensus_swarm.processes.environment")


@app.command("fork-server", hidden=True)
def fork_server_cmd(
    state_dir: Path = typer.Option(..., "--state-dir", help="the run directory it serves (names the run in ps)"),
) -> None:
    """The fork server a coordinator starts its local processes from (runtime/forkserver.py): JSON lines on stdin and stdout."""
    from consensus_swarm.runtime.forkserver import serve

    raise typer.Exit(serve(PRELOAD, "consensus_swarm.swarm.cli:main"))  # (by name: this module is one the entry point imports)


@app.command(rich_help_panel=PARTS_PANEL)
def router(
    listen: Optional[list[str]] = typer.Option(
        None, "--listen", help="endpoint to listen on; repeatable (default: those of --zenoh-config, else tcp/0.0.0.0:7447)"
    ),
    zenoh_config: Optional[Path] = typer.Option(
        None, "--zenoh-config", help="a Zenoh JSON5 config file (TLS, user/password, access control; see deploy/zenoh)"
    ),
    users: Optional[Path] = typer.Option(
        None,
        "--users",
        help="the usrpwd dictionary (user:password lines) to admit, e.g. the "
        "--users file of `swarm credentials acl`; replaces the config's",
    ),
    acl: Optional[list[Path]] = typer.Option(
        None,
        "--acl",
        help="per-role access control of one run (`swarm credentials "
        "acl`); repeatable, one file per run; replaces the config's "
        "access_control",
    ),
) -> None:
    """A Zenoh router for runs across hosts (interchangeable with zenohd); runs until Ctrl-C or SIGTERM."""
    import signal
    import threading

    from consensus_swarm.protocol.bus import zenoh_config as make_config

    endpoints = listen or (None if zenoh_config is not None else ["tcp/0.0.0.0:7447"])
    for ep in endpoints or []:
        try:
            check_endpoint(ep, "--listen")
        except ValueError as exc:
            fail(str(exc))
    if zenoh_config is not None and not zenoh_config.is_file():
        fail(f"--zenoh-config: {zenoh_config}: no such file")
    if users is not None and not users.is_file():
        fail(f"--users: {users}: no such file")
    if acl and users is None and zenoh_config is None:
        fail("--acl: the router must authenticate the roles it names: give --users (the file of `swarm credentials acl`)")
    sections = []
    for path in acl or []:
        try:
            section = json.loads(path.read_text())
            if not isinstance(section, dict) or not {"rules", "subjects", "policies"} <= set(section):
                raise ValueError("not an access control section")
        except (OSError, ValueError) as exc:
            fail(f"--acl {path}: not a file of `swarm credentials acl` ({getattr(exc, 'strerror', None) or exc})")
        sections.append(section)
    import zenoh

    from consensus_swarm.protocol.acl import merged

    try:
        cfg = make_config(listen=endpoints, connect=[], mode="router", base=zenoh_config)
        if endpoints is None:
            endpoints = json.loads(cfg.get_json("listen/endpoints")) or ["tcp/0.0.0.0:7447"]
            if isinstance(endpoints, dict):  # per-mode endpoints
                endpoints = endpoints.get("router", [])
            cfg.insert_json5("listen/endpoints", json.dumps(endpoints))
        if users is not None:
            cfg.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(users.absolute())))
        if sections:
            cfg.insert_json5("access_control", json.dumps(merged(sections)))
        session = zenoh.open(cfg)
    except (ValueError, zenoh.ZError) as exc:
        fail(f"router: {str(exc).splitlines()[0]}")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    with session:
        typer.echo(f"router listening on {' '.join(endpoints)} (zid {session.info.zid()})", err=False)
        sys.stdout.flush()
        while not stop.wait(1.0):
            pass
    typer.echo("router stopped")


@app.command(rich_help_panel=PARTS_PANEL)
def secret(file: Path = typer.Argument(..., help="where to write the new secret (mode 0600; never overwritten)")) -> None:
    """Make a new master secret for a run: give it to `swarm run --secret-file` alone (other hosts get credentials)."""
    from consensus_swarm.protocol.auth import SecretError, new_secret

    try:
        new_secret(file)
    except SecretError as exc:
        fail(str(exc))
    typer.echo(f"new secret in {file} (mode 0600): keep it on the coordinator's host; give every other host the "
               "credentials of its own role (swarm credentials issue)")


RUN_MATERIAL = dict(
    secret_file=typer.Option(..., "--secret-file", help="the run's master secret (the coordinator's --secret-file)"),
    run_id=typer.Option(..., "--run", help="the run id (swarm run --run-id)"),
    agents=typer.Option(..., "--agents", help="the run's number of agents"),
)


def _master(secret_file: Path, run_id: str, agents: int) -> bytes:
    """The master secret of run ``run_id`` of ``agents`` agents, with its options checked (one-line errors)."""
    from consensus_swarm.protocol.auth import SecretError, load_secret

    if agents < 1:
        fail(f"--agents: {agents} must be 1 or more")
    try:
        build(Meeting, {"run_id": run_id}, {"run_id": "--run"})
        return load_secret(secret_file)
    except (ConfigError, SecretError) as exc:
        fail(str(exc))


@credentials_app.command("issue")
def credentials_issue(
    secret_file: Path = RUN_MATERIAL["secret_file"],
    run_id: str = RUN_MATERIAL["run_id"],
    agents: int = RUN_MATERIAL["agents"],
    role: str = typer.Option(..., "--role", help="env, agent/I (0-based), or operator (status, inject, defend, topology apply)"),
    output: Path = typer.Option(..., "-o", "--output", help="the credentials file to write (mode 0600; never overwritten)"),
) -> None:
    """Credentials of one role of a run, from its master secret: give each to its host alone."""
    from consensus_swarm.protocol.auth import Credentials, SecretError

    master = _master(secret_file, run_id, agents)
    try:
        Credentials.issue(master, run_id, role, agents).write(output)
    except (SecretError, ValueError) as exc:
        fail(str(exc))
    typer.echo(f"credentials of {role} in run {run_id} ({agents} agents) in {output} (mode 0600): copy it to that role's host "
               "alone")


@credentials_app.command("acl")
def credentials_acl(
    secret_file: Path = RUN_MATERIAL["secret_file"],
    run_id: str = RUN_MATERIAL["run_id"],
    agents: int = RUN_MATERIAL["agents"],
    users: Path = typer.Option(..., "--users", help="where to write the router's user:password lines of the run's roles (mode "
                                                    "0600; never overwritten)"),
    output: Path = typer.Option(..., "-o", "--output", help="where to write the run's access control (JSON, for `swarm router "
                                                            "--acl`; never overwritten)"),
) -> None:
    """A router's per-role access control for one run: each role logs in as its own user and may send on its own keys only."""
    from consensus_swarm.protocol.acl import access_control, users_lines
    from consensus_swarm.protocol.auth import SecretError, write_private

    master = _master(secret_file, run_id, agents)
    try:
        write_private(users, "\n".join(users_lines(master, run_id, agents)) + "\n", overwrite=False)
        write_private(output, json.dumps(access_control(run_id, agents), indent=1) + "\n", overwrite=False)
    except SecretError as exc:
        fail(str(exc))
    typer.echo(f"router users of run {run_id} in {users} (add them to the router's usrpwd dictionary), "
               f"its access control in {output} (swarm router --acl {output})")
