"""An environment rollout against its floor: a plain loop of N actor forwards and a grid step per step.

    python benchmarks/rollout_floor.py [--agents 5,20,50] [--steps 1000] [--repeats 5] [--json FILE]

*Floor*: for every step, each agent's actor forward pass in numpy (float64, 30-30, the agents'
own sizes), a sample of its softmax, and the grid's move and reward; nothing else. *Rollout*:
:func:`environment.rollout.rollout`, what the environment process and the in-process runner run:
the environment's episode generator, each agent's epsilon-greedy choice
(:meth:`agent.policy.Policy.act`, epsilon 0.01, i.e. after the first ten episodes) and the
episode's record. Prints the median time per episode of each and the ratio (target: 2x at most).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from pathlib import Path

import numpy as np

from consensus_swarm.agent.policy import Policy, forward, softmax
from consensus_swarm.environment.grid import GridWorld, move, observe
from consensus_swarm.environment.rollout import RolloutActor, rollout


def actors(n: int, hidden: int = 30, seed: int = 0) -> list[list[tuple[np.ndarray, np.ndarray]]]:
    rng = np.random.default_rng(seed)
    dims = [(hidden, n), (hidden, hidden), (5, hidden)]
    return [[(rng.normal(size=d) / np.sqrt(d[1]), np.zeros(d[0])) for d in dims] for _ in range(n)]


def grid_for(n: int) -> int:
    """A grid with room for n agents on distinct cells (6 x 6, the paper's, up to 36)."""
    return max(6, math.ceil(math.sqrt(2 * n)))


def floor(layers, steps: int, seed: int = 0) -> float:
    """Seconds of ``steps`` plain steps: N forwards and samples, a grid move and its rewards."""
    n = len(layers)
    g = grid_for(n)
    world = GridWorld(n_agents=n, grid_size=g, max_steps=steps, seed=seed)
    rng = np.random.default_rng(seed)
    positions = world.reset()
    start = time.perf_counter()
    for _ in range(steps):
        obs = observe(positions, g)
        actions = np.empty(n, dtype=np.int64)
        for i in range(n):
            cdf = np.cumsum(softmax(forward(layers[i], obs)))
            actions[i] = min(np.searchsorted(cdf, rng.random() * cdf[-1], side="right"), 4)
        positions = move(positions, actions, g)
        world.rewards_at(positions)
    return time.perf_counter() - start


def whole(layers, steps: int, seed: int = 0) -> float:
    """Seconds of one environment rollout of ``steps`` steps."""
    n = len(layers)
    world = GridWorld(n_agents=n, grid_size=grid_for(n), max_steps=steps, seed=seed)
    team = [RolloutActor(Policy(l), np.random.default_rng([seed, i]), 0.01) for i, l in enumerate(layers)]
    start = time.perf_counter()
    rollout(world, team, 0)
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", default="5,20,50")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    results = []
    for n in (int(x) for x in a.agents.split(",")):
        layers = actors(n)
        f = statistics.median(floor(layers, a.steps, r) for r in range(a.repeats))
        w = statistics.median(whole(layers, a.steps, r) for r in range(a.repeats))
        results.append({"agents": n, "steps": a.steps, "floor_ms": round(f * 1e3, 2), "rollout_ms": round(w * 1e3, 2),
                        "ratio": round(w / f, 2)})
        print(f"N = {n:3d}: floor {f * 1e3:7.1f} ms, rollout {w * 1e3:7.1f} ms per {a.steps}-step episode: "
              f"{w / f:.2f}x", flush=True)
    if a.json:
        a.json.write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
