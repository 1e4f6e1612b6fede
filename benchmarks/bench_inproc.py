"""Per-episode wall time of the in-process runner, split into rollout and training, per schedule.

    python benchmarks/bench_inproc.py [--episodes 20] [--steps 1000] [--agents 5]

Prints one table per schedule. The full default run (200 x 1000, episode schedule) is the
issue's target (< 5 minutes on 2 cores); time it with `swarm run --transport inproc`.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from consensus_swarm.config import RunConfig
from consensus_swarm.coordinator.inproc import InProcessRunner


def bench(schedule: str, episodes: int, steps: int, agents: int) -> None:
    cfg = RunConfig(agents=agents, episodes=episodes, steps=steps, transport="inproc", learning={"schedule": schedule})
    runner = InProcessRunner(cfg)
    rows = []
    start = time.perf_counter()
    for e in range(episodes):
        t0 = time.perf_counter()
        episode_rows = runner.run_episode(e).rows
        rows.append(
            (e, episode_rows[0]["steps"], time.perf_counter() - t0, runner.last_timing["rollout"], runner.last_timing["training"])
        )
    total = time.perf_counter() - start
    arr = np.array(rows)
    steps_total = arr[:, 1].sum()
    print(f"\nschedule={schedule} agents={agents} episodes={episodes} max steps={steps}: {total:.1f} s in all")
    print(f"  per episode: mean {arr[:, 2].mean() * 1e3:8.1f} ms  (rollout {arr[:, 3].mean() * 1e3:8.1f} ms, training "
          f"{arr[:, 4].mean() * 1e3:8.1f} ms)")
    print(f"  per step:    rollout {arr[:, 3].sum() / steps_total * 1e6:8.1f} us, training "
          f"{arr[:, 4].sum() / steps_total * 1e6:8.1f} us  ({int(steps_total)} steps)")
    print("  episode  steps  wall ms  rollout ms  training ms")
    for e, n, wall, ro, tr in rows[: min(len(rows), 5)]:
        print(f"  {int(e):7d}  {int(n):5d}  {wall * 1e3:7.1f}  {ro * 1e3:10.1f}  {tr * 1e3:11.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--agents", type=int, default=5)
    ap.add_argument("--step-episodes", type=int, default=2, help="episodes of the (slow) step schedule")
    args = ap.parse_args()
    bench("episode", args.episodes, args.steps, args.agents)
    bench("step", args.step_episodes, args.steps, args.agents)


if __name__ == "__main__":
    main()
