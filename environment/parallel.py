"""Any PettingZoo ``ParallelEnv`` as a :class:`environment.world.World` (``--env PACKAGE.MODULE:FACTORY``).

The env's agents (``possible_agents``, in that order) are agents 0..N-1. Each acts on its own
observation, a flattened ``Box``; its action space is ``Discrete`` or a bounded ``Box`` (the
``ppo`` learner's Gaussian actor; actions are clipped to it); the critics and reward
networks see ``env.state()`` where the env has one, else every agent's observation concatenated
in agent order. Episode ``e`` starts with ``env.reset(seed=...)`` of a seed drawn from the run's
seed and ``e``, so a world has no random state to checkpoint and an episode replays exactly after
a recovery. The episode ends when every agent is terminated or truncated at once, or after the
run's ``steps``; an env whose agent set changes within an episode is refused.

:func:`checked` refuses, with one line naming the env and the reason, what the tool cannot run:
a factory that does not give a ``ParallelEnv``, an action space neither ``Discrete`` nor a bounded ``Box``, a non-``Box``
observation, another number of agents than the run's, an agent set that changes mid-episode.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from environment.world import Measure, Spaces, episode_seed

ENV_STREAM = 0  # SeedSequence stream of the environment, as the grid's (agents use 1)


class EnvError(ValueError):
    """An env the tool cannot run; the message is one line naming it and the reason."""


@dataclass(frozen=True)
class ParallelStep:
    rewards: np.ndarray
    terminated: bool
    truncated: bool


class ParallelWorld:
    """A PettingZoo ``ParallelEnv`` behind the World interface.

    ``positions`` (the env -> (N, d) agents' positions) and ``scenery`` (-> (L, d) or None) feed the
    pictures; ``step_measures`` (env, infos -> per-step values) and ``episode_measures`` (their
    steps -> the episode's values) are a world's own measures (:mod:`environment.mpe` has some)."""

    def __init__(self, name: str, env, *, seed: int, max_steps: int, measures: tuple[Measure, ...] = (),
                 positions: Callable | None = None, scenery: Callable | None = None,
                 step_measures: Callable | None = None, episode_measures: Callable | None = None) -> None:
        self.name, self.env, self.seed, self.max_steps = name, env, seed, max_steps
        self.names = list(env.possible_agents)
        self.measures = measures
        self._positions, self._scenery = positions, scenery
        self._step_measures, self._episode_measures = step_measures, episode_measures
        self.spaces, self._has_state = describe(name, env)
        self._obs: np.ndarray | None = None
        self._steps: list = []
        self.t = 0

    def reset(self, episode: int) -> None:
        self.reset_seeded(episode_seed(self.seed, ENV_STREAM, episode))

    def reset_seeded(self, seed: int) -> None:
        """Start an episode with ``env.reset(seed=seed)`` (a copy of a batched world, :mod:`environment.batch`)."""
        obs, _ = self.env.reset(seed=seed)
        self._check_agents(obs, "after reset")
        self._obs = self._stack(obs)
        self._steps = []
        self.t = 0

    def _stack(self, obs: dict) -> np.ndarray:
        return np.stack([np.asarray(obs[a], dtype=np.float32).reshape(-1) for a in self.names])

    def _check_agents(self, got, when: str) -> None:
        if list(got) != self.names and sorted(got) != sorted(self.names):
            raise EnvError(f"env {self.name}: its agents changed {when} ({sorted(got)} instead of {self.names}); "
                           "this tool runs envs whose agents all stay for the whole episode")

    def state(self) -> np.ndarray:
        if self._has_state:
            return np.asarray(self.env.state(), dtype=np.float32).reshape(-1)
        return self._obs.reshape(-1)

    def observations(self) -> np.ndarray:
        return self._obs

    def agent_positions(self) -> np.ndarray:
        if self._positions is None:
            return np.zeros((len(self.names), 0))
        return np.asarray(self._positions(self.env), dtype=np.float64)

    def scenery(self) -> np.ndarray | None:
        return None if self._scenery is None else np.asarray(self._scenery(self.env), dtype=np.float64)

    def step(self, actions: np.ndarray) -> ParallelStep:
        if self.spaces.continuous:
            joint = {a: np.asarray(actions[i], dtype=np.float32) for i, a in enumerate(self.names)}
        else:
            joint = {a: int(actions[i]) for i, a in enumerate(self.names)}
        obs, rewards, terminations, truncations, infos = self.env.step(joint)
        self.t += 1
        done = [bool(terminations.get(a, False)) or bool(truncations.get(a, False)) for a in self.names]
        if any(done) and not all(done):
            raise EnvError(f"env {self.name}: agents {[a for a, d in zip(self.names, done) if d]} left at step {self.t} "
                           "while others went on; this tool runs envs whose agents all stay for the whole episode")
        if not all(done):
            self._check_agents(obs, f"at step {self.t}")
            self._obs = self._stack(obs)
        if self._step_measures is not None:
            self._steps.append(self._step_measures(self.env, infos))
        terminated = all(done) and all(bool(terminations.get(a, False)) for a in self.names)
        return ParallelStep(np.array([float(rewards[a]) for a in self.names], dtype=np.float64), terminated,
                            not terminated and (all(done) or self.t >= self.max_steps))

    def episode_measures(self, positions: np.ndarray, rewards: np.ndarray) -> dict[str, list]:
        return {} if self._episode_measures is None else self._episode_measures(self._steps, len(self.names))

    def get_rng_state(self) -> dict:
        return {}

    def set_rng_state(self, state: dict) -> None:
        pass


def _state(env) -> np.ndarray | None:
    try:
        return np.asarray(env.state())
    except NotImplementedError:
        return None


def describe(name: str, env) -> tuple[Spaces, bool]:
    """The sizes the env gives the agents' networks, and whether it has a ``state()`` of its own;
    :class:`EnvError` for what cannot be run."""
    from gymnasium import spaces
    from pettingzoo import ParallelEnv

    if not isinstance(env, ParallelEnv):
        raise EnvError(f"env {name}: the factory gave a {type(env).__name__}, not a PettingZoo ParallelEnv")
    agents = list(env.possible_agents)
    if not agents:
        raise EnvError(f"env {name}: it has no agents")
    actions = [env.action_space(a) for a in agents]
    observations = [env.observation_space(a) for a in agents]
    discrete = all(isinstance(s, spaces.Discrete) and int(s.start) == 0 for s in actions) and len({int(s.n) for s in actions}) == 1
    box = (all(isinstance(s, spaces.Box) and len(s.shape) == 1 for s in actions)
           and len({(tuple(s.low), tuple(s.high)) for s in actions}) == 1)
    if not discrete and not box:
        raise EnvError(f"env {name}: action spaces {sorted({str(s) for s in actions})[:2]} are not one Discrete(n) or one "
                       "Box(k) for every agent")
    if box and not (np.isfinite(actions[0].low).all() and np.isfinite(actions[0].high).all()):
        raise EnvError(f"env {name}: its Box action space {actions[0]} is unbounded; this tool clips actions to finite bounds")
    if not all(isinstance(s, spaces.Box) for s in observations) or len({int(np.prod(s.shape)) for s in observations}) != 1:
        raise EnvError(f"env {name}: observation spaces {sorted({str(s) for s in observations})[:2]} are not Boxes of one "
                       "size for every agent")
    obs = int(np.prod(observations[0].shape))
    env.reset(seed=0)
    state = _state(env)
    size = len(agents) * obs if state is None else int(state.size)
    if box:
        space = actions[0]
        return Spaces(agents=len(agents), actions=int(space.shape[0]), observation=obs, state=size, continuous=True,
                      low=tuple(float(x) for x in space.low), high=tuple(float(x) for x in space.high)), state is not None
    return Spaces(agents=len(agents), actions=int(actions[0].n), observation=obs, state=size), state is not None


def random_actions(spaces: Spaces, rng: np.random.Generator, copies: int | None = None) -> np.ndarray:
    """Uniform random actions of every agent (and copy): (N,) / (B, N) ints, or (N, A) / (B, N, A) in the Box."""
    lead = (spaces.agents,) if copies is None else (copies, spaces.agents)
    if spaces.continuous:
        return rng.uniform(np.asarray(spaces.low), np.asarray(spaces.high), size=(*lead, spaces.actions))
    return rng.integers(spaces.actions, size=lead)


def checked(name: str, make: Callable[[], object], agents: int, max_steps: int, probe: bool = True) -> Spaces:
    """The spaces of the env ``make`` gives, after the checks (one episode of random actions,
    with ``probe``, to see that no agent leaves before the others)."""
    try:
        env = make()
    except EnvError:
        raise
    except Exception as exc:  # noqa: BLE001 - the factory is the user's: any error is its own
        raise EnvError(f"env {name}: the factory failed ({type(exc).__name__}: {str(exc).splitlines()[0][:200] if str(exc) else ''})") from None
    try:
        spaces, _ = describe(name, env)
        if spaces.agents != agents:
            raise EnvError(f"env {name}: it has {spaces.agents} agents, the run {agents}; give --agents {spaces.agents} "
                           "(and a topology of that many agents)")
        if probe:
            world = ParallelWorld(name, env, seed=0, max_steps=max_steps)
            world.reset(0)
            rng = np.random.default_rng(0)
            for _ in range(max_steps):
                result = world.step(random_actions(spaces, rng))
                if result.terminated or result.truncated:
                    break
    except EnvError:
        raise
    except Exception as exc:  # noqa: BLE001 - the env is the user's
        raise EnvError(f"env {name}: it failed on reset or step ({type(exc).__name__}: {str(exc).splitlines()[0][:200] if str(exc) else ''})") from None
    return spaces
