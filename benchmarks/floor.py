"""The floor of the lockstep pattern: what one environment step costs with nothing but Zenoh and Python.

    python benchmarks/floor.py --agents N [--steps 1000] [--sealed [--layout lockstep|msgpack|unsealed]] [--json]

One environment process (this one) and N agent processes on loopback, each with its own Zenoh
session, linked as the swarm links them (``swarm run --links auto``): peers in a mesh, or above
32 agents clients of the environment as a router. Every step the environment publishes one state (the N positions) and waits for N
actions; each agent takes the state with ``recv()`` in its main thread, runs a 30-30 MLP forward
(numpy) and publishes its action. No sealing, no validation, no learning: the swarm's lockstep
step minus everything this project adds. Prints the median and p99 step time (one JSON object
with ``--json``).

``--sealed``: the same pattern with this project's messages: the environment seals a ``State``
and opens N ``Action`` frames, each agent opens the state and seals its action
(:class:`protocol.auth.Sealer`), and nothing else of the swarm (no bus, no learner, no
membership). The difference to the bare floor is what the message layer costs in a lockstep
step; the difference to the swarm, everything else. ``--layout`` chooses the message layer:
``lockstep`` (the swarm's for states and actions: the binary layout of protocol/lockstep.py, one keyed
BLAKE2b of the frame per reader), ``msgpack`` (the layer of every other message: msgpack and pydantic,
SHA-256 then a BLAKE2b tag per reader),
or ``unsealed`` (the binary layout with no tag and no check of one: what would be left in Python
if the transport authenticated the roles, a router's per-role access control).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

import numpy as np


def _session(listen: list[str], connect: list[str], mode: str = "peer"):
    import zenoh

    from consensus_swarm.protocol.session import zenoh_config

    return zenoh.open(zenoh_config(listen=listen, connect=connect, mode=mode))


def star(n: int) -> bool:
    """Link as the swarm does at this N (``swarm run --links auto``): a mesh of peers, or a star of
    clients around the environment as a router."""
    from consensus_swarm.config.deployment import STAR_ABOVE

    return n > STAR_ABOVE


RUN = "floor"  # the run id of the sealed frames


class _Unsealed:
    """The lockstep layout without tags: packs and parses as the sealer does, checks no tag."""

    def __init__(self, role: str) -> None:
        from consensus_swarm.protocol import lockstep

        self.lockstep, self.code = lockstep, lockstep.code(role)

    def seal(self, message, key: str) -> bytes:
        return self.lockstep.pack(message, self.code, key, 0, 0, [])

    def open(self, frame: bytes, key: str, expected=None):
        body = frame[:-2]
        fields, env = self.lockstep.header(body, key)
        return self.lockstep.parse(body, fields), env


def _sealer(role: str, n: int, layout: str = "lockstep"):
    from consensus_swarm.protocol.auth import Credentials, Sealer

    if layout == "unsealed":
        return _Unsealed(role)
    return Sealer(Credentials.issue(bytes(32), RUN, role, n), lockstep_layout=layout == "lockstep")


def agent(i: int, n: int, endpoint: str, sealed: bool, layout: str = "lockstep") -> None:
    import zenoh

    from consensus_swarm.protocol.keys import Keys
    from consensus_swarm.protocol.messages import Action, State

    keys = Keys(RUN)
    sealer = _sealer(f"agent/{i}", n, layout) if sealed else None
    rng = np.random.default_rng(i)
    w1, w2, w3 = (rng.normal(size=s).astype(np.float32) for s in ((n, 30), (30, 30), (30, 5)))
    with (_session([], [endpoint], "client") if star(n) else _session(["tcp/127.0.0.1:0"], [endpoint])) as s:
        pub = s.declare_publisher(keys.action(i), congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        sub = s.declare_subscriber(keys.state, zenoh.handlers.FifoChannel(64))
        s.liveliness().declare_token(f"floor/alive/{i}")
        while True:
            data = sub.recv().payload.to_bytes()
            if data == b"quit":
                return
            if sealer is None:
                x = np.frombuffer(data, dtype=np.float32)
            else:
                state, _ = sealer.open(data, keys.state, (State,))
                x = state.observation
            h = np.tanh(np.tanh(x @ w1) @ w2) @ w3
            if sealer is None:
                pub.put(bytes([i % 256, int(np.argmax(h))]))
            else:
                pub.put(sealer.seal(Action(epoch=0, agent=i, episode=0, t=state.t, action=int(np.argmax(h))), keys.action(i)))


def floor(n: int, steps: int = 1000, warmup: int = 50, sealed: bool = False, layout: str = "lockstep") -> dict:
    """Median and p99 of one lockstep step (publish a state, receive N actions) with N agents;
    ``sealed``: with this project's sealed, validated messages (of ``layout``)."""
    import zenoh

    from consensus_swarm.protocol.keys import Keys
    from consensus_swarm.protocol.messages import Action, State
    from consensus_swarm.protocol.session import free_port

    keys = Keys(RUN)
    sealer = _sealer("env", n, layout) if sealed else None
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    procs = [subprocess.Popen([sys.executable, __file__, "--agent", str(i), "--agents", str(n), "--endpoint", endpoint,
                               *(["--sealed", "--layout", layout] if sealed else [])]) for i in range(n)]
    try:
        with _session([endpoint], [], "router" if star(n) else "peer") as s:
            pub = s.declare_publisher(keys.state, congestion_control=zenoh.CongestionControl.BLOCK, express=True)
            sub = s.declare_subscriber(keys.action("*"), zenoh.handlers.FifoChannel(4 * n + 64))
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
            positions = np.arange(n, dtype=np.int64)
            times = []
            for t in range(warmup + steps):
                state[:] = t % 7
                t0 = time.perf_counter()
                if sealer is None:
                    pub.put(state.tobytes())
                    for _ in range(n):
                        sub.recv()
                else:
                    pub.put(sealer.seal(State(epoch=0, episode=0, t=t, positions=positions, observation=state,
                                              rewards=np.zeros(n)), keys.state))
                    for _ in range(n):
                        sample = sub.recv()
                        sealer.open(sample.payload.to_bytes(), str(sample.key_expr), (Action,))
                times.append(time.perf_counter() - t0)
            pub.put(b"quit")
        us = np.array(times[warmup:]) * 1e6
        return {"agents": n, "steps": steps, "sealed": sealed, "layout": layout if sealed else None,
                "links": "star" if star(n) else "mesh", "median_us": float(np.median(us)),
                "p99_us": float(np.percentile(us, 99))}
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
    ap.add_argument("--sealed", action="store_true", help="with this project's sealed, validated messages")
    ap.add_argument("--layout", choices=("lockstep", "msgpack", "unsealed"), default="lockstep",
                    help="the message layer of --sealed (see above)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--agent", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--endpoint", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.agent is not None:
        agent(a.agent, a.agents, a.endpoint, a.sealed, a.layout)
        return
    result = floor(a.agents, a.steps, sealed=a.sealed, layout=a.layout)
    what = f"sealed ({a.layout}) lockstep" if a.sealed else "bare lockstep"
    print(json.dumps(result) if a.json else f"{what}, {a.agents} agents: median {result['median_us']:.0f} us, "
          f"p99 {result['p99_us']:.0f} us per step")


if __name__ == "__main__":
    main()
