"""VMAS scenarios (``--env vmas:NAME``): vectorised multi-agent worlds in torch, B copies as one tensor.

VMAS (Bettini et al. 2022, the simulator BenchMARL builds on) steps all copies of a scenario at
once, so a round of B copies costs about what one copy costs. The run's ``agents`` is the
scenario's ``n_agents``, its ``steps`` the episode's length (every copy ends after it, or earlier
where the scenario says it is done), ``continuous_actions`` picks Box actions (VMAS's forces) or
its discrete ones, and ``env_options`` are the scenario's own arguments.

Randomness: VMAS keeps torch's, numpy's and Python's generator states of its own and swaps them
in around its every call, so nothing else in the process (the learners) moves them or is moved by
them. Every round starts from ``env.reset(seed=...)`` of a seed drawn from the run's seed and the
round's number (:func:`environment.world.episode_seed`): VMAS resets all its copies
in one call, and resetting them one at a time from seeds of their own costs about 1.7 ms a copy
here (0.9 s for 512 copies, against 1 ms for all of them at once), so a copy's start depends on
(seed, round, B) rather than on (seed, round, copy) alone.

What every agent is given: its own observation; the world's state is every agent's observation
concatenated in agent order (VMAS has no global state), then the episode's elapsed fraction
t / steps: the ppo learner does not bootstrap at the step budget, so its critic's target depends
on the steps left, which no VMAS observation holds (docs/algorithm.md, "The time in the state").
Positions are the agents' ``state.pos``;
the pictures show copy 0 and its landmarks. ``vmas:simple_spread`` also measures, like
``mpe:simple_spread``, the mean over the steps of each landmark's distance to its nearest agent;
``vmas:simple_speaker_listener`` and ``vmas:simple_reference``, like their MPE versions, the mean
over the steps of each goal's distance (an agent to its goal landmark).

``vmas:simple_speaker_listener`` and ``vmas:simple_reference`` are VMAS's scenarios with their goals
drawn per copy, where VMAS draws them for the whole batch (:mod:`environment.vmas_goals`;
``env_options`` ``{"shared_goal": true}`` for VMAS's own).

Agents of different kinds (simple_speaker_listener's speaker, 3 values observed and
Discrete(27) actions with VMAS's discrete communication, and listener, 11 values and
Discrete(9)) each get their own space (:class:`environment.world.Spaces`' ``unlike``).
"""

from __future__ import annotations

import numpy as np

from consensus_swarm.environment.batch import BatchStep, own_actions, step_rewards
from consensus_swarm.environment.mpe import GOAL_SCENARIOS, goal_measures
from consensus_swarm.environment.parallel_world import ENV_STREAM, EnvError, agent_count_error
from consensus_swarm.environment.world import AgentSpace, Measure, Spaces, episode_seed, joint_space

SPREAD_MEASURES = (
    Measure("landmark_distance", float, per_agent=False,
            description="mean over the steps of each landmark's distance to its nearest agent (mean over the copies)"),
)
GOAL_MEASURES = goal_measures("VMAS's reward: minus the goals' distances summed, twice in simple_speaker_listener; "
                              "mean over the copies")


def measures(name: str) -> tuple[Measure, ...]:
    """The scenario's own measures (``vmas:NAME``)."""
    return SPREAD_MEASURES if name == "simple_spread" else GOAL_MEASURES if name in GOAL_SCENARIOS else ()


def _vmas():
    try:
        import vmas
    except ImportError as exc:
        raise EnvError(f"env vmas: the vmas package is not installed ({exc}); pip install 'consensus-swarm[vmas]'") from None
    return vmas


def scenarios() -> list[str]:
    """The names of VMAS's scenarios (``vmas:NAME``)."""
    vmas = _vmas()
    return sorted(set(vmas.scenarios) | set(getattr(vmas, "mpe_scenarios", ())) | set(getattr(vmas, "debug_scenarios", ())))


def _takes_n_agents(name: str) -> bool:
    """Whether the scenario reads an ``n_agents`` argument: its file names the key ``"n_agents"``
    (``kwargs.pop("n_agents", ...)``, in ``make_world`` or, road_traffic's, a method it calls). VMAS
    warns of an argument a scenario ignores; passage and asym_joint have a ``self.n_agents`` of
    their own, not an argument."""
    import inspect
    import re

    from vmas.scenarios import load

    try:
        return re.search(r"""["']n_agents["']""", inspect.getsource(load(f"{name}.py"))) is not None
    except (OSError, TypeError, AttributeError, ImportError):
        return True


def _scenario(name: str):
    """What VMAS is asked to make for ``vmas:NAME``: its own scenario, but simple_speaker_listener's
    and simple_reference's with goals of their own in every copy (:mod:`environment.vmas_goals`)."""
    from consensus_swarm.environment import vmas_goals

    return vmas_goals.SCENARIOS[name]() if name in vmas_goals.SCENARIOS else name


class VmasWorld:
    """A VMAS scenario of B copies behind :class:`environment.batch.BatchWorld`."""

    def __init__(self, name: str, *, copies: int, seed: int, max_steps: int, agents: int, continuous: bool,
                 options: dict) -> None:
        import torch

        vmas = _vmas()
        known = scenarios()
        if name not in known:
            raise EnvError(f"env vmas:{name}: no such VMAS scenario; choose one of {', '.join(known)}")
        self.name, self.copies, self.seed, self.max_steps = f"vmas:{name}", copies, seed, max_steps
        kwargs = dict(options)
        if _takes_n_agents(name):  # (a scenario of fixed agents, simple_speaker_listener's two, takes none)
            kwargs.setdefault("n_agents", agents)
        try:
            self.env = vmas.make_env(_scenario(name), num_envs=copies, device="cpu", continuous_actions=continuous, seed=seed,
                                     **kwargs)
        except Exception as exc:  # noqa: BLE001 - the scenario's own code
            raise EnvError(f"env vmas:{name}: VMAS could not make it ({type(exc).__name__}: "
                           f"{str(exc).splitlines()[0][:200] if str(exc) else ''})") from None
        self._torch = torch
        n = len(self.env.agents)
        if n != agents:
            raise agent_count_error(self.name, n, agents)
        self.spaces = self._describe(continuous)
        self.spread = name == "simple_spread"
        self.goals = name in GOAL_SCENARIOS
        self.measures = measures(name)
        self._obs: np.ndarray | None = None
        self._distances: list[np.ndarray] = []
        self.t = 0

    def _describe(self, continuous: bool) -> Spaces:
        """Every agent's own sizes (:func:`environment.world.joint_space`); VMAS gives spaces of
        ``gym`` (not gymnasium), told apart here by their class names."""
        own = []
        for agent, o, a in zip(self.env.agents, self.env.observation_space, self.env.action_space, strict=True):
            obs = int(np.prod(o.shape))
            kind = type(a).__name__
            if kind == "Box" and len(a.shape) == 1:
                own.append(AgentSpace(agent.name, obs, int(a.shape[0]), True, tuple(float(x) for x in a.low),
                                      tuple(float(x) for x in a.high)))
            elif kind == "Discrete":
                own.append(AgentSpace(agent.name, obs, int(a.n)))
            else:
                raise EnvError(f"env {self.name}: agent {agent.name}'s action space {a} is neither Discrete(n) nor a Box(k)"
                               + ("" if continuous else "; VMAS's multi-discrete actions are not run here"))
        return joint_space(self.name, own, sum(a.observation for a in own) + 1)  # (+ the time: _state_of)

    def _state_of(self) -> np.ndarray:
        """(B, state): every agent's own observation, unpadded, in agent order, then the episode's
        elapsed fraction t / max_steps. The critic's target, the return to the step budget's end
        (no bootstrap there), depends on the steps left, which no VMAS observation holds; without
        it the critic of simple_spread explained under 30 % of the returns' variance in its first
        100 rounds (with it, 85 % from round 20)."""
        own = (self._obs.reshape(self.copies, -1) if not self.spaces.unlike else
               np.concatenate([self._obs[:, i, :a.observation] for i, a in enumerate(self.spaces.unlike)], axis=1))
        return np.concatenate([own, np.full((self.copies, 1), self.t / self.max_steps, dtype=np.float32)], axis=1)

    def _take(self, obs) -> None:
        rows = [o.detach().numpy().astype(np.float32, copy=False).reshape(self.copies, -1) for o in obs]
        if not self.spaces.unlike:
            self._obs = np.stack(rows, axis=1)
            return
        self._obs = np.zeros((self.copies, self.spaces.agents, self.spaces.observation), dtype=np.float32)
        for i, r in enumerate(rows):  # (padded to the widest: each actor reads its own first values)
            self._obs[:, i, :r.shape[1]] = r

    def reset(self, episode: int) -> None:
        self._take(self.env.reset(seed=episode_seed(self.seed, ENV_STREAM, episode)))
        self._distances = []
        self.t = 0

    def state(self) -> np.ndarray:
        return self._state_of()

    def observations(self) -> np.ndarray:
        return self._obs

    def agent_positions(self) -> np.ndarray:
        return np.stack([a.state.pos.detach().numpy() for a in self.env.agents], axis=1).astype(np.float64)

    def scenery(self) -> np.ndarray | None:
        landmarks = self.env.world.landmarks
        if not landmarks:
            return None
        return np.stack([lm.state.pos[0].detach().numpy() for lm in landmarks]).astype(np.float64)

    def step(self, actions: np.ndarray, alive: np.ndarray) -> BatchStep:
        torch = self._torch
        spaces = self.spaces
        if spaces.unlike:
            joint = []
            for i in range(spaces.agents):
                own = own_actions(spaces, actions, i)
                joint.append(torch.from_numpy(np.ascontiguousarray(own, dtype=np.float32 if own.dtype.kind == "f" else np.int64)))
        elif spaces.continuous:
            joint = [torch.from_numpy(np.ascontiguousarray(actions[:, i], dtype=np.float32)) for i in range(spaces.agents)]
        else:
            joint = [torch.from_numpy(np.ascontiguousarray(actions[:, i], dtype=np.int64)) for i in range(spaces.agents)]
        obs, rewards, dones, _ = self.env.step(joint)
        self._take(obs)
        self.t += 1
        if self.spread:
            self._distances.append(self._landmark_distance())
        elif self.goals:
            self._distances.append(self._goal_distance())
        terminated = dones.detach().numpy().astype(bool)
        truncated = ~terminated & (self.t >= self.max_steps)
        return BatchStep(step_rewards(self.name, self.spaces.names, [r.detach().numpy() for r in rewards], self.copies),
                         terminated, truncated)

    def _landmark_distance(self) -> np.ndarray:
        """(B,): the mean over landmarks of each one's distance to its nearest agent."""
        agents = self.agent_positions()  # (B, N, 2)
        marks = np.stack([lm.state.pos.detach().numpy() for lm in self.env.world.landmarks], axis=1).astype(np.float64)
        d = np.linalg.norm(marks[:, :, None, :] - agents[:, None, :, :], axis=-1)  # (B, L, N)
        return d.min(axis=2).mean(axis=1)

    def _goal_distance(self) -> np.ndarray:
        """(B,): the mean over the goals of the distance between each goal's agent and its landmark."""
        gaps = self.env.scenario.goal_gaps()  # (every goal scenario is one of environment/vmas_goals.py)
        return np.mean([np.linalg.norm(g.detach().numpy().astype(np.float64), axis=-1) for g in gaps], axis=0)

    def get_rng_state(self) -> dict:
        return {}  # (every round is reseeded: there is no random state to checkpoint)

    def set_rng_state(self, state: dict) -> None:
        pass

    def episode_measures(self, positions: np.ndarray, rewards: np.ndarray, lengths: np.ndarray) -> dict[str, list]:
        if not self.measures or not self._distances:
            return {}
        d = np.stack(self._distances)  # (T, B)
        mask = np.arange(len(d))[:, None] < lengths[None, :]
        per_copy = (d * mask).sum(axis=0) / np.maximum(lengths, 1)
        return {self.measures[0].name: [float(per_copy.mean())] * self.spaces.agents}
