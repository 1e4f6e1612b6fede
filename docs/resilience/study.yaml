# The study of docs/resilience: every adversary kind x every aggregator, on the complete graph of 5 and circulant-10
# (README.md says what it asks, report.md what it found). To run it again, or continue it:
#   swarm reproduce docs/resilience/study.yaml --out runs/resilience --jobs 2
grid: resilience
seeds: 5
run:
  episodes: 60
  steps: 1000
  transport: inproc
  reward: manhattan
axes:
  aggregator: [metropolis, trimmed-mean, median, clipped, projection]
  malicious: [0:greedy, 0:adversarial, 0:strategic, 0:faulty, 0:byzantine, 0:silent]
