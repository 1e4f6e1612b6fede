"""``swarm evaluate``: what a run has learned, its agents' latest networks playing fresh episodes.

The agents are rebuilt as the run made them (:func:`agent.learners.make_learner`) and given the
networks every agent checkpointed at the latest episode they all have (a swarm run checkpoints
each agent after every episode: ``RUN/checkpoints/agent-<i>/``). The episodes are played by the
code a run plays its own with (:func:`environment.rollout.rollout` for the paper learner, one world
per episode; :func:`environment.batch.batch_rollout` for ppo, the K episodes as K copies of one
round), on a world made from the run's configuration with a seed of the evaluation's own, so
they are not the run's episodes. Nothing is written into the run directory.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np
import typer

from consensus_swarm.swarm.app import app, fail
from consensus_swarm.swarm.helpformat import panelled

EVALUATION_STREAM = 7  # SeedSequence stream of the evaluation's world and draws (the run's: 0 world, 1 agents)
MAX_FRAMES = 200  # a GIF of a longer episode shows every k-th step


def evaluation_seed(seed: int) -> int:
    """The seed of the world the evaluation plays (a 31-bit integer drawn from ``seed``)."""
    return int(np.random.SeedSequence([seed, EVALUATION_STREAM]).generate_state(1)[0] >> 1)


def latest_networks(run_dir: Path, agents: int) -> tuple[int, list[Path]]:
    """The latest episode whose networks every agent has checkpointed, and their files; (-1, [])
    when there is none yet."""
    from consensus_swarm.runtime import checkpoint, roles

    have = [set(checkpoint.episodes(run_dir, roles.agent(i), "pt")) for i in range(agents)]
    common = set.intersection(*have) if have else set()
    if not common:
        return -1, []
    episode = max(common)
    return episode, [checkpoint.path_for(run_dir, roles.agent(i), episode, "pt") for i in range(agents)]


def load_agents(cfg, run_dir: Path):
    """The run's learners with their latest networks: (episode, learners)."""
    from consensus_swarm.agent.learners import make_learner
    from consensus_swarm.config.plan import Plan
    from consensus_swarm.environment.registry import spaces_of
    from consensus_swarm.processes.agent import load_checkpoint
    from consensus_swarm.runtime.checkpoint import CheckpointError

    spaces = spaces_of(cfg)
    weights = Plan.from_config(cfg).weights
    for _ in range(3):  # (a running run prunes a checkpoint two episodes old: look again)
        episode, paths = latest_networks(run_dir, cfg.agents)
        if episode < 0:
            why = ("an inproc run keeps none; swarm runs (--transport zenoh) checkpoint them after every episode"
                   if cfg.transport == "inproc" else "no episode has ended yet; try again once one has")
            fail(f"{run_dir}: no networks to evaluate in {run_dir / 'checkpoints'} ({why})")
        try:
            states = [load_checkpoint(p) for p in paths]
        except FileNotFoundError:
            continue
        except CheckpointError as exc:
            fail(str(exc))
        learners = []
        for i, state in enumerate(states):
            learner = make_learner(cfg, weights, i, spaces)
            try:
                learner.load_state_dict(state["learner"])
            except (KeyError, RuntimeError, ValueError) as exc:
                fail(f"{paths[i]}: networks that do not fit this run's agent {i} ({type(exc).__name__}); is config.yaml "
                     "the run's own?")
            learners.append(learner)
        return episode, learners
    fail(f"{run_dir}: its checkpoints kept changing while they were read; try again")


def play(cfg, learners, episodes: int, greedy: bool, seed: int):
    """Play ``episodes`` fresh episodes: (returns (K, N) per episode and agent, starts (K, N, ...),
    positions of the first episode (T+1, N, ...), its scenery)."""
    from consensus_swarm.agent.policy import BatchPolicy, GreedyBatchPolicy, GreedyPolicy
    from consensus_swarm.environment.batch import batch_rollout
    from consensus_swarm.environment.registry import play_world
    from consensus_swarm.environment.rollout import RolloutActor, rollout

    world_seed = evaluation_seed(seed)
    played_cfg = cfg.model_copy(update={"seed": world_seed, "worlds": episodes if cfg.batched() else 1})
    draws = [np.random.default_rng([world_seed, 1, i]) for i in range(len(learners))]
    world = play_world(played_cfg)
    if cfg.batched():  # (a learner of rounds: the K episodes are K copies of one round)
        policies = [(GreedyBatchPolicy if greedy else BatchPolicy)(l.actor_params(), draws[i], l.spaces.of(i).continuous,
                                                                    l.index())  # (with --agent-index: its one-hot folded in)
                    for i, l in enumerate(learners)]
        round_ = batch_rollout(world, policies, 0)
        returns = round_.rewards.sum(axis=0)  # (K, N): past a copy's end its rewards are 0
        first = round_.positions[: int(round_.lengths[0]) + 1, 0]
        return returns, round_.positions[0], first, round_.scenery
    returns, starts, first, scenery = [], [], None, None
    for k in range(episodes):
        actors = [RolloutActor(GreedyPolicy(l.current_policy()) if greedy else l.current_policy(), draws[i], 0.0)
                  for i, l in enumerate(learners)]
        played = rollout(world, actors, k)
        returns.append(played.rewards.sum(axis=0))
        starts.append(played.positions[0])
        if k == 0:
            first, scenery = played.positions, played.scenery
    return np.stack(returns), np.stack(starts), first, scenery


def interval(values: np.ndarray, digits: int) -> str:
    """``mean [low, high]``, the 95 % interval of the mean over the episodes (Student t)."""
    from consensus_swarm.experiments.store.stats import Stat

    stat = Stat.of(values)
    hw = stat.half_width
    if hw is None:
        return f"{stat.mean:.{digits}f} (one episode: no interval)"
    return f"{stat.mean:.{digits}f} [{stat.mean - hw:.{digits}f}, {stat.mean + hw:.{digits}f}]"


def write_gif(cfg, path: Path, positions: np.ndarray, scenery, kinds: list[str], title: str) -> None:
    """One episode's paths as an animated GIF (the grid's cells drawn as points of the plane)."""
    from consensus_swarm.experiments.reports.trajectories import gif_paths

    bounds = None
    if cfg.env == "grid":  # cell -> (column, row from the bottom); the consensus cell is the last
        size = cfg.grid_size
        rows, cols = np.divmod(positions, size)
        positions = np.stack([cols, size - 1 - rows], axis=-1).astype(np.float64)
        scenery, bounds = np.array([[size - 1, 0.0]]), (-0.5, size - 0.5)
    if positions.ndim != 3 or positions.shape[-1] != 2:
        fail(f"--gif: env {cfg.env} gives no positions in a plane to draw; drop --gif")
    last = len(positions) - 1
    frames = sorted({int(round(x)) for x in np.linspace(0, last, min(last + 1, MAX_FRAMES))})
    labels = [f"agent {i}" for i in range(positions.shape[1])]
    bad = {i for i, k in enumerate(kinds) if k != "cooperative"}
    try:
        gif_paths(positions, scenery, labels, bad, lambda t: f"{title}, step {t}", path, fps=10, bounds=bounds,
                  frames=frames)
    except OSError as exc:
        fail(f"--gif: cannot write {path} ({exc.strerror or exc})")


@app.command(cls=panelled())
def evaluate(
    run: Path = typer.Argument(..., help="a run directory, finished or running (a swarm run: it "
                                                            "checkpoints every agent's networks after each episode)"),
    episodes: int = typer.Option(20, "--episodes", metavar="K", help="fresh episodes to play (under the ppo learner "
                                                                     "K copies of the world in one round)"),
    greedy: bool = typer.Option(True, "--greedy/--sample", help="each agent's most probable action (a Box actor's "
                                                                "mean), or actions drawn from its policy (no "
                                                                "exploration)"),
    gif: Optional[Path] = typer.Option(None, "--gif", metavar="FILE", help="also write the first episode as an animated "
                                                                           "GIF (FILE.gif, outside the run directory)"),
    seed: int = typer.Option(0, "--seed", metavar="S", min=0, help="seed of the episodes (and of --sample's draws): the "
                                                                   "same S, the same episodes, for any run of the world"),
    cooperative: bool = typer.Option(False, "--cooperative", help="count every agent as cooperative (a kind changes "
                                                                  "what an agent learns and publishes, not how it acts: "
                                                                  "the episodes are the same)"),
) -> None:
    """Play fresh episodes with a run's latest networks: the agents' returns and, where the world has yardsticks, the
    normalised score.

    Each figure comes with its 95 % interval over the episodes (Student t); a score is
    (R - R_random) / (R_best - R_random), random 0, best 1. Yardsticks: the grid with fixed episodes (random and
    optimum, exact per episode); at 25 steps with discrete actions and no env_options, vmas:simple_spread (3 or 5
    agents), mpe:simple_spread (3) and vmas: and mpe:simple_speaker_listener (random and a scripted oracle, recorded:
    experiments/store/yardsticks.csv). Writes nothing into the run."""
    from consensus_swarm.config import ConfigError
    from consensus_swarm.environment.registry import names_of
    from consensus_swarm.experiments.evaluation.scoring import yardstick
    from consensus_swarm.swarm.running import run_config

    if episodes < 1:
        fail(f"--episodes: {episodes} episodes; play at least 1")
    if not (run / "config.yaml").is_file():
        fail(f"{run}: not a run directory (no config.yaml); name a directory swarm run wrote")
    if gif is not None:
        if gif.suffix.lower() != ".gif":
            fail(f"--gif: {gif} is not a .gif file; name one ending in .gif")
        if gif.resolve().is_relative_to(run.resolve()):
            fail(f"--gif: {gif} is inside the run directory, which evaluate never writes into; write it elsewhere")
        try:
            import PIL  # noqa: F401  (matplotlib's GIF writer is pillow's)
        except ImportError:
            fail("--gif: needs pillow, which is not installed (pip install pillow)")
    try:
        cfg = run_config(run)
    except (ConfigError, ValueError) as exc:
        where = str(run / "config.yaml")
        fail(str(exc) if str(exc).startswith(where) else f"{where}: {exc}")
    at, learners = load_agents(cfg, run)
    kinds = ["cooperative" if cooperative else learner.behaviour for learner in learners]
    returns, starts, first, scenery = play(cfg, learners, episodes, greedy, seed)
    if gif is not None:
        write_gif(cfg, gif, first, scenery, kinds, f"{run.resolve().name}: episode 1 of {episodes}")
    how = "acting greedily" if greedy else "sampling their policies"
    typer.echo(f"{run}: the networks after {at} of {cfg.episodes} episodes, {episodes} fresh episodes of {cfg.env} "
               f"({how}, seed {seed})")
    names = names_of(cfg)  # (a world of unlike agents: their names too)
    typer.echo("agent  kind         return")
    for i, kind in enumerate(kinds):
        typer.echo(f"{i:<6} {kind:<12} {interval(returns[:, i], 2)}" + (f" ({names[i]})" if names else ""))
    team = returns.mean(axis=1)
    typer.echo(f"team return {interval(team, 2)}")
    helpers = [i for i, k in enumerate(kinds) if k == "cooperative"]
    if 0 < len(helpers) < len(kinds):
        typer.echo(f"cooperative agents' return {interval(returns[:, helpers].mean(axis=1), 2)} (agents "
                   f"{', '.join(map(str, helpers))})")
    stick = yardstick(cfg, starts if cfg.env == "grid" else None)
    if stick is None:
        why = ("episodes that end at consensus: a random team's return is not known exactly" if cfg.env == "grid" else
               f"no yardsticks of {cfg.env} with {cfg.agents} agents, {cfg.steps} steps and these settings: swarm evaluate "
               "--help lists those there are")
        typer.echo(f"normalised score: none ({why})")
        return
    typer.echo(f"normalised score {interval(stick.score(team), 3)} (random 0, {stick.best_name} 1; {stick.source})")
    if 0 < len(helpers) < len(kinds):
        own = yardstick(cfg, starts if cfg.env == "grid" else None, helpers)
        typer.echo(f"cooperative agents' score {interval(own.score(returns[:, helpers].mean(axis=1)), 3)}")
