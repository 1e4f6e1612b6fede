"""``swarm reproduce``: run a study (:mod:`experiments.running.study`; its grid, :mod:`experiments.running.grids`),
each configuration an ordinary run directory, and keep every run's compact record.

Every configuration runs as its own ``swarm run --config ... --out ... --no-progress``, on this
machine J at a time or as Ray tasks (:mod:`experiments.running.executors`), into ``DIR/runs/<name>``;
when it completes its record goes to ``DIR/records/<name>.parquet`` (:mod:`experiments.store.records`:
what ``swarm report`` reads, small enough to commit). ``DIR/reproduce.json`` records the
study's arguments. Running reproduce again with the same study skips every configuration that is
complete (its ``summary.json`` holds all its episodes, or its record is there), writes the
records that are missing, resumes an interrupted swarm run from its last checkpoint (``swarm
resume``: the numbers of a run never stopped), deletes and reruns the other incomplete runs (in
one process a run keeps no checkpoints), and refuses a directory made with a different study.
``--part K/M`` runs every M-th configuration from the K-th on (a study split over machines: each
part's records, copied into one ``records/``, make the whole).
"""

from __future__ import annotations

import json
import shutil
import signal
import time
from pathlib import Path

from rich.console import Console, Group
from rich.live import Live
from rich.progress_bar import ProgressBar
from rich.table import Table
from rich.text import Text

from consensus_swarm.experiments.running.executors import EXECUTORS, Finished, LocalExecutor, RayExecutor
from consensus_swarm.experiments.running.grids import Configuration, GridArguments, ReproduceError
from consensus_swarm.experiments.store.data import RECORDS, load_run
from consensus_swarm.experiments.store.records import RecordError, read_record, record_path, write_record
from consensus_swarm.runtime.files import atomic_write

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


def resumable(run_dir: Path, config_text: str) -> int | None:
    """The episode an interrupted swarm run of this configuration goes on from (``swarm resume``:
    its coordinator checkpointed at that episode boundary, the same numbers as a run that was never
    stopped), or None: no such run, a run in one process (it keeps no checkpoints) or of another
    configuration, or one that is still going."""
    from consensus_swarm.coordinator.client import ControlError, coordinator_alive, run_info
    from consensus_swarm.runtime import checkpoint, roles

    try:
        if (run_dir / "config.yaml").read_text() != config_text:
            return None
        info = run_info(run_dir)
    except (OSError, ControlError):
        return None
    episodes = checkpoint.episodes(run_dir, roles.COORDINATOR, "json")
    if not episodes or coordinator_alive(info):
        return None
    return episodes[-1]


def parse_part(text: str | None) -> tuple[int, int]:
    """``--part K/M`` as ``(K, M)`` (``(1, 1)``: the whole grid); ReproduceError otherwise."""
    if text is None:
        return 1, 1
    k, _, m = str(text).partition("/")
    try:
        part = int(k), int(m)
    except ValueError:
        part = (0, 0)
    if not 1 <= part[0] <= part[1]:
        raise ReproduceError(f"--part: {text!r} is not K/M with 1 <= K <= M, e.g. 1/3")
    return part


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


class Reproduction:
    """The grid of one ``--out`` directory: its manifest, its run directories and records, and running them."""

    def __init__(self, out: Path, args: GridArguments, part: tuple[int, int] = (1, 1)) -> None:
        self.out = Path(out)
        self.args = args
        self.grid = args.configurations()
        self.part = part
        self.unreadable: dict[str, str] = {}  # configuration -> why its record cannot be read (run.py: found then)
        k, m = part
        self.configurations = [c for i, c in enumerate(self.grid) if i % m == k - 1]  # this part's

    def run_dir(self, c: Configuration) -> Path:
        return self.out / "runs" / c.name

    def config_path(self, c: Configuration) -> Path:
        return self.out / "configs" / f"{c.name}.yaml"

    def log_path(self, c: Configuration) -> Path:
        return self.out / "logs" / f"{c.name}.log"

    def record_path(self, c: Configuration) -> Path:
        return record_path(self.out / RECORDS, c.name)

    def is_complete(self, c: Configuration) -> bool:
        """Its run directory holds every episode; or there is none, and its record is here and
        readable (the record of a run made elsewhere: another part, a committed study)."""
        if self.run_dir(c).exists():
            return completed_episodes(self.run_dir(c)) == c.episodes
        return self.record_path(c).exists() and c.name not in self.unreadable

    def find_unreadable(self) -> dict[str, str]:
        """The records of this part without a run directory that cannot be read, by configuration:
        the reader's reason (they are run again)."""
        found = {}
        for c in self.configurations:
            if not self.run_dir(c).exists() and self.record_path(c).exists():
                try:
                    read_record(self.record_path(c))
                except RecordError as exc:
                    found[c.name] = str(exc)
        return found

    def keep_record(self, c: Configuration) -> None:
        """Write the record of a completed run (from its run directory)."""
        run = load_run(self.run_dir(c))
        if isinstance(run, str):
            raise ReproduceError(f"{c.name}: no record can be made: {run}")
        write_record(run, self.record_path(c), f"{self.part[0]}/{self.part[1]}")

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
                                     f"{manifest.get('version')}, this one writes {MANIFEST_VERSION}); choose a new --out "
                                     "directory")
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

    def manifest(self, jobs: int) -> dict:
        """What ``reproduce.json`` holds: the arguments as a manifest of the directory already
        spells them (one written before a field existed keeps its spelling), else as this version does."""
        arguments = self.args.to_json()
        try:
            previous = json.loads((self.out / MANIFEST).read_text())["arguments"]
            if GridArguments.from_json(previous) == self.args:
                arguments = previous
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            pass
        return {"version": MANIFEST_VERSION, "arguments": arguments, "jobs": jobs, "grid": self.args.describe(),
                "configurations": [c.name for c in self.grid]}

    def write_manifest(self, jobs: int) -> None:
        manifest = self.manifest(jobs)
        self.out.mkdir(parents=True, exist_ok=True)
        atomic_write(self.out / MANIFEST, json.dumps(manifest, indent=2) + "\n")

    # ------------------------------------------------------------------ run
    def run(self, *, jobs: int | None, show_progress: bool, executor: str = "local", address: str | None = None) -> int:
        """Run every configuration (of this part) not yet complete; returns the exit code.

        0 when the part is complete, 1 when a configuration failed (each is named with its
        error), 130 when interrupted (rerun the same command to continue). ``jobs``: runs side
        by side (local, default 1; ray: default as many as the cluster's CPUs hold).
        """
        if jobs is not None and jobs < 1:
            raise ReproduceError(f"--jobs: must be at least 1 (got {jobs})")
        if executor not in EXECUTORS:
            raise ReproduceError(f"--executor: unknown executor {executor!r}; choose local or ray")
        if address is not None and executor != "ray":
            raise ReproduceError("--address: only for --executor ray")
        self.check_manifest()
        self.write_manifest(jobs or 1)
        for d in ("runs", "configs", "logs", RECORDS):
            (self.out / d).mkdir(exist_ok=True)
        for c in self.configurations:  # runs completed before records were kept, or by an interrupted pass
            if completed_episodes(self.run_dir(c)) == c.episodes and not self.record_path(c).exists():
                self.keep_record(c)
        self.unreadable = self.find_unreadable()
        todo = [c for c in self.configurations if not self.is_complete(c)]
        if executor == "local" or not todo:
            pool = LocalExecutor(jobs or 1, _error_line, self.out)
        else:
            cpus = 1 if self.args.transport == "inproc" else max(c.agents for c in todo) + 2
            pool = RayExecutor(address, jobs, cpus, _error_line)
        try:
            return _GridRun(self, pool, show_progress).run()
        finally:
            pool.close()


class _GridRun:
    """One pass over the grid with a single progress view (rich): the grid, then each running run."""

    def __init__(self, grid: Reproduction, pool, show_progress: bool) -> None:
        self.grid = grid
        self.pool = pool
        self.console = Console(stderr=True)
        self.show_progress = show_progress
        self.total = len(grid.configurations)
        self.done: list[Configuration] = [c for c in grid.configurations if grid.is_complete(c)]
        self.pending: list[Configuration] = [c for c in grid.configurations if c not in self.done]
        self.failures: list[tuple[Configuration, str]] = []
        self.skipped = len(self.done)
        self.already = list(self.done)
        self.start = time.monotonic()

    def say(self, message: str) -> None:
        self.console.print(message, highlight=False, markup=False, soft_wrap=True)

    # ------------------------------------------------------------ progress
    def _team(self, c: Configuration) -> str:
        """``, team -1234.5``: the team reward of the running configuration's last episode."""
        try:
            header, *lines = (self.grid.run_dir(c) / "episodes.csv").read_text().splitlines()
            column = header.split(",").index("reward")
            n = c.agents
            last = [line.split(",") for line in lines[-n:]] if len(lines) >= n else []
            return f", team {sum(float(f[column]) for f in last) / n:.1f}" if last else ""
        except (OSError, ValueError, IndexError):
            return ""

    def render(self) -> Group:
        running = self.pool.running()
        # episodes done so far of each running run (a Ray task's run is on its worker: not seen until it ends)
        now = {c.name: 0 if self.pool.remote else _episodes_written(self.grid.run_dir(c) / "episodes.csv", c.agents)
               for c, _ in running}
        # the step schedule's episodes are of another length: count steps, not episodes
        work = lambda c: c.episodes * c.steps  # noqa: E731
        done_work = sum(work(c) for c in self.done + [c for c, _ in self.failures] if c not in self.already)
        done_work += sum(now[c.name] * c.steps for c, _ in running)
        todo_work = sum(work(c) for c in self.grid.configurations if c not in self.already)
        elapsed = time.monotonic() - self.start
        if done_work and todo_work > done_work:
            left = f"~{_clock(elapsed * (todo_work - done_work) / done_work)}"
        else:
            left = "-" if todo_work > done_work else "0:00:00"
        part = "" if self.grid.part == (1, 1) else f" (part {self.grid.part[0]}/{self.grid.part[1]})"
        table = Table.grid(padding=(0, 1))
        table.add_row(
            Text("reproduce", style="bold"),
            ProgressBar(total=max(todo_work, 1), completed=done_work if todo_work else 1, width=30),
            Text(f"{len(self.done)}/{self.total} configurations done{part}, {len(running)} running, {len(self.pending)} left"
                 + (f" ({len(self.failures)} failed)" if self.failures else "")
                 + f"  elapsed {_clock(elapsed)}  remaining {left}"),
        )
        for c, started in running:
            where = "on the cluster" if self.pool.remote else f"episode {now[c.name]}/{c.episodes}{self._team(c)}"
            table.add_row(
                Text(f"  {c.name}"),
                ProgressBar(total=c.episodes, completed=now[c.name], width=30),
                Text(f"{where}  {_clock(time.monotonic() - started)}"),
            )
        return Group(table)

    # ------------------------------------------------------------ children
    def _launch(self, c: Configuration) -> None:
        grid = self.grid
        run_dir = grid.run_dir(c)
        config_text = c.run_config(grid.args.transport).to_yaml()
        episode = None if self.pool.remote else resumable(run_dir, config_text)
        if episode is not None:
            self.say(f"resume {c.name} at episode {episode + 1} of {c.episodes}: its checkpoints are kept")
            self.pool.start(c, grid.config_path(c), run_dir, grid.log_path(c), resume=True)
            return
        if run_dir.exists():
            self.say(f"rerun {c.name}: incomplete run directory deleted")
            shutil.rmtree(run_dir)
        elif c.name in grid.unreadable:
            self.say(f"rerun {c.name}: {grid.unreadable[c.name]}")
        grid.record_path(c).unlink(missing_ok=True)  # (the record of an earlier pass: it is made again)
        config_path = grid.config_path(c)
        atomic_write(config_path, config_text)
        self.pool.start(c, config_path, run_dir, grid.log_path(c))

    def _reap(self) -> None:
        for f in self.pool.finished(self.grid.log_path):
            self._note(f)

    def _note(self, f: Finished) -> None:
        c, run_dir = f.config, self.grid.run_dir(f.config)
        got = completed_episodes(run_dir)
        if f.returncode == 0 and got == c.episodes:
            self.grid.keep_record(c)
            self.done.append(c)
            seconds = json.loads((run_dir / "summary.json").read_text()).get("wall_time_seconds", float("nan"))
            self.say(f"done  {c.name} in {seconds:.1f} s")
            return
        if f.returncode == 0:
            why = f"finished with {got if got is not None else 'no'} of {c.episodes} episodes in summary.json"
        else:
            why = f.error
        self.failures.append((c, why))
        self.say(f"FAIL  {c.name}: {why}")

    def run(self) -> int:
        grid = self.grid
        if self.skipped:
            self.say(f"skip  {self.skipped} of {self.total} configurations already complete in {grid.out}")
        live = (
            Live(get_renderable=self.render, console=self.console, auto_refresh=False, transient=False)
            if self.show_progress
            else None
        )
        try:
            if live:
                live.start()
            while self.pending or self.pool.running():
                while self.pending and len(self.pool.running()) < self.pool.capacity:
                    self._launch(self.pending.pop(0))
                time.sleep(POLL_SECONDS)
                self._reap()
                if live:
                    live.refresh()
        except KeyboardInterrupt:
            self.pool.stop(INTERRUPT_GRACE_SECONDS)
            if live:
                live.stop()
            self.say(f"interrupted: {len(self.done)} of {self.total} configurations complete; "
                     f"rerun the same command to continue")
            return 130
        except BaseException:
            self.pool.stop(INTERRUPT_GRACE_SECONDS)  # never leave a run going on its own
            raise
        finally:
            if live and live.is_started:
                live.stop()
        for c, why in self.failures:
            self.console.file.write(f"error: configuration {c.name} failed: {why} "
                                    f"(run dir {grid.run_dir(c)}, log {grid.log_path(c)})\n")
        if self.failures:
            return 1
        part = "" if grid.part == (1, 1) else f" of part {grid.part[0]}/{grid.part[1]}"
        self.say(f"{self.total} configurations{part} complete ({self.skipped} already were) "
                 f"in {_clock(time.monotonic() - self.start)} -> {grid.out}; next: swarm report {grid.out}")
        return 0
