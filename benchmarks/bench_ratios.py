"""The swarm against the in-process runner: wall time of whole runs, side by side in one run of this script.

    python benchmarks/bench_ratios.py [--only NAME ...] [--repeats 1] [--baseline PYTHON] [--json FILE]
    python benchmarks/bench_ratios.py --arithmetic-cost [--only readme ppo-vmas] [--repeats 2] [--json FILE]

Settings (each a fresh ``swarm run`` process, the two transports alternating, ``--repeats``
times; the default rollout, ``auto``):

* ``readme``: README command 1, 5 agents, 200 episodes of 1000 fixed steps (the paper's setting);
* ``paper-20``, ``paper-50``: the paper's setting with 20 and 50 agents, 10 episodes of 1000 steps;
* ``early``: 5 agents, 40 episodes that end once every agent is on the consensus cell;
* ``step-5``, ``step-20``: the step schedule (lockstep rollouts, a consensus round per step), 3
  episodes of 200 steps, 5 and 20 agents;
* ``ppo-vmas``, ``ppo-vmas-5``: the ppo learner on VMAS's simple_spread, 40 rounds of 512 (3
  agents) and 256 (5 agents) copies of 25 steps.

``--arithmetic-cost``: instead of the two transports, the two arithmetics on the swarm, portable
(the default: the same kernels on every machine) against native (the machine's fastest), the two
alternating; prints the ratio portable / native and whether they wrote the same episodes.csv
(they need not: native's numbers depend on the CPU).

``--baseline PYTHON``: also run ``readme`` on the swarm with the interpreter of another checkout
(its own virtual environment, e.g. of commit 8067b5a), from that checkout's directory. Prints the
median wall time of each, the ratio swarm / in-process (and swarm / baseline swarm), and whether
the runs wrote the same ``episodes.csv`` (they must).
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

SETTINGS: dict[str, list[str]] = {
    "readme": ["--agents", "5"],
    "paper-20": ["--agents", "20", "--episodes", "10"],
    "paper-50": ["--agents", "50", "--episodes", "10", "--grid-size", "10"],
    "early": ["--agents", "5", "--episodes", "40", "--episode-end", "consensus"],
    "step-5": ["--agents", "5", "--episodes", "3", "--steps", "200", "--schedule", "step"],
    "step-20": ["--agents", "20", "--episodes", "3", "--steps", "200", "--schedule", "step"],
    "ppo-vmas": ["--learner", "ppo", "--env", "vmas:simple_spread", "--agents", "3", "--worlds", "512", "--steps", "25",
                 "--episodes", "40"],
    "ppo-vmas-5": ["--learner", "ppo", "--env", "vmas:simple_spread", "--agents", "5", "--worlds", "256", "--steps", "25",
                   "--episodes", "40"],
}


def timed(python: str, args: list[str], out: Path, cwd: Path | None = None) -> float:
    started = time.monotonic()
    proc = subprocess.run([python, "-m", "consensus_swarm", "run", "--out", str(out), "--no-progress", "--seed", "1", *args],
                          capture_output=True, text=True, cwd=cwd)
    if proc.returncode != 0:
        raise SystemExit(f"swarm run {' '.join(args)} failed: {proc.stderr.strip()[-300:]}")
    return time.monotonic() - started


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", choices=list(SETTINGS), help="run these settings only (default: all)")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--baseline", help="the python of another checkout: readme on its swarm too")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--arithmetic-cost", action="store_true", help="portable against native arithmetic, on the swarm")
    a = ap.parse_args()
    if a.arithmetic_cost:
        return arithmetic_cost(a)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in a.only or SETTINGS:
            args = SETTINGS[name]
            times: dict[str, list[float]] = {"inproc": [], "zenoh": []}
            same = True
            for r in range(a.repeats):
                for transport in ("inproc", "zenoh"):
                    times[transport].append(timed(sys.executable, [*args, "--transport", transport],
                                                  Path(tmp) / f"{name}-{transport}-{r}"))
                same &= (Path(tmp) / f"{name}-inproc-{r}" / "episodes.csv").read_text() == (
                    Path(tmp) / f"{name}-zenoh-{r}" / "episodes.csv").read_text()
            med = {t: statistics.median(v) for t, v in times.items()}
            results[name] = {"args": args, "inproc_s": times["inproc"], "zenoh_s": times["zenoh"],
                             "ratio": round(med["zenoh"] / med["inproc"], 2), "identical": same}
            line = (f"{name:9s} in-process {med['inproc']:7.1f} s, swarm {med['zenoh']:7.1f} s: "
                    f"{results[name]['ratio']:.2f}x; same episodes.csv: {same}")
            if name == "readme" and a.baseline:
                checkout = (
                    Path(a.baseline).absolute().parents[2]
                )  # .../checkout/.venv/bin/python (not resolved: a venv links to its base)
                base = timed(a.baseline, [*args, "--transport", "zenoh"], Path(tmp) / "readme-baseline", cwd=checkout)
                results[name] |= {"baseline_swarm_s": base, "baseline": str(checkout),
                                  "vs_baseline": round(med["zenoh"] / base, 3),
                                  "baseline_identical": (Path(tmp) / "readme-baseline" / "episodes.csv").read_text()
                                  == (Path(tmp) / "readme-zenoh-0" / "episodes.csv").read_text()}
                line += f"; baseline swarm {base:.1f} s: {results[name]['vs_baseline']:.3f}x"
            print(line, flush=True)
    if a.json:
        a.json.write_text(json.dumps(results, indent=1) + "\n")


def arithmetic_cost(a) -> None:
    """Portable against native arithmetic, each setting on the swarm, the two alternating."""
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in a.only or ("readme", "ppo-vmas"):
            times: dict[str, list[float]] = {"portable": [], "native": []}
            for r in range(a.repeats):
                for mode in ("portable", "native"):
                    times[mode].append(timed(sys.executable, [*SETTINGS[name], "--transport", "zenoh", "--arithmetic", mode],
                                             Path(tmp) / f"{name}-{mode}-{r}"))
            same = (Path(tmp) / f"{name}-portable-0" / "episodes.csv").read_text() == (
                Path(tmp) / f"{name}-native-0" / "episodes.csv").read_text()
            med = {m: statistics.median(v) for m, v in times.items()}
            results[name] = {"args": SETTINGS[name], "portable_s": times["portable"], "native_s": times["native"],
                             "ratio": round(med["portable"] / med["native"], 3), "identical": same}
            print(f"{name:9s} portable {med['portable']:7.1f} s, native {med['native']:7.1f} s: "
                  f"{results[name]['ratio']:.3f}x; same episodes.csv: {same}", flush=True)
    if a.json:
        a.json.write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
