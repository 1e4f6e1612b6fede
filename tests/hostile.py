"""A hostile process for the security tests: it is on the run's bus but lacks the run's secret.

``python tests/hostile.py HUB RUN_ID AGENTS SECONDS STOP_FILE`` with the bus user and password in the
environment (``SWARM_TEST_BUS_USER`` / ``SWARM_TEST_BUS_PASSWORD``) floods every key of the run
for SECONDS (or until STOP_FILE exists) with garbage, unsigned and forged envelopes (sealed with a secret of its own),
oversized frames, NaN parameters, and replays of every frame it overhears (on the same key and
on other keys), and sends forged commands and joins to the coordinator's queryables. It prints
one JSON line of what it did and how many replies it got (there should be none).
"""

from __future__ import annotations

import json
import os
import secrets
import sys
import threading
import time

import msgpack
import numpy as np
import zenoh

from protocol.auth import MAX_FRAME, Sealer
from protocol.bus import zenoh_config
from protocol.keys import Keys
from protocol.messages import (
    SCHEMA_VERSION,
    Action,
    AgentReport,
    Command,
    Control,
    EpisodeData,
    Failure,
    Hello,
    Join,
    Parameters,
    Release,
    State,
)


def main() -> None:
    hub, run_id, agents, seconds = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
    stop_file = sys.argv[5]
    credentials = (os.environ["SWARM_TEST_BUS_USER"], os.environ["SWARM_TEST_BUS_PASSWORD"])
    keys = Keys(run_id)
    forger = {role: Sealer(secrets.token_bytes(32), run_id, role) for role in ("coordinator", "env", "tool", *(f"agent/{i}" for i in range(agents)))}
    n = agents
    forged = {
        keys.control: [forger["coordinator"].seal(Control(command="stop", reason="forged")),
                       forger["coordinator"].seal(Release(episode=1, epoch=0, behaviours=["greedy"] * n,
                                                          topology_name="forged", edges=[]))],
        keys.hello: [forger["env"].seal(Hello(role="env", pid=1, epoch=0))],
        keys.state: [forger["env"].seal(State(epoch=0, episode=e, t=t, positions=np.zeros((n, 2), dtype=np.int64), observation=np.zeros(n, dtype=np.float32),
                                              rewards=np.full(n, 100.0))) for e in range(4) for t in range(3)],
        keys.episode: [forger["env"].seal(EpisodeData(epoch=0, episode=0, positions=np.zeros((2, n, 2), dtype=np.int64),
                                                      actions=np.zeros((1, n), dtype=np.int64), rewards=np.zeros((1, n)),
                                                      terminated=True))],
        keys.failure: [forger["env"].seal(Failure(role="env", error="forged failure"))],
    }
    for i in range(n):
        a = f"agent/{i}"
        forged[keys.action(i)] = [forger[a].seal(Action(epoch=0, agent=i, episode=e, t=t, action=4)) for e in range(4) for t in range(3)]
        forged[keys.params(i)] = [forger[a].seal(Parameters(epoch=0, agent=i, episode=0, round=r, params={"reward/0.weight": np.zeros((2, 2))}))
                                  for r in range(4)]
        forged[keys.report(i)] = [forger[a].seal(AgentReport(epoch=0, agent=i, episode=0, behaviour="greedy",
                                                             predicted_rewards=np.zeros(3), consensus_rounds=2,
                                                             objective=0.0, params={}, published={}))]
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
                stats["replayed"] += 2
            if round_ % 10 == 0:
                for key in (keys.state, keys.params(0), keys.control):
                    for frame in oversized:
                        session.put(key, frame)
                        stats["oversized"] += 1
                for qkey, msg, role in ((keys.command, Command(op="inject", agent=0, behaviour="greedy"), "tool"),
                                        (keys.join, Join(role="agent/0", pid=1), "agent/0")):
                    for payload in (forger[role].seal(msg), b"\x00junk"):
                        stats["queries"] += 1
                        stats["replies"] += sum(1 for r in session.get(qkey, payload=payload, timeout=2) if r.ok is not None)
            round_ += 1
            time.sleep(0.02)
        sub.undeclare()
    print(json.dumps(stats), flush=True)


if __name__ == "__main__":
    main()
