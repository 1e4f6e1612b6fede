"""The swarm against the in-process runner, wall time of whole runs, in the three settings of the
speed targets, side by side in one run of this script.

    python benchmarks/bench_ratios.py [--agents 5] [--early-episodes 40] [--paper-episodes 10]
        [--step-episodes 3] [--step-steps 200] [--repeats 2] [--json FILE]

Settings (each run as a fresh ``swarm run`` process, both transports alternating, ``--repeats``
times): *early end* (``--episode-end consensus``: episodes end once every agent is on the
consensus cell, so training weighs more), *paper* (fixed 1000-step episodes, the default; the
paper runs 200 of them, this runs ``--paper-episodes``), and the *step* schedule (a consensus
round every step). Prints the median wall time of each transport, the ratio swarm / in-process,
and whether the two wrote the same ``episodes.csv`` (they must).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SWARM = [sys.executable, "-m", "swarm"]


def timed(args: list[str], out: Path) -> float:
    started = time.monotonic()
    proc = subprocess.run([*SWARM, "run", "--out", str(out), "--no-progress", *args], capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"swarm run {' '.join(args)} failed: {proc.stderr.strip()[-300:]}")
    return time.monotonic() - started


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, default=5)
    ap.add_argument("--early-episodes", type=int, default=40)
    ap.add_argument("--paper-episodes", type=int, default=10)
    ap.add_argument("--step-episodes", type=int, default=3)
    ap.add_argument("--step-steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    common = ["--agents", str(a.agents), "--seed", "1"]
    settings = {
        "early end": [*common, "--episodes", str(a.early_episodes), "--episode-end", "consensus"],
        "paper (fixed 1000 steps)": [*common, "--episodes", str(a.paper_episodes)],
        "step schedule": [*common, "--episodes", str(a.step_episodes), "--steps", str(a.step_steps), "--schedule", "step"],
    }
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, args in settings.items():
            times: dict[str, list[float]] = {"inproc": [], "zenoh": []}
            same = True
            for r in range(a.repeats):
                for transport in ("inproc", "zenoh"):
                    out = Path(tmp) / f"{name[:5]}-{transport}-{r}"
                    times[transport].append(timed([*args, "--transport", transport], out))
                same &= (Path(tmp) / f"{name[:5]}-inproc-{r}" / "episodes.csv").read_text() == (
                    Path(tmp) / f"{name[:5]}-zenoh-{r}" / "episodes.csv").read_text()
            med = {t: statistics.median(v) for t, v in times.items()}
            results[name] = {"args": args, "inproc_s": times["inproc"], "zenoh_s": times["zenoh"],
                             "ratio": round(med["zenoh"] / med["inproc"], 2), "identical": same}
            print(f"{name:26s} in-process {med['inproc']:6.1f} s, swarm {med['zenoh']:6.1f} s: "
                  f"{results[name]['ratio']:.2f}x; same episodes.csv: {same}", flush=True)
    if a.json:
        a.json.write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
