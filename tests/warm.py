"""A warm process that forks the suite's swarm runs and its studies' fork servers (swarmtools, conftest).

A fresh ``swarm run`` spends about half a second of a core starting, and its coordinator starts a
fork server as a fresh program that imports torch again (about 2 s more); a study run in the
test's own process (``swarm reproduce`` through typer's runner) starts one too. Over the suite's
few dozen of them, a good part of its time on 2 cores. This program is started once per test
worker (:class:`Warm`) and imports what a fork server does and the CLI. Then, per request:

* ``run``: it forks a child that runs a ``swarm`` command as the entry point would. The child is a
  fresh program's exact state but for those imports; it gets its own fork server forked from it
  at once (:func:`runtime.forkserver.prestart`, what a study's runs get), so the run's processes
  come from it as they come from a fresh fork server. A command that asks another arithmetic than
  the one this process imported with (``--arithmetic native``, a configuration's ``arithmetic:``,
  another environment) is refused with :data:`REFUSED`, and the caller starts it fresh.
* ``spawn``: the same, on pipes the worker passes, for :func:`swarmtools.start` (a run the test
  reads, signals and kills while it goes: :class:`WarmPopen` stands in for ``subprocess.Popen``,
  its exit code reported by this process, whose child it is).
* ``server``: it forks (twice) a fork server for the test worker, on the pipes the worker passes
  (``runtime.forkserver.serve_requests``, the loop of ``swarm fork-server``): the worker is a
  subreaper (a study in it made itself one), so the server becomes its child, exactly as the fresh
  ``swarm fork-server`` it stands in for (asked only for the portable arithmetic this process has).

What differs from a fresh program is only where the imports came from: the commands, the
coordinator, the bus, the fork server and every process of a run are the product's own code. The
other ways the suite starts ``swarm`` (``start``, the tests' own ``subprocess`` calls) are fresh
programs as before.

Protocol: one JSON object per message on a Unix sequenced-packet socket (file descriptors beside
it); each request has an ``id``, answered ``{"id", "pid"}`` once its child is forked; a ``run`` or
``spawn`` child's exit is reported ``{"exit": PID, "code"}``.
"""

from __future__ import annotations

import gc
import json
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

from consensus_swarm.runtime.forkserver import AdoptedChild

REFUSED = 99  # the child's exit code when the command must be a fresh program (its arithmetic)
TIMEOUT = 60.0  # seconds to wait for a fork's pid


def _command(request: dict, fds: list[int], main, channel: socket.socket) -> int:
    """In the forked child: become ``swarm ARGV`` (output to the request's files or pipes) and run it; its exit code."""
    from consensus_swarm.coordinator.children import swarm_command
    from consensus_swarm.runtime.arithmetic import PinError, in_force, pin_requested
    from consensus_swarm.runtime.forkserver import discard_prestarted, prestart, set_title

    channel.close()

    null = os.open(os.devnull, os.O_RDONLY)
    if request["kind"] == "spawn":  # as swarmtools.start's Popen: the test's pipes, Ctrl-C taken, its process group
        out, err = fds
        signal.signal(signal.SIGINT, signal.default_int_handler)
    else:  # as subprocess.run: a session of its own (killed as a group on a timeout)
        os.setsid()
        out = os.open(request["stdout"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        err = os.open(request["stderr"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    for fd, target in ((null, 0), (out, 1), (err, 2)):
        os.dup2(fd, target)
        os.close(fd)
    os.chdir(request["cwd"])
    os.environ.clear()
    os.environ.update(request["env"])
    argv = [str(a) for a in request["argv"]]
    try:
        pin_requested(argv)
    except PinError:
        return REFUSED
    if in_force() != "portable":
        return REFUSED
    os.environ["PYTHONUNBUFFERED"] = "1"
    set_title(" ".join([sys.executable, "-m", "consensus_swarm", *argv]))
    sys.argv = [swarm_command()[-1], *argv]  # (what its children's titles show, as a fresh server's do)
    prestart(main)
    try:
        main()
    except SystemExit as done:  # as the interpreter reports a SystemExit
        if done.code is None or isinstance(done.code, int):
            return done.code or 0
        print(done.code, file=sys.stderr)
        return 1
    finally:
        discard_prestarted()
    return 0


def _server(request: dict, fds: list[int], main, channel: socket.socket) -> int:
    """Fork (twice) a fork server on the pipes ``fds`` (its stdin, its stdout) for the requesting
    worker; the server's pid, once it is the worker's (the intermediate process has exited)."""
    from consensus_swarm.runtime.forkserver import fork_twice, serve_on, set_title

    def server() -> int:
        channel.close()
        log = os.open(request["stderr"], os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        os.dup2(log, 2)
        os.close(log)
        os.environ.clear()
        os.environ.update(request["env"])
        set_title(" ".join([sys.executable, "-m", "consensus_swarm", *request["argv"]]))
        return serve_on(fds[0], fds[1], int(request["coordinator"]), main)

    try:
        return fork_twice(server)
    finally:
        for fd in fds:
            os.close(fd)


def _send(channel: socket.socket, message: dict) -> None:
    channel.send(json.dumps(message).encode())


def serve(fd: int) -> int:
    import importlib

    from consensus_swarm.runtime.arithmetic import pin_from_environment
    from consensus_swarm.runtime.forkserver import fork_child, set_title

    set_title()  # (now, before a child changes its environment)
    pin_from_environment()  # as the entry point does, before torch
    from consensus_swarm.swarm.nodes import PRELOAD

    for name in PRELOAD:
        importlib.import_module(name)
    from consensus_swarm.swarm.cli import main

    gc.collect()
    gc.freeze()
    channel = socket.socket(fileno=fd)
    children: set[int] = set()
    while True:
        ready, _, _ = select.select([channel], [], [], 0.02 if children else None)
        for pid in list(children):  # (its own children only: a server's intermediate process is waited for at once)
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                children.discard(pid)
                _send(channel, {"exit": pid, "code": os.waitstatus_to_exitcode(status)})
        if not ready:
            continue
        data, fds, _, _ = socket.recv_fds(channel, 1 << 20, 2)
        if not data:
            return 0
        request = json.loads(data)
        if request["kind"] == "server":
            _send(channel, {"id": request["id"], "pid": _server(request, fds, main, channel)})
            continue
        pid = fork_child(lambda request=request, fds=fds: _command(request, fds, main, channel))
        for f in fds:
            os.close(f)
        children.add(pid)
        _send(channel, {"id": request["id"], "pid": pid})


def portable(args: tuple[str, ...], env: dict[str, str] | None = None) -> bool:
    """Whether ``swarm ARGS``, started from here now (in ``env``: this process's environment by
    default), computes with the portable arithmetic the warm process imported torch with (the
    command line, its configuration and the environment say so)."""
    from consensus_swarm.runtime.arithmetic import MODE_VARIABLE, PORTABLE, requested

    env = os.environ if env is None else env
    return (requested(list(args)) == "portable" and env.get(MODE_VARIABLE, "portable") == "portable"
            and all(env.get(k) == v for k, v in PORTABLE.items()))


class WarmPopen(AdoptedChild):
    """What :func:`swarmtools.start` returns from the warm process: the part of
    :class:`subprocess.Popen` the tests use (text pipes from its stdout and stderr, poll, wait,
    communicate, and the signals of :class:`runtime.forkserver.AdoptedChild`), its exit code as the
    warm process, its parent, reports it."""

    def __init__(self, pid: int, args: list[str], stdout, stderr) -> None:
        super().__init__(pid, args)
        self.stdout, self.stderr = stdout, stderr
        self._done = threading.Event()

    def _exited(self, code: int) -> None:
        self.returncode = code
        self._done.set()

    def poll(self) -> int | None:
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if not self._done.wait(timeout):
            raise subprocess.TimeoutExpired(self.args, timeout)
        return self.returncode

    def communicate(self, timeout: float | None = None) -> tuple[str, str]:
        texts = {}

        def read(name: str, stream) -> None:
            texts[name] = stream.read()

        streams = (("out", self.stdout), ("err", self.stderr))
        readers = [threading.Thread(target=read, args=pair, daemon=True) for pair in streams]
        for r in readers:
            r.start()
        self.wait(timeout)
        for r in readers:
            r.join(timeout)
        return texts.get("out", ""), texts.get("err", "")


class Warm:
    """The test worker's side: one warm process, started on first use. :meth:`run` is
    :func:`subprocess.run` of ``swarm ARGS`` with its output captured, :meth:`start` a
    :class:`WarmPopen` of it, :meth:`fork_server` a fork server's process for
    :class:`runtime.forkserver.ForkServer`; each None where the warm process cannot stand in for a
    fresh program (or is gone)."""

    def __init__(self) -> None:
        self.proc: subprocess.Popen | None = None
        self.channel: socket.socket | None = None
        self.lock = threading.Lock()  # one request at a time
        self.answers: dict[int, list] = {}  # request id -> [event, pid]
        self.handles: dict[int, WarmPopen] = {}
        self.exits: dict[int, int] = {}  # exits reported before their handle was made
        self.reports = threading.Lock()  # (handles and exits, between the reading thread and the rest)
        self.ids = 0

    def _start(self) -> socket.socket | None:
        if self.proc is None:
            mine, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            self.proc = subprocess.Popen([sys.executable, str(Path(__file__)), str(theirs.fileno())],
                                         pass_fds=[theirs.fileno()], stdin=subprocess.DEVNULL)
            theirs.close()
            self.channel = mine
            threading.Thread(target=self._read, daemon=True).start()
        return self.channel if self.proc.poll() is None else None

    def _read(self) -> None:
        assert self.channel is not None
        while True:
            try:
                data = self.channel.recv(1 << 16)
            except OSError:
                data = b""
            if not data:  # gone: nothing more will be reported
                for event, _ in list(self.answers.values()):
                    event.set()
                for handle in list(self.handles.values()):
                    if handle.returncode is None:
                        handle._exited(-signal.SIGKILL)
                return
            message = json.loads(data)
            if "exit" in message:
                with self.reports:
                    handle = self.handles.pop(message["exit"], None)
                    if handle is None:
                        self.exits[message["exit"]] = message["code"]
                if handle is not None:
                    handle._exited(message["code"])
            else:
                slot = self.answers[message["id"]]
                slot[1] = message["pid"]
                slot[0].set()

    def _ask(self, request: dict, fds: list[int]) -> int | None:
        """Send ``request`` (with ``fds``, which are closed here); the pid of what it forked, or None."""
        channel = self._start()
        if channel is None:
            for fd in fds:
                os.close(fd)
            return None
        self.ids += 1
        request["id"] = self.ids
        slot = self.answers[self.ids] = [threading.Event(), None]
        try:
            socket.send_fds(channel, [json.dumps(request).encode()], fds)
        finally:
            for fd in fds:
                os.close(fd)
        slot[0].wait(TIMEOUT)
        del self.answers[request["id"]]
        return slot[1]

    def _handle(self, pid: int, args: list[str], stdout, stderr) -> WarmPopen:
        handle = WarmPopen(pid, args, stdout, stderr)
        with self.reports:
            code = self.exits.pop(pid, None)
            if code is None:
                self.handles[pid] = handle
        if code is not None:
            handle._exited(code)
        return handle

    def _request(self, kind: str, args: tuple[str, ...]) -> dict:
        return {"kind": kind, "argv": list(args), "cwd": os.getcwd(), "env": dict(os.environ)}

    def run(self, args: tuple[str, ...], timeout: float) -> subprocess.CompletedProcess | None:
        if not portable(args):
            return None
        with tempfile.TemporaryDirectory(prefix="warm-") as tmp:
            out, err = Path(tmp) / "stdout", Path(tmp) / "stderr"
            with self.lock:
                pid = self._ask({**self._request("run", args), "stdout": str(out), "stderr": str(err)}, [])
                if pid is None:
                    return None
                handle = self._handle(pid, ["swarm", *args], None, None)
            try:
                code = handle.wait(timeout)
            except subprocess.TimeoutExpired:  # as subprocess.run does: kill it, wait for it, raise
                os.killpg(pid, signal.SIGKILL)
                handle.wait(TIMEOUT)
                raise subprocess.TimeoutExpired(["swarm", *args], timeout, out.read_text(), err.read_text()) from None
            if code == REFUSED:
                return None
            return subprocess.CompletedProcess(["swarm", *args], code, out.read_text(), err.read_text())

    def start(self, args: tuple[str, ...]) -> WarmPopen | None:
        """``swarm ARGS`` going on: as ``subprocess.Popen(..., stdout=PIPE, stderr=PIPE, text=True)``,
        or None if the warm process cannot stand in for a fresh program."""
        if not portable(args):
            return None
        out_r, out_w = os.pipe()
        err_r, err_w = os.pipe()
        with self.lock:
            pid = self._ask(self._request("spawn", args), [out_w, err_w])
            if pid is None:
                os.close(out_r)
                os.close(err_r)
                return None
            handle = self._handle(pid, ["swarm", *args], os.fdopen(out_r), os.fdopen(err_r))
        return handle

    def fork_server(self, argv: list[str], log_path: Path, env: dict[str, str]):
        """A fork server running ``swarm ARGV`` (``fork-server --state-dir DIR``) for this process,
        which must be a subreaper: the process as ``ForkServer.proc`` holds it, or None."""
        from consensus_swarm.runtime.forkserver import server_child

        if not portable((), env):
            return None
        requests, to_server = os.pipe()
        from_server, answers = os.pipe()
        request = {"kind": "server", "argv": argv, "stderr": str(log_path.absolute()), "env": env,
                   "coordinator": os.getpid()}
        with self.lock:
            pid = self._ask(request, [requests, answers])
        if pid is None:
            os.close(to_server)
            os.close(from_server)
            return None
        return server_child(pid, to_server, from_server)

    def close(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            assert self.channel is not None
            self.channel.shutdown(socket.SHUT_RDWR)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


if __name__ == "__main__":
    sys.exit(serve(int(sys.argv[1])))
