# The study of docs/navigation/n3: the paper's learner on mpe2's simple_spread, 3 agents
# (../README.md says what it asks, report.md what it found). To run it again, or continue it:
#   swarm reproduce docs/navigation/n3/study.yaml --out runs/n3 --jobs 2
grid: navigation
seeds: 5
run:
  episodes: 150
  steps: 200
  transport: inproc
  env: mpe:simple_spread
  agents: 3
axes:
  aggregator: [none, metropolis, trimmed-mean]
  share: ["critic,reward"]
  malicious: [0:adversarial, 0:byzantine]
