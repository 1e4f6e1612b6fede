# Every adversary kind (swarm reproduce --grid attacks): the cooperative baseline and a malicious
# agent (agent 0) of each kind x both training schedules (episode, then step) x the complete graph
# of 5 and the ring of 5, fixed episodes; the step schedule, a consensus round per step, with its
# own, shorter budget (step-schedule). Runs are MODE__SCHEDULE__GRAPH__seedS.
grid: attacks
seeds: 5
run:
  episodes: 200
  steps: 1000
  transport: zenoh
  reward: manhattan
axes:
  malicious: ["0:greedy", "0:adversarial", "0:strategic", "0:faulty", "0:byzantine"]
step-schedule: {episodes: 30, steps: 200}
quick: {seeds: 2, episodes: 6, steps: 60, step-schedule.episodes: 2, step-schedule.steps: 30}
