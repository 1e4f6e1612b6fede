# The study of docs/speaker-listener/goal-per-copy: a goal per copy of the world, the speaker malicious, attacks alone too
# (../README.md says what it asks, report.md what it found). To run it again, or continue it:
#   swarm reproduce docs/speaker-listener/goal-per-copy/study.yaml --out runs/goal-per-copy --jobs 2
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
  aggregator: [metropolis, none]
  share: ["critic,reward"]
  malicious: [0:adversarial, 0:byzantine]
attack-alone: true
