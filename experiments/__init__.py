"""Studies made of many runs: the grids of ``swarm reproduce`` and the reports of ``swarm report``."""
