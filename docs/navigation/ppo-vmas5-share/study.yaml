# The study of docs/navigation/ppo-vmas5-share: the ppo learner on VMAS's simple_spread, 5 agents,
# 10M world steps a run, private actors against actors in the consensus (with the agent's index),
# under no consensus, Metropolis and trimmed-mean, with agent 0 cooperative, adversarial or byzantine
# (../README.md says what it asks, report.md what it found so far). To continue it (a swarm run
# interrupted goes on from its last checkpoint):
#   swarm reproduce docs/navigation/ppo-vmas5-share/study.yaml --out runs/ppo-vmas5-share
grid: navigation
seeds: 5
run:
  episodes: 781
  steps: 25
  transport: zenoh
  env: vmas:simple_spread
  agents: 5
  learner: ppo
  worlds: 512
  ppo-actor-lr: 0.001
  ppo-critic-lr: 0.002
  ppo-epochs: 10
  ppo-reward-lr: 0.002
  agent-index: true
axes:
  aggregator: [metropolis, trimmed-mean, none]
  share: ["critic,reward", "actor,critic,reward"]
  malicious: [0:adversarial, 0:byzantine]
attack-alone: true
