"""``faultwatch watch``: the command line of the live monitor.

Holds the ``watch`` parser (:func:`add_parser`), the translation of its
arguments into the keywords of :class:`faultwatch.watch.Watcher`
(:func:`watcher_keywords`) and its handler (:func:`run_watch`), which installs
the SIGINT/SIGTERM handlers and runs the watcher (the library-level state
machine: input, checkpoints, SQLite events). Live inputs (OPC UA, MQTT) are
opened by :func:`faultwatch.live.sources.open_source`, handed to the watcher.
Errors are printed by the single handler in :func:`faultwatch.cli.main`; run
it as ``faultwatch watch ...`` or ``python -m faultwatch.cli watch ...``.

May import: the standard library and :mod:`faultwatch.cli._common` at module
level; :mod:`faultwatch.exceptions`, :mod:`faultwatch.watch` and
:mod:`faultwatch.live.sources` only inside the functions. Nothing in the
library imports this module.
"""

from __future__ import annotations

import argparse
import signal
from typing import Any

from ._common import add_scoring_options, add_sep_option, parse_gap

__all__ = ["add_parser", "run_stoppable", "run_watch", "watcher_keywords"]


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
    add_scoring_options(parser)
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
    add_sep_option(parser)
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
        type=parse_gap,
        default=None,
        help="a step in time longer than this (15min, 2h, or a number) is a "
        "data-quality gap event and dynamic detectors restart after it, as in "
        "monitor (default 5 x the training's sampling step)",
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


def _open_live(url: str, variables: Any, *, map_path: str | None, poll: float) -> Any:
    """Open an OPC UA or MQTT input (:func:`faultwatch.live.sources.open_source`)."""
    from ..exceptions import DataError
    from ..live.sources import is_live_input, open_source

    if not is_live_input(url):
        raise DataError(
            f"{url}: unknown kind of input; give a file, - (stdin), "
            "opc.tcp://HOST:PORT or mqtt://HOST:PORT/TOPIC."
        )
    return open_source(url, variables, map_path=map_path, poll=poll)


def watcher_keywords(args: argparse.Namespace) -> dict[str, Any]:
    """The keywords of :class:`faultwatch.watch.Watcher` for parsed ``watch``
    arguments.

    Parameters
    ----------
    args : argparse.Namespace
        From the parser of :func:`add_parser`.

    Returns
    -------
    dict
    """
    return {
        "model": args.model,
        "source": args.input,
        "alarms": args.alarms,
        "out": args.out,
        "checkpoint": args.checkpoint,
        "follow": args.follow,
        "map_path": args.map,
        "threshold": args.threshold,
        "window": args.window,
        "adaptive_confidence": args.adaptive_confidence,
        "alarm_rule": args.statistic,
        "on_delay": args.on_delay,
        "off_delay": args.off_delay,
        "top": args.top,
        "time_column": args.time_column,
        "sep": args.sep,
        "nan_policy": args.nan_policy,
        "decimal": args.decimal,
        "max_gap": args.max_gap,
        "ignore_extra": args.ignore_extra,
        "ignore_denoiser": args.ignore_denoiser,
        "causal_denoiser": args.causal_denoiser,
        "batch_rows": args.batch_rows,
        "checkpoint_every": args.checkpoint_every,
        "checkpoint_seconds": args.checkpoint_seconds,
        "sample_rows": args.sample_rows,
        "keep_samples": args.keep_samples,
        "poll": args.poll,
        "reset": args.reset,
        "open_live": _open_live,
    }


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

    return run_stoppable(Watcher(**watcher_keywords(args)))


def run_stoppable(watcher: Any) -> Any:
    """``watcher.run()``, with SIGINT and SIGTERM asking it to stop.

    A signal sets ``watcher.stop_requested``: the watcher stops after the
    current batch, flushes and commits a final checkpoint. The previous
    handlers are restored. Used by ``watch`` and ``fleet watch``.

    Parameters
    ----------
    watcher : Watcher or FleetWatcher
        Anything with ``run()`` and a ``stop_requested`` attribute.

    Returns
    -------
    What ``watcher.run()`` returns.
    """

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
