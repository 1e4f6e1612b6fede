"""What is in force when: each agent's behaviour, the graph, the aggregator, episode by episode.

The coordinator (and the in-process runner) hold one :class:`Plan`. At the start of every episode
it applies the changes scheduled for that episode (from the config, injected at runtime, or
isolations of suspected agents), and every agent is told the full state, so all switch at the
same consensus round.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from consensus_swarm.config import Change, InlineTopology, RunConfig, check_aggregator, inline, topology_spec
from consensus_swarm.protocol.defence import Defence
from consensus_swarm.topologies import Topology, component
from consensus_swarm.topologies.weights import metropolis_weights


@dataclass
class Plan:
    behaviours: list[str]
    topology: Topology
    version: int = 0  # topology version: 0 at launch, +1 per change (isolations included)
    pending: list[Change] = field(default_factory=list)
    aggregator: Defence = field(default_factory=Defence)
    isolated: list[int] = field(default_factory=list)  # agents whose every link is dropped
    rollout: str = "lockstep"  # environment or lockstep: how the episodes are played (the same numbers)

    @classmethod
    def from_config(cls, cfg: RunConfig) -> "Plan":
        cfg = cfg.with_agent_ids()  # (changes that name their agent: by its id)
        return cls(cfg.behaviours(), cfg.resolve_topology(), 0, sorted(cfg.changes, key=lambda c: c.episode),
                   cfg.defence(), rollout=cfg.rollout_mode())

    # ------------------------------------------------------------ the graph in force
    @property
    def edges(self) -> tuple[tuple[int, int], ...]:
        """The graph's edges but those of isolated agents."""
        return tuple(e for e in self.topology.edges if e[0] not in self.isolated and e[1] not in self.isolated)

    @property
    def weights(self) -> np.ndarray:
        return metropolis_weights(self.topology.n_agents, self.edges)

    @property
    def topology_name(self) -> str:
        """The graph's name, with the agents cut off: ``complete-5-without-0``."""
        return self.topology.name + "".join(f"-without-{i}" for i in self.isolated)

    # -------------------------------------------------------------------- changes
    def schedule(self, change: Change, n_agents: int) -> Change:
        """Add a change (a topology validated and inlined, an aggregator checked against the graph);
        returns the change as stored."""
        if change.topology is not None:
            topo = topology_spec(change.topology, n_agents, f"topology for episode {change.episode}")
            check_aggregator(self.aggregator, topo, "topology")
            change = change.model_copy(update={"topology": inline(topo)})
        if change.aggregator is not None:
            check_aggregator(self.aggregator_of(change), self.topology, "trim")
        self.pending.append(change)
        self.pending.sort(key=lambda c: c.episode)
        return change

    def aggregator_of(self, change: Change) -> Defence:
        """The defence an aggregator change sets (its trim and clip, else those in force)."""
        return self.aggregator.with_change(change.aggregator, change.trim, change.clip)

    def can_isolate(self, agent: int) -> str | None:
        """Why ``agent`` cannot be cut off (already is, or the others would fall apart), else None."""
        if agent in self.isolated:
            return f"agent {agent} is isolated already"
        rest = [i for i in range(self.topology.n_agents) if i not in self.isolated and i != agent]
        if len(rest) < 2:
            return "fewer than two agents would be left linked"
        index = {a: k for k, a in enumerate(rest)}
        edges = [(index[i], index[j]) for i, j in self.edges if i in index and j in index]
        if len(component(len(rest), edges)) != len(rest):
            return f"the other agents would be disconnected without agent {agent}"
        return None

    def advance(self, episode: int) -> list[Change]:
        """Apply and return every pending change due at or before ``episode`` (an isolation that
        can no longer be made, see :meth:`can_isolate`, is dropped)."""
        due = [c for c in self.pending if c.episode <= episode]
        self.pending = [c for c in self.pending if c.episode > episode]
        applied = []
        for c in due:
            if c.isolate is not None and self.can_isolate(c.isolate) is not None:
                continue
            applied.append(c)
            if c.topology is not None:
                self.topology = topology_spec(c.topology, len(self.behaviours), "topology change")
                self.version += 1
            elif c.aggregator is not None:
                self.aggregator = self.aggregator_of(c)
            elif c.isolate is not None:
                self.isolated = sorted({*self.isolated, c.isolate})
                self.version += 1
            elif c.rollout is not None:
                self.rollout = c.rollout
            else:
                self.behaviours[c.agent] = c.behaviour
        return applied

    # ---------------------------------------------------------------- checkpoints
    def to_dict(self) -> dict:
        return {
            "behaviours": list(self.behaviours),
            "topology": self.topology.to_dict(),
            "version": self.version,
            "pending": [c.model_dump(mode="json") for c in self.pending],
            "aggregator": self.aggregator.model_dump(),
            "isolated": list(self.isolated),
            "rollout": self.rollout,
        }

    @classmethod
    def from_dict(cls, data: dict) -> "Plan":
        topo = topology_spec(InlineTopology.model_validate(data["topology"]), len(data["behaviours"]), "checkpoint")
        return cls(list(data["behaviours"]), topo, data["version"], [Change.model_validate(c) for c in data["pending"]],
                   Defence.model_validate(data["aggregator"]), list(data["isolated"]), data.get("rollout", "lockstep"))
