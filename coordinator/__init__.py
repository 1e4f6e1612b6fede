"""The coordinator: the runners and what a run writes.

:mod:`coordinator.inproc` (one process) and :mod:`coordinator.swarm` (the processes over Zenoh)
run a configuration (:mod:`config`); :mod:`coordinator.results` assembles an episode's results the
same way for both, :mod:`coordinator.outputs` writes the run directory, :mod:`coordinator.progress`
its progress bar, :mod:`coordinator.tensorboard` optional event files. On the swarm:
:mod:`coordinator.children` (the child processes), :mod:`coordinator.recovery` (when one dies),
:mod:`coordinator.commands` (answering ``swarm status``, ``inject``, ``topology apply``) and
:mod:`coordinator.client` (asking them). The ``swarm`` command line is the :mod:`swarm` package.
"""
