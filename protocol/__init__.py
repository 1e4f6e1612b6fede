"""The wire protocol shared by every process of the swarm (key expressions and messages)."""
