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

May import: NumPy, pandas and the faultwatch library below the CLI (``io``,
``alarms``, ``_base``); dask only inside the functions, for ``engine="dask"``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .exceptions import DataError, FaultwatchError

__all__ = [
    "FleetReport",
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

    from .dask import _compute

    graphs = [dask.delayed(func, pure=False)(*args) for func, args in tasks]
    return list(_compute(*graphs, client=client))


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

    row: dict[str, Any] = {"asset": asset, "method": method, "model": Path(target).name}
    try:
        tables = _read_asset(paths, options)
        runs = [t.data for t in tables]
        detector = detector_for_method(method)(**params)
        detector.fit(runs if len(runs) > 1 else runs[0])
        n_rows = int(sum(len(r) for r in runs))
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


def _score_asset(
    asset: str,
    paths: list[str],
    model_path: str,
    target: str,
    options: Any,
    scoring: dict[str, Any],
) -> dict[str, Any]:
    """Score one asset with its model; write its rows; summary and events."""
    from .alarms import alarm_events
    from .io import load_model

    try:
        saved = load_model(model_path)
        tables = _read_asset(paths, options)
        excluded = set((saved.metadata or {}).get("excluded_columns", []))
        expected = list(saved.monitor.variables_)
        frames = []
        for table in tables:
            missing = [c for c in expected if c not in table.data.columns]
            extra = [
                c for c in table.data.columns if c not in expected and c not in excluded
            ]
            if missing or (extra and not scoring.get("ignore_extra")):
                raise DataError(
                    f"{table.source}: the model's variables {expected}; the data "
                    f"lacks {missing} and has extra {extra}."
                )
            frames.append(table.data[expected])
        data = pd.concat(frames, ignore_index=True)
        if saved.denoiser is not None:
            data = saved.denoiser.transform(data)
        detector = saved.monitor.with_params(
            **{k: v for k, v in scoring.items() if k != "ignore_extra"}
        )
        result = detector.evaluate(data)
    except FaultwatchError as exc:
        return {"asset": asset, "failed": str(exc).splitlines()[0]}
    time = None
    if tables[0].time is not None and all(t.time is not None for t in tables):
        time = pd.concat([t.time for t in tables], ignore_index=True)
    out = result.to_frame().reset_index(drop=True)
    if time is not None:
        out.insert(0, tables[0].time_name, time.to_numpy())
    out.insert(0, "asset", asset)
    temporary = Path(target).with_name(f".{Path(target).name}.{uuid.uuid4().hex}")
    out.to_parquet(temporary, index=False)
    os.replace(temporary, target)
    times = None if time is None else time.to_numpy()
    events = alarm_events(result.alarm, result.severity, name=result.rule)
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
        "peak": float(np.max(result.severity)) if result.alarm.size else None,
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
    time_column, exclude, nan_policy, non_numeric, sep
        How the tables are read.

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
