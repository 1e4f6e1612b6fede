# The study of docs/speaker-listener/goal-per-copy-listener: a goal per copy of the world, the listener malicious
# (../README.md says what it asks, report.md what it found). To run it again, or continue it:
#   swarm reproduce docs/speaker-listener/goal-per-copy-listener/study.yaml --out runs/goal-per-copy-listener --jobs 2
grid: navigation
seeds: 5
run:
  episodes: 1000
  steps: 25
  transport: inproc
  env: vmas:simple_speaker_listener
  agents: 2
  learner: ppo
  worlds: 64
  ppo-actor-lr: 0.001
  ppo-critic-lr: 0.002
  ppo-epochs: 10
  ppo-reward-lr: 0.002
axes:
  aggregator: [metropolis]
  share: ["critic,reward"]
  malicious: [1:adversarial, 1:byzantine]
