"""The cell checks every reader of plant data shares.

:func:`check_block` converts a block of rows to numbers and reports every bad
cell (:class:`Problem`: non-numeric text, inf, a missing value, a time that is
missing, not a time or goes backwards) in a :class:`BlockCheck`; it raises
nothing, each caller decides (``read_table`` and the out-of-core reader stop at
the first problem, the watcher records each bad row and skips it). Historian
status words (:data:`STATUS_WORDS`) may be read as missing values.

May import: NumPy, pandas, :mod:`faultwatch.exceptions` and
:mod:`faultwatch.io.times`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pandas as pd

from ..exceptions import DataError
from .times import parse_time

__all__ = [
    "NAN_POLICIES",
    "NON_NUMERIC_POLICIES",
    "READ_TABLE_HINTS",
    "REASONS",
    "STATUS_WORDS",
    "BlockCheck",
    "Problem",
    "TimeMark",
    "check_block",
    "is_status_word",
]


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


#: ``"score"`` keeps missing values as NaN for detectors that score rows with
#: missing values (``faultwatch monitor``'s default).
NAN_POLICIES = ("error", "drop", "ffill", "score")
#: ``"status"``: known status words are missing values, other text an error.
NON_NUMERIC_POLICIES = ("error", "missing", "status")


def is_status_word(text: object) -> bool:
    """True if ``text`` is one of :data:`STATUS_WORDS` (any case, stripped)."""
    return isinstance(text, str) and text.strip().lower() in _STATUS_SET


REASONS = ("non-numeric", "inf", "missing", "time missing", "not a time", "backwards")
#: Severity of each reason (``REASONS`` order); equal ones go by column order.
_SEVERITY = np.array([0, 1, 1, 2, 2, 3])
#: What each reason tells a user, after the message (``read_table``'s wording).
READ_TABLE_HINTS = {
    "non-numeric": "Fix the export or pass --non-numeric missing to treat such cells "
    "as missing.",
    "missing": "Choose --nan-policy auto (fit's default), drop or ffill to proceed "
    "(monitor scores such rows by default: --nan-policy score).",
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
        """A one-line error message naming the file, the column and the row.

        For a cell problem (non-numeric text, inf, a missing value) every column of
        the block with that problem is named, each with its count and first row.
        """
        hints = READ_TABLE_HINTS if hints is None else hints
        rows = f"rows {self.first_row}-{self.first_row + self.values.shape[0] - 1}"
        row, column, reason = problem.row, problem.column, problem.reason
        if reason == "non-numeric":
            text = self._cell_text(problem, "holds non-numeric text", rows)
            if is_status_word(problem.value):
                return (
                    f"{self.source}: {text} {_show(problem.value)} is a historian "
                    "status word: pass --non-numeric status to read status words as "
                    "missing values."
                )
        elif reason == "inf":
            text = self._cell_text(problem, "holds inf", rows)
        elif reason == "missing":
            text = self._cell_text(problem, "", rows)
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

    def _cell_text(self, problem: Problem, holds: str, rows: str) -> str:
        """Every column with ``problem``'s reason, with counts and first rows."""
        reason = problem.reason
        first: dict[str, Problem] = {}
        counts: dict[str, int] = {}
        for p in self.problems:
            if p.reason == reason:
                first.setdefault(p.column, p)
                counts[p.column] = counts.get(p.column, 0) + 1
        n_rows = self.values.shape[0]

        def where(name: str) -> str:
            count, at = counts[name], first[name]
            value = f": {_show(at.value)}" if reason == "non-numeric" else ""
            if reason == "missing" and count == n_rows:
                return f"'{name}' (empty in every row)"
            if count == 1:
                return f"'{name}' (row {at.row}{value})"
            return f"'{name}' ({count} cells, first at row {at.row}{value})"

        names = list(first)
        if reason == "missing":
            total = sum(counts.values())
            if len(names) == 1:
                name = names[0]
                if counts[name] == n_rows:
                    return (
                        f"{total} missing value(s) in {rows}: column '{name}' is "
                        "empty in every row."
                    )
                if total == 1:
                    return (
                        f"1 missing value(s) in {rows}: column '{name}' at row "
                        f"{first[name].row}."
                    )
                return (
                    f"{total} missing value(s) in {rows}, all in column '{name}' "
                    f"(first at row {first[name].row})."
                )
            return (
                f"{total} missing value(s) in {rows}, in {len(names)} columns: "
                + ", ".join(where(name) for name in names)
                + "."
            )
        if len(names) == 1:
            column = problem.column
            if reason == "inf":
                more = (
                    f" ({counts[column]} cells in {rows}; first shown)"
                    if counts[column] > 1
                    else ""
                )
                return f"column '{column}' {holds} at row {problem.row}{more}."
            return (
                f"column '{column}' {holds} ({counts[column]} cell(s) in {rows}; "
                f"first at row {problem.row}: {_show(problem.value)})."
            )
        return (
            f"{len(names)} columns {holds.replace('holds', 'hold')} in {rows}: "
            + ", ".join(where(name) for name in names)
            + "."
        )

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


def cell_numbers(series: pd.Series) -> tuple[np.ndarray, np.ndarray]:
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
        values[:, j], text = cell_numbers(frame[name])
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
        time, stamps = parse_time(raw, time_format)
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
