"""Cost of one consensus round's aggregation and detection, per aggregator, in one agent.

The parameters are those of the shared networks of 5 agents (hidden 30): what an agent of the
default run aggregates at each round (both networks: the step schedule's round). Compare with
the swarm's consensus round latency (benchmarks/bench_swarm.py: publish -> all neighbours' in).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from consensus_swarm.agent.aggregators import Aggregator, aggregate
from consensus_swarm.agent.behaviours import shared_shapes
from consensus_swarm.agent.detection import scores
from consensus_swarm.topologies import complete


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=300)
    ap.add_argument("--states", type=int, default=1000, help="states the projection aggregator evaluates (an episode's)")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    shapes = shared_shapes(args.agents, 30)
    params = {j: {k: rng.normal(size=s).astype(np.float32) for k, s in shapes.items()} for j in range(args.agents)}
    row = complete(args.agents).weights[0]
    received = {j: params[j] for j in range(1, args.agents)}
    states = rng.normal(size=(args.states, args.agents))
    size = sum(int(np.prod(s)) for s in shapes.values())
    print(f"{args.agents} agents, {len(received)} neighbours, {size} parameters per round, {args.rounds} rounds")
    for agg in (
        Aggregator(),
        Aggregator(aggregator="trimmed-mean", trim=1),
        Aggregator(aggregator="median"),
        Aggregator(aggregator="clipped", clip=1.0),
        Aggregator(aggregator="projection", trim=1),
    ):
        t0 = time.perf_counter()
        for _ in range(args.rounds):
            aggregate(agg, row, 0, params[0], received, states)
        us = (time.perf_counter() - t0) / args.rounds * 1e6
        print(f"  {agg.label:16s} {us:9.1f} us per round")
    t0 = time.perf_counter()
    for _ in range(args.rounds):
        scores(params[0], received)
    print(f"  {'detection':16s} {(time.perf_counter() - t0) / args.rounds * 1e6:9.1f} us per round (scores of every neighbour)")


if __name__ == "__main__":
    main()
