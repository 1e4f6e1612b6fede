"""The command line's commands that act on a running swarm (``status``, ``inject``, ``defend``,
``rollout``, ``topology apply``) and on graph files (``topology show``, ``topology generate``):
their options and what they print. What they send, and how, is :mod:`coordinator.client`'s,
which the live page (:mod:`webview.server`) uses too."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Optional

import typer

from consensus_swarm.coordinator.client import Refused, apply_topology, change_aggregator, inject_behaviour, switch_rollout  # noqa: F401
from consensus_swarm.protocol.defence import Defence
from consensus_swarm.swarm.app import LIVE_PANEL, app, fail, topology_app
from consensus_swarm.swarm.options import command, model_flags
from consensus_swarm.topologies import GENERATORS, TopologyError, dump, load_topology
from consensus_swarm.topologies.robustness import EXACT_UP_TO, max_trim

# swarm defend's options, made from the model as swarm run's are from RunConfig (the run's trim and clip by default)
DEFEND_FLAGS = model_flags(Defence, defaults={"aggregator": "", "trim": "the run's", "clip": "the run's"})

OPERATOR_CREDENTIALS = typer.Option(
    None, "--credentials", help="the operator's credentials (default: RUN/credentials/operator.cred; see `swarm credentials "
                                "issue`)")


def _control(run_dir: Path, command, credentials: Optional[Path] = None) -> dict:
    from consensus_swarm.coordinator.client import ControlError, send

    try:
        return send(run_dir, command, credentials=credentials)
    except ControlError as exc:
        fail(str(exc))


def agent_of_run(run: Path, agent: str) -> int:
    """The id of the agent ``agent`` (an id, or its world's name) of the run in ``run``."""
    if agent.lstrip("-").isdigit():
        return int(agent)
    import yaml

    from consensus_swarm.config import RunConfig
    from consensus_swarm.environment.registry import spaces_of

    try:
        cfg = RunConfig.model_validate(yaml.safe_load((run / "config.yaml").read_text()))
    except (OSError, ValueError, yaml.YAMLError) as exc:
        fail(f"--agent {agent}: a name needs the run's config.yaml, which cannot be read ({type(exc).__name__}); give an id")
    try:
        return spaces_of(cfg).agent_of(agent)
    except ValueError as exc:
        fail(f"--agent: {exc}")


def _say(action, *args) -> None:
    try:
        typer.echo(action(*args))
    except Refused as exc:
        fail(str(exc))


@app.command(rich_help_panel=LIVE_PANEL)
def inject(
    run: Path = typer.Option(..., "--run", help="run directory of a running swarm"),
    credentials: Optional[Path] = OPERATOR_CREDENTIALS,
    agent: str = typer.Option(..., "--agent", metavar="ID|NAME", help="0-based id of the agent, or its name in the run's world "
                                                                      "(e.g. speaker_0)"),
    behaviour: str = typer.Option(..., "--behaviour", help="cooperative, or an adversary kind: greedy (alias malicious), "
                                                           "adversarial, strategic, faulty, byzantine, silent"),
    at_episode: Optional[int] = typer.Option(None, "--at-episode", help="first episode under the change (default: the next one)"),
) -> None:
    """Switch an agent of a running swarm to an adversary kind (or back) at an episode boundary."""
    _say(inject_behaviour, run, agent_of_run(run, agent), behaviour, at_episode, credentials)


@app.command(rich_help_panel=LIVE_PANEL)
@command(DEFEND_FLAGS)
def defend(
    given: dict,
    run: Path = typer.Option(..., "--run", help="run directory of a running swarm"),
    credentials: Optional[Path] = OPERATOR_CREDENTIALS,
    at_episode: Optional[int] = typer.Option(None, "--at-episode", help="first episode under the change (default: the next one)"),
) -> None:
    """Switch every agent of a running swarm to another aggregator at an episode boundary (--aggregator is required)."""
    _say(change_aggregator, run, given.get("aggregator"), given.get("trim"), given.get("clip"), at_episode, credentials)


@app.command(rich_help_panel=LIVE_PANEL)
def rollout(
    run: Path = typer.Option(..., "--run", help="run directory of a running swarm"),
    credentials: Optional[Path] = OPERATOR_CREDENTIALS,
    mode: str = typer.Option(..., "--mode", help="environment (the environment plays each episode whole; episode schedule "
                                                 "only) | lockstep (the agents act step by step)"),
    at_episode: Optional[int] = typer.Option(None, "--at-episode", help="first episode played so (default: the next one)"),
) -> None:
    """Switch how a running swarm plays its episodes, at an episode boundary; the numbers do not change."""
    _say(switch_rollout, run, mode, at_episode, credentials)


@app.command(rich_help_panel=LIVE_PANEL)
def status(
    run: Path = typer.Option(..., "--run", help="run directory of a running swarm"),
    credentials: Optional[Path] = OPERATOR_CREDENTIALS,
    as_json: bool = typer.Option(False, "--json", help="print the status as JSON"),
    watch: Optional[float] = typer.Option(None, "--watch", min=0.2, help="refresh every SECONDS until the run ends"),
) -> None:
    """A live view of a running swarm: episode, team reward, each agent's behaviour and health, the graph."""
    from consensus_swarm.protocol.messages import Command

    if watch is None:
        data = _control(run, Command(op="status"), credentials)
        typer.echo(json.dumps(data, indent=2) if as_json else status_text(data))
        return
    from rich.console import Console
    from rich.live import Live
    from rich.text import Text

    from consensus_swarm.coordinator.client import ControlError, send

    console = Console()
    text = status_text(_control(run, Command(op="status"), credentials))
    if not console.is_terminal:  # a log or a pipe: one block per refresh
        while True:
            typer.echo(text + "\n")
            time.sleep(watch)
            try:
                text = status_text(send(run, Command(op="status"), credentials=credentials))
            except ControlError as exc:  # the run ended (or went away) while we watched
                typer.echo(str(exc))
                return
    with Live(Text(text), console=console, auto_refresh=False) as live:
        while True:
            time.sleep(watch)
            try:
                data = send(run, Command(op="status"), credentials=credentials)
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
        phase = f"{proc['phase']:20s} " if "phase" in proc else ""
        lines.append(f"  {role:10s} pid {proc['pid'] if proc['pid'] is not None else '-':>7}  {health:8s} {what:12s} "
                     f"{phase}restarts {proc['restarts']}{where}")
    index = ", with the agent's index" if data.get("agent_index") else ""
    lines.insert(2, f"rollout {data.get('rollout', 'lockstep')}; aggregator {data.get('aggregator', 'metropolis')}; shared: "
                    f"{data.get('share', 'critic,reward')}{index}; suspected: "
                    f"{', '.join(f'agent/{i}' for i in data.get('suspected', [])) or 'none'}; isolated: "
                    f"{', '.join(f'agent/{i}' for i in data.get('isolated', [])) or 'none'}")
    lines += [f"  pending: {change}" for change in data["pending"]]
    for role, counts in data.get("rejected", {}).items():
        lines.append(f"  rejected by {role}: " + ", ".join(f"{n} {reason}" for reason, n in sorted(counts.items())))
    return "\n".join(lines)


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
    h, bound = max_trim(topo.n_agents, topo.edges)
    if as_json:
        typer.echo(json.dumps({
            "name": topo.name, "source": topo.source, "agents": topo.n_agents,
            "edges": [list(e) for e in topo.edges], "degrees": topo.degrees.tolist(), "weights": w.tolist(),
            "max_trim": h, "max_trim_upper_bound": bound,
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
    typer.echo(f"max_trim: {h} (the largest H for which the graph is (2H+1)-robust: W-MSR's condition for H adversaries "
               f"per neighbourhood)" if h is not None else
               f"max_trim: not computed above {EXACT_UP_TO} agents; at most {bound} (from the minimum degree)")


@topology_app.command("apply")
def topology_apply(
    file: str = typer.Argument(..., help="graph file, or a shipped graph name"),
    run: Path = typer.Option(..., "--run", help="run directory of a running swarm"),
    credentials: Optional[Path] = OPERATOR_CREDENTIALS,
    at_episode: Optional[int] = typer.Option(
        None, "--at-episode", help="first episode under the new graph (default: the next one)"
    ),
) -> None:
    """Switch a running swarm to another graph; every agent changes weights at the same round."""
    _say(apply_topology, run, file, at_episode, credentials)


@topology_app.command("generate")
def topology_generate(
    kind: str = typer.Argument(..., help=f"one of {', '.join(GENERATORS)}"),
    agents: int = typer.Option(..., "--agents", min=2, help="number of agents"),
    p: float = typer.Option(0.3, "--p", min=0.0, max=1.0, help="random: probability of each extra edge"),
    seed: int = typer.Option(0, "--seed", help="random: seed"),
    k: int = typer.Option(3, "--k", min=1, help="circulant: links to the k nearest agents on either side"),
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="write here instead of standard output"),
) -> None:
    """Write a graph file: complete, ring, star, line, circulant or random (spanning tree plus random edges)."""
    if kind not in GENERATORS:
        fail(f"KIND: unknown graph kind {kind!r}; choose one of {', '.join(GENERATORS)}")
    gen = GENERATORS[kind]
    extra = {"random": dict(p=p, seed=seed), "circulant": dict(k=k)}.get(kind, {})
    topo = gen(agents, **extra)
    detail = {"random": f" (p={p}, seed={seed})", "circulant": f" (k={k})"}.get(kind, "")
    text = dump(topo, f"{kind} graph of {agents} agents{detail}")
    if output:
        output.write_text(text)
    else:
        sys.stdout.write(text)
