"""A fork server for the processes a coordinator starts on its own host (``swarm fork-server``).

Started as a fresh program, a fork server imports what the children need (numpy, torch, the Zenoh
module, the agent and environment code) once, freezes those objects out of the garbage
collector's reach, and then forks one child per request. A forked child shares every page it
does not write with the server and its siblings (copy-on-write), where a fresh program holds its
own copy of torch's Python heap, and it starts in milliseconds instead of the seconds that
importing torch takes (docs/benchmarks.md). The server never opens a Zenoh session: a process
must not fork after it has opened one (its threads and sockets do not survive a fork).

A child is forked twice, so that it becomes the coordinator's own child, exactly as a fresh
program started by :func:`coordinator.children.launch` is: the coordinator is a *subreaper*
(Linux ``PR_SET_CHILD_SUBREAPER``, :func:`runtime.lifecycle.become_subreaper`), the intermediate process
exits at once, and the child, once
reparented, asks for its parent-death signal from the coordinator. So the coordinator waits for
it, reads its exit status and signals it as it does any child, and the child outlives the fork
server should that one die. It is set up as a fresh program is: a session of its own, stdin from
``/dev/null``, stdout and stderr appended to its log, and its command line shown as the ``swarm``
command it runs (``ps``, ``pgrep``); it then runs that command's code in-process.

The protocol, one JSON object per line: the coordinator writes ``{"argv", "log", "append",
"parent_death", "prestart"}`` on the server's stdin; the server answers ``{"pid"}`` (or
``{"error"}``), in order; ``{"stderr", "title"}`` sends the server's own errors to a file and names
it in ``ps`` (answered ``{"ok"}``). When its stdin closes, the server exits.

A child that will itself coordinate a run (``prestart``: a study's ``swarm run``) gets its own fork
server before its command starts (:func:`prestart`): a copy of itself, forked while it is still
single-threaded and holds neither files nor a Zenoh session, which has everything imported
already. Its coordinator takes that one (:meth:`ForkServer.prestarted`) instead of starting a
fresh program that imports torch again (about 2 s of a core per run).
"""

from __future__ import annotations

import gc
import importlib
import json
import os
import select
import signal
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable
from pathlib import Path

from consensus_swarm.runtime.lifecycle import PARENT_DEATH_ENV

PRESTARTED_LINE = "fork server forked from its coordinator"  # its log's first line, where it was (prestart)
ANSWER_TIMEOUT = 30.0  # seconds to wait for the server to say a child's pid
ADOPTION_TIMEOUT = 10.0  # seconds a forked child waits to be the coordinator's


# ------------------------------------------------------------------ server
def _write(fd: int, message: dict) -> None:
    try:
        os.write(fd, (json.dumps(message) + "\n").encode())
    except OSError:  # the coordinator has gone; the server goes with it (parent death)
        pass


def set_title(title: str | None = None) -> None:
    """Show ``title`` for this process in ``ps`` and ``pgrep`` (None: its own title again, which
    claims the environment's memory for titles before a child changes its environment); a title is
    a courtesy to ps, never a reason to fail."""
    try:
        import setproctitle

        setproctitle.setproctitle(setproctitle.getproctitle() if title is None else title)
    except Exception:  # noqa: BLE001 - (see the doc)
        pass


def _child(request: dict, coordinator: int, entry: Callable[[], None]) -> int:
    """In the forked child: become the process ``request`` asks for, wait to be ``coordinator``'s
    child, and run it (``entry``: the program's main, which reads ``sys.argv``); its exit code."""
    os.setsid()
    flags = os.O_WRONLY | os.O_CREAT | (os.O_APPEND if request.get("append", True) else os.O_TRUNC)
    log = os.open(request["log"], flags, 0o644)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.dup2(log, 1)
    os.dup2(log, 2)
    os.close(log)
    os.close(null)
    argv = [str(a) for a in request["argv"]]
    deadline = time.monotonic() + ADOPTION_TIMEOUT
    while os.getppid() != coordinator:  # the intermediate process exits at once
        if time.monotonic() > deadline:
            print(f"error: the fork server's child was not adopted by the coordinator (pid {coordinator})", file=sys.stderr)
            return 1
        time.sleep(0.001)
    os.environ.update({"PYTHONUNBUFFERED": "1", PARENT_DEATH_ENV: f"{int(request.get('parent_death', 9))}:{coordinator}"})
    set_title(" ".join([sys.executable, sys.argv[0], *argv]))
    sys.argv = [sys.argv[0], *argv]
    if request.get("prestart"):
        prestart(entry)
    try:
        entry()
    except SystemExit as done:
        code = done.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    finally:
        discard_prestarted()
    return 0


def _spawn(request: dict, coordinator: int, entry: Callable[[], None]) -> int:
    """Fork the child of ``request`` (twice, see the module's doc); its pid."""
    return fork_twice(lambda: _child(request, coordinator, entry))


def fork_child(body: Callable[[], int]) -> int:
    """Fork a child that runs ``body`` and exits with its code, never returning into the caller
    (a traceback to its stderr if it raises); its pid."""
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            code = body()
        except BaseException:  # noqa: BLE001 - whatever it was, it goes to its stderr (its log)
            traceback.print_exc()
        finally:
            try:
                sys.stdout.flush()
                sys.stderr.flush()
            finally:
                os._exit(code)
    return pid


def fork_twice(body: Callable[[], int]) -> int:
    """Fork a process that runs ``body`` and exits with its code (a traceback to its stderr if it
    raises), through an intermediate process that exits at once, so that it becomes the child of
    this process's nearest subreaper; its pid, once the intermediate process has exited."""
    read, write = os.pipe()
    middle = os.fork()
    if middle == 0:
        code = 1
        try:
            os.close(read)

            def proper() -> int:  # (the pipe is the intermediate process's to write)
                os.close(write)
                return body()

            pid = fork_child(proper)
            os.write(write, str(pid).encode())
            code = 0
        finally:
            os._exit(code)
    os.close(write)
    try:
        answer = os.read(read, 64)
    finally:
        os.close(read)
        os.waitpid(middle, 0)
    if not answer:
        raise OSError("the intermediate process could not fork")
    return int(answer)


def serve(preload: Iterable[str], entry: str) -> int:
    """The fork server's loop (``swarm fork-server``) on stdin and stdout: import the modules of
    ``preload`` and the program's main ``entry`` (``MODULE:FUNCTION``), then fork a child running
    it per request, for the coordinator (the parent)."""
    coordinator = os.getppid()
    set_title()  # (now, before any child changes its environment)
    for name in preload:
        importlib.import_module(name)
    module, _, function = entry.partition(":")
    main = getattr(importlib.import_module(module), function)
    gc.collect()
    gc.freeze()  # the children's collections then never touch (and so never copy) the preloaded objects
    return serve_requests(coordinator, main)


def serve_requests(coordinator: int, main: Callable[[], None]) -> int:
    """Fork a child running ``main`` for each request on stdin, for ``coordinator``; 0 when stdin closes."""
    buffer = b""
    while True:
        select.select([0], [], [])
        chunk = os.read(0, 1 << 16)
        if not chunk:  # stdin closed: the coordinator is done
            return 0
        buffer += chunk
        while b"\n" in buffer:
            line, buffer = buffer.split(b"\n", 1)
            try:
                request = json.loads(line)
                if "stderr" in request:
                    _name_self(request)
                    _write(1, {"ok": True})
                else:
                    _write(1, {"pid": _spawn(request, coordinator, main)})
            except (ValueError, KeyError, TypeError, OSError) as exc:
                _write(1, {"error": f"{type(exc).__name__}: {exc}"})


def _name_self(request: dict) -> None:
    """The server's own errors go to ``request["stderr"]`` from now on; ``ps`` shows ``request["title"]``."""
    log = os.open(request["stderr"], os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(log, 2)
    os.close(log)
    os.write(2, f"{PRESTARTED_LINE} (pid {os.getppid()}), its imports done\n".encode())
    set_title(" ".join([sys.executable, sys.argv[0], str(request["title"])]))


def _single_threaded() -> bool:
    """Whether this process runs one thread only (native ones counted: torch's, Zenoh's), so that a fork is safe."""
    try:
        return len(os.listdir("/proc/self/task")) == 1
    except OSError:
        return False


_prestarted: "ForkServer | None" = None  # this process's own fork server, forked by prestart() and not yet taken


def prestart(main: Callable[[], None]) -> bool:
    """Fork this process's own fork server now, a copy of this process running ``main`` per request,
    if this process is single-threaded (else nothing: its coordinator then starts a fresh program).
    Call it before the process opens any file or session it would not want its server to hold.
    Whether it was forked."""
    global _prestarted
    if _prestarted is not None or not _single_threaded():
        return False
    requests, to_server = os.pipe()
    from_server, answers = os.pipe()

    def server() -> int:
        os.close(to_server)
        os.close(from_server)
        return serve_on(requests, answers, os.getppid(), main)

    pid = fork_child(server)
    os.close(requests)
    os.close(answers)
    _prestarted = ForkServer.of(server_child(pid, to_server, from_server))
    return True


def serve_on(requests: int, answers: int, coordinator: int, main: Callable[[], None]) -> int:
    """In a forked fork server: take the pipe ends ``requests`` and ``answers`` as its stdin and
    stdout, a session of its own (a Ctrl-C is not for it), and serve ``coordinator``'s requests."""
    os.setsid()
    os.dup2(requests, 0)
    os.dup2(answers, 1)
    os.close(requests)
    os.close(answers)
    gc.freeze()
    return serve_requests(coordinator, main)


def server_child(pid: int, to_server: int, from_server: int) -> "_ServerChild":
    """A fork server that is this process's child ``pid``, with the pipe ends to its stdin and from
    its stdout, as :class:`ForkServer` holds its process (:meth:`ForkServer.of`)."""
    return _ServerChild(pid, os.fdopen(to_server, "wb"), os.fdopen(from_server, "rb"))


def _take_prestarted() -> "ForkServer | None":
    """This process's prestarted fork server, no longer its to take again; None if there is none."""
    global _prestarted
    server, _prestarted = _prestarted, None
    return server


def discard_prestarted() -> None:
    """Close this process's prestarted fork server if nothing took it (it exits and is waited for)."""
    if (server := _take_prestarted()) is not None:
        server.close()


# ------------------------------------------------------------------ client
class ForkServerGone(RuntimeError):
    """The fork server is not there (any more), or did not answer."""


class ForkServer:
    """The coordinator's side: one server process, started as a fresh program; the children it
    forks are the coordinator's own (:class:`AdoptedChild`, which stands in for
    :class:`subprocess.Popen`). Use it only in a process that is a subreaper (:func:`runtime.lifecycle.become_subreaper`)."""

    def __init__(self, cmd: list[str], log_path: Path, env: dict[str, str]) -> None:
        log_path.parent.mkdir(parents=True, exist_ok=True)
        with open(log_path, "ab") as log:
            self._hold(subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log,
                                        start_new_session=True, env=env))

    def _hold(self, proc: "subprocess.Popen | _ServerChild") -> None:
        """Be the client of the fork server ``proc`` (its stdin and stdout the pipes to it)."""
        self.proc, self._lock = proc, threading.Lock()

    @classmethod
    def of(cls, proc: "_ServerChild") -> "ForkServer":
        """The client of a fork server already running as this process's child (:func:`server_child`)."""
        server = cls.__new__(cls)
        server._hold(proc)
        return server

    @staticmethod
    def prestarted(log_path: Path, title: str) -> "ForkServer | None":
        """This process's own fork server if :func:`prestart` forked one (and it still listens), its
        errors then going to ``log_path`` and ``ps`` naming it ``swarm TITLE``; else None."""
        server = _take_prestarted()
        if server is None:
            return None
        log_path.parent.mkdir(parents=True, exist_ok=True)
        try:
            server._ask({"stderr": str(log_path.absolute()), "title": title}, "ok", title)
        except ForkServerGone:
            server.close(grace=1.0)
            return None
        return server

    def start(self, argv: list[str], log_path: Path, parent_death: signal.Signals = signal.SIGKILL,
              append: bool = True, prestart: bool = False) -> "AdoptedChild":
        """Fork the child that runs ``swarm ARGV``, its output going to ``log_path``; ``prestart``:
        it coordinates a run, and gets a fork server of its own forked for it (:func:`prestart`)."""
        log_path.parent.mkdir(parents=True, exist_ok=True)
        request = {"argv": argv, "log": str(log_path.absolute()), "append": append, "parent_death": int(parent_death),
                   "prestart": prestart}
        answer = self._ask(request, "pid", " ".join(argv[:3]))
        return AdoptedChild(int(answer["pid"]), argv)

    def _ask(self, request: dict, key: str, what: str) -> dict:
        """Send ``request``; the answer, which has ``key`` (else :class:`ForkServerGone` naming ``what``)."""
        with self._lock:
            if self.proc.poll() is not None:
                raise ForkServerGone(f"the fork server has exited (code {self.proc.returncode})")
            assert self.proc.stdin is not None and self.proc.stdout is not None
            try:
                self.proc.stdin.write((json.dumps(request) + "\n").encode())
                self.proc.stdin.flush()
                ready, _, _ = select.select([self.proc.stdout], [], [], ANSWER_TIMEOUT)
                line = self.proc.stdout.readline() if ready else None
            except OSError as exc:
                raise ForkServerGone(f"the fork server does not listen ({exc})") from None
        if line is None:
            raise ForkServerGone(f"the fork server did not answer within {ANSWER_TIMEOUT:g} s")
        try:
            answer = json.loads(line)
        except ValueError:
            answer = {}
        if key not in answer:
            why = answer.get("error") or ("it has exited" if not line else f"it said {line[:80]!r}")
            raise ForkServerGone(f"the fork server could not start `swarm {what}`: {why}")
        return answer

    def close(self, grace: float = 5.0) -> None:
        """No more children: the server exits (it is killed after ``grace`` seconds)."""
        try:
            if self.proc.stdin is not None:
                self.proc.stdin.close()
        except OSError:
            pass
        try:
            self.proc.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        if self.proc.stdout is not None:
            self.proc.stdout.close()


class AdoptedChild:
    """A forked child that the coordinator adopted (a subreaper), with the part of
    :class:`subprocess.Popen` the coordinator uses: it is this process's child, so its pid stays its
    own until it is waited for, as with Popen."""

    def __init__(self, pid: int, argv: list[str]) -> None:
        self.pid, self.args = pid, argv
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:  # not (or no longer) ours to wait for: it is gone
                self.returncode = -signal.SIGKILL
                return self.returncode
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if timeout is None:
            while self.poll() is None:
                time.sleep(0.01)
            return self.returncode
        deadline = time.monotonic() + timeout
        delay = 0.0005
        while self.poll() is None:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise subprocess.TimeoutExpired(self.args, timeout)
            time.sleep(min(delay, remaining, 0.05))
            delay *= 2
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:
                pass

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


class _ServerChild(AdoptedChild):
    """A prestarted fork server as :class:`ForkServer` holds its process: this process's child, with
    the pipes to its stdin and from its stdout."""

    def __init__(self, pid: int, stdin, stdout) -> None:
        super().__init__(pid, ["fork-server"])
        self.stdin, self.stdout = stdin, stdout
