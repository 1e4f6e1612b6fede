"""The worlds a run is played in, and the environment's side of an episode.

* the paper's grid: :mod:`environment.grid` (dynamics), :mod:`environment.rewards` (the immediate
  rewards, eqs. 8-12), :mod:`environment.grid_parallel_env` (the grid as a PettingZoo ParallelEnv);
* other worlds behind one interface (:mod:`environment.world`): any PettingZoo ParallelEnv
  (:mod:`environment.parallel_world`), mpe2's particle worlds (:mod:`environment.mpe`), VMAS scenarios
  (:mod:`environment.vmas`), chosen by the configuration's ``env`` (:mod:`environment.registry`);
  B copies of a world per round (:mod:`environment.batch`);
* an episode: played whole by the world's owner (:mod:`environment.rollout`) or step by step
  (:mod:`environment.driver`), and what it leaves behind (:mod:`environment.metrics`).
"""

from consensus_swarm.environment.grid import GridWorld, StepResult, manhattan_distance, observe
from consensus_swarm.environment.rewards import REWARDS, make_reward

__all__ = ["GridWorld", "StepResult", "manhattan_distance", "observe", "REWARDS", "make_reward"]
