"""Timing and memory figures a swarm process leaves in ``logs/<role>.stats.json`` when it ends."""

from __future__ import annotations

import json
import resource
from pathlib import Path

import numpy as np

from runtime.files import atomic_write
from runtime.roles import file_name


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
    return {"count": len(us), "median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)), "mean_us": float(us.mean())}


def write_stats(run_dir: Path, role: str, data: dict) -> None:
    path = Path(run_dir) / "logs" / f"{file_name(role)}.stats.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, json.dumps({"role": role, **data, "memory": memory_usage()}, indent=2) + "\n")
