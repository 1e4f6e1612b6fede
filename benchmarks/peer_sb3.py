"""Measures the peer a user would pick instead: Stable-Baselines3 PPO, one policy shared by the agents, on mpe2 simple_spread.

    python benchmarks/peer_sb3.py --help

The code, and what it measures, is :mod:`experiments.evaluation.sb3_peer`'s.
"""

from __future__ import annotations

from consensus_swarm.runtime.arithmetic import pin_from_environment

pin_from_environment()  # before numpy and torch: the arithmetic a swarm run computes with (runtime/arithmetic.py)

import sys

from consensus_swarm.experiments.evaluation.sb3_peer import main

if __name__ == "__main__":
    sys.exit(main())
