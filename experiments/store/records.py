"""A run's compact record: everything ``swarm report`` reads of it, in one Parquet file.

``swarm reproduce`` writes ``DIR/records/<run>.parquet`` for every run it completes (about 2 MB of
run directory become tens of kB), so that a study can be committed with its data and its report
rebuilt, and re-checked, without re-running a run. ``swarm report`` reads a record exactly as it
reads the run directory it was made from (:func:`experiments.store.data.load_results`), and builds the
same report from either.

The file (Apache Parquet, zstd; any Parquet reader opens it) holds one row per episode and
agent: ``episode``, ``agent``, in a world of unlike agents the agent's ``name`` (as in
``episodes.csv``; a record without the column, such as one made before it existed, names none),
``behaviour``, ``reward``, ``objective``, the episode's ``steps`` and ``terminated``, the world's own
measures by their names (the grid's ``final_distance``,
``time_on_target``, ``all_on_target_step``; simple_spread's ``landmark_distance``, ``collisions``),
``disagreement_<net>`` and ``to_malicious_<net>`` for the reward network and the critic, and the
training diagnostics (``reward_loss``, ``critic_loss``, ``actor_loss``, ``entropy``), floats as
float64 (NaN where a value is missing), exactly as the run wrote them. Its key-value metadata
carries the run's ``config.yaml``, its ``summary.json``, the first episode each agent was
suspected in, the part of the grid it was run in, the names of the world's measures, and the
positions of the episodes the report plots (Fig. 3: every agent's position at every step of four
episodes, and what else the picture shows, such as MPE's landmarks, as a compressed ``.npz``).
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from consensus_swarm.agent.consensus import SHARED_NETS
from consensus_swarm.coordinator.results import TRAINING_MEASURES

FORMAT = "consensus-swarm-record/1"
SUFFIX = ".parquet"
PER_AGENT = {"reward": "rewards", "objective": "objective"}  # column -> RunData field
PER_NET = ("disagreement", "to_malicious")


def figure_episodes(episodes: int) -> list[int]:
    """Fig. 3's episodes 50, 100, 150, 200 (1-based) of 200; evenly spaced quarters of shorter runs."""
    return sorted({min(max(round(episodes * k / 4), 1), episodes) for k in range(1, 5)})


def record_path(records: Path, name: str) -> Path:
    return Path(records) / f"{name}{SUFFIX}"


def _positions(run, shown: list[int]) -> bytes:
    """The figure episodes' positions (and scenery), as a compressed npz (empty: no trajectories)."""
    found = {e: run.episode_positions(e) for e in shown}
    if any(p is None for p in found.values()):
        return b""
    scenery = {f"scenery_{e}": s for e in shown if (s := run.episode_scenery(e)) is not None}
    buf = io.BytesIO()
    np.savez_compressed(buf, **{f"episode_{e}": p for e, p in found.items()}, **scenery)
    return buf.getvalue()


def write_record(run, path: Path, part: str = "1/1") -> Path:
    """Write the record of ``run`` (an :class:`experiments.store.data.RunData` read from its directory) to ``path``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from consensus_swarm.runtime.files import atomic_write

    E, N = run.rewards.shape
    episode = np.repeat(np.arange(E, dtype=np.int64), N)
    columns = {
        "episode": episode,
        "agent": np.tile(np.arange(N, dtype=np.int64), E),
        **({"name": np.tile(np.array(run.names, dtype=str), E)} if run.names else {}),
        "behaviour": run.behaviours.reshape(-1).astype(str),
        **{column: getattr(run, field).reshape(-1).astype(np.float64) for column, field in PER_AGENT.items()},
        "steps": np.repeat(run.steps, N), "terminated": np.repeat(run.terminated, N),
        **{name: values.reshape(-1).astype(np.float64) for name, values in run.measures.items()},
        **{f"{field}_{net}": getattr(run, field)[:, :, k].reshape(-1) for field in PER_NET for k, net in enumerate(SHARED_NETS)},
        **{name: run.training[:, :, m].reshape(-1) for m, name in enumerate(TRAINING_MEASURES)},
    }
    table = pa.table(columns).replace_schema_metadata({
        "format": FORMAT, "part": part,
        "config": (run.path / "config.yaml").read_text(),
        "summary": json.dumps(run.summary),
        "first_suspected": json.dumps({str(k): v for k, v in sorted(run.first_suspected.items())}),
        "measures": json.dumps(list(run.measures)),
        "positions": _positions(run, figure_episodes(run.episodes)).hex(),
    })
    buf = pa.BufferOutputStream()
    pq.write_table(table, buf, compression="zstd", compression_level=9)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, buf.getvalue().to_pybytes())
    return path


def record_part(path: Path) -> str | None:
    """The ``K/M`` of ``swarm reproduce --part`` a record was made in (None: not a record)."""
    import pyarrow.parquet as pq

    try:
        meta = pq.read_schema(path).metadata or {}
    except Exception:  # noqa: BLE001 - not Parquet
        return None
    return meta.get(b"part", b"").decode() or None


class RecordError(ValueError):
    """A file that is not a readable record; the message is one line."""


def read_record(path: Path) -> tuple[str, dict, dict[str, np.ndarray], dict | None, str]:
    """``(config text, summary, arrays, figure positions, part)`` of a record: the arrays (and
    ``first_suspected``) as :func:`experiments.store.data._arrays` makes them from a run directory, the
    positions by ``("episode" or "scenery", 1-based episode)``."""
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
        meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
    except Exception as exc:  # noqa: BLE001 - pyarrow raises many kinds for a file that is not Parquet
        raise RecordError(f"{path}: unreadable record, not Parquet ({type(exc).__name__}: "
                          f"{(str(exc).splitlines() or [''])[0][:120]})") from None
    if meta.get("format") != FORMAT:
        raise RecordError(f"{path}: unreadable record, not one of this tool (format {meta.get('format')!r}, expected {FORMAT})")
    cols = {name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names}
    episodes, agents = int(cols["episode"].max()) + 1, int(cols["agent"].max()) + 1
    if len(cols["episode"]) != episodes * agents:
        raise RecordError(f"{path}: unreadable record: {len(cols['episode'])} rows are not {episodes} episodes of {agents} "
                          "agents")

    def grid(name: str) -> np.ndarray:
        return cols[name].reshape(episodes, agents)

    arrays = {field: grid(column).astype(np.float64) for column, field in PER_AGENT.items()}
    arrays["behaviours"] = grid("behaviour").astype(object)
    arrays["names"] = tuple(str(n) for n in grid("name")[0]) if "name" in cols else ()
    arrays["steps"] = grid("steps")[:, 0].astype(np.int64)
    arrays["terminated"] = grid("terminated")[:, 0].astype(bool)
    arrays["measures"] = {name: grid(name).astype(np.float64) for name in json.loads(meta["measures"])}
    for field in PER_NET:
        arrays[field] = np.stack([grid(f"{field}_{net}") for net in SHARED_NETS], axis=2).astype(np.float64)
    arrays["training"] = np.stack([grid(name) for name in TRAINING_MEASURES], axis=2).astype(np.float64)
    positions = None
    if meta.get("positions"):
        with np.load(io.BytesIO(bytes.fromhex(meta["positions"]))) as z:
            positions = {(k.split("_")[0], int(k.split("_")[1])): z[k] for k in z.files}
    arrays["first_suspected"] = {int(k): int(v) for k, v in json.loads(meta["first_suspected"]).items()}
    return meta["config"], json.loads(meta["summary"]), arrays, positions, meta.get("part", "1/1")
