"""``faultwatch fleet fit``, ``fleet monitor`` and ``fleet watch``: one model per asset.

Holds the parsers and handlers; the work is :mod:`faultwatch.fleet`
(on Dask through :mod:`faultwatch.dask`'s client, or in one process with
``--engine local``; ``fleet watch`` runs a :class:`faultwatch.fleet.FleetWatcher`
in this process, stopped by SIGINT/SIGTERM after the current batch).

May import: the standard library, :mod:`faultwatch.exceptions` and the other
``faultwatch.cli`` modules at module level; the library (``fleet``, ``dask``,
``_base``) only inside the handlers.
"""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator
from typing import Any

from ..exceptions import DataError
from ._common import (
    add_scoring_options,
    add_sep_option,
    add_table_options,
    detector_params,
    parse_components,
    parse_gap,
    parse_param,
    resolve_reading,
    split_names,
)

__all__ = ["add_parser"]


@contextlib.contextmanager
def _client(args: argparse.Namespace) -> Iterator[Any]:
    if args.engine == "local":
        if args.workers is not None or args.scheduler is not None:
            raise DataError("--workers and --scheduler need --engine dask.")
        yield None
        return
    from ..dask import open_client

    with open_client(args.workers, args.scheduler) as client:
        yield client


def _cmd_fleet_fit(args: argparse.Namespace) -> int:
    from .._base import detector_for_method
    from ..fleet import fit_fleet

    method = args.method or "pca"
    cls = detector_for_method(method)
    if cls.needs_commands:
        raise DataError(
            f"fleet fit does not take --commands yet; --method {method} needs them."
        )
    params = detector_params(args, cls, [])
    with _client(args) as client:
        index = fit_fleet(
            args.data,
            args.output,
            by=args.by,
            method=method,
            params=params,
            engine=args.engine,
            client=client,
            time_column=args.time_column,
            exclude=split_names(args.exclude),
            nan_policy=args.nan_policy,
            non_numeric=args.non_numeric,
            sep=args.sep,
        )
    ok = index[index["status"] == "ok"]
    failed = index[index["status"] != "ok"]
    print(
        f"fitted {len(ok)} {method} model(s) of {len(index)} asset(s) "
        f"({args.engine}); index written to {args.output}/index.json"
    )
    for row in failed.itertuples():
        print(f"  {row.asset}: {row.status}")
    return 1 if len(failed) else 0


def _cmd_fleet_monitor(args: argparse.Namespace) -> int:
    from ..fleet import monitor_fleet

    resolve_reading(args, None)  # monitor's defaults: missing values scored
    with _client(args) as client:
        report = monitor_fleet(
            args.models,
            args.data,
            args.output,
            by=args.by,
            engine=args.engine,
            client=client,
            threshold=args.threshold,
            window=args.window,
            adaptive_confidence=args.adaptive_confidence,
            alarm_rule=args.statistic,
            ignore_extra=args.ignore_extra,
            max_gap=args.max_gap,
            time_column=args.time_column,
            exclude=split_names(args.exclude),
            nan_policy=args.nan_policy,
            non_numeric=args.non_numeric,
            sep=args.sep,
        )
    summary = report.summary
    alarmed = summary[summary["alarm_rows"] > 0] if len(summary) else summary
    print(
        f"scored {len(summary)} asset(s); {len(alarmed)} with alarms, "
        f"{len(report.events)} alarm event(s)"
    )
    _print_ranked(alarmed)
    if report.missing:
        print(f"  no data for {len(report.missing)} asset(s): {_some(report.missing)}")
    if report.extra:
        print(
            f"  no model for {len(report.extra)} asset(s), not scored: "
            f"{_some(report.extra)}"
        )
    for asset, reason in report.failed.items():
        print(f"  {asset}: failed: {reason}")
    print(f"results written to {args.output}/ (summary.csv, events.csv, per asset)")
    return 1 if report.failed else 0


def _cmd_fleet_watch(args: argparse.Namespace) -> int:
    from ..fleet import FleetWatcher
    from .watch import run_stoppable

    watcher = FleetWatcher(
        args.models,
        args.input,
        args.alarms,
        by=args.by,
        follow=args.follow,
        checkpoint=args.checkpoint,
        threshold=args.threshold,
        window=args.window,
        adaptive_confidence=args.adaptive_confidence,
        alarm_rule=args.statistic,
        on_delay=args.on_delay,
        off_delay=args.off_delay,
        top=args.top,
        time_column=None if args.time_column == "none" else args.time_column,
        sep=args.sep,
        decimal=args.decimal,
        silent_after=args.silent_after,
        batch_rows=args.batch_rows,
        checkpoint_every=args.checkpoint_every,
        checkpoint_seconds=args.checkpoint_seconds,
        poll=args.poll,
        reset=args.reset,
    )
    report = run_stoppable(watcher)
    summary = report.summary
    alarmed = summary[summary["alarm_rows"] > 0] if len(summary) else summary
    print(
        f"{'stopped' if report.stopped else 'end of input'}: "
        f"{report.rows_scored} row(s) of {len(summary)} asset(s) scored; "
        f"{len(alarmed)} with alarms; {report.events} event(s) and "
        f"{report.bad_rows} bad row(s) recorded this run in {args.alarms}"
    )
    _print_ranked(alarmed)
    if report.unknown:
        counts = [f"{a} ({n} rows)" for a, n in report.unknown.items()]
        print(
            f"  not scored (no usable model), {len(counts)} asset(s): {_some(counts)}"
        )
    if report.silent:
        print(f"  silent: {len(report.silent)} asset(s): {_some(report.silent)}")
    if report.missing:
        print(
            f"  no rows yet from {len(report.missing)} asset(s): "
            f"{_some(report.missing)}"
        )
    if args.summary:
        from ..io import write_table

        write_table(summary, args.summary)
    return 0


def _some(names: list[str], limit: int = 8) -> str:
    shown = ", ".join(names[:limit])
    return shown + (f", ... ({len(names) - limit} more)" if len(names) > limit else "")


def _print_ranked(alarmed: Any) -> None:
    """The ten assets that alarmed first (a fleet summary's ranked rows)."""
    for row in alarmed.head(10).itertuples():
        when = row.first_alarm_time
        when = row.first_alarm_row if when is None or when != when else when
        print(
            f"  {row.rank}. {row.asset}: first alarm at {when}, "
            f"{100 * row.alarm_share:.2f} % of {row.rows} rows, {row.events} event(s)"
        )


def _add_common(parser: argparse.ArgumentParser, *, scoring: bool = False) -> None:
    parser.add_argument(
        "--by",
        default="asset",
        help="how assets are told apart: a column, or a directory key "
        "(asset=P7/...), of that name (default 'asset'); 'file': one asset per file",
    )
    parser.add_argument("--exclude", help="comma-separated columns to leave out")
    parser.add_argument(
        "--engine",
        choices=("dask", "local"),
        default="dask",
        help="'dask' (default): one task per asset on a Dask cluster; "
        "'local': a loop in this process",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help="worker processes of the local Dask cluster (default: CPUs)",
    )
    parser.add_argument(
        "--scheduler", default=None, help="address of a running Dask scheduler"
    )
    add_table_options(parser, scoring=scoring)


def add_parser(commands: Any) -> None:
    """Add ``fleet fit``, ``fleet monitor`` and ``fleet watch`` to ``faultwatch``.

    Parameters
    ----------
    commands : argparse._SubParsersAction
        From ``parser.add_subparsers()``.
    """
    fleet = commands.add_parser(
        "fleet",
        help="one model per asset: fit, monitor and watch fleets",
        description="Fit and score one model per asset (pumps, motors, ...), in "
        "parallel on Dask, or watch their live rows (docs/scale-out.md).",
    )
    sub = fleet.add_subparsers(dest="fleet_command", metavar="COMMAND", required=True)
    fit = sub.add_parser(
        "fit",
        help="fit one model per asset",
        description="Fit one model per asset into a model directory with an "
        "index (asset, detector, training rows, limits, fingerprint).",
    )
    fit.add_argument("data", nargs="+", help="directory, glob or files of the assets")
    fit.add_argument("-o", "--output", required=True, help="model directory to write")
    fit.add_argument(
        "--method", help="registered detector (default pca; see 'faultwatch fit')"
    )
    fit.add_argument(
        "--components", type=parse_components, default=None, help="PCA components"
    )
    fit.add_argument("--cpv", type=float, default=None, help="CPV target")
    fit.add_argument("--confidence", type=float, default=None, help="limit confidence")
    fit.add_argument(
        "--q-limit", choices=("jackson-mudholkar", "box"), default=None, help="Q limit"
    )
    fit.add_argument(
        "--param",
        action="append",
        type=parse_param,
        metavar="NAME=VALUE",
        help="any other detector parameter (repeatable, JSON values)",
    )
    _add_common(fit)
    fit.set_defaults(handler=_cmd_fleet_fit)

    monitor = sub.add_parser(
        "monitor",
        help="score every asset with its own model",
        description="Score every asset with its model; events carry the asset "
        "id; summary.csv ranks the assets by first alarm; assets without data "
        "or without a model are reported, not fatal.",
    )
    monitor.add_argument("models", help="model directory from 'faultwatch fleet fit'")
    monitor.add_argument("data", nargs="+", help="directory, glob or files")
    monitor.add_argument("-o", "--output", required=True, help="directory to write")
    add_scoring_options(monitor, whose="each model's")
    _add_common(monitor, scoring=True)
    monitor.set_defaults(handler=_cmd_fleet_monitor)
    _add_watch(sub)


def _add_watch(sub: Any) -> None:
    watch = sub.add_parser(
        "watch",
        help="score the live rows of a fleet, each asset with its own model",
        description="Follow a CSV (or standard input, or a directory of arriving "
        "CSV files) whose rows name their asset; score each asset with its own "
        "model and online state; events (with the asset) go to the SQLite file "
        "'faultwatch serve' shows. Restart with the same arguments to resume.",
    )
    watch.add_argument("models", help="model directory from 'faultwatch fleet fit'")
    watch.add_argument(
        "input",
        help="CSV file with a header line, - for standard input, or a "
        "directory of CSV files (read in natural name order)",
    )
    watch.add_argument(
        "--by", default="asset", help="column naming each row's asset (default asset)"
    )
    watch.add_argument(
        "--alarms", required=True, help="SQLite file for events and the checkpoint"
    )
    watch.add_argument(
        "--follow",
        action="store_true",
        help="keep waiting for new rows (and files); stop with Ctrl-C or SIGTERM",
    )
    watch.add_argument("--checkpoint", help="also write the checkpoint as JSON here")
    watch.add_argument(
        "--summary", help="write the ranked asset summary here at the end (.csv)"
    )
    add_scoring_options(watch, whose="each model's")
    watch.add_argument("--on-delay", type=int, default=0, help="alarm on-delay")
    watch.add_argument("--off-delay", type=int, default=0, help="alarm off-delay")
    watch.add_argument(
        "--top", type=int, default=3, help="variables to blame stored per event"
    )
    watch.add_argument(
        "--time-column",
        default="auto",
        help="time column; 'auto' takes 'time', 'timestamp' or 'datetime'; 'none'",
    )
    add_sep_option(watch)
    watch.add_argument(
        "--decimal", choices=(".", ","), default=None, help="decimal mark (default .)"
    )
    watch.add_argument(
        "--silent-after",
        type=parse_gap,
        default=None,
        help="an asset is silent when the stream's time is this far past its last "
        "row (a number in the time column's units, or 15min, 2h; lines without a "
        "time column); default 60, or 10000 lines",
    )
    watch.add_argument(
        "--batch-rows",
        type=int,
        default=10000,
        help="most lines per batch (default 10000)",
    )
    watch.add_argument(
        "--checkpoint-every",
        type=int,
        default=10000,
        help="commit every N rows (default 10000)",
    )
    watch.add_argument(
        "--checkpoint-seconds",
        type=float,
        default=5.0,
        help="... or every S seconds (default 5)",
    )
    watch.add_argument(
        "--poll",
        type=float,
        default=0.2,
        help="seconds between looks at an input that has not grown",
    )
    watch.add_argument(
        "--reset",
        action="store_true",
        help="forget the checkpoint and the stored events; start over",
    )
    watch.set_defaults(handler=_cmd_fleet_watch)
