"""The experiment grids of ``swarm reproduce``: which runs make a study, and what they are called.

* ``paper`` (the default): the paper's section IV. The immediate rewards (8) Manhattan, (9)
  Euclidean, (10) n-norm with n = 5, (11) Chebyshev as printed, (12) combined, and the true
  Chebyshev reward, each without and with a malicious agent (agent 0, the paper's Agent 1) of
  every ``--adversary`` kind, on the complete graph of 5 agents, with the paper's fixed 1000-step
  episodes (``--episode-end both`` adds the same runs with episodes that end at consensus, to
  measure what early ending does), over K seeds. Runs are ``REWARD__MODE__END__seedS``.
* ``attacks``: every adversary kind (and the cooperative baseline) x both training schedules x
  the complete graph of 5 and the ring of 5, Manhattan reward, fixed episodes; the step schedule
  with its own, shorter budget. Runs are ``MODE__SCHEDULE__GRAPH__seedS``.
* ``resilience``: every adversary kind (and the cooperative baseline) x every aggregator (H = 1
  for trimmed-mean and projection) x the complete graph of 5 and the circulant graph of 10
  (max_trim 1), episode schedule, Manhattan reward, fixed episodes, detection on, a round timeout
  for the silent kind. Runs are ``MODE__AGGREGATOR__GRAPH__seedS``.
* ``navigation``: another world (``--env``, default MPE's cooperative navigation,
  ``mpe:simple_spread``), ``--agents`` N on the complete graph: the cooperative agents without
  consensus (aggregator ``none``: each learns alone) and with it, and a malicious agent of each
  ``--adversary`` kind (default ``adversarial`` and ``byzantine``) under every other
  ``--aggregator`` (default ``metropolis`` and ``trimmed-mean``, H = 1, which needs N >= 4: with
  fewer agents its configurations are left out); with ``--attack-alone`` each kind under ``none``
  too (no consensus: the harm a malicious agent does through the world alone); with ``--learner
  ppo --worlds B`` the ppo learner over B copies per round; with ``--share`` (repeatable) each
  set of shared networks (:mod:`agent.sharing`) as an axis of its own, the aggregator ``none``
  (no consensus, where sharing is moot) run once, with the first; ``--agent-index`` appends every
  agent's index to its actor's input where the actor is shared (to a private actor it is a
  constant). Runs are ``MODE__AGGREGATOR__WORLD-N__seedS``, with ``__SHARE`` after the aggregator
  (``actor-critic-reward``) and ``-index`` after it for the sets of networks other than the paper's.

Every run is an ordinary ``swarm run`` configuration; the grid only names and lists them.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields

from pydantic import ValidationError

from agent import sharing
from agent.behaviours import ADVERSARIES, canonical
from agent.learners import LEARNERS, names_where
from agent.settings import LearningConfig, PPOConfig
from config import RunConfig, describe_validation_error
from protocol.defence import AGGREGATORS, TRIMMING
from runtime.arithmetic import in_force
from topologies import load_topology

PAPER_GRID_REWARDS: tuple[str, ...] = ("manhattan", "euclidean", "n-norm", "chebyshev", "combined", "chebyshev-true")
N_NORM = 5.0  # the paper's n of eq. (10)
AGENTS = 5
MALICIOUS_AGENT = 0  # 0-based: the paper's Agent 1 (the navigation grid's default; --malicious-agent)
TRANSPORTS = ("zenoh", "inproc")
EPISODE_ENDS = {"fixed": ("fixed",), "consensus": ("consensus",), "both": ("fixed", "consensus")}
ATTACK_TOPOLOGIES = ("complete-5", "ring-5")
ATTACK_SCHEDULES = ("episode", "step")
RESILIENCE_TOPOLOGIES = ("complete-5", "circulant-10")
RESILIENCE_AGGREGATORS = ("metropolis", "trimmed-mean", "median", "clipped", "projection")  # (not none: it is no defence)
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


DEFAULT_LEARNER = RunConfig.model_fields["learner"].default  # (its manifests name no learner)
PPO_FLAGS = {k: f"--ppo {k}" for k in PPOConfig.model_fields}  # (how a ppo setting is named in errors)


def ppo_settings(given: list[str]) -> tuple[tuple[str, object], ...]:
    """``--ppo KEY=VALUE`` (repeatable; VALUE as JSON, else a string) checked against the ppo
    learner's settings: the (key, value) pairs, sorted, in the types of :class:`PPOConfig`."""
    pairs = {}
    for item in given:
        key, sep, text = item.partition("=")
        if not sep or key.strip() not in PPOConfig.model_fields:
            raise ReproduceError(f"--ppo: {item!r} is not KEY=VALUE with KEY one of the ppo settings "
                                 f"({', '.join(PPOConfig.model_fields)})")
        try:
            value = json.loads(text)
        except ValueError:
            value = text
        pairs[key.strip()] = value
    try:
        checked = PPOConfig(**pairs)
    except ValidationError as exc:
        raise ReproduceError(describe_validation_error(exc, PPO_FLAGS)[1]) from None
    return tuple(sorted((k, getattr(checked, k)) for k in pairs))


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

    @classmethod
    def resolve(cls, *, grid: str = "paper", seeds: int | None = None, episodes: int | None = None,
                steps: int | None = None, transport: str = "zenoh", quick: bool = False,
                adversaries: list[str] | None = None, rewards: list[str] | None = None,
                episode_end: str | None = None, step_episodes: int | None = None,
                step_steps: int | None = None, aggregators: list[str] | None = None, env: str | None = None,
                agents: int | None = None, learner: str | None = None, worlds: int | None = None,
                ppo: list[str] | None = None, malicious_agent: int | None = None,
                attack_alone: bool = False, shares: list[str] | None = None, agent_index: bool = False) -> "GridArguments":
        """The grid's defaults, or with ``quick`` its quick preset; flags given explicitly win."""
        if grid not in DEFAULTS:
            raise ReproduceError(f"--grid: unknown grid {grid!r}; choose one of {', '.join(DEFAULTS)}")
        if transport not in TRANSPORTS:
            raise ReproduceError(f"--transport: unknown transport {transport!r}; choose zenoh or inproc")
        base = {**DEFAULTS[grid], **(QUICK[grid] if quick else {})}
        given = {"seeds": seeds, "episodes": episodes, "steps": steps, "step_episodes": step_episodes,
                 "step_steps": step_steps}
        for name, value in given.items():
            if value is not None and value < 1:
                raise ReproduceError(f"--{name.replace('_', '-')}: must be at least 1 (got {value})")
        values = {k: base[k] if v is None else v for k, v in given.items()}
        kinds = tuple(dict.fromkeys(_kind(k) for k in adversaries)) if adversaries else base["adversaries"]
        if rewards:
            unknown = [r for r in rewards if r not in PAPER_GRID_REWARDS]
            if unknown:
                raise ReproduceError(f"--reward: unknown reward {unknown[0]!r}; choose from {', '.join(PAPER_GRID_REWARDS)}")
            chosen = tuple(r for r in PAPER_GRID_REWARDS if r in rewards)
        else:
            chosen = base["rewards"]
        end = episode_end or base["episode_end"]
        if end not in EPISODE_ENDS:
            raise ReproduceError(f"--episode-end: {end!r} is not one of {', '.join(EPISODE_ENDS)}")
        if grid != "paper" and (rewards or episode_end):
            raise ReproduceError(f"--reward and --episode-end belong to --grid paper; the {grid} grid runs Manhattan, fixed "
                                 "episodes")
        if aggregators and grid not in ("resilience", "navigation"):
            raise ReproduceError("--aggregator belongs to --grid resilience and --grid navigation")
        if (env is not None or agents is not None) and grid != "navigation":
            raise ReproduceError("--env and --agents belong to --grid navigation (the other grids are the paper's grid world)")
        if (learner is not None or worlds is not None) and grid != "navigation":
            raise ReproduceError("--learner and --worlds belong to --grid navigation (the other grids are the paper learner's)")
        if learner is not None and learner not in LEARNERS:
            raise ReproduceError(f"--learner: unknown learner {learner!r}; choose {' or '.join(LEARNERS)}")
        if worlds is not None and (worlds < 1 or learner is None or not LEARNERS[learner].rounds):
            raise ReproduceError(f"--worlds: {worlds} copies need {names_where(lambda k: k.rounds)} and at least 1")
        world = {"env": env or base["env"], "agents": base["agents"] if agents is None else agents,
                 "learner": learner or "paper", "worlds": worlds or 1}
        if world["agents"] < 2:
            raise ReproduceError(f"--agents: must be at least 2 (got {world['agents']})")
        unknown = [a for a in aggregators or [] if a not in AGGREGATORS]
        if unknown:
            raise ReproduceError(f"--aggregator: unknown aggregator {unknown[0]!r}; choose from {', '.join(AGGREGATORS)}")
        chosen_aggregators = tuple(a for a in AGGREGATORS if a in aggregators) if aggregators else base["aggregators"]
        if malicious_agent is not None and grid != "navigation":
            raise ReproduceError("--malicious-agent belongs to --grid navigation (the other grids make the paper's Agent 1, "
                                 "id 0, malicious)")
        if malicious_agent is not None and not 0 <= malicious_agent < world["agents"]:
            raise ReproduceError(f"--malicious-agent: {malicious_agent} is not an agent id of a run of {world['agents']} "
                                 f"agents; choose 0 to {world['agents'] - 1}")
        if attack_alone and (grid != "navigation" or "none" not in chosen_aggregators):
            raise ReproduceError("--attack-alone: the adversary kinds under the aggregator none belong to --grid navigation "
                                 "with --aggregator none among its aggregators")
        if ppo and LEARNERS[world["learner"]].section != "ppo":  # (--ppo KEY=VALUE: the ppo section's settings)
            raise ReproduceError("--ppo: the ppo learner's settings belong to --grid navigation --learner ppo")
        if (shares or agent_index) and grid != "navigation":
            raise ReproduceError("--share and --agent-index belong to --grid navigation (the other grids are the paper's, "
                                 f"which shares {sharing.DEFAULT})")
        try:
            chosen_shares = tuple(dict.fromkeys(sharing.parse(v) for v in shares)) if shares else (sharing.DEFAULT,)
        except ValueError as exc:
            raise ReproduceError(f"--share: {exc}") from None
        if agent_index and not any("actor" in sharing.networks(v) for v in chosen_shares):
            raise ReproduceError("--agent-index: it tells a shared actor which agent it acts for; add a --share with actor "
                                 "(it applies to the configurations that share the actor)")
        args = cls(grid=grid, transport=transport, adversaries=kinds, rewards=chosen, episode_end=end,
                   aggregators=chosen_aggregators, **values, **world, ppo=ppo_settings(ppo or []),
                   malicious_agent=MALICIOUS_AGENT if malicious_agent is None else malicious_agent,
                   attack_alone=attack_alone, shares=chosen_shares, agent_index=agent_index)
        if grid == "navigation":  # (another world's runs: what the run configuration refuses, refused before any run)
            configurations = args.configurations()
            for c in configurations[: len(configurations) // args.seeds]:  # (the first seed's: the others differ only in it)
                try:
                    c.run_config(transport)
                except ValidationError as exc:
                    field, line = describe_validation_error(exc, {f"ppo.{k}": flag for k, flag in PPO_FLAGS.items()})
                    raise ReproduceError(line if field.startswith("ppo.") else f"{c.name}: {line}") from None
        return args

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
            if self.learner != DEFAULT_LEARNER:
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
                            out.append(Configuration("resilience", "manhattan", mode, "fixed", "episode", topology, seed,
                                                     self.episodes, self.steps, aggregator))
            else:
                for schedule in ATTACK_SCHEDULES:
                    episodes, steps = (
                        (self.episodes, self.steps) if schedule == "episode" else (self.step_episodes, self.step_steps)
                    )
                    for topology in ATTACK_TOPOLOGIES:
                        for mode in modes:
                            out.append(Configuration("attacks", "manhattan", mode, "fixed", schedule, topology, seed,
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
            extra = {"learner": self.learner, "worlds": self.worlds} if self.learner != DEFAULT_LEARNER else {}
            extra |= {"attack_alone": True} if self.attack_alone else {}
            extra |= {"shares": list(self.shares)} if self.shares != (sharing.DEFAULT,) else {}
            extra |= {"agent_index": True} if self.agent_index else {}
            return {**common, "agents": self.agents, "env": self.env, "topologies": [f"complete-{self.agents}"],
                    "schedules": ["episode"], "aggregators": list(self.aggregators), "trim": RESILIENCE_TRIM, **extra}
        if self.grid == "resilience":
            return {**common, "agents": {t: load_topology(t).n_agents for t in RESILIENCE_TOPOLOGIES},
                    "rewards": ["manhattan"], "topologies": list(RESILIENCE_TOPOLOGIES), "schedules": ["episode"],
                    "aggregators": list(self.aggregators), "trim": RESILIENCE_TRIM, "round_timeout": ROUND_TIMEOUT}
        return {**common, "rewards": ["manhattan"], "topologies": list(ATTACK_TOPOLOGIES),
                "schedules": list(ATTACK_SCHEDULES), "episode_ends": ["fixed"]}


def _kind(name: str) -> str:
    try:
        kind = canonical(name)
    except ValueError as exc:
        raise ReproduceError(f"--adversary: {exc}") from None
    if kind == "cooperative":
        raise ReproduceError(f"--adversary: cooperative is not an adversary kind; choose from {', '.join(ADVERSARIES)}")
    return kind


# The paper's 200 episodes of 1000 steps; 5 seeds so that every comparison has a spread; the
# resilience grid's 60 episodes are 4.6x-8.6x the episode where its baseline reaches its plateau
# (docs/resilience/), the shipped studies' sizes.
DEFAULTS: dict[str, dict] = {
    "paper": {"seeds": 5, "episodes": 200, "steps": 1000, "adversaries": ("greedy", "adversarial"),
              "rewards": PAPER_GRID_REWARDS, "episode_end": "fixed", "step_episodes": 30, "step_steps": 200,
              "aggregators": ("metropolis",)},
    "attacks": {"seeds": 5, "episodes": 200, "steps": 1000, "adversaries": tuple(k for k in ADVERSARIES if k != "silent"),
                "rewards": ("manhattan",), "episode_end": "fixed", "step_episodes": 30, "step_steps": 200,
                "aggregators": ("metropolis",)},
    "resilience": {"seeds": 5, "episodes": 60, "steps": 1000, "adversaries": ADVERSARIES, "rewards": ("manhattan",),
                   "episode_end": "fixed", "step_episodes": 30, "step_steps": 200, "aggregators": RESILIENCE_AGGREGATORS},
    "navigation": {"seeds": 5, "episodes": 1000, "steps": 25, "adversaries": ("adversarial", "byzantine"),
                   "rewards": (), "episode_end": "fixed", "step_episodes": 30, "step_steps": 200,
                   "aggregators": ("none", "metropolis", "trimmed-mean"), "env": "mpe:simple_spread", "agents": 5},
}
for _grid in ("paper", "attacks", "resilience"):
    DEFAULTS[_grid] |= {"env": "grid", "agents": AGENTS}
# --quick: minutes become seconds; two seeds, so that the intervals are there to read.
QUICK: dict[str, dict] = {
    "paper": {"seeds": 2, "episodes": 6, "steps": 60},
    "attacks": {"seeds": 2, "episodes": 6, "steps": 60, "step_episodes": 2, "step_steps": 30},
    "resilience": {"seeds": 2, "episodes": 6, "steps": 60},
    "navigation": {"seeds": 2, "episodes": 6, "steps": 25},
}
