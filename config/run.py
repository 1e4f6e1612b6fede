"""The run configuration, :class:`RunConfig`: everything that determines a run's numbers (and where it
writes them), in sections: the world, the episodes, the malicious agents, the processes and their
timeouts, the defence (:class:`protocol.defence.Defence`'s fields), detection, the learner, the
scheduled changes. Validated by pydantic, loadable from YAML (:func:`build_config`: a file and
the command line's flags together)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from consensus_swarm.agent import sharing
from consensus_swarm.agent.behaviours import ADVERSARIES, DEFAULT_ADVERSARY, check_faulty_params, parse_malicious
from consensus_swarm.agent.learners import LEARNERS, LearnerKind, learner_help, learner_kind, names_where
from consensus_swarm.agent.settings import LearningConfig, PPOConfig
from consensus_swarm.config.changes import Change, InlineTopology, check_aggregator, inline, topology_spec
from consensus_swarm.config.files import ConfigError, check_endpoint, describe_validation_error, load_config_file
from consensus_swarm.environment.registry import check, kind, spaces_of
from consensus_swarm.environment.rewards import REWARDS
from consensus_swarm.protocol.defence import AGGREGATOR_HELP, CLIP_HELP, TRIM_HELP, AggregatorName, Clip, Defence, Trim
from consensus_swarm.protocol.messages import MAX_FRAME
from consensus_swarm.runtime.arithmetic import Arithmetic
from consensus_swarm.topologies import Topology, TopologyError
from consensus_swarm.topologies.robustness import max_trim
from consensus_swarm.topologies.weights import neighbours

EpisodeEnd = Literal["fixed", "consensus"]
RewardName = Literal[tuple(REWARDS)]  # type: ignore[valid-type]  # environment.rewards.REWARDS
Transport = Literal["zenoh", "inproc"]
# The largest frame a process accepts bounds an episode's length: the environment's record of it
# (positions, actions, rewards: 24 bytes per agent and step) and each agent's trajectory (20)
# travel in one frame each.
EPISODE_FRAME_BYTES_PER_AGENT_STEP = 24
EPISODE_FRAME_OVERHEAD = 64 * 1024


class _FlowPairsDumper(yaml.SafeDumper):
    """Writes short lists of numbers (edges) on one line: ``[0, 1]``."""


_FlowPairsDumper.add_representer(
    list,
    lambda d, v: d.represent_sequence(
        "tag:yaml.org,2002:seq", v, flow_style=bool(v) and all(isinstance(x, (int, float)) for x in v)
    ),
)

SECTIONS = tuple(dict.fromkeys(k.section for k in LEARNERS.values() if k.section))  # its nested models: the learners' settings
GRID_FIELDS = frozenset({"grid_size", "reward", "n_norm", "episode_end", "adversary_targets"})  # the grid world's own settings


class RunConfig(BaseModel):
    """Everything that determines a run's numbers (and where it writes them)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    # ---- the world
    env: str = Field("grid", description="the world: grid (the paper's grid world), mpe:NAME (a particle environment of mpe2, "
                                         "e.g. mpe:simple_spread), vmas:NAME (a VMAS scenario, batched copies; the ppo "
                                         "learner, e.g. vmas:simple_spread), or PACKAGE.MODULE:FACTORY (any importable "
                                         "callable that returns a PettingZoo ParallelEnv)")
    env_options: dict[str, Any] = Field(default_factory=dict,
            description="mpe:NAME: the scenario's arguments (local_ratio, ...); PACKAGE.MODULE:FACTORY: the factory's keyword "
                        "arguments; config file only")
    continuous_actions: bool = Field(False, description="mpe:NAME and vmas:NAME: Box actions (forces; the ppo learner's "
                                                        "Gaussian actor) instead of the world's discrete ones")
    # ---- the agents and the episodes
    agents: int = Field(5, ge=2, description="number of agents N (given to an mpe or vmas scenario "
                                                 "that takes a number; a world of fixed agents needs its own count)")
    grid_size: int = Field(6, ge=2, description="grid: side of the square grid; the consensus cell is the last "
                                                     "cell")
    episodes: int = Field(200, ge=1, description="episodes per run")
    steps: int = Field(1000, ge=1, description="steps per episode (the most, with episode_end consensus)")
    worlds: int = Field(1, ge=1, le=65536, description="a learner of rounds (ppo): copies of the world played in every round "
                                                       "(episode), each seeded from (seed, episode, copy); episodes.csv holds "
                                                       "their means")
    episode_end: EpisodeEnd = Field("fixed", description="grid: fixed, every episode runs all its steps, as the paper's; "
                                                         "consensus, it ends once every agent is on the consensus cell")
    reward: RewardName = Field("manhattan", description="grid: the immediate reward, (8) manhattan, (9) euclidean, (10) "
                                                        "n-norm, (11) chebyshev as printed, chebyshev-true, (12) combined")
    n_norm: float = Field(5.0, ge=3, description="grid: n of the n-norm reward (eq. 10), n >= 3")
    # ---- the graph
    topology: str | InlineTopology | None = Field(
        None, description="graph file, or a shipped graph name such as ring-5 (an inline graph in a resolved config); none: "
                          "the complete graph"
    )
    # ---- the malicious agents
    malicious: list[str] = Field(default_factory=list, description="a malicious agent as ID, NAME, ID:KIND or NAME:KIND "
                                                                   "(0-based id, or the world's name of the agent, e.g. "
                                                                   f"speaker_0; KIND one of {', '.join(ADVERSARIES)}; "
                                                                   f"{DEFAULT_ADVERSARY} when none is given)")
    adversary_targets: list[int] | None = Field(None, description="grid, adversarial kind: the cell it pulls each agent to, "
                                                                  "one per agent in id order; none: itself to the consensus "
                                                                  "cell, every other agent to cell 0")
    adversary_consensus: Literal["skip", "join"] = Field(
        "skip", description="adversarial kind: skip eq. (4), or join the averaging as the reference code's adversary did"
    )
    byzantine_scale: float = Field(-10.0, description="byzantine kind: it publishes its parameters times this factor")
    byzantine_noise: float | None = Field(
        None,
        gt=0,
        le=1e3,
        description="byzantine kind: publish Gaussian noise of this standard deviation instead of scaled parameters",
    )
    faulty_params: str | None = Field(None, description="faulty kind: a .npz of the critic and reward-network tensors it "
                                                        "publishes (named as in its Parameters messages); none: those it holds "
                                                        "when it turns faulty")
    # ---- the numbers and the files
    seed: int = Field(0, ge=0, description="seed of every random number in the run: same seed, same numbers, on either transport")
    arithmetic: Arithmetic = Field("portable", description="portable: the same kernels on every x86-64 CPU with AVX2, so a "
                                                           "seed gives the same numbers on every machine; native: the "
                                                           "machine's fastest kernels, numbers then depend on the CPU")
    save_trajectories: bool = Field(False, description="also write trajectories.npz and trajectories.mat")
    # ---- the processes and their timeouts
    transport: Transport = Field("zenoh", description="zenoh: an OS process per agent and one for the environment; inproc: all "
                                                      "in one process, same numbers")
    listen: str | None = Field(None, description="zenoh: the hub endpoint the coordinator opens, e.g. tcp/127.0.0.1:7447; "
                                                 "none: a free loopback port")
    timeout: float = Field(120.0, gt=0, description="seconds a swarm process waits for a message before the run stops, naming "
                                                    "who is late")
    liveness: float = Field(5.0, gt=0, description="seconds of silence after which a (frozen) swarm process is declared dead "
                                                   "and restarted (longer for more than 20 agents: their processes share the "
                                                   "cores, and a busy one stays silent longer)")
    hang_timeout: float = Field(60.0, gt=0, description="seconds without progress of a swarm process's Python main loop (a "
                                                        "deadlock, a wait outside the bus) after which it kills itself and is "
                                                        "recovered like a killed one")
    # ---- the defence (protocol.defence.Defence's fields)
    aggregator: AggregatorName = Field("metropolis", description=AGGREGATOR_HELP)
    trim: Trim = Field(1, description=TRIM_HELP)
    clip: Clip = Field(1.0, description=CLIP_HELP)
    # ---- detection
    detect: bool = Field(True, description="every cooperative agent scores each neighbour at every consensus round "
                                           "(suspicion.csv); off saves its cost, about half a millisecond per round")
    detect_threshold: float = Field(3.0, gt=1, description="detection: a neighbour whose score (its distance from the others' "
                                                           "median over the typical one) exceeds this is suspicious")
    detect_rounds: int = Field(5, ge=1, description="detection: ... for this many consecutive consensus rounds: suspected")
    isolate: bool = Field(False, description="drop every link of a suspected agent at the next episode boundary (a logged "
                                             "topology change)")
    # ---- the consensus rounds and the rollout
    round_timeout: float | None = Field(None, gt=0, description="seconds a consensus round waits for its neighbours before it "
                                                                "goes on with those that arrived (their missing weights go to "
                                                                "the agent's own); none: wait up to --timeout, then stop")
    param_limit: float = Field(1e6, gt=0, description="a neighbour's parameter set with any |value| above this is dropped like "
                                                      "a missing one (consensus.csv's missing counts it): finite values too "
                                                      "large for any network to use")
    rollout: Literal["auto", "environment", "lockstep"] = Field("auto",
            description="how an episode is played: environment (the environment plays it whole with every agent's actor and "
                        "random state, one frame per agent and episode each way; episode schedule only), lockstep (the agents "
                        "act step by step, a frame per agent and step each way; the step schedule, which learns at every step, "
                        "needs it); auto: environment under the episode schedule, lockstep under the step schedule. The "
                        "numbers are the same")
    # ---- what goes through consensus
    share: str = Field(sharing.DEFAULT, description="which of every agent's networks go through consensus: a comma-separated "
                                                    "set of actor, critic, reward; critic,reward is the paper's; with actor "
                                                    "every agent also averages its actor with its neighbours' after each "
                                                    "update, by the aggregator in force (not in the paper)")
    agent_index: bool = Field(False, description="a one-hot of the agent's index appended to its actor's input, so that a "
                                                 "shared actor (share with actor) can still give agents different roles "
                                                 "(EPyMARL's and MAPPO's for a shared policy)")
    # ---- the learner
    learner: str = Field("paper", description=learner_help())
    learning: LearningConfig = Field(default_factory=LearningConfig)
    ppo: PPOConfig = Field(default_factory=PPOConfig)
    learner_options: dict[str, Any] = Field(default_factory=dict,
            description="PACKAGE.MODULE:FACTORY: the outside learner's settings (validated by its settings model); config "
                        "file only")
    # ---- changes scheduled by episode
    changes: list[Change] = Field(default_factory=list, description="behaviour and topology changes scheduled by episode")

    @field_validator("malicious", mode="before")
    @classmethod
    def _malicious(cls, value):
        if not isinstance(value, list):
            return value
        items = [parse_malicious(item) for item in value]
        return [f"{agent}:{kind}" for agent, kind in items]

    @field_validator("learner")
    @classmethod
    def _learner(cls, value: str) -> str:
        learner_kind(value)  # (ValueError: one line naming the forms, or what failed)
        return value

    @field_validator("share", mode="before")
    @classmethod
    def _share(cls, value):
        return sharing.parse(value) if isinstance(value, (str, list, tuple)) else value

    @model_validator(mode="after")
    def _check(self) -> "RunConfig":
        if "liveness" not in self.model_fields_set and self.agents > 20:  # 100 agents on 2 cores: 5 s is too short
            self.liveness = self.agents / 4
        if self.listen is not None:
            check_endpoint(self.listen, "listen")
        try:
            world = kind(self.env)
        except ValueError as exc:
            raise ValueError(f"env: {exc}") from None
        grid_only = sorted(f for f in GRID_FIELDS if getattr(self, f) != type(self).model_fields[f].default)
        if world != "grid" and grid_only:
            raise ValueError(f"{grid_only[0]}: a setting of the grid world, not of env {self.env}; drop it")
        if world == "grid" and self.env_options:
            raise ValueError("env_options: the grid world has none (its settings are grid_size, reward, ...); drop them")
        if world == "grid" and self.agents > self.grid_size**2:
            raise ValueError(f"agents: {self.agents} agents do not fit on {self.grid_size**2} distinct cells")
        ids = list(self.malicious_kinds())  # (agents given by name are checked once the world is known: with_agent_ids)
        bad = [m for m in ids if isinstance(m, int) and not 0 <= m < self.agents]
        if bad:
            raise ValueError(f"malicious: ids {bad} outside 0..{self.agents - 1} (ids are 0-based)")
        if len(ids) != len(self.malicious):
            raise ValueError(f"malicious: {self.malicious} names an agent twice")
        cells = self.grid_size**2
        if self.adversary_targets is not None:
            if len(self.adversary_targets) != self.agents:
                raise ValueError(f"adversary_targets: {len(self.adversary_targets)} cells given, need one per agent "
                                 f"({self.agents})")
            off = [c for c in self.adversary_targets if not 0 <= c < cells]
            if off:
                raise ValueError(f"adversary_targets: cells {off} are off the {self.grid_size}x{self.grid_size} grid (cells "
                                 f"0..{cells - 1})")
        if not math.isfinite(self.byzantine_scale) or not 0 < abs(self.byzantine_scale) <= 1e3:
            raise ValueError(f"byzantine_scale: {self.byzantine_scale} must be finite, non-zero and at most 1000 in magnitude")
        if self.faulty_params is not None:
            if not Path(self.faulty_params).is_file():
                raise ValueError(f"faulty_params: {self.faulty_params}: no such file")
            if world == "grid":  # (another world's sizes are known once its env is made: check_world)
                self.check_faulty(spaces_of(self))
        for c in self.changes:
            for who in (c.agent, c.isolate):  # (agents given by name: checked in with_agent_ids)
                if isinstance(who, int) and who >= self.agents:
                    raise ValueError(f"changes: agent {who} outside 0..{self.agents - 1} (ids are 0-based)")
        frame = EPISODE_FRAME_BYTES_PER_AGENT_STEP * (self.steps + 1) * self.agents + EPISODE_FRAME_OVERHEAD
        if frame > MAX_FRAME:
            most = (MAX_FRAME - EPISODE_FRAME_OVERHEAD) // (EPISODE_FRAME_BYTES_PER_AGENT_STEP * self.agents) - 1
            raise ValueError(f"steps: an episode of {self.steps} steps of {self.agents} agents travels in frames of "
                             f"{frame / 2**20:.1f} MiB, more than the {MAX_FRAME >> 20} MiB a process accepts; "
                             f"at most {most} steps for {self.agents} agents")
        if self.learning.schedule == "step" and "environment" in (self.rollout, *(c.rollout for c in self.changes)):
            raise ValueError("rollout: environment rollouts need the episode schedule (the actor is fixed during an "
                             "episode); the step schedule updates it at every step: use --rollout lockstep or auto")
        self._check_learner(world)
        if self.agent_index and "actor" not in sharing.networks(self.share):
            raise ValueError(f"agent_index: it tells a shared actor which agent it acts for, and share {self.share} keeps "
                             "every actor private (its own agent's already); add actor to --share or drop --agent-index")
        kinds = set(self.malicious_kinds().values()) | {c.behaviour for c in self.changes if c.behaviour}
        if "silent" in kinds and self.round_timeout is None:
            raise ValueError("round_timeout: a silent agent never publishes, so its neighbours' rounds need a "
                             "round_timeout (e.g. --round-timeout 1) to go on without it")
        return self

    def learner_kind(self) -> LearnerKind:
        """The description of the run's learner (:mod:`agent.learners`)."""
        return learner_kind(self.learner)

    def batched(self) -> bool:
        """Whether the run's learner plays rounds of ``worlds`` copies whole (:mod:`environment.batch`)."""
        return self.learner_kind().rounds

    def _check_learner(self, world: str) -> None:
        """What the run's learner can run (its description, :mod:`agent.learners`): a learner of rounds
        plays whole rounds of batched worlds in the environment, another one world per episode; then
        its settings and its own checks."""
        if self.continuous_actions and world not in ("mpe", "vmas"):
            raise ValueError(f"continuous_actions: a setting of mpe:NAME and vmas:NAME worlds, not of env {self.env}; "
                             "drop it (a factory's env has its own action space)")
        learner = self.learner_kind()
        by_rounds = names_where(lambda k: k.rounds)
        if not learner.rounds:
            if self.worlds > 1:
                raise ValueError(f"worlds: the {learner.name} learner learns from one episode of one world at a time; "
                                 f"--worlds {self.worlds} needs {by_rounds}")
            if world == "vmas":
                raise ValueError(f"learner: {self.env} is a batched VMAS world, played by a learner of rounds; add {by_rounds}")
        by_steps = names_where(lambda k: k.step_schedule)
        if self.learning.schedule == "step" and not learner.step_schedule:
            if learner.rounds:
                raise ValueError(f"schedule: the {learner.name} learner updates once per round of its batched worlds; the "
                                 "step schedule (a consensus round per step) is the paper learner's: drop --schedule step or "
                                 f"use {by_steps}")
            raise ValueError(f"schedule: the {learner.name} learner learns once per episode; the step schedule (a consensus "
                             f"round per step) is the paper learner's: drop --schedule step or use {by_steps}")
        if learner.rounds and "lockstep" in (self.rollout, *(c.rollout for c in self.changes)):
            raise ValueError(f"rollout: the {learner.name} learner's rounds are played whole in the environment; lockstep "
                             "rollouts are the paper learner's: use --rollout auto or environment")
        if self.learner_options and learner.section is not None:
            raise ValueError(f"learner_options: the {learner.name} learner's settings are its {learner.section} section; "
                             "drop learner_options")
        try:
            settings = learner.settings_of(self)
        except ValidationError as exc:
            _, line = describe_validation_error(exc, {})
            raise ValueError(f"learner_options.{line}") from None
        if learner.check is not None:
            learner.check(self, settings)

    def check_frames(self, spaces) -> None:
        """Under a learner of rounds a round's trajectory travels to every agent in one frame: refuse a round too large for it."""
        if not self.batched():
            return
        action = 8 * (spaces.actions if spaces.continuous else 1)
        per_step = 4 * (spaces.state + (0 if spaces.shared else spaces.observation)) + 8 * spaces.agents + action
        if self.env == "grid":
            per_step += 8 * spaces.agents  # (the grid's positions travel: the adversarial kind's objective needs them)
        size = per_step * (self.steps + 1) * self.worlds + EPISODE_FRAME_OVERHEAD
        if size > MAX_FRAME:
            most = max((MAX_FRAME - EPISODE_FRAME_OVERHEAD) // (per_step * (self.steps + 1)), 1)
            raise ValueError(f"worlds: a round of {self.worlds} copies x {self.steps} steps travels to every agent in a frame "
                             f"of {size / 2**20:.1f} MiB, more than the {MAX_FRAME >> 20} MiB a process accepts; "
                             f"use at most --worlds {most} for {self.steps} steps")

    def rollout_mode(self) -> str:
        """The rollout the run starts with: ``auto`` resolved by the schedule."""
        if self.rollout != "auto":
            return self.rollout
        return "lockstep" if self.learning.schedule == "step" else "environment"

    def check_faulty(self, spaces) -> None:
        """The faulty_params file against the networks the run's learner publishes in a world of ``spaces``."""
        try:
            check_faulty_params(self.faulty_params, self.learner_kind().published(self, spaces))
        except ValueError as exc:
            raise ValueError(f"faulty_params: {exc}") from None

    def check_world(self) -> None:
        """Make the run's env and play one episode of random actions (``environment.registry.check``):
        an env the tool cannot run is refused here, before any process starts (EnvError, one line)."""
        spaces = check(self)
        learner, box = self.learner_kind(), names_where(lambda k: k.box_actions)
        if spaces.mixed and not learner.box_actions:
            raise ValueError(f"learner: env {self.env} has Discrete and Box agents ({spaces.describe_actions()}); the "
                             f"{learner.name} learner chooses among discrete actions: use {box}")
        if spaces.continuous and not learner.box_actions:
            raise ValueError(f"learner: env {self.env} has Box actions ({spaces.actions} values); the {learner.name} learner "
                             f"chooses among discrete actions: use {box}")
        self.check_frames(spaces)
        if "actor" in sharing.networks(self.share):
            why = sharing.unlike_actors([learner.actor_tensors(self, spaces, i) for i in range(self.agents)],
                                        [spaces.name(i) for i in range(self.agents)],
                                        [spaces.of(i).describe_actions() for i in range(self.agents)])
            if why is not None:
                raise ValueError(f"share: {why}")
        if self.faulty_params is not None and self.env != "grid":
            self.check_faulty(spaces)

    def defence(self) -> Defence:
        """The defence the run starts with."""
        return Defence(aggregator=self.aggregator, trim=self.trim, clip=self.clip)

    def malicious_kinds(self) -> dict[int, str]:
        """The malicious agents and their kinds, by id (by name where a name was given and not yet
        resolved: :meth:`with_agent_ids`)."""
        return dict(parse_malicious(m) for m in self.malicious)

    def with_agent_ids(self) -> "RunConfig":
        """This config with every agent given by its world's name (a malicious agent, a scheduled
        change's ``agent`` or ``isolate``) given by its id (ValueError naming the field and the
        world's agents for a name it does not have)."""
        items = [parse_malicious(m) for m in self.malicious]
        named = [(k, f) for k, c in enumerate(self.changes) for f in ("agent", "isolate") if isinstance(getattr(c, f), str)]
        if all(isinstance(agent, int) for agent, _ in items) and not named:
            return self
        spaces = spaces_of(self)
        resolved = []
        for agent, behaviour in items:
            try:
                resolved.append((spaces.agent_of(agent), behaviour))
            except ValueError as exc:
                raise ValueError(f"malicious: {exc}") from None
        ids = [i for i, _ in resolved]
        if len(set(ids)) != len(ids):
            raise ValueError(f"malicious: {self.malicious} names an agent twice")
        changes = list(self.changes)
        for k, field in named:
            try:
                changes[k] = changes[k].model_copy(update={field: spaces.agent_of(getattr(changes[k], field))})
            except ValueError as exc:
                raise ValueError(f"changes.{k}.{field}: {exc}") from None
        return self.model_copy(update={"malicious": [f"{i}:{kind}" for i, kind in resolved], "changes": changes})

    def behaviours(self) -> list[str]:
        kinds = self.with_agent_ids().malicious_kinds()  # (agents given by name: by their ids)
        return [kinds.get(i, "cooperative") for i in range(self.agents)]

    def resolve_topology(self) -> Topology:
        """The communication graph at the start of the run, checked against ``agents``."""
        return topology_spec(self.topology, self.agents, "config 'topology'")

    def check_defence(self) -> None:
        """The aggregator against the graph it starts on, and isolation against what can be detected."""
        topo = self.resolve_topology()
        check_aggregator(self.defence(), topo, "trim")
        if self.isolate and not self.detect:
            raise TopologyError("isolate: detection is off (--no-detect), so there is nothing to detect; drop one of them")
        if self.isolate and not any(len(neighbours(topo.weights, i)) >= 2 for i in range(topo.n_agents)):
            raise TopologyError("isolate: no agent has two neighbours to compare, so nothing can be detected; "
                                "drop --isolate or use a denser graph")

    def trim_warning(self) -> str | None:
        """A warning when the trim exceeds what the graph guarantees: (2H+1)-robustness (exact up to
        ``topologies.robustness.EXACT_UP_TO`` agents, the degree bound above)."""
        if not self.defence().trims:
            return None
        topo = self.resolve_topology()
        h, bound = max_trim(topo.n_agents, topo.edges)
        largest, how = (h, "is") if h is not None else (bound, "is at most")
        if self.trim <= largest:
            return None
        return (f"trim: H={self.trim} exceeds the graph's max_trim, which {how} {largest} ({topo.name} is not "
                f"{2 * self.trim + 1}-robust): W-MSR's guarantee against {self.trim} adversaries per neighbourhood does not hold")

    def resolved(self) -> "RunConfig":
        """This config with every topology inlined, so the written config.yaml alone reproduces the run."""
        changes = [
            c
            if c.topology is None
            else c.model_copy(
                update={"topology": inline(topology_spec(c.topology, self.agents, f"config 'changes' (episode {c.episode})"))}
            )
            for c in self.changes
        ]
        faulty = None if self.faulty_params is None else str(Path(self.faulty_params).absolute())
        return self.model_copy(update={"topology": inline(self.resolve_topology()), "changes": changes, "faulty_params": faulty})

    def to_yaml(self) -> str:
        """The configuration as YAML (``learner_options`` only where an outside learner has them)."""
        data = self.model_dump(mode="json", exclude=set() if self.learner_options else {"learner_options"})
        return yaml.dump(data, Dumper=_FlowPairsDumper, sort_keys=False)


def build_config(file: Path | None, overrides: dict, flags: dict[str, str] | None = None) -> RunConfig:
    """Config file values, then every CLI override that was given, validated together."""
    data = load_config_file(file) if file else {}
    for name in SECTIONS:
        if not isinstance(data.get(name) or {}, dict):
            where = f"{file}: " if file else ""
            raise ConfigError(f"{where}{name}: must be a mapping of {name} fields (got {data[name]!r}); "
                              f"write them indented under {name}:")
    sections = {name: dict(data.get(name) or {}) for name in SECTIONS}
    for key, value in overrides.items():
        if value is None:
            continue
        section, _, field = key.partition(".")
        if field and section in sections:
            sections[section][field] = value
        else:
            data[key] = value
    for name, values in sections.items():
        if values:
            data[name] = values
    given = {k for k, v in overrides.items() if v is not None}
    try:
        cfg = RunConfig.model_validate(data)
    except ValidationError as exc:
        field, line = describe_validation_error(exc, {k: v for k, v in (flags or {}).items() if k in given})
        raise ConfigError(line if field in given or not file else f"{file}: {line}") from None
    try:
        cfg.resolved()
    except TopologyError as exc:
        raise ConfigError(str(exc) if "topology" in given or not file or str(file) in str(exc) else f"{file}: {exc}") from None
    try:
        cfg.check_world()
    except ValueError as exc:  # EnvError, and a faulty_params file that does not fit the env's networks
        raise ConfigError(str(exc) if "env" in given or not file else f"{file}: {exc}") from None
    try:
        cfg = cfg.with_agent_ids()
    except ValueError as exc:
        if "malicious" in given and str(exc).startswith("malicious: "):
            raise ConfigError(f"{(flags or {}).get('malicious', 'malicious')}: {str(exc).partition(': ')[2]}") from None
        raise ConfigError(f"{file}: {exc}" if file else str(exc)) from None
    try:
        cfg.check_defence()
    except TopologyError as exc:
        field, _, rest = str(exc).partition(": ")
        relevant = {field, "aggregator", "topology"} & given
        name = (flags or {}).get(field, field) if relevant else field
        raise ConfigError(f"{name}: {rest}" if relevant or not file else f"{file}: {exc}") from None
    return cfg
