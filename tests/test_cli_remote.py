"""The multi-host commands' bad input: one ``error:`` line naming the option, and a non-zero exit."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
from conftest import assert_one_line_error

SMALL = ["--agents", "3", "--episodes", "2", "--steps", "15", "--no-progress"]


@pytest.fixture
def key(tmp_path, swarm):
    path = tmp_path / "run.key"
    swarm.ok("secret", path)
    return path


@pytest.fixture
def cred(tmp_path, swarm, key):
    path = tmp_path / "agent-0.cred"
    swarm.ok("credentials", "issue", "--secret-file", key, "--run", "x", "--agents", "3", "--role", "agent/0", "-o", path)
    return path


@pytest.mark.parametrize(
    "args, needles",
    [
        (["--spawn", "some", "--connect", "tcp/127.0.0.1:1"], ["--spawn", "'all', 'env' or 'none'"]),
        (["--spawn", "none"], ["--spawn none", "--connect", "swarm router"]),
        (["--spawn", "env"], ["--spawn env", "--connect"]),
        (["--run-id", "a/b"], ["--run-id", "letters"]),
        (["--connect", "localhost"], ["--connect", "tcp/"]),
        (["--join-timeout", "0", "--connect", "tcp/127.0.0.1:1"], ["--join-timeout"]),
        (["--zenoh-config", "/no/such.json5"], ["--zenoh-config", "no such file"]),
        (["--transport", "inproc", "--connect", "tcp/127.0.0.1:1"], ["--connect", "--transport zenoh"]),
        (["--listen", "tcp/127.0.0.1:7000", "--connect", "tcp/127.0.0.1:1"], ["--listen and --connect"]),
        (["--listen", "tcp/127.0.0.1:99999"], ["--listen", "1..65535"]),
        (["--connect", "tcp/127.0.0.1:0"], ["--connect", "1..65535"]),
    ],
)
def test_bad_run_options(swarm, tmp_path, args, needles):
    assert_one_line_error(swarm("run", "--out", tmp_path / "r", *SMALL, *args), *needles)
    assert not (tmp_path / "r" / "episodes.csv").exists()


def test_secret_files_on_the_command_line(swarm, tmp_path, key):
    assert_one_line_error(swarm("secret", key), str(key), "exists already")
    key.chmod(0o644)
    assert_one_line_error(swarm("run", "--out", tmp_path / "r", *SMALL, "--secret-file", key), "--secret-file", "chmod 600")
    assert_one_line_error(swarm("credentials", "issue", "--secret-file", key, "--run", "x", "--agents", "3", "--role", "env",
                                "-o", tmp_path / "env.cred"), "--secret-file", "chmod 600")


def test_credentials_on_the_command_line(swarm, tmp_path, key, cred):
    issue = ["credentials", "issue", "--secret-file", key, "--run", "x", "--agents", "3"]
    assert oct(cred.stat().st_mode & 0o777) == "0o600"
    assert_one_line_error(swarm(*issue, "--role", "agent/0", "-o", cred), str(cred), "exists already")
    assert_one_line_error(swarm(*issue, "--role", "agent/3", "-o", tmp_path / "a3"), "--role agent/3", "agents 0..2")
    assert_one_line_error(swarm(*issue, "--role", "tool", "-o", tmp_path / "t"), "--role", "not a role")
    assert_one_line_error(swarm(*issue[:-1], "0", "--role", "env", "-o", tmp_path / "t"), "--agents")
    assert_one_line_error(swarm(*issue[:4], "--run", "x/y", "--agents", "3", "--role", "env", "-o", tmp_path / "t"), "--run")
    base = ["--connect", "tcp/127.0.0.1:1", "--run", "x"]
    # another role's credentials, another run's, a missing file, a file others may read
    assert_one_line_error(swarm("agent", "--id", "1", *base, "--credentials", cred), "credentials of agent/0", "not of agent/1")
    assert_one_line_error(swarm("agent", "--id", "0", "--connect", "tcp/127.0.0.1:1", "--run", "y", "--credentials", cred),
                          "in run x, not of agent/0 in run y")
    assert_one_line_error(swarm("env", *base, "--credentials", tmp_path / "nope"), "--credentials", "swarm credentials issue")
    cred.chmod(0o644)
    assert_one_line_error(swarm("agent", "--id", "0", *base, "--credentials", cred), "chmod 600")
    bad = tmp_path / "bad.cred"
    bad.write_text('{"format": "swarm-credentials/1"}')
    bad.chmod(0o600)
    assert_one_line_error(swarm("agent", "--id", "0", *base, "--credentials", bad), "not a swarm credentials file")


def test_bad_child_options(swarm, cred):
    base = ["--connect", "tcp/127.0.0.1:1", "--credentials", str(cred)]
    assert_one_line_error(swarm("agent", "--id", "-1", "--run", "x", *base), "--id")
    assert_one_line_error(swarm("agent", "--id", "0", "--run", "x/y", *base), "--run")
    assert_one_line_error(swarm("env", "--run", "x", "--join-timeout", "-2", *base), "--join-timeout")
    assert_one_line_error(swarm("router", "--listen", "nowhere"), "--listen")
    assert_one_line_error(swarm("router", "--listen", "tcp/0.0.0.0:70000"), "--listen", "1..65535")


@pytest.mark.long
def test_an_agent_with_no_run_to_join_says_so(tmp_path, cred):
    started = time.monotonic()
    r = subprocess.run(
        [sys.executable, "-m", "consensus_swarm", "agent", "--id", "0", "--connect", "tcp/127.0.0.1:9", "--run", "x",
         "--credentials", str(cred), "--state-dir", str(tmp_path / "state"), "--join-timeout", "2"],
        capture_output=True, text=True, timeout=60,
    )
    assert r.returncode == 1
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("error: agent/0: could not join run x within 2 s") and "tcp/127.0.0.1:9" in last, r.stderr
    assert time.monotonic() - started < 30


@pytest.mark.long
def test_a_run_whose_processes_do_not_come_names_them(tmp_path, key):
    from consensus_swarm.protocol.bus import free_port

    hub = f"tcp/127.0.0.1:{free_port()}"
    router = subprocess.Popen([sys.executable, "-m", "consensus_swarm", "router", "--listen", hub],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        r = subprocess.run(
            [sys.executable, "-m", "consensus_swarm", "run", "--out", str(tmp_path / "r"), *SMALL, "--connect", hub,
             "--spawn", "none", "--run-id", "lonely", "--secret-file", str(key), "--join-timeout", "3", "--timeout", "3"],
            capture_output=True, text=True, timeout=120,
        )
    finally:
        router.terminate()
        router.wait(timeout=10)
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 2 and lines[0].startswith("run lonely waits for env, agent/0, agent/1, agent/2 (up to 3 s)"), r.stderr
    assert lines[1].startswith("error: no hello from env, agent/0, agent/1, agent/2 within"), r.stderr
    assert f"--connect {hub} --run lonely" in lines[1]
    # and without a router at all
    r = subprocess.run(
        [sys.executable, "-m", "consensus_swarm", "run", "--out", str(tmp_path / "r2"), *SMALL, "--connect", hub,
         "--spawn", "none", "--run-id", "lonely", "--secret-file", str(key), "--join-timeout", "1"],
        capture_output=True, text=True, timeout=120,
    )
    assert r.returncode != 0 and r.stderr.strip().splitlines()[-1].startswith(f"error: --connect {hub}: no router answered"), (
        r.stderr
    )
