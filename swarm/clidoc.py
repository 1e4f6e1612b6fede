"""The CLI reference, ``docs/cli.md``, rendered from the command line itself.

``python -m consensus_swarm.swarm.clidoc`` rewrites the file; ``--check`` exits 1 if it is out of date (a
test runs the check, so the reference never drifts from ``swarm --help``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import typer.main
from typer._click.core import Context  # typer's own copy of click

import consensus_swarm.swarm.cli  # noqa: F401  (registers every command)
from consensus_swarm.swarm.app import app
from consensus_swarm.swarm.helpformat import PanelledCommand, panels

DOC = Path(__file__).resolve().parent.parent / "docs" / "cli.md"


def _option_name(param, ctx) -> str:
    if param.param_type_name == "argument":
        return param.name.upper()
    names = " / ".join(param.opts + list(param.secondary_opts or []))
    if param.is_flag:
        return names
    return f"{names} {param.metavar or param.display_type(ctx)}"


def _default(param) -> str:
    if param.required:
        return "required"
    default = param.default
    if default is None:  # (run options from the configuration model: the help names the default)
        return ""
    if getattr(param, "is_flag", False) and getattr(param, "secondary_opts", None):
        return param.opts[0] if default else param.secondary_opts[0]
    if default is None or default == [] or default == ():
        return ""
    if isinstance(default, bool):
        return "on" if default else "off"
    return f"`{default}`"


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def _command(lines: list[str], path: list[str], command) -> None:
    ctx = Context(command, info_name=path[-1])
    params = [p for p in command.params if not getattr(p, "hidden", False)]
    usage = " ".join(path + [p.name.upper() for p in params if p.param_type_name == "argument"])
    lines += [f"## `{' '.join(path)}`", "", (command.help or "").strip(), "", f"```\n{usage} [OPTIONS]\n```", ""]
    if not params:
        return
    panelled = isinstance(command, PanelledCommand)  # (its options in the panels of its --help, each a table)
    groups = panels(command, ctx, command.panel_order).items() if panelled else [("", params)]
    for title, group in groups:
        group = [p for p in group if p in params]
        if panelled:
            lines += [f"**{title}**", ""]
        lines += ["| option | default | meaning |", "|---|---|---|"]
        for p in group:
            lines.append(f"| `{_cell(_option_name(p, ctx))}` | {_cell(_default(p))} | {_cell(getattr(p, 'help', '') or '')} |")
        lines.append("")


def _walk(lines: list[str], path: list[str], command) -> None:
    subcommands = getattr(command, "commands", None)
    if subcommands is None:
        _command(lines, path, command)
        return
    for name, sub in subcommands.items():
        if not getattr(sub, "hidden", False):
            _walk(lines, path + [name], sub)


def render() -> str:
    root = typer.main.get_command(app)
    lines = [
        "# CLI reference",
        "",
        "Every command of `swarm`, rendered from the command line itself (`python -m consensus_swarm.swarm.clidoc`; a test "
        "checks this file is current). Bad input gets one `error:` line naming the flag or field and exit code 2. "
        "The run configuration's fields, the output files and the studies are in [files.md](files.md); runtime "
        "control in [runtime.md](runtime.md); across hosts in [deploying.md](deploying.md). `swarm --version` prints "
        "the version.",
        "",
    ]
    _walk(lines, ["swarm"], root)
    return "\n".join(lines).rstrip() + "\n"


def main() -> None:
    text = render()
    if "--check" in sys.argv[1:]:
        if not DOC.exists() or DOC.read_text() != text:
            print(f"{DOC} is out of date: run python -m consensus_swarm.swarm.clidoc", file=sys.stderr)
            sys.exit(1)
        return
    DOC.write_text(text)
    print(f"wrote {DOC}")


if __name__ == "__main__":
    main()
