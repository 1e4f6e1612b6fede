"""What a study keeps and reads back: records (``records``), runs and groups of runs (``data``),
one number per run (``measures``), intervals over seeds (``stats``) and the paper's own tables
(``paper``, from the CSV files beside it). It imports nothing of :mod:`experiments.running` or
:mod:`experiments.reports`."""
