env: vmas:simple_spread
env_options: {}
continuous_actions: false
agents: 3
grid_size: 6
episodes: 782
steps: 25
worlds: 512
episode_end: fixed
reward: manhattan
n_norm: 5.0
topology:
  name: complete-3
  agents: 3
  edges:
  - [0, 1]
  - [0, 2]
  - [1, 2]
malicious: []
adversary_targets: null
adversary_consensus: skip
byzantine_scale: -10.0
byzantine_noise: null
faulty_params: null
seed: 0
save_trajectories: false
transport: zenoh
listen: null
timeout: 120.0
liveness: 5.0
hang_timeout: 60.0
aggregator: metropolis
trim: 1
clip: 1.0
detect: true
detect_threshold: 3.0
detect_rounds: 5
isolate: false
round_timeout: null
param_limit: 1000000.0
rollout: auto
learner: ppo
learning:
  schedule: episode
  hidden: 30
  actor_lr: 0.001
  critic_lr: 0.01
  reward_lr: 0.01
  gamma: 0.95
  reward_steps: 100
  critic_steps: 100
  actor_steps: 10
  epsilon_start: 0.5
  epsilon_episodes: 10
  epsilon_final: 0.01
ppo:
  hidden: 64
  actor_lr: 0.001
  critic_lr: 0.002
  reward_lr: 0.002
  gamma: 0.99
  gae_lambda: 0.95
  bootstrap: false
  clip: 0.2
  epochs: 10
  minibatches: 4
  reward_epochs: 10
  entropy: 0.01
  max_grad_norm: 0.5
  normalise: true
  norm_rate: 0.01
  log_std: 0.0
  anneal: false
changes: []
