# The study of docs/reproduction/rerun: the paper's grid, fixed and consensus-ending episodes, 5 seeds
# (README.md says what it asks, report.md what it found). To run it again, or continue it:
#   swarm reproduce docs/reproduction/rerun/study.yaml --out runs/rerun --jobs 2
grid: paper
seeds: 5
run:
  episodes: 200
  steps: 1000
  transport: inproc
axes:
  episode-end: [fixed, consensus]
  reward: [manhattan, euclidean, n-norm, chebyshev, combined, chebyshev-true]
  malicious: [0:greedy, 0:adversarial]
