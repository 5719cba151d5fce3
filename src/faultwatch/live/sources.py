"""Industrial record sources for ``faultwatch watch``: OPC UA and MQTT.

``faultwatch watch MODEL --input opc.tcp://HOST:PORT`` or ``--input
mqtt://HOST:PORT/TOPIC`` reads from a live server instead of a file. A source
runs its client in a background thread (asyncua's event loop, paho-mqtt's
network loop) and hands the :class:`faultwatch.watch.Watcher` the records as
lines of CSV text, a header line first (``time`` and the variables), exactly as
a growing file would give them (the interface of
:class:`faultwatch.lines.LineSource`): every check, checkpoint and event of
``watch`` is the same for every input. ``faultwatch watch`` opens a source with
:func:`open_source` and hands it to the watcher (its ``open_live``).

- **OPC UA** (:class:`OpcUaSource`): one subscription with one monitored item
  per variable (sampling interval 0, a queue, trigger on status, value *or*
  source timestamp, so a value that repeats is still reported). The values that
  share a source timestamp form one row; a row whose variables did not all
  arrive is written with empty cells (``watch`` then records or scores it as a
  row with missing values). Variables are found by browse name under the
  ``Objects`` folder, or named by a map file (:func:`read_map`).
- **MQTT** (:class:`MqttSource`): one subscription to a topic (wildcards
  allowed); each message is a JSON object, or a list of objects, with the
  variables as keys and optionally ``time`` (ISO-8601 text or a number). Without
  a time the arrival time (UTC) is used.

**Outages.** Until the first connection the source waits for its server,
trying every 0.5 s (a watcher may start before the plant). When the server or
broker goes away later, the source retries with
exponential back-off (0.5 s doubling to 4 s) and, once back, reports the outage
(:meth:`RecordSource.take_outages`): ``watch`` records it as a data-quality
event. Rows published while the source was away are not recovered (OPC UA
subscriptions and MQTT QoS 0 do not replay them). On restart after a crash,
``watch`` resumes the detector from its checkpoint and reads on from "now": a
live source is never re-read from the start.

May import: the standard library, asyncua, paho-mqtt and PyYAML (inside the
functions that need them), :mod:`faultwatch.exceptions`; never
:mod:`faultwatch.cli`.
"""

from __future__ import annotations

import asyncio
import csv
import io
import json
import queue
import sys
import threading
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from ..exceptions import DataError

__all__ = [
    "MqttSource",
    "OpcUaSource",
    "RecordSource",
    "is_live_input",
    "open_source",
    "read_map",
]

#: URL schemes that name a live source.
SCHEMES = ("opc.tcp", "mqtt")


def is_live_input(text: str) -> bool:
    """Whether ``--input`` names a live source (``opc.tcp://`` or ``mqtt://``)."""
    return any(text.startswith(f"{scheme}://") for scheme in SCHEMES)


def read_map(path: str | Path | None) -> dict[str, str]:
    """Read a map file: model variable -> OPC UA node id or MQTT payload key.

    The file is YAML (``.yaml``/``.yml``) or JSON, a mapping from the model's
    variable names to node ids such as ``ns=2;s=motor.speed`` (OPC UA) or to the
    keys of the JSON payload (MQTT); the mapping may also sit under a top-level
    ``variables`` key.

    Parameters
    ----------
    path : str or Path or None
        The file; None gives an empty map.

    Returns
    -------
    dict of str to str

    Raises
    ------
    DataError
        If the file cannot be read or is not such a mapping.
    """
    if path is None:
        return {}
    import yaml

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
        if path.suffix.lower() in (".yaml", ".yml"):
            document = yaml.safe_load(text)
        else:
            document = json.loads(text)
    except (OSError, ValueError, yaml.YAMLError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise DataError(f"{path}: cannot be read as a map file ({reason}).") from None
    if isinstance(document, dict) and isinstance(document.get("variables"), dict):
        document = document["variables"]
    if not isinstance(document, dict) or not all(
        isinstance(k, str) and isinstance(v, str | int) for k, v in document.items()
    ):
        raise DataError(
            f"{path}: expected a mapping of model variable names to node ids "
            "(or payload keys), e.g. 'speed: ns=2;s=motor.speed'."
        )
    return {k: str(v) for k, v in document.items()}


def _now() -> datetime:
    return datetime.now(UTC).replace(tzinfo=None)


def _stamp(moment: datetime) -> str:
    """ISO-8601 text of a moment, in UTC without an offset (as ``watch`` reads)."""
    if moment.tzinfo is not None:
        moment = moment.astimezone(UTC).replace(tzinfo=None)
    return moment.isoformat(timespec="microseconds")


class RecordSource:
    """Records from a live server as CSV lines (the interface ``Watcher`` reads).

    Subclasses start a client thread in :meth:`start` that calls
    :meth:`_emit` for each row and :meth:`_lost` / :meth:`_back` around an
    outage.

    Parameters
    ----------
    url : str
        What ``--input`` said.
    variables : sequence of str
        The model's variables (the columns after ``time``).
    poll : float
        Longest wait of :meth:`read` for a first line [s].
    """

    #: ``watch`` never seeks or re-reads a live source.
    live = True
    regular = False

    def __init__(self, url: str, variables: Sequence[str], *, poll: float) -> None:
        self.url = url
        self.variables = list(variables)
        self.poll = poll
        self.closed = False
        self.connected = False
        self.ever_connected = False
        self._waiting = False
        self._lines: queue.Queue[bytes] = queue.Queue()
        self._header_sent = False
        self._outages: list[dict[str, Any]] = []
        self._outage_start: datetime | None = None
        self._outage_reason = ""
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.rows_received = 0

    # -- what Watcher calls ---------------------------------------------------------
    def read(self, max_lines: int) -> list[bytes]:
        """Up to ``max_lines`` lines (the header first); [] after ``poll`` s if none."""
        if not self._header_sent:
            self._header_sent = True
            return [self._line(["time", *self.variables])]
        lines: list[bytes] = []
        try:
            lines.append(self._lines.get(timeout=self.poll))
            while len(lines) < max_lines:
                lines.append(self._lines.get_nowait())
        except queue.Empty:
            pass
        return lines

    def take_outages(self) -> list[dict[str, Any]]:
        """The outages that ended since the last call (and are now reported).

        Returns
        -------
        list of dict
            ``start_time``, ``end_time`` (ISO-8601, UTC), ``seconds``,
            ``reason``.
        """
        with self._lock:
            outages, self._outages = self._outages, []
        return outages

    def close(self) -> None:
        """Stop the client thread; an outage still going on is reported as ended."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
        self._back()

    # -- what the client threads call ------------------------------------------------
    @staticmethod
    def _line(cells: Sequence[object]) -> bytes:
        buffer = io.StringIO()
        csv.writer(buffer, lineterminator="\n").writerow(cells)
        return buffer.getvalue().encode("utf-8")

    def _emit(self, time_text: object, values: dict[str, object]) -> None:
        cells = [time_text]
        for name in self.variables:
            value = values.get(name)
            cells.append(
                ""
                if value is None
                else repr(value)
                if isinstance(value, float)
                else value
            )
        self.rows_received += 1
        self._lines.put(self._line(cells))

    def _lost(self, reason: str) -> None:
        with self._lock:
            self.connected = False
            if not self.ever_connected:  # a watcher started before its server
                if not self._waiting:
                    self._waiting = True
                    print(
                        f"faultwatch watch: {self.url}: waiting for the server "
                        f"({reason})",
                        flush=True,
                        file=sys.stderr,
                    )
                return
            if self._outage_start is None:
                self._outage_start = _now()
                self._outage_reason = reason
                print(
                    f"faultwatch watch: {self.url}: connection lost ({reason}); "
                    "reconnecting",
                    flush=True,
                    file=sys.stderr,
                )

    def _back(self) -> None:
        with self._lock:
            if self._outage_start is not None:
                end = _now()
                self._outages.append(
                    {
                        "start_time": _stamp(self._outage_start),
                        "end_time": _stamp(end),
                        "seconds": (end - self._outage_start).total_seconds(),
                        "reason": self._outage_reason,
                    }
                )
                self._outage_start = None


def _backoff_delays(first: float = 0.5, most: float = 4.0):
    delay = first
    while True:
        yield delay
        delay = min(delay * 2, most)


class OpcUaSource(RecordSource):
    """Rows from an OPC UA server's subscription (see the module docstring).

    Parameters
    ----------
    url : str
        ``opc.tcp://HOST:PORT[/PATH]``.
    variables : sequence of str
        The model's variables.
    node_map : dict of str to str, optional
        Variable -> node id (``ns=2;s=motor.speed``); variables not in it are
        looked up by browse name.
    poll : float
        See :class:`RecordSource`.
    publishing_ms : float
        Publishing interval of the subscription [ms].
    queue_size : int
        Server-side queue of each monitored item (samples per publishing
        interval it can hold).
    """

    def __init__(
        self,
        url: str,
        variables: Sequence[str],
        *,
        node_map: dict[str, str] | None = None,
        poll: float = 0.2,
        publishing_ms: float = 100.0,
        queue_size: int = 10000,
    ) -> None:
        super().__init__(url, variables, poll=poll)
        self.node_map = dict(node_map or {})
        self.publishing_ms = publishing_ms
        self.queue_size = queue_size
        self._pending: dict[datetime, dict[str, float]] = {}
        self._error: BaseException | None = None
        self._first_connect = threading.Event()

    def start(self, *, wait: float = 10.0) -> OpcUaSource:
        """Start the client thread; wait up to ``wait`` s for the first connection.

        Raises
        ------
        DataError
            If a variable is missing on the server (a wrong map or browse name).
        """
        from .plant import quiet_asyncua

        quiet_asyncua()
        self._thread = threading.Thread(
            target=lambda: asyncio.run(self._main()), name="opcua-source", daemon=True
        )
        self._thread.start()
        self._first_connect.wait(wait)
        if self._error is not None:
            self.close()
            raise self._error
        return self

    # -- the client -----------------------------------------------------------------
    async def _resolve(self, client: Any) -> dict[Any, str]:
        """Node -> variable, from the map and by browse name."""
        from asyncua import ua

        nodes: dict[Any, str] = {}
        wanted = [name for name in self.variables if name not in self.node_map]
        for name, node_id in self.node_map.items():
            if name not in self.variables:
                continue
            try:
                node = client.get_node(node_id)
                await node.read_browse_name()
            except (ua.UaError, ValueError) as exc:
                raise DataError(
                    f"{self.url}: node {node_id!r} (variable {name!r} of the map) "
                    f"cannot be read ({exc})."
                ) from None
            nodes[node.nodeid] = name
        if wanted:
            found: dict[str, list[Any]] = {name: [] for name in wanted}
            await self._browse(client.nodes.objects, found, depth=3)
            missing = [name for name, hits in found.items() if not hits]
            twice = [name for name, hits in found.items() if len(hits) > 1]
            if missing or twice:
                raise DataError(
                    f"{self.url}: "
                    + (f"no variable with browse name {missing} " if missing else "")
                    + (f"several variables named {twice} " if twice else "")
                    + "under Objects; name their node ids in a map file (--map)."
                )
            for name, hits in found.items():
                nodes[hits[0].nodeid] = name
        return nodes

    async def _browse(self, node: Any, found: dict[str, list[Any]], depth: int) -> None:
        from asyncua import ua

        for child in await node.get_children():
            if child.nodeid.NamespaceIndex == 0:
                continue  # the server's own nodes
            node_class = await child.read_node_class()
            if node_class == ua.NodeClass.Variable:
                name = (await child.read_browse_name()).Name
                if name in found:
                    found[name].append(child)
            elif node_class == ua.NodeClass.Object and depth > 1:
                await self._browse(child, found, depth - 1)

    async def _subscribe(self, client: Any, nodes: dict[Any, str]) -> Any:
        from asyncua import ua

        source = self

        class Handler:
            def datachange_notification(self, node: Any, val: Any, data: Any) -> None:
                value = data.monitored_item.Value
                stamp = value.SourceTimestamp or value.ServerTimestamp or _now()
                source._receive(nodes[node.nodeid], stamp, val)

            def status_change_notification(self, status: Any) -> None:
                """The subscription's status changed (the server is going away)."""

        subscription = await client.create_subscription(self.publishing_ms, Handler())
        requests = []
        for handle, node_id in enumerate(nodes, start=1):
            item = ua.ReadValueId()
            item.NodeId = node_id
            item.AttributeId = ua.AttributeIds.Value
            parameters = ua.MonitoringParameters()
            parameters.ClientHandle = handle
            parameters.SamplingInterval = 0.0
            parameters.QueueSize = self.queue_size
            parameters.DiscardOldest = True
            parameters.Filter = ua.DataChangeFilter(
                Trigger=ua.DataChangeTrigger.StatusValueTimestamp
            )
            request = ua.MonitoredItemCreateRequest()
            request.ItemToMonitor = item
            request.MonitoringMode = ua.MonitoringMode.Reporting
            request.RequestedParameters = parameters
            requests.append(request)
        results = await subscription.create_monitored_items(requests)
        bad = [r for r in results if isinstance(r, ua.StatusCode)]
        if bad:
            raise DataError(f"{self.url}: the server refused to monitor: {bad}.")
        return subscription

    #: Rows waiting for their last variable before the oldest are passed on
    #: incomplete (a node that stopped updating must not hold back the rest).
    max_pending = 2000

    def _receive(self, name: str, stamp: datetime, value: Any) -> None:
        row = self._pending.setdefault(stamp, {})
        row[name] = float(value) if isinstance(value, int | float) else value
        if len(row) == len(self.variables):
            for moment in sorted(s for s in self._pending if s <= stamp):
                self._emit(_stamp(moment), self._pending.pop(moment))
        elif len(self._pending) > self.max_pending:
            for moment in sorted(self._pending)[: self.max_pending // 2]:
                self._emit(_stamp(moment), self._pending.pop(moment))

    def _flush_pending(self) -> None:
        for moment in sorted(self._pending):
            self._emit(_stamp(moment), self._pending.pop(moment))

    async def _main(self) -> None:
        from asyncua import Client, ua

        delays = _backoff_delays()
        while not self._stop.is_set():
            lost = asyncio.Event()

            async def on_lost(exc: Exception, lost: asyncio.Event = lost) -> None:
                lost.set()

            client = Client(self.url, timeout=4, watchdog_intervall=1.0)
            client.connection_lost_callback = on_lost
            try:
                await client.connect()
                try:
                    nodes = await self._resolve(client)
                    await self._subscribe(client, nodes)
                    self.connected = self.ever_connected = True
                    self._back()
                    self._first_connect.set()
                    delays = _backoff_delays()
                    while not self._stop.is_set() and not lost.is_set():
                        await asyncio.sleep(0.1)
                finally:
                    self._flush_pending()
                    try:
                        await asyncio.wait_for(client.disconnect(), 2)
                    except (OSError, TimeoutError, ua.UaError, ConnectionError):
                        pass
                if lost.is_set():
                    self._lost("the server stopped answering")
            except DataError as exc:
                self._error = exc
                self._first_connect.set()
                return
            except (OSError, TimeoutError, ua.UaError, ConnectionError) as exc:
                self._lost(str(exc) or type(exc).__name__)
            if self._stop.is_set():
                return
            delay = next(delays) if self.ever_connected else 0.5
            deadline = time.monotonic() + delay
            while time.monotonic() < deadline and not self._stop.is_set():
                await asyncio.sleep(0.05)


class MqttSource(RecordSource):
    """Rows from MQTT messages with JSON payloads (see the module docstring).

    Parameters
    ----------
    url : str
        ``mqtt://HOST[:PORT]/TOPIC`` (port 1883 by default; the topic may hold
        MQTT wildcards).
    variables : sequence of str
        The model's variables.
    key_map : dict of str to str, optional
        Variable -> payload key, for keys that differ from the variable names.
    poll : float
        See :class:`RecordSource`.
    """

    def __init__(
        self,
        url: str,
        variables: Sequence[str],
        *,
        key_map: dict[str, str] | None = None,
        poll: float = 0.2,
    ) -> None:
        super().__init__(url, variables, poll=poll)
        parts = urlsplit(url)
        self.host = parts.hostname or "127.0.0.1"
        self.port = parts.port or 1883
        self.topic = parts.path.lstrip("/")
        if not self.topic:
            raise DataError(
                f"{url}: name the topic, e.g. mqtt://HOST:1883/plant/motor."
            )
        self.keys = {name: (key_map or {}).get(name, name) for name in variables}
        self._client: Any = None
        self._first_connect = threading.Event()

    def start(self, *, wait: float = 10.0) -> MqttSource:
        """Connect (in the background, with back-off) and subscribe."""
        import paho.mqtt.client as mqtt

        client = mqtt.Client(
            callback_api_version=mqtt.CallbackAPIVersion.VERSION2,
            client_id=f"faultwatch-watch-{id(self):x}",
        )
        client.reconnect_delay_set(min_delay=1, max_delay=8)
        client.on_connect = self._on_connect
        client.on_disconnect = self._on_disconnect
        client.on_message = self._on_message
        client.connect_async(self.host, self.port, keepalive=5)
        client.loop_start()
        self._client = client
        self._first_connect.wait(wait)
        if not self._first_connect.is_set():
            self._lost(f"no broker at {self.host}:{self.port}")
        return self

    def close(self) -> None:
        """Disconnect and stop paho's network thread."""
        self._stop.set()
        if self._client is not None:
            self._client.disconnect()
            self._client.loop_stop()
        self._back()

    def _on_connect(
        self, client: Any, userdata: Any, flags: Any, code: Any, props: Any
    ) -> None:
        if getattr(code, "is_failure", False):
            self._lost(f"broker refused: {code}")
            return
        client.subscribe(self.topic, qos=0)
        self.connected = self.ever_connected = True
        self._back()
        self._first_connect.set()

    def _on_disconnect(
        self, client: Any, userdata: Any, flags: Any, code: Any, props: Any
    ) -> None:
        if not self._stop.is_set():
            self._lost(f"broker gone ({code})")

    def _on_message(self, client: Any, userdata: Any, message: Any) -> None:
        try:
            document = json.loads(message.payload)
        except ValueError:
            document = None
        records = document if isinstance(document, list) else [document]
        for record in records:
            if not isinstance(record, dict):
                text = message.payload[:200].decode("utf-8", errors="replace")
                self._emit(_stamp(_now()), {name: text for name in self.variables[:1]})
                continue
            moment = record.get("time", record.get("timestamp"))
            values = {name: record.get(key) for name, key in self.keys.items()}
            self._emit(_stamp(_now()) if moment is None else moment, values)


def open_source(
    url: str,
    variables: Sequence[str],
    *,
    map_path: str | None = None,
    poll: float = 0.2,
) -> RecordSource:
    """Open and start the live source that ``url`` names.

    Parameters
    ----------
    url : str
        ``opc.tcp://HOST:PORT`` or ``mqtt://HOST:PORT/TOPIC``.
    variables : sequence of str
        The model's variables.
    map_path : str, optional
        Map file (:func:`read_map`).
    poll : float
        Longest wait of a read [s].

    Returns
    -------
    RecordSource
    """
    from . import require

    require("asyncua" if url.startswith("opc.tcp://") else "paho", "yaml")
    mapping = read_map(map_path)
    unknown = sorted(set(mapping) - set(variables))
    if unknown:
        raise DataError(
            f"{map_path}: {unknown} are not variables of the model "
            f"(its variables: {list(variables)})."
        )
    if url.startswith("opc.tcp://"):
        return OpcUaSource(url, variables, node_map=mapping, poll=poll).start()
    if url.startswith("mqtt://"):
        return MqttSource(url, variables, key_map=mapping, poll=poll).start()
    raise DataError(f"{url}: not a live source; expected opc.tcp:// or mqtt://.")
