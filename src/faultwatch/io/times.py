"""The time column: which column it is, its date-time format, its zone, as numbers.

:func:`sniff_time_format` chooses one of :data:`TIME_FORMATS` for a column of
text, :func:`parse_time` reads a column as numbers or date-times (time zones
kept, mixed UTC offsets of a daylight-saving change read as UTC), and
:func:`time_stamps` gives any parsed time column as numbers (date-times as
seconds since 1970, UTC). A ``date`` and a ``time`` column are joined into one
(:func:`join_date_and_time`).

May import: NumPy, pandas and the standard library.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pandas as pd

__all__ = [
    "TIME_COLUMN_CANDIDATES",
    "TIME_FORMATS",
    "join_date_and_time",
    "parse_time",
    "sniff_time_format",
    "time_stamps",
]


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


def parse_time(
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


def join_date_and_time(frame: pd.DataFrame, time_column: str | None) -> pd.DataFrame:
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
