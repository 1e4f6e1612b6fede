"""``python -m consensus_swarm``: the ``swarm`` command."""

from consensus_swarm.swarm.entry import main

main()
