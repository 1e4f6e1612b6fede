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

from agent import sharing
from agent.settings import LearningConfig
from config import RunConfig
from protocol.defence import TRIMMING
from runtime.arithmetic import in_force
from topologies import load_topology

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
        if self.grid == "attacks":
            return f"{self.mode}__{self.schedule}__{self.topology}__seed{self.seed}"
        if self.grid == "resilience":
            return f"{self.mode}__{self.aggregator}__{self.topology}__seed{self.seed}"
        if self.grid == "navigation":
            return f"{self.mode}__{self.aggregator}{self.sharing_tag}__{self.world}__seed{self.seed}"
        return f"{self.reward}__{self.mode}__{self.episode_end}__seed{self.seed}"

    def run_config(self, transport: str) -> RunConfig:
        """The ``swarm run`` configuration, trajectories saved (Fig. 3 needs them), in the arithmetic
        this study computes with (``swarm reproduce``'s own, runtime/arithmetic.py)."""
        arithmetic = in_force()
        if self.grid == "navigation":
            return RunConfig(
                env=self.env, agents=self.agents, episodes=self.episodes, steps=self.steps, seed=self.seed,
                malicious=[] if self.mode == "cooperative" else [f"{self.malicious_agent}:{self.mode}"],
                save_trajectories=True, transport=transport, aggregator=self.aggregator, trim=RESILIENCE_TRIM,
                learner=self.learner, worlds=self.worlds, ppo=dict(self.ppo), share=self.share, agent_index=self.agent_index,
                arithmetic=arithmetic,
            ).resolved()
        return RunConfig(
            agents=self.agents, episodes=self.episodes, steps=self.steps, episode_end=self.episode_end,
            reward=self.reward, n_norm=N_NORM, topology=self.topology,
            malicious=[] if self.mode == "cooperative" else [f"{self.malicious_agent}:{self.mode}"],
            seed=self.seed, save_trajectories=True, transport=transport,
            learning=LearningConfig(schedule=self.schedule), aggregator=self.aggregator, trim=RESILIENCE_TRIM,
            round_timeout=ROUND_TIMEOUT if self.grid == "resilience" else None, arithmetic=arithmetic,
        ).resolved()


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
        text += "".join(f" --adversary {k}" for k in self.adversaries)
        if self.grid == "paper":
            text += "".join(f" --reward {r}" for r in self.rewards) + f" --episode-end {self.episode_end}"
        elif self.grid == "attacks":
            text += f" --step-episodes {self.step_episodes} --step-steps {self.step_steps}"
        else:
            text += "".join(f" --aggregator {a}" for a in self.aggregators)
        if self.grid == "navigation":
            text += f" --env {self.env} --agents {self.agents}"
            if self.learner != "paper":
                text += f" --learner {self.learner} --worlds {self.worlds}"
                text += "".join(f" --ppo {k}={json.dumps(v)}" for k, v in self.ppo)
            if self.malicious_agent != MALICIOUS_AGENT:
                text += f" --malicious-agent {self.malicious_agent}"
            if self.attack_alone:
                text += " --attack-alone"
            if self.shares != (sharing.DEFAULT,):
                text += "".join(f" --share {v}" for v in self.shares)
            if self.agent_index:
                text += " --agent-index"
        return text + f" --transport {self.transport}"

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
        out = []
        for seed in range(self.seeds):
            if self.grid == "paper":
                for end in EPISODE_ENDS[self.episode_end]:
                    for reward in self.rewards:
                        for mode in modes:
                            out.append(Configuration("paper", reward, mode, end, "episode", "complete-5", seed,
                                                     self.episodes, self.steps))
            elif self.grid == "navigation":
                for aggregator in self.aggregators:
                    if aggregator in TRIMMING and self.agents < 2 * RESILIENCE_TRIM + 2:
                        continue  # (H = 1 needs every agent to have 3 neighbours)
                    for share in self.shares if aggregator != "none" else self.shares[:1]:  # (none: sharing is moot)
                        for mode in modes if aggregator != "none" or self.attack_alone else ("cooperative",):
                            out.append(Configuration("navigation", "", mode, "fixed", "episode", f"complete-{self.agents}",
                                                     seed, self.episodes, self.steps, aggregator, self.env, self.agents,
                                                     self.learner, self.worlds, self.ppo, self.malicious_agent, share,
                                                     self.agent_index and "actor" in sharing.networks(share)))
            elif self.grid == "resilience":
                for topology in RESILIENCE_TOPOLOGIES:
                    for aggregator in self.aggregators:
                        for mode in modes:
                            out.append(Configuration("resilience", self.rewards[0], mode, "fixed", "episode", topology, seed,
                                                     self.episodes, self.steps, aggregator))
            else:
                for schedule in ATTACK_SCHEDULES:
                    episodes, steps = (
                        (self.episodes, self.steps) if schedule == "episode" else (self.step_episodes, self.step_steps)
                    )
                    for topology in ATTACK_TOPOLOGIES:
                        for mode in modes:
                            out.append(Configuration("attacks", self.rewards[0], mode, "fixed", schedule, topology, seed,
                                                     episodes, steps))
        return out

    def describe(self) -> dict:
        """The grid's fixed settings, for the manifest."""
        common = {"agents": AGENTS, "malicious_agent": self.malicious_agent, "n_norm": N_NORM,
                  "modes": ["cooperative", *self.adversaries]}
        if self.grid == "paper":
            return {**common, "rewards": list(self.rewards), "topology": "complete-5", "schedule": "episode",
                    "episode_ends": list(EPISODE_ENDS[self.episode_end])}
        if self.grid == "navigation":
            extra = {"learner": self.learner, "worlds": self.worlds} if self.learner != "paper" else {}
            extra |= {"attack_alone": True} if self.attack_alone else {}
            extra |= {"shares": list(self.shares)} if self.shares != (sharing.DEFAULT,) else {}
            extra |= {"agent_index": True} if self.agent_index else {}
            return {**common, "agents": self.agents, "env": self.env, "topologies": [f"complete-{self.agents}"],
                    "schedules": ["episode"], "aggregators": list(self.aggregators), "trim": RESILIENCE_TRIM, **extra}
        if self.grid == "resilience":
            return {**common, "agents": {t: load_topology(t).n_agents for t in RESILIENCE_TOPOLOGIES},
                    "rewards": list(self.rewards), "topologies": list(RESILIENCE_TOPOLOGIES), "schedules": ["episode"],
                    "aggregators": list(self.aggregators), "trim": RESILIENCE_TRIM, "round_timeout": ROUND_TIMEOUT}
        return {**common, "rewards": list(self.rewards), "topologies": list(ATTACK_TOPOLOGIES),
                "schedules": list(ATTACK_SCHEDULES), "episode_ends": ["fixed"]}
