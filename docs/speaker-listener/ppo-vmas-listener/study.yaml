# The study of docs/speaker-listener/ppo-vmas-listener: the same, the listener malicious
# (../README.md says what it asks, report.md what it found). To run it again, or continue it:
#   swarm reproduce docs/speaker-listener/ppo-vmas-listener/study.yaml --out runs/ppo-vmas-listener --jobs 2
# It ran before the world drew a goal per copy: these settings now make that world, not its one goal per round
# (env_options: {shared_goal: true}, which a study cannot set; ../README.md). The manifest is the same.
grid: navigation
seeds: 5
run:
  episodes: 300
  steps: 25
  transport: inproc
  env: vmas:simple_speaker_listener
  agents: 2
  learner: ppo
  worlds: 64
axes:
  aggregator: [metropolis]
  share: ["critic,reward"]
  malicious: [1:adversarial, 1:byzantine]
