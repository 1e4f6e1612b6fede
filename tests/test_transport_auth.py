"""The shipped Zenoh configs keep outsiders off the router: mutual TLS + user/password, and access control.

On loopback only. A router runs as ``swarm router --listen tls/127.0.0.1:PORT --zenoh-config
deploy/zenoh/router-tls.json5`` in a site directory made as deploy/README.md says (certificates
from deploy/certs/make-certs.sh, a users.txt dictionary, client-tls.json5 with the password filled
in), so the relative paths of the shipped configs resolve exactly as on a real host. Clients are
separate processes (a session is never opened in the test process, which must not fork after
opening one); each tries to open a client session with ``connect/timeout_ms`` 1500.
"""

from __future__ import annotations

import functools
import json
import os
import queue
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ZENOH_DIR = ROOT / "deploy" / "zenoh"
MAKE_CERTS = ROOT / "deploy" / "certs" / "make-certs.sh"
SWARM = Path(sys.executable).with_name("swarm")
PLACEHOLDER = "CHANGE-ME-swarm-password"
REFUSED, CONNECTED = 3, 0

# A client process: open a client session with CONFIG (or none: "-") to ENDPOINT, then
#   connect:  exit 0 if it opened, 3 if Zenoh refused;
#   exchange: also open a second session, subscribe there, publish from the first, exit 0 once
#             the sample came through the router (4 if it never did);
#   acl CONFIG2: as exchange between two CONFIG sessions, while a CONFIG2 session ("outsider")
#             publishes on the same key and subscribes to it; prints what each one received.
PROBE = r"""
import json, sys, time, zenoh
cfg_path, endpoint, action = sys.argv[1:4]

def session(path):
    c = zenoh.Config.from_file(path) if path != "-" else zenoh.Config()
    c.insert_json5("mode", '"client"')
    c.insert_json5("connect/endpoints", json.dumps([endpoint]))
    c.insert_json5("connect/timeout_ms", "1500")
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("transport/shared_memory/enabled", "false")
    return zenoh.open(c)

def drain(sub):
    got = []
    while (s := sub.try_recv()) is not None:
        got.append(s.payload.to_bytes().decode())
    return got

try:
    first = session(cfg_path)
except zenoh.ZError as exc:
    print("refused:", str(exc).splitlines()[0])
    sys.exit(3)
if action == "connect":
    first.close()
    print("connected")
    sys.exit(0)
key = "swarm/transport-test/ping"
remote = zenoh.Locality.REMOTE
second = session(cfg_path)
outsider = session(sys.argv[4]) if action == "acl" else None
sub = second.declare_subscriber(key, zenoh.handlers.FifoChannel(256), allowed_origin=remote)
osub = outsider.declare_subscriber(key, zenoh.handlers.FifoChannel(256), allowed_origin=remote) if outsider else None
got, ogot = [], []
deadline = time.monotonic() + 10
while time.monotonic() < deadline and "member" not in got:
    first.put(key, b"member", congestion_control=zenoh.CongestionControl.BLOCK)
    if outsider:
        outsider.put(key, b"outsider", congestion_control=zenoh.CongestionControl.BLOCK)
    time.sleep(0.05)
    got += drain(sub)
if outsider:  # routes are up (the member's sample came through): give the outsider's a fair chance
    for _ in range(10):
        outsider.put(key, b"outsider", congestion_control=zenoh.CongestionControl.BLOCK)
        first.put(key, b"member", congestion_control=zenoh.CongestionControl.BLOCK)
        time.sleep(0.05)
    time.sleep(0.5)
    got += drain(sub)
    ogot += drain(osub)
    osub.undeclare()
    outsider.close()
sub.undeclare()
second.close()
first.close()
print(json.dumps({"member_got": sorted(set(got)), "outsider_got": sorted(set(ogot))}))
sys.exit(0 if "member" in got else 4)
"""

# Two peers with peer.json5 (mutual TLS both ways, user/password both ways, no router): the second
# connects to the first's listen endpoint; a sample crosses. Exit 0 if it did, 3 if refused.
PEER_PROBE = r"""
import json, sys, time, zenoh
cfg_path, port = sys.argv[1], sys.argv[2]

def peer(listen, connect):
    c = zenoh.Config.from_file(cfg_path)
    c.insert_json5("mode", '"peer"')
    c.insert_json5("listen/endpoints", json.dumps(listen))
    c.insert_json5("connect/endpoints", json.dumps(connect))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("transport/shared_memory/enabled", "false")
    return zenoh.open(c)

a = peer([f"tls/127.0.0.1:{port}"], [])
try:
    b = peer(["tls/127.0.0.1:0"], [f"tls/127.0.0.1:{port}"])
except zenoh.ZError as exc:
    print("refused:", str(exc).splitlines()[0])
    sys.exit(3)
sub = a.declare_subscriber("swarm/peer-test", zenoh.handlers.FifoChannel(16))
got, deadline = None, time.monotonic() + 10
while got is None and time.monotonic() < deadline:
    b.put("swarm/peer-test", b"hi", congestion_control=zenoh.CongestionControl.BLOCK)
    time.sleep(0.05)
    got = sub.try_recv()
peers = len(list(b.info.peers_zid()))
sub.undeclare()
b.close()
a.close()
print(json.dumps({"got": got is not None, "peers": peers}))
sys.exit(0 if got is not None else 4)
"""

# Stands in for `swarm router` if this checkout has none: the same session set-up (the config file
# as base; mode, listen endpoints, multicast scouting and shared memory set on top) and output.
ROUTER_STAND_IN = r"""
import json, signal, sys, threading, zenoh
listen, cfg_path = sys.argv[1], sys.argv[2]
c = zenoh.Config.from_file(cfg_path)
c.insert_json5("mode", '"router"')
c.insert_json5("listen/endpoints", json.dumps([listen]))
c.insert_json5("connect/endpoints", "[]")
c.insert_json5("scouting/multicast/enabled", "false")
c.insert_json5("transport/shared_memory/enabled", "false")
stop = threading.Event()
signal.signal(signal.SIGTERM, lambda *_: stop.set())
signal.signal(signal.SIGINT, lambda *_: stop.set())
with zenoh.open(c):
    print("router listening on", listen, flush=True)
    while not stop.wait(0.2):
        pass
"""


@functools.cache
def has_swarm_router() -> bool:
    if not SWARM.exists():
        return False
    r = subprocess.run([str(SWARM), "router", "--help"], check=False, capture_output=True, text=True, timeout=60)
    return r.returncode == 0 and "--zenoh-config" in r.stdout



def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _kill(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


class Router:
    """A router process in ``site``, started with ``config`` and listening on ``endpoint``."""

    def __init__(self, site: Path, config: Path, endpoint: str) -> None:
        if has_swarm_router():
            cmd = [str(SWARM), "router", "--listen", endpoint, "--zenoh-config", str(config)]
        else:
            warnings.warn("no `swarm router` in this checkout: a stand-in router process is used")
            cmd = [sys.executable, "-c", ROUTER_STAND_IN, endpoint, str(config)]
        self.endpoint = endpoint
        self.lines: queue.Queue[str] = queue.Queue()
        self.output: list[str] = []
        self.proc = subprocess.Popen(cmd, cwd=site, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     start_new_session=True)
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.put(line)

    def wait_ready(self, timeout: float = 60) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.2)
            except queue.Empty:
                if self.proc.poll() is not None:
                    break
                continue
            self.output.append(line)
            if "router listening on" in line:
                return
        raise AssertionError(f"router did not start (exit {self.proc.poll()}): {''.join(self.output)}")

    def stop(self) -> None:
        _kill(self.proc)

    def all_output(self) -> str:
        """Everything the (ended) router printed."""
        self.reader.join(timeout=10)
        while not self.lines.empty():
            self.output.append(self.lines.get())
        return "".join(self.output)


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """A site directory as deploy/README.md makes one: certs/, users.txt, client configs with passwords."""
    site = tmp_path_factory.mktemp("site")
    r = subprocess.run(["bash", str(MAKE_CERTS), str(site / "certs"), "127.0.0.1", "localhost"], check=False,
                       capture_output=True, text=True, timeout=60, env={**os.environ, "CLIENTS": "client"})
    assert r.returncode == 0, r.stdout + r.stderr
    password, outsider_password = secrets.token_hex(16), secrets.token_hex(16)
    users = (ZENOH_DIR / "users.txt").read_text().replace(PLACEHOLDER, password)
    users = "".join(line + "\n" for line in users.splitlines() if not line.startswith("operator:"))
    (site / "users.txt").write_text(users + f"outsider:{outsider_password}\n")
    for name in ("client-tls.json5", "client.json5"):
        text = (ZENOH_DIR / name).read_text()
        assert PLACEHOLDER in text, name
        (site / name).write_text(text.replace(PLACEHOLDER, password))
    text = (ZENOH_DIR / "client-tls.json5").read_text()
    (site / "wrong-password.json5").write_text(text.replace(PLACEHOLDER, "not-" + password))
    (site / "outsider.json5").write_text(
        text.replace(PLACEHOLDER, outsider_password).replace('user: "swarm"', 'user: "outsider"')
    )
    assert 'user: "outsider"' in (site / "outsider.json5").read_text()
    # CA and password, but no client certificate.
    (site / "ca-only.json5").write_text(json.dumps({
        "transport": {"link": {"tls": {"root_ca_certificate": "certs/ca.pem"}},
                      "auth": {"usrpwd": {"user": "swarm", "password": password}}}}))
    for f in site.iterdir():
        if f.suffix == ".json5" or f.name == "users.txt":
            f.chmod(0o600)
    return site


@pytest.fixture(scope="module")
def tls_router(site):
    router = Router(site, ZENOH_DIR / "router-tls.json5", f"tls/127.0.0.1:{free_port()}")
    try:
        router.wait_ready()
        yield router
    finally:
        router.stop()


def probes(site: Path, *runs: tuple[str, str, str], timeout: float = 40) -> list[subprocess.CompletedProcess]:
    """Run client probes (config, endpoint, action...) in parallel; every one is reaped, also on failure."""
    procs = [subprocess.Popen([sys.executable, "-c", PROBE, *args], cwd=site, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, start_new_session=True) for args in runs]
    results = []
    try:
        deadline = time.monotonic() + timeout
        for args, proc in zip(runs, procs):
            try:
                out, err = proc.communicate(timeout=max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                proc.kill()
                out, err = proc.communicate()
                raise AssertionError(f"probe {args} hung: {out} {err}")
            results.append(subprocess.CompletedProcess(args, proc.returncode, out, err))
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    return results


def test_outsiders_are_refused(site, tls_router):
    port = tls_router.endpoint.rsplit(":", 1)[1]
    cases = {
        "no TLS config at all": ("-", tls_router.endpoint, "connect"),
        "password but no TLS config (client.json5)": ("client.json5", tls_router.endpoint, "connect"),
        "CA but no client certificate": ("ca-only.json5", tls_router.endpoint, "connect"),
        "client certificate, wrong password": ("wrong-password.json5", tls_router.endpoint, "connect"),
        "plain TCP to the TLS port": ("client.json5", f"tcp/127.0.0.1:{port}", "connect"),
        # control: the probe can connect at all (with the right material)
        "right certificate and password": ("client-tls.json5", tls_router.endpoint, "connect"),
    }
    results = dict(zip(cases, probes(site, *cases.values())))
    for name, r in results.items():
        want = CONNECTED if name == "right certificate and password" else REFUSED
        assert r.returncode == want, f"{name}: exit {r.returncode}, {r.stdout} {r.stderr}"
    assert tls_router.proc.poll() is None, "the router died"


def test_authorised_clients_exchange_through_the_router(site, tls_router):
    (r,) = probes(site, ("client-tls.json5", tls_router.endpoint, "exchange"))
    assert r.returncode == 0, r.stdout + r.stderr
    assert json.loads(r.stdout.splitlines()[-1])["member_got"] == ["member"]


def test_a_tls_router_refuses_a_plain_tcp_listen_endpoint(site):
    """router-tls.json5 allows TLS links only: `--listen tcp/...` fails at start, it never opens in clear."""
    router = Router(site, ZENOH_DIR / "router-tls.json5", f"tcp/127.0.0.1:{free_port()}")
    try:
        router.proc.wait(timeout=60)
    finally:
        router.stop()
    text = router.all_output()
    assert router.proc.returncode not in (0, None), text
    assert "router listening on" not in text, text


def test_access_control_keeps_other_users_off_swarm_keys(site):
    """router-tls-acl.json5: a user of the dictionary who is not a swarm member, with a valid certificate,
    connects but can neither publish to nor receive from swarm/**."""
    router = Router(site, ZENOH_DIR / "router-tls-acl.json5", f"tls/127.0.0.1:{free_port()}")
    try:
        router.wait_ready()
        (r,) = probes(site, ("client-tls.json5", router.endpoint, "acl", "outsider.json5"))
        assert r.returncode == 0, r.stdout + r.stderr
        result = json.loads(r.stdout.splitlines()[-1])
        assert result == {"member_got": ["member"], "outsider_got": []}, result
    finally:
        router.stop()


def test_router_material_is_not_needed_by_clients(site, tls_router):
    """What deploy/README.md copies to an agent host suffices: ca.pem, client.pem, client-key.pem."""
    host_b = site / "host-b"
    (host_b / "certs").mkdir(parents=True)
    for name in ("ca.pem", "client.pem", "client-key.pem"):
        shutil.copy2(site / "certs" / name, host_b / "certs" / name)
    shutil.copy2(site / "client-tls.json5", host_b / "client-tls.json5")
    (r,) = probes(host_b, ("client-tls.json5", tls_router.endpoint, "connect"))
    assert r.returncode == CONNECTED, r.stdout + r.stderr


def test_peers_link_with_mutual_tls_and_passwords(site):
    """peer.json5: two peers (no router) link with client certificates (serverAuth too: each one also
    listens) and user/password, both ways."""
    peer_cfg = (ZENOH_DIR / "peer.json5").read_text()
    password = (site / "client-tls.json5").read_text().split('password: "', 1)[1].split('"', 1)[0]
    (site / "peer.json5").write_text(peer_cfg.replace(PLACEHOLDER, password))
    ok = subprocess.run([sys.executable, "-c", PEER_PROBE, "peer.json5", str(free_port())], check=False, cwd=site,
                        capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert json.loads(ok.stdout.splitlines()[-1]) == {"got": True, "peers": 1}



@pytest.mark.long
def test_a_whole_run_over_mutual_tls(site, tls_router, tmp_path):
    """The swarm itself over the shipped TLS configs: every process a TLS client of the router,
    started in the site directory; `swarm status` works from elsewhere; same numbers as in one process."""
    from swarmtools import SWARM as SWARM_MODULE
    from swarmtools import assert_nothing_left, run, wait_for_episodes

    out = tmp_path / "run"
    args = ["--agents", "3", "--episodes", "20", "--steps", "40", "--no-progress"]
    proc = subprocess.Popen([*SWARM_MODULE, "run", "--out", str(out), *args, "--connect", tls_router.endpoint,
                             "--zenoh-config", "client-tls.json5"], cwd=site, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        wait_for_episodes(out, 2, 3, proc)
        status = subprocess.run([*SWARM_MODULE, "status", "--run", str(out), "--json"], cwd="/", capture_output=True,
                                text=True, timeout=60, env={**os.environ, "PYTHONPATH": str(ROOT)})
        assert status.returncode == 0, status.stderr
        assert all(p["alive_on_bus"] for p in json.loads(status.stdout)["processes"].values())
        _, err = proc.communicate(timeout=180)
        assert proc.returncode == 0, err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    info = json.loads((out / "run.json").read_text())
    assert info["hub"].startswith("tls/") and not info["embedded_hub"] and info["zenoh_config"].endswith("client-tls.json5")
    ref = run("run", "--out", str(tmp_path / "ref"), *args, "--transport", "inproc")
    assert ref.returncode == 0, ref.stderr
    assert (out / "episodes.csv").read_text() == (tmp_path / "ref" / "episodes.csv").read_text()
    assert_nothing_left(tmp_path)
