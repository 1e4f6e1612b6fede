# Another world (swarm reproduce --grid navigation; default MPE's cooperative navigation), its
# agents on the complete graph: the cooperative agents without consensus (aggregator none: each
# learns alone) and with it, and a malicious agent of each kind under every other aggregator
# (trimmed-mean with H = 1 needs 4 agents or more: with fewer its runs are left out). attack-alone
# runs each kind under none too (the harm a malicious agent does through the world alone). Each
# set of shared networks (share) is an axis of its own; none, where sharing is moot, runs once,
# with the first; agent-index applies where the actor is shared. Runs are
# MODE__AGGREGATOR__WORLD-N__seedS, with __SHARE after the aggregator (actor-critic-reward, and
# -index with agent-index) for the sets of networks other than the paper's.
grid: navigation
seeds: 5
run:
  episodes: 1000
  steps: 25
  transport: zenoh
  env: mpe:simple_spread
  agents: 5
  learner: paper
  worlds: 1
  agent-index: false
axes:
  aggregator: [none, metropolis, trimmed-mean]
  share: ["critic,reward"]
  malicious: ["0:adversarial", "0:byzantine"]
attack-alone: false
quick: {seeds: 2, episodes: 6, steps: 25}
