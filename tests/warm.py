"""A warm process that forks the suite's ``swarm run`` and ``swarm resume`` commands (swarmtools.run).

A fresh ``swarm run`` spends about half a second of a core starting, and its coordinator starts a
fork server as a fresh program that imports torch again (about 2 s more): over the suite's few
dozen swarm runs, a good part of its time on 2 cores. This program is started once per test worker
(:class:`Warm`), imports what a fork server does and the CLI, and then, per request, forks a child
that runs the command as the ``swarm`` entry point would. The child is a fresh program's exact
state but for those imports; it gets its own fork server forked from it at once
(:func:`runtime.forkserver.prestart`, what a study's runs get), so the run's processes come from
it as they come from a fresh fork server. What differs from a fresh program is only where the
imports came from: the commands, the coordinator, the bus and every process of the run are the
product's own code. A command that asks another arithmetic than the one this process imported
with (``--arithmetic native``, a configuration's ``arithmetic:``, another environment) is refused
with :data:`REFUSED` and then started fresh by the caller. The other ways the suite starts
``swarm`` (``start``, the tests' own ``subprocess`` calls) are fresh programs as before.

Protocol, one JSON object per line: ``{"argv", "cwd", "env", "stdout", "stderr"}`` in; ``{"pid"}``
when the child is forked, then ``{"code"}`` when it has exited. When stdin closes, it exits.
"""

from __future__ import annotations

import gc
import json
import os
import select
import subprocess
import sys
import tempfile
import threading
import traceback
from pathlib import Path

REFUSED = 99  # the child's exit code when the command must be a fresh program (its arithmetic)
START_TIMEOUT = 60.0


def _child(request: dict, main) -> int:
    from consensus_swarm.runtime.arithmetic import PinError, in_force, pin_requested
    from consensus_swarm.runtime.forkserver import discard_prestarted, prestart

    os.setsid()
    null = os.open(os.devnull, os.O_RDONLY)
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
    try:
        import setproctitle

        setproctitle.setproctitle(" ".join([sys.executable, "-m", "consensus_swarm", *argv]))
    except Exception:  # noqa: BLE001 - a title is a courtesy to ps
        pass
    sys.argv = ["swarm", *argv]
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


def serve() -> int:
    from consensus_swarm.runtime.arithmetic import pin_from_environment

    pin_from_environment()  # as the entry point does, before torch
    import importlib

    from consensus_swarm.swarm.nodes import PRELOAD

    for name in PRELOAD:
        importlib.import_module(name)
    from consensus_swarm.swarm.cli import main

    gc.collect()
    gc.freeze()
    for line in sys.stdin.buffer:
        request = json.loads(line)
        pid = os.fork()
        if pid == 0:
            code = 1
            try:
                code = _child(request, main)
            except BaseException:  # noqa: BLE001 - into the command's stderr
                traceback.print_exc()
            finally:
                try:
                    sys.stdout.flush()
                    sys.stderr.flush()
                finally:
                    os._exit(code)
        os.write(1, (json.dumps({"pid": pid}) + "\n").encode())
        _, status = os.waitpid(pid, 0)
        os.write(1, (json.dumps({"code": os.waitstatus_to_exitcode(status)}) + "\n").encode())
    return 0


class Warm:
    """The test worker's side: one warm process, started on first use; :meth:`run` is
    :func:`subprocess.run` of ``swarm ARGS`` with its output captured, or None where the command
    must be a fresh program (or the warm process is gone)."""

    def __init__(self) -> None:
        self.proc: subprocess.Popen | None = None
        self.lock = threading.Lock()

    def _server(self) -> subprocess.Popen | None:
        if self.proc is None:
            self.proc = subprocess.Popen([sys.executable, str(Path(__file__))], stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE)
        return self.proc if self.proc.poll() is None else None

    def _answer(self, key: str, timeout: float) -> int | None:
        assert self.proc is not None and self.proc.stdout is not None
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        line = self.proc.stdout.readline() if ready else b""
        return json.loads(line)[key] if line else None

    def run(self, args: tuple[str, ...], timeout: float) -> subprocess.CompletedProcess | None:
        with self.lock, tempfile.TemporaryDirectory(prefix="warm-") as tmp:
            server = self._server()
            if server is None:
                return None
            out, err = Path(tmp) / "stdout", Path(tmp) / "stderr"
            request = {"argv": list(args), "cwd": os.getcwd(), "env": dict(os.environ), "stdout": str(out),
                       "stderr": str(err)}
            assert server.stdin is not None
            server.stdin.write((json.dumps(request) + "\n").encode())
            server.stdin.flush()
            pid = self._answer("pid", START_TIMEOUT)
            if pid is None:
                return None
            code = self._answer("code", timeout)
            if code is None:  # as subprocess.run does: kill it, wait for it, raise
                os.killpg(pid, 9)
                self._answer("code", START_TIMEOUT)
                raise subprocess.TimeoutExpired(["swarm", *args], timeout, out.read_text(), err.read_text())
            if code == REFUSED:
                return None
            return subprocess.CompletedProcess(["swarm", *args], code, out.read_text(), err.read_text())

    def close(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            assert self.proc.stdin is not None
            self.proc.stdin.close()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


if __name__ == "__main__":
    sys.exit(serve())
