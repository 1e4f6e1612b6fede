"""``swarm web``: serve the live page of a run (the ``web`` extra: Starlette, uvicorn, sse-starlette, Plotly)."""

from __future__ import annotations

import errno
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path
from typing import Optional

import typer

from consensus_swarm.swarm.app import LIVE_PANEL, app, fail

LOOPBACK = ("127.0.0.1", "localhost", "::1")
NICENESS = 10  # swarm web runs at this lower CPU priority than the run it shows


def _bind(host: str, port: int) -> socket.socket:
    """A listening socket on ``host:port`` (one-line errors for a port in use, a host that is not here)."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        fail(f"--host {host}: cannot resolve it ({exc.strerror})")
    family, kind, proto, _, address = infos[0]
    sock = socket.socket(family, kind, proto)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind(address)
        sock.listen(128)
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            fail(f"--port {port}: {host}:{port} is in use; choose another port (or --port 0 for a free one)")
        fail(f"--host {host} --port {port}: cannot listen there ({exc.strerror})")
    return sock


def url_of(host: str, port: int, token: str) -> str:
    shown = f"[{host}]" if ":" in host else host
    return f"http://{shown}:{port}/?token={token}"


@app.command(rich_help_panel=LIVE_PANEL)
def web(
    run: Path = typer.Option(..., "--run", help="run directory, running or finished"),
    port: int = typer.Option(8765, "--port", min=0, max=65535, help="port to listen on (0: a free one)"),
    host: str = typer.Option(
        "127.0.0.1",
        "--host",
        help="address to listen on; another than loopback is reachable from other machines (a warning says so)",
    ),
    credentials: Optional[Path] = typer.Option(
        None, "--credentials", help="the operator's credentials for the controls (default: RUN/credentials/operator.cred)"
    ),
) -> None:
    """Serve a live page of a run (graph, health, curves, events) and its controls; prints the URL to open, with its token."""
    try:
        from consensus_swarm.webview.server import create_app, new_token
        from consensus_swarm.webview.state import NotARun, load_run_config
    except ImportError as exc:
        fail(f"swarm web needs the web extra: pip install -e '.[web]' ({exc})")
    import uvicorn

    try:
        load_run_config(run)
    except NotARun as exc:
        fail(str(exc))
    if host not in LOOPBACK:
        typer.echo(f"warning: --host {host}: the page and its controls are reachable from other machines; "
                   "anyone with the URL (its token) can change the run", err=True)
    sock = _bind(host, port)
    try:
        os.nice(NICENESS)  # the run's processes come first on a shared machine: the page only watches
    except OSError:
        pass
    token = new_token()
    application = create_app(run, token, credentials)
    config = uvicorn.Config(application, log_level="warning", access_log=False, timeout_graceful_shutdown=2,
                            lifespan="on")
    server = uvicorn.Server(config)
    typer.echo(f"swarm web: {url_of(host, sock.getsockname()[1], token)}  (the run in {run}; Ctrl-C to stop)")
    sys.stdout.flush()
    server.run(sockets=[sock])


def start_page(run_dir: Path) -> subprocess.Popen | None:
    """``swarm run --web``: the page of the run in ``run_dir`` as a process of its own (its URL line
    on this process's output), which goes when this process does; None (with a warning) if it cannot start."""
    from consensus_swarm.coordinator.children import child_env, swarm_command

    try:
        return subprocess.Popen(swarm_command() + ["web", "--run", str(run_dir), "--port", "0"], stdin=subprocess.DEVNULL,
                                env=child_env(signal.SIGTERM), start_new_session=True)
    except OSError as exc:
        typer.echo(f"warning: --web: cannot start the page ({exc.strerror}); the run goes on without it", err=True)
        return None


def stop_page(proc: subprocess.Popen | None) -> None:
    if proc is None or proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
