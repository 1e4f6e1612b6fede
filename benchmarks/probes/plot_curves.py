"""Learning curves of ``benchmarks/ppo_spread.py --json`` files, normalised (random 0, scripted oracle 1), in one PNG.

    python benchmarks/probes/plot_curves.py A.json B.json ... --png OUT.png [--labels "a" "b" ...] [--smooth 10]

Each curve is the team reward of every round as ``benchmarks/ppo_spread.py`` recorded it, normalised with
the yardsticks recorded beside it, against the world steps so far, smoothed by a moving mean of
``--smooth`` rounds; where the file holds evaluations (``--evaluate-every``), the greedy policy's
scores as dots joined by a dashed line of the same colour. Nothing is asserted; the figure is
what it draws.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="+", type=Path)
    ap.add_argument("--png", type=Path, required=True)
    ap.add_argument("--labels", nargs="+")
    ap.add_argument("--smooth", type=int, default=10)
    ap.add_argument("--title", default="ppo on VMAS simple_spread, 3 agents, 512 copies x 25 steps a round, seed 0")
    a = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 5), layout="constrained")
    ax = fig.subplots()
    for k, path in enumerate(a.files):
        d = json.loads(path.read_text())
        curve = (np.array(d["curve"]) - d["random"]) / (d["oracle"] - d["random"])
        smooth = np.convolve(curve, np.ones(a.smooth) / a.smooth, mode="valid")
        steps = (np.arange(len(smooth)) + a.smooth) * d["worlds"] * 25
        label = a.labels[k] if a.labels else path.stem
        (line,) = ax.plot(steps / 1e6, smooth, label=label)
        if d.get("evaluations"):
            ev = d["evaluations"]
            ax.plot([e["world_steps"] / 1e6 for e in ev], [e["greedy"] for e in ev], ls="--", marker="o", ms=2.5, lw=0.9,
                    color=line.get_color(), label=f"{label}: greedy")
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.axhline(0.9, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("world steps (millions)")
    ax.set_ylabel(f"normalised team reward ({a.smooth}-round mean)")
    ax.set_title(a.title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    a.png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.png, dpi=110)
    print(f"wrote {a.png}")


if __name__ == "__main__":
    main()
