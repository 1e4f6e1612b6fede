"""The side-by-side table of docs/benchmarks.md from its records: ours (``benchmarks/ppo_spread.py --json``) against
the peer (``benchmarks/peer_sb3.py --json``), seed by seed, with the mean over seeds and the paired difference (95 %, Student t).

    python benchmarks/probes/side_by_side.py [--dir docs/benchmarks/mpe2-2m] [--ours ours-t] [--peer peer]

It reads ``DIR/{ours}-s{S}.json`` and ``DIR/{peer}-s{S}.json`` for every seed S that has both, and prints a
Markdown table: ours' greedy evaluation after the last round, the last tenth of its training rounds (sampled
actions, with the spread of those rounds), the peer's deterministic evaluation (with its paired bootstrap
interval), and each one's wall time, world steps per second and time in the world's step. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

from consensus_swarm.experiments.evaluation.returns import interval
from consensus_swarm.experiments.store.stats import difference


def seeds(directory: Path, prefix: str) -> dict[int, dict]:
    out = {}
    for path in directory.glob(f"{prefix}-s*.json"):
        if m := re.fullmatch(rf"{re.escape(prefix)}-s(\d+)\.json", path.name):
            out[int(m.group(1))] = json.loads(path.read_text())
    return out


def speed(wall: float, per_second: float, fraction: float) -> str:
    return f"{wall:.0f} s, {per_second:.0f} / s, {100 * fraction:.1f} % ({1000 * fraction / per_second:.2f} ms)"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dir", type=Path, default=Path("docs/benchmarks/mpe2-2m"))
    parser.add_argument("--ours", default="ours-t", help="the prefix of ours' records (ours-t: with the time in the state)")
    parser.add_argument("--peer", default="peer")
    args = parser.parse_args(argv)
    ours, peer = seeds(args.dir, args.ours), seeds(args.dir, args.peer)
    both = sorted(set(ours) & set(peer))
    if not both:
        raise SystemExit(f"error: --dir {args.dir}: no seed with both {args.ours}-sS.json and {args.peer}-sS.json")
    print("| seed | ours, greedy | ours, last tenth (sampled) | peer, deterministic | ours: wall, world steps / s, "
          "time in the world's step | peer: the same |")
    print("|---|---|---|---|---|---|")
    greedy, theirs = [], []
    for s in both:
        o, p = ours[s], peer[s]
        g, tenth = o["evaluations"][-1]["greedy"], o["normalised_last_tenth"]
        d = p["normalised"]["deterministic"]
        lo, hi = d["ci95_paired_bootstrap"]
        greedy.append(g)
        theirs.append(d["score"])
        print(f"| {s} | {g:.3f} | {tenth['mean']:.3f} [{tenth['low']:.3f}, {tenth['high']:.3f}] | {d['score']:.3f} "
              f"[{lo:.3f}, {hi:.3f}] | {speed(o['wall_seconds'], o['world_steps_per_second'], o['fraction_in_world_step'])} | "
              f"{speed(p['train_seconds'], p['env_steps_per_second'], p['fraction_in_world_step'])} |")
    print(f"| mean, 95 % over {len(both)} seeds | {interval(greedy)} | | {interval(theirs)} | | |")
    paired = difference(dict(zip(both, theirs, strict=True)), dict(zip(both, greedy, strict=True)))
    ratio = [peer[s]["env_steps_per_second"] / ours[s]["world_steps_per_second"] for s in both]
    print(f"\npaired, ours minus the peer: {paired.text(3)}; the peer's world steps per second over ours': "
          f"{', '.join(f'{r:.2f}x' for r in ratio)}")


if __name__ == "__main__":
    main()
