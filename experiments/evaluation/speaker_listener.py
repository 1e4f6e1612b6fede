"""Yardsticks for simple_speaker_listener: what random, still, guessing and scripted-oracle pairs score.

    python benchmarks/yardsticks_sl.py [--world vmas:simple_speaker_listener | mpe:simple_speaker_listener]
                                       [--episodes 1000] [--seed 0] [--json FILE]

The world (``vmas.make_env("simple_speaker_listener", continuous_actions=False, max_steps=25)``, VMAS's
own scenario; ``--env vmas:simple_speaker_listener`` is it with a goal per copy, which changes no
scripted policy's expected return): a speaker that sees the goal landmark's colour (3
values) and cannot move, and a listener that moves, sees its velocity, the three landmarks relative to
itself and the speaker's last message (11 values), and cannot see the goal. The speaker's action is
Discrete(27), the flattened product of a 3 x 3 movement it cannot use and a 3-way message: message
``a % 3``; the listener's is Discrete(9), ``a = 3 * ix + iy`` with ``i`` 0 -> no force, 1 -> -1,
2 -> +1 along that axis. Both agents get the same reward each step: -2 x the listener's distance to
the goal, so the team return (the tool's team reward: the mean over the agents of each one's summed
reward) is -2 x the summed distance over the 25 steps. VMAS draws the goal landmark once per batch
of copies (``reset_world_at`` with no index), so every copy of a batch shares its goal; the
episodes are run in batches of ``BATCH`` (batch j: ``seed=seed * 10**6 + j``) so that the goal
varies across them (an episode's goal is then shared with its batch: the intervals, which take the
episodes as independent, are somewhat narrow).

Policies (the team return per episode of each, with its 95 % Student-t interval of the mean):

* ``random``: both agents uniformly random over their own action spaces;
* ``still``: the listener applies no force (the speaker's message does not matter then);
* ``guess``: the listener heads for a landmark drawn uniformly once per episode, ignoring the message;
* ``centre``: the listener heads for the centre of the three landmarks, ignoring the message (with
  ``guess``, what a listener that has learned to move but not to listen can do: a score above both is
  one that the message must explain);
* ``oracle``: the speaker names the goal (message = the index of the goal colour's largest channel),
  the listener steers for the landmark named by the last message it received (no force until a
  message has arrived: the first step's observation holds none) with the proportional-derivative rule
  of :mod:`experiments.evaluation.spread` (desired force kp * offset - kd * velocity, each axis's 3-way choice by
  its sign past a dead band); the gains were tuned on the episodes of seed 7.

``--world mpe:simple_speaker_listener``: mpe2's version (``--env mpe:simple_speaker_listener``, 25
steps), one episode at a time (episode k: ``reset(seed=seed * 10**6 + k)``, a goal of its own each).
The speaker's action is Discrete(3), the message itself; the listener's Discrete(5): no force, -x,
+x, -y, +y, each a force of 5. Its observation is laid out as VMAS's (velocity 0:2, the three
landmarks relative to it 2:8, the message 8:11); the reward is minus the squared distance to the
goal, every agent's. The same five policies, the listener's steering being
:mod:`experiments.evaluation.spread`'s for mpe2's simple_spread (the nearest of the five forces to kp x
offset - kd x velocity, kp 100, kd 20: its world's physics are these).

A normalised score is (R - R_random) / (R_oracle - R_random): random 0, oracle 1. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from consensus_swarm.experiments.evaluation.returns import normalised, summary
from consensus_swarm.experiments.evaluation.spread import ORACLE_GAINS, encode_force, spec_of

STEPS = 25
BATCH = 50
SEED_STRIDE = 10**6
POLICIES = ("random", "still", "guess", "centre", "oracle")
WORLDS = ("vmas:simple_speaker_listener", "mpe:simple_speaker_listener")
GAINS = {"kp": 100.0, "kd": 15.0, "dead_band": 0.3}  # tuned on 200 episodes of seed 7: any gains tried within 0.3 of these


def axis_choice(force: np.ndarray, dead_band: float) -> np.ndarray:
    """(..., 2) desired force -> the listener's Discrete(9) action: per axis 0 (none), 1 (-), 2 (+)."""
    i = np.where(force > dead_band, 2, np.where(force < -dead_band, 1, 0))
    return 3 * i[..., 0] + i[..., 1]


def desired_force(obs: np.ndarray, target: np.ndarray | None, gains: dict) -> np.ndarray:
    """(B, 2): kp x the offset to landmark ``target`` (B,) - kd x the velocity, from the listener's
    observations (B, 11); None: towards the centre of the landmarks."""
    vel = obs[:, 0:2]
    offsets = obs[:, 2:8].reshape(-1, 3, 2)
    offset = offsets.mean(axis=1) if target is None else offsets[np.arange(len(obs)), target]
    return gains["kp"] * offset - gains["kd"] * vel


def steer(obs: np.ndarray, target: np.ndarray | None, gains: dict) -> np.ndarray:
    """VMAS's listener's Discrete(9) action towards landmark ``target`` (or the centre: None)."""
    return axis_choice(desired_force(obs, target, gains), gains["dead_band"])


def pair_actions(policy: str, speaker_obs: np.ndarray, listener_obs: np.ndarray, guess: np.ndarray,
                 rng: np.random.Generator, counts: tuple[int, int], steer_with, gains: dict) -> tuple[np.ndarray, np.ndarray]:
    """The speaker's and the listener's actions, (B,) each, under ``policy`` (the module docstring's),
    from their observations (B, 3) and (B, 11): ``counts`` the two agents' numbers of actions (for
    ``random``), ``steer_with`` the world's steering (:func:`steer` or :func:`steer_mpe`). The speaker
    names the goal: its colour's largest channel is the goal landmark's index, which is the message
    (VMAS's message is its action % 3, mpe2's its action)."""
    b = len(speaker_obs)
    goal, heard = speaker_obs.argmax(axis=1), listener_obs[:, 8:11]
    if policy == "random":
        return rng.integers(0, counts[0], size=b), rng.integers(0, counts[1], size=b)
    if policy == "still":
        return goal, np.zeros(b, dtype=np.int64)
    if policy in ("guess", "centre"):
        return goal, steer_with(listener_obs, guess if policy == "guess" else None, gains)
    return goal, np.where(heard.sum(axis=1) > 0, steer_with(listener_obs, heard.argmax(axis=1), gains), 0)


MPE_GAINS = {k: ORACLE_GAINS["mpe:simple_spread"][k] for k in ("kp", "kd")}
MPE_SPEC = spec_of("mpe:simple_spread")  # (mpe2's discrete forces: the same five in both scenarios)


def steer_mpe(obs: np.ndarray, target: np.ndarray | None, gains: dict) -> np.ndarray:
    """mpe2's listener's Discrete(5) action: the nearest of its five forces to the desired one."""
    return encode_force(MPE_SPEC, desired_force(obs, target, gains)[:, None, :])[:, 0]


def run_mpe(policy: str, episodes: int, seed: int, rng: np.random.Generator, gains: dict) -> np.ndarray:
    """Team returns (episodes,) of mpe2's simple_speaker_listener, episode k reset with ``seed * 10**6 + k``."""
    from consensus_swarm.environment.mpe import factory

    env = factory("simple_speaker_listener", 2, STEPS, {})()  # (mpe2's own env, stepped as its parallel_env)
    out = np.zeros(episodes)
    for k in range(episodes):
        obs, _ = env.reset(seed=seed * SEED_STRIDE + k)
        guess = rng.integers(0, 3, size=1)
        for _ in range(STEPS):
            speaker, listener = (np.asarray(obs[a], dtype=np.float64)[None] for a in env.possible_agents)
            speak, move = pair_actions(policy, speaker, listener, guess, rng, (3, 5), steer_mpe, gains)
            obs, rewards, _, _, _ = env.step(dict(zip(env.possible_agents, (int(speak[0]), int(move[0])), strict=True)))
            out[k] += np.mean([rewards[a] for a in env.possible_agents])
            if not env.agents:
                break
    return out


def run_batch(policy: str, b: int, seed: int, rng: np.random.Generator, gains: dict) -> np.ndarray:
    """Team returns (b,) of one batch of ``b`` copies, reset with ``seed``."""
    import vmas

    env = vmas.make_env("simple_speaker_listener", num_envs=b, device="cpu", continuous_actions=False, seed=seed,
                        max_steps=STEPS)
    speaker_obs, listener_obs = (o.double().numpy() for o in env.reset(seed=seed))
    guess = rng.integers(0, 3, size=b)
    total = np.zeros(b)
    for _ in range(STEPS):
        speak, move = pair_actions(policy, speaker_obs, listener_obs, guess, rng, (27, 9), steer, gains)
        obs, rewards, _, _ = env.step([torch.as_tensor(speak, dtype=torch.long), torch.as_tensor(move, dtype=torch.long)])
        speaker_obs, listener_obs = (o.double().numpy() for o in obs)
        total += torch.stack(rewards, dim=1).double().mean(dim=1).numpy()
    return total


def episode_returns(policy: str, episodes: int, seed: int, gains: dict | None = None,
                    world: str = WORLDS[0]) -> np.ndarray:
    torch.manual_seed(seed)
    rng = np.random.default_rng([seed, POLICIES.index(policy)])
    if world == "mpe:simple_speaker_listener":
        return run_mpe(policy, episodes, seed, rng, gains or MPE_GAINS)
    gains = gains or GAINS
    out, j = [], 0
    while sum(len(r) for r in out) < episodes:
        b = min(BATCH, episodes - sum(len(r) for r in out))
        out.append(run_batch(policy, b, seed * SEED_STRIDE + j, rng, gains))
        j += 1
    return np.concatenate(out)


def yardsticks(episodes: int = 1000, seed: int = 0, world: str = WORLDS[0]) -> dict:
    seconds, raw = {}, {}
    for name in POLICIES:
        t0 = time.perf_counter()
        raw[name] = episode_returns(name, episodes, seed, world=world)
        seconds[name] = time.perf_counter() - t0
    stats = {name: summary(r) for name, r in raw.items()}
    r_rand, r_orc = stats["random"]["mean"], stats["oracle"]["mean"]
    return {"world": world, "episodes": episodes, "seed": seed, "steps": STEPS, "agents": 2,
            "team_return": "per episode: mean over agents of each agent's reward summed over the steps",
            "policies": stats,
            "normalised": {name: normalised(stats[name]["mean"], r_rand, r_orc) for name in POLICIES},
            "oracle": {"constants": GAINS if world == WORLDS[0] else MPE_GAINS}, "seconds": seconds}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--world", choices=WORLDS, default=WORLDS[0])
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    if args.episodes < 2:
        raise SystemExit(f"--episodes: {args.episodes} must be 2 or more (an interval needs two)")
    res = yardsticks(args.episodes, args.seed, args.world)
    print(f"{args.world}, team return per episode (mean over the 2 agents of each one's summed reward), "
          f"{STEPS} steps, seed {args.seed}")
    print(f"{'policy':7s} {'mean':>9s} {'std':>7s} {'95% CI of mean':>21s} {'n':>6s} {'norm':>6s} {'s':>6s}")
    for name in POLICIES:
        s = res["policies"][name]
        print(f"{name:7s} {s['mean']:9.3f} {s['std']:7.3f} [{s['ci95'][0]:9.3f},{s['ci95'][1]:9.3f}] {s['episodes']:6d} "
              f"{res['normalised'][name]:6.3f} {res['seconds'][name]:6.1f}")
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))
    return 0

