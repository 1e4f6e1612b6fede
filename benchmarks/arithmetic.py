"""Which arithmetic a machine computes with: a digest of a fixed set of runs.

    python benchmarks/arithmetic.py [--only NAME ...] [--arithmetic portable|native]
                                    [--set VAR=VALUE ...] [--json FILE]
    python benchmarks/arithmetic.py --cost-by-pin [--repeats 2]

Each run is a fresh ``swarm run`` process (so the environment it starts from is the one given
here), in one process (``--transport inproc``), with its trajectories saved. The digest of a run
is the SHA-256 of its ``episodes.csv``, ``consensus.csv``, ``training.csv`` (where written) and
every array of ``trajectories.npz``; the digest of the set is that of the runs' digests. Two
machines whose set digests agree computed the same bytes for every run.

``--set VAR=VALUE`` (repeatable) puts VAR into the environment the runs start from, e.g.
``--set ATEN_CPU_CAPABILITY=avx512 --set MKL_CBWR=AVX2``: under ``--arithmetic portable`` (the
default) the digests must not change, since the tool's own pin wins; under ``native`` they may.

``--cost-by-pin``: what each pin costs alone. A run of 5 agents on the grid, 12 episodes of 1000
steps in one process, under the native arithmetic with no pin, then with each pin alone (the
variants alternating, ``--repeats`` times); prints the median wall time of each.

The runs (small: about a minute in all on a 2-core machine):

* ``paper-episode``: the paper's learner on the grid, 4 agents, agent 2 adversarial, 8 x 120 steps;
* ``paper-step``: the same under the step schedule (a consensus round per step), ring of 4, 2 x 60;
* ``ppo-grid``: the ppo learner on the grid, 4 agents x 3 copies, agents 0-2 adversarial,
  strategic and byzantine, 4 rounds of 10 steps;
* ``ppo-vmas-box``: the ppo learner on VMAS's simple_spread with Box actions, 3 agents x 8 copies,
  agent 2 greedy, 4 rounds of 10 steps.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RING4 = "agents: 4\nedges: [[0, 1], [1, 2], [2, 3], [3, 0]]\n"
RUNS: dict[str, list[str]] = {
    "paper-episode": ["--agents", "4", "--episodes", "8", "--steps", "120", "--seed", "13", "--malicious", "2:adversarial"],
    "paper-step": ["--agents", "4", "--episodes", "2", "--steps", "60", "--seed", "13", "--schedule", "step",
                   "--topology", "RING4", "--malicious", "1:faulty"],
    "ppo-grid": ["--learner", "ppo", "--agents", "4", "--worlds", "3", "--steps", "10", "--episodes", "4", "--seed", "5",
                 "--malicious", "0:adversarial", "--malicious", "1:strategic", "--malicious", "2:byzantine"],
    "ppo-vmas-box": ["--learner", "ppo", "--env", "vmas:simple_spread", "--continuous-actions", "--agents", "3",
                     "--worlds", "8", "--steps", "10", "--episodes", "4", "--seed", "5", "--malicious", "2:greedy"],
}
FILES = ("episodes.csv", "consensus.csv", "training.csv")


def cpu_model() -> str:
    """The CPU's model name, family and model numbers (``/proc/cpuinfo``), e.g. ``AMD EPYC (family 26, model 2)``."""
    info: dict[str, str] = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            info.setdefault(key.strip(), value.strip())
    except OSError:
        return platform.processor() or "unknown"
    return f"{info.get('model name', '?')} ({info.get('vendor_id', '?')}, family {info.get('cpu family', '?')}, " \
           f"model {info.get('model', '?')})"


def run_digest(out: Path) -> str:
    import numpy as np

    h = hashlib.sha256()
    for name in FILES:
        if (out / name).exists():
            h.update(name.encode() + b"\0" + (out / name).read_bytes())
    with np.load(out / "trajectories.npz") as z:
        for key in sorted(z.files):
            h.update(key.encode() + b"\0" + np.ascontiguousarray(z[key]).tobytes())
    return h.hexdigest()


def one(name: str, arithmetic: str, env: dict[str, str], tmp: Path) -> tuple[str, float]:
    ring = tmp / "ring-4.yaml"
    ring.write_text(RING4)
    out = tmp / name
    args = [str(ring) if a == "RING4" else a for a in RUNS[name]]
    started = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "consensus_swarm", "run", "--transport", "inproc", "--no-progress",
                           "--save-trajectories", "--arithmetic", arithmetic, "--out", str(out), *args],
                          capture_output=True, text=True, env=env)
    if proc.returncode != 0:
        raise SystemExit(f"error: run {name} failed: {proc.stderr.strip().splitlines()[-1:]}")
    return run_digest(out), time.monotonic() - started


PIN_GROUPS = {
    "none": {},
    "MKL_CBWR": {"MKL_CBWR": "COMPATIBLE"},
    "ATEN_CPU_CAPABILITY": {"ATEN_CPU_CAPABILITY": "avx2"},
    "NPY_ENABLE_CPU_FEATURES": {"NPY_ENABLE_CPU_FEATURES": "X86_V3"},
    "threads": {"MKL_DYNAMIC": "FALSE", "MKL_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"},
}
COST_RUN = ["--agents", "5", "--episodes", "12", "--steps", "1000", "--seed", "1"]


def cost_by_pin(repeats: int, env: dict[str, str]) -> dict:
    import statistics

    times: dict[str, list[float]] = {k: [] for k in PIN_GROUPS}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(repeats):
            for name, pins in PIN_GROUPS.items():
                started = time.monotonic()
                subprocess.run([sys.executable, "-m", "consensus_swarm", "run", "--transport", "inproc", "--no-progress",
                                "--arithmetic", "native", *COST_RUN, "--out", f"{tmp}/{name}-{r}"],
                               check=True, capture_output=True, env={**env, **pins})
                times[name].append(time.monotonic() - started)
    base = statistics.median(times["none"])
    for name, values in times.items():
        print(f"{name:<24} median {statistics.median(values):6.1f} s  {statistics.median(values) / base:.2f}x  "
              f"{[round(v, 1) for v in values]}")
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--only", action="append", choices=sorted(RUNS), help="run only these (repeatable)")
    parser.add_argument("--arithmetic", choices=("portable", "native"), default="portable")
    parser.add_argument("--set", action="append", default=[], metavar="VAR=VALUE",
                        help="an environment variable for the runs (repeatable)")
    parser.add_argument("--json", type=Path, help="also write the figures to this file")
    parser.add_argument("--cost-by-pin", action="store_true", help="the wall time of a run under each pin alone")
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    env = dict(os.environ)
    for item in args.set:
        var, sep, value = item.partition("=")
        if not sep or not var:
            parser.error(f"--set {item!r}: expected VAR=VALUE")
        env[var] = value
    if args.cost_by_pin:
        times = cost_by_pin(args.repeats, env)
        if args.json:
            args.json.write_text(json.dumps({"cpu": cpu_model(), "run": COST_RUN, "seconds": times}, indent=2) + "\n")
        return
    names = args.only or list(RUNS)
    digests, seconds = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            digests[name], seconds[name] = one(name, args.arithmetic, env, Path(tmp))
            print(f"{name:<14} {digests[name][:16]}  ({seconds[name]:.1f} s)", flush=True)
    total = hashlib.sha256("".join(digests[n] for n in names).encode()).hexdigest()
    print(f"{'set':<14} {total[:16]}  arithmetic {args.arithmetic}, {cpu_model()}"
          + (f", with {' '.join(args.set)}" if args.set else ""))
    if args.json:
        args.json.write_text(json.dumps({"arithmetic": args.arithmetic, "set": args.set, "cpu": cpu_model(),
                                         "digests": digests, "seconds": seconds, "digest": total}, indent=2) + "\n")


if __name__ == "__main__":
    main()
