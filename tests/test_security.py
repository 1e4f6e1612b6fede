"""Who may speak on a run's bus, end to end on loopback.

An outsider without credentials of the run cannot even connect to the coordinator's hub; a
hostile insider that holds one agent's credentials and floods every key with garbage, frames in
every other role's name, oversized and replayed frames changes no number of the run, and what it
sent shows up as rejected frames in the stats, the event log and ``swarm status``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from swarmtools import child_pid, episodes_done, events, finish, run, start, wait_for_episodes

from consensus_swarm.protocol.auth import Credentials, bus_credentials
from consensus_swarm.protocol.bus import zenoh_config

HERE = Path(__file__).parent
ARGS = ["--agents", "3", "--episodes", "12", "--steps", "40", "--no-progress"]


def wait_for_run_info(out: Path, proc: subprocess.Popen, timeout: float = 60) -> dict:
    deadline = time.monotonic() + timeout
    while not (out / "run.json").exists():
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.1)
    return json.loads((out / "run.json").read_text())


def wait_for_file(path: Path, hostile: subprocess.Popen, run: subprocess.Popen | None = None, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert hostile.poll() is None, hostile.communicate()
        assert run is None or run.poll() is None, "the run ended before the insider connected"
        assert time.monotonic() < deadline, f"no {path.name} within {timeout} s"
        time.sleep(0.05)


def client(hub: str, credentials=None) -> zenoh.Session:
    cfg = zenoh_config(listen=[], connect=[hub], mode="client", credentials=credentials)
    cfg.insert_json5("connect/timeout_ms", "1500")
    return zenoh.open(cfg)


@pytest.mark.long
def test_an_outsider_cannot_connect_to_the_hub(clean):
    out = clean / "run"
    proc = start("run", "--out", str(out), "--agents", "2", "--episodes", "500", "--steps", "40", "--no-progress")
    try:
        info = wait_for_run_info(out, proc)
        wait_for_episodes(out, 1, 2, proc)
        right = bus_credentials(Credentials.load(out / "credentials" / "env.cred").bus_password)
        client(info["hub"], right).close()  # with the run's credentials the hub lets a session in
        for credentials in (None, ("swarm", "guess"), ("intruder", right[1])):
            with pytest.raises(zenoh.ZError):
                client(info["hub"], credentials).close()
        assert proc.poll() is None
        proc.send_signal(signal.SIGINT)
        err = finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err


@pytest.mark.long
@pytest.mark.parametrize("rollout", ["environment", "lockstep"])
def test_a_hostile_process_on_the_bus_changes_nothing(clean, rollout):
    out = clean / "run"
    proc = start("run", "--out", str(out), *ARGS, "--liveness", "20", "--rollout", rollout)
    hostile = None
    try:
        info = wait_for_run_info(out, proc)
        wait_for_episodes(out, 1, 3, proc)  # the hub is up (run.json names its port before it listens)
        # the insider holds agent 1's credentials (as agent 1's own process does)
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE.parent), str(HERE)])}
        hostile = subprocess.Popen(
            [
                sys.executable,
                str(HERE / "hostile.py"),
                info["hub"],
                info["run_id"],
                "3",
                "300",
                str(clean / "stop"),
                str(out / "credentials" / "agent-1.cred"),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        # once the insider is connected, hold the environment until the flood is on: a slow start of the
        # insider must not let the run end first
        wait_for_file(clean / "stop.connected", hostile, proc)
        env_pid = child_pid(out, "env")
        os.kill(env_pid, signal.SIGSTOP)
        try:
            wait_for_file(clean / "stop.flooding", hostile)
        finally:
            os.kill(env_pid, signal.SIGCONT)
        wait_for_episodes(out, episodes_done(out, 3) + 2, 3, proc)
        # hold the environment (the run waits for it) and look at the run while the flood goes on
        env_pid = child_pid(out, "env")
        os.kill(env_pid, signal.SIGSTOP)
        try:
            time.sleep(1.0)
            status = run("status", "--run", str(out), "--json", timeout=30)
            assert status.returncode == 0, status.stderr
            seen = json.loads(status.stdout)["rejected"]
            assert seen.get("coordinator", {}).get("auth", 0) > 0, seen
        finally:
            os.kill(env_pid, signal.SIGCONT)
        err = finish(proc)
        assert proc.returncode == 0, err
        (clean / "stop").touch()
        flood, why = hostile.communicate(timeout=60)
        assert hostile.returncode == 0, why
    finally:
        if hostile is not None and hostile.poll() is None:
            hostile.kill()
            hostile.communicate()
        if proc.poll() is None:
            proc.kill()
    flood = json.loads(flood)
    assert flood["sent"] > 1000 and flood["replayed"] > 0 and flood["oversized"] > 0, flood
    assert flood["queries"] > 0 and flood["replies"] == 0, flood  # forged commands and joins get no answer
    ref = run("run", "--out", str(clean / "ref"), *ARGS, "--transport", "inproc")
    assert ref.returncode == 0, ref.stderr
    assert (out / "episodes.csv").read_text() == (clean / "ref" / "episodes.csv").read_text()
    stats = {role: json.loads((out / "logs" / f"{role}.stats.json").read_text()) for role in ("env", "agent-0", "agent-2")}
    for role, s in stats.items():
        assert s["rejected"].get("auth", 0) > 0, (role, s)
        assert s["rejected"].get("sender", 0) + s["rejected"].get("replay", 0) > 0, (role, s)
    assert stats["agent-0"]["rejected"].get("size", 0) > 0, stats["agent-0"]
    print("\nflood:", flood, "rejected:", {role: st["rejected"] for role, st in stats.items()})
    rejected = [e for e in events(out) if e["event"] == "rejected"]
    assert {e["process"] for e in rejected} >= {"coordinator", "env", "agent/0", "agent/1", "agent/2"}


def test_zenoh_reassembles_no_message_larger_than_a_frame():
    """Zenoh's own limit (1 GiB by default) would let a peer make every receiver buffer a huge
    message before the frame check; every session the bus opens is capped near the frame limit."""
    from consensus_swarm.protocol.auth import MAX_FRAME
    from consensus_swarm.protocol.bus import zenoh_config

    for mode in ("peer", "client"):
        cfg = zenoh_config(listen=[], connect=["tcp/127.0.0.1:7447"], mode=mode)
        assert json.loads(cfg.get_json("transport/link/rx/max_message_size")) == MAX_FRAME + 64 * 1024


def test_the_shipped_placeholder_passwords_are_refused(tmp_path):
    """deploy/zenoh's configs ship CHANGE-ME passwords; a deployment that kept them is refused
    before a session opens (the password, or a dictionary file that still holds one)."""
    from consensus_swarm.protocol.bus import zenoh_config

    shipped = Path(__file__).resolve().parents[1] / "deploy" / "zenoh"
    with pytest.raises(ValueError, match="usrpwd/password is the shipped placeholder"):
        zenoh_config(listen=[], connect=["tcp/127.0.0.1:7447"], mode="client", base=shipped / "client.json5")
    mine = tmp_path / "client.json5"
    mine.write_text((shipped / "client.json5").read_text().replace("CHANGE-ME-swarm-password", "s3cret-of-ours"))
    zenoh_config(listen=[], connect=["tcp/127.0.0.1:7447"], mode="client", base=mine)  # accepted
    users = tmp_path / "users.txt"
    users.write_text((shipped / "users.txt").read_text())
    router = tmp_path / "router.json5"
    router.write_text('{ transport: { auth: { usrpwd: { dictionary_file: "%s" } } } }' % users)
    with pytest.raises(ValueError, match="dictionary .* holds the shipped placeholder"):
        zenoh_config(listen=["tcp/127.0.0.1:0"], connect=[], base=router)
    users.write_text("swarm:s3cret-of-ours\n")
    zenoh_config(listen=["tcp/127.0.0.1:0"], connect=[], base=router)


def test_a_flood_of_authentic_frames_is_bounded_and_counted(monkeypatch):
    """An insider can seal as many valid frames as it likes; the receiver holds at most MAX_QUEUED
    unread and MAX_QUEUED unasked-for, drops the rest as "overflow", and still delivers what it is
    asked for."""
    import consensus_swarm.protocol.bus as busmod
    from consensus_swarm.protocol.auth import Credentials, Sealer
    from consensus_swarm.protocol.bus import Bus, free_port
    from consensus_swarm.protocol.messages import Parameters

    monkeypatch.setattr(busmod, "MAX_QUEUED", 8)
    secret, run = bytes(range(32)), "flood"
    port = free_port()
    bus = Bus(Credentials.issue(secret, run, "agent/2", 3), listen=[f"tcp/127.0.0.1:{port}"], connect=[])
    try:
        agent1 = Sealer(Credentials.issue(secret, run, "agent/1", 3))
        key = bus.keys.params(1)

        class Sample:
            def __init__(self, frame):
                self.key_expr, self.payload = key, zenoh.ZBytes(frame)

        def frame(r):
            return Parameters(epoch=0, agent=1, episode=0, round=r, params={"critic/0.weight": np.zeros((2, 2), np.float32)})

        kinds = (Parameters,)
        for r in range(100):
            bus._on_sample(Sample(agent1.seal(frame(r), key)), kinds, None, None)
        assert bus.pending == 8 and bus.rejected["overflow"] == 92
        # asking for the newest queued round stashes the others, within the bound
        got = bus.take(lambda m: m.round == 7, 1.0, "round 7")
        assert got.round == 7 and len(bus._stash) == 7
        for r in range(100, 120):
            bus._on_sample(Sample(agent1.seal(frame(r), key)), kinds, None, None)
        try:
            bus.take(lambda m: m.round == 10**6, 1.0, "nothing")
        except busmod.BusTimeout:
            pass
        assert len(bus._stash) <= 8 and bus.rejected["overflow"] > 92
    finally:
        bus.close()


def test_the_messages_a_receiver_holds_are_bounded_in_bytes_too(monkeypatch):
    """Besides the count, the frame bytes of every message held (queue and stash) are bounded:
    beyond MAX_QUEUED_BYTES a new one is dropped as "overflow"; taking messages frees their bytes."""
    import consensus_swarm.protocol.bus as busmod
    from consensus_swarm.protocol.auth import Credentials, Sealer
    from consensus_swarm.protocol.bus import Bus, free_port
    from consensus_swarm.protocol.messages import Parameters

    secret, run = bytes(range(32)), "bytes"
    bus = Bus(Credentials.issue(secret, run, "agent/2", 3), listen=[f"tcp/127.0.0.1:{free_port()}"], connect=[])
    try:
        agent1 = Sealer(Credentials.issue(secret, run, "agent/1", 3))
        key = bus.keys.params(1)

        def frame(r):
            return agent1.seal(Parameters(epoch=0, agent=1, episode=0, round=r,
                                          params={"critic/0.weight": np.zeros((64, 64), np.float32)}), key)

        size = len(frame(0))
        monkeypatch.setattr(busmod, "MAX_QUEUED_BYTES", 5 * size + size // 2)

        class Sample:
            def __init__(self, f):
                self.key_expr, self.payload = key, zenoh.ZBytes(f)

        for r in range(20):
            bus._on_sample(Sample(frame(r)), (Parameters,), None, None)
        assert bus.pending == 5 and bus.rejected["overflow"] == 15 and bus._held == 5 * size
        got = bus.take(lambda m: m.round == 4, 1.0, "round 4")  # the other four go to the stash, still held
        assert got.round == 4 and len(bus._stash) == 4 and bus._held == 4 * size
        bus.discard(lambda m: m.round < 2)
        assert len(bus._stash) == 2 and bus._held == 2 * size
        for r in range(20, 30):
            bus._on_sample(Sample(frame(r)), (Parameters,), None, None)
        assert bus._held <= 5 * size
    finally:
        bus.close()
