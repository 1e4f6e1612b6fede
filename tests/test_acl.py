"""Per-role access control at a router (protocol.acl, `swarm credentials acl`, `swarm router --acl`).

Every role of a run logs in to the router as its own Zenoh user and may send on its own keys only:
an agent cannot publish on another agent's keys, the environment's or the coordinator's, a member
of another run cannot see or touch this run's keys, and only the coordinator answers commands.
On loopback; the router and the clients are separate processes (this one opens no session).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest
from swarmtools import SWARM, run

from consensus_swarm.protocol.acl import access_control, merged
from consensus_swarm.protocol.auth import Credentials, load_secret
from consensus_swarm.protocol.bus import free_port

PROBE = r"""
import json, sys, time, zenoh
endpoint, logins = sys.argv[1], json.loads(sys.argv[2])

def session(name):
    c = zenoh.Config()
    for k, v in {"mode": "client", "connect/endpoints": [endpoint], "connect/timeout_ms": 5000,
                 "scouting/multicast/enabled": False, "transport/shared_memory/enabled": False,
                 "transport/auth/usrpwd/user": logins[name][0], "transport/auth/usrpwd/password": logins[name][1]}.items():
        c.insert_json5(k, json.dumps(v))
    return zenoh.open(c)

S = {n: session(n) for n in logins}
R, remote = "swarm/R", zenoh.Locality.REMOTE
subs = {name: S[who].declare_subscriber(key, zenoh.handlers.FifoChannel(256), allowed_origin=remote)
        for name, who, key in (("params_at_agent1", "agent/1", f"{R}/agent/*/params"), ("control_at_env", "env", f"{R}/control"),
                               ("actions_at_env", "env", f"{R}/agent/*/action"), ("stranger", "stranger", f"{R}/**"))}
q = S["coordinator"].declare_queryable(f"{R}/command", lambda query: query.reply(f"{R}/command", b"answer"))
time.sleep(1.0)
sends = [("agent/0", "agent/0/params"), ("agent/0", "agent/1/params"), ("agent/0", "agent/1/action"),
         ("agent/0", "agent/0/action"),
         ("coordinator", "control"), ("operator", "control"), ("agent/0", "control"), ("env", "control"),
         ("stranger", "agent/0/params"), ("stranger", "control")]
# as the bus does: declared publishers, express, reliable, congestion control BLOCK
pubs = {(who, key): S[who].declare_publisher(f"{R}/{key}", congestion_control=zenoh.CongestionControl.BLOCK,
                                             reliability=zenoh.Reliability.RELIABLE, express=True) for who, key in sends}
time.sleep(0.5)
for _ in range(5):
    for (who, key), pub in pubs.items():
        pub.put(f"{who} on {key}".encode())
    time.sleep(0.1)
time.sleep(1.0)
got = {}
for name, sub in subs.items():
    seen = set()
    while (s := sub.try_recv()) is not None:
        seen.add(s.payload.to_bytes().decode())
    got[name] = sorted(seen)
got["answers"] = {who: [r.ok.payload.to_bytes().decode() for r in S[who].get(f"{R}/command", timeout=2) if r.ok is not None]
                  for who in ("operator", "agent/0")}
print(json.dumps(got))
for s in S.values():
    s.close()
"""


def test_each_role_may_send_on_its_own_keys_only():
    acl = access_control("R", 3)
    puts = {r["id"]: r["key_exprs"] for r in acl["rules"] if "put" in r["messages"] and r["flows"] == ["ingress"]}
    assert puts["R.agent-1.put"] == ["swarm/R/agent/1/**", "swarm/R/hello", "swarm/R/failure"]
    assert puts["R.env.put"] == ["swarm/R/env/**", "swarm/R/hello", "swarm/R/failure"]
    assert puts["R.coordinator.put"] == ["swarm/R/control"]
    assert "R.operator.put" not in puts  # the operator only queries
    assert all(k.startswith("swarm/R/") for r in acl["rules"] for k in r["key_exprs"])
    both = merged([acl, access_control("S", 2)])
    assert both["default_permission"] == "deny" and both["enabled"] is True
    with pytest.raises(ValueError, match="same run"):
        merged([acl, acl])


def test_a_router_with_per_role_access_control(clean, tmp_path):
    key = clean / "run.key"
    assert run("secret", str(key)).returncode == 0
    for r_id, users, acl in (("R", "r.users", "r.acl.json"), ("S", "s.users", "s.acl.json")):
        r = run("credentials", "acl", "--secret-file", str(key), "--run", r_id, "--agents", "3",
                "--users", str(clean / users), "-o", str(clean / acl))
        assert r.returncode == 0, r.stderr
    (clean / "users.txt").write_text((clean / "r.users").read_text() + (clean / "s.users").read_text())
    (clean / "users.txt").chmod(0o600)
    assert oct((clean / "r.users").stat().st_mode & 0o777) == "0o600"
    master, port = load_secret(key), free_port()
    with open(clean / "router.log", "w") as log:
        router = subprocess.Popen([*SWARM, "router", "--listen", f"tcp/127.0.0.1:{port}", "--users", str(clean / "users.txt"),
                                   "--acl", str(clean / "r.acl.json"), "--acl", str(clean / "s.acl.json")],
                                  stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 30
        while "router listening" not in (clean / "router.log").read_text():
            assert router.poll() is None and time.monotonic() < deadline, (clean / "router.log").read_text()
            time.sleep(0.1)
        logins = {role: Credentials.issue(master, "R", role, 3).router_login
                  for role in ("agent/0", "agent/1", "env", "coordinator", "operator")}
        logins["stranger"] = Credentials.issue(master, "S", "agent/0", 3).router_login  # a member of another run
        probe = subprocess.run([sys.executable, "-c", PROBE, f"tcp/127.0.0.1:{port}", json.dumps(logins)],
                               capture_output=True, text=True, timeout=60)
    finally:
        router.terminate()
        router.wait(timeout=10)
    assert probe.returncode == 0, probe.stderr
    got = json.loads(probe.stdout)
    assert got["params_at_agent1"] == ["agent/0 on agent/0/params"]  # not agent 0 on agent 1's key, nor the stranger
    assert got["actions_at_env"] == ["agent/0 on agent/0/action"]
    assert got["control_at_env"] == ["coordinator on control"]  # not the operator's, agent 0's or the stranger's
    assert got["stranger"] == []
    assert got["answers"] == {"operator": ["answer"], "agent/0": []}


def test_router_acl_options_are_checked(swarm, tmp_path):
    from conftest import assert_one_line_error

    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2]")
    users = tmp_path / "users"
    users.write_text("a:b\n")
    assert_one_line_error(swarm("router", "--acl", bad), "--acl", "--users")
    assert_one_line_error(swarm("router", "--acl", bad, "--users", users), "--acl", "swarm credentials acl")
    assert_one_line_error(swarm("router", "--users", tmp_path / "none"), "--users", "no such file")


