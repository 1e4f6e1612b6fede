"""Any PettingZoo ``ParallelEnv`` as a :class:`environment.world.World` (``--env PACKAGE.MODULE:FACTORY``).

The env's agents (``possible_agents``, in that order) are agents 0..N-1. Each acts on its own
observation, a flattened ``Box``; its action space is ``Discrete`` or a bounded ``Box`` (the
``ppo`` learner's Gaussian actor; actions are clipped to it); the critics and reward
networks see ``env.state()`` where the env has one, else every agent's observation concatenated
in agent order, and under the ``ppo`` learner then the episode's elapsed fraction t / steps
(``timed``; docs/algorithm.md, "The time in the state"). Episode ``e`` starts with
``env.reset(seed=...)`` of a seed drawn from the run's seed and ``e``, so a world has no random
state to checkpoint and an episode replays exactly after a recovery. The episode ends when every
agent is terminated or truncated at once, or after the run's ``steps``; an env whose agent set
changes within an episode is refused.

:func:`checked` refuses, with one line naming the env and the reason, what the tool cannot run:
a factory that does not give a ``ParallelEnv``, an action space neither ``Discrete`` nor a bounded ``Box``, a non-``Box``
observation, another number of agents than the run's, an agent set that changes mid-episode.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from consensus_swarm.environment.world import AgentSpace, Measure, Spaces, episode_seed, joint_space

ENV_STREAM = 0  # SeedSequence stream of the environment, as the grid's (agents use 1)


class EnvError(ValueError):
    """An env the tool cannot run; the message is one line naming it and the reason."""


def agent_count_error(name: str, has: int, run: int) -> EnvError:
    """The refusal of an env of ``has`` agents for a run of ``run``: the count to give, or, for an
    env of one agent, that it cannot be served (a run's agents are at least 2, the learners that
    reach consensus over the network, so --agents 1 is refused too)."""
    if has < 2:
        return EnvError(f"env {name}: it has {has} agent and a run needs at least 2 (learners reaching consensus over a "
                        "network); a scenario of one agent cannot be run here")
    return EnvError(f"env {name}: it has {has} agents, the run {run}; give --agents {has} (and a topology of that many agents)")


@dataclass(frozen=True)
class ParallelStep:
    rewards: np.ndarray
    terminated: bool
    truncated: bool


class ParallelWorld:
    """A PettingZoo ``ParallelEnv`` behind the World interface.

    ``positions`` (the env -> (N, d) agents' positions) and ``scenery`` (-> (L, d) or None) feed the
    pictures; ``step_measures`` (env, infos -> per-step values) and ``episode_measures`` (their
    steps -> the episode's values) are a world's own measures (:mod:`environment.mpe` has some).
    ``timed``: the state ends with one more value, the episode's elapsed fraction t / max_steps
    (the ``ppo`` learner's copies, :func:`timed_spaces`; docs/algorithm.md, "The time in the state").
    ``state_is_observations``: the env's ``state()`` is its agents' observations concatenated in
    ``possible_agents`` order, as the step has just returned them (mpe2's is): the state is made
    from those instead of asking the env to compute them again, but after an episode's last step,
    whose observations are not kept."""

    def __init__(self, name: str, env, *, seed: int, max_steps: int, measures: tuple[Measure, ...] = (),
                 positions: Callable | None = None, scenery: Callable | None = None,
                 step_measures: Callable | None = None, episode_measures: Callable | None = None,
                 timed: bool = False, state_is_observations: bool = False) -> None:
        self.name, self.env, self.seed, self.max_steps = name, env, seed, max_steps
        self.names = list(env.possible_agents)
        self.measures = measures
        self._positions, self._scenery = positions, scenery
        self._step_measures, self._episode_measures = step_measures, episode_measures
        self.spaces, self._has_state = describe(name, env)
        self.timed = timed
        self._state_is_observations = state_is_observations
        self._fresh = False  # self._obs are the observations of the world as it is now
        if timed:
            self.spaces = timed_spaces(self.spaces)
        self._obs: np.ndarray | None = None
        self._steps: list = []
        self.t = 0

    def reset(self, episode: int) -> None:
        self.reset_seeded(episode_seed(self.seed, ENV_STREAM, episode))

    def reset_seeded(self, seed: int) -> None:
        """Start an episode with ``env.reset(seed=seed)`` (a copy of a batched world, :mod:`environment.batch`)."""
        obs, _ = self.env.reset(seed=seed)
        self._check_agents(obs, "after reset")
        self.t = 0
        self._obs = self._stack(obs)
        self._fresh = True
        self._steps = []

    def _stack(self, obs: dict) -> np.ndarray:
        """(N, observation) float32: every agent's observation, flattened; an agent whose
        observation is smaller than the widest is padded with zeros (its actor reads its own first
        values only). :class:`EnvError` for an observation of another size than its space's."""
        spaces = self.spaces
        rows = [np.asarray(obs[a], dtype=np.float32).reshape(-1) for a in self.names]
        sizes = [spaces.of(i).observation for i in range(len(rows))]
        if any(len(r) != n for r, n in zip(rows, sizes, strict=True)):
            got = [len(r) for r in rows]
            raise EnvError(f"env {self.name}: observations of sizes {got} at step {self.t}, its spaces say {sizes}; "
                           "this tool runs envs whose observations keep their space's size")
        if not spaces.unlike:
            return np.stack(rows)
        out = np.zeros((len(rows), spaces.observation), dtype=np.float32)
        for i, r in enumerate(rows):
            out[i, :len(r)] = r
        return out

    def _check_agents(self, got, when: str) -> None:
        if list(got) != self.names and sorted(got) != sorted(self.names):
            raise EnvError(f"env {self.name}: its agents changed {when} ({sorted(got)} instead of {self.names}); "
                           "this tool runs envs whose agents all stay for the whole episode")

    def state(self) -> np.ndarray:
        if self._has_state and not (self._state_is_observations and self._fresh):
            state = np.asarray(self.env.state(), dtype=np.float32).reshape(-1)
        elif self.spaces.unlike:  # every agent's own observation, unpadded, in agent order
            state = np.concatenate([self._obs[i, :a.observation] for i, a in enumerate(self.spaces.unlike)])
        else:
            state = self._obs.reshape(-1)
        size = self.spaces.state - self.timed
        if state.size != size:
            raise EnvError(f"env {self.name}: its state has {state.size} values at step {self.t}, {size} after "
                           "reset; this tool's critics need a state of one size for the whole run")
        if self.timed:
            return np.append(state, np.float32(self.t / self.max_steps))
        return state

    def observations(self) -> np.ndarray:
        return self._obs

    def agent_positions(self) -> np.ndarray:
        if self._positions is None:
            return np.zeros((len(self.names), 0))
        return np.asarray(self._positions(self.env), dtype=np.float64)

    def scenery(self) -> np.ndarray | None:
        return None if self._scenery is None else np.asarray(self._scenery(self.env), dtype=np.float64)

    def step(self, actions: np.ndarray) -> ParallelStep:
        joint = {a: own_action(self.spaces, actions, i) for i, a in enumerate(self.names)}
        obs, rewards, terminations, truncations, infos = self.env.step(joint)
        self.t += 1
        done = [bool(terminations.get(a, False)) or bool(truncations.get(a, False)) for a in self.names]
        if any(done) and not all(done):
            raise EnvError(f"env {self.name}: agents {[a for a, d in zip(self.names, done) if d]} left at step {self.t} "
                           "while others went on; this tool runs envs whose agents all stay for the whole episode")
        self._fresh = not all(done)
        if self._fresh:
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


def own_action(spaces: Spaces, actions: np.ndarray, i: int):
    """Agent i's action out of the joint array (:class:`~environment.world.Spaces`' layout): an
    int for a Discrete agent, its own float32 values for a Box one."""
    a = spaces.of(i)
    if a.continuous:
        return np.asarray(actions[i][:a.actions] if spaces.unlike else actions[i], dtype=np.float32)
    return int(actions[i][0]) if spaces.continuous else int(actions[i])


def _state(env) -> np.ndarray | None:
    try:
        return np.asarray(env.state())
    except NotImplementedError:
        return None


def agent_space(name: str, agent: str, observation, action) -> AgentSpace:
    """One agent's own space; :class:`EnvError` for a space the tool cannot run."""
    from gymnasium import spaces

    if not isinstance(observation, spaces.Box):
        raise EnvError(f"env {name}: agent {agent}'s observation space {observation} is not a Box")
    obs = int(np.prod(observation.shape))
    if isinstance(action, spaces.Discrete) and int(action.start) == 0:
        return AgentSpace(agent, obs, int(action.n))
    if isinstance(action, spaces.Box) and len(action.shape) == 1:
        if not (np.isfinite(action.low).all() and np.isfinite(action.high).all()):
            raise EnvError(f"env {name}: agent {agent}'s Box action space {action} is unbounded; this tool clips actions "
                           "to finite bounds")
        return AgentSpace(agent, obs, int(action.shape[0]), True, tuple(float(x) for x in action.low),
                          tuple(float(x) for x in action.high))
    raise EnvError(f"env {name}: agent {agent}'s action space {action} is neither Discrete(n) nor a Box(k)")


def timed_spaces(spaces: Spaces) -> Spaces:
    """The spaces of a world whose state ends with the episode's elapsed fraction (one more value)."""
    return replace(spaces, state=spaces.state + 1)


def describe(name: str, env) -> tuple[Spaces, bool]:
    """The sizes the env gives the agents' networks (each agent its own observation and action
    space, :func:`environment.world.joint_space`), and whether it has a ``state()`` of its own;
    :class:`EnvError` for what cannot be run."""
    from pettingzoo import ParallelEnv

    if not isinstance(env, ParallelEnv):
        raise EnvError(f"env {name}: the factory gave a {type(env).__name__}, not a PettingZoo ParallelEnv")
    agents = list(env.possible_agents)
    if not agents:
        raise EnvError(f"env {name}: it has no agents")
    own = [agent_space(name, str(a), env.observation_space(a), env.action_space(a)) for a in agents]
    env.reset(seed=0)
    state = _state(env)
    size = sum(a.observation for a in own) if state is None else int(state.size)
    return joint_space(name, own, size), state is not None


def random_actions(spaces: Spaces, rng: np.random.Generator, copies: int | None = None) -> np.ndarray:
    """Uniform random actions of every agent (and copy): (N,) / (B, N) ints, or (N, A) / (B, N, A) in the Box
    (the joint layout of :class:`~environment.world.Spaces`: a Discrete agent's index in column 0)."""
    lead = (spaces.agents,) if copies is None else (copies, spaces.agents)
    if spaces.unlike:
        out = np.zeros((*lead, spaces.actions) if spaces.continuous else lead,
                       dtype=np.float64 if spaces.continuous else np.int64)
        for i, a in enumerate(spaces.unlike):
            shape = lead[:-1]
            if a.continuous:
                out[..., i, :a.actions] = rng.uniform(np.asarray(a.low), np.asarray(a.high), size=(*shape, a.actions))
            elif spaces.continuous:
                out[..., i, 0] = rng.integers(a.actions, size=shape)
            else:
                out[..., i] = rng.integers(a.actions, size=shape)
        return out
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
        raise EnvError(f"env {name}: the factory failed ({type(exc).__name__}: "
                       f"{str(exc).splitlines()[0][:200] if str(exc) else ''})") from None
    try:
        spaces, _ = describe(name, env)
        if spaces.agents != agents:
            raise agent_count_error(name, spaces.agents, agents)
        if probe:
            world = ParallelWorld(name, env, seed=0, max_steps=max_steps)
            world.reset(0)
            world.state()
            rng = np.random.default_rng(0)
            for _ in range(max_steps):
                result = world.step(random_actions(spaces, rng))
                if result.terminated or result.truncated:
                    break
                world.state()  # (a state of another size than after reset is refused here)
    except EnvError:
        raise
    except Exception as exc:  # noqa: BLE001 - the env is the user's
        raise EnvError(f"env {name}: it failed on reset or step ({type(exc).__name__}: "
                       f"{str(exc).splitlines()[0][:200] if str(exc) else ''})") from None
    return spaces
