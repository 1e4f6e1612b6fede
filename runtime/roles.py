"""The roles of a run's processes, by name: ``coordinator``, ``env``, ``agent/<i>``, ``operator``
(the commands that talk to a running coordinator: ``swarm status``, ``inject``, ``defend``, ``topology apply``)."""

from __future__ import annotations

import re

COORDINATOR, ENV, OPERATOR = "coordinator", "env", "operator"
_AGENT = re.compile(r"agent/(0|[1-9]\d*)")


def agent(i: int) -> str:
    """The role of agent ``i``."""
    return f"agent/{int(i)}"


def agent_id(role: str) -> int | None:
    """The id of an ``agent/<i>`` role (canonical spelling only: ``agent/01`` is not agent 1), else None."""
    m = _AGENT.fullmatch(role)
    return int(m.group(1)) if m else None


def is_role(role: str) -> bool:
    return role in (COORDINATOR, ENV, OPERATOR) or agent_id(role) is not None


def roles_of_run(n_agents: int) -> list[str]:
    """The processes a run is made of: the environment, then the agents."""
    return [ENV, *(agent(i) for i in range(n_agents))]


def describe(role: str) -> str:
    """``environment``, ``agent 3``: a role in prose."""
    return "environment" if role == ENV else role.replace("/", " ")


def file_name(role: str) -> str:
    """``agent-3``: a role as a file or directory name."""
    return role.replace("/", "-")
