"""The tool from Python, as in a notebook: two runs, one of them with a byzantine agent, compared.

``consensus_swarm.swarm.api.run`` takes a configuration (a dict of config.yaml's fields, a YAML file or a
``RunConfig``) and a run directory, runs it as ``swarm run`` does (the same checks, the same
runner, the same files and numbers) and returns what it wrote: ``directory``, ``config``,
``summary`` (summary.json), ``episodes`` (episodes.csv's rows) and ``table(name)`` for any of its
CSV files as a pandas DataFrame.

    python examples/from_python.py [--episodes 10] [--out runs/from-python]

Import ``consensus_swarm.swarm.api`` before torch or numpy: it pins the arithmetic they compute with
(docs/algorithm.md, "Same numbers where"); in a notebook, make it the first import of the kernel.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import consensus_swarm.swarm.api as api  # before anything that imports torch or numpy (argparse and pathlib do not): see above


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--out", type=Path, default=Path("runs/from-python"))
    args = parser.parse_args()
    # One process for the whole run (transport inproc: the same numbers as the swarm of processes).
    base = {"agents": 3, "episodes": args.episodes, "steps": 20, "seed": 0,
            "transport": "inproc"}
    plain = api.run(base, args.out / "cooperative")
    attacked = api.run(base, args.out / "byzantine", malicious=["0:byzantine"])  # (a keyword as the option --malicious)
    for result in (plain, attacked):
        cooperative = result.summary["cooperative"]
        print(f"{result.directory.name:12s} team reward {result.summary['team']['mean_reward']:8.2f}, "
              f"cooperative agents' {cooperative['mean_reward']:8.2f}")
    consensus = attacked.table("consensus")
    last = consensus[(consensus["episode"] == consensus["episode"].max()) & (consensus["net"] == "critic")]
    print("the critics' disagreement in the last episode, with a byzantine agent 0:")
    print(last[["agent", "behaviour", "disagreement"]].to_string(index=False))


if __name__ == "__main__":
    main()
