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
    "episode_end": "--episode-end",
    "seed": "--seed",
    "transport": "--transport",
    "learning.schedule": "--schedule",
    "grid_size": "--grid-size",
    "listen": "--listen",
    "timeout": "--timeout",
    "liveness": "--liveness",
}


def default_out(cfg: RunConfig) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    mode = "-".join(dict.fromkeys(cfg.malicious_kinds().values())) or "cooperative"
    return Path("runs") / f"{cfg.reward}__{mode}__{cfg.learning.schedule}__seed{cfg.seed}__{stamp}"


@app.command()
def run(
    config: Optional[Path] = typer.Option(None, "--config", help="YAML run configuration; flags given here override it"),
    agents: Optional[int] = typer.Option(None, "--agents", help="number of agents N (default: 5)"),
    episodes: Optional[int] = typer.Option(None, "--episodes", help="episodes per run (default: 200)"),
    steps: Optional[int] = typer.Option(None, "--steps", help="steps per episode (default: 1000; the most, with --episode-end consensus)"),
    episode_end: Optional[str] = typer.Option(None, "--episode-end", help="fixed: every episode runs --steps steps, as the paper's (default) | consensus: it ends once every agent is on the consensus cell"),
    reward: Optional[str] = typer.Option(None, "--reward", help="manhattan | euclidean | n-norm | chebyshev | chebyshev-true | combined (default: manhattan)"),
    n_norm: Optional[float] = typer.Option(None, "--n-norm", help="n of the n-norm reward, n >= 3 (default: 5)"),
    topology: Optional[str] = typer.Option(None, "--topology", help="graph file, or a shipped graph name such as ring-5 (default: complete graph)"),
    malicious: Optional[list[str]] = typer.Option(None, "--malicious", metavar="ID[:KIND]", help="a malicious agent as ID or ID:KIND (0-based id; KIND greedy (default), adversarial, strategic, faulty or byzantine); repeatable"),
    schedule: Optional[str] = typer.Option(None, "--schedule", help="episode (reference code, default) | step (eqs. 1-6)"),
    seed: Optional[int] = typer.Option(None, "--seed", help="seed of all randomness: same seed, same numbers, on either transport (default: 0)"),
    grid_size: Optional[int] = typer.Option(None, "--grid-size", help="side of the grid (default: 6)"),
    out: Optional[Path] = typer.Option(None, "--out", help="run directory (default: runs/REWARD__MODE__SCHEDULE__seedS__TIME)"),
    save_trajectories: Optional[bool] = typer.Option(None, "--save-trajectories/--no-save-trajectories", help="also write trajectories.npz and trajectories.mat (default: off)"),
    transport: Optional[str] = typer.Option(None, "--transport", help="zenoh: a process per agent and one for the environment (default) | inproc: all in this process"),
    listen: Optional[str] = typer.Option(None, "--listen", help="zenoh hub endpoint the coordinator opens, e.g. tcp/127.0.0.1:7447 (default: a free loopback port)"),
    timeout: Optional[float] = typer.Option(None, "--timeout", help="seconds a swarm process waits for a message before the run stops naming who is late (default: 120)"),
    liveness: Optional[float] = typer.Option(None, "--liveness", help="seconds of silence after which a (frozen) swarm process is restarted (default: 5)"),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="show the progress bar"),
    connect: Optional[str] = typer.Option(None, "--connect", help="zenoh: meet at this router (`swarm router` or zenohd), e.g. tcp/10.0.0.1:7447, instead of hosting the hub"),
    spawn: str = typer.Option("all", "--spawn", help="zenoh: which processes this command starts: all | env | none; the others join from other hosts (needs --connect)"),
    run_id: Optional[str] = typer.Option(None, "--run-id", help="zenoh: the run's name on the bus, which remote processes join with --run (default: random)"),
    secret_file: Optional[Path] = typer.Option(None, "--secret-file", help="zenoh: the run's secret, mode 0600; made if missing (default: OUT/secret). Copy it to hosts that join"),
    zenoh_config: Optional[Path] = typer.Option(None, "--zenoh-config", help="zenoh: a Zenoh JSON5 config file under every session of the run (TLS, user/password; see deploy/zenoh)"),
    join_timeout: float = typer.Option(120.0, "--join-timeout", help="zenoh: seconds to wait for processes started elsewhere to join"),
) -> None:
    """Train N agents on the grid world and write the run directory."""
    overrides = {
        "agents": agents, "episodes": episodes, "steps": steps, "episode_end": episode_end, "reward": reward, "n_norm": n_norm,
        "topology": topology, "malicious": malicious or None, "seed": seed, "grid_size": grid_size,
        "save_trajectories": save_trajectories, "transport": transport, "learning.schedule": schedule,
        "listen": listen, "timeout": timeout, "liveness": liveness,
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
    deployment = None
    if resolved.transport == "zenoh":
        from coordinator.swarm import Deployment

        deployment = Deployment(connect=connect, spawn=spawn, run_id=run_id, secret_file=secret_file,
                                zenoh_config=zenoh_config, join_timeout=join_timeout)
    elif connect or spawn != "all" or run_id or secret_file or zenoh_config:
        fail("--connect, --spawn, --run-id, --secret-file and --zenoh-config need --transport zenoh")
    code = execute(resolved, out, progress, deployment=deployment)
    raise typer.Exit(code)


def execute(cfg: RunConfig, out: Path, show_progress: bool, *, resume: bool = False, deployment=None) -> int:
    """Run ``cfg`` on its transport, writing ``out``; returns the exit code (130 when interrupted).

    With ``resume`` a swarm run interrupted by the loss of its coordinator goes on from its last
    checkpoint."""
    from coordinator.outputs import RunWriter
    from coordinator.progress import episode_progress
    from coordinator.swarm import SwarmError

    try:
        if cfg.transport == "inproc":
            from coordinator.inproc import InProcessRunner

            runner = InProcessRunner(cfg)
        else:
            from coordinator.swarm import SwarmRunner

            runner = SwarmRunner(cfg, out, resume=resume, deployment=deployment)
    except SwarmError as exc:
        fail(str(exc))
    first = runner.first_episode
    with RunWriter(out, cfg.to_yaml(), n_agents=cfg.agents, max_steps=cfg.steps, save_trajectories=cfg.save_trajectories,
                   resume_at=first if resume else None) as writer, episode_progress(show_progress) as bar:
        task = bar.add_task("training", total=cfg.episodes, completed=first, team="-")

        def on_episode(result):
            writer.episode(result)
            team = float(np.mean([r["reward"] for r in result.rows]))
            bar.update(task, advance=1, team=f"{team:.2f}")

        try:
            runner.run(on_episode)
        except KeyboardInterrupt:
            summary = writer.finish(runner.elapsed(), complete=False)
            typer.echo(f"interrupted after {summary['episodes']} episodes; results so far in {out}", err=True)
            return 130
        except SwarmError as exc:
            if writer.rows:
                writer.finish(runner.elapsed(), complete=False)
            typer.echo(f"error: {exc}", err=True)
            return 1
        summary = writer.finish(runner.elapsed())
    typer.echo(
        f"team reward {summary['team']['mean_reward']:.2f} (normalised {summary['team']['mean_normalized_reward']:.4f}) "
        f"over {summary['episodes']} episodes in {summary['wall_time_seconds']:.1f} s -> {out}"
    )
    return 0


@app.command()
def resume(
    run_dir: Path = typer.Argument(..., help="directory of a swarm run whose coordinator was killed"),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="show the progress bar"),
) -> None:
    """Continue a swarm run from its last completed episode (after its coordinator died)."""
    from coordinator.control import ControlError, coordinator_alive, run_info

    try:
        info = run_info(run_dir)
    except ControlError as exc:
        fail(str(exc).replace("--run ", ""))
    if coordinator_alive(int(info["coordinator_pid"])):
        fail(f"{run_dir}: the run is still going (coordinator pid {info['coordinator_pid']}); nothing to resume")
    try:
        cfg = run_config(run_dir)
    except (ConfigError, ValueError) as exc:
        fail(f"{run_dir / 'config.yaml'}: {exc}")
    if (run_dir / "summary.json").exists():
        summary = json.loads((run_dir / "summary.json").read_text())
        if summary.get("episodes") == cfg.episodes:
            fail(f"{run_dir}: the run is complete ({cfg.episodes} episodes); nothing to resume")
    from coordinator.swarm import Deployment

    remote = not info.get("embedded_hub", True)
    deployment = Deployment(
        connect=info["hub"] if remote else None, spawn=info.get("spawn", "all"),
        run_id=info["run_id"] if remote else None, secret_file=info.get("secret_file"),
        zenoh_config=info.get("zenoh_config"), join_timeout=info.get("join_timeout", 120.0),
    )
    raise typer.Exit(execute(cfg, run_dir, progress, resume=True, deployment=deployment))


def _control(run_dir: Path, command) -> dict:
    from coordinator.control import ControlError, send

    try:
        return send(run_dir, command)
    except ControlError as exc:
        fail(str(exc))


@app.command()
def inject(
    run: Path = typer.Option(..., "--run", help="run directory of a running swarm"),
    agent_id: int = typer.Option(..., "--agent", help="0-based id of the agent"),
    behaviour: str = typer.Option(..., "--behaviour", help="cooperative, or an adversary kind: greedy (alias malicious), adversarial, strategic, faulty, byzantine"),
    at_episode: Optional[int] = typer.Option(None, "--at-episode", help="first episode under the change (default: the next one)"),
) -> None:
    """Switch an agent of a running swarm to an adversary kind (or back) at an episode boundary."""
    from agent.behaviours import canonical
    from coordinator.swarm import requester
    from protocol.messages import Command

    try:
        behaviour = canonical(behaviour)
    except ValueError as exc:
        fail(f"--behaviour: {exc}")
    data = _control(run, Command(op="inject", agent=agent_id, behaviour=behaviour, at_episode=at_episode, requester=requester()))
    round_ = "its first consensus round" if data["round"] is None else f"consensus round {data['round']}"
    typer.echo(f"agent {agent_id} becomes {behaviour} at episode {data['episode']} ({round_})")


@app.command()
def status(
    run: Path = typer.Option(..., "--run", help="run directory of a running swarm"),
    as_json: bool = typer.Option(False, "--json", help="print the status as JSON"),
    watch: Optional[float] = typer.Option(None, "--watch", min=0.2, help="refresh every SECONDS until the run ends"),
) -> None:
    """A live view of a running swarm: episode, team reward, each agent's behaviour and health, the graph."""
    from protocol.messages import Command

    if watch is None:
        data = _control(run, Command(op="status"))
        typer.echo(json.dumps(data, indent=2) if as_json else status_text(data))
        return
    from coordinator.control import ControlError, send
    from rich.console import Console
    from rich.live import Live
    from rich.text import Text

    console = Console()
    text = status_text(_control(run, Command(op="status")))
    if not console.is_terminal:  # a log or a pipe: one block per refresh
        while True:
            typer.echo(text + "\n")
            time.sleep(watch)
            try:
                text = status_text(send(run, Command(op="status")))
            except ControlError as exc:  # the run ended (or went away) while we watched
                typer.echo(str(exc))
                return
    with Live(Text(text), console=console, auto_refresh=False) as live:
        while True:
            time.sleep(watch)
            try:
                data = send(run, Command(op="status"))
            except ControlError as exc:
                live.update(Text(str(exc)), refresh=True)
                return
            live.update(Text(status_text(data)), refresh=True)


def status_text(data: dict) -> str:
    """``swarm status`` as lines of text."""
    team = "-" if data["team_reward"] is None else f"{data['team_reward']:.2f}"
    topo = data["topology"]
    lines = [
        f"run {data['run_id']}: playing episode {data['episode']} ({data['completed']}/{data['episodes']} done), "
        f"consensus round {data['round']}, last team reward {team}, {data['elapsed_seconds']:.0f} s, epoch {data['epoch']}",
        f"topology {topo['name']} (version {topo['version']}): " + " ".join(f"{i}-{j}" for i, j in topo["edges"]),
    ]
    for role, proc in data["processes"].items():
        health = "ok" if proc["running"] and proc["alive_on_bus"] else ("starting" if proc["running"] else "down")
        what = data["behaviours"][int(role.split("/")[1])] if role.startswith("agent/") else ""
        where = "" if proc.get("local", True) else f"  on {proc.get('host') or '?'}"
        lines.append(f"  {role:10s} pid {proc['pid'] if proc['pid'] is not None else '-':>7}  {health:8s} {what:12s} "
                     f"restarts {proc['restarts']}{where}")
    lines += [f"  pending: {change}" for change in data["pending"]]
    for role, counts in data.get("rejected", {}).items():
        lines.append(f"  rejected by {role}: " + ", ".join(f"{n} {reason}" for reason, n in sorted(counts.items())))
    return "\n".join(lines)


def run_config(run_dir: Path) -> RunConfig:
    """The resolved configuration a run directory holds."""
    from protocol.config import load_config_file

    return RunConfig.model_validate(load_config_file(run_dir / "config.yaml"))


def _child_main(role: str, body) -> None:
    """Run a child's body; log a failure in its log file and exit non-zero. A process that cannot
    join its run (no router, no coordinator, refused) says why in one ``error:`` line."""
    import logging

    from protocol.bus import BusTimeout, JoinRefused, RunStopped

    logging.basicConfig(level=logging.INFO, format=f"%(asctime)s {role} %(levelname)s %(message)s")
    try:
        body()
    except KeyboardInterrupt:
        raise typer.Exit(130)
    except (JoinRefused, BusTimeout) as exc:
        fail(str(exc), code=1)
    except RunStopped as exc:
        logging.getLogger("swarm").info("%s", exc)
        raise typer.Exit(3)
    except Exception:
        logging.getLogger("swarm").exception("%s failed", role)
        raise typer.Exit(1)


CHILD_OPTIONS = dict(
    connect=typer.Option(..., "--connect", help="the run's router (or the coordinator's hub), e.g. tcp/10.0.0.1:7447"),
    run_id=typer.Option(..., "--run", help="the run id to join (swarm run --run-id, or run.json)"),
    secret_file=typer.Option(..., "--secret-file", help="the run's secret (a copy of the coordinator's, mode 0600)"),
    state_dir=typer.Option(None, "--state-dir", help="where this process keeps its checkpoints, stats and log (default: ./swarm-state/RUN)"),
    zenoh_config=typer.Option(None, "--zenoh-config", help="a Zenoh JSON5 config file for the session (TLS, user/password)"),
    join_timeout=typer.Option(300.0, "--join-timeout", help="seconds to wait for the router and the coordinator"),
    embedded_hub=typer.Option(False, "--embedded-hub", hidden=True, help="--connect is the coordinator's own hub (a local run)"),
)


def _child(role: str, connect: str, run_id: str, secret_file: Path, state_dir: Optional[Path], zenoh_config: Optional[Path],
           embedded_hub: bool, join_timeout: float, serve) -> None:
    """Check a child's options, then run it: ``serve(access, state_dir, join_timeout)``."""
    from coordinator.swarm import SwarmError, check_meeting
    from protocol.auth import SecretError, load_secret
    from protocol.bus import BusAccess

    try:
        check_meeting(connect, run_id, "--run", zenoh_config, join_timeout)
        secret = load_secret(secret_file)
    except (SwarmError, SecretError) as exc:
        fail(str(exc))
    state_dir = Path(state_dir or Path("swarm-state") / run_id)
    state_dir.mkdir(parents=True, exist_ok=True)
    access = BusAccess(run_id, secret, connect, embedded=embedded_hub, base=zenoh_config.absolute() if zenoh_config else None)
    _child_main(role, lambda: serve(access, state_dir, join_timeout))


@app.command("agent")
def agent_cmd(
    agent_id: int = typer.Option(..., "--id", help="0-based agent id"),
    connect: str = CHILD_OPTIONS["connect"],
    run_id: str = CHILD_OPTIONS["run_id"],
    secret_file: Path = CHILD_OPTIONS["secret_file"],
    state_dir: Optional[Path] = CHILD_OPTIONS["state_dir"],
    zenoh_config: Optional[Path] = CHILD_OPTIONS["zenoh_config"],
    join_timeout: float = CHILD_OPTIONS["join_timeout"],
    embedded_hub: bool = CHILD_OPTIONS["embedded_hub"],
) -> None:
    """One agent of a swarm run: joins the run (from any host) and learns until it ends."""
    from agent.process import serve

    if agent_id < 0:
        fail(f"--id: {agent_id} is not an agent id (ids are 0-based)")
    _child(f"agent/{agent_id}", connect, run_id, secret_file, state_dir, zenoh_config, embedded_hub, join_timeout,
           lambda access, d, t: serve(access, agent_id, d, t))


@app.command("env")
def env_cmd(
    connect: str = CHILD_OPTIONS["connect"],
    run_id: str = CHILD_OPTIONS["run_id"],
    secret_file: Path = CHILD_OPTIONS["secret_file"],
    state_dir: Optional[Path] = CHILD_OPTIONS["state_dir"],
    zenoh_config: Optional[Path] = CHILD_OPTIONS["zenoh_config"],
    join_timeout: float = CHILD_OPTIONS["join_timeout"],
    embedded_hub: bool = CHILD_OPTIONS["embedded_hub"],
) -> None:
    """The environment of a swarm run: joins the run (from any host) and serves the grid world until it ends."""
    from environment.process import serve

    _child("env", connect, run_id, secret_file, state_dir, zenoh_config, embedded_hub, join_timeout, serve)


@app.command()
def router(
    listen: Optional[list[str]] = typer.Option(None, "--listen", help="endpoint to listen on; repeatable (default: those of --zenoh-config, else tcp/0.0.0.0:7447)"),
    zenoh_config: Optional[Path] = typer.Option(None, "--zenoh-config", help="a Zenoh JSON5 config file (TLS, user/password, access control; see deploy/zenoh)"),
) -> None:
    """A Zenoh router for runs across hosts (interchangeable with zenohd); runs until Ctrl-C or SIGTERM."""
    import signal
    import threading

    from protocol.bus import zenoh_config as make_config
    from protocol.config import ENDPOINT

    endpoints = listen or (None if zenoh_config is not None else ["tcp/0.0.0.0:7447"])
    for ep in endpoints or []:
        if not ENDPOINT.fullmatch(ep):
            fail(f"--listen: {ep!r} is not a Zenoh endpoint; write it like tcp/0.0.0.0:7447")
    if zenoh_config is not None and not zenoh_config.is_file():
        fail(f"--zenoh-config: {zenoh_config}: no such file")
    import zenoh

    try:
        cfg = make_config(listen=endpoints, connect=[], mode="router", base=zenoh_config)
        if endpoints is None:
            endpoints = json.loads(cfg.get_json("listen/endpoints")) or ["tcp/0.0.0.0:7447"]
            if isinstance(endpoints, dict):  # per-mode endpoints
                endpoints = endpoints.get("router", [])
            cfg.insert_json5("listen/endpoints", json.dumps(endpoints))
        session = zenoh.open(cfg)
    except (ValueError, zenoh.ZError) as exc:
        fail(f"router: {str(exc).splitlines()[0]}")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    with session:
        typer.echo(f"router listening on {' '.join(endpoints)} (zid {session.info.zid()})", err=False)
        sys.stdout.flush()
        while not stop.wait(1.0):
            pass
    typer.echo("router stopped")


@app.command()
def secret(file: Path = typer.Argument(..., help="where to write the new secret (mode 0600; never overwritten)")) -> None:
    """Make a new per-run secret: give it to `swarm run --secret-file` and copy it to every host that joins."""
    from protocol.auth import SecretError, new_secret

    try:
        new_secret(file)
    except SecretError as exc:
        fail(str(exc))
    typer.echo(f"new secret in {file} (mode 0600): copy it to each host of the run, never paste it on a command line")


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


@topology_app.command("apply")
def topology_apply(
    file: str = typer.Argument(..., help="graph file, or a shipped graph name"),
    run: Path = typer.Option(..., "--run", help="run directory of a running swarm"),
    at_episode: Optional[int] = typer.Option(None, "--at-episode", help="first episode under the new graph (default: the next one)"),
) -> None:
    """Switch a running swarm to another graph; every agent changes weights at the same round."""
    from coordinator.control import ControlError, run_info
    from coordinator.swarm import requester
    from protocol.config import load_config_file
    from protocol.messages import Command

    try:
        run_info(run)
        n_agents = int(load_config_file(run / "config.yaml")["agents"])
        topo = load_topology(file, n_agents)
    except (ControlError, TopologyError, ConfigError, KeyError) as exc:
        fail(str(exc))
    data = _control(run, Command(op="topology", topology_name=topo.name, edges=list(topo.edges),
                                 at_episode=at_episode, requester=requester()))
    round_ = "its first consensus round" if data["round"] is None else f"consensus round {data['round']}"
    typer.echo(f"topology {topo.name} takes effect at episode {data['episode']} ({round_})")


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


# ---- swarm reproduce, swarm report (the studies; logic in the experiments package)


@app.command()
def reproduce(
    out: Path = typer.Option(..., "--out", help="directory of the study: runs/, configs/, logs/, reproduce.json"),
    grid: str = typer.Option("paper", "--grid", help="paper: the paper's rewards x with/without a malicious agent | attacks: every adversary kind x both schedules x complete and ring graphs"),
    seeds: Optional[int] = typer.Option(None, "--seeds", help="seeds 0..K-1 of every configuration (default paper 5, attacks 3; --quick: 2)"),
    episodes: Optional[int] = typer.Option(None, "--episodes", help="episodes per run (default 200; --quick: 6)"),
    steps: Optional[int] = typer.Option(None, "--steps", help="steps per episode (default 1000; --quick: 60)"),
    adversary: Optional[list[str]] = typer.Option(None, "--adversary", metavar="KIND", help="kind of the malicious agent; repeatable (default paper: greedy and adversarial; attacks: every kind)"),
    reward: Optional[list[str]] = typer.Option(None, "--reward", metavar="NAME", help="paper grid: only these rewards; repeatable (default: all six)"),
    episode_end: Optional[str] = typer.Option(None, "--episode-end", help="paper grid: fixed (the paper's, default) | consensus | both (the same runs with each rule, to measure early ending)"),
    step_episodes: Optional[int] = typer.Option(None, "--step-episodes", help="attacks grid: episodes of the step-schedule runs (default 30; --quick: 2)"),
    step_steps: Optional[int] = typer.Option(None, "--step-steps", help="attacks grid: steps per episode of the step-schedule runs (default 200; --quick: 30)"),
    transport: str = typer.Option("zenoh", "--transport", help="zenoh: every run a swarm of processes | inproc: every run one process (same numbers)"),
    jobs: int = typer.Option(1, "--jobs", help="configurations run side by side (a swarm run alone keeps 2 cores busy; use > 1 with inproc)"),
    quick: bool = typer.Option(False, "--quick", help="a quick preset to try it out: 2 seeds of 6 episodes x 60 steps (flags given override it)"),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="show the progress view"),
) -> None:
    """Run a study's grid of configurations, each an ordinary run directory; rerun to continue."""
    from experiments.grids import GridArguments, ReproduceError
    from experiments.runner import Reproduction

    try:
        args = GridArguments.resolve(grid=grid, seeds=seeds, episodes=episodes, steps=steps, transport=transport,
                                     quick=quick, adversaries=adversary, rewards=reward, episode_end=episode_end,
                                     step_episodes=step_episodes, step_steps=step_steps)
        code = Reproduction(out, args).run(jobs=jobs, show_progress=progress)
    except ReproduceError as exc:
        fail(str(exc))
    raise typer.Exit(code)


@app.command()
def report(
    directory: Path = typer.Argument(..., help="the --out directory of swarm reproduce, a run directory, or any directory of runs"),
) -> None:
    """Write DIR/report.md and DIR/figures/*.png: the findings with their intervals over seeds, the paper's tables beside ours."""
    from experiments.report import ReportError, write_report

    try:
        path = write_report(directory)
    except ReportError as exc:
        fail(str(exc))
    typer.echo(f"report -> {path}")


# ---- end of swarm reproduce, swarm report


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
