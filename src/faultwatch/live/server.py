"""``faultwatch serve``: the live dashboard (Starlette + uvicorn).

One page (``/``) and a small JSON API over the alarms file of ``faultwatch
watch`` (:class:`faultwatch.live.store.AlarmStore`):

=========================================  ==========================================
``GET /``                                  the page; the event list and the model card
                                           are rendered into it (escaped), then kept
                                           live by ``static/app.js``
``GET /api/status``                        progress, open event, model card
``GET /api/samples?since_row=&seconds=``   statistics, limits and alarm (columns)
``GET /api/events``                        events, newest first, with acknowledgements
``GET /api/events/{id}``                   one event, its blame and the signals around
``POST /api/events/{id}/ack``              ``{"who": ..., "comment": ...}`` (JSON only)
``POST /api/events/{id}/accept``           accept a new operating state as normal:
                                           ``{"who": ..., "comment": ...}`` (JSON only;
                                           ``watch`` applies it at its next commit)
``GET /api/stream``                        server-sent events: ``update`` whenever the
                                           watcher commits or an acknowledgement or
                                           acceptance lands
``GET /static/...``                        the page's script and style, uPlot
=========================================  ==========================================

Security: the server binds to 127.0.0.1 unless told otherwise; on any other
address a token is required (``Authorization: Bearer T``, or ``?token=T`` once,
which sets an HttpOnly cookie). Everything is read-only but the acknowledgement
and the acceptance of a new operating state, which accept only
``application/json`` from the page's own origin (so a form on another site
cannot post one). Text from the file (tag names, comments) reaches
the page only escaped (``html.escape`` here, ``textContent`` in the script);
the Content-Security-Policy allows scripts from the server only.

May import: the standard library, starlette, uvicorn (in :func:`run_server`),
:mod:`faultwatch.exceptions` and :mod:`faultwatch.live.store`; never
:mod:`faultwatch.cli`.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import html
import json
import signal
import string
import threading
from collections.abc import AsyncIterator
from importlib import resources
from pathlib import Path
from typing import Any

from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, Response, StreamingResponse
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from ..exceptions import DataError
from .store import AlarmStore

__all__ = ["create_app", "is_loopback", "run_server"]

STATIC = Path(str(resources.files("faultwatch.live") / "static"))
_COOKIE = "faultwatch_token"
_HEADERS = {
    "Content-Security-Policy": "default-src 'self'; script-src 'self'; "
    "style-src 'self' 'unsafe-inline'; img-src 'self' data:; "
    "frame-ancestors 'none'; base-uri 'none'; form-action 'self'",
    "X-Content-Type-Options": "nosniff",
    "X-Frame-Options": "DENY",
    "Referrer-Policy": "no-referrer",
    "Cache-Control": "no-store",
}


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address or ``localhost``."""
    import ipaddress

    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class _Broadcaster:
    """One poller of the alarms file for all live clients (server-sent events)."""

    def __init__(self, store: AlarmStore, interval: float) -> None:
        self.store = store
        self.interval = interval
        self.clients: set[asyncio.Queue[str | None]] = set()
        self.version: tuple[int, ...] = ()
        self.task: asyncio.Task[None] | None = None

    def message(self) -> str:
        rows, event, ack, sample, accepted = self.version
        return json.dumps(
            {
                "rows_scored": rows,
                "last_event": event,
                "last_ack": ack,
                "last_sample": sample,
                "last_acceptance": accepted,
            }
        )

    async def run(self) -> None:
        while True:
            version = await run_in_threadpool(self.store.version)
            if version != self.version:
                self.version = version
                text = self.message()
                for client in list(self.clients):
                    if client.full():  # a slow client gets the newest news only
                        with contextlib.suppress(asyncio.QueueEmpty):
                            client.get_nowait()
                    client.put_nowait(text)
            await asyncio.sleep(self.interval)

    def close(self) -> None:
        for client in list(self.clients):
            with contextlib.suppress(asyncio.QueueFull):
                client.put_nowait(None)
        if self.task is not None:
            self.task.cancel()


class _TokenGate:
    """ASGI middleware: every request needs the token (when one is set)."""

    def __init__(self, app: Any, token: str | None) -> None:
        self.app = app
        self.token = token

    def _good(self, candidate: str | None) -> bool:
        return candidate is not None and hmac.compare_digest(
            candidate.encode(), str(self.token).encode()
        )

    async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
        if scope["type"] != "http" or self.token is None:
            await self.app(scope, receive, send)
            return
        request = Request(scope)
        bearer = request.headers.get("authorization", "")
        query = request.query_params.get("token")
        if self._good(
            bearer[7:] if bearer.lower().startswith("bearer ") else None
        ) or self._good(request.cookies.get(_COOKIE)):
            await self.app(scope, receive, send)
            return
        if self._good(query):

            async def send_with_cookie(message: Any) -> None:
                if message["type"] == "http.response.start":
                    cookie = (
                        f"{_COOKIE}={self.token}; HttpOnly; SameSite=Strict; Path=/"
                    )
                    message["headers"] = [
                        *message.get("headers", []),
                        (b"set-cookie", cookie.encode()),
                    ]
                await send(message)

            await self.app(scope, receive, send_with_cookie)
            return
        response = JSONResponse(
            {"error": "a token is required (Authorization: Bearer T or ?token=T)"},
            status_code=401,
            headers=_HEADERS,
        )
        await response(scope, receive, send)


def _json(data: Any, status: int = 200) -> JSONResponse:
    return JSONResponse(data, status_code=status, headers=_HEADERS)


def _cell(value: Any) -> str:
    return "" if value is None else html.escape(str(value))


#: How the page names the events of each kind (others: the kind itself).
KIND_LABELS = {"new operating state": "new operating state?"}


def _acknowledged(e: dict[str, Any]) -> str:
    """The event list's last cell: acknowledged, and a new state's acceptance."""
    marks = ["yes"] if e["acknowledgements"] else []
    status = (e.get("new_state") or {}).get("status")
    if status is not None:
        marks.append({"applied": "accepted"}.get(status, f"acceptance {status}"))
    return ", ".join(marks)


def _event_rows(events: list[dict[str, Any]]) -> str:
    rows = []
    for e in events:
        blamed = ", ".join(str(name) for name, _ in e["blame"][:3])
        peak = "" if e["peak"] is None else f"{float(e['peak']):.4g}"
        kind = KIND_LABELS.get(e["kind"], e["kind"])
        css = str(e["kind"]).replace(" ", "-")
        rows.append(
            f'<tr data-id="{int(e["id"])}" class="kind-{_cell(css)}">'
            f"<td>{int(e['id'])}</td><td>{_cell(kind)}</td>"
            f"<td>{_cell(e['asset'])}</td><td>{_cell(e['start_time'] or e['start'])}"
            f"</td><td>{_cell(e['end_time'] or e['end'])}</td>"
            f"<td>{_cell(e['statistic'])}</td><td>{peak}</td>"
            f"<td>{_cell(blamed)}</td>"
            f"<td>{_cell(_acknowledged(e))}</td></tr>"
        )
    return "\n".join(rows) or '<tr class="empty"><td colspan="9">no events</td></tr>'


def _card_html(card: dict[str, Any] | None) -> str:
    if not card:
        return "<p>No watcher has written to this file yet.</p>"
    meta = card.get("metadata") or {}
    reading = meta.get("training_period") or meta.get("train_period")
    items = [
        ("detector", card.get("kind")),
        ("model", card.get("summary")),
        ("model file", card.get("model")),
        ("input", card.get("input")),
        ("variables", ", ".join(map(str, card.get("variables") or []))),
        ("training rows", meta.get("train_rows")),
        ("training files", ", ".join(map(str, meta.get("train_files") or []))),
        ("training period", reading),
        ("excluded", ", ".join(map(str, meta.get("excluded_columns") or []))),
        ("limits", json.dumps(card.get("limits")) if card.get("limits") else None),
        (
            "events by kind",
            json.dumps(card.get("events")) if card.get("events") else None,
        ),
        ("watching since", card.get("started_at")),
    ]
    return (
        "<dl>"
        + "".join(
            f"<dt>{html.escape(k)}</dt><dd>{_cell(v)}</dd>" for k, v in items if v
        )
        + "</dl>"
    )


def create_app(
    alarms: str | Path, *, token: str | None = None, poll: float = 0.5
) -> Any:
    """The dashboard as an ASGI application.

    Parameters
    ----------
    alarms : str or Path
        The SQLite file of ``faultwatch watch --alarms``.
    token : str, optional
        Required on every request when given.
    poll : float
        How often the file is looked at for changes [s].

    Returns
    -------
    ASGI application
    """
    store = AlarmStore(alarms)
    broadcaster = _Broadcaster(store, poll)
    page = string.Template((STATIC / "index.html").read_text(encoding="utf-8"))

    async def index(request: Request) -> Response:
        events = await run_in_threadpool(store.events, limit=200)
        status = await run_in_threadpool(store.status)
        body = page.substitute(
            title=html.escape(f"faultwatch live: {Path(alarms).name}"),
            events=_event_rows(events),
            card=_card_html(status.get("card")),
            rows=int(status.get("rows_scored") or 0),
        )
        return HTMLResponse(body, headers=_HEADERS)

    async def no_icon(request: Request) -> Response:
        return Response(status_code=204, headers=_HEADERS)

    async def api_status(request: Request) -> Response:
        return _json(await run_in_threadpool(store.status))

    async def api_samples(request: Request) -> Response:
        try:
            since = request.query_params.get("since_row")
            seconds = request.query_params.get("seconds", "3600")
            limit = int(request.query_params.get("limit", "20000"))
            data = await run_in_threadpool(
                store.samples,
                since_row=None if since in (None, "") else int(since),
                seconds=None if seconds in ("", "all") else float(seconds),
                limit=limit,
            )
        except ValueError:
            return _json({"error": "since_row, seconds and limit are numbers"}, 400)
        return _json(data)

    async def api_events(request: Request) -> Response:
        try:
            limit = int(request.query_params.get("limit", "500"))
        except ValueError:
            return _json({"error": "limit is a number"}, 400)
        return _json(await run_in_threadpool(store.events, limit=limit))

    async def api_event(request: Request) -> Response:
        try:
            event_id = int(request.path_params["event_id"])
        except ValueError:
            return _json({"error": "event ids are numbers"}, 400)
        event = await run_in_threadpool(store.event, event_id)
        if event is None:
            return _json({"error": f"event {event_id} does not exist"}, 404)
        return _json(event)

    async def _write(request: Request, what: str, action: Any) -> Response:
        """One of the two writes: JSON from the page's own origin only,
        ``{"who": ..., "comment": ...}`` passed to ``action``."""
        origin = request.headers.get("origin")
        host = request.headers.get("host", "")
        if origin is not None and origin.split("://", 1)[-1] != host:
            return _json({"error": f"{what} only from this page"}, 403)
        if request.headers.get("content-type", "").split(";")[0] != "application/json":
            return _json({"error": "send application/json"}, 415)
        try:
            event_id = int(request.path_params["event_id"])
            body = json.loads(await request.body())
            if not isinstance(body, dict):
                raise ValueError
            stored = await run_in_threadpool(
                action,
                event_id,
                str(body.get("who", "")),
                str(body.get("comment", "")),
            )
        except DataError as exc:  # (a ValueError too: first)
            status = 404 if "does not exist" in str(exc) else 400
            return _json({"error": str(exc)}, status)
        except ValueError:
            return _json({"error": 'expected {"who": ..., "comment": ...}'}, 400)
        return _json(stored, 201)

    async def api_ack(request: Request) -> Response:
        return await _write(request, "acknowledgements", store.acknowledge)

    async def api_accept(request: Request) -> Response:
        return await _write(request, "acceptances", store.accept_state)

    async def api_stream(request: Request) -> Response:
        queue: asyncio.Queue[str | None] = asyncio.Queue(maxsize=8)
        broadcaster.clients.add(queue)

        async def stream() -> AsyncIterator[str]:
            try:
                yield "retry: 2000\n\n"
                yield f"event: update\ndata: {broadcaster.message()}\n\n"
                while True:
                    try:
                        text = await asyncio.wait_for(queue.get(), 10.0)
                    except TimeoutError:
                        yield ": keep-alive\n\n"
                        continue
                    if text is None:
                        return
                    yield f"event: update\ndata: {text}\n\n"
            finally:
                broadcaster.clients.discard(queue)

        headers = {**_HEADERS, "X-Accel-Buffering": "no"}
        return StreamingResponse(
            stream(), media_type="text/event-stream", headers=headers
        )

    @contextlib.asynccontextmanager
    async def lifespan(app: Starlette) -> AsyncIterator[None]:
        broadcaster.version = await run_in_threadpool(store.version)
        broadcaster.task = asyncio.create_task(broadcaster.run())
        try:
            yield
        finally:
            broadcaster.close()
            with contextlib.suppress(asyncio.CancelledError):
                await broadcaster.task

    app = Starlette(
        routes=[
            Route("/", index),
            Route("/favicon.ico", no_icon),
            Route("/api/status", api_status),
            Route("/api/samples", api_samples),
            Route("/api/events", api_events),
            Route("/api/events/{event_id}", api_event),
            Route("/api/events/{event_id}/ack", api_ack, methods=["POST"]),
            Route("/api/events/{event_id}/accept", api_accept, methods=["POST"]),
            Route("/api/stream", api_stream),
            Mount("/static", StaticFiles(directory=STATIC), name="static"),
        ],
        lifespan=lifespan,
    )
    app.state.broadcaster = broadcaster
    return _TokenGate(app, token)


def run_server(
    alarms: str | Path,
    *,
    host: str = "127.0.0.1",
    port: int = 8050,
    token: str | None = None,
    ready: Any = None,
) -> None:
    """Serve the dashboard until SIGINT/SIGTERM.

    Parameters
    ----------
    alarms : str or Path
        The SQLite file of ``faultwatch watch --alarms``.
    host, port : str, int
        Where to listen. A host other than loopback needs ``token``.
    token : str, optional
        Required on every request.
    ready : callable, optional
        Called with the page's URL once the server listens.

    Raises
    ------
    DataError
        For a non-loopback host without a token.
    """
    import uvicorn

    if not is_loopback(host) and not token:
        raise DataError(
            f"--host {host} exposes the dashboard beyond this machine; give a "
            "--token (or bind to 127.0.0.1)."
        )
    app = create_app(alarms, token=token)
    config = uvicorn.Config(
        app,
        host=host,
        port=port,
        log_level="warning",
        access_log=False,
        timeout_graceful_shutdown=2,
        lifespan="on",
    )
    server = uvicorn.Server(config)

    if ready is not None:
        original = server.startup

        async def startup(sockets: Any = None) -> None:
            await original(sockets=sockets)
            if server.started:
                ready(f"http://{host}:{port}/")

        server.startup = startup  # type: ignore[method-assign]
    # uvicorn shuts down gracefully on SIGTERM, then raises it again for the
    # handler it found: make that one a no-op, so a stopped dashboard exits 0
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, lambda signum, frame: None)
    try:
        server.run()
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
