"""The ``swarm`` command line: every command, and the options made from the configuration models."""
