"""Where the ppo learner loses to the scripted oracle on mpe2's simple_spread, step by step.

    python benchmarks/probes/spread_gap.py [--rounds 125] [--seed 0] [--json FILE]

Trains ``--learner ppo`` on ``mpe:simple_spread`` (3 agents, 25-step episodes, 128 copies a round,
the setting of docs/benchmarks.md's side by side: 10 epochs, twice the learning rates) for
``--rounds`` rounds in one process, then plays 4 rounds of 128 fresh copies (episodes 5000-5003)
twice on the same copies: with the trained actors acting greedily (each one's most probable
action) and with the scripted oracle of ``benchmarks/yardsticks.py`` (optimal landmark assignment, separated
targets, its PD steering), each agent computing the oracle's move from its own observation (which
holds every landmark and every other agent, so each agent finds the same assignment). Printed for
both: the team return (the mean over agents and copies of the episode's summed reward), the team
reward at every step, each copy's landmark distances to their nearest agent after the last step
(sorted, the mean over the copies), the fraction of copies whose worst-covered landmark is more
than 0.3 from every agent, and the agent pairs in contact (closer than the sum of their sizes,
0.3) per copy at every step. Who goes where: after the last step, each agent's nearest landmark (a
landmark's index is its place in every agent's observation, the same for all), as the fraction
of copies in which agent i ends nearest landmark k (a 3 x 3 table; a team without a convention
of index spreads it evenly), the fraction in which every agent ends nearest the landmark of its
own index (agent i, landmark i), and the fraction in which the agents' final landmarks are the
least-distance assignment of where they started. Nothing is asserted.
"""

from __future__ import annotations

from consensus_swarm.runtime.arithmetic import pin_from_environment

pin_from_environment()  # before numpy and torch: the arithmetic a swarm run computes with (runtime/arithmetic.py)

import argparse
import json
from pathlib import Path

import numpy as np

from consensus_swarm.config import RunConfig
from consensus_swarm.coordinator.inproc import InProcessRunner
from consensus_swarm.environment.batch import batch_rollout
from consensus_swarm.experiments.evaluation import spread as yardsticks
from consensus_swarm.experiments.evaluation.learning import STEPS, Greedy

SETTING = {"epochs": 10, "actor_lr": 0.001, "critic_lr": 0.002, "reward_lr": 0.002}
CONTACT = 0.3  # two agents of size 0.15 touch closer than this (the scenario's is_collision)


class ObservedOracle:
    """Agent ``i``'s move of the scripted oracle, from its own observation of simple_spread
    (velocity 0:2, position 2:4, the landmarks relative to it 4:10, the others relative to it 10:14)."""

    def __init__(self, i: int) -> None:
        spec = yardsticks.spec_of("mpe:simple_spread")
        self.i, self.policy = i, yardsticks.OraclePolicy(spec, None, **yardsticks.ORACLE_GAINS["mpe:simple_spread"])

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = obs.astype(np.float64)
        vel, pos = obs[:, 0:2], obs[:, 2:4]
        landmarks = pos[:, None] + obs[:, 4:10].reshape(-1, 3, 2)
        everyone = np.insert(pos[:, None] + obs[:, 10:14].reshape(-1, 2, 2), self.i, pos, axis=1)
        velocities = np.zeros_like(everyone)
        velocities[:, self.i] = vel  # (only its own is observed; the oracle steers each agent by its own)
        return self.policy.act(everyone, velocities, landmarks)[:, self.i]


def who_goes_where(start: np.ndarray, end: np.ndarray, marks: np.ndarray) -> dict:
    """From every agent's position at the start and the end (B, N, 2) and the landmarks (B, N, 2): the
    fraction of copies in which agent i ends nearest landmark k (N x N, rows the agents), in which every
    agent ends nearest the landmark of its index, and in which the landmarks they end nearest are the
    least-distance assignment of where they started."""
    ends = np.linalg.norm(end[:, :, None] - marks[:, None], axis=-1).argmin(axis=2)  # (B, N): agent -> landmark
    best = yardsticks.optimal_assignment(start.astype(np.float64), marks.astype(np.float64))
    n = ends.shape[1]
    return {"agent_ends_nearest_landmark": np.stack([(ends == k).mean(axis=0) for k in range(n)], axis=1).round(3).tolist(),
            "copies_each_agent_at_its_index": float((ends == np.arange(n)).all(axis=1).mean()),
            "copies_at_the_starts_least_distance_assignment": float((ends == best).all(axis=1).mean())}


def play(runner: InProcessRunner, actors: list) -> dict:
    per_step, final, contacts, returns, starts, ends, landmarks = [], [], [], [], [], [], []
    for j in range(4):
        played = batch_rollout(runner.world, actors, 5000 + j)
        rewards = np.asarray(played.rewards)  # (T, B, N)
        per_step.append(rewards.mean(axis=(1, 2)))
        returns.append(rewards.sum(axis=0).mean())
        pos = np.asarray(played.positions)  # (T+1, B, N, 2)
        marks = np.stack([w.scenery() for w in runner.world.worlds])  # (B, L, 2)
        gaps = np.linalg.norm(pos[-1][:, None] - marks[:, :, None], axis=-1).min(axis=2)  # (B, L)
        final.append(np.sort(gaps, axis=1))
        starts.append(pos[0])
        ends.append(pos[-1])
        landmarks.append(marks)
        apart = np.linalg.norm(pos[1:, :, :, None] - pos[1:, :, None, :], axis=-1)  # (T, B, N, N)
        n = pos.shape[2]
        contacts.append(((apart < CONTACT).sum(axis=(2, 3)) - n).mean(axis=1) / 2)
    final = np.concatenate(final)
    return {"team_return": float(np.mean(returns)), "team_reward_per_step": np.mean(per_step, axis=0).round(3).tolist(),
            "final_landmark_distances_sorted": final.mean(axis=0).round(3).tolist(),
            "copies_with_a_landmark_uncovered": float((final[:, -1] > CONTACT).mean()),
            "contacts_per_step": np.mean(contacts, axis=0).round(3).tolist(),
            **who_goes_where(np.concatenate(starts), np.concatenate(ends), np.concatenate(landmarks))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=125, help="training rounds of 128 copies (125: 400,000 world steps)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    cfg = RunConfig(env="mpe:simple_spread", agents=3, steps=STEPS, episodes=args.rounds, learner="ppo", worlds=128,
                    seed=args.seed, ppo=SETTING)
    runner = InProcessRunner(cfg)
    for e in range(args.rounds):
        result = runner.run_episode(e)
        if e % 25 == 0 or e == args.rounds - 1:
            print(f"round {e + 1}/{args.rounds}  team reward {np.mean([r['reward'] for r in result.rows]):8.3f}", flush=True)
    sticks = yardsticks.yardsticks("mpe:simple_spread", 1000, 0)["policies"]
    out = {"rounds": args.rounds, "world_steps": args.rounds * 128 * STEPS, "seed": args.seed, "ppo": SETTING,
           "random": sticks["random"]["mean"], "oracle_yardstick": sticks["oracle"]["mean"],
           "greedy": play(runner, [Greedy(learner) for learner in runner.learners]),
           "oracle": play(runner, [ObservedOracle(i) for i in range(3)])}
    for name in ("greedy", "oracle"):
        r = out[name]
        score = (r["team_return"] - out["random"]) / (out["oracle_yardstick"] - out["random"])
        print(f"{name}: team return {r['team_return']:.2f} (normalised {score:.3f}); final landmark distances "
              f"{r['final_landmark_distances_sorted']}; copies with a landmark uncovered "
              f"{r['copies_with_a_landmark_uncovered']:.3f}")
        print(f"  team reward per step: {r['team_reward_per_step']}")
        print(f"  contacts per step: {r['contacts_per_step']}")
        print(f"  agent i ends nearest landmark k (rows i): {r['agent_ends_nearest_landmark']}; every agent at its "
              f"index {r['copies_each_agent_at_its_index']:.3f}; at the start's least-distance assignment "
              f"{r['copies_at_the_starts_least_distance_assignment']:.3f}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
