"""The ppo learner on cooperative navigation against its yardsticks: learning curve, score, speed.

    python benchmarks/ppo_spread.py [--env mpe:simple_spread] [--budget 400000] [--worlds 80] [--seed 0]
                                    [--continuous] [--aggregator metropolis] [--ppo JSON] [--json FILE]

What is measured. One run of ``--learner ppo`` in one process (the swarm gives the same numbers:
tests/test_swarm.py) on ``--env`` with 3 agents and 25-step episodes, ``--worlds`` copies a round,
for ``--budget`` world steps (one step of every agent in one copy counts once, as in
:mod:`experiments.evaluation.sb3_peer`): the team reward of every round (the mean over the agents
and copies of each episode's return: the tool's ``episodes.csv``), the normalised score of the last
10 % of the rounds (random 0, scripted oracle 1, from :mod:`experiments.evaluation.spread` on the
same world, 1000 episodes) with its 95 % interval over those rounds (successive rounds of one run
are not independent: it is the spread within the run; the spread over seeds is a study's), the wall
time, world steps per second, and the fraction of the time spent inside the world's own step (the
batched world's ``step``, timed around every call). The returns are those of the policy as it
trains (sampled actions), not of a separate evaluation. Nothing is asserted: the figures are
printed (and written as JSON with ``--json``).

Options that leave the training's numbers as they are, or change the learners in a stated way:

* ``--evaluate-every K``: every K rounds (and after the last) the agents' actors also play 4
  rounds of fresh copies (episodes ``e + 1000 + j``, beyond the run's) twice: sampling their
  actions as in training (from generators of their own, seeded ``[99, j, agent]``) and *greedily*
  (the most probable action; a Box actor's mean), each scored like the training curve.
* ``--share-actors``: a policy shared by the agents, which the paper's structure rules out (its
  actors are private): every agent's actor starts as agent 0's, and after each round's update every
  actor is set to the mean of all of them (the parameters and a Box actor's log-std; each keeps its
  own Adam moments): each agent still trains on its own observations, as federated averaging. It
  measures how much of a plateau the private actors cost, against learners that pool their actors.
* ``--malicious ID:KIND`` (repeatable), as ``swarm run``'s: for example every agent ``greedy``
  learns from its own reward (in simple_spread the team's, exactly) with no consensus, instead of
  the reward network's estimate of it.

The probes that patch the learner or the world before the run (``--reward-fit``,
``--scale-observations``, ``--sort-landmarks``) are ``benchmarks/probes/ppo_spread_probes.py``'s.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from consensus_swarm.agent.policy import layers_of, tanh_forward
from consensus_swarm.config import RunConfig
from consensus_swarm.coordinator.inproc import InProcessRunner
from consensus_swarm.environment.batch import batch_rollout
from consensus_swarm.experiments.evaluation import spread
from consensus_swarm.experiments.store.stats import Stat

STEPS = 25


class Greedy:
    """An actor acting without exploration: its most probable action (Discrete), its mean (Box)."""

    def __init__(self, learner) -> None:
        self.layers = layers_of(learner.actor_params())
        self.continuous = learner.spaces.of(learner.id).continuous

    def act(self, obs: np.ndarray) -> np.ndarray:
        out = tanh_forward(self.layers, obs)
        return out if self.continuous else out.argmax(axis=1).astype(np.int64)


def evaluate(runner: InProcessRunner, e: int, score, rounds: int = 4) -> dict[str, float]:
    """The score of the actors after round ``e``, sampling and greedy, on ``rounds`` rounds of fresh copies."""
    out = {}
    for mode in ("sampled", "greedy"):
        returns = []
        for j in range(rounds):
            policies = [learner.batch_policy(np.random.default_rng([99, j, i])) if mode == "sampled" else Greedy(learner)
                        for i, learner in enumerate(runner.learners)]
            played = batch_rollout(runner.world, policies, e + 1000 + j)
            returns.append(float(played.rewards.sum(axis=0).mean()))
        out[mode] = score(float(np.mean(returns)))
    return out


def share_actors(learners, source: int | None = None) -> None:
    """Every actor (and Box log-std) set to agent ``source``'s, or to the mean of all (``--share-actors``)."""
    import torch

    tensors = [list(learner.actor.parameters()) + ([learner.log_std] if learner.log_std is not None else [])
               for learner in learners]
    with torch.no_grad():
        for same in zip(*tensors):
            value = same[source].clone() if source is not None else torch.stack(same).mean(0)
            for t in same:
                t.copy_(value)
    for learner in learners:
        learner._policy = None


def measure(env: str, budget: int, worlds: int, seed: int, continuous: bool, aggregator: str, ppo: dict | None = None,
            every: int = 10, evaluate_every: int = 0, malicious: list[str] | None = None,
            shared_actors: bool = False) -> dict:
    """Train for ``budget`` world steps and score the curve against the world's yardsticks (module docstring)."""
    rounds = max(budget // (worlds * STEPS), 1)
    cfg = RunConfig(env=env, agents=3, steps=STEPS, episodes=rounds, learner="ppo", worlds=worlds, seed=seed,
                    continuous_actions=continuous, aggregator=aggregator, ppo=ppo or {}, malicious=malicious or [])
    runner = InProcessRunner(cfg)
    world, stepping = runner.world, [0.0]
    step = world.step

    def timed(*args):
        start = time.perf_counter()
        try:
            return step(*args)
        finally:
            stepping[0] += time.perf_counter() - start

    world.step = timed
    if shared_actors:
        share_actors(runner.learners, source=0)
    name = env + ("/continuous" if continuous else "")
    sticks = spread.yardsticks(name, 1000, 0)
    random_, oracle = sticks["policies"]["random"]["mean"], sticks["policies"]["oracle"]["mean"]

    def score(r):  # a team reward (or an array of them), normalised: random 0, oracle 1
        return (r - random_) / (oracle - random_)

    curve, evaluations, started = [], [], time.perf_counter()
    for e in range(rounds):
        result = runner.run_episode(e)
        if shared_actors:
            share_actors(runner.learners)
        curve.append(float(np.mean([row["reward"] for row in result.rows])))
        if evaluate_every and ((e + 1) % evaluate_every == 0 or e == rounds - 1):
            evaluations.append({"round": e + 1, "world_steps": (e + 1) * worlds * STEPS, "training": score(curve[-1]),
                                **evaluate(runner, e, score)})
            print(f"round {e + 1}: evaluated, sampled {evaluations[-1]['sampled']:.3f}, greedy "
                  f"{evaluations[-1]['greedy']:.3f}", flush=True)
        if e % every == 0 or e == rounds - 1:
            print(f"round {e + 1}/{rounds}  {(e + 1) * worlds * STEPS:>9} steps  team reward {curve[-1]:9.3f}  "
                  f"normalised {score(curve[-1]):6.3f}  {time.perf_counter() - started:7.1f} s",
                  flush=True)
    wall = time.perf_counter() - started
    tail = np.array(curve[-max(len(curve) // 10, 1):])
    stat = Stat.of(score(tail))
    hw = stat.half_width or 0.0
    mean, low, high = stat.mean, stat.mean - hw, stat.mean + hw
    return {
        "env": name,
        "ppo": cfg.ppo.model_dump(),
        "budget_world_steps": rounds * worlds * STEPS,
        "worlds": worlds,
        "rounds": rounds,
        "seed": seed,
        "aggregator": aggregator,
        "random": random_,
        "oracle": oracle,
        "team_reward_last_tenth": float(tail.mean()),
        "normalised_last_tenth": {"mean": mean, "low": low, "high": high, "rounds": len(tail)},
        "wall_seconds": wall,
        "world_steps_per_second": rounds * worlds * STEPS / wall,
        "fraction_in_world_step": stepping[0] / wall,
        "curve": curve,
        **({"malicious": list(malicious)} if malicious else {}),
        **({"evaluations": evaluations} if evaluate_every else {}),
        **({"shared_actors": True} if shared_actors else {}),
    }


def parser(description: str = __doc__.splitlines()[0]) -> argparse.ArgumentParser:
    """The options of ``benchmarks/ppo_spread.py`` (module docstring); the probes add theirs."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--env", default="mpe:simple_spread", choices=["mpe:simple_spread", "vmas:simple_spread"])
    ap.add_argument("--budget", type=int, default=400_000, help="world steps of training")
    ap.add_argument("--worlds", type=int, default=80, help="copies per round")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--continuous", action="store_true", help="Box actions")
    ap.add_argument("--aggregator", default="metropolis")
    ap.add_argument("--ppo", type=json.loads, default={}, help='ppo settings as JSON, e.g. \'{"epochs": 10}\'')
    ap.add_argument("--evaluate-every", type=int, default=0, metavar="K",
                    help="every K rounds, the score of the actors sampling and acting greedily on fresh copies")
    ap.add_argument("--malicious", action="append", default=[], metavar="ID:KIND", help="as swarm run's; repeatable")
    ap.add_argument("--share-actors", action="store_true",
                    help="probe: one policy for all agents, their actors averaged after every round")
    ap.add_argument("--json", type=Path)
    return ap


def run(a: argparse.Namespace) -> dict:
    """:func:`measure` with the options of :func:`parser`."""
    return measure(a.env, a.budget, a.worlds, a.seed, a.continuous, a.aggregator, a.ppo, evaluate_every=a.evaluate_every,
                   malicious=a.malicious, shared_actors=a.share_actors)


def finish(out: dict, path: Path | None) -> None:
    """Print the run's summary line; write its figures as JSON to ``path`` if given."""
    n = out["normalised_last_tenth"]
    print(f"{out['env']}: {out['budget_world_steps']} world steps in {out['wall_seconds']:.0f} s "
          f"({out['world_steps_per_second']:.0f} steps/s, {100 * out['fraction_in_world_step']:.1f} % in the world's step); "
          f"last tenth: team reward {out['team_reward_last_tenth']:.3f}, normalised {n['mean']:.3f} [{n['low']:.3f}, "
          f"{n['high']:.3f}]")
    if path:
        path.write_text(json.dumps(out, indent=2) + "\n")


def main(argv: list[str] | None = None) -> int:
    """CLI: one run, its summary line, optionally its JSON."""
    a = parser().parse_args(argv)
    finish(run(a), a.json)
    return 0
