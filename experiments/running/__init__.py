"""Running a study: which runs make it (``grids``), ``swarm reproduce`` (``runner``: resumable,
a record per run) and where the runs execute, in local processes or on Ray (``executors``). It
imports :mod:`experiments.store`, never :mod:`experiments.reports`."""
