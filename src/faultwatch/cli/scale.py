"""``--engine dask`` of ``faultwatch fit`` and ``faultwatch monitor``.

Holds the shared engine options (:func:`add_engine_options`: ``--engine``,
``--workers``, ``--scheduler``) and the two handlers that run on Dask
(:func:`fit_with_dask`, :func:`monitor_with_dask`); :mod:`faultwatch.cli.model`
calls them when ``--engine dask`` is given. The work itself is library code
in :mod:`faultwatch.dask`.

May import: the standard library, :mod:`faultwatch.exceptions` and the other
``faultwatch.cli`` modules at module level; :mod:`faultwatch.dask` (and with it
dask and distributed), numpy and the library only inside the handlers.
"""

from __future__ import annotations

import argparse

from ..exceptions import DataError

__all__ = ["add_engine_options", "fit_with_dask", "monitor_with_dask"]


def add_engine_options(parser: argparse.ArgumentParser) -> None:
    """Add ``--engine``, ``--workers`` and ``--scheduler`` to a command."""
    group = parser.add_argument_group(
        "scale-out (docs/scale-out.md; needs pip install 'faultwatch[dask]')"
    )
    group.add_argument(
        "--engine",
        choices=("local", "dask"),
        default="local",
        help="'local' (default): one process; 'dask': the data is a directory or "
        "glob of Parquet/CSV partitions, processed in parallel by Dask",
    )
    group.add_argument(
        "--workers",
        type=int,
        default=None,
        help="--engine dask: worker processes of a local cluster (default: CPUs)",
    )
    group.add_argument(
        "--scheduler",
        default=None,
        help="--engine dask: address of a running Dask scheduler "
        "(tcp://host:8786, from 'dask scheduler') instead of a local cluster",
    )


def check_engine_options(args: argparse.Namespace) -> None:
    """``--workers``/``--scheduler`` only with ``--engine dask``."""
    if getattr(args, "engine", "local") != "dask" and (
        getattr(args, "workers", None) is not None
        or getattr(args, "scheduler", None) is not None
    ):
        raise DataError("--workers and --scheduler need --engine dask.")


def _where(args: argparse.Namespace) -> str:
    if args.scheduler:
        return f"the scheduler at {args.scheduler}"
    return f"a local cluster of {args.workers or 'one worker per CPU'} worker(s)"


def fit_with_dask(args: argparse.Namespace) -> int:
    """``faultwatch fit PATH --engine dask``: moments per partition, merged
    (calibrated-cva and drift: and their cross-validation by partition folds)."""
    from .. import dask as engine
    from .._base import detector_for_method
    from ..io import save_model
    from ..io.batches import table_columns
    from ._common import detector_params, split_names

    if split_names(args.commands):
        raise DataError(
            "--engine dask fits pca, dpca, cva, calibrated-cva or drift from "
            "partitioned data; the command-driven detectors (--commands) are "
            "fitted in one process."
        )
    unsupported = [
        flag
        for flag, given in (
            ("--out-of-core", args.out_of_core),
            ("--denoise", args.denoise),
            ("--drop-constant", args.drop_constant),
            ("--non-numeric missing", args.non_numeric == "missing"),
            ("--nan-policy ffill", args.nan_policy == "ffill"),
        )
        if given
    ]
    if unsupported:
        raise DataError(
            f"--engine dask cannot be combined with {', '.join(unsupported)}."
        )
    method = args.method or "pca"
    cls = detector_for_method(method)
    params = detector_params(args, cls, [])
    detector = cls(**params)
    engine.check_fittable(detector)  # refuse early, before starting a cluster
    parts = engine.find_partitions(args.train)
    excluded = split_names(args.exclude)
    time_name, variables = table_columns(
        parts[0].path, time_column=args.time_column, sep=args.sep
    )
    if not args.keep_labels:
        from ..io import LABEL_COLUMN_CANDIDATES

        excluded += [
            c
            for c in variables
            if c.lower() in LABEL_COLUMN_CANDIDATES and c not in excluded
        ]
    with engine.open_client(args.workers, args.scheduler) as client:
        detector = engine.fit_partitions(
            parts,
            detector,
            client=client,
            time_column=args.time_column,
            exclude=excluded,
            nan_policy=args.nan_policy,
            sep=args.sep,
            batch_rows=args.batch_rows,
        )
    n_rows = detector.n_training_rows_
    save_model(
        args.output,
        detector,
        time_column=time_name,
        metadata={
            "method": method,
            "engine": "dask",
            "train_files": [p.path for p in parts],
            "train_rows": n_rows,
            "partitions": len(parts),
            "excluded_columns": excluded,
        },
    )
    if args.method is None:
        print(
            "note: --engine dask fits pca unless --method dpca, cva, calibrated-cva "
            "or drift is given"
        )
    print(
        f"fitted {method} on {len(parts)} partition(s) with {_where(args)}: "
        f"{detector.summary()}"
    )
    print(f"model written to {args.output}")
    return 0


def monitor_with_dask(args: argparse.Namespace) -> int:
    """``faultwatch monitor MODEL PATH --engine dask -o OUTDIR``."""
    from .. import dask as engine
    from ..io import load_model
    from ._common import split_names

    if args.chart:
        raise DataError(
            "--chart draws one series in one process; leave it out with "
            "--engine dask (the output directory holds every row)."
        )
    saved = load_model(args.model)
    parts = engine.find_partitions(args.data)
    with engine.open_client(args.workers, args.scheduler) as client:
        report = engine.score_partitions(
            saved,
            parts,
            args.output,
            client=client,
            threshold=args.threshold,
            window=args.window,
            adaptive_confidence=args.adaptive_confidence,
            alarm_rule=args.statistic,
            time_column=args.time_column,
            exclude=split_names(args.exclude),
            nan_policy=args.nan_policy,
            non_numeric=args.non_numeric,
            sep=args.sep,
            ignore_extra=args.ignore_extra,
            max_gap=args.max_gap,
        )
    shares = ", ".join(
        f"{name} {100 * count / max(report.rows, 1):.2f} %"
        for name, count in report.exceed.items()
    )
    print(
        f"{report.rows} samples in {len(report.parts)} partition(s) with "
        f"{_where(args)}; alarm on {100 * report.alarms / max(report.rows, 1):.2f} % "
        f"({shares}); {len(report.events)} alarm event(s); threshold "
        f"{report.threshold}"
    )
    for event in report.events.head(5).itertuples():
        print(f"  event rows {event.start}-{event.end - 1}, peak {event.peak:.4g}")
    if len(report.events) > 5:
        print(f"  ... {len(report.events) - 5} more")
    print(f"results written to {args.output}/ (part-*.parquet, events.csv)")
    return 0
