"""Timing and memory figures a swarm process leaves in ``logs/<role>.stats.json`` when it ends."""

from __future__ import annotations

import json
import resource
from pathlib import Path

import numpy as np

from consensus_swarm.runtime.files import atomic_write
from consensus_swarm.runtime.roles import file_name


def memory_usage() -> dict:
    """Peak RSS and current PSS (where ``/proc`` gives it) of this process, in MiB."""
    out = {"peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    try:
        for line in Path("/proc/self/smaps_rollup").read_text().splitlines():
            if line.startswith(("Pss:", "Rss:")):
                key = "pss_mib" if line.startswith("Pss:") else "rss_mib"
                out[key] = int(line.split()[1]) / 1024
    except OSError:
        pass
    return out


def latency_summary(seconds: list[float]) -> dict:
    if not seconds:
        return {"count": 0}
    us = np.asarray(seconds) * 1e6
    return {
        "count": len(us),
        "median_us": float(np.median(us)),
        "p99_us": float(np.percentile(us, 99)),
        "mean_us": float(us.mean()),
    }


def write_stats(run_dir: Path, role: str, data: dict) -> None:
    path = Path(run_dir) / "logs" / f"{file_name(role)}.stats.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, json.dumps({"role": role, **data, "memory": memory_usage()}, indent=2) + "\n")


class PhaseTimes:
    """Where a process's time goes, phase by phase (``seal``, ``put``, ``open``, ``wait``, ``act``,
    ...): count, mean and maximum over the whole run, median and p99 over the last
    :attr:`WINDOW` samples (bounded memory however long the run). Thread-safe enough for its
    use: each phase is added to from one thread (``open`` from Zenoh's)."""

    WINDOW = 8192

    def __init__(self) -> None:
        self._phases: dict[str, list] = {}  # phase -> [count, total, max, ring buffer]

    def add(self, phase: str, seconds: float) -> None:
        entry = self._phases.get(phase)
        if entry is None:
            entry = self._phases[phase] = [0, 0.0, 0.0, np.zeros(self.WINDOW)]
        entry[3][entry[0] % self.WINDOW] = seconds
        entry[0] += 1
        entry[1] += seconds
        entry[2] = max(entry[2], seconds)

    def summary(self) -> dict:
        out = {}
        for phase, (count, total, longest, ring) in sorted(self._phases.items()):
            recent = ring[:min(count, self.WINDOW)] * 1e6
            out[phase] = {"count": count, "mean_us": total / count * 1e6, "max_us": longest * 1e6,
                          "median_us": float(np.median(recent)), "p99_us": float(np.percentile(recent, 99)),
                          "total_s": total}
        return out
