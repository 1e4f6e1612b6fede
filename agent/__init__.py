"""One agent: its networks, its learner and the consensus maths, with no I/O.

* networks and policy: :mod:`agent.networks` (actor, critic, reward network), :mod:`agent.policy`;
* learners: :mod:`agent.base` (what every learner shares), :mod:`agent.paper` (the paper's),
  :mod:`agent.ppo` (the ``ppo`` learner), :mod:`agent.learners` (every learner's description, by
  name: the one a run uses), :mod:`agent.settings` (their settings), :mod:`agent.optim` (Adam);
* consensus: :mod:`agent.consensus` (averaging, eq. 4, and its measures), :mod:`agent.aggregators`
  (Metropolis and the resilient aggregators), :mod:`agent.detection`;
* behaviours: :mod:`agent.behaviours` (cooperative and the adversary kinds);
* :mod:`agent.driver`: the agent's side of an episode, driven by either transport.
"""
