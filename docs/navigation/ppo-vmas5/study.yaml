# The study of docs/navigation/ppo-vmas5: the ppo learner on VMAS's simple_spread, 5 agents
# (../README.md says what it asks, report.md what it found). To run it again, or continue it:
#   swarm reproduce docs/navigation/ppo-vmas5/study.yaml --out runs/ppo-vmas5 --jobs 2
grid: navigation
seeds: 3
run:
  episodes: 250
  steps: 25
  transport: inproc
  env: vmas:simple_spread
  agents: 5
  learner: ppo
  worlds: 64
axes:
  aggregator: [metropolis, trimmed-mean, none]
  share: ["critic,reward"]
  malicious: [0:adversarial, 0:byzantine]
