"""What a study keeps and reads back: records (``records``), runs and groups of runs (``data``),
one number per run (``measures``), intervals over seeds (``stats``) and the paper's own tables
(``paper``, from the CSV files beside it), and the recorded yardsticks of the worlds
(``yardsticks.csv``, read by :mod:`experiments.evaluation.scoring`). It imports nothing of :mod:`experiments.evaluation`,
:mod:`experiments.running` or :mod:`experiments.reports`."""
