"""``swarm reproduce``: run a grid of experiments (:mod:`experiments.grids`), each configuration an
ordinary run directory.

Every configuration runs as its own ``python -m coordinator run --config ... --out ...
--no-progress`` (exactly what ``swarm run`` does), J at a time, under ``DIR/runs/<name>``.
``DIR/reproduce.json`` records the arguments. Running reproduce again with the same arguments
skips every configuration whose ``summary.json`` holds all its episodes, deletes and reruns the
incomplete ones, and refuses a directory made with different arguments.
"""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from rich.console import Console, Group
from rich.live import Live
from rich.progress_bar import ProgressBar
from rich.table import Table
from rich.text import Text

from coordinator.children import launch
from experiments.grids import Configuration, GridArguments, ReproduceError
from runtime.files import atomic_write

MANIFEST = "reproduce.json"
MANIFEST_VERSION = 2
POLL_SECONDS = 0.5
INTERRUPT_GRACE_SECONDS = 30.0


def completed_episodes(run_dir: Path) -> int | None:
    """Episodes in ``run_dir/summary.json``; None when there is no readable summary."""
    try:
        return int(json.loads((run_dir / "summary.json").read_text())["episodes"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def run_command(config_path: Path, run_dir: Path) -> list[str]:
    """How one configuration runs: ``swarm run`` as a fresh program (see ``coordinator/__main__.py``)."""
    return [sys.executable, "-m", "swarm", "run", "--config", str(config_path), "--out", str(run_dir), "--no-progress"]



def _error_line(log_path: Path, returncode: int) -> str:
    """The child's own ``error:`` line if it printed one, else its last line, else its exit code."""
    try:
        lines = [l.strip() for l in log_path.read_text(errors="replace").splitlines() if l.strip()]
    except OSError:
        lines = []
    errors = [l for l in lines if l.startswith("error:")]
    if errors:
        return errors[-1].removeprefix("error:").strip()
    how = f"killed by signal {signal.Signals(-returncode).name}" if returncode < 0 else f"exit code {returncode}"
    return f"{how}: {lines[-1]}" if lines else how


def _episodes_written(csv_path: Path, agents: int) -> int:
    """Episodes so far in a running configuration's episodes.csv (a header, then one row per agent)."""
    try:
        rows = csv_path.read_bytes().count(b"\n") - 1
    except OSError:
        return 0
    return max(rows, 0) // agents


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds % 3600 // 60:02d}:{seconds % 60:02d}"


@dataclass
class _Running:
    config: Configuration
    proc: subprocess.Popen
    started: float


class Reproduction:
    """The grid of one ``--out`` directory: its manifest, its run directories, and running them."""

    def __init__(self, out: Path, args: GridArguments) -> None:
        self.out = Path(out)
        self.args = args
        self.configurations = args.configurations()

    def run_dir(self, c: Configuration) -> Path:
        return self.out / "runs" / c.name

    def config_path(self, c: Configuration) -> Path:
        return self.out / "configs" / f"{c.name}.yaml"

    def log_path(self, c: Configuration) -> Path:
        return self.out / "logs" / f"{c.name}.log"

    def is_complete(self, c: Configuration) -> bool:
        return completed_episodes(self.run_dir(c)) == c.episodes

    # ------------------------------------------------------------- manifest
    def check_manifest(self) -> None:
        """Refuse a directory that a reproduction with other arguments (or something else) made."""
        path = self.out / MANIFEST
        if self.out.exists() and not self.out.is_dir():
            raise ReproduceError(f"--out: {self.out} exists and is not a directory; choose another path")
        if not path.exists():
            if (self.out / "runs").exists():
                raise ReproduceError(f"--out: {self.out} holds runs/ but no {MANIFEST}; choose a new directory")
            return
        try:
            manifest = json.loads(path.read_text())
            if manifest.get("version") != MANIFEST_VERSION:
                raise ReproduceError(f"{path}: made by another version of swarm reproduce (manifest version "
                                     f"{manifest.get('version')}, this one writes {MANIFEST_VERSION}); choose a new --out directory")
            previous = GridArguments.from_json(manifest["arguments"])
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            if isinstance(exc, ReproduceError):
                raise
            raise ReproduceError(f"{path}: not a reproduce manifest; choose a new --out directory") from None
        if previous != self.args:
            raise ReproduceError(
                f"{path}: {self.out} was made with {previous.flags()}, not {self.args.flags()}; "
                f"rerun with those arguments to continue it, or choose a new --out"
            )

    def write_manifest(self, jobs: int) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        manifest = {
            "version": MANIFEST_VERSION,
            "arguments": self.args.to_json(),
            "jobs": jobs,
            "grid": self.args.describe(),
            "configurations": [c.name for c in self.configurations],
        }
        atomic_write(self.out / MANIFEST, json.dumps(manifest, indent=2) + "\n")

    # ------------------------------------------------------------------ run
    def run(self, *, jobs: int, show_progress: bool) -> int:
        """Run every configuration not yet complete, ``jobs`` at a time; returns the exit code.

        0 when the whole grid is complete, 1 when a configuration failed (each is named with its
        error), 130 when interrupted (rerun the same command to continue).
        """
        if jobs < 1:
            raise ReproduceError(f"--jobs: must be at least 1 (got {jobs})")
        self.check_manifest()
        self.write_manifest(jobs)
        for d in ("runs", "configs", "logs"):
            (self.out / d).mkdir(exist_ok=True)
        return _GridRun(self, jobs, show_progress).run()


class _GridRun:
    """One pass over the grid with a single progress view (rich): the grid, then each running run."""

    def __init__(self, grid: Reproduction, jobs: int, show_progress: bool) -> None:
        self.grid = grid
        self.jobs = jobs
        self.console = Console(stderr=True)
        self.show_progress = show_progress
        self.total = len(grid.configurations)
        self.done: list[Configuration] = [c for c in grid.configurations if grid.is_complete(c)]
        self.pending: list[Configuration] = [c for c in grid.configurations if c not in self.done]
        self.running: list[_Running] = []
        self.failures: list[tuple[Configuration, str]] = []
        self.skipped = len(self.done)
        self.already = list(self.done)
        self.start = time.monotonic()

    def say(self, message: str) -> None:
        self.console.print(message, highlight=False, markup=False, soft_wrap=True)

    # ------------------------------------------------------------ progress
    def _team(self, r: "_Running") -> str:
        """``, team -1234.5``: the team reward of the running configuration's last episode."""
        try:
            header, *lines = (self.grid.run_dir(r.config) / "episodes.csv").read_text().splitlines()
            column = header.split(",").index("reward")
            n = r.config.agents
            last = [line.split(",") for line in lines[-n:]] if len(lines) >= n else []
            return f", team {sum(float(f[column]) for f in last) / n:.1f}" if last else ""
        except (OSError, ValueError, IndexError):
            return ""

    def _episodes_now(self) -> dict[str, int]:
        return {r.config.name: _episodes_written(self.grid.run_dir(r.config) / "episodes.csv", r.config.agents) for r in self.running}

    def render(self) -> Group:
        now = self._episodes_now()
        # the step schedule's episodes are of another length: count steps, not episodes
        work = lambda c: c.episodes * c.steps
        done_work = sum(work(c) for c in self.done + [c for c, _ in self.failures] if c not in self.already)
        done_work += sum(now[r.config.name] * r.config.steps for r in self.running)
        todo_work = sum(work(c) for c in self.grid.configurations if c not in self.already)
        elapsed = time.monotonic() - self.start
        if done_work and todo_work > done_work:
            left = f"~{_clock(elapsed * (todo_work - done_work) / done_work)}"
        else:
            left = "-" if todo_work > done_work else "0:00:00"
        table = Table.grid(padding=(0, 1))
        table.add_row(
            Text("reproduce", style="bold"),
            ProgressBar(total=max(todo_work, 1), completed=done_work if todo_work else 1, width=30),
            Text(f"{len(self.done)}/{self.total} configurations"
                 + (f" ({len(self.failures)} failed)" if self.failures else "")
                 + f"  elapsed {_clock(elapsed)}  left {left}"),
        )
        for r in self.running:
            episodes = r.config.episodes
            table.add_row(
                Text(f"  {r.config.name}"),
                ProgressBar(total=episodes, completed=now[r.config.name], width=30),
                Text(f"episode {now[r.config.name]}/{episodes}{self._team(r)}  {_clock(time.monotonic() - r.started)}"),
            )
        return Group(table)

    # ------------------------------------------------------------ children
    def _launch(self, c: Configuration) -> None:
        grid = self.grid
        run_dir = grid.run_dir(c)
        if run_dir.exists():
            self.say(f"rerun {c.name}: incomplete run directory deleted")
            shutil.rmtree(run_dir)
        config_path = grid.config_path(c)
        atomic_write(config_path, c.run_config(grid.args.transport).to_yaml())
        # SIGTERM: `swarm run` then stops its own children
        proc = launch(run_command(config_path, run_dir), grid.log_path(c), signal.SIGTERM, append=False)
        self.running.append(_Running(c, proc, time.monotonic()))

    def _reap(self) -> None:
        for r in [r for r in self.running if r.proc.poll() is not None]:
            self.running.remove(r)
            c, run_dir = r.config, self.grid.run_dir(r.config)
            seconds = time.monotonic() - r.started
            got = completed_episodes(run_dir)
            if r.proc.returncode == 0 and got == c.episodes:
                self.done.append(c)
                self.say(f"done  {c.name} in {seconds:.1f} s")
                continue
            if r.proc.returncode == 0:
                why = f"finished with {got if got is not None else 'no'} of {c.episodes} episodes in summary.json"
            else:
                why = _error_line(self.grid.log_path(c), r.proc.returncode)
            self.failures.append((c, why))
            self.say(f"FAIL  {c.name}: {why}")

    def _stop_running(self) -> None:
        """Ctrl-C: every running ``swarm run`` stops as it would on Ctrl-C, within a grace period."""
        for r in self.running:
            if r.proc.poll() is None:
                r.proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + INTERRUPT_GRACE_SECONDS
        for r in self.running:
            try:
                r.proc.wait(timeout=max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                r.proc.kill()
                r.proc.wait()
        self.running.clear()

    def run(self) -> int:
        grid = self.grid
        if self.skipped:
            self.say(f"skip  {self.skipped} of {self.total} configurations already complete in {grid.out / 'runs'}")
        live = Live(get_renderable=self.render, console=self.console, auto_refresh=False, transient=False) if self.show_progress else None
        try:
            if live:
                live.start()
            while self.pending or self.running:
                while self.pending and len(self.running) < self.jobs:
                    self._launch(self.pending.pop(0))
                time.sleep(POLL_SECONDS)
                self._reap()
                if live:
                    live.refresh()
        except KeyboardInterrupt:
            self._stop_running()
            if live:
                live.stop()
            self.say(f"interrupted: {len(self.done)} of {self.total} configurations complete; "
                     f"rerun the same command to continue")
            return 130
        except BaseException:
            self._stop_running()  # never leave a run going on its own
            raise
        finally:
            if live and live.is_started:
                live.stop()
        for c, why in self.failures:
            self.console.file.write(f"error: configuration {c.name} failed: {why} "
                                    f"(run dir {grid.run_dir(c)}, log {grid.log_path(c)})\n")
        if self.failures:
            return 1
        self.say(f"{self.total} configurations complete ({self.skipped} already were) "
                 f"in {_clock(time.monotonic() - self.start)} -> {grid.out}; next: swarm report {grid.out}")
        return 0
