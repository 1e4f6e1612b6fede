"""The ``swarm`` entry point: every command module registered on one application."""

from __future__ import annotations

import importlib
import sys

import typer

from consensus_swarm.runtime.lifecycle import adopt_parent_death
from consensus_swarm.swarm.app import app

# Each module registers its commands when imported, and swarm --help lists them in that order: the
# order a user meets them (its panels: swarm/app.py).
COMMAND_MODULES = ("running", "studies", "evaluating", "controlling", "web", "nodes")
for _module in COMMAND_MODULES:
    importlib.import_module(f"consensus_swarm.swarm.{_module}")


def _is_usage_error(exc: BaseException) -> bool:
    # click's UsageError family, whether click is its own package or vendored inside typer
    return any(cls.__name__ == "UsageError" for cls in type(exc).__mro__)


def main() -> None:
    """Entry point of the ``swarm`` script: usage errors become one ``error:`` line too."""
    adopt_parent_death()  # first: a child of a coordinator dies with it (runtime.lifecycle)
    try:
        code = app(standalone_mode=False, prog_name="swarm")
    except typer.Abort:
        typer.echo("error: aborted", err=True)
        sys.exit(130)
    except Exception as exc:
        if not _is_usage_error(exc):
            raise
        if not exc.format_message():  # no arguments: the help was shown
            sys.exit(0)
        ctx = getattr(exc, "ctx", None)
        hint = (
            f" (see 'swarm {ctx.command_path.split(' ', 1)[-1]} --help')" if ctx is not None and " " in ctx.command_path else ""
        )
        typer.echo(f"error: {exc.format_message()}{hint}", err=True)
        sys.exit(2)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
