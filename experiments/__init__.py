"""Studies made of many runs: the grids of ``swarm reproduce`` and the reports of ``swarm report``.

* running: :mod:`experiments.grids` (which runs make a study), :mod:`experiments.runner`
  (``swarm reproduce``), :mod:`experiments.executors` (here or on Ray);
* storage: :mod:`experiments.records` (a run's compact Parquet record), :mod:`experiments.data`
  (runs read back from directories or records);
* numbers: :mod:`experiments.measures` (one number per run), :mod:`experiments.stats` (intervals
  over seeds), :mod:`experiments.paper` (the paper's own numbers);
* reports: :mod:`experiments.report` (which report a directory gets), the four reports
  (:mod:`experiments.paper_report` with :mod:`experiments.paper_tables` and
  :mod:`experiments.paper_findings`, :mod:`experiments.attacks_report`,
  :mod:`experiments.resilience_report`, :mod:`experiments.world_report`), what they share
  (:mod:`experiments.report_parts`, :mod:`experiments.markdown`), and their pictures
  (:mod:`experiments.figures`, :mod:`experiments.pictures`).
"""
