"""``swarm report``: which report a directory gets (``report``), the paper, attacks, resilience and
world reports, their shared parts (``report_parts``, ``markdown``), their figures (``figures``,
``pictures``) and the normalised-score pages (``scores``); read from :mod:`experiments.store`."""
