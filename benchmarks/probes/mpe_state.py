"""What making an mpe world's state from its step's observations saves, against asking mpe2's ``state()``.

    python benchmarks/probes/mpe_state.py [--copies 128] [--blocks 6]

The ``ppo`` learner's copies of ``mpe:simple_spread`` (3 agents, 25 steps, the time in the state), stepped
with uniform random actions; in alternating blocks of 2 episodes (50 steps) each copy's state is made
either from the observations its step returned (what the world does) or by mpe2's ``state()``, which
computes every observation again. Prints the median over the blocks of the time of
the copies' ``state()`` and ``step()`` per step, in ms. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import time
from types import SimpleNamespace

import numpy as np

from consensus_swarm.environment.parallel_world import random_actions
from consensus_swarm.environment.registry import make_batch


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--copies", type=int, default=128)
    ap.add_argument("--blocks", type=int, default=6)
    args = ap.parse_args(argv)
    cfg = SimpleNamespace(env="mpe:simple_spread", env_options={}, agents=3, steps=25, seed=4, continuous_actions=False,
                          learner="ppo", worlds=args.copies)
    batch = make_batch(cfg)
    rng = np.random.default_rng(0)
    alive = np.ones(args.copies, dtype=bool)
    times: dict[bool, list[tuple[float, float]]] = {True: [], False: []}
    for _ in range(args.blocks):
        for from_observations in (True, False):
            for world in batch.worlds:
                world._state_is_observations = from_observations
            in_state = in_step = 0.0
            for episode in range(2):
                batch.reset(episode)
                for _ in range(cfg.steps):
                    t = time.perf_counter()
                    batch.state()
                    in_state += time.perf_counter() - t
                    actions = random_actions(batch.spaces, rng, args.copies)
                    t = time.perf_counter()
                    batch.step(actions, alive)
                    in_step += time.perf_counter() - t
            times[from_observations].append((1e3 * in_state / (2 * cfg.steps), 1e3 * in_step / (2 * cfg.steps)))
    for from_observations, label in ((True, "from the step's observations"), (False, "mpe2's state()")):
        state, step = np.median(np.array(times[from_observations]), axis=0)
        print(f"{args.copies} copies, state {label}: state() {state:.2f} ms, step() {step:.2f} ms a step")


if __name__ == "__main__":
    main()
