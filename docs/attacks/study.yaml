# The study of docs/attacks: every adversary kind x both training schedules x the complete graph and the ring of 5
# (README.md says what it asks, report.md what it found). To run it again, or continue it:
#   swarm reproduce docs/attacks/study.yaml --out runs/attacks --jobs 2
grid: attacks
seeds: 5
run:
  episodes: 200
  steps: 1000
  transport: inproc
  reward: manhattan
axes:
  malicious: [0:greedy, 0:adversarial, 0:strategic, 0:faulty, 0:byzantine]
step-schedule:
  episodes: 30
  steps: 200
