"""What each part of the scripted oracle is worth on simple_spread: the oracle with a part taken away.

    python benchmarks/probes/oracle_ablations.py [--world mpe:simple_spread] [--episodes 1000] [--seed 0] [--json FILE]

What is measured. The team return per episode (``benchmarks/yardsticks.py``'s: the mean over the agents of each
one's summed reward) of the scripted oracle of ``benchmarks/yardsticks.py`` and of variants of it, each with one
part changed, all on the same ``--episodes`` episodes (the reported seeds of ``benchmarks/yardsticks.py``, so the
full oracle's figure is the one every score is normalised by), and of the uniform-random team. Each is
given normalised (random 0, full oracle 1) with a paired bootstrap 95 % interval (the policies meet the
same initial configurations). The variants:

* ``no-separation``: two assigned landmarks closer than the agents' overlap are not given targets
  pushed apart: both agents go for their landmark and may sit on each other;
* ``fixed``: the assignment made at the first step and kept (the oracle recomputes it every step, or
  not, as ``benchmarks/yardsticks.py`` chose on its tuning episodes);
* ``nearest``: no assignment at all: every agent heads for its nearest landmark (no coordination: two
  agents may share a landmark and leave one uncovered), with the oracle's separation and controller;
* ``by-index``: agent i always heads for landmark i (a convention that needs no coordination and
  never sends two agents to one landmark, but ignores where they start), with the oracle's separation
  and controller;
* ``greedy-pd``: the full plan, but the controller without its damping term (kd 0): it overshoots.

It says how much of the oracle's score comes from coordinating who goes where and how much from
steering, so a learner's score can be read against policies with known shortcomings. Nothing is
asserted; the figures are printed (and written as JSON with ``--json``). About 70 s per policy on
mpe2 (one episode at a time), a second or two on VMAS.
"""

from __future__ import annotations

from consensus_swarm.runtime.arithmetic import pin_from_environment

pin_from_environment()  # before numpy and torch: the arithmetic a swarm run computes with (runtime/arithmetic.py)

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from consensus_swarm.experiments.evaluation import spread as y
from consensus_swarm.experiments.evaluation.returns import bootstrap_normalised, normalised


class NearestOracle(y.OraclePolicy):
    """The oracle's controller and separation, but every agent picks its own nearest landmark."""

    def assign(self, pos, landmarks):
        d = np.linalg.norm(pos[:, :, None, :] - landmarks[:, None, :, :], axis=-1)  # (B, agents, landmarks)
        return d.argmin(-1)


class ByIndexOracle(y.OraclePolicy):
    """The oracle's controller and separation, agent i always assigned landmark i."""

    def assign(self, pos, landmarks):
        return np.broadcast_to(np.arange(pos.shape[1]), pos.shape[:2]).copy()


def variants(world: str) -> dict[str, tuple[type, dict]]:
    """Name -> (policy class, its OraclePolicy keywords) for ``world``; ``oracle`` is benchmarks/yardsticks.py's own."""
    gains = dict(y.ORACLE_GAINS[world])
    mode = chosen_mode(world)
    return {
        "oracle": (y.OraclePolicy, dict(gains, mode=mode)),
        "no-separation": (y.OraclePolicy, dict(gains, mode=mode, separation=0.0)),
        "fixed": (y.OraclePolicy, dict(gains, mode="fixed")),
        "nearest": (NearestOracle, dict(gains, mode="per_step")),
        "by-index": (ByIndexOracle, dict(gains, mode="per_step")),
        "greedy-pd": (y.OraclePolicy, dict(gains, mode=mode, kd=0.0)),
    }


def chosen_mode(world: str, seed: int = 0) -> str:
    """The oracle's assignment mode as ``benchmarks/yardsticks.py`` picks it: the better on its tuning episodes."""
    engine = y.spec_of(world).engine
    tuning = {m: y.episode_returns(world, "oracle", y.TUNING_EPISODES[engine], seed, mode=m, tuning=True).mean()
              for m in ("per_step", "fixed")}
    return max(tuning, key=tuning.get)


def returns_of(world: str, cls: type, kwargs: dict, episodes: int, seed: int) -> np.ndarray:
    """Per-episode team returns of ``cls(**kwargs)`` on the reported episodes of ``seed``."""
    spec = y.spec_of(world)
    policy = cls(spec, np.random.default_rng([seed, 99]), **kwargs)
    runner = y.run_mpe if spec.engine == "mpe" else y.run_vmas
    return runner(spec, policy, episodes, seed * y.SEED_STRIDE)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", default="mpe:simple_spread", choices=y.WORLDS)
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    torch.set_num_threads(1)  # as the yardsticks are measured (experiments.evaluation.spread.main)

    t0 = time.time()
    random = y.episode_returns(args.world, "random", args.episodes, args.seed)
    table = {}
    for name, (cls, kwargs) in variants(args.world).items():
        table[name] = returns_of(args.world, cls, kwargs, args.episodes, args.seed)
    oracle = table["oracle"]
    r_random, r_oracle = random.mean(), oracle.mean()
    print(f"{args.world}, {args.episodes} episodes, seed {args.seed}: random {r_random:.3f}, oracle {r_oracle:.3f}")
    out = {"world": args.world, "episodes": args.episodes, "seed": args.seed, "random": float(r_random), "policies": {}}
    for name, r in table.items():
        lo, hi = bootstrap_normalised(r, random, oracle, args.seed)
        score = normalised(r.mean(), r_random, r_oracle)
        out["policies"][name] = {"team_return": float(r.mean()), "normalised": score, "normalised_95": [lo, hi]}
        print(f"  {name:14s} team return {r.mean():8.3f}   normalised {score:6.3f} [{lo:.3f}, {hi:.3f}]")
    out["wall_seconds"] = time.time() - t0
    print(f"{out['wall_seconds']:.0f} s")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
