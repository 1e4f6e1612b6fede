# The paper's section IV (swarm reproduce --grid paper): the immediate rewards (8) Manhattan, (9)
# Euclidean, (10) n-norm with n = 5, (11) Chebyshev as printed, (12) combined and the true
# Chebyshev reward, each without a malicious agent and with one (agent 0, the paper's Agent 1) of
# every kind, on the complete graph of 5 agents, episode schedule. An episode-end of fixed and
# consensus adds the same runs with episodes that end at consensus, to measure what early ending
# does. Runs are REWARD__MODE__END__seedS; the axes vary in this order, the last fastest.
grid: paper
seeds: 5
run:
  episodes: 200
  steps: 1000
  transport: zenoh
axes:
  episode-end: [fixed]
  reward: [manhattan, euclidean, n-norm, chebyshev, combined, chebyshev-true]
  malicious: ["0:greedy", "0:adversarial"]
quick: {seeds: 2, episodes: 6, steps: 60}
