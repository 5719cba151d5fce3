"""Fitting on data larger than memory: mergeable moments and batched table reading.

:func:`batch_moments` and :func:`merge_moments` compute and merge means and
scatter matrices pairwise (Chan, Golub & LeVeque 1979), so a model can be fitted
from batches (:func:`fit_from_batches`) or from a CSV/Parquet file read in one
pass in constant memory (:func:`fit_table_out_of_core`, via
:func:`iter_table_batches`), ending in :meth:`PCAMonitor.fit_moments`. The merge
is associative, so the same moments can be tree-reduced across processes.

The dynamic detectors need moments of lagged vectors too: :class:`RunMoments`
holds the moments of the rows and of the windows of consecutive rows that dynamic
PCA (the lag vectors of eq. 3.1) and CVA (the stacked past and future vectors)
are fitted on, accumulated run by run with :class:`RunMomentsAccumulator` (a
window never spans two runs, and a run may arrive in batches), merged with
:func:`merge_run_moments` and turned into a fitted detector by
:func:`fit_from_moments`. :mod:`faultwatch.dask` computes them per partition and
tree-reduces them.

The detectors whose limits are cross-validated need the moments of each fold's
training data: :func:`cva_fold_moments` (calibrated CVA) and
:func:`drift_fold_moments` (drift-aware, with :class:`DriftMoments` and
:func:`fit_drift_core`) compute, in one pass over a run, the moments of the run
and of its part of every fold, kept in pieces between the fold cuts so that each
fold's moments are merges, never differences.

May import: NumPy, pandas, pyarrow, :mod:`faultwatch.io` (the column resolution
and the cell checks every table reader shares), :mod:`faultwatch.monitor`,
:mod:`faultwatch.dynamic`, :mod:`faultwatch.cva`, :mod:`faultwatch.drift` and
:mod:`faultwatch.stats`.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ._validation import check_array
from .exceptions import DataError
from .io import TimeMark, check_block, csv_separator, resolve_columns, table_header
from .monitor import PCAMonitor

__all__ = [
    "MOMENT_KINDS",
    "DriftMoments",
    "Moments",
    "RunMoments",
    "RunMomentsAccumulator",
    "StackedMoments",
    "batch_moments",
    "batch_stacked_moments",
    "cva_fold_moments",
    "drift_fold_moments",
    "empty_drift_moments",
    "fit_drift_core",
    "fit_from_batches",
    "fit_from_moments",
    "fit_table_out_of_core",
    "iter_table_batches",
    "iter_timed_batches",
    "merge_drift_moments",
    "merge_moments",
    "merge_run_moments",
    "merge_stacked_moments",
    "moments_plan",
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


# ---------------------------------------------------------------------------
# moments of runs for the static and the dynamic detectors
# ---------------------------------------------------------------------------

#: What :class:`RunMoments` accumulates besides the rows: nothing (PCA), the lag
#: vectors ``[x(t), x(t-1), ..., x(t-L)]`` of dynamic PCA (eq. 3.1, variable
#: order), or the stacked past/future vectors ``[x(t-1) .. x(t-h), x(t) ..
#: x(t+h_f-1)]`` of CVA (time-major, raw: the autoscaling is applied at the end).
MOMENT_KINDS = ("rows", "lags", "pairs")


def _empty_moments() -> Moments:
    return Moments(0, np.zeros(0), np.zeros((0, 0)))


@dataclass(frozen=True)
class RunMoments:
    """Mergeable moments of training runs, for :func:`fit_from_moments`.

    Attributes
    ----------
    kind : {"rows", "lags", "pairs"}
        See :data:`MOMENT_KINDS`.
    past, future : int
        Window: ``past`` lags (``"lags"``) or the past and future horizons of
        CVA (``"pairs"``); 0 for ``"rows"``.
    rows : Moments
        Moments of every row.
    windows : Moments
        Moments of the window vectors inside the runs (``n = 0`` for ``"rows"``).
    n_runs : int
        Runs merged.
    names : tuple of str
        Variable names.
    """

    kind: str
    past: int
    future: int
    rows: Moments
    windows: Moments
    n_runs: int
    names: tuple[str, ...]


def _window_vectors(block: np.ndarray, kind: str, past: int, future: int) -> np.ndarray:
    """The window vectors of ``block`` that lie completely inside it."""
    from .cva import _hankel
    from .dynamic import lag_matrix

    if kind == "lags":
        return lag_matrix(block, past)
    P, F = _hankel(block, past, future)
    return np.hstack([P, F])


class RunMomentsAccumulator:
    """Moments of one run that arrives in consecutive batches of rows.

    The window vectors are formed across batch boundaries (the last
    ``width - 1`` rows are carried), never across runs: one accumulator per
    run. The result equals :func:`batch_moments` of the run's rows and of its
    window vectors, to rounding.

    Parameters
    ----------
    kind : {"rows", "lags", "pairs"}
    names : sequence of str
        Variable names.
    past, future : int
        Lags (``"lags"``) or CVA horizons (``"pairs"``).

    Examples
    --------
    >>> import numpy as np
    >>> X = np.random.default_rng(0).normal(size=(50, 2))
    >>> acc = RunMomentsAccumulator("lags", ["a", "b"], past=1)
    >>> acc.update(X[:20]); acc.update(X[20:])
    >>> whole = batch_moments(np.hstack([X[1:, :1], X[:-1, :1], X[1:, 1:], X[:-1, 1:]]))
    >>> bool(np.allclose(acc.finish().windows.scatter, whole.scatter))
    True
    """

    def __init__(
        self, kind: str, names: Sequence[str], *, past: int = 0, future: int = 0
    ) -> None:
        if kind not in MOMENT_KINDS:
            raise DataError(f"kind must be one of {MOMENT_KINDS}; got {kind!r}.")
        self.kind = kind
        self.names = tuple(str(v) for v in names)
        self.past = int(past)
        self.future = int(future)
        self.width = {"rows": 1, "lags": self.past + 1, "pairs": past + future}[kind]
        self._rows = _empty_moments()
        self._windows = _empty_moments()
        self._tail = np.empty((0, len(self.names)))

    def update(self, X: object) -> None:
        """Add the next rows of the run (array of shape (n, m), finite)."""
        array = check_array(X, name="batch", min_samples=0)
        if array.shape[1] != len(self.names):
            raise DataError(
                f"A batch has {array.shape[1]} variables; expected {len(self.names)}."
            )
        if array.shape[0] == 0:
            return
        self._rows = merge_moments(self._rows, batch_moments(array))
        if self.kind == "rows":
            return
        block = np.vstack([self._tail, array]) if self._tail.size else array
        if block.shape[0] >= self.width:
            vectors = _window_vectors(block, self.kind, self.past, self.future)
            self._windows = merge_moments(self._windows, batch_moments(vectors))
        keep = self.width - 1
        self._tail = block[block.shape[0] - keep :].copy() if keep else self._tail

    def finish(self) -> RunMoments:
        """The moments of the run so far."""
        return RunMoments(
            self.kind,
            self.past,
            self.future,
            self._rows,
            self._windows,
            1 if self._rows.n else 0,
            self.names,
        )


def merge_run_moments(a: RunMoments, b: RunMoments) -> RunMoments:
    """Merge the moments of two disjoint sets of runs (associative).

    Raises
    ------
    DataError
        Moments of different kinds, windows or variables.
    """
    if a.n_runs == 0:
        return b
    if b.n_runs == 0:
        return a
    if (a.kind, a.past, a.future) != (b.kind, b.past, b.future):
        raise DataError(
            f"Cannot merge moments of kind {a.kind!r} ({a.past}, {a.future}) with "
            f"{b.kind!r} ({b.past}, {b.future})."
        )
    if a.names != b.names:
        raise DataError(
            f"Partitions have different variables: {list(b.names)} and {list(a.names)}."
        )
    return RunMoments(
        a.kind,
        a.past,
        a.future,
        merge_moments(a.rows, b.rows),
        merge_moments(a.windows, b.windows),
        a.n_runs + b.n_runs,
        a.names,
    )


def moments_plan(detector: object) -> tuple[str, int, int]:
    """Which moments fit ``detector`` (unfitted): ``(kind, past, future)``.

    Parameters
    ----------
    detector : PCAMonitor, DynamicPCAMonitor or CVAMonitor
        With an explicit number of lags (the Ku et al. rule needs the data).

    Raises
    ------
    DataError
        Another detector (its fit needs the data itself), or ``lags="ku"``.
    """
    method = getattr(detector, "method", None)
    if method == "pca":
        return "rows", 0, 0
    if method not in ("dpca", "cva"):
        raise DataError(
            f"--method {method} cannot be fitted from merged moments (its fit needs "
            "the data in one place); choose pca, dpca or cva, or fit one model per "
            "asset with 'faultwatch fleet fit'."
        )
    lags = detector.lags  # type: ignore[attr-defined]
    if isinstance(lags, bool) or not isinstance(lags, int | np.integer):
        raise DataError(
            f"lags={lags!r} chooses the lags from the data in one place; give an "
            "explicit number to fit from moments (e.g. --param lags=2)."
        )
    lags = int(lags)
    if method == "dpca":
        if lags < 0:
            raise DataError(f"lags must be a non-negative integer; got {lags}.")
        return "lags", lags, 0
    if lags < 1:
        raise DataError(f"lags must be at least 1 for CVA; got {lags}.")
    future = detector.future_lags  # type: ignore[attr-defined]
    future = lags if future is None else int(future)
    if future < 1:
        raise DataError(f"future_lags must be at least 1; got {future}.")
    return "pairs", lags, future


def fit_from_moments(detector: Any, moments: RunMoments) -> Any:
    """Fit an unfitted PCA, dynamic PCA or CVA detector from merged moments.

    The model equals the detector's ``fit`` on the list of runs the moments were
    accumulated from, to rounding (``tests/test_dask.py`` checks 1e-10): PCA
    through :meth:`PCAMonitor.fit_moments`; dynamic PCA as PCA of the lag
    vectors; CVA from the covariances of the autoscaled past/future vectors
    (the output matrix ``C`` by the normal equations, which equal the least
    squares of the in-memory fit since the states are white).

    Parameters
    ----------
    detector : PCAMonitor, DynamicPCAMonitor or CVAMonitor
        Unfitted, carrying the parameters; :func:`moments_plan` must give the
        kind of ``moments``.
    moments : RunMoments

    Returns
    -------
    The fitted detector.

    Raises
    ------
    DataError
        No rows, too few windows, constant variables, bad parameters.
    """
    plan = moments_plan(detector)
    if plan != (moments.kind, moments.past, moments.future):
        raise DataError(
            f"The moments ({moments.kind}, {moments.past}, {moments.future}) do not "
            f"fit this detector, which needs {plan}."
        )
    if moments.rows.n == 0:
        raise DataError("No training rows: every partition was empty.")
    names = list(moments.names)
    if moments.kind == "rows":
        rows = moments.rows
        return detector.fit_moments(
            rows.mean, rows.scatter, rows.n, feature_names=names
        )
    if moments.kind == "lags":
        return _fit_dynamic_pca(detector, moments, names)
    return _fit_cva(detector, moments, names)


def _fit_dynamic_pca(detector: Any, moments: RunMoments, names: list[str]) -> Any:
    from .dynamic import lag_names

    lags = moments.past
    windows = moments.windows
    if windows.n == 0:
        raise DataError(f"No run is longer than the {lags} lag(s).")
    pca = PCAMonitor(
        n_components=detector.n_components,
        cpv_target=detector.cpv_target,
        confidence=detector.confidence,
        q_limit_method=detector.q_limit_method,
        alarm_rule=detector.alarm_rule,
    )
    pca.fit_moments(
        windows.mean, windows.scatter, windows.n, feature_names=lag_names(names, lags)
    )
    detector.lag_selection_ = None
    detector.lags_ = lags
    detector.pca_ = pca
    detector.feature_names_in_ = list(names)
    detector.n_features_in_ = len(names)
    return detector


def _fit_cva(detector: Any, moments: RunMoments, names: list[str]) -> Any:
    from .cva import _CVA_RULES, CVA_ALARM_RULES, _inverse_sqrt
    from .stats import spe_limit, t2_limit

    if detector.alarm_rule not in _CVA_RULES:
        raise DataError(
            f"Unknown alarm rule {detector.alarm_rule!r}; expected one of "
            f"{CVA_ALARM_RULES}."
        )
    rows, windows = moments.rows, moments.windows
    past, future = moments.past, moments.future
    m = rows.mean.size
    mean = rows.mean
    scale = (
        np.sqrt(np.maximum(np.diag(rows.scatter), 0.0) / (rows.n - 1))
        if rows.n > 1
        else np.zeros(m)
    )
    constant = scale <= 1e-12 * np.maximum(1.0, np.abs(mean))
    if constant.any():
        bad = [names[i] for i in np.flatnonzero(constant)]
        raise DataError(
            f"Variable(s) {bad} are constant in the training data, so they cannot "
            "be autoscaled. Remove them."
        )
    n_pairs = windows.n
    dim = past * m
    if n_pairs <= dim + 1:
        raise DataError(
            f"CVA with {past} past lag(s) of {m} variables needs more than "
            f"{dim + 1} past/future pairs; the data give {n_pairs}. Use more "
            "data or fewer lags."
        )
    # Σ over pairs of (w - μ)(w - μ)ᵀ about the rows' mean, then autoscaled
    tiled_mean = np.tile(mean, past + future)
    tiled_scale = np.tile(scale, past + future)
    offset = windows.mean - tiled_mean
    products = windows.scatter + np.outer(offset, offset) * n_pairs
    covariance = products / np.outer(tiled_scale, tiled_scale) / (n_pairs - 1)
    s_pp = covariance[:dim, :dim]
    s_ff = covariance[dim:, dim:]
    s_fp = covariance[dim:, :dim]
    w_p = _inverse_sqrt(s_pp)
    w_f = _inverse_sqrt(s_ff)
    _, correlations, vt = np.linalg.svd(w_f @ s_fp @ w_p)
    v = vt.T
    k = detector._choose_states(correlations, dim)
    J = v[:, :k].T @ w_p
    L = v[:, k:].T @ w_p
    gram = J @ s_pp @ J.T  # covariance of the states
    cross = J @ s_fp[:m].T  # states x current sample
    C = np.linalg.solve(gram, cross)
    errors = s_ff[:m, :m] - cross.T @ C
    error_eigenvalues = np.linalg.eigvalsh((errors + errors.T) / 2)
    detector.mean_ = mean
    detector.scale_ = scale
    detector.lag_selection_ = None
    detector.lags_ = past
    detector.future_lags_ = future
    detector.n_states_ = k
    detector.canonical_correlations_ = correlations
    detector.state_matrix_ = J
    detector.residual_matrix_ = L
    detector.output_matrix_ = C
    detector.n_samples_ = int(rows.n)
    detector.n_pairs_ = int(n_pairs)
    detector.n_features_in_ = m
    detector.feature_names_in_ = list(names)
    detector.t2_states_limit_ = t2_limit(k, n_pairs, detector.confidence)
    detector.t2_residual_limit_ = t2_limit(dim - k, n_pairs, detector.confidence)
    detector.q_limit_ = spe_limit(error_eigenvalues[::-1], detector.confidence)
    return detector


# ---------------------------------------------------------------------------
# moments of the cross-validation folds (calibrated CVA, drift-aware)
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class StackedMoments:
    """Moments of ``g`` independent groups of ``w`` columns, kept apart.

    Attributes
    ----------
    n : int
        Number of rows (vectors).
    mean : ndarray of shape (g, w)
    scatter : ndarray of shape (g, w, w)
        The scatter matrix of each group (no cross-group terms).
    """

    n: int
    mean: np.ndarray
    scatter: np.ndarray


def batch_stacked_moments(V: np.ndarray) -> StackedMoments:
    """:class:`StackedMoments` of an array of shape (n, g, w), n >= 1."""
    mean = V.mean(axis=0)
    centered = V - mean
    return StackedMoments(
        V.shape[0], mean, np.einsum("ngi,ngj->gij", centered, centered)
    )


def merge_stacked_moments(a: StackedMoments, b: StackedMoments) -> StackedMoments:
    """Chan et al. merge (:func:`merge_moments`) of every group at once."""
    if a.n == 0:
        return b
    if b.n == 0:
        return a
    n = a.n + b.n
    delta = b.mean - a.mean
    mean = a.mean + delta * (b.n / n)
    outer = delta[:, :, None] * delta[:, None, :]
    return StackedMoments(n, mean, a.scatter + b.scatter + outer * (a.n * b.n / n))


def _empty_stacked() -> StackedMoments:
    return StackedMoments(0, np.zeros((0, 0)), np.zeros((0, 0, 0)))


class _Pieces:
    """Moments of the windows of one run (``width`` consecutive rows each),
    kept in pieces: a window starting at row ``τ`` belongs to the piece between
    the cut points around ``τ``. The run arrives in consecutive batches."""

    def __init__(
        self,
        width: int,
        cuts: Iterable[int],
        vectors: Any,
        stacked: bool = False,
    ) -> None:
        self.width = int(width)
        self.cuts = np.array(sorted({int(c) for c in cuts if c > 0}), dtype=np.int64)
        self.vectors = vectors
        self.batch = batch_stacked_moments if stacked else batch_moments
        self.merge = merge_stacked_moments if stacked else merge_moments
        empty = _empty_stacked() if stacked else _empty_moments()
        self.empty = empty
        self.moments = [empty] * (self.cuts.size + 1)
        self.tail: np.ndarray | None = None
        self.seen = 0

    def update(self, array: np.ndarray) -> None:
        carried = 0 if self.tail is None else self.tail.shape[0]
        block = array if not carried else np.vstack([self.tail, array])
        first = self.seen - carried  # the run's row of block[0]
        self.seen += array.shape[0]
        if block.shape[0] >= self.width:
            V = self.vectors(block)
            piece = np.searchsorted(self.cuts, first + np.arange(V.shape[0]), "right")
            bounds = [0, *(np.flatnonzero(np.diff(piece)) + 1).tolist(), V.shape[0]]
            for lo, hi in itertools.pairwise(bounds):
                j = int(piece[lo])
                self.moments[j] = self.merge(self.moments[j], self.batch(V[lo:hi]))
        keep = self.width - 1
        if keep:
            self.tail = block[max(0, block.shape[0] - keep) :].copy()

    def select(self, allowed: Sequence[tuple[int, int]]) -> Any:
        """Merged moments of the windows starting inside the ``allowed``
        half-open ranges (their bounds must be cut points, 0 or past the end)."""
        starts = [0, *self.cuts.tolist()]
        total = self.empty
        for start, moments in zip(starts, self.moments, strict=True):
            if moments.n and any(lo <= start < hi for lo, hi in allowed):
                total = self.merge(total, moments)
        return total


def _rows_of(block: np.ndarray) -> np.ndarray:
    return block


def _lag_stack(block: np.ndarray, lags: int) -> np.ndarray:
    """``(n - lags, m, lags + 1)``: entry ``[i, j, d] = block[i + lags - d, j]``."""
    n = block.shape[0]
    return np.stack([block[lags - d : n - d] for d in range(lags + 1)], axis=2)


def _feed(batches: Iterable[np.ndarray], n: int, accumulators: list[_Pieces]) -> None:
    count = 0
    for batch in batches:
        array = np.asarray(batch, dtype=np.float64)
        if array.shape[0] == 0:
            continue
        for accumulator in accumulators:
            accumulator.update(array)
        count += array.shape[0]
    if count != n:
        raise DataError(
            f"the run has {count} rows, but {n} were counted before (did the data "
            "change while it was read?)."
        )


def cva_fold_moments(
    batches: Iterable[np.ndarray],
    names: Sequence[str],
    n: int,
    past: int,
    future: int,
    folds: int,
    gap: int,
) -> tuple[RunMoments, list[RunMoments]]:
    """One run's share of the cross-validation of a calibrated CVA model.

    :class:`faultwatch.cva.CalibratedCVAMonitor` holds out block ``f`` of
    every run (``np.array_split`` of its rows into ``folds`` blocks) and fits
    fold ``f``'s model on the rest of every run, leaving out ``gap`` rows on each
    side of the block and no past/future pair across the cut. This computes, in
    one pass over the run, the moments of the whole run and of its part of each
    fold's training data: the windows are accumulated in pieces between the
    cuts, so every fold's moments are merges (no subtraction).

    Parameters
    ----------
    batches : iterable of ndarray of shape (n_i, m)
        The run's rows in order.
    names : sequence of str
    n : int
        The run's number of rows (checked).
    past, future : int
        CVA horizons.
    folds, gap : int
        Cross-validation blocks, and rows left out on each side of a block.

    Returns
    -------
    total : RunMoments
        Kind ``"pairs"``, of the whole run.
    training : list of RunMoments
        Per fold, the run's training part (the whole run when it is too short to
        have a block ``f``).
    """
    from .cva import _run_blocks

    width = past + future
    names = tuple(str(v) for v in names)
    blocks = _run_blocks(n, folds)
    row_cuts: set[int] = set()
    window_cuts: set[int] = set()
    for block in blocks:
        if block is None:
            continue
        a, b = max(0, block[0] - gap), min(n, block[1] + gap)
        row_cuts |= {a, b}
        window_cuts |= {a - width + 1, b}
    rows = _Pieces(1, row_cuts, _rows_of)
    windows = _Pieces(
        width, window_cuts, lambda z: _window_vectors(z, "pairs", past, future)
    )
    _feed(batches, n, [rows, windows])

    def run(row_ranges: list[tuple[int, int]], window_ranges: list) -> RunMoments:
        part = rows.select(row_ranges)
        return RunMoments(
            "pairs",
            past,
            future,
            part,
            windows.select(window_ranges),
            1 if part.n else 0,
            names,
        )

    total = run([(0, n)], [(0, n)])
    training = []
    for block in blocks:
        if block is None:
            training.append(total)
            continue
        a, b = max(0, block[0] - gap), min(n, block[1] + gap)
        training.append(run([(0, a), (b, n)], [(0, a - width + 1), (b, n)]))
    return total, training


@dataclass(frozen=True)
class DriftMoments:
    """Mergeable moments a drift-aware model is fitted from.

    Attributes
    ----------
    rows : Moments
        The training rows.
    ar : StackedMoments
        Per variable, ``[x_j(t), ..., x_j(t - order)]`` over the rows with a
        full autoregressive history inside their segment.
    windows : Moments
        The lag vectors ``[x_j(t), ..., x_j(t - order - window + 1)]`` of all
        variables (variable-major) over the rows whose smoothed residual is
        defined inside their segment.
    names : tuple of str
    """

    rows: Moments
    ar: StackedMoments
    windows: Moments
    names: tuple[str, ...]


def empty_drift_moments(names: Sequence[str]) -> DriftMoments:
    """Moments of no rows (the neutral element of :func:`merge_drift_moments`)."""
    return DriftMoments(
        _empty_moments(), _empty_stacked(), _empty_moments(), tuple(names)
    )


def merge_drift_moments(a: DriftMoments, b: DriftMoments) -> DriftMoments:
    """Merge the moments of two disjoint sets of segments (associative)."""
    if a.rows.n and b.rows.n and a.names != b.names:
        raise DataError(
            f"Partitions have different variables: {list(b.names)} and {list(a.names)}."
        )
    return DriftMoments(
        merge_moments(a.rows, b.rows),
        merge_stacked_moments(a.ar, b.ar),
        merge_moments(a.windows, b.windows),
        a.names if a.rows.n else b.names,
    )


def drift_fold_moments(
    batches: Iterable[np.ndarray],
    names: Sequence[str],
    n: int,
    order: int,
    window: int,
    pieces: Sequence[tuple[int, int]],
) -> tuple[DriftMoments, list[DriftMoments]]:
    """One run's share of the cross-validation of a drift-aware model.

    :class:`faultwatch.drift.DriftAwareMonitor` holds out contiguous pieces of
    the runs (``faultwatch.drift._fold_pieces``); the model of a piece of this
    run is fitted on every other run and on what remains of this one after
    leaving ``order + window`` rows out on each side of the piece (a remainder
    of ``order + window`` rows or fewer is dropped). One pass over the run gives
    the moments of the whole run and of that remainder for each piece.

    Parameters
    ----------
    batches : iterable of ndarray of shape (n_i, m)
    names : sequence of str
    n : int
        The run's number of rows (checked).
    order, window : int
        The model's autoregressive order and smoothing window.
    pieces : sequence of (lo, hi)
        The run's held-out pieces (rows ``lo:hi``).

    Returns
    -------
    total : DriftMoments
        The whole run.
    training : list of DriftMoments
        Per piece, the run's part of that piece's training data.
    """
    gap = order + window
    short = order + window  # a segment of this many rows or fewer is dropped
    widths = {"rows": 1, "ar": order + 1, "windows": order + window}
    specs = []
    cuts: dict[str, set[int]] = {k: set() for k in widths}
    for lo, hi in pieces:
        a, b = max(0, lo - gap), min(n, hi + gap)
        ranges = {}
        for key, width in widths.items():
            cuts[key] |= {a - width + 1, b}
            ranges[key] = ([(0, a - width + 1)] if a > short else []) + (
                [(b, n)] if n - b > short else []
            )
        specs.append(ranges)
    lags = order + window - 1
    accumulators = {
        "rows": _Pieces(1, cuts["rows"], _rows_of),
        "ar": _Pieces(
            order + 1, cuts["ar"], lambda z: _lag_stack(z, order), stacked=True
        ),
        "windows": _Pieces(
            order + window,
            cuts["windows"],
            lambda z: _lag_stack(z, lags).reshape(z.shape[0] - lags, -1),
        ),
    }
    _feed(batches, n, list(accumulators.values()))
    names = tuple(str(v) for v in names)

    def part(ranges: dict[str, list[tuple[int, int]]]) -> DriftMoments:
        rows, ar, windows = (accumulators[k].select(ranges[k]) for k in widths)
        return DriftMoments(rows, ar, windows, names)

    total = part({k: [(0, n)] for k in widths})
    return total, [part(ranges) for ranges in specs]


def fit_drift_core(moments: DriftMoments, order: int, window: int, ridge: float) -> Any:
    """The fitted core of a drift-aware model (scaling, autoregressions,
    covariances) from :class:`DriftMoments`; equals the in-memory fit on the
    same segments to rounding. Raises DataError as the in-memory fit does."""
    from .drift import _core_from_moments

    return _core_from_moments(
        moments.rows,
        moments.ar,
        moments.windows,
        order,
        window,
        ridge,
        list(moments.names),
    )
