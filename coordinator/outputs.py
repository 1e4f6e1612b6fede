"""Everything a run writes into its directory: config.yaml, episodes.csv, consensus.csv,
training.csv, summary.json, trajectories.

The CSV files are appended and flushed (fsynced) after every episode, episodes.csv last, so an
interrupted run keeps every episode it finished. Floats are written with ``repr`` (shortest exact round trip), so two runs
with equal numbers have byte-identical files.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import threading
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from consensus_swarm.runtime.arithmetic import describe as describe_arithmetic
from consensus_swarm.runtime.files import atomic_write
from consensus_swarm.runtime.lifecycle import interrupt_deferred

EPISODE_COLUMNS = [  # of a run on the grid: its measures (environment.grid.GRID_MEASURES) after terminated
    "episode",
    "agent",
    "behaviour",
    "topology",
    "reward",
    "steps",
    "terminated",
    "final_distance",
    "time_on_target",
    "all_on_target_step",
    "objective",
    "aggregator",
]
GRID_MEASURE_COLUMNS = EPISODE_COLUMNS[7:10]


def episode_columns(measures, named: bool = False) -> list[str]:
    """The columns of ``episodes.csv`` of a world with these measures (:class:`environment.world.Measure`);
    ``named``: a world of unlike agents, whose rows carry each agent's name beside its id."""
    return [*EPISODE_COLUMNS[:2], *(["name"] if named else []), *EPISODE_COLUMNS[2:7], *(m.name for m in measures),
            "objective", "aggregator"]


CONSENSUS_COLUMNS = ["episode", "agent", "behaviour", "net", "disagreement", "distance_to_malicious", "missing"]
SUSPICION_COLUMNS = ["episode", "agent", "neighbour", "suspicion", "max_suspicion", "rounds_over", "streak", "suspected"]
TRAINING_COLUMNS = ["episode", "agent", "behaviour", "reward_loss", "critic_loss", "actor_loss", "entropy"]


def normalise(r: np.ndarray) -> np.ndarray:
    """Eq. (35): ``(R - R_min) / (R_max - R_min) - 1``, mapping an agent's vector of cumulative
    rewards over the episodes into [-1, 0]. A constant vector (no spread) maps to 0."""
    r = np.asarray(r, dtype=np.float64)
    spread = r.max() - r.min()
    return np.zeros_like(r) if spread == 0 else (r - r.min()) / spread - 1.0


def percent_increase(initial: float, final: float) -> float:
    """Table V's ``100 * (final - initial) / |initial|``."""
    return 100.0 * (final - initial) / abs(initial)


def summarise(rows: list[dict], n_agents: int, wall_time: float, measures=None) -> dict:
    """One row of Tables I/II (and III/IV after eq. 35) plus the means of the world's own
    measures (``measures``: :class:`environment.world.Measure`; default the grid's, whose
    reward-independent measures these are)."""
    if measures is None:
        from consensus_swarm.environment.grid import GRID_MEASURES

        measures = GRID_MEASURES
    means = [m.name for m in measures if m.per_agent]
    episodes = sorted({r["episode"] for r in rows})
    per_agent = []
    for i in range(n_agents):
        mine = sorted((r for r in rows if r["agent"] == i), key=lambda r: r["episode"])
        rewards = np.array([r["reward"] for r in mine])
        per_agent.append(
            {
                "agent": i,
                "label": f"Agent {i + 1}",
                "behaviour": mine[-1]["behaviour"],
                "mean_reward": float(rewards.mean()),
                "mean_normalized_reward": float(normalise(rewards).mean()),
                **{f"mean_{name}": _mean([r[name] for r in mine]) for name in means},
            }
        )
    team_keys = ["mean_reward", "mean_normalized_reward", *(f"mean_{name}" for name in means)]
    always = [a for a in per_agent if all(r["behaviour"] == "cooperative" for r in rows if r["agent"] == a["agent"])]
    summary = {
        "episodes": len(episodes),
        "agents": per_agent,
        "team": {k: _mean([a[k] for a in per_agent]) for k in team_keys},
        "cooperative": {k: _mean([a[k] for a in always]) for k in team_keys} if always else None,
    }
    if any(m.name == "all_on_target_step" for m in measures):  # the grid's
        reached = sorted({r["episode"] for r in rows if r["all_on_target_step"] is not None})
        summary |= {"first_episode_all_on_target": reached[0] if reached else None, "episodes_all_on_target": len(reached)}
    notes = {
        "team": "mean over agents; the normalised team value is the mean of the agents' normalised averages (as in the paper's "
                "Tables III/IV)",
        "cooperative": "the same over the agents that were cooperative in every episode (null if none)",
        "first_episode_all_on_target": "first episode in which every agent stood on the consensus cell at the same step",
        "mean_normalized_reward": "eq. (35) applied to each agent's vector of per-episode cumulative rewards, then averaged "
                                  "over episodes",
    }
    if "first_episode_all_on_target" not in summary:
        del notes["first_episode_all_on_target"]
    return {**summary, "wall_time_seconds": wall_time, "notes": notes}


def _mean(values: list) -> float | None:
    known = [v for v in values if v is not None]
    return float(np.mean(known)) if known else None


TRAJECTORY_KEYS = ("positions", "actions", "rewards", "predicted_rewards")


def _savez(path: Path, arrays: dict[str, np.ndarray], compressed: bool) -> None:
    with open(path, "wb") as f:  # a file object: numpy would add ".npz" to a temporary file's name
        (np.savez_compressed if compressed else np.savez)(f, **arrays)


def _optional(text: str | None, kind=float):
    return None if text in (None, "") else kind(text)


def _number(text: str | None) -> int | float | None:
    """A world measure's cell read back: empty is None, an integer an int, else a float."""
    if text in (None, ""):
        return None
    try:
        return int(text)
    except ValueError:
        return float(text)


BASE_TYPES = {"episode": int, "agent": int, "reward": float, "steps": int, "objective": float}
TEXT_COLUMNS = ("terminated", "aggregator", "behaviour", "topology", "name")


def parse_episode_row(row: dict) -> dict:
    """A row of episodes.csv read back with its types (the world's measures as numbers, empty as None)."""
    out = {**row, **{k: kind(row[k]) for k, kind in BASE_TYPES.items()}, "terminated": row["terminated"] == "True",
           "aggregator": row.get("aggregator", "metropolis")}
    for name in row:
        if name not in BASE_TYPES and name not in TEXT_COLUMNS:
            out[name] = _number(row[name])
    return out


def parse_consensus_row(row: dict) -> dict:
    """A row of consensus.csv read back with its types (empty cells as None)."""
    return {
        **row,
        "episode": int(row["episode"]),
        "agent": int(row["agent"]),
        "disagreement": _optional(row["disagreement"]),
        "distance_to_malicious": _optional(row["distance_to_malicious"]),
        "missing": int(row.get("missing") or 0),
    }


def parse_suspicion_row(row: dict) -> dict:
    """A row of suspicion.csv read back with its types."""
    return {**row, "episode": int(row["episode"]), "agent": int(row["agent"]), "neighbour": int(row["neighbour"]),
            "suspicion": float(row["suspicion"]), "max_suspicion": float(row["max_suspicion"]),
            "rounds_over": int(row["rounds_over"]), "streak": int(row["streak"]), "suspected": row["suspected"] == "True"}


def parse_training_row(row: dict) -> dict:
    """A row of training.csv read back with its types (empty cells as None)."""
    return {**row, "episode": int(row["episode"]), "agent": int(row["agent"]),
            **{k: _optional(row[k]) for k in TRAINING_COLUMNS[3:]}}


class TornFile(ValueError):
    """A results file that cannot be read back, beyond a torn last row."""


def read_rows(path: Path, parse) -> list[dict]:
    """The rows of a CSV log read back with ``parse``. A last row cut short (a kill or a full disk
    in the middle of writing it) is dropped: its episode is played again on resume. Any other row
    that does not parse is an error naming the file and the line."""
    with open(path, newline="") as f:
        raw = list(csv.DictReader(f))
    rows = []
    for number, row in enumerate(raw, start=2):
        try:
            if None in row or any(v is None for v in row.values()):
                raise ValueError("too few or too many cells")
            rows.append(parse(row))
        except (TypeError, ValueError, KeyError) as exc:
            if number == len(raw) + 1:
                break  # the torn last row
            raise TornFile(f"{path}: line {number} is not a row of this file ({exc}); "
                           "restore the file from a backup or start a new run") from None
    return rows


class CsvLog:
    """A CSV file appended one episode at a time, each flush made durable (fsync).

    With ``resume_at=E`` it keeps the rows of the episodes before E and drops later ones (of an
    episode that will be played again)."""

    def __init__(self, path: Path, columns: list[str], parse, resume_at: int | None) -> None:
        self.columns = columns
        self.rows: list[dict] = []
        if resume_at is not None and path.exists():
            self.rows = [r for r in read_rows(path, parse) if r["episode"] < resume_at]
        # The kept rows go to a new file renamed in place, so a crash now loses nothing.
        atomic_write(path, lambda tmp: self._rewrite(tmp, self.rows))
        self._file = open(path, "a", newline="")
        self._csv = csv.DictWriter(self._file, fieldnames=columns)

    def _rewrite(self, tmp: Path, rows: list[dict]) -> None:
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self.columns)
            writer.writeheader()
            writer.writerows(map(self._cells, rows))

    def _cells(self, row: dict) -> dict:
        return {k: "" if row[k] is None else row[k] for k in self.columns}

    def _write(self, rows: list[dict]) -> None:
        for row in rows:
            self._csv.writerow(self._cells(row))
        self._file.flush()
        os.fsync(self._file.fileno())

    def append(self, rows: list[dict]) -> None:
        self._write(rows)
        self.rows.extend(rows)

    def close(self) -> None:
        if not self._file.closed:
            try:
                self._file.close()
            except OSError:  # what is left in the buffer is a row whose append failed (a full disk): it was never recorded
                pass


class RunWriter:
    """Writes one run's directory. Use as a context manager so the files are closed on any exit.

    With ``resume_at=E`` it reopens an interrupted run: rows of episodes before E are kept, later
    ones (of an episode that will be played again) are dropped. Trajectories are kept per episode
    in ``trajectories/`` until :meth:`finish` assembles them.
    """

    def __init__(
        self, out: Path, config_yaml: str, *, n_agents: int, max_steps: int, save_trajectories: bool,
        resume_at: int | None = None, measures=None, names: tuple[str, ...] = (),
    ):
        from consensus_swarm.environment.grid import GRID_MEASURES

        self.measures = GRID_MEASURES if measures is None else tuple(measures)
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.n_agents = n_agents
        self.max_steps = max_steps
        self.save_trajectories = save_trajectories
        self._chunks = self.out / "trajectories"
        if resume_at is None:
            atomic_write(self.out / "config.yaml", config_yaml)
        elif self._chunks.exists():
            for chunk in self._chunks.glob("e*.npz"):
                if int(chunk.stem[1:]) >= resume_at:
                    chunk.unlink()
        self.names = tuple(names)  # (a world of unlike agents: each row names its agent)
        self._episodes = CsvLog(self.out / "episodes.csv", episode_columns(self.measures, bool(self.names)), parse_episode_row,
                                resume_at)
        self._consensus = CsvLog(self.out / "consensus.csv", CONSENSUS_COLUMNS, parse_consensus_row, resume_at)
        self._training = CsvLog(self.out / "training.csv", TRAINING_COLUMNS, parse_training_row, resume_at)
        self._suspicion = CsvLog(self.out / "suspicion.csv", SUSPICION_COLUMNS, parse_suspicion_row, resume_at)

    @property
    def rows(self) -> list[dict]:
        """Every episodes.csv row so far."""
        return self._episodes.rows

    def __enter__(self) -> "RunWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def episode(self, result) -> None:
        """Record one episode (a :class:`coordinator.results.EpisodeResult`): its rows of
        episodes.csv and consensus.csv and, when saving trajectories, its arrays. Whole or not
        at all: a Ctrl-C meanwhile is raised once the episode is in every file and in what the
        summary counts."""
        with interrupt_deferred():
            self._episode(result)

    def _episode(self, result) -> None:
        if self.save_trajectories:
            self._chunks.mkdir(exist_ok=True)
            arrays = {k: result.trajectory[k] for k in (*TRAJECTORY_KEYS, "scenery") if k in result.trajectory}
            atomic_write(self._chunks / f"e{result.episode:06d}.npz", lambda p: _savez(p, arrays, compressed=False))
        self._consensus.append(result.consensus)
        self._training.append(result.training)
        self._suspicion.append(result.suspicion)
        if self.names:
            for row in result.rows:
                row["name"] = self.names[row["agent"]]
        self._episodes.append(result.rows)

    def _assemble_trajectories(self) -> dict[str, np.ndarray]:
        """All episodes' trajectories padded to (E, T+1, N, ...) / (E, T, N): -1 (integer
        positions) and NaN past the end; MPE's landmarks as ``scenery``, (E, L, 2)."""
        T, N = self.max_steps, self.n_agents
        episodes = sorted({r["episode"] for r in self.rows})
        chunks = [np.load(self._chunks / f"e{e:06d}.npz") for e in episodes]
        try:
            first, acts = chunks[0]["positions"], chunks[0]["actions"]
            fill = -1 if first.dtype.kind in "iu" else np.nan
            out = {
                "positions": np.full((len(episodes), T + 1, N, *first.shape[2:]), fill, dtype=first.dtype),
                # (Box actions, under ppo: (E, T, N, A) floats, NaN past the end)
                "actions": np.full((len(episodes), T, N, *acts.shape[2:]), -1 if acts.dtype.kind in "iu" else np.nan,
                                   dtype=np.int64 if acts.dtype.kind in "iu" else acts.dtype),
                "rewards": np.full((len(episodes), T, N), np.nan),
                "predicted_rewards": np.full((len(episodes), T, N), np.nan),
                "lengths": np.zeros(len(episodes), dtype=np.int64),
            }
            if "scenery" in chunks[0].files:
                out["scenery"] = np.stack([c["scenery"] for c in chunks])
            for k, chunk in enumerate(chunks):
                length = len(chunk["actions"])
                out["positions"][k, : length + 1] = chunk["positions"]
                for key in ("actions", "rewards", "predicted_rewards"):
                    out[key][k, :length] = chunk[key]
                out["lengths"][k] = length
        finally:
            for chunk in chunks:
                chunk.close()
        return out

    def finish(self, wall_time: float, complete: bool = True) -> dict:
        """Write summary.json (and the trajectory files); return the summary.

        The per-episode trajectory files are removed only once the run is ``complete``: an
        interrupted run keeps them for ``swarm resume``."""
        summary = summarise(self.rows, self.n_agents, wall_time, self.measures)
        summary["suspected"] = sorted({r["neighbour"] for r in self._suspicion.rows if r["suspected"]})
        summary["arithmetic"] = describe_arithmetic()
        atomic_write(self.out / "summary.json", json.dumps(summary, indent=2) + "\n")
        if self.save_trajectories and self.rows:
            arrays = self._assemble_trajectories()
            atomic_write(self.out / "trajectories.npz", lambda p: _savez(p, arrays, compressed=True))
            from scipy.io import savemat

            atomic_write(self.out / "trajectories.mat", lambda p: savemat(p, arrays, do_compression=True))
            if complete:
                shutil.rmtree(self._chunks)
        return summary

    def close(self) -> None:
        self._episodes.close()
        self._consensus.close()
        self._training.close()
        self._suspicion.close()


class EventLog:
    """``events.jsonl``: one JSON object per line (time, episode, round, event, details)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._lock = threading.Lock()

    def __call__(self, event: str, **details) -> dict:
        record = {"time": datetime.now(timezone.utc).isoformat(timespec="milliseconds"), "event": event, **details}
        with self._lock, open(self.path, "a") as f:
            f.write(json.dumps(record) + "\n")
        return record
