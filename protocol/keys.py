"""Every Zenoh key expression of the swarm, namespaced by run id (``swarm/<run>/...``), in one table.

Each :class:`Channel` names its key (``{i}`` an agent id), the role that may publish on it, the
roles that read it (a frame carries an authentication tag for each of them) and the kinds of
message it carries; the keys a process subscribes to, the sender check of
:mod:`protocol.auth` and the kinds a subscription accepts all derive from :data:`CHANNELS`.
``alive/<role>/<n>`` carries the liveliness tokens of ``coordinator``, ``env`` and ``agent/<i>``
(``n``: the epoch the process started in).

=================================  =====================  ==========================
key expression                     publisher              readers
=================================  =====================  ==========================
``swarm/<run>/control``            coordinator            environment, agents
``swarm/<run>/command``            operator (``swarm status``, ``inject``, ``defend``,
                                   ``topology apply``: queries to the coordinator)
``swarm/<run>/join``               processes asking to join (queries to the coordinator)
``swarm/<run>/hello``              environment, agents    coordinator
``swarm/<run>/env/state``          environment            agents
``swarm/<run>/env/episode``        environment            coordinator
``swarm/<run>/env/trajectory/<i>`` environment            agent i
``swarm/<run>/agent/<i>/action``   agent i                environment
``swarm/<run>/agent/<i>/actor``    agent i                environment
``swarm/<run>/agent/<i>/params``   agent i                agent i's neighbours
``swarm/<run>/agent/<i>/report``   agent i                coordinator (reports, phases)
``swarm/<run>/failure``            any process            coordinator
=================================  =====================  ==========================
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass

AGENT_ID = r"(0|[1-9]\d*)"  # canonical spelling only: agent/01 is no alias of agent/1


@dataclass(frozen=True)
class Channel:
    pattern: str  # relative to swarm/<run>/; {i} stands for an agent id
    publisher: str  # coordinator, env, agent (agent {i} itself), operator, or * (any process of the run)
    readers: tuple[str, ...]  # coordinator, env, agents (every agent), agent (the one of the key); replies go to the asker alone
    kinds: tuple[str, ...]  # the message kinds it carries (protocol.messages.KINDS)
    queryable: bool = False


CHANNELS: dict[str, Channel] = {
    "control": Channel("control", "coordinator", ("env", "agents"), ("control", "release")),
    "command": Channel("command", "operator", ("coordinator",), ("command",), queryable=True),
    "join": Channel("join", "*", ("coordinator",), ("join",), queryable=True),
    "hello": Channel("hello", "*", ("coordinator",), ("hello",)),
    "state": Channel("env/state", "env", ("agents",), ("state",)),
    "episode": Channel("env/episode", "env", ("coordinator",), ("episode",)),
    "trajectory": Channel("env/trajectory/{i}", "env", ("agent",), ("trajectory",)),
    "failure": Channel("failure", "*", ("coordinator",), ("failure",)),
    "action": Channel("agent/{i}/action", "agent", ("env",), ("action",)),
    "actor": Channel("agent/{i}/actor", "agent", ("env",), ("actor",)),
    "params": Channel("agent/{i}/params", "agent", ("agents",), ("params",)),
    "report": Channel("agent/{i}/report", "agent", ("coordinator",), ("report", "phase")),
}

_MATCHERS = [(name, re.compile(re.escape(c.pattern).replace(re.escape("{i}"), AGENT_ID))) for name, c in CHANNELS.items()]


@functools.lru_cache(maxsize=4096)  # every frame asks; the keys of a run are few (a bound all the same)
def _channel(root: str, key: str) -> tuple[str, int | None] | None:
    if not key.startswith(root + "/"):
        return None
    rel = key[len(root) + 1:]
    for name, matcher in _MATCHERS:
        m = matcher.fullmatch(rel)
        if m:
            return name, int(m.group(1)) if m.groups() else None
    return None


@dataclass(frozen=True)
class Keys:
    run_id: str

    @property
    def root(self) -> str:
        return f"swarm/{self.run_id}"

    def key(self, channel: str, agent: int | str | None = None) -> str:
        """The key of ``channel`` (for an agent's channel, of agent ``agent``, or ``*`` for all)."""
        pattern = CHANNELS[channel].pattern
        return f"{self.root}/{pattern.format(i=agent) if '{i}' in pattern else pattern}"

    @property
    def control(self) -> str:
        return self.key("control")

    @property
    def command(self) -> str:
        return self.key("command")

    @property
    def join(self) -> str:
        return self.key("join")

    @property
    def hello(self) -> str:
        return self.key("hello")

    @property
    def state(self) -> str:
        return self.key("state")

    @property
    def episode(self) -> str:
        return self.key("episode")

    @property
    def failure(self) -> str:
        return self.key("failure")

    def action(self, agent: int | str) -> str:
        return self.key("action", agent)

    def actor(self, agent: int | str) -> str:
        return self.key("actor", agent)

    def trajectory(self, agent: int | str) -> str:
        return self.key("trajectory", agent)

    def params(self, agent: int | str) -> str:
        return self.key("params", agent)

    def report(self, agent: int | str) -> str:
        return self.key("report", agent)

    def alive(self, role: str, incarnation: int | str) -> str:
        return f"{self.root}/alive/{role}/{incarnation}"

    def channel(self, key: str) -> tuple[str, int | None] | None:
        """The channel a concrete key belongs to and, for an agent's channel, the agent id; None if
        the key is none of this run's."""
        return _channel(self.root, key)

    def owner(self, key: str) -> str | None:
        """The role that may publish on ``key``: a role, ``*`` (any process of the run) or None
        (no such key)."""
        found = self.channel(key)
        if found is None:
            return None
        name, agent = found
        publisher = CHANNELS[name].publisher
        return f"agent/{agent}" if publisher == "agent" else publisher

    def readers(self, key: str) -> tuple[str, ...]:
        """The roles that read ``key`` (``agents``: every agent; the agent of an agent's key is
        named as its role); none for a key of no channel."""
        found = self.channel(key)
        if found is None:
            return ()
        name, agent = found
        return tuple(f"agent/{agent}" if r == "agent" else r for r in CHANNELS[name].readers)

    def kinds(self, key_expr: str) -> tuple[str, ...]:
        """The message kinds carried on ``key_expr`` (a key, or an agent channel's ``*`` wildcard)."""
        found = self.channel(key_expr.replace("/*/", "/0/"))
        if found is None:
            raise KeyError(f"{key_expr} is not a key of run {self.run_id}")
        return CHANNELS[found[0]].kinds
