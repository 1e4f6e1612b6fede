# The study of docs/navigation/ppo-vmas3: the ppo learner on VMAS's simple_spread, 3 agents
# (../README.md says what it asks, report.md what it found). To run it again, or continue it:
#   swarm reproduce docs/navigation/ppo-vmas3/study.yaml --out runs/ppo-vmas3 --jobs 2
grid: navigation
seeds: 5
run:
  episodes: 250
  steps: 25
  transport: inproc
  env: vmas:simple_spread
  agents: 3
  learner: ppo
  worlds: 64
axes:
  aggregator: [metropolis, none]
  share: ["critic,reward"]
  malicious: [0:adversarial, 0:byzantine, 0:strategic]
