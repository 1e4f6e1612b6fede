"""The four grids of ``swarm reproduce``: which runs a study's arguments make, and what they are called.

A study (a file, :mod:`experiments.running.study`) gives its grid's axes and fixed settings; the
grid adds the axes of its own and names the runs:

* ``paper``: every episode end x reward x mode (cooperative, then each malicious kind) on the
  complete graph of 5, episode schedule. Runs are ``REWARD__MODE__END__seedS``.
* ``attacks``: both training schedules (the step schedule with its own budget) x the complete
  graph of 5 and the ring of 5 x mode. Runs are ``MODE__SCHEDULE__GRAPH__seedS``.
* ``resilience``: the complete graph of 5 and the circulant graph of 10 (H = 1 for trimmed-mean
  and projection: max_trim 1) x aggregator x mode, a round timeout for the silent kind. Runs are
  ``MODE__AGGREGATOR__GRAPH__seedS``.
* ``navigation``: another world and its N agents on the complete graph: aggregator x share x mode;
  the aggregator none (no consensus, where sharing is moot) once, with the first share, and only
  cooperative unless ``attack_alone``; trimmed-mean (H = 1) only with N >= 4; the agent's index in
  the actor's input only where the actor is shared. Runs are
  ``MODE__AGGREGATOR__WORLD-N__seedS``, with ``__SHARE`` after the aggregator
  (``actor-critic-reward``, and ``-index``) for the sets of networks other than the paper's.

Every run is an ordinary ``swarm run`` configuration; the grid only names and lists them.
:class:`GridArguments` is what ``reproduce.json`` records (``to_json``/``from_json``), and
``flags`` the command line that remakes it (the line a report's "Made by" quotes).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields

from consensus_swarm.agent import sharing
from consensus_swarm.agent.settings import LearningConfig
from consensus_swarm.config import RunConfig
from consensus_swarm.protocol.defence import TRIMMING
from consensus_swarm.runtime.arithmetic import in_force
from consensus_swarm.topologies import load_topology

PAPER_GRID_REWARDS: tuple[str, ...] = ("manhattan", "euclidean", "n-norm", "chebyshev", "combined", "chebyshev-true")
N_NORM = 5.0  # the paper's n of eq. (10)
AGENTS = 5
MALICIOUS_AGENT = 0  # 0-based: the paper's Agent 1 (the navigation grid's default; --malicious-agent)
EPISODE_ENDS = {"fixed": ("fixed",), "consensus": ("consensus",), "both": ("fixed", "consensus")}
ATTACK_TOPOLOGIES = ("complete-5", "ring-5")
ATTACK_SCHEDULES = ("episode", "step")
RESILIENCE_TOPOLOGIES = ("complete-5", "circulant-10")
RESILIENCE_TRIM = 1
ROUND_TIMEOUT = 1.0  # only a silent agent's neighbours wait it out (in one process nobody waits)



DEFAULT_LEARNER = RunConfig.model_fields["learner"].default  # (a manifest of its runs names no learner)

class ReproduceError(ValueError):
    """Arguments or a directory reproduce cannot use; the message is one line naming the fix."""


@dataclass(frozen=True)
class Configuration:
    """One run of a grid (one seed of one configuration)."""

    grid: str
    reward: str
    mode: str  # cooperative, or the malicious agent's kind
    episode_end: str
    schedule: str
    topology: str
    seed: int
    episodes: int
    steps: int
    aggregator: str = "metropolis"
    env: str = "grid"
    n_agents: int | None = None  # another world's agents, on the complete graph (topology None)
    learner: str = "paper"  # navigation grid: the learner, and under ppo its copies of the world per round
    worlds: int = 1
    ppo: tuple[tuple[str, object], ...] = ()  # navigation grid under ppo: its settings that are not the defaults
    malicious_agent: int = MALICIOUS_AGENT  # which agent a malicious mode makes malicious (other than 0: navigation)
    share: str = sharing.DEFAULT  # navigation grid: the networks that go through consensus
    agent_index: bool = False  # navigation grid: the agent's index in its actor's input

    @property
    def sharing_tag(self) -> str:
        """What the run name says of its sharing: nothing for the paper's (the names made before it)."""
        if self.share == sharing.DEFAULT and not self.agent_index:
            return ""
        return "__" + self.share.replace(",", "-") + ("-index" if self.agent_index else "")

    @property
    def agents(self) -> int:
        return self.n_agents if self.n_agents is not None else load_topology(self.topology).n_agents

    @property
    def world(self) -> str:
        return f"{self.env.replace(':', '-').replace('.', '-')}-{self.agents}"

    @property
    def name(self) -> str:
        return GRIDS[self.grid].name(self)

    @property
    def malicious(self) -> list[str]:
        return [] if self.mode == "cooperative" else [f"{self.malicious_agent}:{self.mode}"]

    def run_config(self, transport: str) -> RunConfig:
        """The ``swarm run`` configuration, trajectories saved (Fig. 3 needs them), in the arithmetic
        this study computes with (``swarm reproduce``'s own, runtime/arithmetic.py)."""
        return GRIDS[self.grid].run_config(self, transport, in_force()).resolved()


@dataclass(frozen=True)
class GridArguments:
    """The arguments that determine a grid's runs and so its results (``--jobs`` does not)."""

    grid: str
    seeds: int
    episodes: int
    steps: int
    transport: str
    adversaries: tuple[str, ...]
    rewards: tuple[str, ...] = PAPER_GRID_REWARDS
    aggregators: tuple[str, ...] = ("metropolis",)
    episode_end: str = "fixed"
    step_episodes: int = 30
    step_steps: int = 200
    env: str = "grid"
    agents: int = AGENTS
    learner: str = "paper"
    worlds: int = 1
    ppo: tuple[tuple[str, object], ...] = ()  # (key, value) of the ppo settings given, sorted
    malicious_agent: int = MALICIOUS_AGENT
    attack_alone: bool = False  # navigation: the adversary kinds under the aggregator none too
    shares: tuple[str, ...] = (sharing.DEFAULT,)  # navigation: the sets of networks shared, an axis
    agent_index: bool = False  # navigation: the agent's index in its actor's input

    def flags(self) -> str:
        """The command-line flags that give these arguments."""
        text = f"--grid {self.grid} --seeds {self.seeds} --episodes {self.episodes} --steps {self.steps}"
        text += "".join(f" --adversary {k}" for k in self.adversaries) or " --adversary none"  # (none: cooperative runs alone)
        return text + GRIDS[self.grid].flags(self) + f" --transport {self.transport}"

    def to_json(self) -> dict:
        data = {**asdict(self), "ppo": dict(self.ppo)}
        for name, default in (("attack_alone", False), ("shares", (sharing.DEFAULT,)), ("agent_index", False)):
            if data[name] == default:
                del data[name]  # (the manifests written before it, unchanged)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in data.items()}

    @classmethod
    def from_json(cls, data: dict) -> "GridArguments":
        names = {f.name for f in fields(cls)}
        # Manifests written before the resilience grid have no aggregators: they ran metropolis; before
        # the navigation grid, no world: the grid world of 5 agents; before the ppo learner, none: paper's.
        # before ppo settings in grids: the ppo defaults; before --malicious-agent: agent 0; before
        # --attack-alone: no adversary under none; before --share: the paper's sharing.
        data = {"aggregators": ["metropolis"], "env": "grid", "agents": AGENTS, "learner": "paper", "worlds": 1, "ppo": {},
                "malicious_agent": MALICIOUS_AGENT, "attack_alone": False, "shares": [sharing.DEFAULT], "agent_index": False,
                **data}
        if set(data) != names or not isinstance(data["ppo"], dict):
            raise ValueError(f"fields {sorted(data)} are not {sorted(names)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items() if k != "ppo"},
                   ppo=tuple(sorted(data["ppo"].items())))

    def configurations(self) -> list[Configuration]:
        """The grid, seed by seed, so that an early stop leaves whole seeds of every configuration."""
        modes = ("cooperative", *self.adversaries)
        return [c for seed in range(self.seeds) for c in GRIDS[self.grid].runs(self, seed, modes)]

    def describe(self) -> dict:
        """The grid's fixed settings, for the manifest."""
        common = {"agents": AGENTS, "malicious_agent": self.malicious_agent, "n_norm": N_NORM,
                  "modes": ["cooperative", *self.adversaries]}
        return {**common, **GRIDS[self.grid].describe(self)}


class _GridWorld:
    """A grid of the paper's world: its runs' configuration (the others name and list them)."""

    round_timeout: float | None = None

    def run_config(self, c: Configuration, transport: str, arithmetic: str) -> RunConfig:
        return RunConfig(
            agents=c.agents, episodes=c.episodes, steps=c.steps, episode_end=c.episode_end, reward=c.reward, n_norm=N_NORM,
            topology=c.topology, malicious=c.malicious, seed=c.seed, save_trajectories=True, transport=transport,
            learning=LearningConfig(schedule=c.schedule), aggregator=c.aggregator, trim=RESILIENCE_TRIM,
            round_timeout=self.round_timeout, arithmetic=arithmetic,
        )


class _Paper(_GridWorld):
    """Every episode end x reward x mode on the complete graph of 5, the episode schedule."""

    def name(self, c: Configuration) -> str:
        return f"{c.reward}__{c.mode}__{c.episode_end}__seed{c.seed}"

    def runs(self, a: GridArguments, seed: int, modes: tuple[str, ...]) -> list[Configuration]:
        return [Configuration("paper", reward, mode, end, "episode", "complete-5", seed, a.episodes, a.steps)
                for end in EPISODE_ENDS[a.episode_end] for reward in a.rewards for mode in modes]

    def describe(self, a: GridArguments) -> dict:
        return {"rewards": list(a.rewards), "topology": "complete-5", "schedule": "episode",
                "episode_ends": list(EPISODE_ENDS[a.episode_end])}

    def flags(self, a: GridArguments) -> str:
        return "".join(f" --reward {r}" for r in a.rewards) + f" --episode-end {a.episode_end}"


class _Attacks(_GridWorld):
    """Both schedules (the step schedule with its own budget) x the complete graph and the ring of 5 x mode."""

    def name(self, c: Configuration) -> str:
        return f"{c.mode}__{c.schedule}__{c.topology}__seed{c.seed}"

    def runs(self, a: GridArguments, seed: int, modes: tuple[str, ...]) -> list[Configuration]:
        budget = {"episode": (a.episodes, a.steps), "step": (a.step_episodes, a.step_steps)}
        return [Configuration("attacks", a.rewards[0], mode, "fixed", schedule, topology, seed, *budget[schedule])
                for schedule in ATTACK_SCHEDULES for topology in ATTACK_TOPOLOGIES for mode in modes]

    def describe(self, a: GridArguments) -> dict:
        return {"rewards": list(a.rewards), "topologies": list(ATTACK_TOPOLOGIES), "schedules": list(ATTACK_SCHEDULES),
                "episode_ends": ["fixed"]}

    def flags(self, a: GridArguments) -> str:
        return f" --step-episodes {a.step_episodes} --step-steps {a.step_steps}"


class _Resilience(_GridWorld):
    """The complete graph of 5 and circulant-10 x aggregator x mode; a round timeout for the silent kind."""

    round_timeout = ROUND_TIMEOUT

    def name(self, c: Configuration) -> str:
        return f"{c.mode}__{c.aggregator}__{c.topology}__seed{c.seed}"

    def runs(self, a: GridArguments, seed: int, modes: tuple[str, ...]) -> list[Configuration]:
        return [Configuration("resilience", a.rewards[0], mode, "fixed", "episode", topology, seed, a.episodes, a.steps,
                              aggregator)
                for topology in RESILIENCE_TOPOLOGIES for aggregator in a.aggregators for mode in modes]

    def describe(self, a: GridArguments) -> dict:
        return {"agents": {t: load_topology(t).n_agents for t in RESILIENCE_TOPOLOGIES}, "rewards": list(a.rewards),
                "topologies": list(RESILIENCE_TOPOLOGIES), "schedules": ["episode"], "aggregators": list(a.aggregators),
                "trim": RESILIENCE_TRIM, "round_timeout": ROUND_TIMEOUT}

    def flags(self, a: GridArguments) -> str:
        return "".join(f" --aggregator {g}" for g in a.aggregators)


class _Navigation:
    """Another world's N agents on the complete graph: aggregator x share x mode (see the module's text)."""

    def name(self, c: Configuration) -> str:
        return f"{c.mode}__{c.aggregator}{c.sharing_tag}__{c.world}__seed{c.seed}"

    def runs(self, a: GridArguments, seed: int, modes: tuple[str, ...]) -> list[Configuration]:
        out = []
        for aggregator in a.aggregators:
            if aggregator in TRIMMING and a.agents < 2 * RESILIENCE_TRIM + 2:
                continue  # (H = 1 needs every agent to have 3 neighbours)
            for share in a.shares if aggregator != "none" else a.shares[:1]:  # (none: sharing is moot)
                for mode in modes if aggregator != "none" or a.attack_alone else ("cooperative",):
                    out.append(Configuration("navigation", "", mode, "fixed", "episode", f"complete-{a.agents}", seed,
                                             a.episodes, a.steps, aggregator, a.env, a.agents, a.learner, a.worlds, a.ppo,
                                             a.malicious_agent, share, a.agent_index and "actor" in sharing.networks(share)))
        return out

    def run_config(self, c: Configuration, transport: str, arithmetic: str) -> RunConfig:
        return RunConfig(
            env=c.env, agents=c.agents, episodes=c.episodes, steps=c.steps, seed=c.seed, malicious=c.malicious,
            save_trajectories=True, transport=transport, aggregator=c.aggregator, trim=RESILIENCE_TRIM, learner=c.learner,
            worlds=c.worlds, ppo=dict(c.ppo), share=c.share, agent_index=c.agent_index, arithmetic=arithmetic,
        )

    def describe(self, a: GridArguments) -> dict:
        extra = {"learner": a.learner, "worlds": a.worlds} if a.learner != DEFAULT_LEARNER else {}
        extra |= {"attack_alone": True} if a.attack_alone else {}
        extra |= {"shares": list(a.shares)} if a.shares != (sharing.DEFAULT,) else {}
        extra |= {"agent_index": True} if a.agent_index else {}
        return {"agents": a.agents, "env": a.env, "topologies": [f"complete-{a.agents}"], "schedules": ["episode"],
                "aggregators": list(a.aggregators), "trim": RESILIENCE_TRIM, **extra}

    def flags(self, a: GridArguments) -> str:
        text = "".join(f" --aggregator {g}" for g in a.aggregators) + f" --env {a.env} --agents {a.agents}"
        if a.learner != DEFAULT_LEARNER:
            text += f" --learner {a.learner} --worlds {a.worlds}" + "".join(f" --ppo {k}={json.dumps(v)}" for k, v in a.ppo)
        if a.malicious_agent != MALICIOUS_AGENT:
            text += f" --malicious-agent {a.malicious_agent}"
        text += " --attack-alone" if a.attack_alone else ""
        if a.shares != (sharing.DEFAULT,):
            text += "".join(f" --share {v}" for v in a.shares)
        return text + (" --agent-index" if a.agent_index else "")


GRIDS = {"paper": _Paper(), "attacks": _Attacks(), "resilience": _Resilience(), "navigation": _Navigation()}
