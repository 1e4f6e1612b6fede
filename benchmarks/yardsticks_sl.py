"""Measures the yardsticks of simple_speaker_listener: what random, still, guessing and scripted-oracle pairs score.

    python benchmarks/yardsticks_sl.py --help

The code, and what it measures, is :mod:`experiments.evaluation.speaker_listener`'s.
"""

from __future__ import annotations

from consensus_swarm.runtime.arithmetic import pin_from_environment

pin_from_environment()  # before numpy and torch: the arithmetic a swarm run computes with (runtime/arithmetic.py)

import sys

from consensus_swarm.experiments.evaluation.speaker_listener import main

if __name__ == "__main__":
    sys.exit(main())
