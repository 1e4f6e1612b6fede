"""``swarm evaluate``: what a run has learned, its agents' latest networks playing fresh episodes.

The agents are rebuilt as the run made them (:func:`agent.learners.make_learner`) and given the
networks every agent checkpointed at the latest episode they all have (a swarm run checkpoints
each agent after every episode: ``RUN/checkpoints/agent-<i>/``). The episodes are played by the
code a run plays its own with (:func:`environment.rollout.rollout` for the paper learner, one world
per episode; :func:`environment.batch.batch_rollout` for ppo, the K episodes as K copies of one
round), on a world made from the run's configuration with a seed of the evaluation's own, so
they are not the run's episodes. Nothing is written into the run directory.

Given a study's directory (``swarm reproduce --out DIR``: its ``reproduce.json`` and ``runs/``), it
evaluates every finished run of the study the same way and gives each configuration's mean over its
seeds with the 95 % interval over the seeds (Student t): the greedy scores a study's report of
training rewards does not have. ``--csv FILE`` keeps one row per run.
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
import typer

from consensus_swarm.swarm.app import RUN_PANEL, app, fail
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


def interval(values: np.ndarray, digits: int, one: str = "one episode") -> str:
    """``mean [low, high]``, the 95 % interval of the mean over the values (the episodes; Student t)."""
    return interval_text(*bounds(values), digits, one)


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


@dataclass(frozen=True)
class Played:
    """A run's latest networks on fresh episodes: what ``swarm evaluate`` prints of it."""

    cfg: object
    after: int  # the episodes the networks had trained for
    kinds: list[str]
    returns: np.ndarray  # (K, N): each episode's return of each agent
    starts: np.ndarray
    first: np.ndarray
    scenery: object

    @property
    def team(self) -> np.ndarray:
        return self.returns.mean(axis=1)

    @property
    def helpers(self) -> list[int]:
        """The cooperative agents."""
        return [i for i, k in enumerate(self.kinds) if k == "cooperative"]

    @property
    def mixed(self) -> bool:
        """Some agents cooperative, some not (the cooperative agents' own figures then differ from the team's)."""
        return 0 < len(self.helpers) < len(self.kinds)

    def helpers_return(self) -> np.ndarray:
        return self.returns[:, self.helpers].mean(axis=1) if self.helpers else self.team

    def yardstick(self, agents: list[int] | None = None):
        from consensus_swarm.experiments.evaluation.scoring import yardstick

        return yardstick(self.cfg, self.starts if self.cfg.env == "grid" else None, agents)

    def team_score(self) -> np.ndarray | None:
        """Each episode's team return normalised by the world's yardsticks (None where it has none)."""
        stick = self.yardstick()
        return None if stick is None else stick.score(self.team)

    def helpers_score(self) -> np.ndarray | None:
        """The same of the cooperative agents alone (the team's where every agent is cooperative)."""
        if not self.mixed:
            return self.team_score()
        stick = self.yardstick(self.helpers)
        return None if stick is None else stick.score(self.helpers_return())


def config_of(run: Path):
    """The resolved configuration of a run directory, or one error line naming its file."""
    from consensus_swarm.config import ConfigError
    from consensus_swarm.swarm.running import run_config

    try:
        return run_config(run)
    except (ConfigError, ValueError) as exc:
        where = str(run / "config.yaml")
        fail(str(exc) if str(exc).startswith(where) else f"{where}: {exc}")


def measure(run: Path, cfg, episodes: int, greedy: bool, seed: int, cooperative: bool) -> Played:
    """The run's latest networks (every agent's at the latest episode they all have) on fresh episodes."""
    at, learners = load_agents(cfg, run)
    kinds = ["cooperative" if cooperative else learner.behaviour for learner in learners]
    returns, starts, first, scenery = play(cfg, learners, episodes, greedy, seed)
    return Played(cfg, at, kinds, returns, starts, first, scenery)


def is_study(path: Path) -> bool:
    """A study's directory (``swarm reproduce --out DIR``) rather than a run's."""
    return (path / "reproduce.json").is_file() and (path / "runs").is_dir() and not (path / "config.yaml").exists()


SEED_SUFFIX = re.compile(r"__seed(\d+)$")
CSV_COLUMNS = ("run", "configuration", "seed", "networks_after", "episodes", "greedy", "evaluation_seed", "team_return",
               "team_return_low", "team_return_high", "score", "score_low", "score_high", "cooperative_agents",
               "cooperative_return", "cooperative_score", "cooperative_score_low", "cooperative_score_high")


def bounds(values: np.ndarray | None) -> tuple[object, object, object]:
    """(mean, low, high) of the 95 % interval of the mean (Student t); blanks where there is none."""
    from consensus_swarm.experiments.store.stats import Stat

    stat = None if values is None else Stat.of(values)
    if stat is None:
        return "", "", ""
    hw = stat.half_width
    return (stat.mean, "", "") if hw is None else (stat.mean, stat.mean - hw, stat.mean + hw)


def evaluate_study(study: Path, episodes: int, greedy: bool, seed: int, cooperative: bool, table: Path | None) -> None:
    """Every finished run of a study evaluated as ``swarm evaluate RUN`` would; each configuration's mean
    over its seeds with the 95 % interval over the seeds."""
    if table is not None and not table.parent.is_dir():
        fail(f"--csv: cannot write {table} (no directory {table.parent}); name a file in a directory that exists")
    runs = sorted(d for d in (study / "runs").iterdir() if (d / "config.yaml").is_file())
    if not runs:
        fail(f"{study}: no runs in {study / 'runs'} yet; swarm reproduce --out {study} runs them")
    rows, left_out = [], []
    for run in runs:
        cfg = config_of(run)
        after, _ = latest_networks(run, cfg.agents)
        if after < cfg.episodes:
            left_out.append(f"{run.name} ({'no networks yet' if after < 0 else f'after {after} of {cfg.episodes}'})")
            continue
        played = measure(run, cfg, episodes, greedy, seed, cooperative)
        m = SEED_SUFFIX.search(run.name)
        configuration = run.name[: m.start()] if m else run.name
        rows.append({"run": run.name, "configuration": configuration, "seed": cfg.seed, "networks_after": played.after,
                     "episodes": episodes, "greedy": greedy, "evaluation_seed": seed,
                     **dict(zip(("team_return", "team_return_low", "team_return_high"), bounds(played.team))),
                     **dict(zip(("score", "score_low", "score_high"), bounds(played.team_score()))),
                     "cooperative_agents": " ".join(map(str, played.helpers)),
                     "cooperative_return": float(played.helpers_return().mean()),
                     **dict(zip(("cooperative_score", "cooperative_score_low", "cooperative_score_high"),
                                bounds(played.helpers_score())))})
    if not rows:
        fail(f"{study}: no run has finished yet ({len(left_out)} begun); evaluate one as it goes: swarm evaluate "
             f"{study / 'runs' / runs[0].name}")
    how = "acting greedily" if greedy else "sampling their policies"
    typer.echo(f"{study}: {len(rows)} finished {'run' if len(rows) == 1 else 'runs'} of {len(runs)}, each with its latest "
               f"networks on {episodes} fresh episodes ({how}, seed {seed})")
    width = max(len(r["run"]) for r in rows)
    typer.echo(f"{'run':<{width}}  {'team return':<26}  {'normalised score':<23}  cooperative agents' score")
    for r in rows:
        ret = interval_text(r["team_return"], r["team_return_low"], r["team_return_high"], 2)
        sc = interval_text(r["score"], r["score_low"], r["score_high"], 3)
        own = interval_text(r["cooperative_score"], r["cooperative_score_low"], r["cooperative_score_high"], 3)
        typer.echo(f"{r['run']:<{width}}  {ret:<26}  {sc:<23}  {own}")
    if left_out:
        typer.echo(f"left out, not finished: {', '.join(left_out)}")
    typer.echo("each configuration over its seeds: the mean of its runs' figures above (the cooperative agents' score, "
               "else their return), the 95 % interval over the seeds (Student t)")
    figures: dict[str, list[tuple[float, str]]] = {}  # configuration -> its runs' (figure, its name)
    for r in rows:
        figures.setdefault(r["configuration"], []).append(
            (r["cooperative_score"], "score") if r["cooperative_score"] != "" else (r["cooperative_return"], "return"))
    width = max(len(c) for c in figures)
    for configuration, values in figures.items():
        seeds = "seed" if len(values) == 1 else "seeds"
        text = interval(np.array([v for v, _ in values]), 3, "one seed")
        typer.echo(f"{configuration:<{width}}  {len(values)} {seeds:<5}  {values[0][1]} {text}")
    if table is not None:
        try:
            with open(table, "w", newline="") as f:
                writer = csv.DictWriter(f, CSV_COLUMNS)
                writer.writeheader()
                writer.writerows(rows)
        except OSError as exc:
            fail(f"--csv: cannot write {table} ({exc.strerror or exc})")
        typer.echo(f"wrote {table}")


def interval_text(mean, low, high, digits: int, one: str = "one value") -> str:
    """``mean [low, high]`` of :func:`bounds`' three; ``none`` for blanks."""
    if mean == "":
        return "none"
    if low == "":
        return f"{mean:.{digits}f} ({one}: no interval)"
    return f"{mean:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


@app.command(rich_help_panel=RUN_PANEL, cls=panelled())
def evaluate(
    run: Path = typer.Argument(..., help="a run directory, finished or running (a swarm run: it "
                                                            "checkpoints every agent's networks after each episode), "
                                                            "or a study's (swarm reproduce --out DIR): every finished "
                                                            "run of it, and each configuration over its seeds"),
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
    csv_file: Optional[Path] = typer.Option(None, "--csv", metavar="FILE", help="with a study's directory: also write "
                                                                                "one row per run to FILE (docs/files.md)"),
) -> None:
    """Play fresh episodes with a run's latest networks: the agents' returns and, where the world has yardsticks, the
    normalised score.

    Each figure comes with its 95 % interval over the episodes (Student t); a score is
    (R - R_random) / (R_best - R_random), random 0, best 1. Yardsticks: the grid with fixed episodes (random and
    optimum, exact per episode); at 25 steps with discrete actions and no env_options, vmas:simple_spread (3 or 5
    agents), mpe:simple_spread (3) and vmas: and mpe:simple_speaker_listener (random and a scripted oracle, recorded:
    experiments/store/yardsticks.csv). Writes nothing into the run.

    Given a study's directory, it evaluates every finished run of the study so (the same episodes for each), prints each
    configuration's mean over its seeds with the 95 % interval over the seeds, and with --csv keeps the table."""
    from consensus_swarm.environment.registry import names_of

    if episodes < 1:
        fail(f"--episodes: {episodes} episodes; play at least 1")
    if csv_file is not None and not is_study(run):
        fail(f"--csv: {run} is a run's directory; --csv keeps a study's table (swarm evaluate STUDY_DIR --csv FILE)")
    if is_study(run):
        if gif is not None:
            fail(f"--gif: {run} is a study's directory; draw one of its runs: swarm evaluate {run / 'runs' / 'NAME'} --gif F")
        evaluate_study(run, episodes, greedy, seed, cooperative, csv_file)
        return
    if not (run / "config.yaml").is_file():
        fail(f"{run}: not a run directory (no config.yaml); name a directory swarm run or swarm reproduce wrote")
    if gif is not None:
        if gif.suffix.lower() != ".gif":
            fail(f"--gif: {gif} is not a .gif file; name one ending in .gif")
        if gif.resolve().is_relative_to(run.resolve()):
            fail(f"--gif: {gif} is inside the run directory, which evaluate never writes into; write it elsewhere")
        try:
            import PIL  # noqa: F401  (matplotlib's GIF writer is pillow's)
        except ImportError:
            fail("--gif: needs pillow, which is not installed (pip install pillow)")
    cfg = config_of(run)
    played = measure(run, cfg, episodes, greedy, seed, cooperative)
    kinds, returns = played.kinds, played.returns
    if gif is not None:
        write_gif(cfg, gif, played.first, played.scenery, kinds, f"{run.resolve().name}: episode 1 of {episodes}")
    how = "acting greedily" if greedy else "sampling their policies"
    typer.echo(f"{run}: the networks after {played.after} of {cfg.episodes} episodes, {episodes} fresh episodes of "
               f"{cfg.env} ({how}, seed {seed})")
    names = names_of(cfg)  # (a world of unlike agents: their names too)
    typer.echo("agent  kind         return")
    for i, kind in enumerate(kinds):
        typer.echo(f"{i:<6} {kind:<12} {interval(returns[:, i], 2)}" + (f" ({names[i]})" if names else ""))
    typer.echo(f"team return {interval(played.team, 2)}")
    helpers = played.helpers
    if played.mixed:
        typer.echo(f"cooperative agents' return {interval(played.helpers_return(), 2)} (agents "
                   f"{', '.join(map(str, helpers))})")
    stick = played.yardstick()
    if stick is None:
        why = ("episodes that end at consensus: a random team's return is not known exactly" if cfg.env == "grid" else
               f"no yardsticks of {cfg.env} with {cfg.agents} agents, {cfg.steps} steps and these settings: swarm evaluate "
               "--help lists those there are")
        typer.echo(f"normalised score: none ({why})")
        return
    typer.echo(f"normalised score {interval(stick.score(played.team), 3)} (random 0, {stick.best_name} 1; {stick.source})")
    if played.mixed:
        typer.echo(f"cooperative agents' score {interval(played.helpers_score(), 3)}")
