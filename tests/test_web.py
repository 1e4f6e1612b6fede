"""``swarm web``: the live page of a run, its token, its controls (the CLI's own code and messages)
and its one-line errors; the page in a real browser: tests/test_web_browser.py."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import queue
import re
import shutil
import socket
import subprocess
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from conftest import TINY, assert_one_line_error
from swarmtools import SWARM, run

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def chromium() -> str:
    if CHROMIUM is None:  # never skipped: .ci/run installs it
        pytest.fail("headless Chromium is not installed: apt-get install -y chromium (.ci/run does)")
    return CHROMIUM


@contextlib.contextmanager
def chromium_page():
    """A page of headless Chromium (driven by Playwright) and the list of the errors its scripts raise."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium(), args=["--no-sandbox"])
        try:
            page = browser.new_page()
            errors: list[str] = []
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            yield page, errors
        finally:
            browser.close()


class Lines:
    """The lines a process writes to standard output, read on a thread."""

    def __init__(self, stream) -> None:
        self.queue: queue.Queue = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, args=(stream,), daemon=True).start()

    def _read(self, stream) -> None:
        for line in stream:
            self.queue.put(line)
        self.queue.put(None)

    def url(self, timeout: float = 60) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.queue.get(timeout=max(deadline - time.monotonic(), 0.01))
            except queue.Empty:
                break
            if line is None:
                break
            self.seen.append(line)
            if (m := re.search(r"http://\S+", line)) is not None:
                return m.group(0)
        raise AssertionError(f"no URL within {timeout} s; output so far: {self.seen}")


def start_web(run_dir: Path, *args: str) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([*SWARM, "web", "--run", str(run_dir), "--port", "0", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        return proc, Lines(proc.stdout).url(30)
    except BaseException:
        stop(proc)
        raise


def stop(proc: subprocess.Popen) -> str:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.stderr.read() if proc.stderr else ""


def base_of(url: str) -> tuple[str, str]:
    base, token = url.split("/?token=")
    return base, token


def post(url: str, body: dict | bytes, token: str | None = None) -> tuple[int, dict]:
    data = body if isinstance(body, bytes) else json.dumps(body).encode()
    request = urllib.request.Request(url, data=data, method="POST", headers={"Content-Type": "application/json",
                                                                                 **({"X-Token": token} if token else {})})
    try:
        with urllib.request.urlopen(request, timeout=30) as response:
            return response.status, json.loads(response.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read() or b"{}")


def snapshot(base: str, token: str) -> dict:
    """The first server-sent event of the page's stream: the snapshot of the run."""
    with urllib.request.urlopen(f"{base}/stream?token={token}", timeout=30) as response:
        kind = None
        for raw in response:
            line = raw.decode().rstrip("\r\n")
            if line.startswith("event:"):
                kind = line.split(":", 1)[1].strip()
            elif line.startswith("data:") and kind == "snapshot":
                return json.loads(line.split(":", 1)[1])
    raise AssertionError("no snapshot")


def file_rows(out: Path, name: str) -> list[dict]:
    with open(out / name, newline="") as f:
        return list(csv.DictReader(f))


def assert_page_equals_files(episodes: list[dict], out: Path, n: int) -> None:
    """Every number of the page's episodes is the files' own (a cell read with float)."""
    rows = file_rows(out, "episodes.csv")
    cons = {(int(r["episode"]), r["net"], int(r["agent"])): r for r in file_rows(out, "consensus.csv")}
    assert episodes, "no episodes on the page"
    for ep in episodes:
        e = ep["episode"]
        mine = [r for r in rows if int(r["episode"]) == e]
        assert ep["rewards"] == [float(r["reward"]) for r in mine]
        assert ep["behaviours"] == [r["behaviour"] for r in mine]
        assert ep["team"] == float(np.mean([float(r["reward"]) for r in mine]))
        for net, values in ep["consensus"].items():
            for i in range(n):
                cell = cons[(e, net, i)]
                want = [None if cell[k] == "" else float(cell[k]) for k in ("disagreement", "distance_to_malicious")]
                assert [values["disagreement"][i], values["to_malicious"][i]] == want


def assert_numbers_rounded(page, out: Path) -> None:
    """The page's last-episode table and team reward are the files' numbers to 4 significant
    digits, as its curves' hover labels are (not 314.0976821221002)."""
    last, cells, team = page.evaluate("""() => [Number(document.getElementById('last-episode').textContent),
        [...document.querySelectorAll('#last tbody tr')].map((tr) => [...tr.cells].map((c) => c.textContent)),
        document.getElementById('team-reward').textContent]""")  # (at one moment: a live page moves on)
    rows = sorted((r for r in file_rows(out, "episodes.csv") if int(r["episode"]) == last), key=lambda r: int(r["agent"]))
    cons = {(r["net"], int(r["agent"])): r for r in file_rows(out, "consensus.csv") if int(r["episode"]) == last}
    assert len(cells) == len(rows) and team.endswith(f"(episode {last})"), (last, cells, team)

    def shown(text: str, value: str) -> None:
        assert (text == "-") if value == "" else float(text) == float(f"{float(value):.4g}"), (text, value)

    for i, (row, cell) in enumerate(zip(rows, cells, strict=True)):
        shown(cell[2], row["reward"])
        shown(cell[3], cons[("critic", i)]["disagreement"])
        shown(cell[4], cons[("critic", i)]["distance_to_malicious"])
    shown(team.split(" (episode")[0], str(float(np.mean([float(r["reward"]) for r in rows]))))


def assert_axis_titles_clear_of_legends(page) -> None:
    """No curve's legend covers its x or y axis title."""
    hits = page.evaluate("""() => [...document.querySelectorAll('.wide .plot')].map((el) => {
        const box = (sel) => { const e = el.querySelector(sel); return e ? e.getBoundingClientRect() : null; };
        const legend = box('.legend');
        const meets = (t) => legend !== null && t !== null && !(legend.right <= t.left || t.right <= legend.left ||
                                                                legend.bottom <= t.top || t.bottom <= legend.top);
        return [el.id, el.querySelector('.g-xtitle') !== null, meets(box('.g-xtitle')), meets(box('.g-ytitle'))]; })""")
    assert len(hits) == 4 and all(has_title for _, has_title, _, _ in hits), hits
    assert not [h for h in hits if h[2] or h[3]], hits


def test_controls_refuse_like_the_cli_and_the_page_equals_the_files(clean):
    """The page of a finished swarm run: its snapshot is the files' own numbers; each control refuses
    with the CLI's own line (an ended run, a bad uploaded graph); uploads beyond the limit get 413;
    in a browser its badge says "finished", its numbers are rounded as its curves' are and its axis
    titles are clear of the legends; --host other than 127.0.0.1 warns."""
    out = clean / "done"
    r = run("run", "--out", str(out), "--agents", "3", "--episodes", "2", "--steps", "10", "--no-progress",
            "--malicious", "0:byzantine", timeout=120)
    assert r.returncode == 0, r.stderr
    proc, url = start_web(out)
    try:
        base, token = base_of(url)
        data = snapshot(base, token)
        assert data["completed"] == 2 and data["meta"]["agents"] == 3
        assert data["status"]["state"] == "finished" and data["status"]["behaviours"][0] == "byzantine"
        assert_page_equals_files(data["episodes"], out, 3)
        assert sorted(tuple(e[:2]) for e in data["status"]["weights"]) == [(0, 1), (0, 2), (1, 2)]
        assert all(abs(e[2] - 1 / 3) < 1e-12 for e in data["status"]["weights"])
        # the same refusals as the CLI, word for word
        code, reply = post(f"{base}/api/inject", {"agent": 0, "behaviour": "cooperative"}, token)
        cli = run("inject", "--run", str(out), "--agent", "0", "--behaviour", "cooperative")
        assert code == 400 and cli.returncode == 2 and reply["error"] == cli.stderr.strip()
        code, reply = post(f"{base}/api/inject", {"agent": 0, "behaviour": "sneaky"}, token)
        cli = run("inject", "--run", str(out), "--agent", "0", "--behaviour", "sneaky")
        assert code == 400 and reply["error"] == cli.stderr.strip()
        code, reply = post(f"{base}/api/defend", {"aggregator": "mode"}, token)
        cli = run("defend", "--run", str(out), "--aggregator", "mode")
        assert code == 400 and reply["error"] == cli.stderr.strip()
        code, reply = post(f"{base}/api/rollout", {"mode": "sideways"}, token)
        cli = run("rollout", "--run", str(out), "--mode", "sideways")
        assert code == 400 and reply["error"] == cli.stderr.strip()
        bad = "agents: 3\nedges: [[0, 1]]\n"  # agent 2 is cut off
        (clean / "bad.yaml").write_text(bad)
        code, reply = post(f"{base}/api/topology", {"filename": "bad.yaml", "text": bad}, token)
        cli = subprocess.run([*SWARM, "topology", "apply", "bad.yaml", "--run", str(out)], capture_output=True, text=True,
                             cwd=clean, timeout=60)
        assert code == 400 and cli.returncode == 2 and reply["error"] == cli.stderr.strip(), (reply, cli.stderr)
        code, reply = post(f"{base}/api/topology", {"filename": "big.yaml", "text": "#" * 70000}, token)
        assert code == 413
        code, _ = post(f"{base}/api/topology", b"[1, 2]", token)
        assert code == 400
        assert post(f"{base}/api/topology", {"name": "ring-5"})[0] == 401
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(f"{base}/?token=wrong", timeout=10)
        assert refused.value.code == 403
        # in a browser: the page of a finished run says so, its numbers rounded, its axis titles clear
        with chromium_page() as (page, errors):
            page.goto(url, wait_until="domcontentloaded", timeout=90000)
            page.wait_for_function("document.getElementById('connection').textContent === 'finished'", timeout=40000)
            page.wait_for_function("window.swarmPlots.drawn.malicious !== undefined", timeout=40000)
            assert page.text_content("#run-state") == "finished"
            assert_numbers_rounded(page, out)
            assert_axis_titles_clear_of_legends(page)
            assert errors == []
        # the page and its assets are served from the installed packages
        with urllib.request.urlopen(url, timeout=10) as page:
            html = page.read().decode()
        assert "http://" not in html and "https://" not in html and "//" not in html.replace("://", "")
        for asset in ("/assets/plotly.min.js", "/static/app.js", "/static/style.css"):
            with urllib.request.urlopen(base + asset, timeout=10) as response:
                assert response.status == 200 and len(response.read()) > 1000
    finally:
        stop(proc)
    other, url = start_web(out, "--host", "127.0.0.2")
    try:
        assert url.startswith("http://127.0.0.2:")
    finally:
        err = stop(other)
    assert "warning: --host 127.0.0.2: the page and its controls are reachable from other machines" in err


def test_bad_input_is_one_line_and_exit_2(swarm, tmp_path):
    """No such run, a directory that is not a run, a port in use: one error line, exit 2."""
    assert_one_line_error(swarm("web", "--run", tmp_path / "nothing"), "--run", "no such directory")
    result = swarm("web", "--run", tmp_path)
    assert result.exit_code == 2
    assert_one_line_error(result, "not a run directory (no config.yaml")
    (tmp_path / "config.yaml").write_text("agents: [1\n")
    assert swarm("web", "--run", tmp_path).exit_code == 2
    run_dir = tmp_path / "tiny"
    swarm.ok("run", *TINY, "--out", run_dir)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        result = swarm("web", "--run", run_dir, "--port", port)
        assert result.exit_code == 2
        assert_one_line_error(result, f"--port {port}", "is in use")


def test_the_view_follows_a_rewritten_run(tmp_path, swarm):
    """A resume rewrites the CSV logs in place (fewer rows, a new file): the view starts again from
    the files, and an episode whose rows are not all written yet is not shown."""
    from consensus_swarm.webview.state import RunView

    out = tmp_path / "run"
    swarm.ok("run", *TINY, "--episodes", "3", "--out", out)
    view = RunView(out)
    first = view.poll()
    assert first is not None and [e["episode"] for e in first["episodes"]] == [0, 1, 2]
    assert view.poll() is None  # nothing new
    lines = (out / "episodes.csv").read_text().splitlines(keepends=True)
    tmp = out / "episodes.csv.tmp"
    tmp.write_text("".join(lines[:1 + 3 + 2]))  # header, episode 0, two rows of episode 1
    tmp.replace(out / "episodes.csv")
    again = view.poll()
    assert again["reset"] and [e["episode"] for e in again["episodes"]] == [0]
    with open(out / "episodes.csv", "a") as f:
        f.write(lines[6])
    update = view.poll()
    assert [e["episode"] for e in update["episodes"]] == [1] and update["completed"] == 2
    view.close()


@contextlib.contextmanager
def served(run_dir: Path, token: str):
    """The page of ``run_dir`` served in this process (uvicorn on a thread); yields its base URL."""
    import uvicorn

    from consensus_swarm.runtime.waits import wait_until
    from consensus_swarm.webview.server import create_app

    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    server = uvicorn.Server(uvicorn.Config(create_app(run_dir, token), log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    try:
        assert wait_until(lambda: server.started, 20)
        yield f"http://127.0.0.1:{sock.getsockname()[1]}"
    finally:
        server.should_exit = True
        thread.join(10)
        sock.close()


def test_a_fault_of_the_server_is_one_line_and_its_traceback_is_logged(tmp_path, swarm, monkeypatch, caplog):
    """A control that fails for a reason of ours (not a refusal) answers 500 with one line naming the
    exception, and logs its traceback; the page goes on serving. A control sent or waiting as the
    run ends (its end logged, its coordinator, which answers no more, still there) answers that the
    run has ended, in one line, at once: not after its timeout, nor 500."""
    from consensus_swarm.coordinator import client

    out = tmp_path / "run"
    swarm.ok("run", *TINY, "--out", out)

    def broken(*args, **kwargs):
        raise KeyError("episode")

    monkeypatch.setattr(client, "inject_behaviour", broken)
    with served(out, "t0k") as base:
        with caplog.at_level("ERROR", logger="swarm.web"):
            code, reply = post(f"{base}/api/inject", {"agent": 0, "behaviour": "greedy"}, "t0k")
        assert code == 500 and reply["ok"] is False
        assert reply["error"] == ("error: inject failed on the server (KeyError: 'episode'); its traceback is on the "
                                  "server's standard error")
        assert any(r.exc_info and r.exc_info[0] is KeyError for r in caplog.records)
        code, reply = post(f"{base}/api/rollout", {"mode": "sideways"}, "t0k")  # still serving
        assert code == 400 and reply["error"].startswith("error: --mode: unknown rollout")
        # the run as its coordinator (this process) sees its processes out after logging the end
        (out / "run.json").write_text(json.dumps({"run_id": "r", "hub": "tcp/127.0.0.1:9", "coordinator_pid": os.getpid()}))
        with open(out / "events.jsonl", "a") as f:
            f.write(json.dumps({"event": "finish", "episode": 2}) + "\n")
        monkeypatch.setattr(client, "inject_behaviour", lambda *a, **k: time.sleep(5))  # (no answer comes)
        monkeypatch.setattr(client, "switch_rollout", broken)
        started = time.monotonic()
        code, reply = post(f"{base}/api/inject", {"agent": 0, "behaviour": "greedy"}, "t0k")
        assert code == 409 and reply["error"] == f"error: --run {out}: the run has ended; a control can no longer change it"
        assert time.monotonic() - started < 2
        code, reply = post(f"{base}/api/rollout", {"mode": "lockstep"}, "t0k")  # an exception then is the end too
        assert code == 409 and "the run has ended" in reply["error"]


def test_a_session_kept_open_renews_its_sealer_within_the_coordinators_window(monkeypatch):
    """A command's number is its sealer's clock at its making, counted up: the page's session,
    open for the whole run, seals with a sealer renewed well within the window the coordinator
    takes commands in (else its questions were dropped as replays after a minute)."""
    from types import SimpleNamespace

    from consensus_swarm.coordinator import client
    from consensus_swarm.coordinator.commands import COMMAND_WINDOW_NS
    from consensus_swarm.protocol.messages import Command

    made: list[int] = []
    monkeypatch.setattr(client, "Sealer", lambda creds, incarnation: made.append(incarnation) or object())
    monkeypatch.setattr(client, "ask", lambda *args: SimpleNamespace(ok=True, data={"asked": len(made)}))
    connection = client.Connection.__new__(client.Connection)  # (its session is not needed here)
    connection.creds, connection.session, connection.key = None, None, "k"
    connection._new_sealer()
    connection._asking = threading.Lock()
    assert connection.ask(Command(op="status")) == {"asked": 1}
    connection._sealed_since -= client.Connection.SEALER_LIFE + 1
    assert connection.ask(Command(op="status")) == {"asked": 2}
    assert client.Connection.SEALER_LIFE < COMMAND_WINDOW_NS / 1e9 / 2
