"""The floor of the lockstep pattern: what one environment step costs with nothing but Zenoh and Python.

    python benchmarks/floor.py --agents N [--steps 1000] [--json]

One environment process (this one) and N agent processes on loopback, each with its own Zenoh
peer session. Every step the environment publishes one state (the N positions) and waits for N
actions; each agent takes the state with ``recv()`` in its main thread, runs a 30-30 MLP forward
(numpy) and publishes its action. No sealing, no validation, no learning: the swarm's lockstep
step minus everything this project adds. Prints the median and p99 step time (one JSON object
with ``--json``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _session(listen: list[str], connect: list[str]):
    import zenoh

    from protocol.session import zenoh_config

    return zenoh.open(zenoh_config(listen=listen, connect=connect, mode="peer"))


def agent(i: int, n: int, endpoint: str) -> None:
    import zenoh

    rng = np.random.default_rng(i)
    w1, w2, w3 = (rng.normal(size=s).astype(np.float32) for s in ((n, 30), (30, 30), (30, 5)))
    with _session(["tcp/127.0.0.1:0"], [endpoint]) as s:
        pub = s.declare_publisher(f"floor/action/{i}", congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        sub = s.declare_subscriber("floor/state", zenoh.handlers.FifoChannel(64))
        s.liveliness().declare_token(f"floor/alive/{i}")
        while True:
            data = sub.recv().payload.to_bytes()
            if data == b"quit":
                return
            x = np.frombuffer(data, dtype=np.float32)
            h = np.tanh(np.tanh(x @ w1) @ w2) @ w3
            pub.put(bytes([i % 256, int(np.argmax(h))]))


def floor(n: int, steps: int = 1000, warmup: int = 50) -> dict:
    """Median and p99 of one lockstep step (publish a state, receive N actions) with N agents."""
    import zenoh

    from protocol.session import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    procs = [subprocess.Popen([sys.executable, __file__, "--agent", str(i), "--agents", str(n), "--endpoint", endpoint])
             for i in range(n)]
    try:
        with _session([endpoint], []) as s:
            pub = s.declare_publisher("floor/state", congestion_control=zenoh.CongestionControl.BLOCK, express=True)
            sub = s.declare_subscriber("floor/action/*", zenoh.handlers.FifoChannel(4 * n + 64))
            alive = s.liveliness().declare_subscriber("floor/alive/*", history=True)
            seen, deadline = set(), time.monotonic() + 600
            while len(seen) < n:  # every agent is up (and subscribed: it declares its token after)
                if time.monotonic() > deadline:
                    raise RuntimeError(f"only {len(seen)} of {n} agents came up")
                sample = alive.try_recv()
                if sample is None:
                    time.sleep(0.01)
                else:
                    seen.add(str(sample.key_expr))
            state = np.zeros(n, dtype=np.float32)
            times = []
            for t in range(warmup + steps):
                state[:] = t % 7
                t0 = time.perf_counter()
                pub.put(state.tobytes())
                for _ in range(n):
                    sub.recv()
                times.append(time.perf_counter() - t0)
            pub.put(b"quit")
        us = np.array(times[warmup:]) * 1e6
        return {"agents": n, "steps": steps, "median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99))}
    finally:
        deadline = time.monotonic() + 10
        for p in procs:
            try:
                p.wait(timeout=max(deadline - time.monotonic(), 0.01))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, default=5)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--agent", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--endpoint", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.agent is not None:
        agent(a.agent, a.agents, a.endpoint)
        return
    result = floor(a.agents, a.steps)
    print(json.dumps(result) if a.json else f"bare lockstep, {a.agents} agents: median {result['median_us']:.0f} us, "
          f"p99 {result['p99_us']:.0f} us per step")


if __name__ == "__main__":
    main()
