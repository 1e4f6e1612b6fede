from consensus_swarm.swarm.entry import main

main()
