"""``swarm run`` and ``swarm resume``: a run on either transport, into its run directory."""

from __future__ import annotations

import json
import os
from datetime import datetime
from pathlib import Path
from typing import Optional

import numpy as np
import typer

from consensus_swarm.agent.learners import LEARNERS
from consensus_swarm.config import ConfigError, RunConfig, build_config, load_config_file
from consensus_swarm.config.deployment import Deployment, build
from consensus_swarm.environment.registry import measures_of, names_of
from consensus_swarm.runtime.files import DirectoryLocked, lock_directory
from consensus_swarm.swarm.app import LIVE_PANEL, RUN_PANEL, app, fail
from consensus_swarm.swarm.helpformat import panelled
from consensus_swarm.swarm.options import command, flag_names, model_flags, out_path
from consensus_swarm.topologies import TopologyError

# The help panels of swarm run, and the panel of every configuration field's option (a nested
# model's name, a learner's section, covers its fields; a more specific path wins).
WORLD, LEARNER, DEFENCE, ADVERSARY = "World", "Learner", "Consensus and defence", "Adversary"
SCHEDULE, OUTPUT, PROCESSES = "Schedule and rollout", "Run and output", "Processes and hosts"
RUN_PANELS = {
    **dict.fromkeys(("env", "continuous_actions", "agents", "grid_size", "reward", "n_norm", "episode_end"), WORLD),
    **dict.fromkeys(("learner", "agent_index", *(k.section for k in LEARNERS.values() if k.section)), LEARNER),
    **dict.fromkeys(("share", "topology", "aggregator", "trim", "clip", "detect", "detect_threshold", "detect_rounds", "isolate",
                     "round_timeout", "param_limit"), DEFENCE),
    **dict.fromkeys(("malicious", "adversary_targets", "adversary_consensus", "byzantine_scale", "byzantine_noise",
                     "faulty_params"), ADVERSARY),
    **dict.fromkeys(("episodes", "steps", "worlds", "learning.schedule", "rollout"), SCHEDULE),
    **dict.fromkeys(("seed", "arithmetic", "save_trajectories"), OUTPUT),
    **dict.fromkeys(("transport", "listen", "timeout", "liveness", "hang_timeout"), PROCESSES),
}
# A learner's own section but the paper's (learning, whose flags are bare: --hidden) names its flags
# after it: --ppo-hidden beside --hidden.
SECTION_RENAMES = {f"{k.section}.{name}": f"--{k.section}-{name}".replace("_", "-") for k in LEARNERS.values()
                   if k.section not in (None, "learning") for name in k.settings.model_fields}
RUN_FLAGS = model_flags(RunConfig, rename={"learning.schedule": "--schedule", **SECTION_RENAMES},
                        exclude={"changes", "env_options", "learner_options"},
                        defaults={"liveness": "5, or N/4 for more than 20 agents"}, panels=RUN_PANELS)
DEPLOY_FLAGS = model_flags(Deployment, panels={"": PROCESSES})
METAVARS = {
    "env": "grid|mpe:NAME|vmas:NAME|MODULE:FACTORY",
    "learner": "|".join([*LEARNERS, "MODULE:FACTORY"]),
    "malicious": "ID|NAME[:KIND]",
    "adversary_targets": "CELL",
    "topology": "FILE|NAME",
    "faulty_params": "FILE",
    "share": "NETWORKS",
    "secret_file": "FILE",
    "zenoh_config": "FILE",
    "listen": "ENDPOINT",
    "connect": "ENDPOINT",
}


def default_out(cfg: RunConfig) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    mode = "-".join(dict.fromkeys(cfg.malicious_kinds().values())) or "cooperative"
    world = cfg.reward if cfg.env == "grid" else cfg.env.replace(":", "-")
    schedule = cfg.learner_kind().run_label(cfg)
    return Path("runs") / f"{world}__{mode}__{schedule}__seed{cfg.seed}__{stamp}"


def new_run_directory(cfg: RunConfig, out: Path | None) -> Path:
    """Where a new run of ``cfg`` writes: ``out``, else :func:`default_out`; refused if it holds a run."""
    if out is not None and not str(out).strip():
        fail("--out: an empty path; name a directory")
    out = Path(out) if out is not None else default_out(cfg)
    if out.exists() and not out.is_dir():
        fail(f"--out: {out} exists and is not a directory; choose another path")
    if (out / "episodes.csv").exists():
        fail(f"--out: {out} already holds a run (episodes.csv); choose a new directory so no results are overwritten")
    return out


@app.command(rich_help_panel=RUN_PANEL, cls=panelled(WORLD, LEARNER, ADVERSARY, DEFENCE, SCHEDULE, OUTPUT, PROCESSES))
@command(RUN_FLAGS + DEPLOY_FLAGS, METAVARS)
def run(
    given: dict,
    config: Optional[Path] = typer.Option(
        None, "--config", help="YAML run configuration (fields as in config.yaml); the options given here override it",
        rich_help_panel=OUTPUT,
    ),
    out: Optional[Path] = typer.Option(
        None,
        "--out",
        parser=out_path,
        help="run directory, refused if it holds a run (default: runs/WORLD__MODE__SCHEDULE__seedS__TIME, WORLD the "
             "grid's reward or the env)",
        rich_help_panel=OUTPUT,
    ),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="show the progress bar", rich_help_panel=OUTPUT),
    tensorboard: Optional[Path] = typer.Option(
        None,
        "--tensorboard",
        metavar="DIR",
        help="also write TensorBoard event files into DIR/<run directory name> (needs the tensorboard extra)",
        rich_help_panel=OUTPUT,
    ),
    web: bool = typer.Option(
        False,
        "--web",
        help="also serve the run's live page (swarm web, as a process of its own; its URL is printed; the web extra)",
        rich_help_panel=OUTPUT,
    ),
) -> None:
    """Train N agents on a world (the paper's grid, an MPE or VMAS scenario, or a PettingZoo env of your own) and write
    the run directory."""
    deploy_fields = {f.path for f in DEPLOY_FLAGS}
    overrides = {k: v for k, v in given.items() if k not in deploy_fields}
    try:
        cfg = build_config(config, overrides, flag_names(RUN_FLAGS))
        resolved = cfg.resolved()
    except (ConfigError, TopologyError) as exc:
        fail(str(exc))
    if (warning := resolved.trim_warning()) is not None:
        typer.echo(f"warning: {warning}", err=True)
    out = new_run_directory(cfg, out)
    deploying = {k: v for k, v in given.items() if k in deploy_fields}
    deployment = None
    if resolved.transport == "zenoh":
        try:
            deployment = build(Deployment, deploying, flag_names(DEPLOY_FLAGS))
        except ConfigError as exc:
            fail(str(exc))
        if deployment.connect is not None and resolved.listen is not None:
            fail("--listen and --connect exclude each other: the hub is either this process or a router")
    elif deploying:
        fail(f"{', '.join(flag_names(DEPLOY_FLAGS)[k] for k in deploying)}: only for --transport zenoh")
    raise typer.Exit(execute(resolved, out, progress, deployment=deployment, tensorboard=tensorboard, web=web))


def execute(cfg: RunConfig, out: Path, show_progress: bool, *, resume: bool = False, deployment=None,
            tensorboard: Path | None = None, web: bool = False) -> int:
    """Run ``cfg`` on its transport, writing ``out``; returns the exit code (130 when interrupted).

    With ``resume`` a swarm run interrupted by the loss of its coordinator goes on from its last
    checkpoint."""
    from consensus_swarm.runtime.arithmetic import in_force

    if cfg.arithmetic != in_force():  # (the entry point pins it before torch is imported: only a library caller gets here)
        fail(f"arithmetic: this process computes with the {in_force()} arithmetic, the run asks for {cfg.arithmetic}; "
             f"start it with the swarm command (which pins it) or set SWARM_ARITHMETIC={cfg.arithmetic} before torch is imported")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        fail(f"--out: cannot create {out} ({exc.strerror})")
    try:
        lock = lock_directory(out)  # a second coordinator on the run is refused while this one runs
    except DirectoryLocked as exc:
        fail(str(exc))
    except OSError as exc:
        fail(f"--out: cannot write {out} ({exc.strerror})")
    try:
        return _execute_locked(cfg, out, show_progress, resume=resume, deployment=deployment, tensorboard=tensorboard, web=web)
    finally:
        os.close(lock)


def _execute_locked(cfg: RunConfig, out: Path, show_progress: bool, *, resume: bool, deployment,
                    tensorboard: Path | None, web: bool = False) -> int:
    from consensus_swarm.swarm.web import start_page, stop_page

    pages: list = []  # swarm run --web: the page's process, stopped when the run ends however it ends
    try:
        return _execute_writing(cfg, out, show_progress, resume=resume, deployment=deployment, tensorboard=tensorboard,
                                start=(lambda: start_page(out)) if web else None, pages=pages)
    finally:
        for page in pages:
            stop_page(page)


def _execute_writing(cfg: RunConfig, out: Path, show_progress: bool, *, resume: bool, deployment,
                     tensorboard: Path | None, start, pages: list) -> int:
    from consensus_swarm.coordinator.children import SwarmError
    from consensus_swarm.coordinator.outputs import RunWriter, TornFile
    from consensus_swarm.coordinator.progress import episode_progress
    from consensus_swarm.coordinator.tensorboard import TensorBoardError, TensorBoardLog

    try:
        board = TensorBoardLog(tensorboard, out.resolve().name) if tensorboard is not None else None
    except TensorBoardError as exc:
        fail(str(exc))
    try:
        if cfg.transport == "inproc":
            from consensus_swarm.coordinator.inproc import InProcessRunner

            runner = InProcessRunner(cfg)
        else:
            from consensus_swarm.coordinator.swarm import SwarmRunner

            runner = SwarmRunner(cfg, out, resume=resume, deployment=deployment)
    except SwarmError as exc:
        fail(str(exc))
    first = runner.first_episode
    try:
        writer = RunWriter(out, cfg.to_yaml(), n_agents=cfg.agents, max_steps=cfg.steps,
                           save_trajectories=cfg.save_trajectories, resume_at=first if resume else None,
                           measures=measures_of(cfg), names=names_of(cfg))
    except TornFile as exc:
        fail(str(exc))
    if start is not None:  # swarm run --web: the page, once config.yaml is there
        pages.append(start())
    with writer, episode_progress(show_progress) as bar:
        task = bar.add_task("training", total=cfg.episodes, completed=first, team="-")

        def on_episode(result):
            writer.episode(result)
            if board is not None:
                board.episode(result)
            team = float(np.mean([r["reward"] for r in result.rows]))
            bar.update(task, advance=1, team=f"{team:.2f}")

        try:
            runner.run(on_episode)
        except KeyboardInterrupt:
            summary = writer.finish(runner.elapsed(), complete=False)
            typer.echo(f"interrupted after {summary['episodes']} episodes; results so far in {out}", err=True)
            return 130
        except (SwarmError, OSError) as exc:
            if isinstance(exc, OSError):  # the in-process runner writing on a full disk
                exc = f"cannot write {exc.filename or out}: {exc.strerror or exc}"
            try:
                if writer.rows:
                    writer.finish(runner.elapsed(), complete=False)
            except OSError:
                pass
            typer.echo(f"error: {exc}", err=True)
            return 1
        finally:
            if board is not None:
                board.close()
        try:
            summary = writer.finish(runner.elapsed())
        except OSError as exc:
            typer.echo(f"error: cannot write {exc.filename or out}: {exc.strerror or exc}", err=True)
            return 1
    # the paper's eq. (35) normalisation is the grid's (its Tables III/IV); elsewhere it would read as a score
    paper = f" (the paper's normalised reward {summary['team']['mean_normalized_reward']:.4f})" if cfg.env == "grid" else ""
    typer.echo(f"team reward {summary['team']['mean_reward']:.2f}{paper} over {summary['episodes']} episodes in "
               f"{summary['wall_time_seconds']:.1f} s -> {out}")
    return 0


def run_config(run_dir: Path) -> RunConfig:
    """The resolved configuration a run directory holds."""
    return RunConfig.model_validate(load_config_file(run_dir / "config.yaml"))


@app.command(rich_help_panel=LIVE_PANEL)
def resume(
    run_dir: Path = typer.Argument(..., help="directory of a swarm run whose coordinator was killed"),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="show the progress bar"),
    web: bool = typer.Option(False, "--web", help="also serve the run's live page (as swarm run --web)"),
) -> None:
    """Continue a swarm run from its last completed episode (after its coordinator died)."""
    from consensus_swarm.coordinator.client import ControlError, coordinator_alive, run_info

    try:
        info = run_info(run_dir)
    except ControlError as exc:
        fail(str(exc).replace("--run ", ""))
    if coordinator_alive(info):
        fail(f"{run_dir}: the run is still going (coordinator pid {info['coordinator_pid']}); nothing to resume")
    try:
        cfg = run_config(run_dir)
    except (ConfigError, ValueError) as exc:
        where = str(run_dir / "config.yaml")
        fail(str(exc) if str(exc).startswith(where) else f"{where}: {exc}")
    if (run_dir / "summary.json").exists():
        summary = json.loads((run_dir / "summary.json").read_text())
        if summary.get("episodes") == cfg.episodes:
            fail(f"{run_dir}: the run is complete ({cfg.episodes} episodes); nothing to resume")
    remote = not info.get("embedded_hub", True)
    try:
        deployment = build(Deployment, {
            "connect": info["hub"] if remote else None, "spawn": info.get("spawn", "all"),
            "run_id": info["run_id"] if remote else None, "secret_file": info.get("secret_file"),
            "zenoh_config": info.get("zenoh_config"), "join_timeout": info.get("join_timeout", 120.0),
            "fork_server": info.get("fork_server", True), "links": info.get("links", "auto"),
        }, {})
    except (ConfigError, KeyError) as exc:
        fail(f"{run_dir / 'run.json'}: {exc}")
    raise typer.Exit(execute(cfg, run_dir, progress, resume=True, deployment=deployment, web=web))
