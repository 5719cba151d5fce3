"""A simulated plant served over OPC UA: ``faultwatch simulate ... --serve opcua``.

:func:`serve_plant` replays a :class:`faultwatch.plants.SimulationResult` in real
time (or ``speed`` times faster) as an OPC UA server (asyncua). The server has
one object named after the plant (``motor`` or ``tank``) in the namespace
:data:`NAMESPACE_URI`, with one ``Double`` variable per measured signal; its
browse name is the signal's name and its node id the string
``<plant>.<signal>`` (e.g. ``ns=2;s=motor.speed``). Every sample of the run is
written to every variable when its simulated time has come (``time /
speed`` seconds after the start), with the sample's own time as the source
timestamp (UTC: the start plus the simulated time, so the time axis is as
regular as the simulator's; with ``speed`` > 1 it runs ahead of the clock), so
a client subscribed with a queue receives every sample, and the values of one
sample share one timestamp (that is how
:class:`faultwatch.live.sources.OpcUaSource` puts rows back together).

May import: the standard library, pandas and asyncua (inside the functions) and
:mod:`faultwatch.live`; never :mod:`faultwatch.cli`.
"""

from __future__ import annotations

import asyncio
import logging
import signal
import time
from collections.abc import Callable
from datetime import UTC, datetime, timedelta
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["NAMESPACE_URI", "serve_plant"]

#: Namespace of the plant's nodes.
NAMESPACE_URI = "urn:faultwatch:plant"


def quiet_asyncua() -> None:
    """Keep asyncua's log (no encryption offered, connection closed...) off stderr.

    faultwatch reports what matters itself: the endpoint, lost connections,
    outages.
    """
    logging.getLogger("asyncua").setLevel(logging.CRITICAL)


async def _serve(
    data: pd.DataFrame,
    *,
    name: str,
    host: str,
    port: int,
    speed: float,
    ready: Callable[[str], None] | None,
    stop: asyncio.Event,
) -> int:
    from asyncua import Server, ua

    server = Server()
    await server.init()
    endpoint = f"opc.tcp://{host}:{port}/"
    server.set_endpoint(endpoint)
    server.set_server_name(f"faultwatch simulated {name}")
    server.set_security_policy([ua.SecurityPolicyType.NoSecurity])
    index = await server.register_namespace(NAMESPACE_URI)
    folder = await server.nodes.objects.add_object(index, name)
    signals = [c for c in data.columns if c != "time"]
    nodes = []
    for column in signals:
        node = await folder.add_variable(
            ua.NodeId(f"{name}.{column}", index),
            ua.QualifiedName(column, index),
            ua.Variant(float(data[column].iloc[0]), ua.VariantType.Double),
        )
        nodes.append(node.nodeid)
    times = data["time"].to_numpy(dtype=float)
    values = data[signals].to_numpy(dtype=float)
    async with server:
        if ready is not None:
            ready(endpoint)
        started = time.monotonic()
        base = datetime.now(UTC).replace(tzinfo=None)
        k = 0
        n = len(times)
        while k < n and not stop.is_set():
            due = (time.monotonic() - started) * speed
            while k < n and times[k] <= due:
                stamp = base + timedelta(seconds=float(times[k]))
                for node, value in zip(nodes, values[k], strict=True):
                    await server.write_attribute_value(
                        node,
                        ua.DataValue(
                            ua.Variant(float(value), ua.VariantType.Double),
                            SourceTimestamp=stamp,
                            ServerTimestamp=stamp,
                        ),
                    )
                k += 1
            try:
                await asyncio.wait_for(stop.wait(), 0.01)
            except TimeoutError:
                pass
    return k


def serve_plant(
    data: pd.DataFrame,
    *,
    name: str,
    host: str = "127.0.0.1",
    port: int = 4840,
    speed: float = 1.0,
    ready: Callable[[str], None] | None = None,
) -> int:
    """Serve the rows of ``data`` over OPC UA as the simulated time passes.

    Blocks until every row was published, or until SIGINT/SIGTERM.

    Parameters
    ----------
    data : pandas.DataFrame
        A simulator's ``data`` (``time`` [s] and the signals).
    name : str
        The plant's object name (``motor`` or ``tank``); node ids are
        ``<name>.<signal>``.
    host, port : str, int
        Where the server listens (``opc.tcp://host:port/``).
    speed : float
        Simulated seconds per wall-clock second (1 = real time).
    ready : callable, optional
        Called with the endpoint URL once the server accepts connections.

    Returns
    -------
    int
        The number of rows published.
    """
    from . import require

    require("asyncua")
    quiet_asyncua()

    async def main() -> int:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        installed = []
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, stop.set)
                installed.append(sig)
            except (NotImplementedError, RuntimeError, ValueError):
                pass  # not the main thread: the caller stops us otherwise
        try:
            return await _serve(
                data,
                name=name,
                host=host,
                port=port,
                speed=speed,
                ready=ready,
                stop=stop,
            )
        finally:
            for sig in installed:
                loop.remove_signal_handler(sig)

    return asyncio.run(main())
