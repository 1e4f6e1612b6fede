"""What can change while a run runs: an agent's behaviour, the graph (a named or inline topology),
the defence, an isolation, the rollout; scheduled in a config (``changes:``) or injected at runtime."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from consensus_swarm.agent.behaviours import BEHAVIOURS, canonical, parse_agent
from consensus_swarm.protocol.defence import AggregatorName, Clip, Defence, Trim
from consensus_swarm.topologies import Topology, TopologyError, complete, load_topology, validate

Behaviour = Literal[BEHAVIOURS]  # type: ignore[valid-type]  # agent.behaviours.KINDS
RolloutName = Literal["environment", "lockstep"]


def check_aggregator(defence: Defence, topo: Topology, name: str) -> None:
    """The defence against the graph (:meth:`protocol.defence.Defence.degree_problem`); TopologyError naming ``name``."""
    problem = defence.degree_problem(int(topo.degrees.min()), topo.name)
    if problem:
        raise TopologyError(f"{name}: {problem}")


class InlineTopology(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    name: str = "inline"
    agents: int
    edges: list[list[int]]


def topology_spec(spec: "str | InlineTopology | None", n_agents: int, where: str) -> Topology:
    """A topology given as a file/shipped name, an inline graph, or None (the complete graph)."""
    if spec is None:
        return complete(n_agents)
    if isinstance(spec, InlineTopology):
        topo = validate(spec.name, spec.agents, spec.edges, where)
        if topo.n_agents != n_agents:
            raise TopologyError(f"{where}: graph has {topo.n_agents} agents but the run has {n_agents}")
        return topo
    return load_topology(spec, n_agents)


def inline(topo: Topology) -> InlineTopology:
    return InlineTopology(name=topo.name, agents=topo.n_agents, edges=[list(e) for e in topo.edges])


class Change(BaseModel):
    """A change of the running system at the start of ``episode``: one agent's behaviour, or the graph.

    Scheduled in a config (``changes:``) or injected at runtime (``swarm inject``,
    ``swarm topology apply``); both take effect at the same boundary, the episode's first
    consensus round, in every process."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    episode: int = Field(ge=0, description="first episode under the change")
    agent: int | str | None = Field(None, description="the agent whose behaviour changes: its 0-based id or its world's "
                                                       "name (e.g. listener_0)")
    behaviour: Behaviour | None = Field(None, description="its new behaviour: cooperative or an adversary kind")
    topology: str | InlineTopology | None = Field(None, description="the new graph (file, shipped name or inline)")
    aggregator: AggregatorName | None = Field(None, description="the new aggregator of every agent")
    trim: Trim | None = Field(None, description="its H (trimmed-mean, projection)")
    clip: Clip | None = Field(None, description="its tau (clipped)")
    isolate: int | str | None = Field(None, description="an agent whose every link is dropped (a suspect, with isolate): "
                                                         "id or name")
    rollout: RolloutName | None = Field(None, description="how the episodes are played from then on: environment or lockstep "
                                                          "(the same numbers)")

    @field_validator("behaviour", mode="before")
    @classmethod
    def _kind(cls, value):
        return None if value is None else canonical(str(value))

    @field_validator("agent", "isolate", mode="before")
    @classmethod
    def _who(cls, value):
        return None if value is None else parse_agent(value)  # (a name: its id once the world is known, with_agent_ids)

    @model_validator(mode="after")
    def _one_kind(self) -> "Change":
        is_behaviour = self.agent is not None and self.behaviour is not None
        kinds = sum((is_behaviour, self.topology is not None, self.aggregator is not None, self.isolate is not None,
                     self.rollout is not None))
        if kinds != 1 or (self.agent is None) != (self.behaviour is None) or (
                self.aggregator is None and (self.trim is not None or self.clip is not None)):
            raise ValueError("a change sets either both 'agent' and 'behaviour', or 'topology', or 'aggregator' "
                             "(with its 'trim' or 'clip'), or 'isolate', or 'rollout'")
        return self


