# The study of docs/speaker-listener/ppo-vmas: the ppo learner on VMAS's simple_speaker_listener, the speaker malicious
# (../README.md says what it asks, report.md what it found). To run it again, or continue it:
#   swarm reproduce docs/speaker-listener/ppo-vmas/study.yaml --out runs/ppo-vmas --jobs 2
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
  aggregator: [metropolis, none]
  share: ["critic,reward"]
  malicious: [0:adversarial, 0:byzantine]
