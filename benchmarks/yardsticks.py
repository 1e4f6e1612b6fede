"""Measures the yardsticks of simple_spread: what random, still and scripted-oracle teams score.

    python benchmarks/yardsticks.py --help

The code, and what it measures, is :mod:`experiments.evaluation.spread`'s.
"""

from __future__ import annotations

from consensus_swarm.runtime.arithmetic import pin_from_environment

pin_from_environment()  # before numpy and torch: the arithmetic a swarm run computes with (runtime/arithmetic.py)

import sys

from consensus_swarm.experiments.evaluation.spread import main

if __name__ == "__main__":
    sys.exit(main())
