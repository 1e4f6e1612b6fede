"""Yardsticks for cooperative navigation (simple_spread): what random, still and scripted-oracle teams score.

    python benchmarks/yardsticks.py [--episodes 1000] [--seed 0] [--worlds W ...] [--agents 3] [--json FILE]

What is measured. For each world, the *team return per episode* of three fixed policies, over many
episodes with fixed seeds. The team return is the tool's "team reward" summed over an episode: for every
agent, its reward summed over the episode's steps, then the mean over the agents (not the sum: multiply
by 3 to compare with figures summed over agents). For each world and policy: the mean, the sample
standard deviation, the 95 % interval of the mean (Student t, n - 1 degrees of freedom) and the number of
episodes; and the normalised score of ``still`` and ``oracle``, (R - R_random) / (R_oracle - R_random),
so random is 0 and the oracle 1 by construction (with a paired bootstrap 95 % interval for ``still``:
every policy meets the same initial configurations). Nothing is asserted; the figures are printed (and
written as JSON with ``--json``).

Worlds (3 agents, 3 landmarks, 25 steps per episode):

* ``mpe:simple_spread`` and ``mpe:simple_spread/continuous``: mpe2's
  ``simple_spread_v3.parallel_env(N=3, max_cycles=25, continuous_actions=False/True)``, default
  ``local_ratio=0.5``. mpe2 1.2.0 only ships ``simple_spread_v4``; its only change from v3 is how success
  on the last cycle is flagged, which needs ``terminate_on_success=True`` (off by default), so the
  dynamics and rewards used here are v3's. v3 is used when present, v4 otherwise. One episode at a time;
  episode k is ``reset(seed=seed * 10**6 + k)``.
  Per agent and step: reward = 0.5 * (-sum over landmarks of the distance of its nearest agent)
  + 0.5 * (-number of other agents this one overlaps). Discrete actions:
  [no_op, move_left, move_right, move_down, move_up], a force of 5 along one axis (never diagonal);
  continuous: Box(0, 1, (5,)), force = 5 * (a[2] - a[1], a[4] - a[3]). Physics: dt 0.1, damping 0.25,
  mass 1, position advanced with the velocity *before* the force (so a force shows in the position two
  steps later, and the first step's reward is that of the initial configuration).
  Observation: [vel(2), pos(2), landmark - pos (2 per landmark), other - pos (2 per other), comm (zeros)].
* ``vmas:simple_spread`` and ``vmas:simple_spread/continuous``: ``vmas.make_env("simple_spread",
  num_envs=B, device="cpu", continuous_actions=False/True, seed=..., n_agents=3, max_steps=25)``, all B
  copies of a batch stepped at once (B = min(episodes, 1000); batch j is ``reset(seed=seed * 10**6 + j)``).
  Every agent gets the same reward per step: -3 * (sum over landmarks of the nearest agent's distance)
  - 2 * (number of overlapping pairs) (the scenario adds the coverage term once per agent and counts each
  pair from both sides), i.e. exactly 6 times mpe2's team reward of the same configuration. Discrete
  actions: Discrete(9), the flattened product of two 3-way choices: a = 3 * ix + iy with i = 0 -> 0,
  1 -> -u, 2 -> +u, so 0 no-op, 1 down, 2 up, 3 left, 4 left-down, 5 left-up, 6 right, 7 right-down,
  8 right-up (diagonals included, and an order unlike mpe2's); continuous: Box(-1, 1, (2,)) = the force.
  u_range is 1: the force is 5 times weaker than mpe2's (terminal speed 0.4 against 2), so in 25 steps an
  agent covers at most about 0.9 along an axis and often cannot reach its landmark. Physics: dt 0.1,
  drag 0.25, mass 1, velocity updated first, then the position with the new velocity.
  Observation: [pos(2), vel(2), landmark - pos (2 per landmark), other - pos (2 per other)].

Policies:

* ``random``: uniform random actions from the world's own action space (Discrete(5), Box(0, 1, (5,)),
  Discrete(9) or Box(-1, 1, (2,))), numpy generator seeded from ``seed``.
* ``still``: the no-op (action 0, or zero force).
* ``oracle``: a scripted team that reads the full configuration from the observations (every agent's own
  observation holds it, so each could compute the same plan on its own). (1) Assignment: the permutation
  of landmarks to agents minimising the summed agent-landmark distance (all 3! permutations), either
  recomputed every step (``per_step``) or fixed at the first step (``fixed``); which of the two is used is
  decided per run on a separate block of tuning episodes (100 for mpe2, 1000 for VMAS; other seeds), so the reported figure is not
  selected on its own episodes. (2) Targets: two assigned landmarks closer than a separation s (0.32, or
  0.36 for mpe2 discrete; agents overlap under 0.30, and a step of overlap costs more than the coverage
  lost by parking the two apart) get targets pushed apart symmetrically to s. (3) A proportional-derivative
  controller per agent: desired force F = kp * (target - pos) - kd * vel, plus (VMAS only, where it helped)
  a repulsion krep * (0.34 - d) away from any other agent closer than d < 0.34. The gains are tuned per
  world on episodes of seed 7 (``ORACLE_GAINS``): mpe2 kp 100, kd 20 (a near bang-bang controller that
  brakes when the velocity would carry it past the target within about 0.2 time units); VMAS kp 100, kd 10,
  krep 100. (4) Encoding: continuous worlds clip F to the action box per axis (so a far agent pushes at full
  force on both axes); discrete worlds take the action whose force vector is nearest to F (for a large F the
  action whose direction best matches it; for a small F, i.e. close to the target and slow, the no-op).
  It is not a proven optimum: a planner over the exact dynamics could do somewhat better.

Runtime on 2 CPU cores, 1000 episodes: about 70 s per mpe2 world (0.6-0.7 ms per parallel step, one episode
at a time), about 1 s per VMAS world (1000 episodes in one batch).
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from consensus_swarm.experiments.evaluation.returns import bootstrap_normalised, finish, normalised, seed_everything, summary

N_AGENTS = 3
STEPS = 25
VMAS_BATCH = 1000
TUNING_EPISODES = {"mpe": 100, "vmas": 1000}  # oracle-mode choice, on seeds apart from the reported ones
TUNING_OFFSET = 900_000
SEED_STRIDE = 10**6

WORLDS = ("mpe:simple_spread", "mpe:simple_spread/continuous", "vmas:simple_spread", "vmas:simple_spread/continuous")
POLICIES = ("random", "still", "oracle")

# Oracle constants per world, tuned on episodes of seed 7 (never those reported): PD gains kp (force per unit
# distance) and kd (force per unit speed), repulsion gain krep, target separation (agents overlap below 0.30).
ORACLE_GAINS = {
    "mpe:simple_spread": dict(kp=100.0, kd=20.0, krep=0.0, separation=0.36),
    "mpe:simple_spread/continuous": dict(kp=100.0, kd=20.0, krep=0.0, separation=0.32),
    "vmas:simple_spread": dict(kp=100.0, kd=10.0, krep=100.0, separation=0.32),
    "vmas:simple_spread/continuous": dict(kp=100.0, kd=10.0, krep=100.0, separation=0.32),
}
SEPARATION = 0.32
REPULSION_RANGE = 0.34


@dataclass(frozen=True)
class Spec:
    """A world's action semantics: how a desired force becomes a native action, and the native spaces."""

    name: str
    engine: str  # "mpe" or "vmas"
    continuous: bool
    max_force: float  # per axis
    forces: np.ndarray | None  # discrete: (K, 2) force of each action


def spec_of(world: str) -> Spec:
    """The action semantics of ``world`` (one of ``WORLDS``), read off the scenarios' source."""
    if world not in WORLDS:
        raise ValueError(f"unknown world {world!r}; known: {', '.join(WORLDS)}")
    continuous = world.endswith("/continuous")
    if world.startswith("mpe:"):
        forces = 5.0 * np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]], dtype=np.float64)
        return Spec(world, "mpe", continuous, 5.0, None if continuous else forces)
    component = {0: 0.0, 1: -1.0, 2: 1.0}
    forces = np.array([[component[a // 3], component[a % 3]] for a in range(9)], dtype=np.float64)
    return Spec(world, "vmas", continuous, 1.0, None if continuous else forces)


# ---------------------------------------------------------------------------------------------- policies


class Policy:
    """A team policy over a batch of B worlds: ``reset(B)`` at the episode start, then ``act(pos, vel, landmarks)``
    with arrays of shape (B, N, 2) returning the native actions (B, N) ints or (B, N, D) floats."""

    def __init__(self, spec: Spec, rng: np.random.Generator):
        self.spec = spec
        self.rng = rng

    def reset(self, batch: int) -> None:
        """Start new episodes in ``batch`` worlds."""

    def act(self, pos: np.ndarray, vel: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class RandomPolicy(Policy):
    """Uniform random actions from the world's own action space."""

    def act(self, pos, vel, landmarks):
        b, n = pos.shape[:2]
        s = self.spec
        if not s.continuous:
            return self.rng.integers(0, len(s.forces), size=(b, n))
        if s.engine == "mpe":
            return self.rng.uniform(0.0, 1.0, size=(b, n, 5)).astype(np.float32)
        return self.rng.uniform(-1.0, 1.0, size=(b, n, 2)).astype(np.float32)


def encode_force(spec: Spec, force: np.ndarray) -> np.ndarray:
    """Native actions realising the desired ``force`` (B, N, 2) as well as the action space allows."""
    if not spec.continuous:
        # nearest force vector: the best-matching direction for a large force, the no-op for a small one
        d = ((force[:, :, None, :] - spec.forces[None, None]) ** 2).sum(-1)
        return d.argmin(-1)
    f = np.clip(force / spec.max_force, -1.0, 1.0)
    if spec.engine == "vmas":
        return f.astype(np.float32)
    a = np.zeros(force.shape[:2] + (5,), dtype=np.float32)
    a[..., 1] = np.maximum(-f[..., 0], 0.0)
    a[..., 2] = np.maximum(f[..., 0], 0.0)
    a[..., 3] = np.maximum(-f[..., 1], 0.0)
    a[..., 4] = np.maximum(f[..., 1], 0.0)
    return a


class StillPolicy(Policy):
    """The no-op: action 0 / zero force."""

    def act(self, pos, vel, landmarks):
        return encode_force(self.spec, np.zeros_like(pos))


def optimal_assignment(pos: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
    """For each of B worlds, the landmark index of each agent under the permutation minimising the summed distance:
    (B, N) ints, by enumerating all N! permutations."""
    n = pos.shape[1]
    perms = np.array(list(itertools.permutations(range(n))))  # (P, N)
    dist = np.linalg.norm(pos[:, :, None, :] - landmarks[:, None, :, :], axis=-1)  # (B, agents, landmarks)
    cost = dist[:, np.arange(n)[None, :], perms].sum(-1)  # (B, P)
    return perms[cost.argmin(-1)]


def separated_targets(targets: np.ndarray, separation: float = SEPARATION) -> np.ndarray:
    """Push apart, symmetrically, any two targets closer than ``separation`` (B, N, 2), pair by pair."""
    t = targets.copy()
    n = t.shape[1]
    for i in range(n):
        for j in range(i + 1, n):
            delta = t[:, i] - t[:, j]
            d = np.linalg.norm(delta, axis=-1, keepdims=True)
            close = d[:, 0] < separation
            if not close.any():
                continue
            unit = np.where(d > 1e-9, delta / np.maximum(d, 1e-9), np.array([1.0, 0.0]))
            shift = 0.5 * (separation - d) * unit
            t[close, i] += shift[close]
            t[close, j] -= shift[close]
    return t


class OraclePolicy(Policy):
    """Optimal landmark assignment + separated targets + PD control with short-range repulsion (see module docstring)."""

    def __init__(self, spec: Spec, rng: np.random.Generator, mode: str = "per_step", kp: float = 100.0,
                 kd: float = 20.0, krep: float = 0.0, separation: float = SEPARATION, repulsion_range: float = REPULSION_RANGE):
        super().__init__(spec, rng)
        if mode not in ("per_step", "fixed"):
            raise ValueError(f"mode must be per_step or fixed, not {mode!r}")
        self.mode, self.kp, self.kd, self.krep = mode, kp, kd, krep
        self.separation, self.repulsion_range = separation, repulsion_range
        self.assignment: np.ndarray | None = None

    def reset(self, batch):
        self.assignment = None

    def assign(self, pos: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
        """Each agent's landmark (B, N): the least summed distance (benchmarks/probes/oracle_ablations.py
        changes it)."""
        return optimal_assignment(pos, landmarks)

    def act(self, pos, vel, landmarks):
        if self.mode == "per_step" or self.assignment is None:
            self.assignment = self.assign(pos, landmarks)
        targets = np.take_along_axis(landmarks, self.assignment[:, :, None], axis=1)
        if self.separation > 0:
            targets = separated_targets(targets, self.separation)
        force = self.kp * (targets - pos) - self.kd * vel
        if self.krep > 0:
            delta = pos[:, :, None, :] - pos[:, None, :, :]  # (B, i, j, 2): i away from j
            d = np.linalg.norm(delta, axis=-1, keepdims=True)
            n = pos.shape[1]
            near = (d < self.repulsion_range) & ~np.eye(n, dtype=bool)[None, :, :, None]
            push = np.where(near, (self.repulsion_range - d) * delta / np.maximum(d, 1e-9), 0.0).sum(2)
            force = force + self.krep * push
        return encode_force(self.spec, force)


def make_policy(name: str, spec: Spec, rng: np.random.Generator, mode: str = "per_step") -> Policy:
    """The policy called ``name`` (``random``, ``still`` or ``oracle``) for ``spec``'s world."""
    if name == "random":
        return RandomPolicy(spec, rng)
    if name == "still":
        return StillPolicy(spec, rng)
    if name == "oracle":
        return OraclePolicy(spec, rng, mode=mode, **ORACLE_GAINS[spec.name])
    raise ValueError(f"unknown policy {name!r}")


# ---------------------------------------------------------------------------------------------- worlds


def mpe_module():
    """mpe2's simple_spread: v3 as asked for if this mpe2 has it, else v4 (identical with terminate_on_success off)."""
    try:
        from mpe2 import simple_spread_v3 as module
    except ImportError:
        from mpe2 import simple_spread_v4 as module
    return module


def mpe_state(obs: dict, agents: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pos, vel, landmarks), each (1, N, 2), from mpe2 observations [vel, pos, landmark - pos..., ...]."""
    o = np.stack([np.asarray(obs[a], dtype=np.float64) for a in agents])
    n = len(agents)
    vel, pos = o[:, 0:2], o[:, 2:4]
    landmarks = pos[0] + o[0, 4:4 + 2 * n].reshape(n, 2)
    return pos[None], vel[None], landmarks[None]


def mpe_returns(episodes: int, seed_base: int, continuous: bool, choose, start=lambda: None) -> np.ndarray:
    """Team return of each of ``episodes`` mpe2 episodes (episode k: ``reset(seed=seed_base + k)``, then
    ``start()``), every agent's action ``choose(observations, agents)[i]``."""
    env = mpe_module().parallel_env(N=N_AGENTS, max_cycles=STEPS, continuous_actions=continuous)
    returns = np.zeros(episodes)
    for k in range(episodes):
        obs, _ = env.reset(seed=seed_base + k)
        agents = list(env.possible_agents)
        start()
        total = np.zeros(len(agents))
        for _ in range(STEPS):
            actions = choose(obs, agents)
            obs, rewards, terminations, truncations, _ = env.step(
                {a: (int(actions[i]) if not continuous else actions[i]) for i, a in enumerate(agents)})
            total += [rewards[a] for a in agents]
            if not env.agents:
                break
        returns[k] = total.mean()
    env.close()
    return returns


def run_mpe(spec: Spec, policy: Policy, episodes: int, seed_base: int) -> np.ndarray:
    """Team return of each of ``episodes`` mpe2 episodes of a scripted ``policy``."""
    return mpe_returns(episodes, seed_base, spec.continuous, lambda obs, agents: policy.act(*mpe_state(obs, agents))[0],
                       lambda: policy.reset(1))


def run_vmas(spec: Spec, policy: Policy, episodes: int, seed_base: int, batch: int = VMAS_BATCH) -> np.ndarray:
    """Team return of each of ``episodes`` VMAS episodes, run ``batch`` at a time (batch j: ``reset(seed=seed_base + j)``)."""
    import vmas

    out = []
    j = 0
    env = None
    while sum(len(r) for r in out) < episodes:
        b = min(batch, episodes - sum(len(r) for r in out))
        if env is None or env.num_envs != b:
            env = vmas.make_env("simple_spread", num_envs=b, device="cpu", continuous_actions=spec.continuous,
                                seed=seed_base + j, n_agents=N_AGENTS, max_steps=STEPS)
        obs = env.reset(seed=seed_base + j)
        n = len(obs)
        policy.reset(b)
        total = torch.zeros(b, n, dtype=torch.float64)
        for _ in range(STEPS):
            o = torch.stack(obs, dim=1).double().numpy()  # (B, N, obs)
            pos, vel = o[:, :, 0:2], o[:, :, 2:4]
            landmarks = pos[:, 0:1, :] + o[:, 0, 4:4 + 2 * n].reshape(b, n, 2)
            actions = policy.act(pos, vel, landmarks)
            if spec.continuous:
                acts = [torch.as_tensor(actions[:, i], dtype=torch.float32) for i in range(n)]
            else:
                acts = [torch.as_tensor(actions[:, i], dtype=torch.long) for i in range(n)]
            obs, rewards, dones, _ = env.step(acts)
            total += torch.stack(rewards, dim=1).double()
        out.append(total.mean(dim=1).numpy())
        j += 1
    return np.concatenate(out)[:episodes]


def episode_returns(world: str, policy: str, episodes: int, seed: int, mode: str = "per_step",
                    tuning: bool = False) -> np.ndarray:
    """Per-episode team returns of ``policy`` in ``world``; ``tuning`` uses the separate tuning seeds."""
    spec = spec_of(world)
    base = seed * SEED_STRIDE + (TUNING_OFFSET if tuning else 0)
    rng = np.random.default_rng([seed, POLICIES.index(policy), int(tuning)])
    torch.manual_seed(seed)
    p = make_policy(policy, spec, rng, mode=mode)
    runner: Callable = run_mpe if spec.engine == "mpe" else run_vmas
    return runner(spec, p, episodes, base)


# ---------------------------------------------------------------------------------------------- the yardsticks


def set_agents(n: int) -> None:
    """Measure simple_spread with ``n`` agents and landmarks (the oracle's assignment is over all of them)."""
    global N_AGENTS
    if n < 1:
        raise SystemExit(f"--agents: {n} must be 1 or more")
    N_AGENTS = n


def yardsticks(world: str, episodes: int = 1000, seed: int = 0, per_episode: bool = False) -> dict:
    """Team return of random, still and oracle in ``world`` over ``episodes`` seeded episodes, and normalised scores.

    Returns ``{"world", "episodes", "seed", "steps", "agents", "policies": {name: {mean, std, ci95, episodes}},
    "normalised": {"still", "still_ci95", "oracle"}, "oracle": {"mode", "constants", ...}, "seconds": {...}}``;
    with ``per_episode`` also ``"returns": {name: [team return of episode k, ...]}`` (episode k of every policy
    starts from the same configuration, for paired comparisons).
    """
    spec = spec_of(world)
    seconds = {}
    t0 = time.perf_counter()
    n_tuning = min(TUNING_EPISODES[spec.engine], episodes)
    tuning = {m: float(episode_returns(world, "oracle", n_tuning, seed, mode=m, tuning=True).mean())
              for m in ("per_step", "fixed")}
    mode = max(tuning, key=tuning.get)
    seconds["oracle_tuning"] = time.perf_counter() - t0
    raw = {}
    for name in POLICIES:
        t0 = time.perf_counter()
        raw[name] = episode_returns(world, name, episodes, seed, mode=mode)
        seconds[name] = time.perf_counter() - t0
    stats = {name: summary(r) for name, r in raw.items()}
    r_rand, r_orc = stats["random"]["mean"], stats["oracle"]["mean"]
    out = {
        "world": world,
        "engine": spec.engine,
        "continuous_actions": spec.continuous,
        "episodes": episodes,
        "seed": seed,
        "steps": STEPS,
        "agents": N_AGENTS,
        "team_return": "per episode: mean over agents of each agent's reward summed over the steps",
        "policies": stats,
        "normalised": {
            "still": normalised(stats["still"]["mean"], r_rand, r_orc),
            "still_ci95": bootstrap_normalised(raw["still"], raw["random"], raw["oracle"], seed) if episodes > 1 else None,
            "oracle": 1.0,
        },
        "oracle": {"mode": mode, "constants": dict(ORACLE_GAINS[world], repulsion_range=REPULSION_RANGE),
                   "tuning_mean_team_return": tuning,
                   "tuning_episodes": n_tuning},
        "seconds": seconds,
    }
    if spec.engine == "mpe":
        out["mpe2_module"] = mpe_module().__name__
    if per_episode:
        out["returns"] = {name: r.tolist() for name, r in raw.items()}
    return out


def table(results: dict) -> str:
    """A readable table of ``results`` ({world: yardsticks(...)})."""
    lines = [f"{'world':32s} {'policy':7s} {'mean':>9s} {'std':>7s} {'95% CI of mean':>21s} {'n':>6s} {'norm':>6s}"]
    for world, res in results.items():
        for name in POLICIES:
            s = res["policies"][name]
            norm = {"random": 0.0, "still": res["normalised"]["still"], "oracle": 1.0}[name]
            extra = f"  ({res['oracle']['mode']})" if name == "oracle" else ""
            lines.append(f"{world:32s} {name:7s} {s['mean']:9.3f} {s['std']:7.3f} [{s['ci95'][0]:9.3f},{s['ci95'][1]:9.3f}] "
                         f"{s['episodes']:6d} {norm:6.3f}{extra}")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """CLI: measure the worlds, print a table, optionally write JSON (worlds as keys)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--worlds", nargs="+", default=list(WORLDS), choices=WORLDS)
    ap.add_argument("--agents", type=int, default=N_AGENTS, help="agents (and landmarks) of simple_spread (default 3)")
    ap.add_argument("--json", type=Path, default=None, help="write the results here (worlds as keys)")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    set_agents(args.agents)
    seed_everything(args.seed)
    results = {}
    for world in args.worlds:
        t0 = time.perf_counter()
        results[world] = yardsticks(world, args.episodes, args.seed)
        print(f"# {world}: {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    return finish(f"team return per episode (mean over agents of per-agent summed reward), 25 steps, {N_AGENTS} agents\n"
                  + table(results), results, args.json)

