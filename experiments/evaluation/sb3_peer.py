"""The peer a user would pick instead: Stable-Baselines3 PPO, one policy shared by all agents, on mpe2 simple_spread.

    python benchmarks/peer_sb3.py [--steps 1000000] [--seed 0] [--eval-episodes 1000] [--json FILE]

What is measured. PettingZoo's own SB3 recipe (SuperSuit: ``ss.pettingzoo_env_to_vec_env_v1(env)`` then
``ss.concat_vec_envs_v1(env, n, num_cpus=0, base_class="stable_baselines3")``) on mpe2
``simple_spread_v3.parallel_env(N=3, max_cycles=25, continuous_actions=False)`` (mpe2 1.2.0 only ships
``simple_spread_v4``, identical with ``terminate_on_success`` off; v3 is used when present): every agent
is one slot of the vector env, so one PPO policy (parameter sharing, decentralised: each agent acts on its
own 18-value observation) is trained on all agents' experience. The script reports

* training wall time, and *environment steps per second* of training, counted as world steps: one
  parallel step of all 3 agents counts once. SB3 counts one timestep per agent per step through the vec
  env (each agent is a vec-env slot), so SB3's ``total_timesteps`` = 3 * ``--steps`` and
  ``model.num_timesteps / 3`` = world steps done (rounded up by SB3 to whole rollouts of
  ``n_envs * n_steps`` timesteps);
* how much of that time is spent inside the world's step: every copy of the PettingZoo parallel env is
  wrapped by a timer around ``step`` (the mpe2 physics and rewards, through PettingZoo's AEC-to-parallel
  conversion) and ``reset``; and, separately, the time inside the SB3-level vec env (the same plus
  SuperSuit's stacking and auto-reset), both as fractions of the training wall time;
* the team return of the trained policy (per episode: the mean over agents of each agent's reward summed
  over the 25 steps, as in :mod:`experiments.evaluation.spread`) over ``--eval-episodes`` episodes that start from the same
  seeded configurations as the yardsticks' (episode k: ``reset(seed=seed * 10**6 + k)``), evaluated both
  *deterministically* (the argmax action; the headline ``team_return``) and *stochastically* (actions
  sampled from the policy, torch seeded); mean, standard deviation, 95 % Student-t interval, count;
* the normalised score (R - R_random) / (R_oracle - R_random) with random and oracle from
  ``experiments.evaluation.spread.yardsticks("mpe:simple_spread", eval_episodes, seed)``, with a paired bootstrap 95 % interval.

Nothing is asserted: figures are printed (and written as JSON with ``--json``).

PPO hyperparameters (stated, not tuned here): 8 copies of the world = 24 vec-env slots; n_steps 250 per
slot (10 episodes), so a rollout is 6000 SB3 timesteps = 2000 world steps; batch_size 1000 (6 minibatches),
n_epochs 10, learning rate 5e-4 (constant), gamma 0.99, gae_lambda 0.95, clip_range 0.2, ent_coef 0.01,
vf_coef 0.5, max_grad_norm 0.5, MLP policy and value networks [64, 64] with tanh (SB3's default), CPU,
``torch.set_num_threads(1)``. As in the recipe, SuperSuit reports the 25-step time limit as a termination
to SB3 (it merges terminated and truncated into ``dones`` and sets no ``TimeLimit.truncated``), so SB3
does not bootstrap the value at the time limit; the observations hold no time, so that is the usual setting.

Seeding. SB3's ``PPO(seed=...)`` calls ``env.seed``, which SuperSuit 3.11's vec env lacks (AttributeError),
and SuperSuit's SB3 wrapper drops the seed on ``reset``; each copy of the world is rebuilt from its
constructor arguments (EzPickle), so the copies differ but are seeded from OS entropy. Hence here: python,
numpy and torch are seeded with SB3's ``set_random_seed(seed)``, PPO is built with ``seed=None``, and the
copies are seeded ``seed * 10**6 + 500_000 + i`` through the inner vec env's ``reset(seed=...)`` before
training (episodes disjoint from the evaluation's).
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import numpy as np
import torch

from consensus_swarm.experiments.evaluation import spread
from consensus_swarm.experiments.evaluation.returns import bootstrap_normalised, finish, normalised, seed_everything, summary

WORLD = "mpe:simple_spread"
N_AGENTS = 3
STEPS = 25
N_COPIES = 8
PPO_KWARGS = dict(n_steps=250, batch_size=1000, n_epochs=10, learning_rate=5e-4, gamma=0.99, gae_lambda=0.95,
                  clip_range=0.2, ent_coef=0.01, vf_coef=0.5, max_grad_norm=0.5)


def timed_parallel_env_class():
    """A PettingZoo parallel wrapper accumulating the time spent in ``step`` and ``reset`` and counting steps."""
    from pettingzoo.utils import BaseParallelWrapper

    class TimedParallelEnv(BaseParallelWrapper):
        """Times the wrapped world's ``step`` and ``reset`` (per copy: SuperSuit copies the env)."""

        def __init__(self, env):
            super().__init__(env)
            self.step_seconds = 0.0
            self.reset_seconds = 0.0
            self.steps = 0

        def step(self, actions):
            t0 = time.perf_counter()
            out = self.env.step(actions)
            self.step_seconds += time.perf_counter() - t0
            self.steps += 1
            return out

        def reset(self, seed=None, options=None):
            t0 = time.perf_counter()
            out = self.env.reset(seed=seed, options=options)
            self.reset_seconds += time.perf_counter() - t0
            return out

    return TimedParallelEnv


def timed_vec_env_class():
    """An SB3 VecEnvWrapper accumulating the time SB3 spends in the vec env's ``step`` and ``reset``."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class TimedVecEnv(VecEnvWrapper):
        """Times ``step_async + step_wait`` and ``reset`` of the SuperSuit vec env as SB3 sees it."""

        def __init__(self, venv):
            super().__init__(venv)
            self.seconds = 0.0

        def reset(self):
            t0 = time.perf_counter()
            out = self.venv.reset()
            self.seconds += time.perf_counter() - t0
            return out

        def step_async(self, actions):
            self._t0 = time.perf_counter()
            self.venv.step_async(actions)

        def step_wait(self):
            out = self.venv.step_wait()
            self.seconds += time.perf_counter() - self._t0
            return out

    return TimedVecEnv


def make_training_env(seed: int, copies: int = N_COPIES):
    """The recipe's vec env over ``copies`` timed copies of the world, each seeded; returns (sb3_vec_env, timed_copies)."""
    import supersuit as ss

    env = spread.mpe_module().parallel_env(N=N_AGENTS, max_cycles=STEPS, continuous_actions=False)
    env = timed_parallel_env_class()(env)
    env = ss.pettingzoo_env_to_vec_env_v1(env)
    vec = ss.concat_vec_envs_v1(env, copies, num_cpus=0, base_class="stable_baselines3")
    # SuperSuit copies the env per slot; find the copies actually stepped (in process with num_cpus=0)
    copies_found = [markov.par_env for markov in vec.venv.vec_envs]
    # seed the copies (ConcatVecEnv gives copy i seed + i); SB3's reset() at learn() then continues from there
    vec.venv.reset(seed=seed * spread.SEED_STRIDE + 500_000)
    return vec, copies_found


def evaluate(model, episodes: int, seed: int, deterministic: bool) -> np.ndarray:
    """Team return per episode of the shared policy over ``episodes`` seeded mpe2 episodes (the yardsticks' seeds)."""
    torch.manual_seed(seed)
    return spread.mpe_returns(episodes, seed * spread.SEED_STRIDE, False, lambda obs, agents: model.predict(
        np.stack([obs[a] for a in agents]), deterministic=deterministic)[0])


def progress_callback(log: list, every_world_steps: int):
    """An SB3 callback recording (world steps, recent mean team return, wall seconds) about every ``every_world_steps``."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Progress(BaseCallback):
        """Reads VecMonitor's episode buffer at the end of each rollout."""

        def __init__(self):
            super().__init__()
            self.t0 = time.perf_counter()
            self.next = every_world_steps

        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            world_steps = self.model.num_timesteps // N_AGENTS
            if world_steps >= self.next and len(self.model.ep_info_buffer):
                # each buffer entry is one agent's episode return; their mean is the mean team return
                team = float(np.mean([e["r"] for e in self.model.ep_info_buffer]))
                log.append({"world_steps": world_steps, "team_return_recent": team, "seconds": time.perf_counter() - self.t0})
                print(f"  {world_steps:>9d} world steps  team return (recent episodes) {team:8.3f}  "
                      f"{time.perf_counter() - self.t0:7.1f} s", flush=True)
                self.next += every_world_steps

    return Progress()


def run(steps: int, seed: int, eval_episodes: int, yardstick_episodes: int | None = None) -> dict:
    """Train PPO for ``steps`` world steps, evaluate, and compare with the yardsticks; returns the figures."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecMonitor

    warnings.filterwarnings("ignore", message="The `render_mode` attribute is not defined")  # SuperSuit's wrapper, harmless
    set_random_seed(seed)
    vec, copies = make_training_env(seed)
    timed = timed_vec_env_class()(vec)
    env = VecMonitor(timed)
    model = PPO("MlpPolicy", env, verbose=0, seed=None, device="cpu", **PPO_KWARGS)
    log: list = []
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps * N_AGENTS, callback=progress_callback(log, max(steps // 10, 1)))
    train_seconds = time.perf_counter() - t0
    world_steps = model.num_timesteps // N_AGENTS
    step_seconds = sum(c.step_seconds for c in copies)
    reset_seconds = sum(c.reset_seconds for c in copies)
    counted = sum(c.steps for c in copies)
    env.close()

    t0 = time.perf_counter()
    det = evaluate(model, eval_episodes, seed, deterministic=True)
    sto = evaluate(model, eval_episodes, seed, deterministic=False)
    eval_seconds = time.perf_counter() - t0

    t0 = time.perf_counter()
    ys = spread.yardsticks(WORLD, yardstick_episodes or eval_episodes, seed, per_episode=True)
    ys_seconds = time.perf_counter() - t0
    r_rand, r_orc = ys["policies"]["random"]["mean"], ys["policies"]["oracle"]["mean"]
    same = (yardstick_episodes or eval_episodes) == eval_episodes
    rand_eps, orc_eps = np.array(ys["returns"]["random"]), np.array(ys["returns"]["oracle"])

    def norm(r: np.ndarray) -> dict:
        out = {"score": normalised(float(r.mean()), r_rand, r_orc)}
        if same and len(r) > 1:
            out["ci95_paired_bootstrap"] = bootstrap_normalised(r, rand_eps, orc_eps, seed)
        return out

    return {
        "world": WORLD,
        "mpe2_module": spread.mpe_module().__name__,
        "seed": seed,
        "algorithm": "SB3 PPO, one policy shared by the 3 agents (SuperSuit pettingzoo_env_to_vec_env_v1 + concat_vec_envs_v1)",
        "ppo": dict(PPO_KWARGS, copies=N_COPIES, vec_env_slots=vec.num_envs, policy="MlpPolicy [64, 64] tanh"),
        "budget_world_steps": steps,
        "world_steps": world_steps,
        "sb3_timesteps": int(model.num_timesteps),
        "world_steps_counted_by_wrapper": counted,
        "train_seconds": train_seconds,
        "env_steps_per_second": world_steps / train_seconds,
        "sb3_timesteps_per_second": model.num_timesteps / train_seconds,
        "fraction_in_world_step": step_seconds / train_seconds,
        "fraction_in_world_step_and_reset": (step_seconds + reset_seconds) / train_seconds,
        "fraction_in_vec_env": timed.seconds / train_seconds,
        "world_step_ms": 1e3 * step_seconds / max(counted, 1),
        "learning_curve": log,
        "eval": {
            "deterministic": summary(det),
            "stochastic": summary(sto),
            "seconds": eval_seconds,
        },
        "team_return": summary(det),
        "normalised": {"deterministic": norm(det), "stochastic": norm(sto)},
        "yardsticks": {k: v for k, v in ys.items() if k != "returns"},
        "yardsticks_seconds": ys_seconds,
    }


def report(res: dict) -> str:
    """A readable summary of ``run``'s figures."""
    ys = res["yardsticks"]["policies"]

    def line(name: str, s: dict, norm: float | None) -> str:
        n = f"{norm:6.3f}" if norm is not None else "      "
        return f"  {name:22s} {s['mean']:9.3f} {s['std']:7.3f} [{s['ci95'][0]:8.3f},{s['ci95'][1]:8.3f}] {s['episodes']:6d} {n}"

    nd, ns = res["normalised"]["deterministic"], res["normalised"]["stochastic"]
    ci = lambda n: f"  (paired bootstrap 95 % [{n['ci95_paired_bootstrap'][0]:.3f}, {n['ci95_paired_bootstrap'][1]:.3f}])" \
        if "ci95_paired_bootstrap" in n else ""
    return "\n".join([
        f"SB3 PPO (shared policy) on {res['world']} ({res['mpe2_module']}), seed {res['seed']}",
        f"  trained {res['world_steps']} world steps ({res['sb3_timesteps']} SB3 timesteps) in {res['train_seconds']:.1f} s: "
        f"{res['env_steps_per_second']:.0f} world steps/s ({res['sb3_timesteps_per_second']:.0f} SB3 timesteps/s)",
        f"  time in world step {100 * res['fraction_in_world_step']:.1f} % "
        f"(+reset {100 * res['fraction_in_world_step_and_reset']:.1f} %), "
        f"in SB3's vec env {100 * res['fraction_in_vec_env']:.1f} %; {res['world_step_ms']:.3f} ms per world step",
        "  team return per episode    mean     std    95% CI of mean      n   norm",
        line("PPO deterministic", res["eval"]["deterministic"], nd["score"]),
        line("PPO stochastic", res["eval"]["stochastic"], ns["score"]),
        line("random (yardstick)", ys["random"], 0.0),
        line("still (yardstick)", ys["still"], res["yardsticks"]["normalised"]["still"]),
        line(f"oracle ({res['yardsticks']['oracle']['mode']})", ys["oracle"], 1.0),
        f"  normalised: deterministic {nd['score']:.3f}{ci(nd)}",
        f"              stochastic    {ns['score']:.3f}{ci(ns)}",
    ])


def main(argv: list[str] | None = None) -> int:
    """CLI: train, evaluate, print, optionally write JSON."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=1_000_000, help="environment (world) steps of training; SB3 timesteps = 3x")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--eval-episodes", type=int, default=1000)
    ap.add_argument("--yardstick-episodes", type=int, default=None, help="episodes for random/oracle (default: --eval-episodes)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    seed_everything(args.seed)
    res = run(args.steps, args.seed, args.eval_episodes, args.yardstick_episodes)
    return finish(report(res), res, args.json)

