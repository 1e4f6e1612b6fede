"""``swarm web``: the live page of a run, its controls, over Starlette, uvicorn and sse-starlette.

The page (``static/``) and Plotly's ``plotly.min.js`` (served from the installed ``plotly`` wheel)
come from installed packages alone: nothing is fetched from another host. A watcher thread
follows the run (:class:`webview.state.RunView`) and pushes what changed to every open page as
server-sent events: a ``snapshot`` when a page connects (or when the run's files were rewritten by
a resume), then ``update``s. The controls call the CLI's own functions (:mod:`swarm.controlling`):
the same operator credentials, the same checks and the same one-line answers and refusals.

Every request but the static assets needs the token printed with the URL: without one it gets
401, with a wrong one 403, and changes nothing.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import json
import logging
import re
import secrets
import tempfile
import threading
from pathlib import Path

from sse_starlette import EventSourceResponse
from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import FileResponse, HTMLResponse, JSONResponse, Response
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from consensus_swarm.webview.state import RunView

STATIC = Path(__file__).resolve().parent / "static"
MAX_UPLOAD = 64 * 1024  # bytes: the largest topology file the page takes (ring-20 is 300)
POLL = 0.2  # seconds between two looks at the run's files
ENDING_CHECK = 0.1  # seconds between two looks, while a control waits for its answer, at whether the run has ended

log = logging.getLogger("swarm.web")


def plotly_js() -> Path:
    import plotly

    return Path(plotly.__file__).resolve().parent / "package_data" / "plotly.min.js"


class Hub:
    """The open pages' queues, fed from the watcher thread."""

    def __init__(self, view: RunView) -> None:
        self.view = view
        self.queues: set[asyncio.Queue] = set()
        self.loop: asyncio.AbstractEventLoop | None = None
        self.stop = threading.Event()
        self.wake = threading.Event()  # look now (a control was sent): the pending change shows at once
        self.thread: threading.Thread | None = None

    def start(self) -> None:
        self.loop = asyncio.get_running_loop()
        self.thread = threading.Thread(target=self._watch, name="run-watcher", daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.stop.set()
        self.wake.set()
        if self.thread is not None:
            self.thread.join(timeout=5)
        self.view.close()

    def _watch(self) -> None:
        while not self.stop.is_set():
            force = self.wake.is_set()
            self.wake.clear()
            try:
                update = self.view.poll(force)
            except Exception as exc:  # noqa: BLE001  (a file read mid-rewrite: look again next time)
                update = None
                print(f"warning: swarm web: {type(exc).__name__}: {exc}", flush=True)
            if update is not None and self.loop is not None:
                kind = "snapshot" if update.pop("reset", False) else "update"
                payload = json.dumps(update, allow_nan=False, default=str, separators=(",", ":"))
                self.loop.call_soon_threadsafe(self._broadcast, kind, payload)
            self.wake.wait(POLL)

    def _broadcast(self, kind: str, payload: str) -> None:
        for queue in list(self.queues):
            try:
                queue.put_nowait((kind, payload))
            except asyncio.QueueFull:  # a page that does not keep up: it reconnects and takes a snapshot
                self.queues.discard(queue)
                while not queue.empty():
                    queue.get_nowait()
                queue.put_nowait(None)

    def subscribe(self) -> tuple[asyncio.Queue, str]:
        queue: asyncio.Queue = asyncio.Queue(maxsize=256)
        with self.view.lock:
            snapshot = json.dumps(self.view.snapshot(), allow_nan=False, default=str, separators=(",", ":"))
            self.queues.add(queue)
        return queue, snapshot


def create_app(run_dir: Path, token: str, credentials: Path | None = None) -> Starlette:
    """The web application of the run in ``run_dir``; ``token`` guards every request but the assets."""
    from consensus_swarm.coordinator import client

    view = RunView(run_dir, credentials)
    hub = Hub(view)
    run_dir = Path(run_dir)

    def refused(request: Request) -> Response | None:
        given = request.headers.get("x-token") or request.query_params.get("token")
        if not given:
            return JSONResponse({"ok": False, "error": "this page needs its token (the URL swarm web printed)"}, 401)
        if not hmac.compare_digest(given.encode(), token.encode()):
            return JSONResponse({"ok": False, "error": "wrong token"}, 403)
        return None

    async def index(request: Request) -> Response:
        if (no := refused(request)) is not None:
            return HTMLResponse(f"<p>{json.loads(no.body)['error']}</p>", no.status_code)
        return HTMLResponse((STATIC / "index.html").read_text())

    async def stream(request: Request) -> Response:
        if (no := refused(request)) is not None:
            return no
        queue, snapshot = hub.subscribe()

        async def events():
            try:
                yield {"event": "snapshot", "data": snapshot}
                while True:
                    item = await queue.get()
                    if item is None:
                        return
                    yield {"event": item[0], "data": item[1]}
            finally:
                hub.queues.discard(queue)

        return EventSourceResponse(events(), ping=10, headers={"Cache-Control": "no-store"})

    async def body_of(request: Request) -> dict:
        """The request's JSON object, at most MAX_UPLOAD bytes (else ValueError)."""
        size = int(request.headers.get("content-length") or 0)
        if size > MAX_UPLOAD:
            raise OverflowError
        data = b""
        async for chunk in request.stream():
            data += chunk
            if len(data) > MAX_UPLOAD:
                raise OverflowError
        value = json.loads(data or b"{}")
        if not isinstance(value, dict):
            raise ValueError("not a JSON object")
        return value

    def optional_int(body: dict, name: str, flag: str) -> int | None:
        value = body.get(name)
        if value in (None, ""):
            return None
        try:
            if isinstance(value, bool) or float(value) != int(float(value)):
                raise ValueError
            return int(float(value))
        except (TypeError, ValueError):
            raise client.Refused(f"{flag}: {value!r} is not an integer") from None

    def optional_float(body: dict, name: str, flag: str) -> float | None:
        value = body.get(name)
        if value in (None, ""):
            return None
        try:
            return float(value)
        except (TypeError, ValueError):
            raise client.Refused(f"{flag}: {value!r} is not a number") from None

    def required(value, flag: str):
        if value is None:
            raise client.Refused(f"Missing option '{flag}'")
        return value

    def do_topology(body: dict) -> str:
        at = optional_int(body, "at_episode", "--at-episode")
        if body.get("text") is None:
            return client.apply_topology(run_dir, str(required(body.get("name") or None, "FILE")), at, credentials,
                                          view.connection())
        name = re.sub(r"[^A-Za-z0-9_.-]", "_", Path(str(body.get("filename") or "uploaded.yaml")).name)[:100] or "uploaded.yaml"
        with tempfile.TemporaryDirectory(prefix="swarm-web-") as tmp:
            path = Path(tmp) / name
            path.write_text(str(body["text"]))
            try:
                return client.apply_topology(run_dir, str(path), at, credentials, view.connection())
            except client.Refused as exc:  # name the file as uploaded, not where it was kept
                raise client.Refused(str(exc).replace(str(path), name)) from None

    def run_state() -> str:
        """``running``; ``ending``: the run has logged its end and its coordinator, which answers no
        more, is seeing its processes out; ``gone``: no coordinator (a control says so at once)."""
        try:
            if not client.coordinator_alive(client.run_info(run_dir)):
                return "gone"
        except client.ControlError:
            return "gone"
        return "ending" if client.last_event(run_dir) in client.ENDINGS else "running"

    def ended_line() -> str:
        return f"error: --run {run_dir}: the run has ended; a control can no longer change it"

    actions = {
        "inject": lambda b: client.inject_behaviour(
            run_dir,
            required(optional_int(b, "agent", "--agent"), "--agent"),
            str(required(b.get("behaviour") or None, "--behaviour")),
            optional_int(b, "at_episode", "--at-episode"),
            credentials,
            view.connection(),
        ),
        "defend": lambda b: client.change_aggregator(
            run_dir,
            str(required(b.get("aggregator") or None, "--aggregator")),
            optional_int(b, "trim", "--trim"),
            optional_float(b, "clip", "--clip"),
            optional_int(b, "at_episode", "--at-episode"),
            credentials,
            view.connection(),
        ),
        "rollout": lambda b: client.switch_rollout(
            run_dir, str(required(b.get("mode") or None, "--mode")), optional_int(b, "at_episode", "--at-episode"), credentials,
            view.connection(),
        ),
        "topology": do_topology,
    }

    async def act(request: Request) -> Response:
        if request.method != "POST":
            return JSONResponse({"ok": False, "error": "POST only"}, 405)
        if (no := refused(request)) is not None:
            return no
        action = actions.get(request.path_params["action"])
        if action is None:
            return JSONResponse({"ok": False, "error": f"no control {request.path_params['action']!r}"}, 404)
        try:
            body = await body_of(request)
        except OverflowError:
            return JSONResponse({"ok": False, "error": f"the request is larger than {MAX_UPLOAD // 1024} KiB"}, 413)
        except ValueError as exc:
            return JSONResponse({"ok": False, "error": f"not a JSON object ({exc})"}, 400)
        work = asyncio.ensure_future(run_in_threadpool(action, body))
        try:
            # The coordinator stops answering once it has logged the end of the run: a control sent
            # then, or still waiting then, is answered within ENDING_CHECK, not after its timeout (nor
            # cut off by the page's own shutdown when swarm run --web stops it).
            while not (await asyncio.wait({work}, timeout=ENDING_CHECK))[0]:
                if run_state() == "ending":
                    work.add_done_callback(lambda done: done.cancelled() or done.exception())  # (its late answer)
                    return JSONResponse({"ok": False, "error": ended_line()}, 409)
            message = work.result()
        except client.Refused as exc:
            return JSONResponse({"ok": False, "error": f"error: {exc}"}, 400)
        except Exception as exc:  # a fault of ours: its traceback on the server's standard error, one line on the page
            if run_state() == "ending":  # (what a control meets as the run ends, not a fault of ours)
                return JSONResponse({"ok": False, "error": ended_line()}, 409)
            log.exception("swarm web: /api/%s failed", request.path_params["action"])
            line = (str(exc).splitlines() or [""])[0]
            return JSONResponse({"ok": False, "error": f"error: {request.path_params['action']} failed on the server "
                                                        f"({type(exc).__name__}: {line}); its traceback is on the "
                                                        "server's standard error"}, 500)
        hub.wake.set()
        return JSONResponse({"ok": True, "message": message})

    async def topologies(request: Request) -> Response:
        if (no := refused(request)) is not None:
            return no
        from consensus_swarm.topologies import TopologyError, load_topology, shipped_names

        fits = []
        for name in shipped_names():  # the shipped graphs of this run's size
            try:
                load_topology(name, view.n)
                fits.append(name)
            except TopologyError:
                continue
        return JSONResponse({"shipped": fits, "max_upload": MAX_UPLOAD})

    async def favicon(request: Request) -> Response:
        return Response(status_code=204)

    async def plotly(request: Request) -> Response:
        return FileResponse(plotly_js(), media_type="text/javascript")

    @contextlib.asynccontextmanager
    async def lifespan(app):
        await run_in_threadpool(view.poll, True)  # the first page gets the run as it is, not an empty one
        hub.start()
        try:
            yield
        finally:
            hub.close()

    return Starlette(routes=[
        Route("/", index),
        Route("/stream", stream),
        Route("/api/topologies", topologies),
        Route("/api/{action}", act, methods=["GET", "POST"]),
        Route("/assets/plotly.min.js", plotly),
        Route("/favicon.ico", favicon),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
    ], lifespan=lifespan)


def new_token() -> str:
    return secrets.token_urlsafe(18)
