# The study of docs/navigation/ppo-vmas3-share: the learning target of the ppo learner with its actors in
# the consensus, VMAS's simple_spread, 3 agents, 10M world steps a run, 5 seeds (../README.md says what
# it asks, report.md what the runs' training rewards were; the greedy scores are in ../README.md). To
# run it again, or continue it (a swarm run interrupted goes on from its last checkpoint):
#   swarm reproduce docs/navigation/ppo-vmas3-share/study.yaml --out runs/ppo-vmas3-share
grid: navigation
seeds: 5
run:
  episodes: 781
  steps: 25
  transport: zenoh
  env: vmas:simple_spread
  agents: 3
  learner: ppo
  worlds: 512
  ppo-actor-lr: 0.001
  ppo-critic-lr: 0.002
  ppo-epochs: 10
  ppo-reward-lr: 0.002
axes:
  aggregator: [metropolis]
  share: ["actor,critic,reward"]
  malicious: []
