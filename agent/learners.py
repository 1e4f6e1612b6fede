"""The learners a run can use, by the name of the configuration's ``learner``: one description
(:class:`LearnerKind`) each, which the rest of the code looks up instead of testing names.

* ``paper`` (the default): the paper's actor-critic (:mod:`agent.paper`), one world per episode;
* ``ppo``: the same structure with PPO's update over rounds of batched worlds (:mod:`agent.ppo`);
* ``PACKAGE.MODULE:FACTORY``: a learner defined outside the package: any importable callable
  that returns a :class:`LearnerKind` (its learner a subclass of :class:`agent.base.Learner`).

A description says what a learner is called, where its settings are and their model, how its
episodes are played (one world per episode, by an environment or a lockstep rollout, with a
consensus round per step where it has a step schedule; or rounds of ``worlds`` copies played
whole: ``rounds``), which actions it can take, the tensors it sends
(its actor's, to the environment; its critic's and reward network's, to its neighbours) and its
own checks of the configuration. :func:`make_learner` makes a run's agent with it.
"""

from __future__ import annotations

import importlib
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import BaseModel

from consensus_swarm.agent.behaviours import adversary_settings, shared_shapes
from consensus_swarm.agent.detection import Detection
from consensus_swarm.agent.policy import actor_shapes
from consensus_swarm.agent.settings import LearningConfig, PPOConfig
from consensus_swarm.environment.world import Spaces

if TYPE_CHECKING:  # (the learners import torch: the configuration, which looks them up, does not need it)
    from consensus_swarm.agent.base import Learner

FACTORY = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_]\w*")
Shapes = dict[str, tuple[int, ...]]


@dataclass(frozen=True)
class LearnerKind:
    """One learner, as the run's configuration, processes and messages need to know it.

    ``make(cfg, settings, agent_id, common)``: agent ``agent_id``'s learner in the run configured by
    ``cfg`` (a ``config.RunConfig``), with its ``settings`` (:meth:`settings_of`) and ``common``, the
    keyword arguments every learner takes (:class:`agent.base.Learner`'s: seed, weights, behaviour,
    spaces, ...)."""

    name: str
    make: Callable[[Any, BaseModel | None, int, dict], Learner]
    help: str = ""  # what it is, in the help of ``--learner``
    settings: type[BaseModel] | None = None  # the model of its settings (None: it has none)
    section: str | None = None  # the RunConfig field that holds them (None: the config's ``learner_options``)
    rounds: bool = False  # plays rounds of ``worlds`` copies whole in the environment and learns once per round
    box_actions: bool = False  # acts on Box actions too (else on discrete ones only)
    step_schedule: bool = False  # learns at every step under ``schedule: step`` (``step_update``, in lockstep)
    check: Callable[[Any, BaseModel | None], None] | None = None  # its own checks: ValueError "field: why; fix"
    actors: Callable[[Any, Spaces, int], Shapes] | None = None  # (cfg, spaces, agent) -> its actor's tensors
    shared: Callable[[Any, Spaces], Shapes] | None = None  # (cfg, spaces) -> its critic's and reward network's
    label: Callable[[Any], str] | None = None  # its part of a run directory's default name (None: its name)

    def settings_of(self, cfg) -> BaseModel | None:
        """Its settings in the run configured by ``cfg``: its section, or the config's ``learner_options``
        validated by its model."""
        if self.section is not None:
            return getattr(cfg, self.section)
        return None if self.settings is None else self.settings.model_validate(cfg.learner_options)

    def actor_tensors(self, cfg, spaces: Spaces, agent: int = 0) -> Shapes:
        """Names and shapes of the tensors of agent ``agent``'s ``Actor`` messages."""
        if self.actors is not None:
            return self.actors(cfg, spaces, agent)
        return {k: tuple(v.shape) for k, v in make_learner(cfg, np.eye(cfg.agents), agent, spaces).actor_params().items()}

    def published(self, cfg, spaces: Spaces) -> Shapes:
        """Names and shapes of the critic's and reward network's tensors an agent publishes."""
        if self.shared is not None:
            return self.shared(cfg, spaces)
        learner = make_learner(cfg, np.eye(cfg.agents), 0, spaces)
        return {k: tuple(v.shape) for k, v in learner.shared_params(("reward", "critic")).items()}

    def run_label(self, cfg) -> str:
        return self.name if self.label is None else self.label(cfg)


def _actor_inputs(cfg, spaces: Spaces, agent: int) -> int:
    """An actor's inputs: the agent's observation, then with ``agent_index`` a one-hot of its index."""
    return spaces.of(agent).observation + (cfg.agents if cfg.agent_index else 0)


# ------------------------------------------------------------------ paper
def _paper(cfg, settings: LearningConfig, agent_id: int, common: dict) -> Learner:
    from consensus_swarm.agent.paper import PaperLearner

    return PaperLearner(agent_id, cfg.agents, settings, **common)


PAPER = LearnerKind(
    name="paper", make=_paper, settings=LearningConfig, section="learning", step_schedule=True,
    help="the paper's actor-critic with the reference code's per-episode updates (the grid's settings)",
    actors=lambda cfg, spaces, i: actor_shapes(_actor_inputs(cfg, spaces, i), cfg.learning.hidden, spaces.of(i).actions),
    shared=lambda cfg, spaces: shared_shapes(spaces.state, cfg.learning.hidden),
    label=lambda cfg: cfg.learning.schedule)


# -------------------------------------------------------------------- ppo
def _ppo(cfg, settings: PPOConfig, agent_id: int, common: dict) -> Learner:
    from consensus_swarm.agent.ppo import PPOLearner
    from consensus_swarm.runtime.threads import single_blas_thread

    single_blas_thread()
    return PPOLearner(agent_id, cfg.agents, settings, rounds=cfg.episodes, **common)


def _ppo_check(cfg, settings: PPOConfig) -> None:
    samples = cfg.worlds * cfg.steps
    if settings.minibatches > samples:
        raise ValueError(f"ppo.minibatches: {settings.minibatches} minibatches of a round of at most {samples} samples "
                         f"(--worlds x --steps); use at most {samples}")


def _ppo_actor(cfg, spaces: Spaces, agent: int) -> Shapes:
    """Its actor's layers, and on Box actions the Gaussian's ``log_std``."""
    own = spaces.of(agent)
    shapes = actor_shapes(_actor_inputs(cfg, spaces, agent), cfg.ppo.hidden, own.actions)
    return shapes | ({"log_std": (own.actions,)} if own.continuous else {})


def _ppo_shared(cfg, spaces: Spaces) -> Shapes:
    """Its critic's and reward network's tensors (with ``normalise``, their standardised output's statistics)."""
    import torch

    from consensus_swarm.agent.ppo import value_net

    net = value_net(spaces.state, cfg.ppo.hidden, cfg.ppo.normalise, torch.Generator())
    return {f"{name}/{k}": tuple(v.shape) for name in ("reward", "critic") for k, v in net.state_dict().items()}


PPO = LearnerKind(
    name="ppo", make=_ppo, settings=PPOConfig, section="ppo", rounds=True, box_actions=True, check=_ppo_check,
    help="the same structure (own actor; critic and reward network on the state, averaged) with PPO's update over "
         "batched worlds, discrete or Box actions",
    actors=_ppo_actor, shared=_ppo_shared, label=lambda cfg: "ppo")

LEARNERS: dict[str, LearnerKind] = {kind.name: kind for kind in (PAPER, PPO)}
_OUTSIDE: dict[str, LearnerKind] = {}  # PACKAGE.MODULE:FACTORY -> its description: a module is imported once per process


def learner_kind(name: str) -> LearnerKind:
    """The description of the learner ``name``: a shipped one, or ``PACKAGE.MODULE:FACTORY``'s
    (imported and called once per process). ValueError, one line naming the forms or what failed."""
    if name in LEARNERS:
        return LEARNERS[name]
    if name in _OUTSIDE:
        return _OUTSIDE[name]
    if not FACTORY.fullmatch(name):
        raise ValueError(f"{name!r} is not {', '.join(LEARNERS)} or PACKAGE.MODULE:FACTORY (a callable that returns an "
                         "agent.learners.LearnerKind)")
    module_name, _, attribute = name.partition(":")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # noqa: BLE001 - an import runs the module's own code
        first = str(exc).splitlines()[0][:200] if str(exc) else ""
        raise ValueError(f"{name}: cannot import {module_name} ({type(exc).__name__}: {first}); is it on PYTHONPATH?") from None
    factory = getattr(module, attribute, None)
    if not callable(factory):
        raise ValueError(f"{name}: {module_name} has no callable {attribute}")
    kind = factory()
    if not isinstance(kind, LearnerKind):
        raise ValueError(f"{name}: {attribute}() returned a {type(kind).__name__}, not an agent.learners.LearnerKind")
    _OUTSIDE[name] = kind
    return kind


def learner_help() -> str:
    """The help of the configuration's ``learner``: every shipped learner, and the outside form."""
    return "; ".join([*(f"{k.name}: {k.help}" for k in LEARNERS.values()),
                      "PACKAGE.MODULE:FACTORY: a learner defined outside the package (a callable that returns an "
                      "agent.learners.LearnerKind; docs/architecture.md, \"Where a change goes\")"])


def names_where(test: Callable[[LearnerKind], bool]) -> str:
    """``--learner NAME`` of every shipped learner that passes ``test`` (what an error proposes)."""
    return " or ".join(f"--learner {k.name}" for k in LEARNERS.values() if test(k))


def make_learner(cfg, weights: np.ndarray, agent_id: int, spaces: Spaces | None = None) -> Learner:
    """Agent ``agent_id`` of the run configured by ``cfg`` (a ``config.RunConfig``), its networks
    sized by its world's ``spaces`` (:func:`environment.registry.spaces_of`)."""
    import torch

    from consensus_swarm.environment.registry import spaces_of

    torch.set_num_threads(1)  # same kernels, same float sums, whichever process runs the agent
    common = {"weights": weights, "behaviour": cfg.behaviours()[agent_id], "adversary": adversary_settings(cfg),
              "detection": Detection(cfg.detect_threshold, cfg.detect_rounds, cfg.detect), "param_limit": cfg.param_limit,
              "spaces": spaces or spaces_of(cfg), "seed": cfg.seed, "share": cfg.share, "agent_index": cfg.agent_index}
    kind = learner_kind(cfg.learner)
    return kind.make(cfg, kind.settings_of(cfg), agent_id, common)


__all__ = ["LEARNERS", "PAPER", "PPO", "LearnerKind", "learner_help", "learner_kind", "make_learner", "names_where"]
