"""``faultwatch watch``: the command line of the live monitor.

Holds the ``watch`` parser (:func:`add_parser`) and its handler
(:func:`run_watch`), which installs the SIGINT/SIGTERM handlers and runs a
:class:`faultwatch.watch.Watcher` (the library-level state machine: input,
checkpoints, SQLite events). Errors are printed by the single handler in
:func:`faultwatch.cli.main`; run it as ``faultwatch watch ...`` or
``python -m faultwatch.cli watch ...``.

May import: the standard library and :mod:`faultwatch.cli._common` at module
level; :mod:`faultwatch.watch` only inside the handler. Nothing in the library
imports this module.
"""

from __future__ import annotations

import argparse
import signal
from typing import Any

from ._common import _add_sep_option, _parse_gap

__all__ = ["add_parser", "run_watch"]


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``watch`` command to a ``faultwatch`` sub-parser collection.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        From ``parser.add_subparsers()``.

    Returns
    -------
    argparse.ArgumentParser
    """
    parser = subparsers.add_parser(
        "watch",
        help="monitor rows as they arrive (a growing CSV, stdin, OPC UA or MQTT)",
        description="Score rows as they arrive; alarm events go to SQLite. Restart "
        "with the same arguments to resume after a crash.",
    )
    _configure(parser)
    return parser


def _configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", help="model file from 'faultwatch fit'")
    parser.add_argument(
        "--input",
        required=True,
        help="CSV file with a header line, - for standard input, an OPC UA server "
        "opc.tcp://HOST:PORT or an MQTT topic mqtt://HOST:PORT/TOPIC (JSON payloads)",
    )
    parser.add_argument(
        "--map",
        help="opc.tcp/mqtt: YAML or JSON map of model variable -> node id (or "
        "payload key); default: browse names (keys) equal to the variable names",
    )
    parser.add_argument(
        "--alarms",
        required=True,
        help="SQLite database for events, bad rows and the checkpoint",
    )
    parser.add_argument(
        "--follow",
        action="store_true",
        help="keep reading as the file grows (like tail -f); stop with "
        "Ctrl-C or SIGTERM",
    )
    parser.add_argument("--checkpoint", help="also write the checkpoint as JSON here")
    parser.add_argument(
        "--out", help="per-row results (.csv), the columns of 'monitor'"
    )
    parser.add_argument(
        "--threshold",
        choices=("fixed", "adaptive", "combined", "vsa"),
        default=None,
        help="threshold (default: the model's)",
    )
    parser.add_argument(
        "--window",
        type=int,
        default=None,
        help="moving-window length in samples (default: the model's)",
    )
    parser.add_argument(
        "--adaptive-confidence",
        type=float,
        default=None,
        help="confidence of the adaptive part (default: the model's)",
    )
    parser.add_argument(
        "--statistic",
        choices=("t2", "q", "either", "both"),
        default=None,
        help="which statistic raises 'alarm'",
    )
    parser.add_argument(
        "--on-delay",
        type=int,
        default=0,
        help="alarm only after N+1 consecutive exceedances",
    )
    parser.add_argument(
        "--off-delay",
        type=int,
        default=0,
        help="clear only after N+1 consecutive normal samples",
    )
    parser.add_argument(
        "--top",
        type=int,
        default=3,
        help="top variables (by RBC) stored with each event",
    )
    parser.add_argument(
        "--time-column",
        default="auto",
        help="time column; 'auto' takes 'time', 'timestamp' or 'datetime'; 'none'",
    )
    _add_sep_option(parser)
    parser.add_argument(
        "--nan-policy",
        choices=("score", "error"),
        default="score",
        help="a line with an empty cell or a status word (Bad, I/O Timeout, ...): "
        "'score' (default) scores it with the variables present (PCA) or gives it "
        "an empty alarm, and records a data-quality event for a status word; "
        "'error' records it as a bad row and skips it",
    )
    parser.add_argument(
        "--decimal",
        choices=(".", ","),
        default=None,
        help="decimal mark of the input (default: as the model was fitted, else '.')",
    )
    parser.add_argument(
        "--max-gap",
        type=_parse_gap,
        default=None,
        help="a step in time longer than this (15min, 2h, or a number) is a "
        "data-quality gap event (default 5 x the training's sampling step)",
    )
    parser.add_argument(
        "--ignore-extra",
        action="store_true",
        help="ignore columns that are not in the model",
    )
    parser.add_argument(
        "--ignore-denoiser",
        action="store_true",
        help="monitor raw rows with a model fitted with --denoise",
    )
    parser.add_argument(
        "--causal-denoiser",
        help="JSON of a fitted CausalWaveletDenoiser (to_dict) to apply",
    )
    parser.add_argument(
        "--batch-rows",
        type=int,
        default=1000,
        help="rows scored per batch (default 1000)",
    )
    parser.add_argument(
        "--checkpoint-every",
        type=int,
        default=10000,
        help="commit a checkpoint every N rows (default 10000)",
    )
    parser.add_argument(
        "--checkpoint-seconds",
        type=float,
        default=None,
        help="... or every S seconds (default 5; 1 for opc.tcp/mqtt inputs)",
    )
    parser.add_argument(
        "--sample-rows",
        type=int,
        default=10,
        help="rows per stored dashboard sample (table 'samples'; default 10)",
    )
    parser.add_argument(
        "--keep-samples",
        type=int,
        default=200_000,
        help="newest dashboard samples kept (default 200000)",
    )
    parser.add_argument(
        "--poll",
        type=float,
        default=0.2,
        help="seconds between looks at a file that has not grown",
    )
    parser.add_argument(
        "--reset",
        action="store_true",
        help="forget the checkpoint, events and bad rows; start over",
    )
    parser.set_defaults(handler=run_watch)


def run_watch(args: argparse.Namespace) -> int:
    """Handler of the ``watch`` command (``args`` from :func:`add_parser`).

    SIGINT and SIGTERM ask the watcher to stop after the current batch (it then
    flushes and commits a final checkpoint); the previous handlers are restored.

    Parameters
    ----------
    args : argparse.Namespace

    Returns
    -------
    int
        Exit code.
    """
    from ..watch import Watcher

    watcher = Watcher(args)

    def _stop(signum: int, frame: Any) -> None:
        watcher.stop_requested = True

    previous = {
        sig: signal.signal(sig, _stop) for sig in (signal.SIGINT, signal.SIGTERM)
    }
    try:
        return watcher.run()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
