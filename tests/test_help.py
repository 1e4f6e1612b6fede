"""The command line's help: `swarm --version`, and `swarm run --help` in its panels, every flag's
name whole at 80 columns, and what it says true of today's tool."""

from __future__ import annotations

import re
from importlib.metadata import version

import typer.main
from typer.testing import CliRunner

import consensus_swarm.swarm.cli  # noqa: F401  (registers every command)
from consensus_swarm.agent.behaviours import ADVERSARIES
from consensus_swarm.swarm.app import app
from consensus_swarm.swarm.running import ADVERSARY, DEFENCE, LEARNER, OUTPUT, PROCESSES, SCHEDULE, WORLD

PANELS = (WORLD, LEARNER, ADVERSARY, DEFENCE, SCHEDULE, OUTPUT, PROCESSES)


def run_command():
    return typer.main.get_command(app).commands["run"]


def help_at(columns: int, *args: str) -> str:
    result = CliRunner().invoke(app, [*args, "--help"], env={"COLUMNS": str(columns), "TERMINAL_WIDTH": str(columns)},
                                terminal_width=columns)
    assert result.exit_code == 0, result.output
    return result.output


def test_version_prints_the_package_version():
    result = CliRunner().invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.output == f"swarm {version('consensus-swarm')}\n"


def test_run_help_at_80_columns_shows_every_flag_whole_in_its_panel():
    text = help_at(80, "run")
    lines = text.splitlines()
    assert max(len(line) for line in lines) <= 80, max(lines, key=len)
    tokens = set(re.findall(r"--[a-z0-9-]+", text))
    names = [name for p in run_command().params for name in (*p.opts, *(p.secondary_opts or []))]
    cut = [name for name in names if name not in tokens]
    assert not cut, f"flags not whole at 80 columns: {cut}"
    assert "…" not in text
    titles = re.findall(r"^╭─ (.+?) ─", text, re.MULTILINE)
    assert titles == [*PANELS, "Options"], titles  # the panels in this order, and last --help alone
    assert text.split("╭─ Options ─")[1].count("--") == 1
    assert len(lines) < 330  # (662 lines in one list before)


def test_every_run_option_has_a_panel():
    unplaced = [p.opts[0] for p in run_command().params if not getattr(p, "rich_help_panel", None)]
    assert not unplaced, f"options without a help panel (swarm/running.py's RUN_PANELS): {unplaced}"


def test_run_help_is_true_of_the_worlds_and_kinds():
    helps = {p.opts[0]: p.help for p in run_command().params}
    assert "grid world" not in run_command().help
    assert "vmas:NAME" in helps["--env"] and "mpe:NAME" in helps["--env"] and "MODULE:FACTORY" in helps["--env"]
    assert len(ADVERSARIES) == 6 and all(kind in helps["--malicious"] for kind in ADVERSARIES)
    assert "silent" in helps["--malicious"]


def test_help_stays_readable_on_a_wide_terminal():
    text = help_at(160, "run")
    assert max(len(line) for line in text.splitlines()) <= 160
    assert "--no-continuous-actions" in text
