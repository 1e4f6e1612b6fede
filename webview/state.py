"""What the page of a run shows, read from the run's own files and its coordinator.

A :class:`RunView` follows a run directory: it reads what ``episodes.csv``, ``consensus.csv`` and
``events.jsonl`` gained since it last looked (a file rewritten in place, as ``swarm resume`` does,
is read again from its start), and asks a running coordinator for its status (``swarm status``'s
answer: health, the graph and behaviours in force, suspects) over one operator session. Every
number it hands the page is the file's own (a cell read with ``float``); the team reward of an
episode is the mean of its agents' rewards, as the run's progress bar and ``summary.json`` take it.
"""

from __future__ import annotations

import csv
import io
import json
import os
import threading
import time
from pathlib import Path

import numpy as np

from consensus_swarm.config import ConfigError, RunConfig, load_config_file


class NotARun(ValueError):
    """The directory is not one a page can be served for; the message is one line."""


def load_run_config(run_dir: Path) -> RunConfig:
    """The resolved configuration of the run in ``run_dir``, with one-line errors for the wrong directory."""
    run_dir = Path(run_dir)
    if not run_dir.exists():
        raise NotARun(f"--run {run_dir}: no such directory")
    if not run_dir.is_dir():
        raise NotARun(f"--run {run_dir}: not a directory")
    path = run_dir / "config.yaml"
    if not path.exists():
        raise NotARun(f"--run {run_dir}: not a run directory (no config.yaml; `swarm run --out DIR` writes one)")
    try:
        return RunConfig.model_validate(load_config_file(path))
    except (ConfigError, ValueError) as exc:
        first = str(exc).splitlines()[0]
        raise NotARun(first if first.startswith(str(path)) else f"{path}: {first}") from None


class Tail:
    """The complete lines a file gained since the last :meth:`read` (a torn last line waits)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.key: tuple | None = None
        self.offset = 0
        self.header: list[str] | None = None

    def read(self) -> tuple[bool, list[str]]:
        """(whether the file was replaced or cut, so everything read before is void; its new lines)."""
        try:
            st = os.stat(self.path)
        except FileNotFoundError:
            reset = self.key is not None
            self.key, self.offset, self.header = None, 0, None
            return reset, []
        key = (st.st_dev, st.st_ino)
        reset = False
        if key != self.key or st.st_size < self.offset:
            reset = self.key is not None
            self.key, self.offset, self.header = key, 0, None
        if st.st_size == self.offset:
            return reset, []
        with open(self.path, "rb") as f:
            f.seek(self.offset)
            data = f.read(st.st_size - self.offset)
        end = data.rfind(b"\n")
        if end < 0:
            return reset, []
        self.offset += end + 1
        return reset, data[:end].decode().split("\n")


class CsvTail(Tail):
    """New rows of a CSV log, as dicts of strings."""

    def rows(self) -> tuple[bool, list[dict]]:
        reset, lines = self.read()
        out = []
        for cells in csv.reader(io.StringIO("\n".join(lines))):
            if self.header is None:
                self.header = cells
            elif len(cells) == len(self.header):
                out.append(dict(zip(self.header, cells)))
        return reset, out


def _float(cell: str | None) -> float | None:
    return None if cell in (None, "") else float(cell)


def latest_plan(run_dir: Path, cfg: RunConfig):
    """The plan of the coordinator's last checkpoint (a run that is not running), else the config's."""
    from consensus_swarm.config.plan import Plan

    directory = Path(run_dir) / "checkpoints" / "coordinator"
    for path in sorted(directory.glob("e*.json"), reverse=True) if directory.is_dir() else []:
        try:
            state = json.loads(path.read_text())
            return Plan.from_dict(state["plan"]), sorted(int(i) for i in state.get("suspected", []))
        except (OSError, ValueError, KeyError, TypeError, AttributeError, ConfigError):
            continue
    return Plan.from_config(cfg), []


class RunView:
    """The state of one run for its page; :meth:`poll` brings it up to date and returns what changed."""

    STATUS_EVERY = 1.0  # seconds between two status questions to a running coordinator

    def __init__(self, run_dir: Path, credentials: Path | None = None) -> None:
        self.run_dir = Path(run_dir)
        self.credentials = credentials
        self.cfg = load_run_config(self.run_dir)
        self.n = self.cfg.agents
        self.lock = threading.Lock()
        self.version = 0
        self._episodes = CsvTail(self.run_dir / "episodes.csv")
        self._consensus = CsvTail(self.run_dir / "consensus.csv")
        self._events = Tail(self.run_dir / "events.jsonl")
        self._pending_rows: dict[int, list[dict]] = {}
        self._consensus_rows: dict[int, dict] = {}
        self.episodes: list[dict] = []  # complete episodes, in order
        self.events: list[dict] = []
        self.status: dict = {}
        self._connection = None
        self._connection_pid = None
        self._connection_lock = threading.Lock()  # the watcher's status questions and the controls' threads
        self._asked = 0.0
        self._status_key = None

    # ------------------------------------------------------------------ files
    def _episode_record(self, e: int, rows: list[dict]) -> dict:
        rows = sorted(rows, key=lambda r: int(r["agent"]))
        rewards = [float(r["reward"]) for r in rows]
        cons = self._consensus_rows.pop(e, {})
        nets = {}
        for net, by_agent in cons.items():
            nets[net] = {"disagreement": [by_agent.get(i, (None, None))[0] for i in range(self.n)],
                         "to_malicious": [by_agent.get(i, (None, None))[1] for i in range(self.n)]}
        return {"episode": e, "team": float(np.mean(rewards)), "rewards": rewards,
                "behaviours": [r["behaviour"] for r in rows], "topology": rows[0].get("topology"),
                "aggregator": rows[0].get("aggregator", "metropolis"), "consensus": nets}

    def _read_files(self) -> tuple[bool, list[dict], list[dict]]:
        # episodes.csv first: an episode's rows are appended to it after its consensus.csv rows,
        # so every episode complete here has its consensus rows in what is read next.
        reset_e, rows = self._episodes.rows()
        reset_c, crows = self._consensus.rows()
        reset_v, lines = self._events.read()
        reset = reset_e or reset_c or reset_v
        if reset:
            self.episodes, self.events, self._pending_rows, self._consensus_rows = [], [], {}, {}
            self._episodes, self._consensus, self._events = (CsvTail(self._episodes.path), CsvTail(self._consensus.path),
                                                             Tail(self._events.path))
            _, rows = self._episodes.rows()
            _, crows = self._consensus.rows()
            _, lines = self._events.read()
        for r in crows:
            try:
                cell = (_float(r["disagreement"]), _float(r["distance_to_malicious"]))
                self._consensus_rows.setdefault(int(r["episode"]), {}).setdefault(r["net"], {})[int(r["agent"])] = cell
            except (KeyError, ValueError):
                continue
        new = []
        for r in rows:
            try:
                e = int(r["episode"])
                float(r["reward"])
            except (KeyError, ValueError):
                continue
            self._pending_rows.setdefault(e, []).append(r)
            if len(self._pending_rows[e]) == self.n:
                new.append(self._episode_record(e, self._pending_rows.pop(e)))
        events = []
        for line in lines:
            try:
                events.append(json.loads(line))
            except ValueError:
                continue
        self.episodes += new
        self.events += events
        return reset, new, events

    # ----------------------------------------------------------------- status
    def connection(self):
        """The operator's session with the running coordinator, kept open for the status questions
        and the controls alike (opened on first use, and again for a new coordinator after a resume):
        a control then costs one query, not a session. None when the run is not running or cannot be
        reached (a control then opens a session of its own, whose error says why)."""
        from consensus_swarm.coordinator.client import Connection, ControlError, coordinator_alive, run_info

        try:
            info = run_info(self.run_dir)
        except ControlError:
            return None
        with self._connection_lock:
            if not coordinator_alive(info):
                self._drop_connection()
                return None
            if self._connection is None or self._connection_pid != info.get("coordinator_pid"):
                self._drop_connection()
                try:
                    self._connection = Connection(self.run_dir, self.credentials)
                except ControlError:
                    return None
                self._connection_pid = info.get("coordinator_pid")
            return self._connection

    def _ask_status(self) -> dict | None:
        """The running coordinator's status, or None if it is not running."""
        from consensus_swarm.coordinator.client import ControlError
        from consensus_swarm.protocol.messages import Command

        connection = self.connection()
        if connection is None:
            return None
        try:
            return connection.ask(Command(op="status"), timeout=3.0)
        except ControlError:
            with self._connection_lock:
                if self._connection is connection:
                    self._drop_connection()
            return None

    def _drop_connection(self) -> None:
        """(with :attr:`_connection_lock` held)"""
        if self._connection is not None:
            try:
                self._connection.close()
            except Exception:  # noqa: BLE001  (a session already closed by its peer)
                pass
        self._connection = None

    def _from_files(self) -> dict:
        """The graph and settings in force for a run whose coordinator is not running."""
        from consensus_swarm.coordinator.client import last_event

        plan, suspected = latest_plan(self.run_dir, self.cfg)
        if self.episodes:  # what the last recorded episode ran under
            last = self.episodes[-1]
            plan.behaviours = list(last["behaviours"])
        ended = last_event(self.run_dir)
        state = {"finish": "finished", "failed": "failed", "interrupted": "interrupted"}.get(
            ended or "", "finished" if (self.run_dir / "summary.json").exists() else "not running")
        return {"running": False, "state": state, "behaviours": list(plan.behaviours),
                "topology": {"name": plan.topology_name, "agents": self.n, "edges": [list(e) for e in plan.edges],
                             "version": plan.version},
                "aggregator": plan.aggregator.label, "rollout": plan.rollout, "suspected": suspected,
                "isolated": list(plan.isolated), "pending": [], "processes": {}}

    def _status_view(self, now: float) -> dict:
        from consensus_swarm.topologies.weights import metropolis_weights

        data = self._ask_status()
        view = {**data, "running": True, "state": "running"} if data is not None else self._from_files()
        edges = [tuple(e) for e in view["topology"]["edges"]]
        w = metropolis_weights(self.n, edges)
        view["weights"] = [[i, j, float(w[i, j])] for i, j in edges]
        view["self_weights"] = [float(w[i, i]) for i in range(self.n)]
        return view

    # ------------------------------------------------------------------- poll
    def meta(self) -> dict:
        cfg = self.cfg
        return {"run": str(self.run_dir), "agents": self.n, "episodes": cfg.episodes, "steps": cfg.steps,
                "env": cfg.env, "learner": cfg.learner, "schedule": cfg.learning.schedule, "transport": cfg.transport,
                "share": cfg.share, "agent_index": cfg.agent_index,
                "seed": cfg.seed, "controllable": (self.run_dir / "run.json").exists()}

    def snapshot(self) -> dict:
        """Everything the page shows (call with :attr:`lock` held)."""
        return {"version": self.version, "meta": self.meta(), "episodes": self.episodes, "events": self.events[-500:],
                "status": self.status, "completed": len(self.episodes)}

    def poll(self, force_status: bool = False) -> dict | None:
        """Read what is new; the update for the page (None if nothing changed). ``reset`` in it
        means the files were rewritten: the page takes a new snapshot."""
        now = time.monotonic()
        with self.lock:
            reset, new, events = self._read_files()
        ask = force_status or reset or new or events or now - self._asked >= self.STATUS_EVERY
        status = None
        if ask:
            self._asked = now
            status = self._status_view(now)
            key = json.dumps({k: v for k, v in status.items() if k != "elapsed_seconds"}, sort_keys=True, default=str)
            if key == self._status_key and not (reset or new or events):
                status = None
            else:
                self._status_key = key
        if not (reset or new or events or status is not None):
            return None
        with self.lock:
            if status is not None:
                self.status = status
            self.version += 1
            if reset:
                return {"reset": True, **self.snapshot()}
            return {"version": self.version, "episodes": new, "events": events, "status": self.status,
                    "completed": len(self.episodes)}

    def close(self) -> None:
        with self._connection_lock:
            self._drop_connection()
