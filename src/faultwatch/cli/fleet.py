"""``faultwatch fleet fit`` and ``faultwatch fleet monitor``: one model per asset.

Holds the parsers and handlers; the work is :mod:`faultwatch.fleet`
(on Dask through :mod:`faultwatch.dask`'s client, or in one process with
``--engine local``).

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
from ._common import _add_table_options, _parse_components, _split_names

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
    from .model import _detector_params

    method = args.method or "pca"
    cls = detector_for_method(method)
    if cls.needs_commands:
        raise DataError(
            f"fleet fit does not take --commands yet; --method {method} needs them."
        )
    params = _detector_params(args, cls, [])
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
            exclude=_split_names(args.exclude),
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
            alarm_rule=args.statistic,
            ignore_extra=args.ignore_extra,
            time_column=args.time_column,
            exclude=_split_names(args.exclude),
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
    for row in alarmed.head(10).itertuples():
        when = row.first_alarm_time
        when = row.first_alarm_row if when is None or when != when else when
        print(
            f"  {row.rank}. {row.asset}: first alarm at {when}, "
            f"{100 * row.alarm_share:.2f} % of {row.rows} rows, {row.events} event(s)"
        )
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


def _some(names: list[str], limit: int = 8) -> str:
    shown = ", ".join(names[:limit])
    return shown + (f", ... ({len(names) - limit} more)" if len(names) > limit else "")


def _add_common(parser: argparse.ArgumentParser) -> None:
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
    _add_table_options(parser)


def add_parser(commands: Any) -> None:
    """Add ``fleet fit`` and ``fleet monitor`` to the ``faultwatch`` command.

    Parameters
    ----------
    commands : argparse._SubParsersAction
        From ``parser.add_subparsers()``.
    """
    fleet = commands.add_parser(
        "fleet",
        help="one model per asset: fit and monitor fleets",
        description="Fit and score one model per asset (pumps, motors, ...), in "
        "parallel on Dask (docs/scale-out.md).",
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
        "--components", type=_parse_components, default=None, help="PCA components"
    )
    fit.add_argument("--cpv", type=float, default=None, help="CPV target")
    fit.add_argument("--confidence", type=float, default=None, help="limit confidence")
    fit.add_argument(
        "--q-limit", choices=("jackson-mudholkar", "box"), default=None, help="Q limit"
    )
    fit.add_argument(
        "--param",
        action="append",
        type=_parse_param_lazy,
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
    monitor.add_argument(
        "--threshold",
        choices=("fixed", "adaptive", "combined", "vsa"),
        default=None,
        help="PCA: threshold (default: each model's)",
    )
    monitor.add_argument("--window", type=int, default=None, help="PCA: window")
    monitor.add_argument("--statistic", default=None, help="alarm rule")
    monitor.add_argument(
        "--ignore-extra", action="store_true", help="ignore columns not in a model"
    )
    _add_common(monitor)
    monitor.set_defaults(handler=_cmd_fleet_monitor)


def _parse_param_lazy(text: str) -> tuple[str, Any]:
    from .model import _parse_param

    return _parse_param(text)
