"""How the swarm scales with the number of agents, beside the floor of its pattern, in one run.

    python benchmarks/bench_scale.py [--agents 5,10,20,50,100] [--episodes 3] [--steps 200]
        [--schedules episode,step] [--transports inproc,zenoh] [--rollout lockstep] [--json FILE] [--png FILE]

For every N: the bare-lockstep floor (benchmarks/floor.py: 1 env + N agent processes over Zenoh,
no sealing, no validation, a 30-30 MLP forward per agent) and the same floor with this project's
sealed messages (``--sealed``), then short runs of ``swarm run`` on a ring (and on the complete
graph up to N = 20), for each schedule and transport, each a fresh ``swarm run`` process (the
episode schedule with ``--rollout``, by default ``lockstep``: this benchmark measures the lockstep
step; ``benchmarks/bench_ratios.py`` the whole runs of the default rollouts):
start-up (from the command to the ``ready`` event: every process has said hello and the first
episode is released), time per episode after the first, the environment's lockstep step
(median, p99), the agents' consensus round (median), every process's peak RSS and PSS (the fork
server's too, sampled while the run goes), and the links the run used (mesh or star). A Zenoh
peer ping-pong (64 B) is measured once at the start, so every ratio comes from the same machine
state. Prints a table; ``--json`` writes every figure, ``--png`` plots step time and memory
against N.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

from floor import floor

SWARM = [sys.executable, "-m", "consensus_swarm"]


def grid_for(n: int) -> int:
    return max(6, math.ceil(math.sqrt(2 * n)))


def one_run(n: int, graph: str, schedule: str, transport: str, episodes: int, steps: int, work: Path,
            rollout: str = "lockstep") -> dict:
    out = work / f"n{n}-{graph}-{schedule}-{transport}"
    cfg = work / f"{schedule}.yaml"
    cfg.write_text(f"learning: {{schedule: {schedule}}}\nrollout: {rollout if schedule == 'episode' else 'lockstep'}\n")
    args = ["run", "--out", str(out), "--agents", str(n), "--episodes", str(episodes), "--steps", str(steps),
            "--grid-size", str(grid_for(n)), "--config", str(cfg), "--transport", transport, "--no-progress", "--seed", "1"]
    if n >= 100:  # a bound for a machine slower than ours
        args += ["--timeout", "900"]
    if graph == "ring":
        topo = work / f"ring-{n}.yaml"
        if not topo.exists():
            subprocess.run([*SWARM, "topology", "generate", "ring", "--agents", str(n), "-o", str(topo)], check=True,
                           capture_output=True)
        args += ["--topology", str(topo)]
    started, wall = time.monotonic(), time.time()
    proc = subprocess.Popen([*SWARM, *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    first = None
    csv = out / "episodes.csv"
    server, samples, sampled = None, [], 0.0
    while proc.poll() is None:
        if first is None and csv.exists() and len(csv.read_text().splitlines()) > n:
            first = time.monotonic() - started
        # While the episodes go (its children forked, their pages shared), once a second: the bench must not load the run.
        if transport == "zenoh" and first is not None and time.monotonic() - sampled > 1.0:
            sampled = time.monotonic()
            server = server or fork_server(out)
            if server and (pss := pss_mib(server)):
                samples.append(pss)
        time.sleep(0.02)
    server_pss = statistics.median(samples) if samples else 0.0
    total = time.monotonic() - started
    if proc.returncode != 0:
        return {"error": proc.stderr.read().strip()[-300:]}
    first = first if first is not None else total
    row = {"first_episode_s": round(first, 2), "total_s": round(total, 2),
           "per_episode_s": round((total - first) / max(episodes - 1, 1), 3)}
    logs = out / "logs"
    if transport == "zenoh":
        stats = {p.name.removesuffix(".stats.json"): json.loads(p.read_text()) for p in logs.glob("*.stats.json")}
        env = stats.get("env", {}).get("lockstep_step", {})
        row["step_median_us"] = round(env.get("median_us", float("nan")), 1)
        row["step_p99_us"] = round(env.get("p99_us", float("nan")), 1)
        rounds = [s["consensus_round"]["median_us"] for k, s in stats.items()
                  if k.startswith("agent") and s.get("consensus_round", {}).get("count")]
        row["round_median_us"] = round(statistics.median(rounds), 1) if rounds else None
        agents = [s["memory"] for k, s in stats.items() if k.startswith("agent")]
        row["agent_pss_mib"] = round(statistics.median(m.get("pss_mib", float("nan")) for m in agents), 1) if agents else None
        row["agent_rss_mib"] = round(statistics.median(m["peak_rss_mib"] for m in agents), 1) if agents else None
        row["env_pss_mib"] = round(stats.get("env", {}).get("memory", {}).get("pss_mib", float("nan")), 1)
        row["fork_server_pss_mib"] = round(server_pss, 1)
        row["total_pss_mib"] = round(sum(s["memory"].get("pss_mib", 0.0) for s in stats.values()) + server_pss, 1)
        info = json.loads((out / "run.json").read_text())
        row["links"] = info.get("links")
        for line in (out / "events.jsonl").read_text().splitlines():
            event = json.loads(line)
            if event["event"] == "ready":
                row["startup_s"] = round(datetime.fromisoformat(event["time"]).timestamp() - wall, 2)
                break
    return row


def fork_server(out: Path) -> int | None:
    """The pid of the fork server of the run in ``out``, if there is one (yet)."""
    for entry in Path("/proc").iterdir():
        try:
            if entry.name.isdigit() and f"fork-server --state-dir {out.absolute()}" in (
                    entry / "cmdline").read_bytes().replace(b"\0", b" ").decode():
                return int(entry.name)
        except OSError:
            continue
    return None


def pss_mib(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
            if line.startswith("Pss:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
    ns = sorted(int(n) for n in results["floor"])
    a.plot(ns, [results["floor"][str(n)]["median_us"] / 1e3 for n in ns], "k--o", label="bare lockstep (floor)")
    sealed = sorted(int(n) for n in results.get("sealed_floor", {}))
    if sealed:
        a.plot(sealed, [results["sealed_floor"][str(n)]["median_us"] / 1e3 for n in sealed], "k:s",
               label="floor with sealed messages")
    for key, runs in results["runs"].items():
        pts = [(int(n), r["step_median_us"] / 1e3) for n, r in runs.items() if "step_median_us" in r]
        if pts:
            a.plot(*zip(*sorted(pts)), "-o", label=key)
        mem = [(int(n), r["agent_pss_mib"]) for n, r in runs.items() if r.get("agent_pss_mib")]
        if mem:
            b.plot(*zip(*sorted(mem)), "-o", label=key)
    a.set(xlabel="agents N", ylabel="lockstep step, median (ms)", title="step time", xscale="log", yscale="log")
    b.set(xlabel="agents N", ylabel="PSS per agent process (MiB)", title="memory", xscale="log")
    b.set_ylim(bottom=0)
    for ax in (a, b):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", default="5,10,20,50,100")
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--schedules", default="episode,step")
    ap.add_argument("--transports", default="inproc,zenoh")
    ap.add_argument("--rollout", default="lockstep", choices=("lockstep", "environment"), help="of the episode schedule's runs")
    ap.add_argument("--floor-steps", type=int, default=500)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--png", type=Path)
    ap.add_argument("--plot-only", nargs="+", type=Path, metavar="JSON",
                    help="plot (--png) the --json files of earlier runs, merged, and measure nothing")
    a = ap.parse_args()
    if a.plot_only:
        merged: dict = {"floor": {}, "sealed_floor": {}, "runs": {}}
        for path in a.plot_only:
            r = json.loads(path.read_text())
            merged["floor"].update(r["floor"])
            merged["sealed_floor"].update(r.get("sealed_floor", {}))
            for key, runs in r["runs"].items():
                merged["runs"].setdefault(key, {}).update(runs)
        plot(merged, a.png)
        return
    from bench_swarm import ping_pong

    results: dict = {"ping_pong": ping_pong(1000), "floor": {}, "runs": {}, "settings": vars(a) | {"json": None, "png": None}}
    print(f"Zenoh peer ping-pong, 64 B: median {results['ping_pong']['median_us']:.0f} us", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for n in (int(x) for x in a.agents.split(",")):
            results["floor"][str(n)] = f = floor(n, a.floor_steps)
            results.setdefault("sealed_floor", {})[str(n)] = sf = floor(n, a.floor_steps, sealed=True)
            print(f"N={n}: floor median {f['median_us']:.0f} us, p99 {f['p99_us']:.0f} us; sealed floor median "
                  f"{sf['median_us']:.0f} us, p99 {sf['p99_us']:.0f} us", flush=True)
            for graph in ("ring", "complete") if n <= 20 else ("ring",):
                for schedule in a.schedules.split(","):
                    for transport in a.transports.split(","):
                        key = f"{transport} {schedule} {graph}"
                        row = one_run(n, graph, schedule, transport, a.episodes, a.steps, Path(tmp), a.rollout)
                        results["runs"].setdefault(key, {})[str(n)] = row
                        ratio = ""
                        step = row.get("step_median_us")
                        if step is not None and step == step:  # (not NaN: a lockstep step was played)
                            ratio = (f" ({row['step_median_us'] / f['median_us']:.2f}x the floor, "
                                     f"{row['step_median_us'] / results['ping_pong']['median_us']:.2f}x the ping-pong)")
                        print(f"  {key:28s} {json.dumps(row)}{ratio}", flush=True)
    if a.json:
        a.json.write_text(json.dumps(results, indent=1) + "\n")
    if a.png:
        plot(results, a.png)


if __name__ == "__main__":
    main()
