"""consensus-swarm: consensus of networked multi-agent actor-critic learners, with and without
malicious agents, as distributed processes over Zenoh.

Installed under this one name: ``consensus_swarm.agent`` is the repository's ``agent/``,
``consensus_swarm.environment`` its ``environment/``, and so on (pyproject.toml's package-dir), so
a directory holding its own ``config.py`` or ``agent/`` does not shadow the tool."""
