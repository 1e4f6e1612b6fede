"""A hostile process for the security tests: an insider on the run's bus, holding one role's credentials.

``python tests/hostile.py HUB RUN_ID AGENTS SECONDS STOP_FILE CREDENTIALS`` (the credentials file of
one role of the run, whose bus password lets it in) floods every key of the run for SECONDS (or
until STOP_FILE exists; it creates STOP_FILE.connected once its session is open and STOP_FILE.flooding once its first
round is out) with garbage, unsigned frames, frames in every other role's name (sealed
with every key it holds, and with random keys; with sequence numbers near 2**64 that would make
receivers drop the real sender's frames as replays if they were accepted), frames in its own name
on others' keys, oversized frames, NaN parameters, and replays of every frame it overhears (on
the same key, on other keys and on aliases of the key such as ``agent/01``), and sends forged
commands and joins to the coordinator's queryables. It never sends a valid frame in its own name on
its own keys (that, an insider may: it is what the adversaries of the paper do). It prints one
JSON line of what it did and how many replies it got (there should be none).
"""

from __future__ import annotations

import itertools
import json
import os
import secrets
import sys
import threading
import time

import msgpack
import numpy as np
import zenoh

from consensus_swarm.protocol.auth import MAX_FRAME, Credentials, Sealer
from consensus_swarm.protocol.bus import bus_credentials, zenoh_config
from consensus_swarm.protocol.keys import Keys
from consensus_swarm.protocol.messages import (
    SCHEMA_VERSION,
    Action,
    Actor,
    AgentReport,
    AgentTrajectory,
    Command,
    Control,
    EpisodeData,
    Failure,
    Hello,
    Join,
    Parameters,
    Phase,
    RandomState,
    Release,
    State,
)


def main() -> None:
    hub, run_id, agents, seconds = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
    stop_file, mine = sys.argv[5], Credentials.load(sys.argv[6])
    credentials = bus_credentials(mine.bus_password)
    keys = Keys(run_id)

    def forger_of(role: str, k: int) -> Sealer:
        """A sealer in ``role``'s name: with the insider's own keys (k even) or random ones (k odd)."""
        genuine = Credentials.issue(secrets.token_bytes(32), run_id, role, agents)
        send = {r: (mine.send.get(r, mine.receive) if k % 2 == 0 else key) for r, key in genuine.send.items()}
        sealer = Sealer(Credentials(run_id, role, agents, mine.bus_password, mine.receive, send))
        sealer._seq = itertools.count(2**64 - 10**6 + k * 1000)  # near the top: "silence" the real sender
        return sealer

    roles = ("coordinator", "env", "operator", *(f"agent/{i}" for i in range(agents)))
    forgers = [{role: forger_of(role, k) for role in roles} for k in range(2)]
    own = Sealer(mine)  # in its own name, on keys that are not its own

    class Forger:
        """Seals each frame twice: with the insider's keys and with random ones."""

        def __init__(self, role: str) -> None:
            self.role = role

        def seal(self, message, key: str) -> list[bytes]:
            return [f[self.role].seal(message, key) for f in forgers]

    forger = {role: Forger(role) for role in roles}
    n = agents
    state = [State(epoch=0, episode=e, t=t, positions=np.zeros((n, 2), dtype=np.int64), observation=np.zeros(n, dtype=np.float32),
                   rewards=np.full(n, 100.0)) for e in range(4) for t in range(3)]
    plan: dict[str, list[tuple[str, object]]] = {
        keys.control: [("coordinator", Control(command="stop", reason="forged")),
                       ("coordinator", Release(episode=1, epoch=0, behaviours=["greedy"] * n, topology_name="forged", edges=[]))],
        keys.hello: [("env", Hello(role="env", pid=1, epoch=0))],
        keys.state: [("env", m) for m in state],
        keys.episode: [("env", EpisodeData(epoch=0, episode=0, positions=np.zeros((2, n, 2), dtype=np.int64),
                                           actions=np.zeros((1, n), dtype=np.int64), rewards=np.zeros((1, n)), terminated=True))],
        keys.failure: [("env", Failure(role="env", error="forged failure"))],
    }
    for i in range(n):
        a = f"agent/{i}"
        plan[keys.action(i)] = [(a, Action(epoch=0, agent=i, episode=e, t=t, action=4)) for e in range(4) for t in range(3)]
        plan[keys.params(i)] = [
            (a, Parameters(epoch=0, agent=i, episode=0, round=r, params={"reward/0.weight": np.zeros((2, 2))})) for r in range(4)
        ]
        plan[keys.report(i)] = [(a, AgentReport(epoch=0, agent=i, episode=0, behaviour="greedy", predicted_rewards=np.zeros(3),
                                                consensus_rounds=2, objective=0.0, params={}, published={})),
                                (a, Phase(epoch=0, agent=i, episode=0, phase="consensus", round=7))]
        rng = RandomState(state=bytes(16), inc=bytes(15) + b"\x01", has_uint32=0, uinteger=0)
        actor = {
            f"{k}.{p}": np.zeros((2, 2) if p == "weight" else 2, dtype=np.float32) for k in "024" for p in ("weight", "bias")
        }
        plan[keys.actor(i)] = [(a, Actor(epoch=0, agent=i, episode=e, params=actor, epsilon=1.0, rng=rng)) for e in range(4)]
        plan[keys.trajectory(i)] = [("env", AgentTrajectory(
            epoch=0, agent=i, episode=e, states=np.zeros((2, n), dtype=np.float32), positions=np.zeros((2, n), dtype=np.int64),
            actions=np.zeros(1, dtype=np.int64), rewards=np.full((1, n), 100.0), terminated=True, rng=rng)) for e in range(4)]
    forged: dict[str, list[bytes]] = {}
    for key, items in plan.items():
        frames = forged.setdefault(key, [])
        for role, message in items:
            if role != mine.role:  # forgeries in the owner's name, and the insider in its own name on the owner's key
                frames += forger[role].seal(message, key)
                frames.append(own.seal(message, key, to=[r for r in roles if r in mine.send]))
    unsigned = msgpack.packb({"v": SCHEMA_VERSION, "kind": "control", "run": run_id, "from": "coordinator", "inc": 0, "seq": 1,
                              "body": {"command": "stop"}})
    nan_params = {"v": SCHEMA_VERSION, "kind": "params", "run": run_id, "from": "agent/0", "inc": 0, "seq": 1,
                  "body": {"epoch": 0, "agent": 0, "episode": 0, "round": 0,
                           "params": {"reward/0.weight": {"dtype": "<f8", "shape": [1], "data": np.array([np.nan]).tobytes()}}}}
    junk = [b"\x00garbage", b"\x93\x01\x02\x03", unsigned, unsigned + secrets.token_bytes(32),
            msgpack.packb(nan_params) + secrets.token_bytes(32)]
    # just over the frame limit (our size check drops it) and far over it (Zenoh itself drops it:
    # every session caps its receive max_message_size near the frame limit)
    oversized = [b"\x00" * (MAX_FRAME + 1024), b"\x00" * (MAX_FRAME + 1024 * 1024)]

    cfg = zenoh_config(listen=[], connect=[hub], mode="client", credentials=credentials)
    stats = {"sent": 0, "replayed": 0, "oversized": 0, "queries": 0, "replies": 0}
    overheard: list[tuple[str, bytes]] = []
    lock = threading.Lock()

    def overhear(sample: zenoh.Sample) -> None:
        if len(sample.payload) < 65536:
            with lock:
                overheard.append((str(sample.key_expr), sample.payload.to_bytes()))
                del overheard[:-200]

    with zenoh.open(cfg) as session:
        open(stop_file + ".connected", "w").close()
        sub = session.declare_subscriber(f"{keys.root}/**", overhear)
        deadline = time.monotonic() + seconds
        targets = list(forged)
        round_ = 0
        while time.monotonic() < deadline and not os.path.exists(stop_file):
            for key in targets:
                for frame in forged[key] + junk:
                    session.put(key, frame)
                    stats["sent"] += 1
            with lock:
                heard = list(overheard)
            for key, frame in heard[-40:]:
                session.put(key, frame)  # the same frame again: a replay
                session.put(targets[(round_ + len(frame)) % len(targets)], frame)  # on another key
                alias = key.replace("/agent/", "/agent/0", 1) if "/agent/" in key else key + "/x"
                session.put(alias, frame)  # on an alias of its key (agent/01 for agent/1)
                stats["replayed"] += 3
            if round_ % 10 == 0:
                for key in (keys.state, keys.params(0), keys.control):
                    for frame in oversized:
                        session.put(key, frame)
                        stats["oversized"] += 1
                for qkey, msg, role in ((keys.command, Command(op="inject", agent=0, behaviour="greedy"), "operator"),
                                        (keys.join, Join(role="agent/0", pid=1), "agent/0")):
                    for payload in (*forger[role].seal(msg, qkey), b"\x00junk"):
                        stats["queries"] += 1
                        stats["replies"] += sum(1 for r in session.get(qkey, payload=payload, timeout=2) if r.ok is not None)
            if round_ == 0:
                open(stop_file + ".flooding", "w").close()  # the flood is on: the test may start counting
            round_ += 1
            time.sleep(0.02)
        sub.undeclare()
    print(json.dumps(stats), flush=True)


if __name__ == "__main__":
    main()
