"""Reading plant data (CSV, Parquet, Excel) and saving models (JSON, never pickle).

Tables are validated here, once, for every reader of plant data: the in-memory
:func:`read_table`, the out-of-core reader of :mod:`faultwatch.moments` and the
live line parser of :mod:`faultwatch.watch` all resolve their columns with
:func:`resolve_columns` and check their cells with :func:`check_block` (non-numeric
text such as "I/O Timeout", inf, missing values, a time that is not a time or goes
backwards). :func:`check_block` only reports; each caller decides: ``read_table``
and the out-of-core reader stop at the first problem with a message naming the
file, the column and the row, the watcher records each bad row and skips it.

CSV files may be separated by ``,``, ``;`` or tabs (sniffed from the first lines,
:func:`sniff_separator`, unless a separator is given) and may write numbers with a
decimal comma (:func:`sniff_decimal`). pandas, pyarrow and openpyxl do the reading;
this module adds the checks plants need: the time column (``time``,
``timestamp``, ``datetime``, ``date`` + ``time``; common formats,
:func:`sniff_time_format`; time zones kept), the long ``(tag, time, value)``
layout pivoted to one column per tag, historian status words (:data:`STATUS_WORDS`)
counted per tag, duplicated times and gaps in the time axis (:class:`ReadReport`).

May import: NumPy, pandas, pyarrow, the standard library and
:mod:`faultwatch.exceptions` (the package version, the detector registry and the
de-noisers inside the model-file functions only).
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from .exceptions import DataError, ModelFileError

__all__ = [
    "LABEL_COLUMN_CANDIDATES",
    "LAYOUTS",
    "MODEL_FORMAT",
    "MODEL_FORMAT_VERSION",
    "NAN_POLICIES",
    "NON_NUMERIC_POLICIES",
    "REASONS",
    "SEPARATORS",
    "STATUS_WORDS",
    "TIME_COLUMN_CANDIDATES",
    "TIME_FORMATS",
    "BlockCheck",
    "Problem",
    "ReadReport",
    "SavedModel",
    "Table",
    "TableColumns",
    "TimeMark",
    "check_block",
    "comma_decimals",
    "csv_dialect",
    "csv_separator",
    "is_status_word",
    "load_model",
    "load_model_file",
    "read_table",
    "resolve_columns",
    "save_model",
    "save_model_file",
    "sniff_decimal",
    "sniff_separator",
    "sniff_time_format",
    "table_header",
    "time_stamps",
    "write_table",
]

MODEL_FORMAT = "faultwatch-model"
#: Version 2 adds ``reading`` (what ``fit`` read and decided) and ``checksum``;
#: version 1 files still load.
MODEL_FORMAT_VERSION = 2
_READABLE_MODEL_VERSIONS = (1, 2)
#: Column names ``time_column="auto"`` takes as the time column (any case); a
#: ``date`` and a ``time`` column together are joined into one (``"date time"``).
TIME_COLUMN_CANDIDATES = (
    "time",
    "timestamp",
    "datetime",
    "date time",
    "date_time",
    "date",
)
#: Date-time formats :func:`sniff_time_format` tries, in this order (``ISO8601``
#: covers ``2026-12-15 06:30:00``, ``2026-12-15T06:30:00.5+01:00`` and ``Z``).
TIME_FORMATS = (
    "ISO8601",
    "%d.%m.%Y %H:%M:%S",
    "%d.%m.%Y %H:%M:%S.%f",
    "%d.%m.%Y %H:%M",
    "%m/%d/%Y %H:%M:%S",
    "%m/%d/%Y %H:%M",
    "%m/%d/%Y %I:%M:%S %p",
    "%d/%m/%Y %H:%M:%S",
    "%d/%m/%Y %H:%M",
    "%d-%b-%y %H:%M:%S",
    "%d-%b-%Y %H:%M:%S",
    "%d-%b-%Y %H:%M:%S.%f",
    "%Y/%m/%d %H:%M:%S",
)
#: Words historians, PLC loggers and SCADA exports write into a numeric column
#: instead of a value (PI, IP.21, WinCC, Ignition and spreadsheet conventions);
#: compared case-insensitively, stripped. ``non_numeric="status"`` reads them as
#: missing values (other text stays an error) and :class:`ReadReport` counts them.
STATUS_WORDS = (
    "bad",
    "bad input",
    "bad data",
    "bad quality",
    "bad value",
    "i/o timeout",
    "io timeout",
    "comm fail",
    "comm failure",
    "communication failure",
    "inp outrange",
    "input out of range",
    "out of range",
    "over range",
    "under range",
    "out of serv",
    "out of service",
    "shutdown",
    "no data",
    "no sample",
    "no value",
    "not connected",
    "not connect",
    "scan off",
    "scan timeout",
    "calc failed",
    "calc off",
    "configure",
    "invalid",
    "error",
    "uncertain",
    "n/a",
    "#n/a",
    "-",
    "--",
    "---",
    "?",
)
_STATUS_SET = frozenset(STATUS_WORDS)
#: Column names that hold labels (a fault flag or change point), not measurements:
#: ``faultwatch fit`` leaves them out unless told otherwise (SKAB's files carry
#: ``anomaly`` and ``changepoint``).
LABEL_COLUMN_CANDIDATES = ("anomaly", "changepoint", "label", "labels", "is_anomaly")
#: CSV field separators :func:`sniff_separator` chooses from, preferred first.
SEPARATORS = (",", ";", "\t")
#: ``"score"`` keeps missing values as NaN for detectors that score rows with
#: missing values (``faultwatch monitor``'s default).
NAN_POLICIES = ("error", "drop", "ffill", "score")
#: ``"status"``: known status words are missing values, other text an error.
NON_NUMERIC_POLICIES = ("error", "missing", "status")
LAYOUTS = ("auto", "wide", "long")
_TABLE_SUFFIXES = (".csv", ".txt", ".parquet", ".xlsx", ".xlsm")
_EXCEL_SUFFIXES = (".xlsx", ".xlsm")
#: Column names of the long layout's roles (any case).
_LONG_TAG = ("tag", "tagname", "tag_name", "name", "variable", "sensor", "point")
_LONG_VALUE = ("value", "val", "reading", "measurement")
_LONG_OTHER = ("status", "quality", "unit", "units", "uom")


def is_status_word(text: object) -> bool:
    """True if ``text`` is one of :data:`STATUS_WORDS` (any case, stripped)."""
    return isinstance(text, str) and text.strip().lower() in _STATUS_SET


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
    report : ReadReport or None
        What was read and found (separator, decimal mark, time format, missing
        values and status words per tag, duplicated times, gaps).
    status : ndarray of bool, shape (n, m), or None
        Cells that held a status word (:data:`STATUS_WORDS`), aligned with
        ``data`` (read as missing with ``non_numeric="status"``/``"missing"``).
    """

    data: pd.DataFrame
    time: pd.Series | None
    time_name: str | None
    source: str
    dropped_rows: int = 0
    report: ReadReport | None = None
    status: np.ndarray | None = None


@dataclass(frozen=True)
class ReadReport:
    """What :func:`read_table` read and what it found in the rows.

    Attributes
    ----------
    source : str
    rows : int
        Data rows in the file (before any row was dropped).
    sep, decimal : str or None
        The CSV field separator and decimal mark used (None for Parquet/Excel).
    layout : {"wide", "long"}
        ``"long"``: the file held ``(tag, time, value)`` rows, pivoted.
    time_format : str or None
        The date-time format of the time column (a :data:`TIME_FORMATS` entry or
        the one given), None for numbers or no time column.
    timezone : str or None
        The time zone of an aware time column (kept as read), else None.
    first_time, last_time : str or None
        The first and last time, as text.
    step : float or None
        Median sampling step (seconds for date-times, else the column's units).
    max_gap : float or None
        The step above which a gap is reported (given, else 5 × ``step``).
    missing : dict of str to int
        Missing cells per tag (including status words), tags with any only.
    status_words : dict of str to dict of str to int
        Per tag, how often each status word occurs.
    duplicated : list of int
        Rows whose time equals the previous row's time.
    gaps : list of tuple of (int, float)
        ``(row, length)``: the row after each gap longer than ``max_gap``.
    units : dict of str to str
        Units per tag, where the file gives them (long layout ``unit`` column).
    ignored : list of str
        Columns left out unread (``ignore``/``keep`` of :func:`read_table`).
    """

    source: str
    rows: int
    sep: str | None = None
    decimal: str | None = None
    layout: str = "wide"
    time_format: str | None = None
    timezone: str | None = None
    first_time: str | None = None
    last_time: str | None = None
    step: float | None = None
    max_gap: float | None = None
    missing: dict[str, int] = field(default_factory=dict)
    status_words: dict[str, dict[str, int]] = field(default_factory=dict)
    duplicated: list[int] = field(default_factory=list)
    gaps: list[tuple[int, float]] = field(default_factory=list)
    units: dict[str, str] = field(default_factory=dict)
    ignored: list[str] = field(default_factory=list)

    @property
    def gap_rows(self) -> list[int]:
        """The row after each reported gap."""
        return [row for row, _ in self.gaps]

    def lines(self) -> list[str]:
        """One line per finding, for the terminal (empty when nothing was found)."""
        out: list[str] = []
        if self.duplicated:
            out.append(
                f"{self.source}: {len(self.duplicated)} row(s) repeat the time of the "
                f"row before: rows {_some(self.duplicated)}"
            )
        if self.gaps:
            shown = ", ".join(f"row {r} ({_span(g)})" for r, g in self.gaps[:5])
            more = f" and {len(self.gaps) - 5} more" if len(self.gaps) > 5 else ""
            out.append(
                f"{self.source}: {len(self.gaps)} gap(s) in the time axis longer than "
                f"{_span(self.max_gap)}: before {shown}{more}"
            )
        if self.missing:
            worst = sorted(self.missing.items(), key=lambda kv: -kv[1])
            shown = ", ".join(f"{tag} {count}" for tag, count in worst[:8])
            more = f" and {len(worst) - 8} more tag(s)" if len(worst) > 8 else ""
            out.append(f"{self.source}: missing values per tag: {shown}{more}")
        if self.status_words:
            parts = []
            for tag, words in list(self.status_words.items())[:8]:
                text = ", ".join(f"{w!r} {c}" for w, c in words.items())
                parts.append(f"{tag} ({text})")
            more = (
                f" and {len(self.status_words) - 8} more tag(s)"
                if len(self.status_words) > 8
                else ""
            )
            out.append(f"{self.source}: status words: {'; '.join(parts)}{more}")
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (for the model file's ``reading``)."""
        return {
            "sep": self.sep,
            "decimal": self.decimal,
            "layout": self.layout,
            "time_format": self.time_format,
            "timezone": self.timezone,
            "first_time": self.first_time,
            "last_time": self.last_time,
            "rows": self.rows,
            "step": self.step,
            "units": dict(self.units),
        }


def _some(rows: Sequence[int], limit: int = 5) -> str:
    shown = ", ".join(str(r) for r in rows[:limit])
    return shown + (f" and {len(rows) - limit} more" if len(rows) > limit else "")


def _span(seconds: float | None) -> str:
    if seconds is None:
        return "?"
    return f"{seconds:.6g}"


# ---------------------------------------------------------------------------
# files and columns
# ---------------------------------------------------------------------------


def sniff_separator(lines: Sequence[str]) -> str:
    """The CSV field separator of a header line (and the lines after it).

    Each of :data:`SEPARATORS` is tried; the one that splits the header into the
    most fields wins, preferring one that splits every given line into the same
    number of fields. A file with one column gives ``","``.

    Parameters
    ----------
    lines : sequence of str
        The header line first, then any data lines (blank lines are ignored).

    Returns
    -------
    str
    """
    lines = [line.rstrip("\r\n") for line in lines if line.strip()]
    best, best_score = SEPARATORS[0], (False, 1)
    for sep in SEPARATORS:
        counts = [len(next(csv.reader([line], delimiter=sep))) for line in lines]
        if not counts or counts[0] < 2:
            continue
        score = (all(count == counts[0] for count in counts), counts[0])
        if score > best_score:
            best, best_score = sep, score
    return best


_COMMA_NUMBER = re.compile(r"^[+-]?\d+,\d+(?:[eE][+-]?\d+)?$")
_DOT_NUMBER = re.compile(r"^[+-]?\d*\.\d+(?:[eE][+-]?\d+)?$")


def sniff_decimal(lines: Sequence[str], sep: str) -> str:
    """The decimal mark of CSV data lines: ``","`` or ``"."``.

    A comma is the decimal mark when the separator is not a comma and more cells
    look like ``1,5`` than like ``1.5``.

    Parameters
    ----------
    lines : sequence of str
        Data lines (the header may be included; it holds no numbers).
    sep : str
        The field separator.

    Returns
    -------
    str
    """
    if sep == ",":
        return "."
    comma = dot = 0
    for line in lines:
        for cell in next(csv.reader([line.rstrip("\r\n")], delimiter=sep), []):
            cell = cell.strip()
            if _COMMA_NUMBER.match(cell):
                comma += 1
            elif _DOT_NUMBER.match(cell):
                dot += 1
    return "," if comma > dot else "."


def _first_lines(path: str | Path, count: int) -> list[str]:
    lines: list[str] = []
    with open(path, encoding="utf-8-sig", errors="replace", newline="") as handle:
        for line in handle:
            if line.strip():
                lines.append(line)
            if len(lines) == count:
                break
    return lines


def csv_separator(path: str | Path, sep: str | None = None) -> str:
    """``sep``, or the separator sniffed from the first two lines of a CSV file.

    Parameters
    ----------
    path : str or Path
    sep : str or None
        A separator to use as given; None sniffs (:func:`sniff_separator`).

    Returns
    -------
    str
    """
    if sep is not None:
        if len(sep) != 1:
            raise DataError(f"The CSV separator must be one character; got {sep!r}.")
        return sep
    return sniff_separator(_first_lines(path, 2))


def csv_dialect(
    path: str | Path, sep: str | None = None, decimal: str | None = None
) -> tuple[str, str]:
    """The separator and decimal mark of a CSV file: given, or sniffed.

    Parameters
    ----------
    path : str or Path
    sep, decimal : str or None
        As given (one character each), or None to sniff them from the first 50
        lines (:func:`sniff_separator`, :func:`sniff_decimal`).

    Returns
    -------
    (sep, decimal)

    Raises
    ------
    DataError
        A separator or decimal mark that is not one character, or both a comma.
    """
    sep = csv_separator(path, sep)
    if decimal is None:
        decimal = sniff_decimal(_first_lines(path, 50)[1:], sep)
    elif decimal not in (".", ","):
        raise DataError(f"The decimal mark must be '.' or ','; got {decimal!r}.")
    if decimal == sep:
        raise DataError(
            f"The decimal mark and the field separator are both {sep!r}; give the "
            "separator with --sep (e.g. --sep semicolon)."
        )
    return sep, decimal


def _table_suffix(path: Path) -> str:
    """The checked file type of a table: it exists, is not empty and is known."""
    if not path.exists():
        raise DataError(f"{path}: no such file.")
    if path.is_dir():
        raise DataError(f"{path}: is a directory, not a table file.")
    if path.stat().st_size == 0:
        raise DataError(f"{path}: the file is empty.")
    suffix = path.suffix.lower()
    if suffix not in _TABLE_SUFFIXES:
        raise DataError(
            f"{path}: unknown file type {suffix!r}; use .csv, .parquet or .xlsx."
        )
    return suffix


def _clean_names(columns: Sequence[object]) -> list[str]:
    return [str(c).strip() for c in columns]


def _read_excel(path: Path, sheet: str | int | None) -> pd.DataFrame:
    import importlib.util

    if importlib.util.find_spec("openpyxl") is None:
        raise DataError(
            f"{path}: reading Excel files needs openpyxl: pip install "
            "'faultwatch[excel]' (or pip install openpyxl)."
        )
    with warnings.catch_warnings():
        # openpyxl warns about workbook styles and data validation it ignores
        warnings.simplefilter("ignore", UserWarning)
        try:
            return pd.read_excel(
                path, sheet_name=0 if sheet is None else sheet, engine="openpyxl"
            )
        except ValueError as exc:
            if "Worksheet" in str(exc) or "sheet" in str(exc).lower():
                raise DataError(f"{path}: {exc}".rstrip(".") + ".") from None
            raise


def table_header(
    path: str | Path, *, sep: str | None = None, sheet: str | int | None = None
) -> list[str]:
    """The column names of a CSV/Parquet/Excel file, reading only its header.

    Parameters
    ----------
    path : str or Path
    sep : str or None
        CSV separator; None sniffs it.
    sheet : str or int, optional
        Excel sheet (default: the first).

    Returns
    -------
    list of str
        Stripped column names.
    """
    path = Path(path)
    suffix = _table_suffix(path)
    if suffix == ".parquet":
        import pyarrow.parquet as pq

        try:
            return _clean_names(pq.read_schema(path).names)
        except Exception as exc:  # pyarrow raises its own error types
            raise DataError(f"{path}: cannot be read as Parquet ({exc}).") from None
    if suffix in _EXCEL_SUFFIXES:
        return _clean_names(_read_raw(path, sheet=sheet)[0].columns)
    try:
        header = pd.read_csv(path, nrows=0, sep=csv_separator(path, sep))
    except pd.errors.EmptyDataError:
        raise DataError(f"{path}: the file is empty.") from None
    except (pd.errors.ParserError, UnicodeDecodeError, ValueError) as exc:
        raise DataError(f"{path}: cannot be read as a table ({exc}).") from None
    return _clean_names(header.columns)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:300]


def _read_raw(
    path: Path,
    sep: str | None = None,
    decimal: str | None = None,
    sheet: str | int | None = None,
) -> tuple[pd.DataFrame, str | None, str | None]:
    """The file as pandas reads it, with the separator and decimal mark used."""
    suffix = _table_suffix(path)
    used_sep = used_decimal = None
    try:
        if suffix == ".parquet":
            frame = pd.read_parquet(path)
        elif suffix in _EXCEL_SUFFIXES:
            frame = _read_excel(path, sheet)
        else:
            used_sep, used_decimal = csv_dialect(path, sep, decimal)
            frame = pd.read_csv(
                path,
                sep=used_sep,
                decimal=used_decimal,
                encoding="utf-8-sig",
                skipinitialspace=True,
            )
    except pd.errors.EmptyDataError:
        raise DataError(f"{path}: the file is empty.") from None
    except DataError:
        raise
    except Exception as exc:  # pandas, pyarrow, openpyxl and zipfile errors
        raise DataError(
            f"{path}: cannot be read as a table ({type(exc).__name__}: "
            f"{_one_line(exc)})."
        ) from None
    if frame.shape[0] == 0:
        raise DataError(f"{path}: the table has a header but no rows.")
    frame.columns = _clean_names(frame.columns)
    return frame, used_sep, used_decimal


def _role(names: Sequence[str], candidates: Sequence[str]) -> str | None:
    return next((c for c in names if c.lower() in candidates), None)


def _is_long(names: Sequence[str]) -> bool:
    """A header of the long layout: a tag, a time and a value column (+ status)."""
    tag, value = _role(names, _LONG_TAG), _role(names, _LONG_VALUE)
    time = _role(names, TIME_COLUMN_CANDIDATES)
    others = [c for c in names if c not in (tag, value, time)]
    return None not in (tag, value, time) and all(
        c.lower() in _LONG_OTHER for c in others
    )


def _pivot_long(
    frame: pd.DataFrame, source: str, time_column: str | None
) -> tuple[pd.DataFrame, dict[str, str]]:
    """The long ``(tag, time, value)`` layout as one column per tag, by time."""
    names = list(frame.columns)
    tag, value = _role(names, _LONG_TAG), _role(names, _LONG_VALUE)
    time = (
        time_column
        if time_column not in (None, "auto", "none") and time_column in names
        else _role(names, TIME_COLUMN_CANDIDATES)
    )
    if tag is None or value is None or time is None:
        raise DataError(
            f"{source}: the long layout needs a tag, a time and a value column "
            f"(e.g. tag,time,value); the columns are {names}."
        )
    tags = frame[tag].astype(str).str.strip()
    empty = frame[tag].isna() | (tags == "")
    if empty.any():
        row = int(np.flatnonzero(empty.to_numpy())[0])
        raise DataError(f"{source}: the tag column '{tag}' is empty at row {row}.")
    keys = pd.DataFrame({"t": frame[time].astype(str).str.strip(), "g": tags})
    repeated = keys.duplicated().to_numpy()
    if repeated.any():
        row = int(np.flatnonzero(repeated)[0])
        raise DataError(
            f"{source}: tag {tags.iloc[row]!r} has two values at time "
            f"{keys['t'].iloc[row]!r} (row {row}); the long layout needs one value "
            "per tag and time."
        )
    units: dict[str, str] = {}
    unit = _role(names, ("unit", "units", "uom"))
    if unit is not None:
        for name, text in zip(tags, frame[unit], strict=True):
            if isinstance(text, str) and text.strip() and name not in units:
                units[name] = text.strip()
    order = list(dict.fromkeys(tags.tolist()))
    wide = pd.DataFrame({"t": keys["t"], "g": tags, "v": frame[value]}).pivot(
        index="t", columns="g", values="v"
    )
    wide = wide.reindex(columns=order)
    times = pd.Series(wide.index.to_numpy(dtype=object))
    _, stamps = _parse_time(times, sniff_time_format(times))
    rank = np.argsort(np.where(np.isnan(stamps), np.inf, stamps), kind="stable")
    wide = wide.iloc[rank]
    out = pd.DataFrame({time: wide.index.to_numpy(dtype=object)})
    for name in order:
        out[name] = wide[name].to_numpy()
    return out, units


def _join_date_and_time(frame: pd.DataFrame, time_column: str | None) -> pd.DataFrame:
    """``date`` + ``time`` columns (e.g. ``15.12.2026`` and ``06:30:00``) as one."""
    if time_column != "auto":
        return frame
    names = list(frame.columns)
    date = next((c for c in names if c.lower() == "date"), None)
    clock = next((c for c in names if c.lower() == "time"), None)
    if date is None or clock is None:
        return frame
    if pd.api.types.is_numeric_dtype(frame[clock]):
        return frame
    joined = (
        frame[date].astype(str).str.strip() + " " + frame[clock].astype(str).str.strip()
    )
    joined[frame[date].isna() | frame[clock].isna()] = None
    out = frame.drop(columns=[date, clock])
    out.insert(names.index(date), f"{date} {clock}", joined)
    return out


@dataclass(frozen=True)
class TableColumns:
    """The columns of a table, resolved by :func:`resolve_columns`.

    Attributes
    ----------
    time_name : str or None
        The time column, if any.
    variables : list of str
        The variable columns, in order.
    extra : list of str
        Columns that are neither the time, a variable nor excluded (only when the
        variables were given).
    """

    time_name: str | None
    variables: list[str]
    extra: list[str]


def resolve_columns(
    columns: Sequence[object],
    *,
    time_column: str | None = "auto",
    exclude: Sequence[str] = (),
    variables: Sequence[str] | None = None,
    source: str = "table",
    purpose: str = "monitor",
) -> TableColumns:
    """Resolve the time column, the excluded columns and the variables of a header.

    Parameters
    ----------
    columns : sequence of str
        The header's column names (stripped).
    time_column : str or None, default "auto"
        A column name; ``"auto"`` takes the first column named ``time``,
        ``timestamp`` or ``datetime`` (any case) if there is one;
        ``None``/``"none"`` means no time column.
    exclude : sequence of str
        Columns to leave out; each must exist.
    variables : sequence of str, optional
        The variables wanted (a model's), each of which must exist; the other
        columns are returned as ``extra``. Default: every column that is not the
        time or excluded.
    source : str
        Where the header came from, for messages.
    purpose : str
        What the variables are for, for the message when none is left.

    Returns
    -------
    TableColumns

    Raises
    ------
    DataError
        Duplicated names, an unknown time column or excluded column, missing
        variables, or no variable left.
    """
    names = [str(c) for c in columns]
    duplicated = sorted({c for c in names if names.count(c) > 1})
    if duplicated:
        raise DataError(f"{source}: duplicated column name(s) {duplicated}.")
    time_name: str | None = None
    if time_column == "auto":
        candidates = (c for c in names if c.lower() in TIME_COLUMN_CANDIDATES)
        time_name = next(candidates, None)
    elif time_column is not None and time_column.lower() != "none":
        if time_column not in names:
            raise DataError(
                f"Time column {time_column!r} not found; the columns are {names}. "
                "Name another with --time-column, or --time-column none."
            )
        time_name = time_column
    unknown = [c for c in exclude if c not in names]
    if unknown:
        raise DataError(
            f"{source}: cannot exclude {unknown}: no such column(s). The columns are "
            f"{names}."
        )
    left = [c for c in names if c != time_name and c not in exclude]
    if variables is None:
        if not left:
            raise DataError(f"{source}: no variable columns left to {purpose}.")
        return TableColumns(time_name, left, [])
    wanted = [str(v) for v in variables]
    missing = [c for c in wanted if c not in names]
    if missing:
        raise DataError(
            f"{source}: variable(s) {missing} of the model are missing from the "
            f"header (its columns: {names})."
        )
    return TableColumns(time_name, wanted, [c for c in left if c not in wanted])


# ---------------------------------------------------------------------------
# the cell checks every reader shares
# ---------------------------------------------------------------------------

#: Problem reasons, most severe first (the first problem of a row is reported).
REASONS = ("non-numeric", "inf", "missing", "time missing", "not a time", "backwards")
#: Severity of each reason (``REASONS`` order); equal ones go by column order.
_SEVERITY = np.array([0, 1, 1, 2, 2, 3])
#: What each reason tells a user, after the message (``read_table``'s wording).
READ_TABLE_HINTS = {
    "non-numeric": "Fix the export or pass --non-numeric missing to treat such cells "
    "as missing.",
    "missing": "Choose --nan-policy drop or ffill to proceed (monitor scores such "
    "rows by default: --nan-policy score).",
    "backwards": "Sort the data by time or fix the export.",
}


class TimeMark(NamedTuple):
    """The last accepted time of a series: its number and its value as read.

    Attributes
    ----------
    stamp : float
        Numbers as they are; date-times as seconds since 1970 (UTC-naive).
    label : object
        The value as read (for messages).
    """

    stamp: float
    label: object


class Problem(NamedTuple):
    """One bad cell of a block.

    Attributes
    ----------
    row : int
        Absolute row number (0-based, data rows).
    column : str
    reason : str
        One of :data:`REASONS`.
    value : object
        The cell as read (None where it is missing).
    previous : object
        For ``"backwards"``: the time it goes back from, as read; else None.
    """

    row: int
    column: str
    reason: str
    value: object = None
    previous: object = None


def _show(value: object) -> str:
    """A cell value for a message: text quoted, numbers as Python numbers."""
    if isinstance(value, np.generic):
        value = value.item()
    return repr(value)


@dataclass(frozen=True, eq=False)
class BlockCheck:
    """What :func:`check_block` found in a block of rows.

    Attributes
    ----------
    values : ndarray of shape (n, m)
        The variables as float64: NaN where a cell is missing or non-numeric,
        ``inf`` where it holds inf.
    time : Series or None
        The time column parsed (numbers, or date-times), aligned with the rows.
    stamps : ndarray of shape (n,) or None
        The time as numbers (date-times as seconds since 1970); NaN where it is
        missing or not a time.
    problems : list of Problem
        Every bad cell, by row, then most severe first, then column order.
    complete : ndarray of bool, shape (n,)
        Rows without a missing or non-numeric value.
    last_time : TimeMark or None
        The last accepted time, to pass as ``last_time`` with the next block.
    source : str
    first_row : int
    status : ndarray of bool, shape (n, m), or None
        Cells that hold a status word (:data:`STATUS_WORDS`).
    """

    values: np.ndarray
    time: pd.Series | None
    stamps: np.ndarray | None
    problems: list[Problem]
    complete: np.ndarray
    last_time: TimeMark | None
    source: str
    first_row: int
    status: np.ndarray | None = None

    @property
    def bad(self) -> np.ndarray:
        """Rows with a problem (bool, one per row of the block)."""
        mask = np.zeros(self.values.shape[0], dtype=bool)
        mask[[p.row - self.first_row for p in self.problems]] = True
        return mask

    def row_problems(self) -> dict[int, Problem]:
        """The first (most severe) problem of each bad row, by absolute row."""
        first: dict[int, Problem] = {}
        for problem in self.problems:
            first.setdefault(problem.row, problem)
        return first

    def count(self, reason: str, column: str | None = None) -> int:
        """How many problems of a reason (in one column, if given) the block has."""
        return sum(
            p.reason == reason and (column is None or p.column == column)
            for p in self.problems
        )

    def message(self, problem: Problem, hints: dict[str, str] | None = None) -> str:
        """A one-line error message naming the file, the column and the row."""
        hints = READ_TABLE_HINTS if hints is None else hints
        rows = f"rows {self.first_row}-{self.first_row + self.values.shape[0] - 1}"
        row, column, reason = problem.row, problem.column, problem.reason
        if reason == "non-numeric":
            text = (
                f"column '{column}' holds non-numeric text "
                f"({self.count(reason, column)} cell(s) in {rows}; first at row {row}: "
                f"{_show(problem.value)})."
            )
            if is_status_word(problem.value):
                return (
                    f"{self.source}: {text} {_show(problem.value)} is a historian "
                    "status word: pass --non-numeric status to read status words as "
                    "missing values."
                )
        elif reason == "inf":
            text = f"column '{column}' holds inf at row {row}."
        elif reason == "missing":
            text = (
                f"{self.count(reason)} missing value(s) in {rows}; first in column "
                f"'{column}' at row {row}."
            )
        elif reason == "time missing":
            text = f"time column '{column}' is missing at row {row}."
        elif reason == "not a time":
            text = (
                f"time column '{column}' has a value that is not a time at row {row}: "
                f"{_show(problem.value)}."
            )
        else:
            text = (
                f"time goes backwards at row {row} ({_show(problem.previous)} then "
                f"{_show(problem.value)})."
            )
        hint = hints.get(reason, "")
        return f"{self.source}: {text}" + (f" {hint}" if hint else "")

    def reason(self, problem: Problem) -> str:
        """The short reason a bad row is recorded with (``faultwatch watch``)."""
        if problem.reason == "non-numeric":
            return f"non-numeric value in '{problem.column}'"
        if problem.reason in ("inf", "missing"):
            return f"missing or infinite value in '{problem.column}'"
        if problem.reason in ("time missing", "not a time"):
            value = "" if problem.value is None else problem.value
            return f"time {value!r} is not a time"
        return f"time goes backwards ({problem.value} after {problem.previous})"

    def raise_first(self, hints: dict[str, str] | None = None) -> None:
        """Raise :class:`DataError` for the first problem, if there is one."""
        if self.problems:
            raise DataError(self.message(self.problems[0], hints))


def _numbers(series: pd.Series) -> tuple[np.ndarray, np.ndarray]:
    """A column as float64 (NaN where missing or text) and where it holds text."""
    if pd.api.types.is_bool_dtype(series):
        return series.to_numpy(dtype=np.float64), np.zeros(len(series), dtype=bool)
    if pd.api.types.is_numeric_dtype(series):
        values = series.to_numpy(dtype=np.float64, na_value=np.nan)
        return values, np.zeros(len(series), dtype=bool)
    if pd.api.types.is_datetime64_any_dtype(series):
        return np.full(len(series), np.nan), series.notna().to_numpy()
    numbers = pd.to_numeric(series, errors="coerce")
    if numbers.dtype == object:  # huge integers pandas keeps as Python ints
        numbers = pd.to_numeric(numbers.astype(str), errors="coerce")
    text = (numbers.isna() & series.notna()).to_numpy()
    return numbers.to_numpy(dtype=np.float64, na_value=np.nan), text


def _status_cells(series: pd.Series, text: np.ndarray) -> np.ndarray:
    """Where a column's text cells are status words (:data:`STATUS_WORDS`)."""
    status = np.zeros(len(series), dtype=bool)
    if text.any():
        cells = series[text].astype(str).str.strip().str.lower()
        status[np.flatnonzero(text)] = cells.isin(_STATUS_SET).to_numpy()
    return status


def time_stamps(time: pd.Series) -> np.ndarray:
    """A time column as numbers: date-times as seconds since 1970 (UTC), numbers
    as they are; NaN where missing.

    Parameters
    ----------
    time : Series
        ``Table.time``.

    Returns
    -------
    ndarray of shape (n,)
    """
    if pd.api.types.is_datetime64_any_dtype(time):
        return _datetime_seconds(time)
    return pd.to_numeric(time, errors="coerce").to_numpy(
        dtype=np.float64, na_value=np.nan
    )


def _datetime_seconds(parsed: pd.Series) -> np.ndarray:
    index = pd.DatetimeIndex(parsed)
    if index.tz is not None:
        index = index.tz_convert("UTC").tz_localize(None)
    # microseconds: year 1 to 9999 fit (nanoseconds end in 2262)
    seconds = index.as_unit("us").asi8.astype(np.float64) / 1e6
    seconds[index.isna()] = np.nan
    return seconds


def sniff_time_format(series: pd.Series) -> str | None:
    """The date-time format of a column of text, or None.

    Each of :data:`TIME_FORMATS` is tried on the first 500 non-empty cells; the
    first that reads every one of them, with times that do not go backwards,
    wins (else the first that reads them all). None for numbers, date-times
    already parsed, or text that no format reads (then pandas infers each cell).

    Parameters
    ----------
    series : Series

    Returns
    -------
    str or None
    """
    if (
        pd.api.types.is_numeric_dtype(series)
        or pd.api.types.is_bool_dtype(series)
        or pd.api.types.is_datetime64_any_dtype(series)
    ):
        return None
    cells = series.dropna().astype(str).str.strip()
    cells = cells[cells != ""].iloc[:500]
    if cells.empty or pd.to_numeric(cells, errors="coerce").notna().mean() >= 0.5:
        return None
    readable: list[str] = []
    for fmt in TIME_FORMATS:
        try:
            parsed = _to_datetime(cells, fmt)
        except (ValueError, TypeError):
            continue
        if parsed.isna().any():
            continue
        stamps = _datetime_seconds(parsed)
        if np.all(np.diff(stamps) >= 0):
            return fmt
        readable.append(fmt)
    return readable[0] if readable else None


def _to_datetime(series: pd.Series, fmt: str | None) -> pd.Series:
    """``pd.to_datetime`` with mixed UTC offsets (a DST change) read as UTC."""
    with warnings.catch_warnings():
        # "Could not infer format": cells are parsed one by one, which is wanted
        warnings.simplefilter("ignore", UserWarning)
        kwargs: dict[str, Any] = {"errors": "coerce"}
        if fmt is not None:
            kwargs["format"] = fmt
        try:
            return pd.to_datetime(series, **kwargs)
        except (ValueError, TypeError) as exc:
            if "offset" not in str(exc).lower() and "utc" not in str(exc).lower():
                raise
            return pd.to_datetime(series, utc=True, **kwargs)


def _parse_time(
    series: pd.Series, time_format: str | None = None
) -> tuple[pd.Series, np.ndarray]:
    """The time column parsed, and as numbers (NaN where missing or not a time).

    Numbers stay numbers; text is read as numbers when most cells are numbers,
    else as date-times (with ``time_format`` when given).
    """
    if pd.api.types.is_bool_dtype(series) or pd.api.types.is_numeric_dtype(series):
        return series, series.to_numpy(dtype=np.float64, na_value=np.nan)
    if pd.api.types.is_datetime64_any_dtype(series):
        return series, _datetime_seconds(series)
    present = series.notna()
    numbers = pd.to_numeric(series, errors="coerce")
    if (
        time_format is None
        and present.any()
        and 2 * int(numbers.notna().sum()) >= int(present.sum())
    ):
        return numbers, numbers.to_numpy(dtype=np.float64, na_value=np.nan)
    text = series.astype(object).where(present, None)
    text = text.map(lambda v: v.strip() if isinstance(v, str) else v)
    try:
        parsed = _to_datetime(text, time_format)
    except (ValueError, TypeError):
        parsed = _to_datetime(text, None)
    return parsed, _datetime_seconds(parsed)


def _problems(
    frame: pd.DataFrame,
    variables: list[str],
    codes: np.ndarray,
    time_name: str | None,
    time_codes: np.ndarray,
    previous: np.ndarray,
    first_row: int,
) -> list[Problem]:
    """The problems of a block (``codes``: 1 + index into :data:`REASONS`), sorted
    by row, then severity, then column (the time column last)."""
    rows, cols = np.nonzero(codes)
    reasons = codes[rows, cols]
    if time_name is not None:
        time_rows = np.flatnonzero(time_codes)
        rows = np.concatenate([rows, time_rows])
        cols = np.concatenate([cols, np.full(time_rows.size, len(variables))])
        reasons = np.concatenate([reasons, time_codes[time_rows]])
    if not rows.size:
        return []
    order = np.lexsort((cols, _SEVERITY[reasons - 1], rows))
    rows, cols, reasons = rows[order], cols[order], reasons[order]
    names = [*variables, time_name]
    cells: dict[int, np.ndarray] = {}
    for j in np.unique(cols).tolist():
        column = frame[names[j]]
        cell = column.to_numpy(dtype=object, copy=True)
        cell[column.isna().to_numpy()] = None
        cells[j] = cell
    return [
        Problem(
            first_row + i,
            names[j],
            REASONS[r - 1],
            cells[j][i],
            previous[i] if j == len(variables) else None,
        )
        for i, j, r in zip(rows.tolist(), cols.tolist(), reasons.tolist(), strict=True)
    ]


def check_block(
    frame: pd.DataFrame,
    variables: Sequence[str],
    *,
    time_name: str | None = None,
    source: str,
    first_row: int = 0,
    last_time: TimeMark | float | None = None,
    non_numeric: str = "error",
    nan_policy: str = "error",
    time_format: str | None = None,
) -> BlockCheck:
    """Convert and check a block of table rows: the one validation of plant data.

    Pure: it reports every problem and raises none (callers decide: stop at the
    first, drop, or record each bad row).

    Parameters
    ----------
    frame : DataFrame
        The rows as read (text or numbers); must hold ``variables`` and
        ``time_name``.
    variables : sequence of str
        The variable columns, in order.
    time_name : str or None
        The time column, checked to be a time and not to go backwards.
    source : str
        Where the rows came from, for messages.
    first_row : int
        Absolute number of the block's first row (for messages and ``problems``).
    last_time : TimeMark or float, optional
        The last accepted time of the rows before this block (its
        ``BlockCheck.last_time``), so that time is checked across blocks.
    non_numeric : {"error", "missing", "status"}
        Text in a variable column is a ``"non-numeric"`` problem, or a missing
        value; ``"status"``: a status word (:data:`STATUS_WORDS`) is a missing
        value, other text a problem.
    nan_policy : {"error", "drop", "ffill", "score"}
        Missing values are ``"missing"`` problems (``"error"``) or not; with
        ``"drop"`` their rows take no part in the time order.
    time_format : str, optional
        The date-time format of the time column (a :data:`TIME_FORMATS` entry or
        a ``strftime`` pattern); None infers it.

    Returns
    -------
    BlockCheck
        Problems' reasons: ``"non-numeric"``, ``"inf"``, ``"missing"`` (a variable
        cell); ``"time missing"``, ``"not a time"``, ``"backwards"`` (the time,
        compared with the last accepted row: one without a problem, and not
        dropped).
    """
    if non_numeric not in NON_NUMERIC_POLICIES:
        raise DataError(f"non_numeric must be one of {NON_NUMERIC_POLICIES}.")
    if nan_policy not in NAN_POLICIES:
        raise DataError(f"nan_policy must be one of {NAN_POLICIES}.")
    variables = list(variables)
    n = len(frame)
    values = np.empty((n, len(variables)))
    codes = np.zeros((n, len(variables)), dtype=np.int8)  # index into REASONS + 1
    status = np.zeros((n, len(variables)), dtype=bool)
    for j, name in enumerate(variables):
        values[:, j], text = _numbers(frame[name])
        status[:, j] = _status_cells(frame[name], text)
        if non_numeric == "error":
            codes[text, j] = 1
        elif non_numeric == "status":
            codes[text & ~status[:, j], j] = 1
    missing = np.isnan(values)
    complete = ~missing.any(axis=1)
    codes[np.isinf(values)] = 2
    if nan_policy == "error":
        codes[missing & (codes == 0)] = 3
    cell_bad = (codes > 0).any(axis=1)
    time = stamps = None
    time_codes = np.zeros(n, dtype=np.int8)
    previous = np.full(n, None, dtype=object)
    mark = None
    if last_time is not None:
        mark = (
            last_time
            if isinstance(last_time, TimeMark)
            else TimeMark(float(last_time), float(last_time))
        )
    if time_name is not None:
        raw = frame[time_name]
        time, stamps = _parse_time(raw, time_format)
        absent = raw.isna().to_numpy()
        unparsed = ~np.isfinite(stamps)
        time_codes[absent] = 4
        time_codes[unparsed & ~absent] = 5
        candidate = ~cell_bad & ~unparsed
        if nan_policy == "drop":
            candidate &= complete
        order = np.where(candidate, stamps, -np.inf)
        start = -np.inf if mark is None else mark.stamp
        before = np.maximum.accumulate(np.concatenate([[start], order]))[:-1]
        back = candidate & (stamps < before)
        time_codes[back] = 6
        accepted = np.flatnonzero(candidate & ~back)
        back_rows = np.flatnonzero(back)
        if back_rows.size:
            k = np.searchsorted(accepted, back_rows) - 1
            labels = raw.to_numpy(dtype=object)
            previous[back_rows] = [
                labels[accepted[j]] if j >= 0 else mark.label for j in k.tolist()
            ]
        if accepted.size:
            last = int(accepted[-1])
            mark = TimeMark(float(stamps[last]), raw.iloc[last])
    problems = _problems(
        frame, variables, codes, time_name, time_codes, previous, first_row
    )
    return BlockCheck(
        values=values,
        time=time,
        stamps=stamps,
        problems=problems,
        complete=complete,
        last_time=mark,
        source=source,
        first_row=first_row,
        status=status,
    )


# ---------------------------------------------------------------------------
# reading a table in memory
# ---------------------------------------------------------------------------


def read_table(
    path: str | Path,
    *,
    time_column: str | None = "auto",
    exclude: Sequence[str] = (),
    non_numeric: str = "error",
    nan_policy: str = "error",
    sep: str | None = None,
    decimal: str | None = None,
    time_format: str | None = None,
    layout: str = "auto",
    sheet: str | int | None = None,
    max_gap: float | None = None,
    ignore: Sequence[str] = (),
    keep: Sequence[str] | None = None,
) -> Table:
    """Read and validate a CSV, Parquet or Excel file of plant data.

    Parameters
    ----------
    path : str or Path
        ``.csv`` (or ``.txt``), ``.parquet``, ``.xlsx``/``.xlsm`` (needs
        openpyxl: ``pip install 'faultwatch[excel]'``).
    time_column : str or None, default "auto"
        Name of the time column; ``"auto"`` takes a column named ``time``,
        ``timestamp``, ``datetime`` or ``date`` if present (a ``date`` and a
        ``time`` column are joined into ``"date time"``); ``None``/``"none"``
        means no time column.
    exclude : sequence of str
        Columns to leave out (e.g. labels); each must exist.
    non_numeric : {"error", "missing", "status"}
        What to do with text in a variable column: stop with an error naming the
        cell, treat the cell as missing (then ``nan_policy`` applies), or treat
        status words (:data:`STATUS_WORDS`, e.g. ``"I/O Timeout"``) as missing
        and stop at other text.
    nan_policy : {"error", "drop", "ffill", "score"}
        Missing values: stop with an error naming the cell, drop the rows, carry
        the last valid value forward (rows before the first valid value are
        dropped), or keep them as NaN (every row is kept, for detectors that
        score rows with missing values).
    sep : str or None
        CSV field separator; None (default) sniffs ``,``, ``;`` or tab.
    decimal : {".", ","} or None
        CSV decimal mark; None sniffs it (:func:`sniff_decimal`).
    time_format : str or None
        Date-time format of the time column (``strftime`` pattern or
        ``"ISO8601"``); None sniffs it (:func:`sniff_time_format`).
    layout : {"auto", "wide", "long"}
        ``"long"``: rows of ``(tag, time, value)`` (plus optional ``status`` /
        ``unit`` columns), pivoted to one column per tag; ``"auto"`` detects it
        from the header.
    sheet : str or int, optional
        Excel sheet (default: the first).
    max_gap : float, optional
        Report gaps in the time axis longer than this (seconds for date-times);
        default 5 × the median step.
    ignore : sequence of str
        Columns to leave out where present (a model's excluded and constant
        columns); named in ``report.ignored``.
    keep : sequence of str, optional
        Keep these variables only (where present); every other column but the
        time is left out unread and named in ``report.ignored``.

    Returns
    -------
    Table
        With a :class:`ReadReport` (``table.report``) of what was found:
        missing values and status words per tag, duplicated times and gaps.

    Raises
    ------
    DataError
        At the first bad cell (:func:`check_block`), or for a file that cannot be
        read, has no rows, or no variable columns.
    """
    path = Path(path)
    source = str(path)
    if non_numeric not in NON_NUMERIC_POLICIES:
        raise DataError(f"non_numeric must be one of {NON_NUMERIC_POLICIES}.")
    if nan_policy not in NAN_POLICIES:
        raise DataError(f"nan_policy must be one of {NAN_POLICIES}.")
    if layout not in LAYOUTS:
        raise DataError(f"layout must be one of {LAYOUTS}; got {layout!r}.")
    frame, used_sep, used_decimal = _read_raw(path, sep, decimal, sheet)
    _check_split(frame, source, used_sep)
    units: dict[str, str] = {}
    used_layout = "wide"
    if layout == "long" or (layout == "auto" and _is_long(list(frame.columns))):
        frame, units = _pivot_long(frame, source, time_column)
        used_layout = "long"
    frame = _join_date_and_time(frame, time_column)
    if used_decimal == ",":
        frame = comma_decimals(frame)
    ignored = [c for c in frame.columns if c in set(ignore) and c not in exclude]
    if keep is not None:
        probe = resolve_columns(
            frame.columns, time_column=time_column, exclude=exclude, source=source
        )
        wanted = set(keep)
        ignored += [c for c in probe.variables if c not in wanted and c not in ignored]
    columns = resolve_columns(
        frame.columns,
        time_column=time_column,
        exclude=[*exclude, *ignored],
        source=source,
    )
    used_format = time_format
    if columns.time_name is not None and time_format is None:
        used_format = sniff_time_format(frame[columns.time_name])
    check = check_block(
        frame,
        columns.variables,
        time_name=columns.time_name,
        source=source,
        non_numeric=non_numeric,
        nan_policy=nan_policy,
        time_format=used_format,
    )
    check.raise_first(READ_TABLE_HINTS)
    data = pd.DataFrame(check.values, columns=columns.variables)
    time = check.time
    status = check.status
    report = _report(
        check,
        columns.variables,
        frame,
        source=source,
        sep=used_sep,
        decimal=used_decimal,
        layout=used_layout,
        time_format=used_format,
        max_gap=max_gap,
        units=units,
        ignored=ignored,
    )
    dropped = 0
    if not check.complete.all() and nan_policy != "score":
        if nan_policy == "ffill":
            data = data.ffill()
        keep = ~data.isna().any(axis=1).to_numpy()
        dropped = int((~keep).sum())
        data = data[keep]
        if status is not None:
            status = status[keep]
        if time is not None:
            time = time[keep]
        if data.shape[0] == 0:
            raise DataError(
                f"{source}: no complete rows left after dropping NaN (every row "
                "misses a value; the most in "
                + ", ".join(
                    f"'{t}' ({c})"
                    for t, c in sorted(report.missing.items(), key=lambda kv: -kv[1])[
                        :3
                    ]
                )
                + "). Leave such columns out with --exclude, or monitor with "
                "--nan-policy score."
            )
    return Table(
        data=data.reset_index(drop=True),
        time=None if time is None else time.reset_index(drop=True),
        time_name=columns.time_name,
        source=source,
        dropped_rows=dropped,
        report=report,
        status=status,
    )


def comma_decimals(frame: pd.DataFrame, skip: Sequence[str] = ()) -> pd.DataFrame:
    """Text cells such as ``1,5`` read as numbers, in columns pandas left as text.

    pandas applies ``decimal=","`` only to columns it reads as numbers; a column
    that also holds a status word stays text. Its decimal-comma cells are
    converted here; other text (status words) is left as it is.

    Parameters
    ----------
    frame : DataFrame
    skip : sequence of str
        Columns to leave as they are (the time column).

    Returns
    -------
    DataFrame
    """
    out = frame
    for name in frame.columns:
        series = frame[name]
        if name in skip or not (
            pd.api.types.is_object_dtype(series) or pd.api.types.is_string_dtype(series)
        ):
            continue
        text = series.astype(str).str.strip()
        numeric = (
            text.str.fullmatch(r"[+-]?\d+(?:,\d+)?(?:[eE][+-]?\d+)?") & series.notna()
        )
        if not numeric.any():
            continue
        if out is frame:
            out = frame.copy()
        column = series.astype(object).copy()
        column[numeric] = pd.to_numeric(
            text[numeric].str.replace(",", ".", regex=False)
        ).to_numpy()
        out[name] = column
    return out


def _check_split(frame: pd.DataFrame, source: str, sep: str | None) -> None:
    """A one-column CSV whose name holds another separator: say so."""
    if sep is None or frame.shape[1] != 1:
        return
    name = str(frame.columns[0])
    for other, flag in ((";", "semicolon"), ("\t", "tab"), (",", "comma")):
        if other != sep and other in name:
            raise DataError(
                f"{source}: the header was read as one column {name[:60]!r}; the "
                f"fields look separated by {other!r}: pass --sep {flag}."
            )


def _time_text(value: object) -> str | None:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return None
    if isinstance(value, pd.Timestamp):
        return value.isoformat()
    if isinstance(value, np.generic):
        value = value.item()
    return str(value)


def _report(
    check: BlockCheck,
    variables: list[str],
    frame: pd.DataFrame,
    *,
    source: str,
    sep: str | None,
    decimal: str | None,
    layout: str,
    time_format: str | None,
    max_gap: float | None,
    units: dict[str, str],
    ignored: list[str],
) -> ReadReport:
    """What a table holds: missing values, status words, duplicates and gaps."""
    n = check.values.shape[0]
    missing_counts = np.isnan(check.values).sum(axis=0)
    missing = {
        name: int(count)
        for name, count in zip(variables, missing_counts.tolist(), strict=True)
        if count
    }
    words: dict[str, dict[str, int]] = {}
    if check.status is not None and check.status.any():
        for j in np.flatnonzero(check.status.any(axis=0)).tolist():
            cells = frame[variables[j]][check.status[:, j]].astype(str).str.strip()
            words[variables[j]] = {
                str(k): int(v) for k, v in cells.value_counts(sort=True).items()
            }
    timezone = first = last = None
    step = limit = None
    duplicated: list[int] = []
    gaps: list[tuple[int, float]] = []
    if check.stamps is not None and check.time is not None:
        time = check.time
        tz = getattr(getattr(time, "dt", None), "tz", None)
        timezone = None if tz is None else str(tz)
        finite = np.flatnonzero(np.isfinite(check.stamps))
        if finite.size:
            first = _time_text(time.iloc[int(finite[0])])
            last = _time_text(time.iloc[int(finite[-1])])
        if finite.size > 1:
            diffs = np.diff(check.stamps[finite])
            rows = finite[1:]
            duplicated = rows[diffs == 0].tolist()
            positive = diffs[diffs > 0]
            if positive.size:
                step = float(np.median(positive))
                limit = float(max_gap) if max_gap is not None else 5.0 * step
                big = diffs > limit
                gaps = list(zip(rows[big].tolist(), diffs[big].tolist(), strict=True))
    return ReadReport(
        source=source,
        rows=n,
        sep=sep,
        decimal=decimal,
        layout=layout,
        time_format=time_format,
        timezone=timezone,
        first_time=first,
        last_time=last,
        step=step,
        max_gap=limit,
        missing=missing,
        status_words=words,
        duplicated=duplicated,
        gaps=gaps,
        units=units,
        ignored=list(ignored),
    )


def write_table(frame: pd.DataFrame, path: str | Path) -> None:
    """Write a DataFrame as CSV or Parquet, chosen by the file extension."""
    path = Path(path)
    suffix = path.suffix.lower()
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".csv":
        aware = [
            c for c in frame.columns if isinstance(frame[c].dtype, pd.DatetimeTZDtype)
        ]
        if aware:  # ISO 8601 with the offset, as read
            frame = frame.copy()
            for c in aware:
                frame[c] = frame[c].map(lambda v: None if pd.isna(v) else v.isoformat())
    if suffix == ".parquet":
        frame.to_parquet(path, index=False)
    elif suffix == ".csv":
        frame.to_csv(path, index=False)
    else:
        raise DataError(
            f"{path}: unknown output type {suffix!r}; use .csv or .parquet."
        )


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
    document["checksum"] = _checksum(document)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(document, indent=1, allow_nan=False))


def _checksum(document: dict[str, Any]) -> str:
    """SHA-256 of a model document without its ``checksum`` (canonical JSON)."""
    body = {k: v for k, v in document.items() if k != "checksum"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return "sha256:" + hashlib.sha256(text.encode()).hexdigest()


def load_model_file(path: str | Path) -> dict[str, Any]:
    """Read a model file, checking its format, version and checksum.

    Version 2 files carry a SHA-256 ``checksum`` of their content, so a file
    damaged or edited by hand is refused; version 1 files (no checksum) load.

    Raises
    ------
    ModelFileError
        If the file is missing, not JSON, not a faultwatch model, of another
        format version, or its checksum does not match.
    """
    path = Path(path)
    if not path.exists():
        raise ModelFileError(f"{path}: no such model file.")
    if path.is_dir():
        raise ModelFileError(f"{path}: is a directory, not a model file.")
    try:
        document = json.loads(path.read_bytes().decode("utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        reason = " ".join(str(exc).split())[:200] or type(exc).__name__
        raise ModelFileError(
            f"{path}: not a valid JSON model file ({reason})."
        ) from None
    except OSError as exc:
        raise ModelFileError(f"{path}: cannot be read ({exc.strerror}).") from None
    if not isinstance(document, dict) or document.get("format") != MODEL_FORMAT:
        raise ModelFileError(f"{path}: not a faultwatch model file.")
    version = document.get("format_version")
    if version not in _READABLE_MODEL_VERSIONS or isinstance(version, bool):
        raise ModelFileError(
            f"{path}: model format version {version!r}, but this faultwatch reads "
            f"versions {list(_READABLE_MODEL_VERSIONS)}. Re-fit the model with this "
            "version."
        )
    if version >= 2:
        stored = document.get("checksum")
        try:
            expected = _checksum(document)
        except (TypeError, ValueError) as exc:
            raise ModelFileError(f"{path}: corrupt model file ({exc}).") from None
        if stored != expected:
            raise ModelFileError(
                f"{path}: corrupt model file: its checksum does not match its content "
                "(damaged or edited by hand). Re-fit the model."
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
    reading : dict
        How ``fit`` read the training data and what it decided, so that
        ``monitor`` and ``watch`` read new data the same way (format version
        2; empty for version 1 files): ``time_column``, ``time_format``,
        ``timezone``, ``sep``, ``decimal``, ``layout``, ``non_numeric``,
        ``excluded_columns``, ``dropped_constant``, ``units``, ``step``,
        ``train_first_time``, ``train_last_time``, ``train_rows``, and the
        data-quality reference ``quality`` (:mod:`faultwatch.quality`).
    """

    monitor: Any
    denoiser: Any = None
    time_column: str | None = None
    metadata: dict[str, Any] | None = None
    reading: dict[str, Any] = field(default_factory=dict)


def save_model(
    path: str | Path,
    monitor: Any,
    *,
    denoiser: Any = None,
    time_column: str | None = None,
    metadata: dict[str, Any] | None = None,
    reading: dict[str, Any] | None = None,
) -> None:
    """Save a fitted detector (and optional de-noiser) as a JSON model file.

    The file records the detector's ``kind`` (its class name), by which
    :func:`load_model` finds the class in the detector registry, and a
    checksum of its content.

    Parameters
    ----------
    path : str or Path
    monitor : Detector
        A fitted detector.
    denoiser : optional
        A fitted de-noiser applied before the detector.
    time_column : str, optional
        The training data's time column.
    metadata : dict, optional
        Free-form, JSON-able information.
    reading : dict, optional
        How the training data was read (see :class:`SavedModel`).
    """
    payload = {
        "monitor": monitor.to_dict(),
        "denoiser": None if denoiser is None else denoiser.to_dict(),
        "time_column": time_column,
        "metadata": metadata or {},
        "reading": reading or {},
    }
    save_model_file(path, monitor.kind, payload)


def _check_params(path: Path, cls: type, params: object) -> None:
    """The saved constructor parameters have the types of their defaults.

    A number must stay a number, text stays text (or a number where the
    annotation allows one, as ``n_components``), a flag a flag; None only where
    the default is None.
    """
    import inspect

    if params is None:
        return
    if not isinstance(params, dict):
        raise ModelFileError(f"{path}: corrupt model file (params is not a mapping).")
    signature = inspect.signature(cls.__init__).parameters
    for name, value in params.items():
        if name not in signature:
            raise ModelFileError(
                f"{path}: corrupt model file (unknown parameter {name!r} of "
                f"{cls.__name__})."
            )
        default = signature[name].default
        if default is inspect.Parameter.empty or default is None:
            continue
        if isinstance(default, bool):
            good = isinstance(value, bool)
        elif isinstance(default, int | float):
            good = isinstance(value, int | float) and not isinstance(value, bool)
            good = good and math.isfinite(value)
        elif isinstance(default, str):
            numbers_too = "int" in str(signature[name].annotation)
            good = isinstance(value, str) or (
                numbers_too and isinstance(value, int) and not isinstance(value, bool)
            )
        elif isinstance(default, tuple | list):
            good = isinstance(value, list | tuple)
        else:
            good = True
        if not good:
            raise ModelFileError(
                f"{path}: corrupt model file (parameter {name!r} is {value!r}; "
                f"expected a value like {default!r})."
            )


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
    stored = document.get("monitor")
    if not isinstance(stored, dict):
        raise ModelFileError(f"{path}: corrupt model file (no 'monitor' entry).")
    _check_params(path, cls, stored.get("params"))
    try:
        monitor = cls.from_dict(document["monitor"])
        denoiser = None
        if document.get("denoiser") is not None:
            from .wavelets import CausalWaveletDenoiser, WaveletDenoiser

            kinds = {
                cls.__name__: cls for cls in (WaveletDenoiser, CausalWaveletDenoiser)
            }
            stored = document["denoiser"]
            kind = stored.get("class", "WaveletDenoiser")
            if kind not in kinds:
                raise ModelFileError(f"{path}: unknown de-noiser {kind!r}.")
            denoiser = kinds[kind].from_dict(stored)
    except ModelFileError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
        raise ModelFileError(
            f"{path}: corrupt model file ({type(exc).__name__}: "
            f"{_one_line(exc)[:200]})."
        ) from None
    reading = document.get("reading") or {}
    metadata = document.get("metadata") or {}
    time_column = document.get("time_column")
    if not isinstance(reading, dict) or not isinstance(metadata, dict):
        raise ModelFileError(f"{path}: corrupt model file (reading/metadata).")
    if time_column is not None and not isinstance(time_column, str):
        raise ModelFileError(f"{path}: corrupt model file (time_column).")
    return SavedModel(
        monitor=monitor,
        denoiser=denoiser,
        time_column=time_column,
        metadata=metadata,
        reading=reading,
    )


# ---------------------------------------------------------------------------
# output directories written whole or not at all (scale-out, fleets)
# ---------------------------------------------------------------------------


def staging_dir(output: Path, marker: str) -> Path:
    """A fresh hidden directory beside ``output`` to write a result into.

    ``output`` may not exist yet, be empty, or be an earlier result of the same
    kind (it holds ``marker``); anything else is refused, so that a run never
    replaces a folder it did not write. :func:`publish_dir` then swaps the
    finished directory in, so a failed run leaves no partial output.
    """
    import uuid

    if output.exists() and (
        not output.is_dir()
        or (any(output.iterdir()) and not (output / marker).exists())
    ):
        raise DataError(
            f"{output} exists and is not an earlier faultwatch output of this kind; "
            "remove it or choose another -o."
        )
    output.parent.mkdir(parents=True, exist_ok=True)
    temporary = output.with_name(f".{output.name}.incomplete-{uuid.uuid4().hex[:8]}")
    temporary.mkdir()
    return temporary


def publish_dir(temporary: Path, output: Path) -> None:
    """Replace ``output`` by the finished ``temporary`` directory."""
    import os
    import shutil

    if output.exists():
        shutil.rmtree(output)
    os.replace(temporary, output)


def model_columns(
    columns: Sequence[str],
    expected: Sequence[str],
    *,
    left_out: set[str] | frozenset[str] = frozenset(),
    optional: set[str] | frozenset[str] = frozenset(),
    ignore_extra: bool = False,
    source: str = "the data",
) -> tuple[list[str], list[str]]:
    """Match a table's columns to a model's variables, as ``monitor`` does.

    Columns in ``left_out`` (excluded or constant at ``fit``) are ignored; a
    variable of the model that is missing is refused unless ``optional``; a
    column the model does not know is refused unless ``ignore_extra``.

    Returns
    -------
    present : list of str
        The model's variables found, in the model's order.
    extra : list of str
        The columns not in the model (left out of ``present``).
    """
    kept = [c for c in columns if c not in left_out]
    missing = [c for c in expected if c not in kept and c not in optional]
    if missing:
        raise DataError(
            f"{source}: variable(s) {missing} of the model are missing from the "
            f"data (its columns: {kept})."
        )
    extra = [c for c in kept if c not in expected]
    if extra and not ignore_extra:
        raise DataError(
            f"{source}: column(s) {extra} are not in the model. Remove them, or "
            "pass --ignore-extra (or --exclude) to leave them out."
        )
    return [c for c in expected if c in kept], extra


@dataclass(frozen=True)
class ReadOptions:
    """How each file of a partitioned data set or a fleet is read: the table
    options of ``fit``/``monitor`` (see :func:`read_table`), plus the batch size of
    the out-of-core moments."""

    time_column: str | None = "auto"
    exclude: tuple[str, ...] = ()
    nan_policy: str = "error"
    non_numeric: str = "error"
    sep: str | None = None
    batch_rows: int = 32768

    def read(self, path: Any) -> Any:
        """:func:`read_table` of ``path`` with these options."""
        return read_table(
            path,
            time_column=self.time_column,
            exclude=self.exclude,
            non_numeric=self.non_numeric,
            nan_policy=self.nan_policy,
            sep=self.sep,
        )


def write_atomic(path: Path, writer: Any) -> None:
    """``writer(temporary)`` then rename to ``path``: a task re-run after its
    worker died replaces a whole file, never half of one."""
    import os
    import uuid

    temporary = path.with_name(f".{path.name}.{uuid.uuid4().hex}")
    writer(temporary)
    os.replace(temporary, path)
