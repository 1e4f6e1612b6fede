"""The ``swarm`` script's entry point: the arithmetic is pinned before anything imports torch.

``swarm.cli`` imports the whole tool (torch with it), so the script starts here, where nothing
heavy is imported yet, pins the kernels the command line asks for (runtime/arithmetic.py), and
only then loads the commands.
"""

from __future__ import annotations

import sys


def main() -> None:
    from consensus_swarm.runtime.arithmetic import choose

    choose(sys.argv[1:])
    from consensus_swarm.swarm.cli import main as cli_main

    cli_main()
