"""The multi-agent particle environments of the ``mpe2`` package (``--env mpe:NAME``), discrete actions.

``mpe:simple_spread`` is cooperative navigation (Lowe et al. 2017; the world of Zhang et al.'s
networked actor-critic, the paper's [29]): N agents and N landmarks; every agent is rewarded by
how close the nearest agent is to each landmark, minus its collisions. The run's ``agents`` is the
scenario's count of agents: its ``N`` where it has one, plus its others (simple_adversary's N good
agents and 1 adversary), its ``steps`` the scenario's ``max_cycles``, and the
config's ``env_options`` the scenario's other arguments (``local_ratio``, ...).

The scenario's own env is stepped by :class:`CycledEnv`, as mpe2's ``parallel_env`` steps it but
without the observations PettingZoo's conversion computes and throws away (the same numbers).
What this module adds to any PettingZoo env (:mod:`environment.parallel_world`): the agents' positions
and the landmarks for the pictures, and for ``simple_spread`` the episode's measures of the scenario's
own ``benchmark_data``: the mean, over the steps, of each landmark's distance to its nearest agent
(``landmark_distance``), and each agent's collisions (``collisions``), computed here from the world
once a step with the scenario's formulas (so the same values; mpe2's own ``benchmark_data=True``
computes them once per agent in Python and cost a quarter of the world's step); for
``simple_speaker_listener`` (a speaker that sees the goal and cannot move, a listener that moves
and cannot see it: agents of different kinds, 3 and 11 values observed, Discrete(3) and
Discrete(5)) and ``simple_reference``, the mean over the steps of each goal's distance, the agent
to bring to a landmark from it (``goal_distance``).
"""

from __future__ import annotations

import functools

import numpy as np
from gymnasium import spaces as gym_spaces
from pettingzoo import ParallelEnv

from consensus_swarm.environment.parallel_world import EnvError, ParallelWorld
from consensus_swarm.environment.world import Measure

SPREAD_MEASURES = (
    Measure("landmark_distance", float, per_agent=False,
            description="mean over the steps of each landmark's distance to its nearest agent (the scenario's benchmark data)"),
    Measure("collisions", int, description="the agent's collisions with other agents over the episode"),
)


def _module(name: str):
    try:
        from mpe2.all_modules import mpe_environments
    except ImportError as exc:
        raise EnvError(f"env mpe:{name}: the mpe2 package is not installed ({exc}); pip install 'consensus-swarm[mpe]'") from None
    versions = sorted((k for k in mpe_environments if k.rsplit("_v", 1)[0] == f"mpe/{name}"),
                      key=lambda k: int(k.rsplit("_v", 1)[1]))
    if not versions:
        known = sorted({k.split("/", 1)[1].rsplit("_v", 1)[0] for k in mpe_environments})
        raise EnvError(f"env mpe:{name}: no such MPE scenario; choose one of {', '.join(known)}")
    return mpe_environments[versions[-1]]


@functools.cache
def _others(name: str) -> int:
    """How many agents the scenario has besides its ``N`` (its default env's count less its default
    ``N``): simple_adversary's N good agents come with 1 adversary, so a run of ``agents`` agents
    is its N = agents - 1. Making the env draws from no generator of the process."""
    import inspect

    module = _module(name)
    return len(module.raw_env().possible_agents) - int(inspect.signature(module.raw_env).parameters["N"].default)


def factory(name: str, agents: int, max_steps: int, options: dict):
    """A function that makes the scenario's parallel env for a run of ``agents`` agents."""
    module = _module(name)
    import inspect

    raw = inspect.signature(module.raw_env).parameters
    kwargs = {"max_cycles": max_steps, "continuous_actions": False, **options}
    if "N" in raw and "N" not in options:
        kwargs["N"] = max(agents - _others(name), 1)
    unknown = sorted(set(kwargs) - set(raw))
    if unknown:
        raise EnvError(f"env mpe:{name}: env_options {unknown} are not arguments of the scenario ({', '.join(sorted(raw))})")
    return lambda: CycledEnv(module.raw_env(**kwargs))


class CycledEnv(ParallelEnv):
    """An mpe2 scenario's own (AEC) env stepped as a ``ParallelEnv``: what mpe2's ``parallel_env``
    gives (PettingZoo's ``aec_to_parallel`` over its action-check and order-enforcing wrappers), the
    same observations, rewards, ends, infos and state to the bit (tests/test_worlds.py, every
    scenario), without two costs of that conversion: at every agent's turn it asks for the agent's
    observation (``last()``) and throws it away, and every attribute it reads walks the wrappers.
    Together they cost about 40 % of the world's step (docs/benchmarks.md). The wrappers' checks are
    kept: a Discrete action must be an int in range (else AssertionError, as theirs), a Box action
    outside its bounds is clipped to them."""

    def __init__(self, raw) -> None:
        self.aec_env = raw
        self.possible_agents = list(raw.possible_agents)
        self.metadata, self.render_mode = raw.metadata, raw.render_mode
        self._actions = {a: raw.action_space(a) for a in self.possible_agents}
        self._counts = {a: int(s.n) for a, s in self._actions.items() if isinstance(s, gym_spaces.Discrete)}
        self.agents: list = []

    def observation_space(self, agent):
        return self.aec_env.observation_space(agent)

    def action_space(self, agent):
        return self._actions[agent]

    @property
    def unwrapped(self):
        return self.aec_env

    def state(self) -> np.ndarray:
        return self.aec_env.state()

    def render(self):
        return self.aec_env.render()

    def close(self) -> None:
        self.aec_env.close()

    def reset(self, seed=None, options=None):
        env = self.aec_env
        env.reset(seed=seed, options=options)
        self.agents = env.agents[:]
        obs = {a: env.observe(a) for a in env.agents if not (env.terminations[a] or env.truncations[a])}
        return obs, dict(env.infos)

    def step(self, actions: dict):
        env = self.aec_env
        rewards = dict.fromkeys(env.agents, 0)  # (summed over the agents' turns, as the conversion does)
        for agent in env.agents:
            if agent != env.agent_selection:
                raise AssertionError(f"expected agent {agent} got agent {env.agent_selection}: the agents step in a cycle")
            env.step(self._valid(agent, actions[agent]))
            for other in env.agents:
                rewards[other] += env.rewards[other]
        ends = dict(env.terminations), dict(env.truncations), dict(env.infos)
        obs = {a: env.observe(a) for a in env.agents}
        while env.agents and (env.terminations[env.agent_selection] or env.truncations[env.agent_selection]):
            env.step(None)  # (the episode's end: the agents leave)
        self.agents = env.agents
        return obs, rewards, *ends

    def _valid(self, agent, action):
        n = self._counts.get(agent)
        if n is not None:
            if not (isinstance(action, int | np.integer) and 0 <= action < n):
                raise AssertionError(f"action {action!r} of agent {agent} is not in its action space Discrete({n})")
            return action
        space = self._actions[agent]
        return action if space.contains(action) else np.clip(np.asarray(action), space.low, space.high)


def _positions(bodies) -> np.ndarray:
    """(K, 2) float64: the positions of a world's agents or landmarks."""
    return np.array([b.state.p_pos for b in bodies], dtype=np.float64).reshape(-1, 2)


def _agents(env) -> np.ndarray:
    return _positions(env.unwrapped.world.agents)


def _landmarks(env) -> np.ndarray:
    return _positions(env.unwrapped.world.landmarks)


def _spread_step(env, infos: dict) -> tuple[float, list[int]]:
    """(mean distance of a landmark to its nearest agent, each agent's collisions) at this step:
    the scenario's ``benchmark_data`` (its sum of min distances, its collisions), by its formulas,
    in its order of summation."""
    world = env.unwrapped.world
    agents = world.agents
    pos, marks = _positions(agents), _positions(world.landmarks)  # (N, 2), (L, 2)
    gaps = np.sqrt(np.square(pos[None, :, :] - marks[:, None, :]).sum(axis=-1))  # (L, N)
    min_dists = 0
    for d in gaps.min(axis=1):
        min_dists += float(d)
    apart = np.sqrt(np.square(pos[:, None, :] - pos[None, :, :]).sum(axis=-1))  # (N, N)
    sizes = np.array([a.size for a in agents])
    hit = (apart < sizes[:, None] + sizes[None, :]) & ~np.eye(len(agents), dtype=bool)
    collide = np.array([a.collide for a in agents])
    collisions = (hit & collide[:, None]).sum(axis=1)
    return min_dists / len(marks), [int(c) for c in collisions]


def goal_measures(note: str) -> tuple[Measure, ...]:
    """The goal scenarios' measure (``note``: the parenthesis ending its description)."""
    return (Measure("goal_distance", float, per_agent=False,
                    description="mean over the steps and goals of the distance between a goal's agent and its goal "
                                f"landmark ({note})"),)


GOAL_MEASURES = goal_measures("the reward: minus its square in simple_speaker_listener, minus it in simple_reference")
GOAL_SCENARIOS = ("simple_speaker_listener", "simple_reference")  # an agent's goal: another agent (goal_a) to a landmark (goal_b)


def measures(name: str) -> tuple[Measure, ...]:
    """The scenario's own measures (``mpe:NAME``)."""
    return SPREAD_MEASURES if name == "simple_spread" else GOAL_MEASURES if name in GOAL_SCENARIOS else ()


def _goal_step(env, infos: dict) -> float:
    """The mean over the goals of the distance between each goal's agent and its landmark at this step."""
    d = [float(np.linalg.norm(a.goal_a.state.p_pos - a.goal_b.state.p_pos)) for a in env.unwrapped.world.agents
         if getattr(a, "_goal_a", None) is not None and getattr(a, "_goal_b", None) is not None]
    return float(np.mean(d)) if d else 0.0


def _goal_episode(steps: list, agents: int) -> dict[str, list]:
    return {"goal_distance": [float(np.mean(steps)) if steps else None] * agents}


def _spread_episode(steps: list, agents: int) -> dict[str, list]:
    distance = float(np.mean([s[0] for s in steps])) if steps else None
    collisions = [int(sum(s[1][i] for s in steps)) for i in range(agents)]
    return {"landmark_distance": [distance] * agents, "collisions": collisions}


def wrap(name: str, env, *, max_steps: int, seed: int, timed: bool = False) -> ParallelWorld:
    """The scenario's env (of :func:`factory`) as a world, with its pictures and measures (``timed``:
    :class:`~environment.parallel_world.ParallelWorld`'s)."""
    spread, goals = name == "simple_spread", name in GOAL_SCENARIOS
    step, episode = (_spread_step, _spread_episode) if spread else (_goal_step, _goal_episode) if goals else (None, None)
    return ParallelWorld(f"mpe:{name}", env, seed=seed, max_steps=max_steps, measures=measures(name),
                         positions=_agents, scenery=_landmarks, step_measures=step, episode_measures=episode,
                         timed=timed, state_is_observations=True)
