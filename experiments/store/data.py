"""The runs under a directory, read back from their files, and grouped into configurations.

A run directory is what ``swarm run`` writes (``config.yaml``, ``episodes.csv``,
``consensus.csv``, ``summary.json``); it is one seed of one configuration. Runs that differ only
in their seed form a :class:`Group`, identified by its :class:`Setting`.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from consensus_swarm.agent.behaviours import BEHAVIOURS
from consensus_swarm.agent.consensus import SHARED_NETS
from consensus_swarm.config import ConfigError, RunConfig, load_config_file
from consensus_swarm.coordinator.outputs import (
    normalise,
    parse_consensus_row,
    parse_episode_row,
    parse_suspicion_row,
    parse_training_row,
)
from consensus_swarm.coordinator.results import TRAINING_MEASURES


class ReportError(ValueError):
    """A directory the report cannot be written from; the message is one line."""


def reward_key(cfg: RunConfig) -> str:
    """The paper's name of a run's reward: ``n-norm`` becomes ``5-norm`` (eq. 10 with its n); in
    another world than the grid, the world's name (its reward is its own)."""
    if cfg.env != "grid":
        return cfg.env
    return f"{cfg.n_norm:g}-norm" if cfg.reward == "n-norm" else cfg.reward


def mode_of(cfg: RunConfig) -> str:
    """``cooperative``, or the kinds of the run's malicious agents (``greedy``, ``greedy+faulty``)."""
    kinds = sorted(set(cfg.malicious_kinds().values()))
    return "+".join(kinds) if kinds else "cooperative"


@dataclass(frozen=True, order=True)
class Setting:
    """What makes a configuration, the seed aside."""

    reward: str
    mode: str
    episode_end: str
    schedule: str
    topology: str
    episodes: int
    steps: int
    agents: int
    aggregator: str = "metropolis"
    share: str = "critic,reward"  # the networks that went through consensus (agent.sharing; the paper's)
    agent_index: bool = False


def _read_csv(path: Path, parse) -> list[dict]:
    with open(path, newline="") as f:
        return [parse(r) for r in csv.DictReader(f)]


@dataclass
class RunData:
    """One run directory: its configuration, summary, and per-episode measures as arrays."""

    path: Path
    config: RunConfig
    summary: dict
    rewards: np.ndarray  # (E, N) cumulative reward of each agent in each episode
    objective: np.ndarray  # (E, N) cumulative reward of the objective each agent learned from
    steps: np.ndarray  # (E,) episode lengths
    terminated: np.ndarray  # (E,) the episode ended early (on the grid: all agents on the consensus cell)
    measures: dict  # the world's own measures (episodes.csv's other columns), each (E, N) float (NaN: none)
    behaviours: np.ndarray  # (E, N) behaviour names
    disagreement: np.ndarray  # (E, N, nets) L2 distance from the cooperative mean (NaN: none)
    to_malicious: np.ndarray  # (E, N, nets) L2 distance to the nearest malicious agent's published (NaN: none)
    training: np.ndarray  # (E, N, measures) mean losses and policy entropy (NaN: none, or no training.csv)
    first_suspected: dict  # agent -> the first episode (0-based) in which a cooperative agent suspected it
    positions: dict[tuple, np.ndarray] | None = None  # from a record: the plotted episodes' positions and scenery
    part: str = "1/1"  # the part of its grid the run was made in (swarm reproduce --part)
    names: tuple[str, ...] = ()  # the world's names of its agents, where they are unlike (episodes.csv's name)

    def agent_label(self, i: int) -> str:
        """How the figures call agent ``i`` (0-based id): ``Agent i+1``, with its world's name where it has one."""
        return f"Agent {i + 1}" + (f" ({self.names[i]})" if i < len(self.names) and self.names[i] else "")

    def measure(self, name: str) -> np.ndarray:
        """(E, N) values of one of the world's measures (NaN where the world has none)."""
        found = self.measures.get(name)
        return found if found is not None else np.full(self.rewards.shape, np.nan)

    @property
    def final_distance(self) -> np.ndarray:  # the grid's: Manhattan distance to the consensus cell at episode end
        return self.measure("final_distance")

    @property
    def time_on_target(self) -> np.ndarray:  # the grid's: fraction of the episode's steps on the consensus cell
        return self.measure("time_on_target")

    @property
    def together(self) -> np.ndarray:  # the grid's: (E,) first step with every agent on the cell (NaN: never)
        return self.measure("all_on_target_step")[:, 0]

    @property
    def setting(self) -> Setting:
        c = self.config
        topo = c.topology.name if c.topology is not None and not isinstance(c.topology, str) else str(c.topology)
        return Setting(reward_key(c), mode_of(c), c.episode_end, c.learning.schedule, topo, c.episodes, c.steps, c.agents,
                       c.defence().label, c.share, c.agent_index)

    @property
    def seed(self) -> int:
        return self.config.seed

    @property
    def episodes(self) -> int:
        return len(self.steps)

    @property
    def malicious(self) -> list[int]:
        return sorted(self.config.malicious_kinds())

    @property
    def cooperative(self) -> list[int]:
        """Agents cooperative throughout the run."""
        return [i for i in range(self.config.agents) if (self.behaviours[:, i] == "cooperative").all()]

    def normalised_rewards(self) -> np.ndarray:
        """Eq. (35) on each agent's vector of per-episode cumulative rewards, as in the summary."""
        return np.stack([normalise(self.rewards[:, i]) for i in range(self.rewards.shape[1])], axis=1)

    def last_quarter(self) -> slice:
        return slice(self.episodes - max(self.episodes // 4, 1), None)

    def trajectories(self) -> dict[str, np.ndarray] | None:
        path = self.path / "trajectories.npz"
        if not path.is_file():
            return None
        with np.load(path) as data:
            return {k: data[k] for k in data.files}

    def episode_positions(self, episode: int) -> np.ndarray | None:
        """Every agent's position at every step of ``episode`` (1-based), (T+1, N, ...); None
        without trajectories (or, for a run read from its record, an episode the report does not plot)."""
        if self.positions is not None:
            return self.positions.get(("episode", episode))
        traj = self.trajectories()
        if traj is None:
            return None
        length = int(traj["lengths"][episode - 1])
        return traj["positions"][episode - 1, : length + 1]

    def episode_scenery(self, episode: int) -> np.ndarray | None:
        """What else the pictures of ``episode`` show (MPE's landmarks), or None."""
        if self.positions is not None:
            return self.positions.get(("scenery", episode))
        traj = self.trajectories()
        return None if traj is None or "scenery" not in traj else traj["scenery"][episode - 1]


BASE_COLUMNS = frozenset({"episode", "agent", "name", "behaviour", "topology", "reward", "steps", "terminated", "objective",
                          "aggregator"})


def _arrays(run_dir: Path, agents: int) -> dict[str, np.ndarray]:
    rows = _read_csv(run_dir / "episodes.csv", parse_episode_row)
    episodes = sorted({r["episode"] for r in rows})
    index = {e: k for k, e in enumerate(episodes)}
    E = len(episodes)
    names = [c for c in (rows[0] if rows else {}) if c not in BASE_COLUMNS]
    out = {
        "rewards": np.full((E, agents), np.nan), "objective": np.full((E, agents), np.nan),
        "measures": {name: np.full((E, agents), np.nan) for name in names},
        "behaviours": np.full((E, agents), "", dtype=object),
        "steps": np.zeros(E, dtype=np.int64), "terminated": np.zeros(E, dtype=bool),
        "disagreement": np.full((E, agents, len(SHARED_NETS)), np.nan),
        "to_malicious": np.full((E, agents, len(SHARED_NETS)), np.nan),
        "training": np.full((E, agents, len(TRAINING_MEASURES)), np.nan),
    }
    named = {r["agent"]: r["name"] for r in rows if r.get("name")}  # (a world of unlike agents names them)
    out["names"] = tuple(named.get(i, "") for i in range(agents)) if named else ()
    for r in rows:
        k, i = index[r["episode"]], r["agent"]
        out["rewards"][k, i] = r["reward"]
        out["objective"][k, i] = r["objective"]
        out["behaviours"][k, i] = r["behaviour"]
        out["steps"][k] = r["steps"]
        out["terminated"][k] = r["terminated"]
        for name in names:
            if r[name] is not None:
                out["measures"][name][k, i] = r[name]
    for r in _read_csv(run_dir / "consensus.csv", parse_consensus_row):
        if r["episode"] not in index or r["net"] not in SHARED_NETS:  # (a shared actor's rows: not in the records)
            continue
        k, i, n = index[r["episode"]], r["agent"], SHARED_NETS.index(r["net"])
        if r["disagreement"] is not None:
            out["disagreement"][k, i, n] = r["disagreement"]
        if r["distance_to_malicious"] is not None:
            out["to_malicious"][k, i, n] = r["distance_to_malicious"]
    out["first_suspected"] = {}
    if (run_dir / "suspicion.csv").exists():  # runs made before it existed have none
        for r in _read_csv(run_dir / "suspicion.csv", parse_suspicion_row):
            if r["suspected"] and r["episode"] in index:
                j = r["neighbour"]
                out["first_suspected"][j] = min(out["first_suspected"].get(j, r["episode"]), r["episode"])
    if (run_dir / "training.csv").exists():  # runs made before it existed have none
        for r in _read_csv(run_dir / "training.csv", parse_training_row):
            if r["episode"] in index:
                for m, name in enumerate(TRAINING_MEASURES):
                    if r[name] is not None:
                        out["training"][index[r["episode"]], r["agent"], m] = r[name]
    return out


def load_run(run_dir: Path) -> RunData | str:
    """The run in ``run_dir``, or the reason it cannot be used (one line)."""
    try:
        cfg = RunConfig.model_validate(load_config_file(run_dir / "config.yaml"))
        summary = json.loads((run_dir / "summary.json").read_text())
        arrays = _arrays(run_dir, cfg.agents)
    except ConfigError as exc:
        return str(exc)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return f"{run_dir}: unreadable run ({type(exc).__name__}: {exc})"
    return _checked(RunData(run_dir, cfg, summary, **arrays))


def load_recorded(path: Path) -> RunData | str:
    """The run whose record (:mod:`experiments.store.records`) is ``path``, or why it cannot be used (one line)."""
    import yaml

    from consensus_swarm.experiments.store.records import RecordError, read_record

    try:
        text, summary, arrays, positions, part = read_record(path)
        cfg = RunConfig.model_validate(yaml.safe_load(text))
    except RecordError as exc:
        return str(exc)
    except (ValueError, KeyError, TypeError, yaml.YAMLError) as exc:
        return f"{path}: unreadable record ({type(exc).__name__}: {str(exc).splitlines()[0][:200]})"
    return _checked(RunData(path, cfg, summary, **arrays, positions=positions, part=part))


def _checked(run: RunData) -> RunData | str:
    summary, cfg, where = run.summary, run.config, run.path
    fields = ("mean_reward", "mean_normalized_reward")
    agents = summary.get("agents") if isinstance(summary, dict) else None
    if (not isinstance(agents, list) or len(agents) != cfg.agents or not isinstance(summary.get("team"), dict)
            or any(f not in a for a in agents + [summary["team"]] for f in fields)):
        return f"{where}: summary.json lacks the per-agent and team averages; not used"
    if summary.get("episodes") != cfg.episodes or run.episodes != cfg.episodes:
        return f"{where}: incomplete ({run.episodes} of {cfg.episodes} episodes); not used"
    return run


@dataclass
class Group:
    """The seeds of one configuration."""

    setting: Setting
    runs: list[RunData]

    def by_seed(self, measure) -> dict[int, float]:
        """``{seed: measure(run)}``."""
        return {r.seed: float(measure(r)) for r in self.runs}

    @property
    def seeds(self) -> list[int]:
        return [r.seed for r in self.runs]


@dataclass
class Results:
    """Every usable run under a directory, grouped by setting."""

    directory: Path
    runs: list[RunData]
    notes: list[str]
    missing: dict[str, list[str]] = field(default_factory=dict)  # grid directory -> its runs that are not here

    def missing_section(self) -> list[str]:
        """The report's words on the runs of a grid that are not here (a study run in parts)."""
        if not any(self.missing.values()):
            return []
        lines = ["## Runs missing", ""]
        for grid, names in self.missing.items():
            if names:
                lines.append(f"- `{grid}`: {len(names)} of the grid's runs are not here ({_parts(self, grid, names)}): "
                             + ", ".join(f"`{n}`" for n in names[:6]) + (", ..." if len(names) > 6 else ""))
        lines += ["", "Every table and figure above is of the runs that are here.", ""]
        return lines

    def closing_sections(self) -> list[str]:
        """What every report ends with: the runs of its grids that are missing, and the runs it could not use."""
        notes = ["## Runs not used", "", *[f"- {note}" for note in self.notes], ""] if self.notes else []
        return self.missing_section() + notes

    def groups(self) -> dict[Setting, Group]:
        out: dict[Setting, list[RunData]] = {}
        for r in self.runs:
            out.setdefault(r.setting, []).append(r)
        return {s: Group(s, sorted(rs, key=lambda r: r.seed)) for s, rs in sorted(out.items())}

    def find(self, **match) -> Group | None:
        """The one group whose setting has these values (None if none)."""
        hits = [g for s, g in self.groups().items() if all(getattr(s, k) == v for k, v in match.items())]
        return hits[0] if len(hits) == 1 else None

    def values(self, name: str) -> list:
        """The distinct values of one field of the settings, in order (modes: cooperative, then
        the kinds in the order of :data:`agent.behaviours.BEHAVIOURS`)."""
        found = {getattr(s, name) for s in self.groups()}
        if name == "mode":
            return sorted(found, key=lambda x: (BEHAVIOURS.index(x) if x in BEHAVIOURS else len(BEHAVIOURS), x))
        return sorted(found)

    @property
    def agents(self) -> int:
        return max(r.config.agents for r in self.runs)


RECORDS = "records"  # the directory of a grid's records, beside its runs/


def _is_run_dir(path: Path) -> bool:
    return all((path / name).exists() for name in ("summary.json", "config.yaml", "episodes.csv"))


def _named_sources(directory: Path, names: list[str]) -> list[Path]:
    """The runs a manifest names: each from its run directory, or else from its record (those
    that are neither are missing: :func:`_missing`)."""
    sources = []
    for name in names:
        run_dir, record = directory / "runs" / name, directory / RECORDS / f"{name}.parquet"
        if _is_run_dir(run_dir):
            sources.append(run_dir)
        elif record.exists():
            sources.append(record)
    return sources


def _swept_sources(directory: Path) -> list[Path]:
    """Every run directory below ``directory``, and every record whose run directory is not here."""
    run_dirs = [s.parent for s in sorted(directory.rglob("summary.json")) if _is_run_dir(s.parent)]
    seen = {d.resolve() for d in run_dirs}
    records = [r for r in sorted(directory.rglob(f"{RECORDS}/*.parquet"))
               if (r.parent.parent / "runs" / r.stem).resolve() not in seen]  # (its run directory is here: read that)
    return run_dirs + records


def manifest_names(directory: Path) -> list[str] | None:
    """The configurations ``directory/reproduce.json`` names (None: no manifest that lists them)."""
    names = (read_manifest(directory) or {}).get("configurations")
    return names if isinstance(names, list) and all(isinstance(n, str) for n in names) else None


def load_results(directory: Path) -> Results:
    """The runs of ``directory``, each from its run directory or else from its record
    (``records/<run>.parquet``): those its ``reproduce.json`` names (never a sub-study's below
    it), or without a manifest every run below it; a :class:`ReportError` when there is none."""
    directory = Path(directory)
    if not directory.is_dir():
        raise ReportError(f"{directory}: no such directory; give the --out directory of swarm reproduce or of swarm run")
    names = manifest_names(directory)
    sources = _named_sources(directory, names) if names is not None else _swept_sources(directory)
    runs: list[RunData] = []
    notes: list[str] = []
    for source in sources:
        loaded = load_recorded(source) if source.is_file() else load_run(source)
        (runs if isinstance(loaded, RunData) else notes).append(loaded)
    if not runs:
        why = f" ({len(notes)} unusable: {notes[0]})" if notes else ""
        raise ReportError(f"{directory}: no complete runs (run directories with summary.json, or records) found{why}; "
                          f"run swarm reproduce --out {directory} first")
    return Results(directory, runs, notes, _missing(directory))


def read_manifest(grid_dir: Path) -> dict | None:
    """``grid_dir/reproduce.json`` as written by ``swarm reproduce`` (None: missing or unreadable)."""
    try:
        manifest = json.loads((Path(grid_dir) / "reproduce.json").read_text())
    except (OSError, ValueError):
        return None
    return manifest if isinstance(manifest, dict) else None


def _missing(directory: Path) -> dict[str, list[str]]:
    """Per grid (a ``reproduce.json`` in ``directory`` or, without one there, one level below),
    the configurations it lists that are here neither as a run directory nor as a record (one that
    is here but cannot be used is named under "Runs not used", with the reason)."""
    grids = [directory] if manifest_names(directory) is not None else sorted(p.parent for p in directory.glob("*/reproduce.json"))
    out = {}
    for grid in grids:
        names = manifest_names(grid)
        if names is not None:
            out[str(grid)] = [n for n in names if not _is_run_dir(grid / "runs" / n)
                              and not (grid / RECORDS / f"{n}.parquet").exists()]
    return out


def _parts(results: Results, grid: str, names: list[str]) -> str:
    """Which parts of ``--part K/M`` the missing runs belong to, when the grid's records say M."""
    from consensus_swarm.experiments.store.records import record_part

    made = {record_part(p) for p in sorted((Path(grid) / RECORDS).glob("*.parquet"))} - {None}
    manifest = (read_manifest(Path(grid)) or {}).get("configurations")
    if not isinstance(manifest, list):
        return "part unknown"
    counts = {part.split("/")[1] for part in made}
    if len(counts) != 1 or (m := int(counts.pop())) == 1:
        return "run them with the same swarm reproduce command"
    parts = sorted({manifest.index(n) % m + 1 for n in names if n in manifest})
    return ("parts " if len(parts) > 1 else "part ") + ", ".join(f"{k}/{m}" for k in parts) + " of swarm reproduce --part"
