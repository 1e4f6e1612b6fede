"""The swarm against the in-process runner, the lockstep step against a bare Zenoh ping-pong,
the consensus round, and the memory of every process.

    python benchmarks/bench_swarm.py [--episodes 20] [--steps 1000] [--step-episodes 2] [--step-steps 200]

Targets on a 2-core machine: the swarm within 1.3x of the in-process runner on the episode
schedule and within 3x on the step schedule; one lockstep step within 5x of the ping-pong.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from consensus_swarm.config import RunConfig
from consensus_swarm.coordinator.inproc import InProcessRunner
from consensus_swarm.coordinator.outputs import RunWriter
from consensus_swarm.coordinator.swarm import SwarmRunner
from consensus_swarm.protocol.bus import free_port, zenoh_config
from consensus_swarm.runtime.stats import memory_usage


def timed_run(cfg: RunConfig, out: Path) -> dict:
    """Run ``cfg``; return the total wall time and the mean time per episode after the first."""
    stamps: list[float] = []
    start = time.perf_counter()
    runner = InProcessRunner(cfg) if cfg.transport == "inproc" else SwarmRunner(cfg, out)
    with RunWriter(out, cfg.to_yaml(), n_agents=cfg.agents, max_steps=cfg.steps, save_trajectories=False) as w:
        runner.run(lambda rows, traj: (w.episode(rows, traj), stamps.append(time.perf_counter())))
        w.finish(time.perf_counter() - start)
    total = time.perf_counter() - start
    per_episode = (stamps[-1] - stamps[0]) / (len(stamps) - 1) if len(stamps) > 1 else total
    return {"total": total, "first_episode_at": stamps[0] - start, "per_episode": per_episode}


def echo_server(endpoint: str, mode: str = "peer") -> None:
    import zenoh

    listen = ["tcp/127.0.0.1:0"] if mode == "peer" else []
    with zenoh.open(zenoh_config(listen=listen, connect=[endpoint], mode=mode)) as s:
        pub = s.declare_publisher("bench/pong", congestion_control=zenoh.CongestionControl.BLOCK)
        sub = s.declare_subscriber("bench/ping")
        for sample in sub:
            data = sample.payload.to_bytes()
            pub.put(data)
            if data == b"quit":
                break


def ping_pong(n: int = 2000, via_router: bool = False) -> dict:
    """Round trips of a 64-byte message to a fresh echo process over Zenoh peers on loopback, or
    (``via_router``) between two clients of a router in a third process, as the swarm's are."""
    import zenoh

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = None
    if via_router:
        router = subprocess.Popen([sys.executable, "-m", "consensus_swarm", "router", "--listen", endpoint],
                                  stdout=subprocess.DEVNULL)
        time.sleep(2.0)
    mode = "client" if via_router else "peer"
    child = subprocess.Popen([sys.executable, __file__, "--echo", endpoint, "--echo-mode", mode])
    try:
        with zenoh.open(zenoh_config(listen=[] if via_router else [endpoint], connect=[endpoint] if via_router else [],
                                     mode=mode)) as s:
            pub = s.declare_publisher("bench/ping", congestion_control=zenoh.CongestionControl.BLOCK)
            sub = s.declare_subscriber("bench/pong", zenoh.handlers.FifoChannel(16))
            payload = b"x" * 64
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:  # until the echo process is reachable
                pub.put(payload)
                if sub.try_recv() is not None or (time.sleep(0.05) or sub.try_recv() is not None):
                    break
            while sub.try_recv() is not None:
                pass
            times = []
            for _ in range(n):
                t0 = time.perf_counter()
                pub.put(payload)
                sub.recv()
                times.append(time.perf_counter() - t0)
            pub.put(b"quit")
        us = np.array(times) * 1e6
        return {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99))}
    finally:
        try:
            child.wait(timeout=10)
        except subprocess.TimeoutExpired:
            child.kill()
        if router is not None:
            router.terminate()
            router.wait(timeout=10)


def frame_costs(n: int = 5000, agents: int = 5) -> dict:
    """Microseconds to seal and to open (authenticate, check, validate) one State (sealed for every
    agent) and one Action (sealed for the environment), in a run of ``agents`` agents."""
    import os
    import timeit

    from consensus_swarm.protocol.auth import Credentials, Sealer
    from consensus_swarm.protocol.keys import Keys
    from consensus_swarm.protocol.messages import Action, State

    secret, keys = os.urandom(32), Keys("bench")
    env, agent, other = (Sealer(Credentials.issue(secret, "bench", role, agents)) for role in ("env", "agent/1", "agent/0"))
    out = {}
    for name, sealer, receiver, key, message in (
        ("state", env, other, keys.state, State(epoch=0, episode=0, t=1, positions=np.zeros(agents, dtype=np.int64),
                                                observation=np.zeros(agents, dtype=np.float32), rewards=np.zeros(agents))),
        ("action", agent, env, keys.action(1), Action(epoch=0, agent=1, episode=0, t=1, action=2)),
    ):
        out[f"seal_{name}_us"] = timeit.timeit(lambda: sealer.seal(message, key), number=n) / n * 1e6
        frames = iter([sealer.seal(message, key) for _ in range(n)])
        out[f"open_{name}_us"] = timeit.timeit(lambda: receiver.open(next(frames), key, (type(message),)), number=n) / n * 1e6
    return {k: round(v, 1) for k, v in out.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--step-episodes", type=int, default=2)
    ap.add_argument("--step-steps", type=int, default=200)
    ap.add_argument("--agents", type=int, default=5)
    ap.add_argument("--echo", help=argparse.SUPPRESS)
    ap.add_argument("--echo-mode", default="peer", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.echo:
        echo_server(args.echo, args.echo_mode)
        return
    for n in (5, 50):
        print(f"sealed frames, {n} agents: {frame_costs(agents=n)}")
    print(f"bare Zenoh ping-pong, 64 B, peer to peer: {ping_pong()}")
    print(f"bare Zenoh ping-pong, 64 B, client -> router -> client (the swarm's path): {ping_pong(via_router=True)}")
    plans = [("episode", args.episodes, args.steps), ("step", args.step_episodes, args.step_steps)]
    for schedule, episodes, steps in plans:
        base = dict(agents=args.agents, episodes=episodes, steps=steps, learning={"schedule": schedule})
        with tempfile.TemporaryDirectory() as tmp:
            inproc = timed_run(RunConfig(**base, transport="inproc"), Path(tmp) / "inproc")
            swarm = timed_run(RunConfig(**base, transport="zenoh"), Path(tmp) / "swarm")
            same = (Path(tmp) / "inproc" / "episodes.csv").read_bytes() == (Path(tmp) / "swarm" / "episodes.csv").read_bytes()
            logs = Path(tmp) / "swarm" / "logs"
            stats = {p.stem.removesuffix(".stats"): json.loads(p.read_text()) for p in logs.glob("*.stats.json")}
        print(f"\nschedule={schedule}: {args.agents} agents, {episodes} episodes x {steps} steps; episodes.csv identical: {same}")
        print(f"  in-process: {inproc['total']:.1f} s in all, {inproc['per_episode'] * 1e3:.1f} ms per episode")
        print(f"  swarm:      {swarm['total']:.1f} s in all ({swarm['first_episode_at']:.1f} s to the first episode, start-up "
              "included), "
              f"{swarm['per_episode'] * 1e3:.1f} ms per episode")
        print(f"  ratio swarm / in-process per episode: {swarm['per_episode'] / inproc['per_episode']:.2f}"
              f"  (whole run {swarm['total'] / inproc['total']:.2f})")
        env = stats.get("env", {})
        print(f"  lockstep environment step: {env.get('lockstep_step')}")
        rounds = [s["consensus_round"] for k, s in stats.items() if k.startswith("agent")]
        if rounds and rounds[0].get("count"):
            print(f"  consensus round (publish -> all neighbours' parameters in): median "
                  f"{np.median([r['median_us'] for r in rounds]):.0f} us, p99 {np.max([r['p99_us'] for r in rounds]):.0f} us")
        for role in sorted(stats):
            m = stats[role]["memory"]
            print(f"  memory {role:9s}: peak RSS {m['peak_rss_mib']:6.1f} MiB, PSS {m.get('pss_mib', float('nan')):6.1f} MiB")
    print(f"  memory coordinator (this process, runs both): {memory_usage()}")


if __name__ == "__main__":
    main()
