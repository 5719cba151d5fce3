"""``faultwatch serve``: the live dashboard over the alarms file of ``watch``.

Holds the ``serve`` parser (:func:`add_parser`) and its handler
(:func:`run_serve`), which runs :func:`faultwatch.live.server.run_server`
(Starlette + uvicorn; see ``docs/live.md``).

May import: the standard library and :mod:`faultwatch.exceptions` at module level;
:mod:`faultwatch.live` and :mod:`faultwatch.live.server` only inside the handler.
Nothing in the library imports this module.
"""

from __future__ import annotations

import argparse
import os
from typing import Any

__all__ = ["add_parser", "run_serve"]


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``serve`` command to a ``faultwatch`` sub-parser collection.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        From ``parser.add_subparsers()``.

    Returns
    -------
    argparse.ArgumentParser
    """
    parser = subparsers.add_parser(
        "serve",
        help="live dashboard in the browser over the alarms file of 'watch'",
        description="Serve a live page: statistics with limits and alarm bands, "
        "events with blame and signals, acknowledgements, the model card. Binds "
        "to 127.0.0.1 unless --host is given; another host needs --token.",
    )
    parser.add_argument(
        "--alarms", required=True, help="SQLite file written by 'faultwatch watch'"
    )
    parser.add_argument(
        "--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)"
    )
    parser.add_argument("--port", type=int, default=8050, help="port (default 8050)")
    parser.add_argument(
        "--token",
        default=os.environ.get("FAULTWATCH_TOKEN"),
        help="required on every request (Bearer header or ?token=); default "
        "$FAULTWATCH_TOKEN; needed for a non-loopback --host",
    )
    parser.set_defaults(handler=run_serve)
    return parser


def run_serve(args: argparse.Namespace) -> int:
    """Handler of the ``serve`` command (``args`` from :func:`add_parser`).

    Parameters
    ----------
    args : argparse.Namespace

    Returns
    -------
    int
        Exit code.
    """
    from ..live import require

    require("starlette", "uvicorn")
    from ..live.server import run_server

    def ready(url: str) -> None:
        print(f"faultwatch serve: dashboard on {url} (Ctrl-C to stop)", flush=True)

    run_server(
        args.alarms, host=args.host, port=args.port, token=args.token, ready=ready
    )
    return 0
