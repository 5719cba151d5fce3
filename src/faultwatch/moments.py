"""Fitting on data larger than memory: mergeable moments and batched table reading.

:func:`batch_moments` and :func:`merge_moments` compute and merge means and
scatter matrices pairwise (Chan, Golub & LeVeque 1979), so a model can be fitted
from batches (:func:`fit_from_batches`) or from a CSV/Parquet file read in one
pass in constant memory (:func:`fit_table_out_of_core`, via
:func:`iter_table_batches`), ending in :meth:`PCAMonitor.fit_moments`. The merge
is associative, so the same moments can be tree-reduced across processes.

May import: NumPy, pandas, pyarrow, :mod:`faultwatch.io` (the column resolution
and the cell checks every table reader shares) and :mod:`faultwatch.monitor`.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ._validation import check_array
from .exceptions import DataError
from .io import TimeMark, check_block, csv_separator, resolve_columns, table_header
from .monitor import PCAMonitor

__all__ = [
    "Moments",
    "batch_moments",
    "fit_from_batches",
    "fit_table_out_of_core",
    "iter_table_batches",
    "merge_moments",
    "table_columns",
]


# ---------------------------------------------------------------------------
# moments: mean and scatter, merged pairwise
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Moments:
    """Count, mean and scatter matrix of a set of rows.

    Attributes
    ----------
    n : int
        Number of rows.
    mean : ndarray of shape (m,)
    scatter : ndarray of shape (m, m)
        ``Σ (x - mean)(x - mean)ᵀ`` (the covariance times ``n - 1``).
    """

    n: int
    mean: np.ndarray
    scatter: np.ndarray


def batch_moments(X: object) -> Moments:
    """Moments of one batch of rows (two-pass: mean, then centred scatter).

    Parameters
    ----------
    X : array-like of shape (n, m)
        Finite values, at least one row.

    Returns
    -------
    Moments
    """
    array = check_array(X, name="batch")
    mean = array.mean(axis=0)
    centered = array - mean
    return Moments(array.shape[0], mean, centered.T @ centered)


def merge_moments(a: Moments, b: Moments) -> Moments:
    """Merge the moments of two disjoint sets of rows (Chan et al.).

    ``mean = mean_a + δ n_b / n`` and
    ``scatter = S_a + S_b + δ δᵀ n_a n_b / n`` with ``δ = mean_b - mean_a``:
    exact in exact arithmetic and numerically stable (no large sums of squares
    are subtracted), so a tree or a left fold of batches gives the in-memory
    result to rounding.

    Parameters
    ----------
    a, b : Moments
        Moments of the two sets (either may have ``n = 0``).

    Returns
    -------
    Moments

    References
    ----------
    T. F. Chan, G. H. Golub and R. J. LeVeque, "Updating formulae and a pairwise
    algorithm for computing sample variances", Stanford CS report STAN-CS-79-773,
    1979.
    """
    if a.n == 0:
        return b
    if b.n == 0:
        return a
    if a.mean.shape != b.mean.shape:
        raise DataError(
            f"Cannot merge moments of {a.mean.size} and {b.mean.size} variables."
        )
    n = a.n + b.n
    delta = b.mean - a.mean
    mean = a.mean + delta * (b.n / n)
    scatter = a.scatter + b.scatter + np.outer(delta, delta) * (a.n * b.n / n)
    return Moments(n, mean, scatter)


def fit_from_batches(
    batches: Iterable[object],
    *,
    feature_names: Sequence[str] | None = None,
    monitor: PCAMonitor | None = None,
) -> PCAMonitor:
    """Fit a :class:`PCAMonitor` from an iterable of row batches, in one pass.

    Parameters
    ----------
    batches : iterable of array-like or DataFrame, each of shape (n_i, m)
        The training rows, in any number of batches. DataFrames give the
        variable names (and must all have the same columns).
    feature_names : sequence of str, optional
        Variable names (default: the first DataFrame's columns, or ``x0..``).
    monitor : PCAMonitor, optional
        An unfitted monitor carrying the parameters (default ``PCAMonitor()``).

    Returns
    -------
    PCAMonitor
        Fitted with :meth:`PCAMonitor.fit_moments`; equal to ``fit`` on the
        concatenated rows to rounding.

    Raises
    ------
    DataError
        No rows, batches with different variables, NaN/inf.
    """
    total = Moments(0, np.zeros(0), np.zeros((0, 0)))
    names = None if feature_names is None else [str(v) for v in feature_names]
    for i, batch in enumerate(batches):
        if isinstance(batch, pd.DataFrame):
            columns = [str(c) for c in batch.columns]
            if names is None:
                names = columns
            elif columns != names:
                raise DataError(
                    f"Batch {i} has variables {columns}; the first batch had {names}."
                )
            batch = batch.to_numpy(dtype=np.float64)
        if np.shape(batch)[0] == 0:
            continue
        part = batch_moments(batch)
        if total.n and part.mean.size != total.mean.size:
            raise DataError(
                f"Batch {i} has {part.mean.size} variables; the first had "
                f"{total.mean.size}."
            )
        total = merge_moments(total, part)
    if total.n == 0:
        raise DataError("No training rows: every batch was empty.")
    monitor = PCAMonitor() if monitor is None else monitor
    return monitor.fit_moments(total.mean, total.scatter, total.n, feature_names=names)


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
) -> Iterator[tuple[list[str], np.ndarray]]:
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
        values = check.values if check.complete.all() else check.values[check.complete]
        first_row += n
        if values.shape[0]:
            any_rows = True
            yield variables, values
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
