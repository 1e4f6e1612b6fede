"""The coordinator: run configuration, runners, outputs and the ``swarm`` command line."""
