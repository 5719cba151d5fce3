"""Reading plant data (CSV, Parquet) and saving models (JSON, never pickle).

Tables are validated here, once, for every reader of plant data: the in-memory
:func:`read_table`, the out-of-core reader of :mod:`faultwatch.moments` and the
live line parser of :mod:`faultwatch.watch` all resolve their columns with
:func:`resolve_columns` and check their cells with :func:`check_block` (non-numeric
text such as "I/O Timeout", inf, missing values, a time that is not a time or goes
backwards). :func:`check_block` only reports; each caller decides: ``read_table``
and the out-of-core reader stop at the first problem with a message naming the
file, the column and the row, the watcher records each bad row and skips it.

CSV files may be separated by ``,``, ``;`` or tabs (sniffed from the first lines,
:func:`sniff_separator`, unless a separator is given).

May import: NumPy, pandas, pyarrow, the standard library and
:mod:`faultwatch.exceptions` (the package version, the detector registry and the
de-noisers inside the model-file functions only).
"""

from __future__ import annotations

import csv
import json
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from .exceptions import DataError, ModelFileError

__all__ = [
    "LABEL_COLUMN_CANDIDATES",
    "MODEL_FORMAT",
    "MODEL_FORMAT_VERSION",
    "NAN_POLICIES",
    "NON_NUMERIC_POLICIES",
    "REASONS",
    "SEPARATORS",
    "TIME_COLUMN_CANDIDATES",
    "BlockCheck",
    "Problem",
    "SavedModel",
    "Table",
    "TableColumns",
    "TimeMark",
    "check_block",
    "csv_separator",
    "load_model",
    "load_model_file",
    "read_table",
    "resolve_columns",
    "save_model",
    "save_model_file",
    "sniff_separator",
    "table_header",
    "write_table",
]

MODEL_FORMAT = "faultwatch-model"
MODEL_FORMAT_VERSION = 1
#: Column names ``time_column="auto"`` takes as the time column (any case).
TIME_COLUMN_CANDIDATES = ("time", "timestamp", "datetime")
#: Column names that hold labels (a fault flag or change point), not measurements:
#: ``faultwatch fit`` leaves them out unless told otherwise (SKAB's files carry
#: ``anomaly`` and ``changepoint``).
LABEL_COLUMN_CANDIDATES = ("anomaly", "changepoint", "label", "labels", "is_anomaly")
#: CSV field separators :func:`sniff_separator` chooses from, preferred first.
SEPARATORS = (",", ";", "\t")
NAN_POLICIES = ("error", "drop", "ffill")
NON_NUMERIC_POLICIES = ("error", "missing")
_TABLE_SUFFIXES = (".csv", ".txt", ".parquet")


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
    lines: list[str] = []
    with open(path, encoding="utf-8-sig", errors="replace", newline="") as handle:
        for line in handle:
            if line.strip():
                lines.append(line)
            if len(lines) == 2:
                break
    return sniff_separator(lines)


def _table_suffix(path: Path) -> str:
    """The checked file type of a table: it exists, is not empty and is CSV/Parquet."""
    if not path.exists():
        raise DataError(f"{path}: no such file.")
    if path.stat().st_size == 0:
        raise DataError(f"{path}: the file is empty.")
    suffix = path.suffix.lower()
    if suffix not in _TABLE_SUFFIXES:
        raise DataError(f"{path}: unknown file type {suffix!r}; use .csv or .parquet.")
    return suffix


def _clean_names(columns: Sequence[object]) -> list[str]:
    return [str(c).strip() for c in columns]


def table_header(path: str | Path, *, sep: str | None = None) -> list[str]:
    """The column names of a CSV/Parquet file, reading only its header or schema.

    Parameters
    ----------
    path : str or Path
    sep : str or None
        CSV separator; None sniffs it.

    Returns
    -------
    list of str
        Stripped column names.
    """
    path = Path(path)
    if _table_suffix(path) == ".parquet":
        import pyarrow.parquet as pq

        try:
            return _clean_names(pq.read_schema(path).names)
        except Exception as exc:  # pyarrow raises its own error types
            raise DataError(f"{path}: cannot be read as Parquet ({exc}).") from None
    try:
        header = pd.read_csv(path, nrows=0, sep=csv_separator(path, sep))
    except pd.errors.EmptyDataError:
        raise DataError(f"{path}: the file is empty.") from None
    return _clean_names(header.columns)


def _read_raw(path: Path, sep: str | None = None) -> pd.DataFrame:
    suffix = _table_suffix(path)
    try:
        if suffix == ".parquet":
            frame = pd.read_parquet(path)
        else:
            frame = pd.read_csv(path, sep=csv_separator(path, sep))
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
    frame.columns = _clean_names(frame.columns)
    return frame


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
    "missing": "Choose --nan-policy drop or ffill to proceed.",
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
    """

    values: np.ndarray
    time: pd.Series | None
    stamps: np.ndarray | None
    problems: list[Problem]
    complete: np.ndarray
    last_time: TimeMark | None
    source: str
    first_row: int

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
    numbers = pd.to_numeric(series, errors="coerce")
    text = (numbers.isna() & series.notna()).to_numpy()
    return numbers.to_numpy(dtype=np.float64, na_value=np.nan), text


def _datetime_seconds(parsed: pd.Series) -> np.ndarray:
    index = pd.DatetimeIndex(parsed)
    if index.tz is not None:
        index = index.tz_convert("UTC").tz_localize(None)
    seconds = index.as_unit("ns").asi8.astype(np.float64) / 1e9
    seconds[index.isna()] = np.nan
    return seconds


def _parse_time(series: pd.Series) -> tuple[pd.Series, np.ndarray]:
    """The time column parsed, and as numbers (NaN where missing or not a time).

    Numbers stay numbers; text is read as numbers when most cells are numbers,
    else as date-times.
    """
    if pd.api.types.is_bool_dtype(series) or pd.api.types.is_numeric_dtype(series):
        return series, series.to_numpy(dtype=np.float64, na_value=np.nan)
    if pd.api.types.is_datetime64_any_dtype(series):
        return series, _datetime_seconds(series)
    present = series.notna()
    numbers = pd.to_numeric(series, errors="coerce")
    if present.any() and 2 * int(numbers.notna().sum()) >= int(present.sum()):
        return numbers, numbers.to_numpy(dtype=np.float64, na_value=np.nan)
    with warnings.catch_warnings():
        # "Could not infer format": cells are parsed one by one, which is wanted
        warnings.simplefilter("ignore", UserWarning)
        parsed = pd.to_datetime(series, errors="coerce")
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
        cell = column.to_numpy(dtype=object)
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
    non_numeric : {"error", "missing"}
        Text in a variable column is a ``"non-numeric"`` problem, or a missing
        value.
    nan_policy : {"error", "drop", "ffill"}
        Missing values are ``"missing"`` problems (``"error"``) or not; with
        ``"drop"`` their rows take no part in the time order.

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
    for j, name in enumerate(variables):
        values[:, j], text = _numbers(frame[name])
        if non_numeric == "error":
            codes[text, j] = 1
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
        time, stamps = _parse_time(raw)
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
) -> Table:
    """Read and validate a CSV or Parquet file of plant data.

    Parameters
    ----------
    path : str or Path
        ``.csv`` or ``.parquet``.
    time_column : str or None, default "auto"
        Name of the time column; ``"auto"`` takes a column named ``time``,
        ``timestamp`` or ``datetime`` if present; ``None``/``"none"`` means no
        time column.
    exclude : sequence of str
        Columns to leave out (e.g. labels); each must exist.
    non_numeric : {"error", "missing"}
        What to do with text in a variable column: stop with an error naming the
        cell, or treat the cell as missing (then ``nan_policy`` applies).
    nan_policy : {"error", "drop", "ffill"}
        Missing values: stop with an error naming the cell, drop the rows, or carry
        the last valid value forward (rows before the first valid value are dropped).
    sep : str or None
        CSV field separator; None (default) sniffs ``,``, ``;`` or tab.

    Returns
    -------
    Table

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
    frame = _read_raw(path, sep)
    columns = resolve_columns(
        frame.columns, time_column=time_column, exclude=exclude, source=source
    )
    check = check_block(
        frame,
        columns.variables,
        time_name=columns.time_name,
        source=source,
        non_numeric=non_numeric,
        nan_policy=nan_policy,
    )
    check.raise_first(READ_TABLE_HINTS)
    data = pd.DataFrame(check.values, columns=columns.variables)
    time = check.time
    dropped = 0
    if not check.complete.all():
        if nan_policy == "ffill":
            data = data.ffill()
        keep = ~data.isna().any(axis=1).to_numpy()
        dropped = int((~keep).sum())
        data = data[keep]
        if time is not None:
            time = time[keep]
        if data.shape[0] == 0:
            raise DataError(f"{source}: no complete rows left after dropping NaN.")
    return Table(
        data=data.reset_index(drop=True),
        time=None if time is None else time.reset_index(drop=True),
        time_name=columns.time_name,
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

            kinds = {
                cls.__name__: cls for cls in (WaveletDenoiser, CausalWaveletDenoiser)
            }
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
