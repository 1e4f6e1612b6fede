"""Studies made of many runs: the grids of ``swarm reproduce`` and the reports of ``swarm report``,
and the yardsticks a return is read against, in four packages, each importing only those before it
(tests/test_layout.py):

* :mod:`experiments.store`: what a study keeps and reads back: a run's compact Parquet record
  (``records``), runs read from directories or records (``data``), one number per run
  (``measures``), intervals over seeds (``stats``), the paper's own numbers (``paper``);
* :mod:`experiments.evaluation`: the yardsticks of a run's world (``scoring``, for ``swarm
  evaluate``), the scripted teams and the SB3 peer that measure them (``spread``,
  ``speaker_listener``, ``sb3_peer``) and the ``ppo`` learner's run scored by them (``learning``);
* :mod:`experiments.running`: which runs make a study (``grids``), ``swarm reproduce``
  (``runner``), and where the runs execute, here or on Ray (``executors``);
* :mod:`experiments.reports`: which report a directory gets (``report``), the four reports
  (``paper_report`` with ``paper_tables`` and ``paper_findings``, ``attacks_report``,
  ``resilience_report``, ``world_report``), what they share (``report_parts``, ``markdown``), their
  pictures (``figures``, ``pictures``) and the normalised-score pages (``scores``).
"""
