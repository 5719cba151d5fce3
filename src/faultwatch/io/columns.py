"""Which columns of a table are the time, the variables and the rest.

:func:`resolve_columns` resolves a header's time column, excluded columns and
variables (a model's, when given); :func:`model_columns` matches a table's
columns to a saved model's variables, as ``faultwatch monitor`` does.

May import: :mod:`faultwatch.exceptions`, :mod:`faultwatch.io.times` and the
standard library.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from ..exceptions import DataError
from .times import TIME_COLUMN_CANDIDATES

__all__ = [
    "LABEL_COLUMN_CANDIDATES",
    "TableColumns",
    "model_columns",
    "resolve_columns",
]


#: Column names that hold labels (a fault flag or change point), not measurements:
#: ``faultwatch fit`` leaves them out unless told otherwise (SKAB's files carry
#: ``anomaly`` and ``changepoint``; the 3W oil-well exports ``class``).
LABEL_COLUMN_CANDIDATES = (
    "anomaly",
    "changepoint",
    "label",
    "labels",
    "is_anomaly",
    "class",
)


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
