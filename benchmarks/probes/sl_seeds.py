"""The speaker-listener baselines of docs/benchmarks.md from their records: each seed's learning curve and
last quarter, normalised with the world's yardsticks, and the mean over the seeds (95 %, Student t).

    python benchmarks/probes/sl_seeds.py --dir docs/benchmarks/sl-mpe2 --yardsticks docs/speaker-listener/yardsticks-mpe.json

It reads every ``DIR/sS-episodes.csv.gz`` (a run's ``episodes.csv``, gzipped) and prints a Markdown table:
per seed the team reward (the mean over the agents of each one's episode reward) of the rounds' tenths and of
the last quarter of the rounds, normalised (random 0, scripted oracle 1), and the mean goal distance of the
last quarter; then the mean over the seeds with its interval, and the deaf listener's score for comparison.
Nothing is asserted.
"""

from __future__ import annotations

import argparse
import csv
import gzip
import json
import re
from pathlib import Path

import numpy as np

from consensus_swarm.experiments.evaluation.returns import interval


def runs(directory: Path) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per seed: (the team reward of every round, its mean goal distance), in round order."""
    out = {}
    for path in directory.glob("s*-episodes.csv.gz"):
        if m := re.fullmatch(r"s(\d+)-episodes\.csv\.gz", path.name):
            with gzip.open(path, "rt", newline="") as f:
                rows = list(csv.DictReader(f))
            rounds = sorted({int(r["episode"]) for r in rows})
            reward, distance = ({e: [] for e in rounds} for _ in range(2))
            for r in rows:
                reward[int(r["episode"])].append(float(r["reward"]))
                distance[int(r["episode"])].append(float(r["goal_distance"]))
            out[int(m.group(1))] = (np.array([np.mean(reward[e]) for e in rounds]),
                                    np.array([np.mean(distance[e]) for e in rounds]))
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dir", type=Path, required=True)
    parser.add_argument("--yardsticks", type=Path, required=True, help="benchmarks/yardsticks_sl.py --json of the world")
    args = parser.parse_args(argv)
    found = runs(args.dir)
    if not found:
        raise SystemExit(f"error: --dir {args.dir}: no sS-episodes.csv.gz records")
    sticks = json.loads(args.yardsticks.read_text())
    low, high = sticks["policies"]["random"]["mean"], sticks["policies"]["oracle"]["mean"]

    def score(r):
        return (np.asarray(r) - low) / (high - low)

    print("| seed | the rounds' tenths, normalised | last quarter | goal_distance, last quarter |")
    print("|---|---|---|---|")
    last = []
    for s in sorted(found):
        team, distances = found[s]
        tenths = [score(chunk.mean()) for chunk in np.array_split(team, 10)]
        start = len(team) - len(team) // 4
        last.append(float(score(team[start:].mean())))
        distance = distances[start:].mean()
        print(f"| {s} | {', '.join(f'{t:.3f}' for t in tenths)} | {last[-1]:.3f} | {distance:.3f} |")
    print(f"| mean, 95 % over {len(last)} seeds | | {interval(last)} | |")
    print(f"\n{sticks['world']}: the deaf listener heading for the landmarks' centre scores "
          f"{sticks['normalised']['centre']:.3f}, the scripted oracle 1")


if __name__ == "__main__":
    main()
