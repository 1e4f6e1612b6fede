"""What is in force when: each agent's behaviour and the graph, episode by episode.

The coordinator (and the in-process runner) hold one :class:`Plan`. At the start of every episode
it applies the changes scheduled for that episode (from the config, or injected at runtime), and
every agent is told the full state, so all switch at the same consensus round.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from config import Change, InlineTopology, RunConfig, inline, topology_spec
from topologies import Topology


@dataclass
class Plan:
    behaviours: list[str]
    topology: Topology
    version: int = 0  # topology version: 0 at launch, +1 per change
    pending: list[Change] = field(default_factory=list)

    @classmethod
    def from_config(cls, cfg: RunConfig) -> "Plan":
        return cls(cfg.behaviours(), cfg.resolve_topology(), 0, sorted(cfg.changes, key=lambda c: c.episode))

    def schedule(self, change: Change, n_agents: int) -> Change:
        """Add a change (its topology validated and inlined); returns the change as stored."""
        if change.topology is not None:
            topo = topology_spec(change.topology, n_agents, f"topology for episode {change.episode}")
            change = change.model_copy(update={"topology": inline(topo)})
        self.pending.append(change)
        self.pending.sort(key=lambda c: c.episode)
        return change

    def advance(self, episode: int) -> list[Change]:
        """Apply and return every pending change due at or before ``episode``."""
        due = [c for c in self.pending if c.episode <= episode]
        self.pending = [c for c in self.pending if c.episode > episode]
        for c in due:
            if c.topology is not None:
                self.topology = topology_spec(c.topology, len(self.behaviours), "topology change")
                self.version += 1
            else:
                self.behaviours[c.agent] = c.behaviour
        return due

    def to_dict(self) -> dict:
        return {
            "behaviours": list(self.behaviours),
            "topology": self.topology.to_dict(),
            "version": self.version,
            "pending": [c.model_dump(mode="json") for c in self.pending],
        }

    @classmethod
    def from_dict(cls, data: dict) -> "Plan":
        topo = topology_spec(InlineTopology.model_validate(data["topology"]), len(data["behaviours"]), "checkpoint")
        return cls(list(data["behaviours"]), topo, data["version"], [Change.model_validate(c) for c in data["pending"]])

