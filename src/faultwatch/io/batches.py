"""Reading a CSV/Parquet table in batches of rows, and fitting PCA out of core.

:func:`iter_timed_batches` (and :func:`iter_table_batches`, without the time)
reads a file larger than memory in batches of rows, each checked as
:func:`faultwatch.io.read_table` checks a table: the columns resolved by
:func:`~faultwatch.io.resolve_columns` (:func:`table_columns` reads only the
header), the cells by :func:`~faultwatch.io.check_block`, stopping at the first
problem with a message naming the file, the column and the row. Memory stays
bounded by one batch. :func:`fit_table_out_of_core` merges the batches' moments
(:func:`faultwatch.moments.merge_moments`) and fits a
:class:`~faultwatch.monitor.PCAMonitor` from them
(:meth:`~faultwatch.monitor.PCAMonitor.fit_moments`). :mod:`faultwatch.dask`
reads its partitions with the same readers.

Import the names from this module (:mod:`faultwatch.io` does not re-export them,
so that reading a table does not load the detectors).

May import: NumPy, pandas, pyarrow, the modules of :mod:`faultwatch.io`,
:mod:`faultwatch.exceptions`, :mod:`faultwatch.moments` and
:mod:`faultwatch.monitor` (the PCA fitted by :func:`fit_table_out_of_core`).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from ..exceptions import DataError
from ..moments import Moments, batch_moments, merge_moments
from ..monitor import PCAMonitor
from .checks import TimeMark, check_block
from .columns import resolve_columns
from .dialect import csv_separator
from .tables import table_header

__all__ = [
    "fit_table_out_of_core",
    "iter_table_batches",
    "iter_timed_batches",
    "table_columns",
]


def table_columns(
    path: str | Path,
    *,
    time_column: str | None = "auto",
    exclude: Sequence[str] = (),
    sep: str | None = None,
) -> tuple[str | None, list[str]]:
    """The time column and the variable columns of a CSV/Parquet file's header.

    Reads only the header (CSV) or the schema (Parquet); the columns are resolved
    as by :func:`faultwatch.io.read_table` (:func:`faultwatch.io.resolve_columns`).

    Parameters
    ----------
    path : str or Path
    time_column : str or None
        ``"auto"`` takes a column named ``time``/``timestamp``/``datetime``;
        ``None``/``"none"`` means no time column.
    exclude : sequence of str
        Columns to leave out; each must exist.
    sep : str or None
        CSV field separator; None (default) sniffs it.

    Returns
    -------
    time_name : str or None
    variables : list of str
    """
    columns = resolve_columns(
        table_header(path, sep=sep),
        time_column=time_column,
        exclude=exclude,
        source=str(path),
        purpose="fit",
    )
    return columns.time_name, columns.variables


def iter_table_batches(
    path: str | Path,
    *,
    batch_rows: int = 32768,
    time_column: str | None = "auto",
    exclude: Sequence[str] = (),
    nan_policy: str = "error",
    sep: str | None = None,
) -> Iterator[tuple[list[str], np.ndarray]]:
    """Read a CSV or Parquet file in batches of rows, validating each.

    As :func:`iter_timed_batches` without the time.

    Yields
    ------
    names : list of str
    values : ndarray of shape (n_batch, m)
    """
    for names, values, _ in iter_timed_batches(
        path,
        batch_rows=batch_rows,
        time_column=time_column,
        exclude=exclude,
        nan_policy=nan_policy,
        sep=sep,
    ):
        yield names, values


def iter_timed_batches(
    path: str | Path,
    *,
    batch_rows: int = 32768,
    time_column: str | None = "auto",
    exclude: Sequence[str] = (),
    nan_policy: str = "error",
    sep: str | None = None,
) -> Iterator[tuple[list[str], np.ndarray, pd.Series | None]]:
    """Read a CSV or Parquet file in batches of rows, validating each, with the
    time of each kept row.

    CSV is read with pandas ``chunksize``; Parquet by record batches with
    pyarrow, reading only the variable columns. Memory stays bounded by one
    batch.

    Parameters
    ----------
    path : str or Path
        ``.csv``/``.txt`` or ``.parquet``.
    batch_rows : int
        Rows per batch.
    time_column : str or None
        As :func:`faultwatch.io.read_table`: ``"auto"`` skips a column named
        ``time``/``timestamp``/``datetime``; the time column is checked not to go
        backwards (also across batches).
    exclude : sequence of str
        Columns to leave out.
    nan_policy : {"error", "drop"}
        Missing values stop with an error naming the cell, or their rows are
        dropped. (Forward filling is not offered out of core.)
    sep : str or None
        CSV field separator; None (default) sniffs ``,``, ``;`` or tab.

    Yields
    ------
    names : list of str
    values : ndarray of shape (n_batch, m)
    time : Series of length n_batch, or None
        The time column as :func:`faultwatch.io.check_block` parses it (None
        without a time column).
    """
    path = Path(path)
    source = str(path)
    if nan_policy not in ("error", "drop"):
        raise DataError(
            f"nan_policy={nan_policy!r} is not available out of core; use 'error' or "
            "'drop' (or read the file in memory)."
        )
    if not isinstance(batch_rows, int) or batch_rows < 1:
        raise DataError(f"batch_rows must be a positive int; got {batch_rows!r}.")
    time_name, variables = table_columns(
        path, time_column=time_column, exclude=exclude, sep=sep
    )
    suffix = path.suffix.lower()
    if suffix != ".parquet":
        sep = csv_separator(path, sep)
    if suffix == ".parquet":
        import pyarrow.parquet as pq

        # pre_buffer=False: with pre-buffering pyarrow keeps the whole file's
        # column chunks in memory while iterating (5 GB for a 4.5 GB file).
        handle = pq.ParquetFile(path, pre_buffer=False)
    wanted = variables if time_name is None else [time_name, *variables]

    def frames() -> Iterator[pd.DataFrame]:
        if suffix == ".parquet":
            # one row group at a time, read column by column (so pyarrow's
            # decoding buffers stay small), then sliced into batches
            for group in range(handle.num_row_groups):
                arrays = {
                    name: handle.read_row_group(group, columns=[name]).column(0)
                    for name in wanted
                }
                rows = handle.metadata.row_group(group).num_rows
                for lo in range(0, rows, batch_rows):
                    yield pd.DataFrame(
                        {
                            name: array.slice(lo, batch_rows).to_pandas()
                            for name, array in arrays.items()
                        }
                    )
                del arrays
        else:
            try:
                with pd.read_csv(path, chunksize=batch_rows, sep=sep) as reader:
                    for chunk in reader:
                        chunk.columns = [str(c).strip() for c in chunk.columns]
                        yield chunk[wanted]
            except pd.errors.ParserError as exc:
                raise DataError(f"{path}: cannot be read as a table ({exc}).") from None

    source_frames = frames()
    try:
        yield from _validated_batches(
            source_frames, variables, time_name, source, nan_policy
        )
    finally:
        source_frames.close()
        if suffix == ".parquet":
            handle.close()


#: The hints of out-of-core messages (the reader's options, not the CLI's).
_OUT_OF_CORE_HINTS = {
    "non-numeric": "Fix the export.",
    "missing": "Choose nan_policy='drop' to drop such rows.",
    "backwards": "Sort the data by time or fix the export.",
}


def _validated_batches(
    frames: Iterator[pd.DataFrame],
    variables: list[str],
    time_name: str | None,
    source: str,
    nan_policy: str,
) -> Iterator[tuple[list[str], np.ndarray, pd.Series | None]]:
    """Each frame checked by :func:`faultwatch.io.check_block`; stops at a problem."""
    first_row = 0
    last_time: TimeMark | None = None
    any_rows = False
    for frame in frames:
        n = len(frame)
        if n == 0:
            continue
        check = check_block(
            frame,
            variables,
            time_name=time_name,
            source=source,
            first_row=first_row,
            last_time=last_time,
            nan_policy=nan_policy,
        )
        check.raise_first(_OUT_OF_CORE_HINTS)
        last_time = check.last_time
        time = check.time
        values = check.values
        if not check.complete.all():
            values = values[check.complete]
            time = None if time is None else time[check.complete]
        first_row += n
        if values.shape[0]:
            any_rows = True
            yield variables, values, time
    if not any_rows:
        raise DataError(f"{source}: the table has no (complete) rows.")


def fit_table_out_of_core(
    path: str | Path,
    *,
    monitor: PCAMonitor | None = None,
    batch_rows: int = 32768,
    time_column: str | None = "auto",
    exclude: Sequence[str] = (),
    nan_policy: str = "error",
    sep: str | None = None,
) -> PCAMonitor:
    """Fit a :class:`PCAMonitor` on a CSV/Parquet file larger than memory.

    One pass over the file in batches (:func:`iter_table_batches`), the
    moments merged with :func:`merge_moments`, then
    :meth:`PCAMonitor.fit_moments`. Memory is bounded by one batch plus an
    ``m × m`` matrix; the model equals ``PCAMonitor().fit(read_table(path).data)``
    to rounding (1e-10).

    Parameters
    ----------
    path : str or Path
        ``.csv`` or ``.parquet`` training data.
    monitor : PCAMonitor, optional
        Unfitted monitor with the wanted parameters (not ``n_components="press"``,
        which needs the data).
    batch_rows : int
        Rows per batch (default 32768).
    time_column, exclude, nan_policy, sep
        See :func:`iter_table_batches`.

    Returns
    -------
    PCAMonitor
        Fitted; ``n_samples_`` is the number of rows used.

    Raises
    ------
    DataError
        Unreadable file, bad cells (named by column and row), constant variables,
        the PRESS rule.
    """
    names: list[str] | None = None
    total = Moments(0, np.zeros(0), np.zeros((0, 0)))
    for batch_names, values in iter_table_batches(
        path,
        batch_rows=batch_rows,
        time_column=time_column,
        exclude=exclude,
        nan_policy=nan_policy,
        sep=sep,
    ):
        names = batch_names
        total = merge_moments(total, batch_moments(values))
    monitor = PCAMonitor() if monitor is None else monitor
    return monitor.fit_moments(total.mean, total.scatter, total.n, feature_names=names)
