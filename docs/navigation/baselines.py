"""simple_spread's reward under two fixed policies, the yardsticks of docs/navigation/README.md.

``python docs/navigation/baselines.py N``: every agent stands still (action 0, no move) or acts
uniformly at random, 20 episodes of 200 steps (the study's max_cycles), the scenario's defaults
otherwise; prints the team reward per episode as swarm reports it (the mean of the agents'
episode rewards) with its 95% interval over the episodes.
"""

import sys

import numpy as np
from mpe2.all_modules import mpe_environments

simple_spread = mpe_environments["mpe/simple_spread_v4"]

n, episodes = int(sys.argv[1]), 20
for name in ("still", "random"):
    rng = np.random.default_rng(0)
    team = []
    for e in range(episodes):
        env = simple_spread.parallel_env(N=n, max_cycles=200, continuous_actions=False)
        obs, _ = env.reset(seed=e)
        total = 0.0
        while env.agents:
            acts = {a: (0 if name == "still" else int(rng.integers(5))) for a in env.agents}
            obs, rew, term, trunc, _ = env.step(acts)
            total += float(np.mean(list(rew.values())))
        team.append(total)
        env.close()
    print(n, name, f"team reward per episode (the mean of the agents, as swarm reports it) {np.mean(team):.1f} ± "
                   f"{1.96*np.std(team, ddof=1)/np.sqrt(episodes):.1f}")
