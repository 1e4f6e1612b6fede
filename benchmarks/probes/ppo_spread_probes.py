"""Probes of what limits the ppo learner on simple_spread, each patching the learner or the world
before a run of ``benchmarks/ppo_spread.py`` (:mod:`experiments.evaluation.learning`, whose options
it takes too) and leaving the training's numbers as they are, or changing only what it names.

    python benchmarks/probes/ppo_spread_probes.py [ppo_spread.py's options] [--reward-fit]
                                                  [--scale-observations] [--sort-landmarks]

What they measured (docs/benchmarks.md, "What holds the ppo learner there"): whether the reward
network's estimate, the observations' scale or a convention of landmark index caps the score.

* ``--reward-fit``: each round, how well agent 0's reward network (after its consensus round)
  predicts the reward it was fitted to on that round's samples: R^2, mean squared error, bias.
* ``--scale-observations`` (VMAS, discrete actions): every agent's observation, and so the
  state made of them, reaches the learners standardised per dimension, ``(o - mean) / std``, with
  the mean and standard deviation of one uniform-random round (512 copies of 25 steps, VMAS seed
  123) held fixed: what a running input normalisation converges to, without building one.
* ``--sort-landmarks`` (mpe2): every agent sees the landmarks nearest first (the observation's
  landmark block, values 4:10, sorted by distance from the agent; the critics' state is the agents'
  observations so transformed, as mpe2's own state is the observations), so no agent can tell one
  landmark from another by its place in the observation: a team cannot settle who goes where by a
  convention of index (``benchmarks/probes/spread_gap.py`` finds the agents do, on the world as it is).
"""

from __future__ import annotations

from consensus_swarm.runtime.arithmetic import pin_from_environment

pin_from_environment()  # before numpy and torch: the arithmetic a swarm run computes with (runtime/arithmetic.py)

import sys

import numpy as np

from consensus_swarm.experiments.evaluation import learning

STEPS = learning.STEPS


def reward_fit_probe(log: list[dict]):
    """Wrap the ppo learner's update so that agent 0 logs its reward network's fit each round."""
    import torch

    from consensus_swarm.agent.ppo import PPOLearner

    update = PPOLearner.update

    def probed(self, episode, t):
        yield from update(self, episode, t)
        if self.id != 0:
            return
        mask = t.mask()
        _, public = self.objectives(t.positions[1:], t.rewards)
        with torch.no_grad():
            r_hat = self.reward_net(torch.from_numpy(np.ascontiguousarray(t.states[1:], dtype=np.float32)))
        y, q = public[mask], r_hat.squeeze(-1).numpy().astype(np.float64)[mask]
        log.append({"round": episode + 1, "r2": float(1 - ((y - q) ** 2).mean() / y.var()),
                    "mse": float(((y - q) ** 2).mean()), "bias": float((q - y).mean()), "variance": float(y.var())})

    PPOLearner.update = probed


def sort_landmarks_probe() -> None:
    """mpe2's simple_spread: each agent's landmarks nearest first, in its observation and the state
    (module docstring)."""
    from consensus_swarm.environment.parallel_world import ParallelWorld

    stack = ParallelWorld._stack

    def nearest_first(self, obs):
        out = stack(self, obs)
        rel = out[:, 4:10].reshape(-1, 3, 2)
        order = np.argsort(np.linalg.norm(rel, axis=-1), axis=1, kind="stable")
        out[:, 4:10] = np.take_along_axis(rel, order[..., None], axis=1).reshape(-1, 6)
        return out

    def observed_state(self):
        state = self._obs.reshape(-1)
        return np.append(state, np.float32(self.t / self.max_steps)) if self.timed else state

    ParallelWorld._stack, ParallelWorld.state = nearest_first, observed_state


def scale_observations_probe() -> dict[str, list[float]]:
    """Standardise VMAS simple_spread's observations with a uniform-random round's statistics, held
    fixed (module docstring); returns them."""
    import torch
    import vmas

    from consensus_swarm.environment.vmas import VmasWorld

    env = vmas.make_env("simple_spread", num_envs=512, device="cpu", continuous_actions=False, seed=123, n_agents=3)
    gen, seen, obs = torch.Generator().manual_seed(123), [], env.reset()
    for _ in range(STEPS):
        seen += [o.clone() for o in obs]
        obs, *_ = env.step([torch.randint(0, space.n, (512,), generator=gen) for space in env.action_space])
    x = torch.cat(seen)
    mean, std = x.mean(0), x.std(0, unbiased=False).clamp_min(1e-3)
    take = VmasWorld._take
    VmasWorld._take = lambda self, observations: take(self, [(o - mean) / std for o in observations])
    return {"mean": mean.tolist(), "std": std.tolist()}


def main(argv: list[str] | None = None) -> int:
    """CLI: apply the probes asked for, then one run of ``benchmarks/ppo_spread.py``."""
    ap = learning.parser(__doc__.splitlines()[0])
    ap.add_argument("--reward-fit", action="store_true", help="agent 0's reward network's fit (R^2) every round")
    ap.add_argument("--scale-observations", action="store_true",
                    help="VMAS: standardise the observations with a random round's statistics, held fixed")
    ap.add_argument("--sort-landmarks", action="store_true",
                    help="probe (mpe2): every agent sees the landmarks nearest first")
    a = ap.parse_args(argv)
    if a.scale_observations and (a.env != "vmas:simple_spread" or a.continuous):
        raise SystemExit("error: --scale-observations: VMAS's simple_spread with discrete actions only")
    if a.sort_landmarks and a.env != "mpe:simple_spread":
        raise SystemExit("error: --sort-landmarks: mpe2's simple_spread only")
    scaled = scale_observations_probe() if a.scale_observations else None
    if a.sort_landmarks:
        sort_landmarks_probe()
    fits: list[dict] = []
    if a.reward_fit:
        reward_fit_probe(fits)
    out = learning.run(a)
    out.update({**({"reward_fit": fits} if a.reward_fit else {}), **({"observation_scale": scaled} if scaled else {}),
                **({"sorted_landmarks": True} if a.sort_landmarks else {})})
    learning.finish(out, a.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
