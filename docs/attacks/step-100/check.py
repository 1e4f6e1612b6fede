"""The cooperative baseline under the step schedule, complete-5, seeds 0-4, run for 100 episodes
instead of the grid's 30: is there learning after episode 30?

Reads the five runs as ``swarm report`` does (``experiments.store.data.load_results``: the records kept
here in ``records/``, or a directory of the runs' own directories given as the argument), prints
the reward per agent and episode over windows of episodes (mean ± 95% interval over the seeds),
the differences between windows paired by seed, and the plateau of the mean curve by the
report's rule (``experiments.store.measures.plateau``); writes ``learning.png``. From the repository's
root: ``python docs/attacks/step-100/check.py [RUNS_DIR]``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from consensus_swarm.experiments.store.data import load_results
from consensus_swarm.experiments.store.measures import mean_curve, plateau
from consensus_swarm.experiments.store.stats import Stat, difference

HERE = Path(__file__).resolve().parent


def main() -> None:
    runs = sorted(load_results(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE).runs, key=lambda r: r.seed)
    c = np.array([r.rewards.mean(axis=1) for r in runs])  # seeds x episodes: the mean over the agents
    mean = mean_curve(runs)
    print(f"{len(c)} seeds x {c.shape[1]} episodes; plateau of the mean curve: episode {plateau(mean)} "
          f"(on its first 30 episodes alone: {plateau(mean[:30])})")
    windows = {"1-5": (0, 5), "6-30": (5, 30), "23-30": (22, 30), "31-60": (30, 60), "61-100": (60, 100)}
    for name, (lo, hi) in windows.items():
        s = Stat.of(list(c[:, lo:hi].mean(axis=1)))
        print(f"episodes {name}: {s.mean:.1f} ± {s.half_width:.1f}")
    for a, b in (("23-30", "61-100"), ("6-30", "61-100")):
        (a0, a1), (b0, b1) = windows[a], windows[b]
        d = difference(dict(enumerate(c[:, a0:a1].mean(axis=1))), dict(enumerate(c[:, b0:b1].mean(axis=1))))
        print(f"episodes {b} minus {a}, paired by seed: {d.mean:+.1f} [{d.low:+.1f}, {d.high:+.1f}]")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    half = np.array([Stat.of(list(c[:, e])).half_width for e in range(c.shape[1])])
    x = np.arange(1, c.shape[1] + 1)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(x, mean, label="mean over 5 seeds")
    ax.fill_between(x, mean - half, mean + half, alpha=0.25, label="95% interval")
    ax.axvline(30, color="grey", ls="--", label="the grid's 30 episodes")
    ax.set_xlabel("episode")
    ax.set_ylabel("reward per agent and episode (200 steps)")
    ax.set_title("Cooperative baseline, step schedule, complete-5: 100 episodes")
    ax.legend()
    fig.tight_layout()
    fig.savefig(HERE / "learning.png", dpi=110)


if __name__ == "__main__":
    main()
