"""The worlds a run can be played in, by the name of the configuration's ``env``.

* ``grid`` (the default): the paper's grid world (:mod:`environment.grid`);
* ``mpe:NAME``: a multi-agent particle environment of ``mpe2`` (:mod:`environment.mpe`);
* ``vmas:NAME``: a VMAS scenario (:mod:`environment.vmas`), which batches its copies itself;
* ``PACKAGE.MODULE:FACTORY``: any importable callable that returns a PettingZoo ``ParallelEnv``
  (:mod:`environment.parallel_world`), called with the configuration's ``env_options``.

:func:`play_world` builds the world of a run (the environment process, the in-process runner):
one world (:func:`make_world`), or B copies (:func:`make_batch`, :mod:`environment.batch`,
``--worlds B``) for a learner of rounds (``ppo``; the configuration's ``batched()``);
:func:`spaces_of` gives every process the sizes of its networks; :func:`check` refuses, before any
process starts, an env the tool cannot run (one line naming it and the reason).
"""

from __future__ import annotations

import importlib
import json
import re

import numpy as np

from consensus_swarm.environment.batch import BatchWorld, Copies
from consensus_swarm.environment.parallel_world import ENV_STREAM, EnvError, ParallelWorld, checked, random_actions, timed_spaces
from consensus_swarm.environment.world import Measure, Spaces, World
from consensus_swarm.runtime.threads import single_blas_thread

FACTORY = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_]\w*")


def kind(env: str) -> str:
    """``grid``, ``mpe``, ``vmas`` or ``factory``; ValueError naming the forms for anything else."""
    if env == "grid":
        return "grid"
    for prefix in ("mpe", "vmas"):
        if env.startswith(prefix + ":") and re.fullmatch(r"\w+", env[len(prefix) + 1:]):
            return prefix
    if FACTORY.fullmatch(env):
        return "factory"
    raise ValueError(f"{env!r} is not grid, mpe:NAME (e.g. mpe:simple_spread), vmas:NAME (e.g. vmas:simple_spread) "
                     "or PACKAGE.MODULE:FACTORY")


def _factory(env: str, options: dict):
    module_name, _, attribute = env.partition(":")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # noqa: BLE001 - an import runs the module's own code
        raise EnvError(f"env {env}: cannot import {module_name} ({type(exc).__name__}: "
                       f"{str(exc).splitlines()[0][:200] if str(exc) else ''})") from None
    make = getattr(module, attribute, None)
    if not callable(make):
        raise EnvError(f"env {env}: {module_name} has no callable {attribute}")
    return lambda: make(**options)


def _make(cfg, timed: bool = False):
    """``(name, make env, wrap env -> world)`` of a run's PettingZoo world (``timed``: its state
    ends with the episode's elapsed fraction, as the ``ppo`` learner's copies have it)."""
    if kind(cfg.env) == "mpe":
        from consensus_swarm.environment import mpe

        name = cfg.env[4:]
        options = {"continuous_actions": cfg.continuous_actions, **cfg.env_options}
        return cfg.env, mpe.factory(name, cfg.agents, cfg.steps, options), lambda env: mpe.wrap(
            name, env, seed=cfg.seed, max_steps=cfg.steps, timed=timed)
    return cfg.env, _factory(cfg.env, dict(cfg.env_options)), lambda env: ParallelWorld(
        cfg.env, env, seed=cfg.seed, max_steps=cfg.steps, timed=timed)


def make_world(cfg) -> World:
    """The world of a run (``cfg`` a ``config.RunConfig``) for a learner of one world per episode, seeded from the run's seed."""
    if cfg.env == "grid":
        from consensus_swarm.environment.grid import make_world as grid

        return grid(cfg)
    _, make, wrap = _make(cfg)
    return wrap(make())


def _vmas(cfg, copies: int):
    from consensus_swarm.environment.vmas import VmasWorld

    return VmasWorld(cfg.env[5:], copies=copies, seed=cfg.seed, max_steps=cfg.steps, agents=cfg.agents,
                     continuous=cfg.continuous_actions, options=dict(cfg.env_options))


def make_batch(cfg) -> BatchWorld:
    """The ``cfg.worlds`` copies of the run's world that a learner of rounds (``ppo``) plays (:mod:`environment.batch`)."""
    single_blas_thread()
    if kind(cfg.env) == "vmas":
        return _vmas(cfg, cfg.worlds)
    if cfg.env == "grid":
        from consensus_swarm.environment.grid import make_world as grid

        return Copies([grid(cfg) for _ in range(cfg.worlds)], cfg.seed)
    _, make, wrap = _make(cfg, timed=True)  # (the time in the state: docs/algorithm.md)
    return Copies([wrap(make()) for _ in range(cfg.worlds)], cfg.seed)


def play_world(cfg) -> "World | BatchWorld":
    """What the run's environment plays: :func:`make_batch` for a learner of rounds (``cfg.batched()``:
    ``ppo``), else :func:`make_world`."""
    return make_batch(cfg) if cfg.batched() else make_world(cfg)


def _key(cfg) -> tuple:
    return (cfg.env, json.dumps(cfg.env_options, sort_keys=True, default=str), cfg.agents, cfg.steps, cfg.continuous_actions)


_SPACES: dict[tuple, Spaces] = {}  # (env, options, agents, steps) -> its spaces: an env is made once per process


def _spaces(key: tuple, cfg) -> Spaces:
    if key not in _SPACES:
        if kind(cfg.env) == "vmas":
            _SPACES[key] = _vmas(cfg, 1).spaces
        else:
            name, make, _ = _make(cfg)
            _SPACES[key] = checked(name, make, cfg.agents, cfg.steps, probe=False)
    return _SPACES[key]


def spaces_of(cfg) -> Spaces:
    """The sizes the run's world gives its agents' networks (an env is made once per process to read them)."""
    if cfg.env == "grid":
        from consensus_swarm.environment.grid import N_ACTIONS

        return Spaces(agents=cfg.agents, actions=N_ACTIONS, observation=cfg.agents, state=cfg.agents, shared=True)
    return _as_played(cfg, _spaces(_key(cfg), cfg))


def _as_played(cfg, spaces: Spaces) -> Spaces:
    """A PettingZoo world's spaces as the run plays it: a learner of rounds' copies (``ppo``'s) end their
    state with the elapsed fraction (:func:`make_batch`; a VMAS world's state has it already)."""
    return timed_spaces(spaces) if cfg.batched() and kind(cfg.env) != "vmas" else spaces


def names_of(cfg) -> tuple[str, ...]:
    """The world's names of its agents where they are unlike (``episodes.csv``'s ``name`` column);
    empty for a world of like agents, whose files have no such column."""
    if cfg.env == "grid":
        return ()
    spaces = spaces_of(cfg)
    return spaces.names if spaces.unlike else ()


def measures_of(cfg) -> tuple[Measure, ...]:
    """The world's own measures: the columns of ``episodes.csv`` besides reward, steps, terminated."""
    if cfg.env == "grid":
        from consensus_swarm.environment.grid import GRID_MEASURES

        return GRID_MEASURES
    if kind(cfg.env) == "mpe":
        from consensus_swarm.environment.mpe import measures

        return measures(cfg.env[4:])
    if kind(cfg.env) == "vmas":
        from consensus_swarm.environment.vmas import measures as vmas_measures

        return vmas_measures(cfg.env[5:])
    return ()


def check(cfg) -> Spaces:
    """The run's world, checked as far as it can be before any process starts: the env is made
    and one episode of random actions played; :class:`EnvError` (one line) for what cannot run."""
    if cfg.env == "grid":
        return spaces_of(cfg)
    if kind(cfg.env) == "vmas":
        world = _vmas(cfg, 2)
        rng = np.random.default_rng(0)
        world.reset(0)
        for _ in range(min(cfg.steps, 5)):
            world.step(random_actions(world.spaces, rng, 2), np.ones(2, dtype=bool))
        return world.spaces
    name, make, _ = _make(cfg)
    return _as_played(cfg, checked(name, make, cfg.agents, cfg.steps, probe=True))


__all__ = ["ENV_STREAM", "EnvError", "check", "kind", "make_batch", "make_world", "measures_of", "names_of", "play_world",
           "spaces_of"]
