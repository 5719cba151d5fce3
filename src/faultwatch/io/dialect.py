"""The dialect of a CSV file: its field separator and its decimal mark.

Plant exports are separated by ``,``, ``;`` or tabs (:func:`sniff_separator`,
from the first lines) and may write numbers with a decimal comma
(:func:`sniff_decimal`); :func:`csv_dialect` takes what is given and sniffs the
rest. :func:`comma_decimals` converts the decimal-comma cells pandas leaves as
text, and :func:`check_split` explains a header read as one column.

May import: pandas, the standard library and :mod:`faultwatch.exceptions`.
"""

from __future__ import annotations

import csv
import re
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from ..exceptions import DataError

__all__ = [
    "SEPARATORS",
    "check_split",
    "comma_decimals",
    "csv_dialect",
    "csv_separator",
    "sniff_decimal",
    "sniff_separator",
    "sure_csv_dialect",
]


#: CSV field separators :func:`sniff_separator` chooses from, preferred first.
SEPARATORS = (",", ";", "\t")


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


def sure_csv_dialect(path: str | Path) -> tuple[str, str] | None:
    """The separator and decimal mark of a CSV file when its first lines leave no
    doubt, else None.

    Sure means: exactly one of :data:`SEPARATORS` splits the header into two or
    more fields and each of the first 50 lines into as many; and the cells that
    look like decimal numbers all use one mark (a comma only with another
    separator). Cells without a decimal mark read the same either way (``"."``).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    (sep, decimal) or None
        None when the file cannot be read or the lines fit more than one reading.
    """
    try:
        lines = [line.rstrip("\r\n") for line in _first_lines(path, 50)]
    except OSError:
        return None
    if len(lines) < 2:
        return None
    fitting = []
    for sep in SEPARATORS:
        counts = [len(next(csv.reader([line], delimiter=sep))) for line in lines]
        if counts[0] >= 2 and all(count == counts[0] for count in counts):
            fitting.append(sep)
    if len(fitting) != 1:
        return None
    sep = fitting[0]
    if sep == ",":
        return sep, "."
    comma = dot = 0
    for line in lines[1:]:
        for cell in next(csv.reader([line], delimiter=sep), []):
            cell = cell.strip()
            if _COMMA_NUMBER.match(cell):
                comma += 1
            elif _DOT_NUMBER.match(cell):
                dot += 1
    if comma and dot:
        return None
    return sep, "," if comma else "."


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


def check_split(frame: pd.DataFrame, source: str, sep: str | None) -> None:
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
