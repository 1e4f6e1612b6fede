"""What a return is measured against, and the measurements that set it: the yardsticks of a world
and the peer a user would pick instead. It imports :mod:`experiments.store` only (its records and
intervals), and neither :mod:`experiments.running` nor :mod:`experiments.reports`.

* ``scoring``: the yardsticks of a run's world, so that a return reads as a normalised score
  (random 0, best 1): exact on the grid, recorded elsewhere (``experiments/store/yardsticks.csv``);
  ``swarm evaluate`` scores with it;
* ``spread``: the team return of random, still and scripted-oracle teams on simple_spread (mpe2's
  and VMAS's), the policies and the episode loops (``benchmarks/yardsticks.py``);
* ``speaker_listener``: the same for simple_speaker_listener, with guessing and deaf listeners
  (``benchmarks/yardsticks_sl.py``);
* ``sb3_peer``: Stable-Baselines3 PPO with one shared policy on mpe2's simple_spread, scored
  against ``spread``'s yardsticks (``benchmarks/peer_sb3.py``; extra ``peer``);
* ``learning``: one run of the ``ppo`` learner on simple_spread scored the same way: curve, score,
  speed (``benchmarks/ppo_spread.py``);
* ``returns``: what they share: a mean's interval, the normalised score and its paired bootstrap
  interval.

The scripts in ``benchmarks/`` are their command lines; each pins the arithmetic first
(:func:`runtime.arithmetic.pin_from_environment`), which these modules, imported by tests and
scripts alike, leave to them.
"""
