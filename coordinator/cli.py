"""The ``swarm`` command line."""

from __future__ import annotations

import json
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Optional

import numpy as np
import typer

from protocol.config import ConfigError, RunConfig, build_config
from topologies import GENERATORS, TopologyError, dump, load_topology

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Consensus of networked actor-critic agents, with and without malicious agents.")
topology_app = typer.Typer(no_args_is_help=True, help="Inspect and generate communication graphs.")
app.add_typer(topology_app, name="topology")


def fail(message: str, code: int = 2) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


FLAGS = {
    "agents": "--agents",
    "episodes": "--episodes",
    "steps": "--steps",
    "reward": "--reward",
    "n_norm": "--n-norm",
    "topology": "--topology",
    "malicious": "--malicious",
    "seed": "--seed",
    "transport": "--transport",
    "learning.schedule": "--schedule",
    "grid_size": "--grid-size",
    "listen": "--listen",
    "timeout": "--timeout",
}


def default_out(cfg: RunConfig) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    mal = "malicious" if cfg.malicious else "cooperative"
    return Path("runs") / f"{cfg.reward}__{mal}__{cfg.learning.schedule}__seed{cfg.seed}__{stamp}"


@app.command()
def run(
    config: Optional[Path] = typer.Option(None, "--config", help="YAML run configuration; flags given here override it"),
    agents: Optional[int] = typer.Option(None, "--agents", help="number of agents N [default: 5]"),
    episodes: Optional[int] = typer.Option(None, "--episodes", help="episodes per run [default: 200]"),
    steps: Optional[int] = typer.Option(None, "--steps", help="maximum steps per episode [default: 1000]"),
    reward: Optional[str] = typer.Option(None, "--reward", help="manhattan | euclidean | n-norm | chebyshev | chebyshev-true | combined [default: manhattan]"),
    n_norm: Optional[float] = typer.Option(None, "--n-norm", help="n of the n-norm reward, n >= 3 [default: 5]"),
    topology: Optional[str] = typer.Option(None, "--topology", help="graph file, or a shipped graph name such as ring-5 [default: complete graph]"),
    malicious: Optional[list[int]] = typer.Option(None, "--malicious", help="0-based id of a malicious agent; repeatable"),
    schedule: Optional[str] = typer.Option(None, "--schedule", help="episode (reference code, default) | step (eqs. 1-6)"),
    seed: Optional[int] = typer.Option(None, "--seed", help="seed of all randomness: same seed, same numbers, on either transport [default: 0]"),
    grid_size: Optional[int] = typer.Option(None, "--grid-size", help="side of the grid [default: 6]"),
    out: Optional[Path] = typer.Option(None, "--out", help="run directory [default: runs/REWARD__MODE__SCHEDULE__seedS__TIME]"),
    save_trajectories: Optional[bool] = typer.Option(None, "--save-trajectories/--no-save-trajectories", help="also write trajectories.npz and trajectories.mat [default: off]"),
    transport: Optional[str] = typer.Option(None, "--transport", help="zenoh: a process per agent and one for the environment (default) | inproc: all in this process"),
    listen: Optional[str] = typer.Option(None, "--listen", help="zenoh hub endpoint the coordinator opens, e.g. tcp/127.0.0.1:7447 [default: a free loopback port]"),
    timeout: Optional[float] = typer.Option(None, "--timeout", help="seconds a swarm process waits for a message before the run stops naming who is late [default: 120]"),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="show the progress bar"),
) -> None:
    """Train N agents on the grid world and write the run directory."""
    overrides = {
        "agents": agents, "episodes": episodes, "steps": steps, "reward": reward, "n_norm": n_norm,
        "topology": topology, "malicious": malicious or None, "seed": seed, "grid_size": grid_size,
        "save_trajectories": save_trajectories, "transport": transport, "learning.schedule": schedule,
        "listen": listen, "timeout": timeout,
    }
    try:
        cfg = build_config(config, overrides, FLAGS)
        resolved = cfg.resolved()
    except (ConfigError, TopologyError) as exc:
        fail(str(exc))
    out = out or default_out(cfg)
    if out.exists() and not out.is_dir():
        fail(f"--out: {out} exists and is not a directory; choose another path")
    if (out / "episodes.csv").exists():
        fail(f"--out: {out} already holds a run (episodes.csv); choose a new directory so no results are overwritten")
    code = execute(resolved, out, progress)
    raise typer.Exit(code)


def execute(cfg: RunConfig, out: Path, show_progress: bool) -> int:
    """Run ``cfg`` on its transport, writing ``out``; returns the exit code (130 when interrupted)."""
    from coordinator.outputs import RunWriter
    from coordinator.progress import episode_progress

    if cfg.transport == "inproc":
        from coordinator.inproc import InProcessRunner

        runner = InProcessRunner(cfg)
    else:
        from coordinator.swarm import SwarmRunner

        runner = SwarmRunner(cfg, out)
    start = time.perf_counter()
    with RunWriter(out, cfg.to_yaml(), n_agents=cfg.agents, max_steps=cfg.steps,
                   save_trajectories=cfg.save_trajectories) as writer, episode_progress(show_progress) as bar:
        task = bar.add_task("training", total=cfg.episodes, team="-")

        def on_episode(rows, trajectory):
            writer.episode(rows, trajectory)
            team = float(np.mean([r["reward"] for r in rows]))
            bar.update(task, advance=1, team=f"{team:.2f}")

        try:
            runner.run(on_episode)
        except KeyboardInterrupt:
            summary = writer.finish(time.perf_counter() - start)
            typer.echo(f"interrupted after {summary['episodes']} episodes; results so far in {out}", err=True)
            return 130
        except Exception as exc:
            from coordinator.swarm import SwarmError

            if not isinstance(exc, SwarmError):
                raise
            if writer.rows:
                writer.finish(time.perf_counter() - start)
            typer.echo(f"error: {exc}", err=True)
            return 1
        summary = writer.finish(time.perf_counter() - start)
    typer.echo(
        f"team reward {summary['team']['mean_reward']:.2f} (normalised {summary['team']['mean_normalized_reward']:.4f}) "
        f"over {summary['episodes']} episodes in {summary['wall_time_seconds']:.1f} s -> {out}"
    )
    return 0


def _child_config(run_dir: Path) -> RunConfig:
    from protocol.config import RunConfig, load_config_file

    return RunConfig.model_validate(load_config_file(run_dir / "config.yaml"))


def _child_main(role: str, body) -> None:
    """Run a child's body; report a failure to the coordinator in one line and exit non-zero."""
    import logging

    logging.basicConfig(level=logging.INFO, format=f"%(asctime)s {role} %(levelname)s %(message)s")
    try:
        body()
    except KeyboardInterrupt:
        raise typer.Exit(130)
    except Exception as exc:
        from protocol.bus import RunStopped

        if isinstance(exc, RunStopped):
            logging.getLogger("swarm").info("%s", exc)
            raise typer.Exit(3)
        logging.getLogger("swarm").exception("%s failed", role)
        raise typer.Exit(1)


@app.command("agent", hidden=True)
def agent_cmd(
    agent_id: int = typer.Option(..., "--id", help="0-based agent id"),
    run_dir: Path = typer.Option(..., "--run-dir"),
    run_id: str = typer.Option(..., "--run-id"),
    hub: str = typer.Option(..., "--hub"),
) -> None:
    """One agent process of a swarm (started by `swarm run`)."""
    from agent.process import serve

    _child_main(f"agent/{agent_id}", lambda: serve(_child_config(run_dir), agent_id, run_dir, run_id, hub))


@app.command("env", hidden=True)
def env_cmd(
    run_dir: Path = typer.Option(..., "--run-dir"),
    run_id: str = typer.Option(..., "--run-id"),
    hub: str = typer.Option(..., "--hub"),
) -> None:
    """The environment process of a swarm (started by `swarm run`)."""
    from environment.process import serve

    _child_main("env", lambda: serve(_child_config(run_dir), run_dir, run_id, hub))


@topology_app.command("show")
def topology_show(
    file: str = typer.Argument(..., help="graph file, or a shipped graph name such as ring-5"),
    as_json: bool = typer.Option(False, "--json", help="print a JSON object (weights as a list of rows)"),
) -> None:
    """Print a graph: its edges, each agent's degree and the Metropolis weight matrix (eq. 7)."""
    try:
        topo = load_topology(file)
    except TopologyError as exc:
        fail(str(exc))
    w = topo.weights
    if as_json:
        typer.echo(json.dumps({
            "name": topo.name, "source": topo.source, "agents": topo.n_agents,
            "edges": [list(e) for e in topo.edges], "degrees": topo.degrees.tolist(), "weights": w.tolist(),
        }, indent=2))
        return
    typer.echo(f"{topo.name}: {topo.n_agents} agents, {len(topo.edges)} edges ({topo.source})")
    typer.echo("edges: " + " ".join(f"{i}-{j}" for i, j in topo.edges))
    typer.echo("degree: " + " ".join(f"{i}:{d}" for i, d in enumerate(topo.degrees)))
    typer.echo("Metropolis weights (row i: the weights agent i applies):")
    width = max(len(f"{x:.4f}") for x in w.flat)
    typer.echo("      " + " ".join(f"{j:>{width}}" for j in range(topo.n_agents)))
    for i, row in enumerate(w):
        typer.echo(f"{i:>5} " + " ".join(f"{x:>{width}.4f}" for x in row))


@topology_app.command("generate")
def topology_generate(
    kind: str = typer.Argument(..., help=f"one of {', '.join(GENERATORS)}"),
    agents: int = typer.Option(..., "--agents", min=2, help="number of agents"),
    p: float = typer.Option(0.3, "--p", min=0.0, max=1.0, help="random: probability of each extra edge"),
    seed: int = typer.Option(0, "--seed", help="random: seed"),
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="write here instead of standard output"),
) -> None:
    """Write a graph file: complete, ring, star, line or random (spanning tree plus random edges)."""
    if kind not in GENERATORS:
        fail(f"KIND: unknown graph kind {kind!r}; choose one of {', '.join(GENERATORS)}")
    gen = GENERATORS[kind]
    topo = gen(agents, p=p, seed=seed) if kind == "random" else gen(agents)
    text = dump(topo, f"{kind} graph of {agents} agents" + (f" (p={p}, seed={seed})" if kind == "random" else ""))
    if output:
        output.write_text(text)
    else:
        sys.stdout.write(text)


def _is_usage_error(exc: BaseException) -> bool:
    # click's UsageError family, whether click is its own package or vendored inside typer
    return any(cls.__name__ == "UsageError" for cls in type(exc).__mro__)


def main() -> None:
    """Entry point of the ``swarm`` script: usage errors become one ``error:`` line too."""
    try:
        code = app(standalone_mode=False, prog_name="swarm")
    except typer.Abort:
        typer.echo("error: aborted", err=True)
        sys.exit(130)
    except Exception as exc:
        if not _is_usage_error(exc):
            raise
        if not exc.format_message():  # no arguments: the help was shown
            sys.exit(0)
        ctx = getattr(exc, "ctx", None)
        hint = f" (see 'swarm {ctx.command_path.split(' ', 1)[-1]} --help')" if ctx is not None and " " in ctx.command_path else ""
        typer.echo(f"error: {exc.format_message()}{hint}", err=True)
        sys.exit(2)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
