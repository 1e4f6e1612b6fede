"""The tool from Python (a notebook, a script): run a configuration, get its results.

    import consensus_swarm.swarm.api as api      # first, before torch or numpy (see "Arithmetic" below)

    result = api.run({"agents": 3, "episodes": 20, "steps": 50, "transport": "inproc"}, "runs/notebook")
    result.summary["team"]["mean_reward"]   # summary.json
    result.episodes[-1]                      # episodes.csv's last row, as a dict of numbers and names
    result.table("consensus")                # consensus.csv as a pandas DataFrame (pandas needed)

:func:`run` is ``swarm run``: the same configuration (a :class:`config.RunConfig`, a dict of its
fields, or a YAML file as ``--config`` takes, with keyword overrides as the options), the same
checks and the same runner (:func:`swarm.running.execute`), so it writes the same run directory
with the same numbers. :func:`load` reads a run directory that exists. A bad configuration or
directory raises :class:`RunError`, whose message is the command's one line (naming the field);
a run that fails raises it too, after writing what it had.

Arithmetic: a run computes with the kernels pinned before torch (and numpy) are imported
(runtime/arithmetic.py). Importing this module pins ``SWARM_ARITHMETIC``'s mode, else portable,
when neither is imported yet; if one is, the process computes as it was started, and a run asking
for another arithmetic than that is refused in one line: import ``consensus_swarm.swarm.api`` first in a fresh
process (a notebook: restart its kernel), or run with ``arithmetic: native``.
"""

from __future__ import annotations

import sys

from consensus_swarm.runtime import arithmetic as _arithmetic

# What was imported before this module, which decides the arithmetic this process can compute with.
IMPORTED_BEFORE = [name for name in ("torch", "numpy") if name in sys.modules]
try:  # (before anything below imports numpy or torch)
    _arithmetic.pin_requested([])
except _arithmetic.PinError:  # (imported too late to pin: run() refuses a run that asks for another arithmetic)
    pass

import csv  # noqa: E402
import json  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

from pydantic import ValidationError  # noqa: E402

from consensus_swarm.config import ConfigError, RunConfig, build_config, describe_validation_error  # noqa: E402
from consensus_swarm.topologies import TopologyError  # noqa: E402


class RunError(RuntimeError):
    """A run refused or failed; the message is one line, as the command's ``error:`` line."""


@dataclass(frozen=True)
class RunResult:
    """What a run wrote: its ``directory``, resolved ``config``, ``summary`` (summary.json) and
    ``episodes`` (episodes.csv: a dict per row, numbers as int or float, an empty cell None)."""

    directory: Path
    config: RunConfig
    summary: dict
    episodes: list[dict] = field(repr=False)

    def table(self, name: str = "episodes"):
        """One of the run's CSV files (``episodes``, ``consensus``, ``training``, ``suspicion``) as a
        pandas DataFrame."""
        try:
            import pandas
        except ImportError:
            raise RunError("table: needs pandas (pip install pandas)") from None
        path = self.directory / f"{name}.csv"
        if not path.exists():
            raise RunError(f"table {name!r}: {path} does not exist; this run has "
                           f"{', '.join(sorted(p.stem for p in self.directory.glob('*.csv')))}")
        return pandas.read_csv(path)


def _cell(value: str) -> Any:
    if value == "":
        return None
    for kind in (int, float):
        try:
            return kind(value)
        except ValueError:
            continue
    return {"True": True, "False": False}.get(value, value)


def load(directory: str | Path) -> RunResult:
    """The results of the run in ``directory`` (finished, or as far as it got)."""
    from consensus_swarm.swarm.running import run_config

    directory = Path(directory)
    if not (directory / "config.yaml").exists():
        raise RunError(f"{directory}: not a run directory (no config.yaml; run() or `swarm run --out DIR` writes one)")
    try:
        cfg = run_config(directory)
    except (ConfigError, ValueError) as exc:
        raise RunError(f"{directory / 'config.yaml'}: {str(exc).splitlines()[0]}") from None
    summary_path = directory / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    rows: list[dict] = []
    if (directory / "episodes.csv").exists():
        with open(directory / "episodes.csv", newline="") as f:
            rows = [{k: _cell(v) for k, v in row.items()} for row in csv.DictReader(f)]
    return RunResult(directory, cfg, summary, rows)


def _configuration(config: RunConfig | dict | str | Path, overrides: dict) -> RunConfig:
    if isinstance(config, (str, Path)):
        return build_config(Path(config), overrides)
    data = config.model_dump() if isinstance(config, RunConfig) else dict(config)
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):  # learning={...}, ppo={...}: merged
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    try:
        return RunConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(describe_validation_error(exc, {})[1]) from None


def run(config: RunConfig | dict | str | Path = None, out: str | Path | None = None, *, progress: bool = False,
        **overrides: Any) -> RunResult:
    """Run ``config`` into ``out`` as ``swarm run --config ... --out OUT`` does, and return what it wrote.

    ``config``: a :class:`config.RunConfig`, a dict of its fields (docs/files.md), or the path of a
    YAML file; None: every default. ``overrides``: fields set on top of it, as the command's
    options are (``seed=1``, ``malicious=["0:byzantine"]``, ``learning={"hidden": 64}``).
    ``out``: the run directory (default ``runs/WORLD__MODE__SCHEDULE__seedS__TIME``), refused if it
    holds a run. Raises :class:`RunError` (one line) for bad input or a failed run;
    ``KeyboardInterrupt`` after writing the results so far if interrupted."""
    from consensus_swarm.swarm.app import QUIET, Failure
    from consensus_swarm.swarm.running import execute, new_run_directory

    quiet = QUIET.set(True)
    try:
        try:
            cfg = _configuration({} if config is None else config, overrides)
            resolved = cfg.resolved()
        except (ConfigError, TopologyError) as exc:
            raise RunError(str(exc)) from None
        in_force = _arithmetic.in_force()
        if resolved.arithmetic != in_force:
            why = f" ({' and '.join(IMPORTED_BEFORE)} imported before consensus_swarm.swarm.api)" if IMPORTED_BEFORE else ""
            raise RunError(f"arithmetic: this process computes with the {in_force} arithmetic{why}, the run asks for "
                           f"{resolved.arithmetic}; import consensus_swarm.swarm.api before torch and numpy in a fresh process "
                           f"(a notebook: restart its kernel), or set arithmetic: {in_force}")
        if (warning := resolved.trim_warning()) is not None:
            print(f"warning: {warning}", file=sys.stderr)
        directory = new_run_directory(cfg, Path(out) if out is not None else None)
        deployment = None
        if resolved.transport == "zenoh":
            from consensus_swarm.config.deployment import Deployment, build

            deployment = build(Deployment, {}, {})
        code = execute(resolved, directory, progress, deployment=deployment)
    except Failure as exc:
        raise RunError(exc.message) from None
    finally:
        QUIET.reset(quiet)
    if code == 130:
        raise KeyboardInterrupt(f"interrupted; the results so far are in {directory}")
    if code != 0:
        raise RunError(f"the run failed (its error is on standard error; {directory / 'events.jsonl'} has the events)")
    return load(directory)
