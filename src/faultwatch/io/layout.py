"""The long ``(tag, time, value)`` layout of historian exports, pivoted to wide.

:func:`is_long_layout` recognises the header of a long table (a tag, a time and
a value column, plus optional ``status``/``quality``/``unit`` columns);
:func:`pivot_long` turns its rows into one column per tag, ordered by time, and
collects the units the file gives.

May import: NumPy, pandas, :mod:`faultwatch.exceptions` and
:mod:`faultwatch.io.times`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from ..exceptions import DataError
from .times import TIME_COLUMN_CANDIDATES, parse_time, sniff_time_format

__all__ = ["is_long_layout", "pivot_long"]


#: Column names of the long layout's roles (any case).
_LONG_TAG = ("tag", "tagname", "tag_name", "name", "variable", "sensor", "point")
_LONG_VALUE = ("value", "val", "reading", "measurement")
_LONG_OTHER = ("status", "quality", "unit", "units", "uom")


def _role(names: Sequence[str], candidates: Sequence[str]) -> str | None:
    return next((c for c in names if c.lower() in candidates), None)


def is_long_layout(names: Sequence[str]) -> bool:
    """A header of the long layout: a tag, a time and a value column (+ status)."""
    tag, value = _role(names, _LONG_TAG), _role(names, _LONG_VALUE)
    time = _role(names, TIME_COLUMN_CANDIDATES)
    others = [c for c in names if c not in (tag, value, time)]
    return None not in (tag, value, time) and all(
        c.lower() in _LONG_OTHER for c in others
    )


def pivot_long(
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
    _, stamps = parse_time(times, sniff_time_format(times))
    rank = np.argsort(np.where(np.isnan(stamps), np.inf, stamps), kind="stable")
    wide = wide.iloc[rank]
    out = pd.DataFrame({time: wide.index.to_numpy(dtype=object)})
    for name in order:
        out[name] = wide[name].to_numpy()
    return out, units
