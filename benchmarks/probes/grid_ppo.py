"""The grid under both learners: how many environment steps each needs to reach the paper learner's plateau.

    python benchmarks/probes/grid_ppo.py [--seeds 3] [--paper-episodes 40] [--ppo-rounds 40] [--worlds 4] [--json FILE]

What is measured. The paper's setting (5 agents, complete graph, Manhattan reward, 1000-step
episodes), in one process, per seed: the ``paper`` learner for ``--paper-episodes`` episodes and the
``ppo`` learner for ``--ppo-rounds`` rounds of ``--worlds`` copies. The *plateau level* is the paper
learner's team reward over the last quarter of its episodes, averaged over the seeds. For each
learner and seed: the environment steps (one step of the 5 agents in one copy counts once) until
its 5-episode (5-round) moving mean of the team reward first reaches that level, or none within
the budget; and its own last-quarter level. Nothing is asserted: the figures are printed (and
written as JSON with ``--json``).
"""

from __future__ import annotations

from consensus_swarm.runtime.arithmetic import pin_from_environment

pin_from_environment()  # before numpy and torch: the arithmetic a swarm run computes with (runtime/arithmetic.py)

import argparse
import json
import time
from pathlib import Path

import numpy as np

from consensus_swarm.config import RunConfig
from consensus_swarm.coordinator.inproc import InProcessRunner

STEPS = 1000


def curve(cfg: RunConfig) -> tuple[list[float], float]:
    runner, started = InProcessRunner(cfg), time.perf_counter()
    rewards = [float(np.mean([row["reward"] for row in runner.run_episode(e).rows])) for e in range(cfg.episodes)]
    return rewards, time.perf_counter() - started


def steps_to(rewards: list[float], level: float, per_round: int, window: int = 5) -> int | None:
    moving = np.convolve(rewards, np.ones(window) / window, mode="valid")
    hit = np.flatnonzero(moving >= level)
    return None if not len(hit) else int((hit[0] + window) * per_round)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--paper-episodes", type=int, default=40)
    ap.add_argument("--ppo-rounds", type=int, default=40)
    ap.add_argument("--worlds", type=int, default=4)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    runs = {"paper": [], "ppo": []}
    for seed in range(a.seeds):
        runs["paper"].append(curve(RunConfig(agents=5, steps=STEPS, episodes=a.paper_episodes, seed=seed)))
        runs["ppo"].append(curve(RunConfig(agents=5, steps=STEPS, episodes=a.ppo_rounds, seed=seed, learner="ppo",
                                           worlds=a.worlds)))
        print(f"seed {seed}: paper {runs['paper'][-1][1]:.0f} s, ppo {runs['ppo'][-1][1]:.0f} s", flush=True)
    quarter = lambda r: float(np.mean(r[-max(len(r) // 4, 1):]))  # noqa: E731
    level = float(np.mean([quarter(r) for r, _ in runs["paper"]]))
    out = {"plateau_level": level, "steps_per_episode": STEPS, "worlds": a.worlds, "learners": {}}
    for name, per_round in (("paper", STEPS), ("ppo", STEPS * a.worlds)):
        reached = [steps_to(r, level, per_round) for r, _ in runs[name]]
        out["learners"][name] = {"steps_to_plateau": reached, "last_quarter": [quarter(r) for r, _ in runs[name]],
                                 "seconds": [s for _, s in runs[name]], "curves": [r for r, _ in runs[name]]}
        print(f"{name:>5}: steps to the paper learner's plateau ({level:.1f}) {reached}; own last quarter "
              f"{[round(quarter(r), 1) for r, _ in runs[name]]}; {np.mean([s for _, s in runs[name]]):.0f} s a run")
    if a.json:
        a.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
