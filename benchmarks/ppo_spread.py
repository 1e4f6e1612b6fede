"""The ppo learner on cooperative navigation against its yardsticks: learning curve, score, speed.

    python benchmarks/ppo_spread.py [--env mpe:simple_spread] [--budget 400000] [--worlds 80] [--seed 0]
                                    [--continuous] [--aggregator metropolis] [--ppo JSON] [--json FILE]

What is measured. One run of ``--learner ppo`` in one process (the swarm gives the same numbers:
tests/test_swarm.py) on ``--env`` with 3 agents and 25-step episodes, ``--worlds`` copies a round,
for ``--budget`` world steps (one step of every agent in one copy counts once, as in
``peer_sb3.py``): the team reward of every round (the mean over the agents and copies of each
episode's return: the tool's ``episodes.csv``), the normalised score of the last 10 % of the rounds
(random 0, scripted oracle 1, from ``yardsticks.py`` on the same world, 1000 episodes) with its
95 % interval over those rounds (successive rounds of one run are not independent: it is the
spread within the run; the spread over seeds is a study's), the wall time, world steps per second, and the fraction of the time
spent inside the world's own step (the batched world's ``step``, timed around every call).
The returns are those of the policy as it trains (sampled actions), not of a separate evaluation.
Nothing is asserted: the figures are printed (and written as JSON with ``--json``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]

from config import RunConfig  # noqa: E402
from coordinator.inproc import InProcessRunner  # noqa: E402
from experiments.store.stats import Stat  # noqa: E402

STEPS = 25


def measure(env: str, budget: int, worlds: int, seed: int, continuous: bool, aggregator: str, ppo: dict | None = None,
            every: int = 10) -> dict:
    import yardsticks

    rounds = max(budget // (worlds * STEPS), 1)
    cfg = RunConfig(env=env, agents=3, steps=STEPS, episodes=rounds, learner="ppo", worlds=worlds, seed=seed,
                    continuous_actions=continuous, aggregator=aggregator, ppo=ppo or {})
    runner = InProcessRunner(cfg)
    world, stepping = runner.world, [0.0]
    step = world.step

    def timed(*args):
        start = time.perf_counter()
        try:
            return step(*args)
        finally:
            stepping[0] += time.perf_counter() - start

    world.step = timed
    name = env + ("/continuous" if continuous else "")
    sticks = yardsticks.yardsticks(name, 1000, 0)
    random_, oracle = sticks["policies"]["random"]["mean"], sticks["policies"]["oracle"]["mean"]
    curve, started = [], time.perf_counter()
    for e in range(rounds):
        result = runner.run_episode(e)
        curve.append(float(np.mean([row["reward"] for row in result.rows])))
        if e % every == 0 or e == rounds - 1:
            print(f"round {e + 1}/{rounds}  {(e + 1) * worlds * STEPS:>9} steps  team reward {curve[-1]:9.3f}  "
                  f"normalised {(curve[-1] - random_) / (oracle - random_):6.3f}  {time.perf_counter() - started:7.1f} s",
                  flush=True)
    wall = time.perf_counter() - started
    tail = np.array(curve[-max(len(curve) // 10, 1):])
    score = (tail - random_) / (oracle - random_)
    stat = Stat.of(score)
    hw = stat.half_width or 0.0
    mean, low, high = stat.mean, stat.mean - hw, stat.mean + hw
    return {
        "env": name,
        "ppo": cfg.ppo.model_dump(),
        "budget_world_steps": rounds * worlds * STEPS,
        "worlds": worlds,
        "rounds": rounds,
        "seed": seed,
        "aggregator": aggregator,
        "random": random_,
        "oracle": oracle,
        "team_reward_last_tenth": float(tail.mean()),
        "normalised_last_tenth": {"mean": mean, "low": low, "high": high, "rounds": len(tail)},
        "wall_seconds": wall,
        "world_steps_per_second": rounds * worlds * STEPS / wall,
        "fraction_in_world_step": stepping[0] / wall,
        "curve": curve,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="mpe:simple_spread", choices=["mpe:simple_spread", "vmas:simple_spread"])
    ap.add_argument("--budget", type=int, default=400_000, help="world steps of training")
    ap.add_argument("--worlds", type=int, default=80, help="copies per round")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--continuous", action="store_true", help="Box actions")
    ap.add_argument("--aggregator", default="metropolis")
    ap.add_argument("--ppo", type=json.loads, default={}, help='ppo settings as JSON, e.g. \'{"epochs": 10}\'')
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    out = measure(a.env, a.budget, a.worlds, a.seed, a.continuous, a.aggregator, a.ppo)
    n = out["normalised_last_tenth"]
    print(f"{out['env']}: {out['budget_world_steps']} world steps in {out['wall_seconds']:.0f} s "
          f"({out['world_steps_per_second']:.0f} steps/s, {100 * out['fraction_in_world_step']:.1f} % in the world's step); "
          f"last tenth: team reward {out['team_reward_last_tenth']:.3f}, normalised {n['mean']:.3f} [{n['low']:.3f}, "
          f"{n['high']:.3f}]")
    if a.json:
        a.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
