"""Fleets of assets: one model per asset, fitted and scored in parallel.

An operator runs the same kind of asset many times over (pumps, motors,
turbines); each needs its own model of normal operation. The assets of a data
set are found by :func:`find_assets`: by a Hive directory key
(``asset=P7/part-0.parquet``), by a column of the tables (``--by asset``), or
one asset per file (``by="file"``).

- :func:`fit_fleet` fits one detector per asset (any registered detector, each
  on its own asset's rows) into a model directory: one JSON model per asset
  and an index (``index.json``, ``index.csv``: asset, detector, training rows,
  fixed limits, fingerprint, model file, status).
- :func:`monitor_fleet` scores every asset with its own model: one Parquet
  file per asset (its rows carry the asset id), ``events.csv`` (every alarm
  event with its asset), ``summary.csv`` (the assets ranked by their first
  alarm) and ``summary.json`` (with the assets that have a model but no data,
  or data but no model: reported, not fatal).

Both run one task per asset on Dask (``engine="dask"``, on ``client``) or in a
plain loop in this process (``engine="local"``). Output directories appear
only when complete (written under a temporary name, then renamed).

- :class:`FleetWatcher` (``faultwatch fleet watch``) follows live rows of a
  whole fleet (a growing CSV, standard input, or a directory of arriving CSV
  files), routes each row to its asset's model, keeps one online state per
  asset and writes the events, with their asset, into the SQLite file that
  ``faultwatch serve`` shows; checkpointed per asset, so it resumes after a
  restart. Unknown and silent assets are reported, not fatal.

May import: NumPy, pandas and the faultwatch library below the CLI (``io``,
``alarms``, ``_base``, ``operating``, ``quality``, ``scoring``, ``streaming``,
``lines`` (the line input
and the watchers' read loop), ``watch`` (the per-asset stream), ``wavelets``);
dask only inside the functions, for ``engine="dask"``.
"""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import sqlite3
import sys
import time as _time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .exceptions import DataError, FaultwatchError
from .lines import LineWatcher, header_columns
from .watch import AssetStream

__all__ = [
    "FleetReport",
    "FleetWatchReport",
    "FleetWatcher",
    "find_assets",
    "fit_fleet",
    "monitor_fleet",
]

#: Index file of a model directory.
INDEX = "index.json"

ENGINES = ("dask", "local")


def _safe_name(asset: str) -> str:
    """A file name for an asset id (other characters become ``_``)."""
    name = re.sub(r"[^A-Za-z0-9._-]", "_", asset)
    return name if name and not name.startswith(".") else f"_{name}"


def _run(
    tasks: list[tuple[Callable[..., Any], tuple]], engine: str, client: Any
) -> list[Any]:
    """Run independent tasks: in a loop, or as Dask tasks."""
    if engine not in ENGINES:
        raise DataError(f"engine must be one of {ENGINES}; got {engine!r}.")
    if engine == "local":
        return [func(*args) for func, args in tasks]
    import dask

    from .dask import compute

    graphs = [dask.delayed(func, pure=False)(*args) for func, args in tasks]
    return list(compute(*graphs, client=client))


def _read_raw(path: str, sep: str | None) -> pd.DataFrame:
    from .io import csv_separator

    if Path(path).suffix.lower() == ".parquet":
        return pd.read_parquet(path)
    return pd.read_csv(path, sep=csv_separator(path, sep))


def _split_file(
    path: str, by: str, scratch: str, number: int, sep: str | None
) -> dict[str, str]:
    """Split one table by its ``by`` column into one Parquet piece per asset."""
    frame = _read_raw(path, sep)
    frame.columns = [str(c).strip() for c in frame.columns]
    if by not in frame.columns:
        raise DataError(
            f"{path}: no column {by!r} to group the assets by (its columns: "
            f"{list(frame.columns)}); partitions named {by}=VALUE/ or --by file "
            "work too."
        )
    labels = frame[by]
    if labels.isna().any():
        row = int(np.flatnonzero(labels.isna().to_numpy())[0])
        raise DataError(f"{path}: column {by!r} is empty at row {row}.")
    pieces: dict[str, str] = {}
    rest = frame.drop(columns=[by])
    for asset, rows in rest.groupby(labels.astype(str), sort=False):
        target = Path(scratch) / _safe_name(asset) / f"piece-{number:05d}.parquet"
        target.parent.mkdir(parents=True, exist_ok=True)
        rows.reset_index(drop=True).to_parquet(target, index=False)
        pieces[str(asset)] = str(target)
    return pieces


def find_assets(
    source: Any,
    *,
    by: str = "asset",
    scratch: str | Path | None = None,
    engine: str = "local",
    client: Any = None,
    sep: str | None = None,
) -> dict[str, list[str]]:
    """The assets of a data set and the files that hold each one's rows.

    Parameters
    ----------
    source : path, glob, directory, or a list of them
        As :func:`faultwatch.dask.find_partitions`.
    by : str, default "asset"
        ``"file"``: each file is one asset (named by the file's stem). Else a
        Hive key (``asset=P7/``) when every partition has it, or a column of
        the tables: each table is then split by it (into ``scratch``).
    scratch : path, optional
        Directory for the split pieces (column grouping only).
    engine : {"local", "dask"}
    client : distributed.Client, optional
    sep : str, optional
        CSV separator.

    Returns
    -------
    dict of str to list of str
        Asset id -> files, in series order.

    Raises
    ------
    DataError
        No partitions, a missing ``by`` column, two files of one name with
        ``by="file"``.
    """
    from .dask import find_partitions

    parts = find_partitions(source)
    assets: dict[str, list[str]] = {}
    if by == "file":
        for part in parts:
            if part.name in assets:
                raise DataError(
                    f"Two files are named {part.name!r} ({assets[part.name][0]} and "
                    f"{part.path}); with --by file each file is one asset."
                )
            assets[part.name] = [part.path]
        return assets
    if all(by in part.keys for part in parts):
        for part in parts:
            assets.setdefault(part.keys[by], []).append(part.path)
        return assets
    if scratch is None:
        raise DataError("Grouping by a column needs a scratch directory.")
    tasks = [
        (_split_file, (p.path, by, str(scratch), k, sep)) for k, p in enumerate(parts)
    ]
    for pieces in _run(tasks, engine, client):
        for asset, path in pieces.items():
            assets.setdefault(asset, []).append(path)
    return assets


def _read_asset(paths: list[str], options: Any) -> list[Any]:
    return [options.read(path) for path in paths]


def _limits(data: Any) -> dict[str, float]:
    """Every fixed limit in a model's ``to_dict`` (keys ending in ``limit``)."""
    found: dict[str, float] = {}

    def walk(node: Any, prefix: str) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                name = f"{prefix}{key}"
                if isinstance(value, float) and key.endswith("limit"):
                    found[name] = value
                elif isinstance(value, dict) and key != "params":
                    walk(value, f"{name}.")

    walk(data, "")
    return found


def _write_json_atomic(path: Path, writer: Callable[[Path], None]) -> None:
    from .io import write_atomic

    write_atomic(path, writer)


def _fit_asset(
    asset: str,
    paths: list[str],
    method: str,
    params: dict[str, Any],
    target: str,
    options: Any,
) -> dict[str, Any]:
    """Fit one asset's model and write it; an index row (failures recorded)."""
    from ._base import detector_for_method
    from .io import save_model
    from .operating import OperatingReference
    from .quality import QualityReference

    row: dict[str, Any] = {"asset": asset, "method": method, "model": Path(target).name}
    try:
        tables = _read_asset(paths, options)
        runs = [t.data for t in tables]
        detector = detector_for_method(method)(**params)
        detector.fit(runs if len(runs) > 1 else runs[0])
        n_rows = int(sum(len(r) for r in runs))
        # the data-quality reference, as ``faultwatch fit`` stores it: fleet
        # monitor then writes the dq_* and quality columns monitor writes
        steps = [t.report.step for t in tables if t.report and t.report.step]
        reference = QualityReference.from_training(
            runs, step=float(np.median(steps)) if steps else None
        )
        reading = {"quality": reference.to_dict()}
        operating = OperatingReference.from_training(runs)  # as fit stores it
        if operating is not None:
            reading["operating"] = operating.to_dict()
        _write_json_atomic(
            Path(target),
            lambda p: save_model(
                p,
                detector,
                time_column=tables[0].time_name,
                metadata={
                    "method": method,
                    "asset": asset,
                    "train_files": list(paths),
                    "train_rows": n_rows,
                    "excluded_columns": list(options.exclude),
                },
                reading=reading,
            ),
        )
    except FaultwatchError as exc:
        row.update(status=f"failed: {str(exc).splitlines()[0]}")
        return row
    row.update(
        status="ok",
        detector=detector.kind,
        training_rows=n_rows,
        limits=_limits(detector.to_dict()),
        fingerprint=detector.fingerprint(),
    )
    return row


def _drop_scratch(temporary: Path) -> None:
    """Remove the split pieces and any half-written file of a re-run task."""
    shutil.rmtree(temporary / ".pieces", ignore_errors=True)
    for path in temporary.glob(".*"):
        if path.is_file():
            path.unlink()


def fit_fleet(
    source: Any,
    output: str | Path,
    *,
    by: str = "asset",
    method: str = "pca",
    params: dict[str, Any] | None = None,
    engine: str = "dask",
    client: Any = None,
    time_column: str | None = "auto",
    exclude: Sequence[str] = (),
    nan_policy: str = "error",
    non_numeric: str = "error",
    sep: str | None = None,
) -> pd.DataFrame:
    """Fit one model per asset into a model directory with an index.

    Parameters
    ----------
    source : path, glob, directory, or a list of them
        The training data of every asset (see :func:`find_assets`).
    output : str or Path
        Model directory to write: ``<asset>.json`` per asset, ``index.json``
        and ``index.csv``. Replaced if it is an earlier model directory.
    by : str, default "asset"
        How the assets are told apart (:func:`find_assets`).
    method : str, default "pca"
        Registered detector name (``faultwatch fit --method``).
    params : dict, optional
        Its parameters (the same for every asset).
    engine : {"dask", "local"}
    client : distributed.Client, optional
    time_column, exclude, nan_policy, non_numeric, sep
        How the tables are read (:func:`faultwatch.io.read_table`).

    Returns
    -------
    DataFrame
        The index: ``asset, status, detector, method, training_rows, limits,
        fingerprint, model`` (``status`` is ``ok`` or ``failed: <reason>``;
        an asset whose data is bad does not stop the others).

    Examples
    --------
    >>> import numpy as np, pandas as pd, tempfile
    >>> from pathlib import Path
    >>> root = Path(tempfile.mkdtemp())
    >>> rng = np.random.default_rng(0)
    >>> for asset in ("P1", "P2"):
    ...     latent = rng.normal(size=(300, 1))
    ...     X = np.hstack([latent, 2 * latent]) + 0.1 * rng.normal(size=(300, 2))
    ...     frame = pd.DataFrame(X, columns=["a", "b"])
    ...     frame.to_csv(root / f"{asset}.csv", index=False)
    >>> index = fit_fleet(root, root / "models", by="file", engine="local",
    ...                   params={"n_components": 1})
    >>> index[["asset", "status", "training_rows"]].to_numpy().tolist()
    [['P1', 'ok', 300], ['P2', 'ok', 300]]
    """
    from ._base import detector_for_method

    detector_for_method(method)  # an unknown name stops before any work
    params = dict(params or {})
    output = Path(output)
    from .io import ReadOptions, publish_dir, staging_dir

    temporary = staging_dir(output, INDEX)
    options = ReadOptions(time_column, tuple(exclude), nan_policy, non_numeric, sep)
    try:
        assets = find_assets(
            source,
            by=by,
            scratch=temporary / ".pieces",
            engine=engine,
            client=client,
            sep=sep,
        )
        names = _file_names(assets)
        tasks = [
            (
                _fit_asset,
                (asset, paths, method, params, str(temporary / names[asset]), options),
            )
            for asset, paths in assets.items()
        ]
        rows = _run(tasks, engine, client)
        _drop_scratch(temporary)
        index = pd.DataFrame(rows)
        for column in ("detector", "training_rows", "limits", "fingerprint"):
            if column not in index:
                index[column] = None
        index = index[
            [
                "asset",
                "status",
                "detector",
                "method",
                "training_rows",
                "limits",
                "fingerprint",
                "model",
            ]
        ]
        (temporary / INDEX).write_text(
            json.dumps(
                {
                    "format": "faultwatch-fleet",
                    "by": by,
                    "method": method,
                    "assets": _records(index),
                },
                indent=1,
            )
        )
        flat = index.copy()
        flat["limits"] = [
            json.dumps(v) if v is not None else "" for v in flat["limits"]
        ]
        flat.to_csv(temporary / "index.csv", index=False)
        publish_dir(temporary, output)
    except BaseException:
        shutil.rmtree(temporary, ignore_errors=True)
        raise
    return index


def _records(frame: pd.DataFrame) -> list[dict[str, Any]]:
    records = []
    for row in frame.to_dict(orient="records"):
        clean = {}
        for key, value in row.items():
            if isinstance(value, float) and np.isnan(value):
                value = None
            elif isinstance(value, np.integer):
                value = int(value)
            clean[key] = value
        records.append(clean)
    return records


def _file_names(assets: dict[str, Any], suffix: str = ".json") -> dict[str, str]:
    names: dict[str, str] = {}
    taken: dict[str, str] = {}
    for asset in assets:
        name = _safe_name(asset) + suffix
        if name in taken:
            raise DataError(
                f"Assets {taken[name]!r} and {asset!r} map to the same file name "
                f"{name!r}; rename one."
            )
        taken[name] = asset
        names[asset] = name
    return names


# ---------------------------------------------------------------------------
# monitoring
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class FleetReport:
    """What :func:`monitor_fleet` wrote.

    Attributes
    ----------
    output : Path
    summary : DataFrame
        One row per scored asset, ranked by first alarm (time, else row;
        assets without alarm last): ``rank, asset, rows, alarm_rows,
        alarm_share, events, first_alarm_row, first_alarm_time, peak``.
    events : DataFrame
        Every alarm event: ``asset, start, end, start_time, end_time, peak``.
    missing : list of str
        Assets with a model but no data.
    extra : list of str
        Assets with data but no model (not scored).
    failed : dict of str to str
        Assets whose scoring failed, and why.
    """

    output: Path
    summary: pd.DataFrame
    events: pd.DataFrame
    missing: list[str] = field(default_factory=list)
    extra: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)


def _asset_rows(tables: list[Any], expected: list[str]) -> tuple[Any, ...]:
    """An asset's tables as one series: the model's variables, the time (None
    unless every table has one) and the status-word cells (or None)."""
    data = pd.concat([t.data[expected] for t in tables], ignore_index=True)
    time = None
    if all(t.time is not None for t in tables):
        time = pd.concat([t.time for t in tables], ignore_index=True)
    status = None
    if any(t.status is not None for t in tables):
        parts = []
        for table in tables:
            columns = list(table.data.columns)
            parts.append(
                np.zeros((len(table.data), len(expected)), dtype=bool)
                if table.status is None
                else table.status[:, [columns.index(c) for c in expected]]
            )
        status = np.vstack(parts)
    return data, time, status


def _score_asset(
    asset: str,
    paths: list[str],
    model_path: str,
    target: str,
    options: Any,
    scoring: dict[str, Any],
) -> dict[str, Any]:
    """Score one asset with its model (:func:`faultwatch.scoring.score_table`,
    as ``faultwatch monitor`` on the asset's rows); write its rows; summary and
    events."""
    from .alarms import alarm_events
    from .io import load_model, time_stamps
    from .scoring import (
        default_max_gap,
        gap_limit,
        model_operating,
        model_reference,
        score_table,
    )

    params = dict(scoring)
    ignore_extra = params.pop("ignore_extra", False)
    max_gap = params.pop("max_gap", None)
    try:
        saved = load_model(model_path)
        tables = _read_asset(paths, options)
        excluded = set((saved.metadata or {}).get("excluded_columns", []))
        expected = list(saved.monitor.variables_)
        for table in tables:
            missing = [c for c in expected if c not in table.data.columns]
            extra = [
                c for c in table.data.columns if c not in expected and c not in excluded
            ]
            if missing or (extra and not ignore_extra):
                raise DataError(
                    f"{table.source}: the model's variables {expected}; the data "
                    f"lacks {missing} and has extra {extra}."
                )
        data, time, status = _asset_rows(tables, expected)
        if saved.denoiser is not None:
            if data.isna().to_numpy().any():
                raise DataError(
                    f"{tables[0].source}: the model de-noises its input, which "
                    "needs every value; read with nan_policy ffill or drop."
                )
            data = saved.denoiser.transform(data)
        detector = saved.monitor.with_params(**params)
        reference = model_reference(saved, max_gap=max_gap)
        fallback = None if time is None else default_max_gap(time_stamps(time))
        gap = gap_limit(reference, max_gap, fallback)
        scored = score_table(
            detector,
            data,
            time=time,
            time_name=tables[0].time_name,
            status=status,
            reference=reference,
            max_gap=gap,
            operating=model_operating(saved),
        )
    except FaultwatchError as exc:
        return {"asset": asset, "failed": str(exc).splitlines()[0]}
    result = scored.result
    out = scored.frame
    out.insert(0, "asset", asset)
    temporary = Path(target).with_name(f".{Path(target).name}.{uuid.uuid4().hex}")
    out.to_parquet(temporary, index=False)
    os.replace(temporary, target)
    times = None if time is None else time.to_numpy()
    severity = np.nan_to_num(result.severity, nan=0.0)
    events = alarm_events(result.alarm, severity, name=result.rule)
    event_rows = [
        {
            "asset": asset,
            "start": e.start,
            "end": e.end,
            "start_time": None if times is None else times[e.start],
            "end_time": None if times is None else times[e.end - 1],
            "peak": e.peak,
        }
        for e in events
    ]
    alarm_rows = np.flatnonzero(result.alarm)
    first = int(alarm_rows[0]) if alarm_rows.size else None
    return {
        "asset": asset,
        "rows": int(result.alarm.size),
        "alarm_rows": int(alarm_rows.size),
        "alarm_share": float(result.alarm.mean()) if result.alarm.size else 0.0,
        "events": len(events),
        "first_alarm_row": first,
        "first_alarm_time": None if first is None or times is None else times[first],
        "peak": float(np.max(severity)) if result.alarm.size else None,
        "event_rows": event_rows,
    }


def _model_index(models: Path) -> dict[str, str]:
    index_path = models / INDEX
    if not index_path.exists():
        raise DataError(
            f"{models}: no {INDEX}; pass a model directory written by "
            "'faultwatch fleet fit'."
        )
    try:
        document = json.loads(index_path.read_text())
        rows = document["assets"]
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise DataError(f"{index_path}: corrupt fleet index ({exc!r}).") from None
    return {
        str(r["asset"]): str(models / r["model"]) for r in rows if r["status"] == "ok"
    }


def monitor_fleet(
    models: str | Path,
    source: Any,
    output: str | Path,
    *,
    by: str = "asset",
    engine: str = "dask",
    client: Any = None,
    threshold: str | None = None,
    window: int | None = None,
    adaptive_confidence: float | None = None,
    alarm_rule: str | None = None,
    ignore_extra: bool = False,
    max_gap: float | None = None,
    time_column: str | None = "auto",
    exclude: Sequence[str] = (),
    nan_policy: str = "error",
    non_numeric: str = "error",
    sep: str | None = None,
) -> FleetReport:
    """Score every asset with its own model (from :func:`fit_fleet`).

    Parameters
    ----------
    models : str or Path
        Model directory written by :func:`fit_fleet`.
    source : path, glob, directory, or a list of them
        Data of the assets (see :func:`find_assets`; each asset's files are
        one series, in path order).
    output : str or Path
        Directory to write: ``<asset>.parquet`` (every row, with ``asset``
        first), ``events.csv``, ``summary.csv``, ``summary.json``.
    by, engine, client
        As :func:`fit_fleet`.
    threshold, window, adaptive_confidence, alarm_rule : optional
        Scoring-time parameters, for every asset's detector that has them.
    ignore_extra : bool
        Leave out columns that are not in an asset's model.
    max_gap : float, optional
        A step in time longer than this restarts the detector and is a
        data-quality gap (default: the model's, else 5 x the median step).
    time_column, exclude, nan_policy, non_numeric, sep
        How the tables are read; ``nan_policy="score"`` and
        ``non_numeric="status"`` score rows with missing values and status
        words as ``faultwatch monitor`` does (each asset's rows are scored by
        :func:`faultwatch.scoring.score_table`: ``n_missing``, ``status`` and,
        for a model fitted by ``faultwatch fit``, the ``dq_*`` and ``quality``
        columns).

    Returns
    -------
    FleetReport
    """
    models = Path(models)
    known = _model_index(models)
    output = Path(output)
    from .io import ReadOptions, publish_dir, staging_dir

    temporary = staging_dir(output, "summary.json")
    options = ReadOptions(time_column, tuple(exclude), nan_policy, non_numeric, sep)
    scoring = {
        "threshold": threshold,
        "window": window,
        "adaptive_confidence": adaptive_confidence,
        "alarm_rule": alarm_rule,
    }
    scoring = {k: v for k, v in scoring.items() if v is not None}
    scoring["ignore_extra"] = ignore_extra
    scoring["max_gap"] = max_gap
    try:
        assets = find_assets(
            source,
            by=by,
            scratch=temporary / ".pieces",
            engine=engine,
            client=client,
            sep=sep,
        )
        scored = [a for a in assets if a in known]
        missing = sorted(a for a in known if a not in assets)
        extra = sorted(a for a in assets if a not in known)
        names = _file_names(assets, ".parquet")
        tasks = [
            (
                _score_asset,
                (
                    asset,
                    assets[asset],
                    known[asset],
                    str(temporary / names[asset]),
                    options,
                    scoring,
                ),
            )
            for asset in scored
        ]
        outcomes = _run(tasks, engine, client)
        _drop_scratch(temporary)
        failed = {o["asset"]: o["failed"] for o in outcomes if "failed" in o}
        good = [o for o in outcomes if "failed" not in o]
        events = pd.DataFrame(
            [e for o in good for e in o.pop("event_rows")],
            columns=["asset", "start", "end", "start_time", "end_time", "peak"],
        )
        summary = _ranked(pd.DataFrame(good))
        events.to_csv(temporary / "events.csv", index=False)
        summary.to_csv(temporary / "summary.csv", index=False)
        (temporary / "summary.json").write_text(
            json.dumps(
                {
                    "format": "faultwatch-fleet-scores",
                    "models": str(models),
                    "scored": len(good),
                    "missing": missing,
                    "extra": extra,
                    "failed": failed,
                    "ranking": _records(summary.astype(object)),
                },
                indent=1,
                default=str,
            )
        )
        publish_dir(temporary, output)
    except BaseException:
        shutil.rmtree(temporary, ignore_errors=True)
        raise
    return FleetReport(output, summary, events, missing, extra, failed)


def _ranked(summary: pd.DataFrame) -> pd.DataFrame:
    """Assets by first alarm (time when every asset has one, else row)."""
    columns = [
        "asset",
        "rows",
        "alarm_rows",
        "alarm_share",
        "events",
        "first_alarm_row",
        "first_alarm_time",
        "peak",
    ]
    if summary.empty:
        return pd.DataFrame(columns=["rank", *columns])
    summary = summary[columns]
    alarmed = summary["first_alarm_row"].notna()
    times = summary["first_alarm_time"]
    use_time = bool(times[alarmed].notna().all()) and alarmed.any()
    key = times if use_time else summary["first_alarm_row"]
    order = sorted(
        range(len(summary)),
        key=lambda i: (
            not alarmed.iloc[i],
            key.iloc[i] if alarmed.iloc[i] else 0,
            summary["asset"].iloc[i],
        ),
    )
    ranked = summary.iloc[order].reset_index(drop=True)
    ranked.insert(0, "rank", np.arange(1, len(ranked) + 1))
    return ranked


# ---------------------------------------------------------------------------
# watching: the live rows of a fleet
# ---------------------------------------------------------------------------

#: ``format`` of the fleet watcher's checkpoint (``watch_state.monitor_state``).
WATCH_FORMAT = "faultwatch-fleet-watch"

#: File types a watched directory is read for.
_WATCH_SUFFIXES = (".csv", ".txt")


def _natural(text: str) -> list[Any]:
    """Sort key: ``part-2`` before ``part-10``."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", text)]


@dataclass(frozen=True)
class FleetWatchReport:
    """What :meth:`FleetWatcher.run` saw (over every run on the alarms file).

    Attributes
    ----------
    summary : DataFrame
        The assets that sent rows, ranked by first alarm as
        :func:`monitor_fleet` ranks them (``first_alarm_time`` as read), with a
        ``status`` (``ok`` or ``silent``).
    unknown : dict of str to int
        Assets whose rows could not be scored (no model, or a model that cannot
        run on a stream), and how many rows each sent.
    silent : list of str
        Assets with a model that went silent and are still silent.
    missing : list of str
        Assets with a model that have not sent a row.
    rows_scored : int
        Rows scored, all assets together.
    events : int
        Events written in this run (fault and data-quality).
    bad_rows : int
        Bad rows recorded in this run.
    stopped : bool
        True when asked to stop (signal), False at the end of the input.
    """

    summary: pd.DataFrame
    unknown: dict[str, int]
    silent: list[str]
    missing: list[str]
    rows_scored: int
    events: int
    bad_rows: int
    stopped: bool


class _AssetStream(AssetStream):
    """One asset's stream (:class:`faultwatch.watch.AssetStream`: model, online
    state, last good row's time) plus the counters of the fleet summary."""

    def __init__(self, asset: str, model_path: str, settings: dict[str, Any]) -> None:
        from .io import load_model
        from .wavelets import CausalWaveletDenoiser

        saved = load_model(model_path)
        if saved.denoiser is not None and not isinstance(
            saved.denoiser, CausalWaveletDenoiser
        ):
            raise DataError(
                "its model de-noises with the offline WaveletDenoiser, which cannot "
                "run on a stream (fit with --denoise causal)"
            )
        super().__init__(saved, model_path, settings, nan_policy="error")
        self.asset = asset
        self.model_path = model_path
        self.detector = saved.monitor.kind
        self.train_rows = (saved.metadata or {}).get("train_rows")
        self.names = [str(v) for v in saved.monitor.variables_]
        self.alarm_rows = 0
        self.events = 0
        self.first_alarm_row: int | None = None
        self.first_alarm_time: str | None = None
        self.first_alarm_stamp: float | None = None
        self.peak: float | None = None

    def state(self) -> dict[str, Any]:
        """The JSON-able state (``fleet_assets.state``)."""
        return {
            "monitor": self.state_dict(),
            "last_time": None if self.time_mark is None else list(self.time_mark),
        }

    def load(self, row: sqlite3.Row) -> None:
        """Continue from a stored ``fleet_assets`` row."""
        from .io import TimeMark

        state = json.loads(row["state"])
        last = state.get("last_time")
        self.time_mark = None if last is None else TimeMark(float(last[0]), last[1])
        try:
            self.load_state_dict(state["monitor"])
        except DataError as exc:
            raise DataError(
                f"asset {self.asset!r}: {exc} Start over with --reset."
            ) from None
        self.alarm_rows = int(row["alarm_rows"])
        self.events = int(row["events"])
        self.first_alarm_row = row["first_alarm_row"]
        self.first_alarm_time = row["first_alarm_time"]
        self.first_alarm_stamp = row["first_alarm_stamp"]
        self.peak = row["peak"]


class FleetWatcher(LineWatcher):
    """Watch the rows of a fleet as they arrive; one online state per asset.

    The input is what ``faultwatch watch`` reads (a CSV file, growing with
    ``follow``, or standard input ``-``; read by :func:`faultwatch.lines.
    open_lines`) or a directory into which CSV files arrive (read in natural
    name order, each to its end; with ``follow`` the newest is followed until
    a later one appears). Every row names its asset in the ``by`` column and is
    scored by that asset's model (from :func:`fit_fleet`) through the asset's
    own :class:`~faultwatch.streaming.OnlineMonitor`, so each asset's alarms
    and events equal :func:`monitor_fleet`'s on the same rows, however the
    rows of the assets interleave and however they are batched.

    The SQLite file (``alarms``) is the one ``faultwatch watch`` writes and
    ``faultwatch serve`` reads: ``events`` (each with its ``asset``; start and
    end count the rows of that asset), ``bad_rows``, ``watch_state`` (rows
    scored, the input position) and ``watch_info`` (a fleet card), plus
    ``fleet_assets`` (per asset: the summary counters and its online state)
    and ``fleet_unknown`` (assets without a usable model: rows counted). All of
    it is committed in one transaction per checkpoint, so a restart with the
    same arguments resumes every asset where the last commit left it.

    Rows of an asset without a model are counted, with one warning line per
    new asset, and not scored. An asset with a model goes **silent** when the
    stream's time (the largest time read, or the line number without a time
    column) moves more than ``silent_after`` past its last row: one warning
    line, and when its rows come back a ``data-quality`` event
    (``statistic = 'silent'``, ``peak`` the length of the silence).

    Parameters
    ----------
    models : str or Path
        Model directory written by :func:`fit_fleet`.
    source : str or Path
        A CSV file, ``-`` (standard input) or a directory of CSV files.
    alarms : str or Path
        The SQLite file to write (created if needed).
    by : str, default "asset"
        The column that names each row's asset.
    follow : bool, default False
        Keep waiting for new rows (and new files) at the end of the input.
    checkpoint : str or Path, optional
        Also write the checkpoint here as JSON after each commit.
    threshold, window, adaptive_confidence, alarm_rule : optional
        Scoring-time parameters of every asset's detector (as
        :func:`monitor_fleet`).
    on_delay, off_delay : int, default 0
        Alarm delays (:class:`~faultwatch.streaming.OnlineMonitor`).
    top : int, default 3
        Variables to blame stored with each event.
    time_column : str or None, default "auto"
        The time column (``"auto"``: ``time``, ``timestamp``, ``datetime`` or
        ``date``; None: no time column).
    sep : str, optional
        CSV separator (sniffed from each header by default).
    decimal : str, default "."
        Decimal mark.
    silent_after : float, optional
        See above; in the time column's units (seconds for date-times), or
        lines without a time column. Default 60 with a time column, 10 000
        lines without.
    batch_rows : int, default 10000
        Most lines read and scored per batch (a batch is what has arrived, up
        to this; a larger one costs no latency).
    checkpoint_every : int, default 10000
        Commit after this many rows ...
    checkpoint_seconds : float, default 5.0
        ... or this many seconds.
    poll : float, default 0.2
        Seconds between looks at an input that has not grown.
    reset : bool, default False
        Forget the checkpoint and everything stored; start over.
    log : callable, optional
        Where the warning lines go (default: standard error).
    """

    def __init__(
        self,
        models: str | Path,
        source: str | Path,
        alarms: str | Path,
        *,
        by: str = "asset",
        follow: bool = False,
        checkpoint: str | Path | None = None,
        threshold: str | None = None,
        window: int | None = None,
        adaptive_confidence: float | None = None,
        alarm_rule: str | None = None,
        on_delay: int = 0,
        off_delay: int = 0,
        top: int = 3,
        time_column: str | None = "auto",
        sep: str | None = None,
        decimal: str | None = None,
        silent_after: float | None = None,
        batch_rows: int = 10000,
        checkpoint_every: int = 10000,
        checkpoint_seconds: float = 5.0,
        poll: float = 0.2,
        reset: bool = False,
        log: Callable[[str], None] | None = None,
    ) -> None:
        if by == "file":
            raise DataError(
                "fleet watch needs a column naming each row's asset (--by COLUMN)."
            )
        self.models = Path(models)
        self.known = _model_index(self.models)
        self.source_path = str(source)
        self.directory = self.source_path != "-" and Path(self.source_path).is_dir()
        self.by = by
        self.follow = bool(follow)
        self.checkpoint_path = None if checkpoint is None else Path(checkpoint)
        self.settings = {
            "threshold": threshold,
            "window": window,
            "adaptive_confidence": adaptive_confidence,
            "alarm_rule": alarm_rule,
            "on_delay": int(on_delay),
            "off_delay": int(off_delay),
            "top": int(top),
        }
        self.time_column = time_column
        self.sep_option = sep
        self.decimal = decimal or "."
        self.silent_option = silent_after
        self.batch_rows = max(1, int(batch_rows))
        self.checkpoint_every = max(1, int(checkpoint_every))
        self.checkpoint_seconds = float(checkpoint_seconds)
        self.poll = float(poll)
        self.reset = bool(reset)
        self._log = log or (
            lambda m: print(f"faultwatch fleet watch: {m}", file=sys.stderr, flush=True)
        )
        self.stop_requested = False
        self.streams: dict[str, _AssetStream] = {}
        self.unknown: dict[str, list[Any]] = {}  # asset -> [rows, first line, reason]
        self.last_seen: dict[str, float] = {}  # asset -> stamp (or line) of last row
        self.last_label: dict[str, str | None] = {}
        self.silent: dict[str, float] = {}  # asset -> last seen when it went silent
        self.stream_start: float | None = None
        self.now: float | None = None
        self.pending_events: list[dict[str, Any]] = []
        self._start_counters()
        self.dirty: set[str] = set()
        self.dirty_unknown: set[str] = set()
        self.alarms = str(alarms)

    # -- checkpoint ------------------------------------------------------------------

    def _resume(self) -> dict[str, Any] | None:
        """Load the stored state; None for a fresh start."""
        row = self._load_checkpoint()
        if row is None:
            return None
        try:
            position = json.loads(row["monitor_state"])
        except ValueError:
            position = None
        if not isinstance(position, dict) or position.get("format") != WATCH_FORMAT:
            raise DataError(
                "the alarms file holds the checkpoint of 'faultwatch watch' (one "
                "model), not of a fleet; give another --alarms file, or --reset."
            )
        if position.get("models") != str(self.models) or position.get("by") != self.by:
            raise DataError(
                f"the alarms file was written for models {position.get('models')!r} "
                f"by {position.get('by')!r}; give the same, another --alarms file, "
                "or --reset."
            )
        for stored in self.db.execute("SELECT * FROM fleet_assets"):
            asset = stored["asset"]
            if asset not in self.known:
                raise DataError(
                    f"asset {asset!r} of the checkpoint has no model in "
                    f"{self.models} any more; start over with --reset."
                )
            stream = _AssetStream(asset, self.known[asset], self._monitor_settings())
            stream.load(stored)
            self.streams[asset] = stream
            if stored["last_seen"] is not None:
                self.last_seen[asset] = float(stored["last_seen"])
                self.last_label[asset] = stored["last_time"]
        for stored in self.db.execute("SELECT * FROM fleet_unknown"):
            self.unknown[stored["asset"]] = [
                int(stored["rows"]),
                int(stored["first_line"]),
                stored["reason"],
            ]
        self.silent = {str(k): float(v) for k, v in position["silent"].items()}
        self.stream_start = position.get("stream_start")
        self.now = position.get("now")
        return {
            "rows_scored": int(row["rows_scored"]),
            "lines_consumed": int(row["lines_consumed"]),
            "input_offset": int(row["input_offset"]),
            "file": position.get("file"),
        }

    def _monitor_settings(self) -> dict[str, Any]:
        return {k: v for k, v in self.settings.items() if v is not None}

    def _open_event(self) -> dict[str, Any] | None:
        """The earliest-starting open event of any asset (for the dashboard)."""
        found = None
        for asset, stream in self.streams.items():
            event = stream.monitor.open_event
            if event is not None and (found is None or event["start"] < found["start"]):
                found = {**event, "asset": asset}
        return found

    def rows_scored(self) -> int:
        """Rows scored so far, all assets together."""
        return sum(s.monitor.n_rows for s in self.streams.values())

    def _commit(self) -> None:
        """Events, bad rows, the changed assets' states and the input position,
        in one transaction."""
        from . import alarmfile

        position = {
            "format": WATCH_FORMAT,
            "version": 1,
            "models": str(self.models),
            "by": self.by,
            "input": self.source_path,
            "file": self.file_name,
            "stream_start": self.stream_start,
            "now": self.now,
            "silent": self.silent,
            "assets": len(self.streams),
            "open_event": self._open_event(),
        }
        alarmfile.write_checkpoint(
            self.db,
            alarmfile.Checkpoint(
                rows_scored=self.rows_scored(),
                lines_consumed=self.lines_consumed,
                input_offset=self.input_offset,
                out_offset=0,
                last_time=self.now,
                monitor_state=json.dumps(position, allow_nan=False, default=str),
                events=[
                    alarmfile.event_row(e, empty_top=[]) for e in self.pending_events
                ],
                bad_rows=self.pending_bad,
                card=self.card,
                assets=[self._asset_row(asset) for asset in sorted(self.dirty)],
                unknown=[
                    (asset, *self.unknown[asset])
                    for asset in sorted(self.dirty_unknown)
                ],
            ),
        )
        self.card = None
        self._committed(len(self.pending_events))
        self.pending_events = []
        self.dirty = set()
        self.dirty_unknown = set()
        if self.checkpoint_path is not None:
            self._write_checkpoint(position)

    def _asset_row(self, asset: str) -> tuple:
        """The asset's ``fleet_assets`` row: summary counters and online state."""
        s = self.streams[asset]
        return (
            asset,
            s.model_path,
            s.detector,
            s.monitor.n_rows,
            s.alarm_rows,
            s.events,
            s.first_alarm_row,
            s.first_alarm_time,
            s.first_alarm_stamp,
            s.peak,
            self.last_label.get(asset),
            self.last_seen.get(asset),
            json.dumps(s.state(), allow_nan=False),
        )

    def _write_checkpoint(self, position: dict[str, Any]) -> None:
        from . import alarmfile

        alarmfile.write_checkpoint_json(
            self.checkpoint_path,
            {
                **position,
                "rows_scored": self.rows_scored(),
                "lines_consumed": self.lines_consumed,
                "input_offset": self.input_offset,
                "assets": {a: s.state() for a, s in self.streams.items()},
                "unknown": {a: v[0] for a, v in self.unknown.items()},
            },
        )

    # -- input ------------------------------------------------------------------------

    def _files(self) -> list[Path]:
        """The CSV files of the watched directory, in natural name order."""
        return sorted(
            (
                f
                for f in Path(self.source_path).iterdir()
                if f.is_file()
                and f.suffix.lower() in _WATCH_SUFFIXES
                and not f.name.startswith(("_", "."))
            ),
            key=lambda f: _natural(f.name),
        )

    def _later_file(self) -> Path | None:
        """The first file after the current one (directory input)."""
        current = _natural(self.file_name) if self.file_name else None
        for path in self._files():
            if current is None or _natural(path.name) > current:
                return path
        return None

    def _open(self, path: str, resume: dict[str, Any] | None) -> Any:
        """Open a file (or stdin) (:func:`faultwatch.lines.open_lines`); resolve
        its header."""
        follow = self.follow or self.directory
        from .lines import open_lines

        source, header, self.input_name = open_lines(
            path,
            follow=follow,
            poll=self.poll,
            resume=resume,
            stopped=lambda: self.stop_requested,
            on_header=lambda line: self._set_columns(line, path),
        )
        self._position(header, resume)
        return source

    def _set_columns(self, header_line: bytes, name: str) -> None:
        from .io import resolve_columns

        self.sep, self.columns, _ = header_columns(header_line, self.sep_option)
        if self.by not in self.columns:
            raise DataError(
                f"{name}: no column {self.by!r} naming the asset of each row (its "
                f"columns: {self.columns}); pass --by COLUMN."
            )
        resolved = resolve_columns(
            self.columns,
            time_column=self.time_column,
            exclude=[self.by],
            source=name,
        )
        self.time_name = resolved.time_name
        self.by_index = self.columns.index(self.by)
        self.n_fields = len(self.columns)
        self.column_set = set(self.columns)
        self.usable: dict[str, bool] = {}
        if self.silent_option is not None:
            self.silent_after = float(self.silent_option)
        else:
            self.silent_after = 60.0 if self.time_name is not None else 10_000.0

    def _close_source(self) -> None:
        if self.source is not None and self.source.regular:
            os.close(self.source.fd)
        self.source = None

    def _first_source(self, resume: dict[str, Any] | None) -> Any:
        """The input to read first: the file, or the directory's current file."""
        if not self.directory:
            return self._open(self.source_path, resume)
        self.file_name = None if resume is None else resume.get("file")
        if self.file_name is not None:
            path = Path(self.source_path) / self.file_name
            if not path.exists():
                raise DataError(
                    f"{path}, the file the checkpoint stopped in, is gone; start "
                    "over with --reset."
                )
            self._log(f"resuming in {path} at line {resume['lines_consumed'] + 1}")
            return self._open(str(path), resume)
        return self._next_file()

    def _next_file(self) -> Any:
        """Open the next file of the directory, waiting for one if following."""
        while not self.stop_requested:
            path = self._later_file()
            if path is not None:
                self.file_name = path.name
                return self._open(str(path), None)
            if not self.follow:
                if self.file_name is None:
                    raise DataError(
                        f"{self.source_path}: no .csv files to read (pass --follow "
                        "to wait for them)."
                    )
                return None
            _time.sleep(self.poll)
        return None

    # -- rows -------------------------------------------------------------------------

    def _stream(self, asset: str, line: int) -> _AssetStream | None:
        """The asset's stream, created on its first row; None (counted) when it
        has no usable model."""
        stream = self.streams.get(asset)
        if stream is None:
            if asset in self.unknown:
                self._count_unknown(asset)
                return None
            if asset not in self.known:
                self._unknown(asset, line, f"no model in {self.models}")
                return None
            try:
                stream = _AssetStream(
                    asset, self.known[asset], self._monitor_settings()
                )
            except FaultwatchError as exc:
                self._unknown(asset, line, str(exc).splitlines()[0])
                return None
            self.streams[asset] = stream
        usable = self.usable.get(asset)
        if usable is None:
            lacking = [n for n in stream.names if n not in self.column_set]
            usable = self.usable[asset] = not lacking
            if lacking:
                self._log(
                    f"{self.input_name}: asset {asset!r}: its model's variable(s) "
                    f"{lacking} are not in the header; its rows are not scored"
                )
        if not usable:
            self._unknown(asset, line, "variables missing from the header", log=False)
            return None
        return stream

    def _unknown(self, asset: str, line: int, reason: str, log: bool = True) -> None:
        if asset not in self.unknown:
            self.unknown[asset] = [0, line, reason]
            if log:
                self._log(
                    f"{self.input_name}: line {line}: asset {asset!r}: {reason}; its "
                    "rows are counted, not scored"
                )
        self._count_unknown(asset)

    def _count_unknown(self, asset: str) -> None:
        self.unknown[asset][0] += 1
        self.dirty_unknown.add(asset)

    def _score_lines(self, lines: list[bytes], first_line: int) -> None:
        """Parse a batch of lines, split it by asset, score each asset's rows."""
        from .io import check_block
        from .lines import read_lines_frame

        groups: dict[str, list[int]] = {}
        texts: list[str] = []
        numbers: list[int] = []
        for k, raw in enumerate(lines):
            text = raw.decode("utf-8", errors="replace").rstrip("\r\n")
            if not text.strip():
                continue
            fields = next(csv.reader([text], delimiter=self.sep))
            if len(fields) != self.n_fields:
                self._bad(
                    first_line + k,
                    f"{len(fields)} fields, expected {self.n_fields}",
                    text,
                )
                continue
            asset = fields[self.by_index].strip()
            if not asset:
                self._bad(first_line + k, f"no {self.by}", text)
                continue
            if self._stream(asset, first_line + k) is None:
                continue
            groups.setdefault(asset, []).append(len(texts))
            texts.append(text)
            numbers.append(first_line + k)
        if not texts:
            return
        needed = {n for asset in groups for n in self.streams[asset].names}
        usecols = [c for c in self.columns if c in needed or c == self.time_name]
        frame = read_lines_frame(
            texts,
            self.columns,
            usecols,
            sep=self.sep,
            time_name=self.time_name,
            decimal=self.decimal,
        )
        tokens = None
        if self.time_name is not None:
            tokens = frame[self.time_name].str.strip()
            numeric = pd.to_numeric(tokens, errors="coerce")
            # numbers throughout: read once for the batch as check_block reads
            # them, so that each asset's check takes its fast path
            frame[self.time_name] = numeric if numeric.notna().all() else tokens
        order = [r for rows in groups.values() for r in rows]
        frame = frame.take(order)  # asset after asset: each one a slice
        labels = None if tokens is None else tokens.to_numpy(dtype=object)[order]
        start = 0
        for asset, rows in groups.items():
            stream = self.streams[asset]
            stop = start + len(rows)
            part = frame.iloc[start:stop]
            check = check_block(
                part,
                stream.names,
                time_name=self.time_name,
                source=self.input_name,
                last_time=stream.time_mark,
            )
            for row, problem in check.row_problems().items():
                self._bad(numbers[rows[row]], check.reason(problem), texts[rows[row]])
            good = ~check.bad
            if check.last_time is not None:
                stream.time_mark = check.last_time
            if good.any():
                times = None if labels is None else labels[start:stop][good].tolist()
                if check.stamps is not None:
                    stamps = check.stamps[good]
                else:
                    stamps = np.asarray([numbers[r] for r in rows], float)[good]
                lines = [numbers[rows[r]] for r in np.flatnonzero(good)]
                self._score(stream, check.values[good], times, stamps, lines)
            start = stop

    def _score(
        self,
        stream: _AssetStream,
        X: np.ndarray,
        times: list[str] | None,
        stamps: np.ndarray,
        lines: list[int],
    ) -> None:
        """One asset's good rows (input lines ``lines``) through its stream (as
        ``fleet monitor`` scores them, the detector restarted after a gap in
        time; no data-quality flags; new operating states recorded); summary
        counters."""
        asset = stream.asset
        if self.stream_start is None:
            self.stream_start = float(stamps[0])
        self._silences(stream, times, stamps)
        first = stream.scoring.rows
        online, scored, _ = stream.score_chunk(
            X, times, stamps=None if times is None else stamps, quality=False
        )
        stream.record_new_states(scored, first, online, times, lines)
        for state in stream.pending_states:
            self.pending_events.append({**state, "asset": asset})
        stream.pending_states = []
        alarm = np.asarray(online.alarm, dtype=bool)
        if alarm.any():
            if stream.first_alarm_row is None:
                k = int(np.argmax(alarm))
                stream.first_alarm_row = online.first_row + k
                stream.first_alarm_time = None if times is None else str(times[k])
                stream.first_alarm_stamp = None if times is None else float(stamps[k])
            stream.alarm_rows += int(alarm.sum())
        severity = np.asarray(online.result.severity, dtype=float)
        if severity.size:
            top = float(np.max(severity))
            stream.peak = top if stream.peak is None else max(stream.peak, top)
        for event in online.closed_events:
            self.pending_events.append({**event, "asset": asset})
            stream.events += 1
        self.last_seen[asset] = float(stamps[-1])
        self.last_label[asset] = None if times is None else str(times[-1])
        latest = float(stamps.max())
        self.now = latest if self.now is None else max(self.now, latest)
        self.dirty.add(asset)
        self.rows_since_commit += X.shape[0]

    def _silences(
        self, stream: _AssetStream, times: list[str] | None, stamps: np.ndarray
    ) -> None:
        """Data-quality events for the silences these rows end: a step of more
        than ``silent_after`` from the asset's previous row (the stream's start
        for its first row, or where it was reported silent). Found in the
        data, so the same whatever the batching."""
        asset = stream.asset
        flagged = self.silent.pop(asset, None)
        previous = self.last_seen.get(asset, self.stream_start)
        previous = previous if flagged is None else flagged
        steps = np.diff(np.concatenate([[previous], stamps]))
        ends = np.flatnonzero(steps > self.silent_after).tolist()
        if flagged is not None and ends[:1] != [0]:
            ends.insert(0, 0)
        for k in ends:
            if k == 0:
                before = self.last_label.get(asset)
            else:
                before = None if times is None else times[k - 1]
            gap = float(steps[k])
            self._log(
                f"asset {asset!r}: rows again after {gap:g} (silent since "
                f"{before or 'the start'})"
            )
            self.pending_events.append(
                {
                    "start": stream.monitor.n_rows + k,
                    "end": stream.monitor.n_rows + k,
                    "start_time": before,
                    "end_time": None if times is None else times[k],
                    "statistic": "silent",
                    "peak": gap,
                    "n_rows": 0,
                    "kind": "data-quality",
                    "asset": asset,
                }
            )

    def _check_silence(self) -> None:
        """Assets with a model whose last row is more than ``silent_after`` old."""
        if self.now is None or self.stream_start is None:
            return
        cut = self.now - self.silent_after
        if cut <= self.stream_start:
            return
        for asset in self.known:
            if asset in self.silent:
                continue
            seen = self.last_seen.get(asset, self.stream_start)
            if seen < cut:
                self.silent[asset] = seen
                label = self.last_label.get(asset)
                self._log(
                    f"asset {asset!r} is silent: "
                    + (f"no row since {label}" if label else "no row yet")
                    + f", the stream is at {self.now:g}"
                )

    # -- main loop --------------------------------------------------------------------

    def _take(self, lines: list[bytes], first_line: int) -> None:
        """Score a batch of lines; then the assets gone silent."""
        self._score_lines(lines, first_line)
        if self.time_name is None and self.stream_start is not None:
            self.now = float(first_line + len(lines) - 1)
        self._check_silence()

    def _input_ended(self) -> bool:
        """A directory goes on with its next file (a commit first)."""
        if not self.directory:
            return False
        self._close_source()
        self._commit()  # the file is done
        try:
            self.source = self._next_file()
        except KeyboardInterrupt:
            self.source = None
        return True

    def _drain(self) -> bool:
        """A directory's file is read to its end when a later file is there (or
        when not following), then the next one."""
        if self.directory and (not self.follow or self._later_file() is not None):
            self.source.follow = False  # drain it, then the next file
            return True
        return False

    def run(self) -> FleetWatchReport:
        """Read, score and commit until the input ends or a stop is asked.

        Returns
        -------
        FleetWatchReport
        """
        from . import alarmfile

        self.file_name: str | None = None
        self.source: Any = None
        self.input_offset = 0
        self.lines_consumed = 0
        self.rows_since_commit = 0
        self.last_commit = _time.monotonic()
        self.db = alarmfile.connect(self.alarms)
        try:
            resume = self._resume()
            if resume is not None:
                self._log(
                    f"resuming after {resume['rows_scored']} scored row(s) of "
                    f"{len(self.streams)} asset(s)"
                )
            self.card = {
                "model": str(self.models),
                "kind": "fleet",
                "summary": f"{len(self.known)} asset model(s) by {self.by!r}",
                "variables": [],
                "metadata": {"by": self.by, "assets": sorted(self.known)},
                "input": self.source_path,
            }
            try:
                self.source = self._first_source(resume)
            except KeyboardInterrupt:
                self.source = None
            if resume is None:
                self._commit()  # the starting point
            self._read_loop()
            self._commit()
        finally:
            self._close_source()
            self.db.close()
        return self.report()

    def report(self) -> FleetWatchReport:
        """The fleet summary (:class:`FleetWatchReport`) of what was seen."""
        rows = []
        for asset, s in self.streams.items():
            n = s.monitor.n_rows
            rows.append(
                {
                    "asset": asset,
                    "rows": n,
                    "alarm_rows": s.alarm_rows,
                    "alarm_share": s.alarm_rows / n if n else 0.0,
                    "events": s.events + (s.monitor.open_event is not None),
                    "first_alarm_row": s.first_alarm_row,
                    "first_alarm_time": s.first_alarm_stamp,
                    "peak": s.peak,
                }
            )
        summary = _ranked(pd.DataFrame(rows))
        labels = {a: s.first_alarm_time for a, s in self.streams.items()}
        summary["first_alarm_time"] = [labels[a] for a in summary["asset"]]
        summary["status"] = [
            "silent" if a in self.silent else "ok" for a in summary["asset"]
        ]
        return FleetWatchReport(
            summary=summary,
            unknown={a: int(v[0]) for a, v in sorted(self.unknown.items())},
            silent=sorted(a for a in self.silent if a in self.known),
            missing=sorted(a for a in self.known if a not in self.streams),
            rows_scored=self.rows_scored(),
            events=self.n_events,
            bad_rows=self.n_bad,
            stopped=self.stop_requested,
        )
