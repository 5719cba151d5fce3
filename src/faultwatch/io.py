"""Reading plant data (CSV, Parquet) and saving models (JSON, never pickle).

Tables are validated here, once, with messages that name the file, the column and
the row: an empty file, a missing time column, time going backwards, non-numeric
text in a variable column ("I/O Timeout"), NaN under the chosen policy.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .exceptions import DataError, ModelFileError

__all__ = [
    "MODEL_FORMAT",
    "MODEL_FORMAT_VERSION",
    "NAN_POLICIES",
    "NON_NUMERIC_POLICIES",
    "SavedModel",
    "Table",
    "load_model",
    "load_model_file",
    "read_table",
    "save_model",
    "save_model_file",
    "write_table",
]

MODEL_FORMAT = "faultwatch-model"
MODEL_FORMAT_VERSION = 1
TIME_COLUMN_CANDIDATES = ("time", "timestamp")
NAN_POLICIES = ("error", "drop", "ffill")
NON_NUMERIC_POLICIES = ("error", "missing")


@dataclass(frozen=True)
class Table:
    """A validated table: numeric variables plus the time column, if any.

    Attributes
    ----------
    data : DataFrame
        Variables only, float64, finite (after the NaN policy).
    time : Series or None
        The time column (numbers or datetimes), aligned with ``data``.
    time_name : str or None
    source : str
        Where the table came from, for messages.
    dropped_rows : int
        Rows removed by ``nan_policy="drop"``.
    """

    data: pd.DataFrame
    time: pd.Series | None
    time_name: str | None
    source: str
    dropped_rows: int = 0


def _read_raw(path: Path) -> pd.DataFrame:
    if not path.exists():
        raise DataError(f"{path}: no such file.")
    if path.stat().st_size == 0:
        raise DataError(f"{path}: the file is empty.")
    suffix = path.suffix.lower()
    try:
        if suffix == ".parquet":
            frame = pd.read_parquet(path)
        elif suffix in (".csv", ".txt"):
            frame = pd.read_csv(path)
        else:
            raise DataError(
                f"{path}: unknown file type {suffix!r}; use .csv or .parquet."
            )
    except pd.errors.EmptyDataError:
        raise DataError(f"{path}: the file is empty.") from None
    except (pd.errors.ParserError, UnicodeDecodeError, OSError) as exc:
        raise DataError(f"{path}: cannot be read as a table ({exc}).") from None
    except DataError:
        raise
    except Exception as exc:  # pyarrow raises its own error types
        raise DataError(f"{path}: cannot be read as a table ({exc}).") from None
    if frame.shape[0] == 0:
        raise DataError(f"{path}: the table has a header but no rows.")
    frame.columns = [str(c).strip() for c in frame.columns]
    duplicated = frame.columns[frame.columns.duplicated()].tolist()
    if duplicated:
        raise DataError(f"{path}: duplicated column name(s) {duplicated}.")
    return frame


def _resolve_time_column(frame: pd.DataFrame, time_column: str | None) -> str | None:
    if time_column is None or time_column.lower() == "none":
        return None
    if time_column == "auto":
        for name in frame.columns:
            if name.lower() in TIME_COLUMN_CANDIDATES:
                return name
        return None
    if time_column not in frame.columns:
        raise DataError(
            f"Time column {time_column!r} not found; the columns are "
            f"{list(frame.columns)}. Name another with --time-column, or "
            "--time-column none."
        )
    return time_column


def _check_time(time: pd.Series, source: str) -> pd.Series:
    if pd.api.types.is_numeric_dtype(time):
        values = time.to_numpy(dtype=np.float64)
    else:
        parsed = pd.to_datetime(time, errors="coerce")
        if parsed.isna().any():
            row = int(np.flatnonzero(parsed.isna().to_numpy())[0])
            raise DataError(
                f"{source}: time column '{time.name}' has a value that is not a "
                f"time at row {row}: {time.iloc[row]!r}."
            )
        time = parsed
        values = parsed.to_numpy().astype("datetime64[ns]").astype(np.int64)
    if not np.isfinite(values.astype(np.float64)).all():
        row = int(np.flatnonzero(~np.isfinite(values.astype(np.float64)))[0])
        raise DataError(f"{source}: time column '{time.name}' is missing at row {row}.")
    steps = np.diff(values)
    if (steps < 0).any():
        row = int(np.flatnonzero(steps < 0)[0]) + 1
        raise DataError(
            f"{source}: time goes backwards at row {row} "
            f"({time.iloc[row - 1]!r} then {time.iloc[row]!r}). Sort the data by time "
            "or fix the export."
        )
    return time


def read_table(
    path: str | Path,
    *,
    time_column: str | None = "auto",
    exclude: Sequence[str] = (),
    non_numeric: str = "error",
    nan_policy: str = "error",
) -> Table:
    """Read and validate a CSV or Parquet file of plant data.

    Parameters
    ----------
    path : str or Path
        ``.csv`` or ``.parquet``.
    time_column : str or None, default "auto"
        Name of the time column; ``"auto"`` takes a column named ``time`` or
        ``timestamp`` if present; ``None``/``"none"`` means no time column.
    exclude : sequence of str
        Columns to leave out (e.g. labels); each must exist.
    non_numeric : {"error", "missing"}
        What to do with text in a variable column: stop with an error naming the
        cell, or treat the cell as missing (then ``nan_policy`` applies).
    nan_policy : {"error", "drop", "ffill"}
        Missing values: stop with an error naming the cell, drop the rows, or carry
        the last valid value forward (rows before the first valid value are dropped).

    Returns
    -------
    Table
    """
    path = Path(path)
    source = str(path)
    if non_numeric not in NON_NUMERIC_POLICIES:
        raise DataError(f"non_numeric must be one of {NON_NUMERIC_POLICIES}.")
    if nan_policy not in NAN_POLICIES:
        raise DataError(f"nan_policy must be one of {NAN_POLICIES}.")
    frame = _read_raw(path)
    time_name = _resolve_time_column(frame, time_column)
    missing = [c for c in exclude if c not in frame.columns]
    if missing:
        raise DataError(
            f"{source}: cannot exclude {missing}: no such column(s). The columns are "
            f"{list(frame.columns)}."
        )
    variables = [c for c in frame.columns if c != time_name and c not in exclude]
    if not variables:
        raise DataError(f"{source}: no variable columns left to monitor.")
    data = frame[variables]
    converted = {}
    for column in variables:
        series = data[column]
        if pd.api.types.is_bool_dtype(series):
            series = series.astype(np.float64)
        elif not pd.api.types.is_numeric_dtype(series):
            numbers = pd.to_numeric(series, errors="coerce")
            bad = numbers.isna() & series.notna()
            if bad.any() and non_numeric == "error":
                row = int(np.flatnonzero(bad.to_numpy())[0])
                raise DataError(
                    f"{source}: column '{column}' holds non-numeric text "
                    f"({int(bad.sum())} cell(s); first at row {row}: "
                    f"{series.iloc[row]!r}). Fix the export or pass "
                    "--non-numeric missing to treat such cells as missing."
                )
            series = numbers
        converted[column] = series.astype(np.float64)
    data = pd.DataFrame(converted, index=frame.index)
    time = None if time_name is None else frame[time_name]
    # inf is never a measurement
    values = data.to_numpy()
    if np.isinf(values).any():
        rows, cols = np.nonzero(np.isinf(values))
        raise DataError(
            f"{source}: column '{variables[cols[0]]}' holds inf at row {rows[0]}."
        )
    dropped = 0
    nan_mask = data.isna().to_numpy()
    if nan_mask.any():
        if nan_policy == "error":
            rows, cols = np.nonzero(nan_mask)
            raise DataError(
                f"{source}: {int(nan_mask.sum())} missing value(s); first in column "
                f"'{variables[cols[0]]}' at row {rows[0]}. Choose --nan-policy drop or "
                "ffill to proceed."
            )
        if nan_policy == "ffill":
            data = data.ffill()
        keep = ~data.isna().any(axis=1).to_numpy()
        dropped = int((~keep).sum())
        data = data[keep]
        if time is not None:
            time = time[keep]
        if data.shape[0] == 0:
            raise DataError(f"{source}: no complete rows left after dropping NaN.")
    if time is not None:
        time = _check_time(time, source)
    return Table(
        data=data.reset_index(drop=True),
        time=None if time is None else time.reset_index(drop=True),
        time_name=time_name,
        source=source,
        dropped_rows=dropped,
    )


def write_table(frame: pd.DataFrame, path: str | Path) -> None:
    """Write a DataFrame as CSV or Parquet, chosen by the file extension."""
    path = Path(path)
    suffix = path.suffix.lower()
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".parquet":
        frame.to_parquet(path, index=False)
    elif suffix == ".csv":
        frame.to_csv(path, index=False)
    else:
        raise DataError(f"{path}: unknown output type {suffix!r}; use .csv or .parquet.")


def _check_finite_json(value: Any, where: str = "model") -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise ModelFileError(f"The model holds a non-finite number at {where}.")
    if isinstance(value, dict):
        for key, item in value.items():
            _check_finite_json(item, f"{where}.{key}")
    elif isinstance(value, list):
        for i, item in enumerate(value):
            _check_finite_json(item, f"{where}[{i}]")


def save_model_file(path: str | Path, kind: str, payload: dict[str, Any]) -> None:
    """Write a model as JSON with the format name and version.

    Parameters
    ----------
    path : str or Path
    kind : str
        The model's class name, used to dispatch on load.
    payload : dict
        JSON-able content (``to_dict()`` of the model plus any metadata).
    """
    from . import __version__

    document = {
        "format": MODEL_FORMAT,
        "format_version": MODEL_FORMAT_VERSION,
        "faultwatch_version": __version__,
        "kind": kind,
        **payload,
    }
    _check_finite_json(document)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(document, indent=1, allow_nan=False))


def load_model_file(path: str | Path) -> dict[str, Any]:
    """Read a model file, checking its format and version.

    Raises
    ------
    ModelFileError
        If the file is missing, not JSON, not a faultwatch model, or of another
        format version.
    """
    path = Path(path)
    if not path.exists():
        raise ModelFileError(f"{path}: no such model file.")
    try:
        document = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ModelFileError(f"{path}: not a valid JSON model file ({exc}).") from None
    if not isinstance(document, dict) or document.get("format") != MODEL_FORMAT:
        raise ModelFileError(f"{path}: not a faultwatch model file.")
    version = document.get("format_version")
    if version != MODEL_FORMAT_VERSION:
        raise ModelFileError(
            f"{path}: model format version {version!r}, but this faultwatch reads "
            f"version {MODEL_FORMAT_VERSION}. Re-fit the model with this version."
        )
    return document


@dataclass(frozen=True)
class SavedModel:
    """A model read back from a file.

    Attributes
    ----------
    monitor : Detector
        The fitted detector (any registered detector).
    denoiser : CausalWaveletDenoiser, WaveletDenoiser or None
        Applied to the data before the detector, when the model was fitted with
        de-noising (the causal one by default; the thesis' offline one, which
        uses later samples, only when asked for).
    time_column : str or None
        Name of the time column of the training data.
    metadata : dict
        Free-form information (training file, row count, dropped columns, ...).
    """

    monitor: Any
    denoiser: Any = None
    time_column: str | None = None
    metadata: dict[str, Any] | None = None


def save_model(
    path: str | Path,
    monitor: Any,
    *,
    denoiser: Any = None,
    time_column: str | None = None,
    metadata: dict[str, Any] | None = None,
) -> None:
    """Save a fitted detector (and optional de-noiser) as a JSON model file.

    The file records the detector's ``kind`` (its class name), by which
    :func:`load_model` finds the class in the detector registry.
    """
    payload = {
        "monitor": monitor.to_dict(),
        "denoiser": None if denoiser is None else denoiser.to_dict(),
        "time_column": time_column,
        "metadata": metadata or {},
    }
    save_model_file(path, monitor.kind, payload)


def load_model(path: str | Path) -> SavedModel:
    """Load a model written by :func:`save_model`.

    Raises
    ------
    ModelFileError
        Missing, corrupt, unknown kind or other format version.
    """
    from ._base import detector_class

    document = load_model_file(path)
    try:
        cls = detector_class(str(document.get("kind")))
    except ModelFileError as exc:
        raise ModelFileError(f"{path}: {exc}") from None
    try:
        monitor = cls.from_dict(document["monitor"])
        denoiser = None
        if document.get("denoiser") is not None:
            from .wavelets import CausalWaveletDenoiser, WaveletDenoiser

            kinds = {cls.__name__: cls for cls in (WaveletDenoiser, CausalWaveletDenoiser)}
            stored = document["denoiser"]
            kind = stored.get("class", "WaveletDenoiser")
            if kind not in kinds:
                raise ModelFileError(f"{path}: unknown de-noiser {kind!r}.")
            denoiser = kinds[kind].from_dict(stored)
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"{path}: corrupt model file ({exc!r}).") from None
    return SavedModel(
        monitor=monitor,
        denoiser=denoiser,
        time_column=document.get("time_column"),
        metadata=document.get("metadata") or {},
    )
