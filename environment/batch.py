"""Batched worlds: B copies of a world played together (``--worlds B``, the ``ppo`` learner).

A :class:`BatchWorld` holds B copies of one world. Arrays are batch-first, ``(B, ...)``: states
(B, state), observations (B, N, obs), rewards (B, N), actions (B, N) for Discrete actions or
(B, N, A) for Box ones. Two kinds:

* :class:`Copies`: B copies of a world that does not batch itself (the grid, any PettingZoo
  ``ParallelEnv``), stepped one after another; copy ``b`` of episode ``e`` is reset from a seed
  drawn from ``(seed, e, b)`` (:func:`copy_seed`), so a round replays exactly after a recovery;
* :class:`environment.vmas.VmasWorld`: a VMAS scenario, which steps its B copies as one tensor.

:func:`batch_rollout` plays one round: every copy from its reset to its own end (its
``terminated``, or the world's step budget), the agents acting on every copy at once with their
:class:`BatchActor`. A copy that has ended is not stepped again (a world that batches itself
steps it, and its rewards are dropped); its last state stands in for the later ones. What every
agent learns from is its :class:`BatchTrajectory`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from consensus_swarm.environment.parallel_world import ENV_STREAM, EnvError
from consensus_swarm.environment.world import Spaces, World
from consensus_swarm.runtime import watchdog


def copy_seed(seed: int, episode: int, copy: int) -> int:
    """The seed of copy ``copy`` of episode ``episode`` (a 31-bit integer)."""
    return int(np.random.SeedSequence([seed, ENV_STREAM, episode, copy]).generate_state(1)[0] >> 1)


@dataclass(frozen=True)
class BatchStep:
    rewards: np.ndarray  # (B, N) float64
    terminated: np.ndarray  # (B,) bool: the copy's episode ended by the world's own rule
    truncated: np.ndarray  # (B,) bool: its step budget is spent


def step_rewards(world: str, names: tuple[str, ...], rewards: list, copies: int) -> np.ndarray:
    """(B, N) float64: a step's rewards as a world that batches itself gives them, one array per
    agent, in agent order. Each agent's reward must be one number a copy: (B,), or (B, 1), a column
    of them, as VMAS's ``wheel`` gives its shared reward (computed from the line's ``ang_vel``,
    (B, 1)). Anything else is refused here in one line naming the world, the agent and the shapes,
    so that what the learners read is always (B, N) a step."""
    out = np.empty((copies, len(names)), dtype=np.float64)
    for i, (name, r) in enumerate(zip(names, rewards, strict=True)):
        shape = tuple(r.shape)
        if shape != (copies,) and shape != (copies, 1):
            raise EnvError(f"env {world}: agent {name}'s reward has the shape {shape}; a world of {copies} copies must give "
                           f"each agent one number a copy, ({copies},) or ({copies}, 1); every agent's shapes: "
                           f"{', '.join(str(tuple(x.shape)) for x in rewards)}")
        out[:, i] = np.asarray(r).reshape(copies)
    return out


class BatchWorld(World, Protocol):
    """B copies of one world (module docstring): :class:`environment.world.World`'s members, each
    array with the copies first: ``state()`` (B, state) float32, ``observations()`` (B, N, obs)
    float32 or None (the grid: every agent observes the state), ``agent_positions()`` (B, N, ...)
    in the world's dtype; ``scenery()`` is copy 0's."""

    copies: int

    def step(self, actions: np.ndarray, alive: np.ndarray) -> BatchStep:
        """Step the copies that are ``alive`` (B,) with their joint actions (clipped to a Box)."""

    def episode_measures(self, positions: np.ndarray, rewards: np.ndarray, lengths: np.ndarray) -> dict[str, list]:
        """The world's measures of the round, each the mean over the copies (None where no copy has one)."""


def mean_measures(per_copy: list[dict[str, list]]) -> dict[str, list]:
    """Per measure and agent, the mean over the copies of the values that are not None."""
    if not per_copy:
        return {}
    out = {}
    for name in per_copy[0]:
        columns = list(zip(*(m[name] for m in per_copy), strict=True))
        out[name] = [float(np.mean(known)) if (known := [v for v in col if v is not None]) else None for col in columns]
    return out


class Copies:
    """B copies of a :class:`~environment.world.World` that does not batch itself.

    Each copy must implement ``reset_seeded(seed)`` (start an episode from that seed); all copies
    must give the same :class:`Spaces` (else :class:`EnvError`)."""

    def __init__(self, worlds: list[World], seed: int) -> None:
        first = worlds[0]
        for b, w in enumerate(worlds[1:], start=1):
            if w.spaces != first.spaces:
                raise EnvError(f"env {first.name}: copy {b} has the spaces {w.spaces}, copy 0 {first.spaces}; "
                               "every copy of a world must give the same observation, state and action sizes")
        self.worlds, self.seed = worlds, seed
        self.name, self.spaces, self.max_steps, self.measures = first.name, first.spaces, first.max_steps, first.measures
        self.copies = len(worlds)

    def reset(self, episode: int) -> None:
        for b, w in enumerate(self.worlds):
            w.reset_seeded(copy_seed(self.seed, episode, b))

    def state(self) -> np.ndarray:
        return np.stack([w.state() for w in self.worlds])

    def observations(self) -> np.ndarray | None:
        if self.spaces.shared:
            return None
        return np.stack([w.observations() for w in self.worlds])

    def agent_positions(self) -> np.ndarray:
        return np.stack([w.agent_positions() for w in self.worlds])

    def scenery(self) -> np.ndarray | None:
        return self.worlds[0].scenery()

    def step(self, actions: np.ndarray, alive: np.ndarray) -> BatchStep:
        n = self.spaces.agents
        rewards = np.zeros((self.copies, n), dtype=np.float64)
        terminated = np.zeros(self.copies, dtype=bool)
        truncated = np.zeros(self.copies, dtype=bool)
        for b in np.flatnonzero(alive):
            res = self.worlds[b].step(actions[b])
            rewards[b], terminated[b], truncated[b] = res.rewards, res.terminated, res.truncated
        return BatchStep(rewards, terminated, truncated)

    def get_rng_state(self) -> dict:
        return {}  # (every round is reseeded: there is no random state to checkpoint)

    def set_rng_state(self, state: dict) -> None:
        pass

    def episode_measures(self, positions: np.ndarray, rewards: np.ndarray, lengths: np.ndarray) -> dict[str, list]:
        return mean_measures([w.episode_measures(positions[: lengths[b] + 1, b], rewards[: lengths[b], b])
                              for b, w in enumerate(self.worlds)])


class BatchActor(Protocol):
    """An agent's action choice on every copy at once (:class:`agent.policy.BatchPolicy`)."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """(B, obs) -> (B,) int64 actions, or (B, A) float64 raw (unclipped) Box actions."""


@dataclass(frozen=True)
class RoundArrays:
    """The arrays of a round of B copies that an agent's view and the whole round share
    (:class:`BatchTrajectory`'s docstring says their layout)."""

    states: np.ndarray
    positions: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    lengths: np.ndarray
    terminals: np.ndarray


@dataclass(frozen=True)
class BatchTrajectory(RoundArrays):
    """One agent's view of a round of B copies: what its learner trains on.

    ``states``: s_0..s_T, (T+1, B, state); ``observations``: what its actor saw, (T+1, B, obs), or
    None when that is the state; ``positions``: every agent's, (T+1, B, N, ...); ``actions``: its
    own, (T, B) or (T, B, A) (raw, before clipping to the Box); ``rewards``: every agent's, (T, B, N);
    ``lengths``: each copy's steps (B,), past which the arrays are padding (the last state
    repeated, zero rewards); ``terminals``: whether each copy ended by the world's own rule (no
    bootstrap from its last state) rather than its step budget."""

    observations: np.ndarray | None = None

    @property
    def seen(self) -> np.ndarray:
        return self.states if self.observations is None else self.observations

    @property
    def terminated(self) -> bool:
        return bool(self.terminals.all())

    def mask(self) -> np.ndarray:
        """(T, B) bool: step t is part of copy b's episode."""
        return np.arange(len(self.rewards))[:, None] < self.lengths[None, :]


@dataclass(frozen=True)
class BatchRollout(RoundArrays):
    """A round of B copies: every agent's arrays (:class:`BatchTrajectory`'s layout, every agent's
    actions (T, B, N[, A])), the world's measures (means over the copies) and copy 0's scenery."""

    observations: np.ndarray | None
    measures: dict
    scenery: np.ndarray | None
    spaces: Spaces | None = None  # the world's (its agents' own sizes, in a world of unlike agents)

    def trajectory(self, agent: int) -> BatchTrajectory:
        """Agent ``agent``'s view; in a world of unlike agents its own observation's values
        (T+1, B, obs_i) and its actions in its own form (:func:`own_actions`)."""
        spaces = self.spaces
        if spaces is not None and spaces.unlike:
            width = spaces.of(agent).observation
            own = None if self.observations is None else np.ascontiguousarray(self.observations[:, :, agent, :width])
            return BatchTrajectory(self.states, self.positions, own_actions(spaces, self.actions, agent), self.rewards,
                                   self.lengths, self.terminals, own)
        own = None if self.observations is None else np.ascontiguousarray(self.observations[:, :, agent])
        return BatchTrajectory(self.states, self.positions, np.ascontiguousarray(self.actions[:, :, agent]), self.rewards,
                               self.lengths, self.terminals, own)

    @property
    def terminated(self) -> bool:
        """Every copy ended by the world's own rule."""
        return bool(self.terminals.all())

    def summary(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What the run's files keep of the round, over its T steps (the longest copy's): copy 0's
        positions (T+1, N, ...) and actions (T, N[, A]; past copy 0's end -1, or 0 for Box
        actions), and every agent's rewards per step, the mean over the copies (T, N): a row's
        reward is then the mean over the copies of each copy's episode return."""
        actions = self.actions[:, 0].copy()
        actions[int(self.lengths[0]):] = 0 if actions.dtype.kind == "f" else -1
        return self.positions[:, 0], actions, self.rewards.mean(axis=1)


def clip_actions(spaces: Spaces, raw: np.ndarray) -> np.ndarray:
    """What the world is given: Discrete actions as they are, Box actions clipped to the space
    (each agent's to its own, in a world of unlike agents)."""
    if not spaces.continuous:
        return raw
    if not spaces.unlike:
        return np.clip(raw, np.asarray(spaces.low), np.asarray(spaces.high))
    out = raw.copy()
    for i, a in enumerate(spaces.unlike):
        if a.continuous:
            out[..., i, :a.actions] = np.clip(raw[..., i, :a.actions], np.asarray(a.low), np.asarray(a.high))
    return out


def joint_actions(spaces: Spaces, own: list[np.ndarray]) -> np.ndarray:
    """Every agent's actions on B copies, each in its own form ((B,) ints or (B, a_i) floats), as
    one array in the layout of :class:`~environment.world.Spaces`: (B, N) or (B, N, A)."""
    if not spaces.unlike:
        return np.stack(own, axis=1)
    if not spaces.continuous:
        return np.stack(own, axis=1).astype(np.int64, copy=False)
    out = np.zeros((len(own[0]), spaces.agents, spaces.actions), dtype=np.float64)
    for i, a in enumerate(own):
        if a.ndim == 1:
            out[:, i, 0] = a
        else:
            out[:, i, :a.shape[1]] = a
    return out


def own_actions(spaces: Spaces, joint: np.ndarray, agent: int) -> np.ndarray:
    """Agent ``agent``'s actions out of a joint array (..., N[, A]): ints (...) for a Discrete
    agent, floats (..., a_i) for a Box one (inverse of :func:`joint_actions`)."""
    a = spaces.of(agent)
    if not spaces.continuous:
        return np.ascontiguousarray(joint[..., agent])
    if a.continuous:
        return np.ascontiguousarray(joint[..., agent, :a.actions])
    return np.ascontiguousarray(joint[..., agent, 0]).astype(np.int64)


def batch_rollout(world: BatchWorld, actors: list[BatchActor], episode: int) -> BatchRollout:
    """Play round ``episode`` of every copy of ``world`` to its end, each agent acting on every
    copy with its :class:`BatchActor` (whose random stream it advances)."""
    spaces = world.spaces
    world.reset(episode)
    B = world.copies
    states, observations, positions = [world.state()], [world.observations()], [world.agent_positions()]
    scenery = world.scenery()
    actions, rewards = [], []
    lengths = np.zeros(B, dtype=np.int64)
    terminals = np.zeros(B, dtype=bool)
    alive = np.ones(B, dtype=bool)
    for _ in range(world.max_steps):
        watchdog.tick()
        seen = states[-1] if observations[-1] is None else None
        if spaces.unlike:  # each actor reads its own observation's values, then the joint layout
            raw = joint_actions(spaces, [a.act(observations[-1][:, i, :spaces.of(i).observation])
                                         for i, a in enumerate(actors)])
        else:
            raw = np.stack([a.act(seen if seen is not None else observations[-1][:, i]) for i, a in enumerate(actors)], axis=1)
        res = world.step(clip_actions(spaces, raw), alive)
        actions.append(raw)
        rewards.append(np.where(alive[:, None], res.rewards, 0.0))
        lengths += alive
        ended = alive & (res.terminated | res.truncated)
        terminals |= ended & res.terminated
        alive = alive & ~ended
        states.append(_hold(states[-1], world.state(), alive, ended))
        obs = world.observations()
        observations.append(None if obs is None else _hold(observations[-1], obs, alive, ended))
        positions.append(_hold(positions[-1], world.agent_positions(), alive, ended))
        if not alive.any():
            break
    rewards_ = np.stack(rewards)
    positions_ = np.stack(positions)
    measures = world.episode_measures(positions_, rewards_, lengths)
    return BatchRollout(np.stack(states), positions_, np.stack(actions), rewards_, lengths, terminals,
                        None if observations[0] is None else np.stack(observations), measures, scenery, spaces)


def _hold(previous: np.ndarray, now: np.ndarray, alive: np.ndarray, ended: np.ndarray) -> np.ndarray:
    """``now`` for the copies that were stepped (alive, or ending at this step), ``previous`` for
    those that had ended before."""
    stepped = alive | ended
    if stepped.all():
        return now
    shape = (len(stepped),) + (1,) * (now.ndim - 1)
    return np.where(stepped.reshape(shape), now, previous)


BatchFactory = Callable[[], BatchWorld]
