"""A run that really crosses a network: Linux network namespaces joined by veth pairs.

The router and the coordinator live in one namespace, the environment in a second, the agents
in a third and a fourth. Each namespace reaches only the router's namespace, over its own
link and subnet (a star): every message between the environment and the agents is relayed by
the router, and no process uses loopback. The processes start in a scrambled order (agents
first, the router after the coordinator) and the run equals the same run in one process.
The namespaces, links and processes are removed afterwards, also when the test fails.
"""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from swarmtools import assert_nothing_left, issue, run

ARGS = ["--agents", "3", "--episodes", "4", "--steps", "30", "--seed", "7", "--no-progress"]

pytestmark = pytest.mark.skipif(
    os.geteuid() != 0 or shutil.which("ip") is None, reason="network namespaces need root and iproute2 (ip)"
)


def sh(*args: str) -> None:
    subprocess.run(args, check=True, capture_output=True, text=True, timeout=30)


class Network:
    """A star of namespaces around ``hub``: namespace ``name`` gets 10.<x>.<i>.2, the hub 10.<x>.<i>.1."""

    def __init__(self, leaves: list[str]) -> None:
        self.tag = secrets.token_hex(2)
        self.prefix = f"10.{200 + int(self.tag, 16) % 50}"
        self.hub = f"swt{self.tag}hub"
        self.names = {leaf: f"swt{self.tag}{leaf}" for leaf in leaves}
        self.address: dict[str, str] = {}
        self.hub_address: dict[str, str] = {}
        self.created: list[str] = []

    def __enter__(self) -> "Network":
        try:
            for ns in (self.hub, *self.names.values()):
                sh("ip", "netns", "add", ns)
                self.created.append(ns)
                sh("ip", "-n", ns, "link", "set", "lo", "up")
            for i, (leaf, ns) in enumerate(self.names.items(), start=1):
                a, b = f"v{self.tag}{i}h", f"v{self.tag}{i}l"
                sh("ip", "link", "add", a, "netns", self.hub, "type", "veth", "peer", "name", b, "netns", ns)
                self.hub_address[leaf], self.address[leaf] = f"{self.prefix}.{i}.1", f"{self.prefix}.{i}.2"
                sh("ip", "-n", self.hub, "addr", "add", f"{self.hub_address[leaf]}/24", "dev", a)
                sh("ip", "-n", ns, "addr", "add", f"{self.address[leaf]}/24", "dev", b)
                sh("ip", "-n", self.hub, "link", "set", a, "up")
                sh("ip", "-n", ns, "link", "set", b, "up")
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc) -> None:
        for ns in self.created:
            pids = subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True).stdout.split()
            for pid in pids:
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except ProcessLookupError:
                    pass
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        self.created.clear()

    def start(self, ns: str, log: Path, *args: str) -> subprocess.Popen:
        with open(log, "w") as f:
            return subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, "-m", "consensus_swarm", *args],
                                    stdout=f, stderr=subprocess.STDOUT, text=True)


@pytest.mark.long
def test_a_run_across_network_namespaces_equals_the_local_run(tmp_path):
    key = tmp_path / "run.key"
    assert run("secret", str(key)).returncode == 0
    cred: dict[str, Path] = {}
    for role in ("env", "agent/0", "agent/1", "agent/2"):
        cred[role] = issue(key, "nstest", 3, role, tmp_path / f"{role.replace('/', '-')}.cred")
    procs: list[subprocess.Popen] = []
    try:
        with Network(["env", "a", "b"]) as net:
            # the agents: 0 and 1 in one namespace, 2 in another, each with its own state directory
            def agent(i: int, leaf: str) -> subprocess.Popen:
                return net.start(
                    net.names[leaf],
                    tmp_path / f"agent-{i}.log",
                    "agent",
                    "--id",
                    str(i),
                    "--connect",
                    f"tcp/{net.hub_address[leaf]}:7447",
                    "--run",
                    "nstest",
                    "--credentials",
                    str(cred[f"agent/{i}"]),
                    "--state-dir",
                    str(tmp_path / f"host-{leaf}" / f"agent-{i}"),
                )

            procs += [agent(0, "a"), agent(1, "a"), agent(2, "b")]
            coordinator = net.start(net.hub, tmp_path / "coordinator.log", "run", "--out", str(tmp_path / "run"), *ARGS,
                                    "--connect", f"tcp/{net.hub_address['env']}:7447", "--spawn", "none",
                                    "--run-id", "nstest", "--secret-file", str(key), "--join-timeout", "120")
            procs.append(coordinator)
            time.sleep(1.0)
            procs.append(net.start(net.hub, tmp_path / "router.log", "router", "--listen", "tcp/0.0.0.0:7447"))
            procs.append(net.start(net.names["env"], tmp_path / "env.log", "env", "--connect",
                                   f"tcp/{net.hub_address['env']}:7447", "--run", "nstest", "--credentials", str(cred["env"]),
                                   "--state-dir", str(tmp_path / "host-env")))
            try:
                coordinator.wait(timeout=240)
            except subprocess.TimeoutExpired:
                pytest.fail("the run did not finish within 240 s:\n" + (tmp_path / "coordinator.log").read_text())
            log = (tmp_path / "coordinator.log").read_text()
            assert coordinator.returncode == 0, log
            for p in procs[:3] + procs[-1:]:  # the agents and the environment leave once the run is over
                assert p.wait(timeout=30) == 0, [(f.name, f.read_text()[-2000:]) for f in tmp_path.glob("*.log")]
            # the leaves cannot reach each other: only the router joins them
            probe = f"import socket; socket.create_connection(({net.address['env']!r}, 7447), timeout=1)"
            reach = subprocess.run(
                ["ip", "netns", "exec", net.names["a"], sys.executable, "-c", probe], capture_output=True, text=True
            )
            assert reach.returncode != 0 and "unreachable" in reach.stderr, reach.stderr
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    ref = run("run", "--out", str(tmp_path / "ref"), *ARGS, "--transport", "inproc")
    assert ref.returncode == 0, ref.stderr
    assert (tmp_path / "run" / "episodes.csv").read_text() == (tmp_path / "ref" / "episodes.csv").read_text()
    # every process kept its checkpoints on its own "host"
    for leaf, role in (("a", "agent-0"), ("a", "agent-1"), ("b", "agent-2")):
        assert (tmp_path / f"host-{leaf}" / role / "checkpoints" / role.replace("-", "-")).is_dir()
    assert (tmp_path / "host-env" / "checkpoints" / "env").is_dir()
    assert not subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout.count(f"swt{net.tag}")
    assert_nothing_left(tmp_path)
