# Every adversary kind against every aggregator (swarm reproduce --grid resilience): the
# cooperative baseline and a malicious agent (agent 0) of each kind x each aggregator (H = 1 for
# trimmed-mean and projection) x the complete graph of 5 and the circulant graph of 10, episode
# schedule, fixed episodes, detection on, a round timeout of 1 s for the silent kind. 60 episodes
# are 4.6x-8.6x the episode where its baseline reaches its plateau (docs/resilience/).
# Runs are MODE__AGGREGATOR__GRAPH__seedS.
grid: resilience
seeds: 5
run:
  episodes: 60
  steps: 1000
  transport: zenoh
  reward: manhattan
axes:
  aggregator: [metropolis, trimmed-mean, median, clipped, projection]
  malicious: ["0:greedy", "0:adversarial", "0:strategic", "0:faulty", "0:byzantine", "0:silent"]
quick: {seeds: 2, episodes: 6, steps: 60}
