"""The typer application the command modules register on, and the one-line error of every command."""

from __future__ import annotations

import contextvars
from importlib.metadata import PackageNotFoundError, version
from typing import Optional

import typer

# The panels of `swarm --help`, in the order a user meets them (the command modules register their
# commands in this order: swarm/cli.py).
RUN_PANEL = "Run, study, read the results"
LIVE_PANEL = "A running swarm"
PARTS_PANEL = "A swarm's processes (swarm run starts them; by hand for runs across hosts)"

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Consensus of networked actor-critic agents, with and without malicious agents.")


def package_version() -> str:
    """The installed consensus-swarm's version (its package metadata, from pyproject.toml)."""
    try:
        return version("consensus-swarm")
    except PackageNotFoundError:  # (the sources imported without being installed)
        return "unknown (not installed: pip install -e .)"


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"swarm {package_version()}")
        raise typer.Exit(0)


@app.callback()
def _root(
    version: Optional[bool] = typer.Option(None, "--version", is_eager=True, callback=_print_version,
                                           help="print swarm's version and exit"),
) -> None:
    pass
topology_app = typer.Typer(no_args_is_help=True, help="Inspect, generate and apply communication graphs.")
app.add_typer(topology_app, name="topology", rich_help_panel=RUN_PANEL)
credentials_app = typer.Typer(no_args_is_help=True, help="Credentials of one role of a run (for processes on other hosts, and "
                                                         "operators).")
app.add_typer(credentials_app, name="credentials", rich_help_panel=PARTS_PANEL)


class Failure(typer.Exit):
    """A command's one-line error (``message``) and its exit code: what :func:`fail` raises."""

    def __init__(self, message: str, code: int = 2) -> None:
        super().__init__(code)
        self.message = message


# Whether fail prints its line: swarm.api turns a Failure into an exception of its own instead.
QUIET = contextvars.ContextVar("swarm_fail_quiet", default=False)


def fail(message: str, code: int = 2) -> None:
    """Print ``error: message`` on standard error and exit with ``code``."""
    if not QUIET.get():
        typer.echo(f"error: {message}", err=True)
    raise Failure(message, code)
