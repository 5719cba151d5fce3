"""Reading a table of plant data in memory (CSV, Parquet, Excel) and writing one.

:func:`read_table` reads a file (pandas, pyarrow, openpyxl), sniffs the CSV
dialect (:mod:`faultwatch.io.dialect`), pivots the long layout
(:mod:`faultwatch.io.layout`), resolves the columns
(:mod:`faultwatch.io.columns`), checks every cell (:mod:`faultwatch.io.checks`)
and applies the NaN policy; its :class:`ReadReport` says what was read and found
(missing values and status words per tag, duplicated times, gaps).
:func:`table_header` reads a header only, :func:`write_table` writes CSV or
Parquet, :class:`ReadOptions` carries the reading options of a fleet or a
partitioned data set.

May import: NumPy, pandas, pyarrow, openpyxl, the standard library,
:mod:`faultwatch.exceptions` and the modules of :mod:`faultwatch.io` below it
(``dialect``, ``times``, ``layout``, ``checks``, ``columns``).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..exceptions import DataError
from .checks import (
    NAN_POLICIES,
    NON_NUMERIC_POLICIES,
    READ_TABLE_HINTS,
    BlockCheck,
    cell_numbers,
    check_block,
)
from .columns import resolve_columns
from .dialect import check_split, comma_decimals, csv_dialect, csv_separator
from .layout import is_long_layout, pivot_long
from .times import join_date_and_time, sniff_time_format

__all__ = [
    "LAYOUTS",
    "ReadOptions",
    "ReadReport",
    "Table",
    "read_table",
    "table_header",
    "write_table",
]


LAYOUTS = ("auto", "wide", "long")
_TABLE_SUFFIXES = (".csv", ".txt", ".parquet", ".xlsx", ".xlsm")
_EXCEL_SUFFIXES = (".xlsx", ".xlsm")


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
    unfilled : dict of str to int
        ``nan_policy="ffill"``: per column, the empty cells before its first
        value, which cannot be carried forward (their rows are dropped).
    """

    data: pd.DataFrame
    time: pd.Series | None
    time_name: str | None
    source: str
    dropped_rows: int = 0
    report: ReadReport | None = None
    status: np.ndarray | None = None
    unfilled: dict[str, int] = field(default_factory=dict)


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
    observed : dict of str to tuple of (int, float, float)
        For the left-out columns named in ``observe`` of :func:`read_table`: how
        many numeric cells each holds and their least and greatest value (NaN
        for none), so that a tag dead or frozen at ``fit`` can be seen to come
        alive.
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
    observed: dict[str, tuple[int, float, float]] = field(default_factory=dict)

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
    observe: Sequence[str] = (),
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
    observe : sequence of str
        Left-out columns whose numeric cells are counted and bounded anyway
        (``report.observed``; no cell is checked): a model's dead and frozen
        tags, to tell when one comes alive.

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
    check_split(frame, source, used_sep)
    units: dict[str, str] = {}
    used_layout = "wide"
    if layout == "long" or (layout == "auto" and is_long_layout(list(frame.columns))):
        frame, units = pivot_long(frame, source, time_column)
        used_layout = "long"
    frame = join_date_and_time(frame, time_column)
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
        observed=_observe(frame, [c for c in observe if c in ignored]),
    )
    dropped = 0
    unfilled: dict[str, int] = {}
    if not check.complete.all() and nan_policy != "score":
        if nan_policy == "ffill":
            unfilled = _leading_empty(check.values, columns.variables)
            data = data.ffill()
        keep = ~data.isna().any(axis=1).to_numpy()
        dropped = int((~keep).sum())
        data = data[keep]
        if status is not None:
            status = status[keep]
        if time is not None:
            time = time[keep]
        if data.shape[0] == 0:
            raise DataError(_no_rows_left(source, nan_policy, check.values, columns))
    return Table(
        data=data.reset_index(drop=True),
        time=None if time is None else time.reset_index(drop=True),
        time_name=columns.time_name,
        source=source,
        dropped_rows=dropped,
        report=report,
        status=status,
        unfilled=unfilled,
    )


def _leading_empty(values: np.ndarray, names: list[str]) -> dict[str, int]:
    """Per column, the empty cells before its first value (``ffill`` cannot fill
    them); columns that start with a value are left out."""
    present = ~np.isnan(values)
    first = np.where(present.any(axis=0), present.argmax(axis=0), len(values))
    return {
        name: int(count)
        for name, count in zip(names, first.tolist(), strict=True)
        if count
    }


def _no_rows_left(
    source: str, nan_policy: str, values: np.ndarray, columns: Any
) -> str:
    """Why ``drop`` or ``ffill`` left no row, naming every column to blame."""
    names = columns.variables
    missing = np.isnan(values)
    n = len(values)
    advice = (
        "Leave such columns out with --exclude (fit leaves empty tags out by "
        "default), or monitor with --nan-policy score."
    )
    if nan_policy == "ffill":
        empty = [name for j, name in enumerate(names) if missing[:, j].all()]
        return (
            f"{source}: --nan-policy ffill leaves no rows: {len(empty)} column(s) "
            "have no value in any row, so there is nothing to carry forward: "
            + ", ".join(f"'{name}'" for name in empty)
            + f". {advice}"
        )
    parts = []
    for j, name in enumerate(names):
        count = int(missing[:, j].sum())
        if count == n:
            parts.append(f"'{name}' (empty in every row)")
        elif count:
            first = int(np.flatnonzero(missing[:, j])[0])
            parts.append(f"'{name}' ({count} rows, first at row {first})")
    return (
        f"{source}: --nan-policy drop leaves no rows: each of the {n} rows misses a "
        f"value in at least one of {len(parts)} column(s): "
        + ", ".join(parts)
        + f". {advice}"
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
    observed: dict[str, tuple[int, float, float]] | None = None,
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
        observed=dict(observed or {}),
    )


def _observe(
    frame: pd.DataFrame, names: list[str]
) -> dict[str, tuple[int, float, float]]:
    """Per column, its count of numeric cells and their least and greatest value."""
    out: dict[str, tuple[int, float, float]] = {}
    for name in names:
        values, _ = cell_numbers(frame[name])
        finite = values[np.isfinite(values)]
        if finite.size:
            out[name] = (int(finite.size), float(finite.min()), float(finite.max()))
        else:
            out[name] = (0, math.nan, math.nan)
    return out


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
