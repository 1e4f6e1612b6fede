"""Measures the ppo learner on cooperative navigation against its yardsticks: learning curve, score, speed.

    python benchmarks/ppo_spread.py --help

The code, and what it measures, is :mod:`experiments.evaluation.learning`'s.
"""

from __future__ import annotations

from consensus_swarm.runtime.arithmetic import pin_from_environment

pin_from_environment()  # before numpy and torch: the arithmetic a swarm run computes with (runtime/arithmetic.py)

import sys

from consensus_swarm.experiments.evaluation.learning import main

if __name__ == "__main__":
    sys.exit(main())
