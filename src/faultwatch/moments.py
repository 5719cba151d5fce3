"""Fitting on data larger than memory: mergeable moments and batched table reading.

:func:`batch_moments` and :func:`merge_moments` compute and merge means and
scatter matrices pairwise (Chan, Golub & LeVeque 1979), so a model can be fitted
from batches (:func:`fit_from_batches`) or from a CSV/Parquet file read in one
pass in constant memory (:func:`fit_table_out_of_core`, via
:func:`iter_table_batches`), ending in :meth:`PCAMonitor.fit_moments`. The merge
is associative, so the same moments can be tree-reduced across processes.

May import: NumPy, pandas, pyarrow, :mod:`faultwatch.io` (table conventions) and
:mod:`faultwatch.monitor`.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ._validation import check_array
from .exceptions import DataError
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


def _numeric_block(
    frame: pd.DataFrame, variables: Sequence[str], source: str, first_row: int
) -> np.ndarray:
    """Variables of a chunk as float64, naming the first bad cell (absolute row)."""
    columns = []
    for name in variables:
        series = frame[name]
        if pd.api.types.is_bool_dtype(series):
            values = series.to_numpy(dtype=np.float64)
        elif pd.api.types.is_numeric_dtype(series):
            values = series.to_numpy(dtype=np.float64, na_value=np.nan)
        else:
            numbers = pd.to_numeric(series, errors="coerce")
            bad = (numbers.isna() & series.notna()).to_numpy()
            if bad.any():
                row = int(np.flatnonzero(bad)[0])
                raise DataError(
                    f"{source}: column '{name}' holds non-numeric text at row "
                    f"{first_row + row}: {series.iloc[row]!r}. Fix the export."
                )
            values = numbers.to_numpy(dtype=np.float64, na_value=np.nan)
        columns.append(values)
    return np.column_stack(columns) if columns else np.empty((len(frame), 0))


def table_columns(
    path: str | Path,
    *,
    time_column: str | None = "auto",
    exclude: Sequence[str] = (),
) -> tuple[str | None, list[str]]:
    """The time column and the variable columns of a CSV/Parquet file's header.

    Reads only the header (CSV) or the schema (Parquet).

    Parameters
    ----------
    path : str or Path
    time_column : str or None
        ``"auto"`` takes a column named ``time``/``timestamp``; ``None``/``"none"``
        means no time column.
    exclude : sequence of str
        Columns to leave out; each must exist.

    Returns
    -------
    time_name : str or None
    variables : list of str
    """
    from .io import TIME_COLUMN_CANDIDATES

    path = Path(path)
    source = str(path)
    if not path.exists():
        raise DataError(f"{path}: no such file.")
    if path.stat().st_size == 0:
        raise DataError(f"{path}: the file is empty.")
    suffix = path.suffix.lower()
    if suffix == ".parquet":
        import pyarrow.parquet as pq

        try:
            all_columns = [str(c) for c in pq.read_schema(path).names]
        except Exception as exc:  # pyarrow raises its own error types
            raise DataError(f"{path}: cannot be read as Parquet ({exc}).") from None
    elif suffix in (".csv", ".txt"):
        try:
            header = pd.read_csv(path, nrows=0)
        except pd.errors.EmptyDataError:
            raise DataError(f"{path}: the file is empty.") from None
        all_columns = [str(c).strip() for c in header.columns]
    else:
        raise DataError(f"{path}: unknown file type {suffix!r}; use .csv or .parquet.")
    missing = [c for c in exclude if c not in all_columns]
    if missing:
        raise DataError(f"{source}: cannot exclude {missing}: no such column(s).")
    time_name: str | None = None
    if time_column == "auto":
        time_name = next(
            (c for c in all_columns if c.lower() in TIME_COLUMN_CANDIDATES), None
        )
    elif time_column is not None and time_column.lower() != "none":
        if time_column not in all_columns:
            raise DataError(
                f"Time column {time_column!r} not found; the columns are {all_columns}."
            )
        time_name = time_column
    variables = [c for c in all_columns if c != time_name and c not in exclude]
    if not variables:
        raise DataError(f"{source}: no variable columns left to fit.")
    return time_name, variables


def iter_table_batches(
    path: str | Path,
    *,
    batch_rows: int = 32768,
    time_column: str | None = "auto",
    exclude: Sequence[str] = (),
    nan_policy: str = "error",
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
        ``time``/``timestamp``; the time column is checked not to go backwards
        (also across batches).
    exclude : sequence of str
        Columns to leave out.
    nan_policy : {"error", "drop"}
        Missing values stop with an error naming the cell, or their rows are
        dropped. (Forward filling is not offered out of core.)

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
    time_name, variables = table_columns(path, time_column=time_column, exclude=exclude)
    suffix = path.suffix.lower()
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
                with pd.read_csv(path, chunksize=batch_rows) as reader:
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


def _validated_batches(
    frames: Iterator[pd.DataFrame],
    variables: list[str],
    time_name: str | None,
    source: str,
    nan_policy: str,
) -> Iterator[tuple[list[str], np.ndarray]]:
    first_row = 0
    last_time: float | None = None
    any_rows = False
    for frame in frames:
        n = len(frame)
        if n == 0:
            continue
        values = _numeric_block(frame, variables, source, first_row)
        if np.isinf(values).any():
            rows, cols = np.nonzero(np.isinf(values))
            raise DataError(
                f"{source}: column '{variables[cols[0]]}' holds inf at row "
                f"{first_row + rows[0]}."
            )
        nan = np.isnan(values)
        if time_name is not None:
            time = frame[time_name]
            if pd.api.types.is_numeric_dtype(time):
                stamps = time.to_numpy(dtype=np.float64, na_value=np.nan)
            else:
                parsed = pd.to_datetime(time, errors="coerce")
                stamps = parsed.to_numpy().astype("datetime64[ns]").astype(np.float64)
                stamps[parsed.isna().to_numpy()] = np.nan
            if np.isnan(stamps).any():
                row = int(np.flatnonzero(np.isnan(stamps))[0])
                raise DataError(
                    f"{source}: time column '{time_name}' is missing or not a time "
                    f"at row {first_row + row}."
                )
            joined = stamps if last_time is None else np.concatenate([[last_time], stamps])
            back = np.flatnonzero(np.diff(joined) < 0)
            if back.size:
                row = first_row + int(back[0]) + (0 if last_time is not None else 1)
                raise DataError(
                    f"{source}: time goes backwards at row {row}. Sort the data by "
                    "time or fix the export."
                )
            last_time = float(stamps[-1])
        if nan.any():
            if nan_policy == "error":
                rows, cols = np.nonzero(nan)
                raise DataError(
                    f"{source}: missing value in column '{variables[cols[0]]}' at row "
                    f"{first_row + rows[0]}. Choose nan_policy='drop' to drop such rows."
                )
            values = values[~nan.any(axis=1)]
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
    time_column, exclude, nan_policy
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
    for names, values in iter_table_batches(
        path,
        batch_rows=batch_rows,
        time_column=time_column,
        exclude=exclude,
        nan_policy=nan_policy,
    ):
        total = merge_moments(total, batch_moments(values))
    monitor = PCAMonitor() if monitor is None else monitor
    return monitor.fit_moments(total.mean, total.scatter, total.n, feature_names=names)
