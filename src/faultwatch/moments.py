"""Fitting on data larger than memory: mergeable moments.

:func:`batch_moments` and :func:`merge_moments` compute and merge means and
scatter matrices pairwise (Chan, Golub & LeVeque 1979), so a model can be fitted
from batches (:func:`faultwatch.monitor.fit_from_batches`) or from a CSV/Parquet
file read in one pass in constant memory
(:func:`faultwatch.io.batches.fit_table_out_of_core`, via
:func:`faultwatch.io.batches.iter_table_batches`), ending in
:meth:`~faultwatch.monitor.PCAMonitor.fit_moments`. The merge is associative, so
the same moments can be tree-reduced across processes.

The dynamic detectors need moments of lagged vectors too: :class:`RunMoments`
holds the moments of the rows and of the windows of consecutive rows (the lag
vectors of dynamic PCA, eq. 3.1, or the stacked past and future vectors of CVA:
:func:`lag_vectors`, :func:`hankel_stacks`), accumulated run by run with
:class:`RunMomentsAccumulator` (a window never spans two runs, and a run may
arrive in batches) and merged with :func:`merge_run_moments`. A detector states
which moments it is fitted from (``Detector.moments_plan()``) and fits itself
from their merge (``Detector.fit_run_moments``); :mod:`faultwatch.dask`
computes them per partition and tree-reduces them (:func:`tree_reduce`).

The detectors whose limits are cross-validated need the moments of each fold's
training data: :class:`WindowPieces` accumulates, in one pass over a run, the
moments of its windows in pieces between the fold cuts (:func:`feed_run`), so
that each fold's moments are merges, never differences; :class:`StackedMoments`
keeps per-variable groups apart. Such a detector writes its passes against a
:class:`RunSource` (runs that live apart; :class:`InMemoryRuns` holds them in
memory), with :func:`tree_levels` / :func:`tree_complement` for "every run but
this one" and :func:`row_ranges` for the held-out rows. Nothing here knows a
detector.

May import: NumPy, :mod:`faultwatch._validation`, :mod:`faultwatch.exceptions`.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from ._validation import check_array
from .exceptions import DataError

__all__ = [
    "MOMENT_KINDS",
    "InMemoryRuns",
    "Moments",
    "RunMoments",
    "RunMomentsAccumulator",
    "RunSource",
    "StackedMoments",
    "WindowPieces",
    "batch_moments",
    "batch_stacked_moments",
    "empty_moments",
    "empty_stacked_moments",
    "feed_run",
    "hankel_stacks",
    "lag_stack",
    "lag_vectors",
    "merge_moments",
    "merge_run_moments",
    "merge_stacked_moments",
    "row_ranges",
    "run_moments",
    "tree_complement",
    "tree_levels",
    "tree_reduce",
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


# ---------------------------------------------------------------------------
# moments of runs for the static and the dynamic detectors
# ---------------------------------------------------------------------------

#: What :class:`RunMoments` accumulates besides the rows: nothing (PCA), the lag
#: vectors ``[x(t), x(t-1), ..., x(t-L)]`` of dynamic PCA (eq. 3.1, variable
#: order), or the stacked past/future vectors ``[x(t-1) .. x(t-h), x(t) ..
#: x(t+h_f-1)]`` of CVA (time-major, raw: the autoscaling is applied at the end).
MOMENT_KINDS = ("rows", "lags", "pairs")


def empty_moments() -> Moments:
    """Moments of no rows (the neutral element of :func:`merge_moments`)."""
    return Moments(0, np.zeros(0), np.zeros((0, 0)))


@dataclass(frozen=True)
class RunMoments:
    """Mergeable moments of training runs, for ``Detector.fit_run_moments``.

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


def lag_stack(block: np.ndarray, lags: int) -> np.ndarray:
    """``(n - lags, m, lags + 1)``: entry ``[i, j, d] = block[i + lags - d, j]``."""
    n = block.shape[0]
    return np.stack([block[lags - d : n - d] for d in range(lags + 1)], axis=2)


def lag_vectors(block: np.ndarray, lags: int) -> np.ndarray:
    """The lag vectors ``[x_1(t), x_1(t-1), ..., x_1(t-L), x_2(t), ...]`` of
    every row of ``block`` with a full history (variable-major, thesis eq. 3.1).

    Parameters
    ----------
    block : ndarray of shape (n, m), n > lags
    lags : int

    Returns
    -------
    ndarray of shape (n - lags, m * (lags + 1))
    """
    stacked = lag_stack(block, lags)
    return stacked.reshape(stacked.shape[0], -1)


def hankel_stacks(
    Z: np.ndarray, past: int, future: int
) -> tuple[np.ndarray, np.ndarray]:
    """Past and future stacks (time-major) for every row with full past and future.

    Returns
    -------
    P : ndarray of shape (n - past - future + 1, past * m)
        ``[z(t-1), ..., z(t-past)]``.
    F : ndarray of shape (n - past - future + 1, future * m)
        ``[z(t), ..., z(t+future-1)]``.
    """
    n = Z.shape[0]
    rows = np.arange(past, n - future + 1)
    P = np.hstack([Z[rows - j] for j in range(1, past + 1)])
    F = np.hstack([Z[rows + j] for j in range(future)])
    return P, F


def _window_vectors(block: np.ndarray, kind: str, past: int, future: int) -> np.ndarray:
    """The window vectors of ``block`` that lie completely inside it."""
    if kind == "lags":
        return lag_vectors(block, past)
    P, F = hankel_stacks(block, past, future)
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
        self._rows = empty_moments()
        self._windows = empty_moments()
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


# ---------------------------------------------------------------------------
# moments of the cross-validation folds: windows kept in pieces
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


def empty_stacked_moments() -> StackedMoments:
    """Stacked moments of no rows (the neutral element of the merge)."""
    return StackedMoments(0, np.zeros((0, 0)), np.zeros((0, 0, 0)))


def _rows_of(block: np.ndarray) -> np.ndarray:
    return block


class WindowPieces:
    """Moments of the windows of one run (``width`` consecutive rows each),
    kept in pieces: a window starting at row ``τ`` belongs to the piece between
    the cut points around ``τ``. The run arrives in consecutive batches.

    A cross-validation fold's training data are then merges of pieces
    (:meth:`select`), never differences.

    Parameters
    ----------
    width : int
        Rows per window (1: the rows themselves).
    cuts : iterable of int
        Run rows where a new piece starts (those <= 0 are ignored).
    vectors : callable, optional
        ``vectors(block)``: the window vectors of a block of consecutive rows
        (one per window inside it, in order); default the rows themselves.
    stacked : bool
        The vectors have shape (n, g, w): keep :class:`StackedMoments`.
    """

    def __init__(
        self,
        width: int,
        cuts: Iterable[int],
        vectors: Any = None,
        stacked: bool = False,
    ) -> None:
        self.width = int(width)
        self.cuts = np.array(sorted({int(c) for c in cuts if c > 0}), dtype=np.int64)
        self.vectors = _rows_of if vectors is None else vectors
        self.batch = batch_stacked_moments if stacked else batch_moments
        self.merge = merge_stacked_moments if stacked else merge_moments
        empty = empty_stacked_moments() if stacked else empty_moments()
        self.empty = empty
        self.moments = [empty] * (self.cuts.size + 1)
        self.tail: np.ndarray | None = None
        self.seen = 0

    def update(self, array: np.ndarray) -> None:
        """Add the run's next rows."""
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


def feed_run(
    batches: Iterable[np.ndarray], n: int, accumulators: Sequence[WindowPieces]
) -> None:
    """Feed a run's batches to every accumulator; check it had ``n`` rows.

    Raises
    ------
    DataError
        The run did not have the ``n`` rows counted before.
    """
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


def row_ranges(
    batches: Iterable[np.ndarray], ranges: Sequence[tuple[int, int]]
) -> Iterator[np.ndarray]:
    """The rows ``lo:hi`` of each range of a run read in batches (ranges in
    increasing order of both ends); memory is about the largest range.

    Raises
    ------
    DataError
        The run ends before the last range.
    """
    pending = list(ranges)
    buffer: list[np.ndarray] = []
    start = end = 0  # run rows held in buffer: start:end
    for batch in batches:
        buffer.append(batch)
        end += batch.shape[0]
        while pending and pending[0][1] <= end:
            lo, hi = pending.pop(0)
            held = np.vstack(buffer) if len(buffer) > 1 else buffer[0]
            yield held[lo - start : hi - start]
            keep_from = pending[0][0] if pending else end
            keep_from = max(start, min(keep_from, end))
            buffer = [held[keep_from - start :]]
            start = keep_from
        if not pending:
            return
    if pending:
        raise DataError("the partition ended before its held-out rows.")


# ---------------------------------------------------------------------------
# merge trees and runs that live apart
# ---------------------------------------------------------------------------


def tree_reduce(items: Sequence[Any], merge: Callable[[Any, Any], Any]) -> Any:
    """Pairwise tree of ``merge`` over ``items`` (depth log2 n), left to right."""
    level = list(items)
    while len(level) > 1:
        level = [
            merge(level[i], level[i + 1]) if i + 1 < len(level) else level[i]
            for i in range(0, len(level), 2)
        ]
    return level[0]


def tree_levels(items: Sequence[Any], merge: Callable[[Any, Any], Any]) -> list[list]:
    """Every level of :func:`tree_reduce`'s tree, leaves first."""
    levels = [list(items)]
    while len(levels[-1]) > 1:
        level = levels[-1]
        levels.append(
            [
                merge(level[i], level[i + 1]) if i + 1 < len(level) else level[i]
                for i in range(0, len(level), 2)
            ]
        )
    return levels


def tree_complement(levels: Sequence[Sequence[Any]], leaf: int) -> list[Any]:
    """Subtrees of :func:`tree_levels` that together hold every leaf but
    ``leaf`` (one per level): merged, the data of all other runs."""
    siblings = []
    for level in levels[:-1]:
        if leaf ^ 1 < len(level):
            siblings.append(level[leaf ^ 1])
        leaf //= 2
    return siblings


class RunSource(Protocol):
    """Training runs that live apart, and how to compute where they live.

    A detector fitted by folds (``Detector.partitioned_fit == "folds"``)
    receives one in :meth:`~faultwatch._base.Detector.fit_folds` and writes its
    passes with it: :meth:`map` runs a task on every run where it is read,
    :meth:`call` defers a merge or a fit, :meth:`compute` brings values back.
    :mod:`faultwatch.dask` implements it over partitions on a cluster;
    :class:`InMemoryRuns` over a list of arrays (same numbers: the tasks and
    the merge trees are the same).
    """

    def sizes(self) -> tuple[list[int], tuple[str, ...]]:
        """The rows of every run (as the fit reads them) and the variables."""
        ...  # pragma: no cover

    def map(
        self, task: Callable[..., Any], args: Sequence[tuple[Any, ...]]
    ) -> list[Any]:
        """``task(batches, *args[i])`` on run ``i``'s batches of rows, deferred."""
        ...  # pragma: no cover

    def call(self, function: Callable[..., Any], *args: Any) -> Any:
        """``function(*args)``, deferred (``args`` may hold deferred values)."""
        ...  # pragma: no cover

    def share(self, value: Any) -> Any:
        """``value`` as one shared input of many tasks."""
        ...  # pragma: no cover

    def compute(self, *values: Any) -> tuple[Any, ...]:
        """The values of deferred results, in order."""
        ...  # pragma: no cover


class InMemoryRuns:
    """A :class:`RunSource` over runs held in memory (computed at once).

    Parameters
    ----------
    runs : sequence of ndarray of shape (n_i, m)
        Finite training runs.
    names : sequence of str
        Variable names.
    batch_rows : int, optional
        Hand each run to the tasks in batches of this many rows (default: one
        batch), as a partition is read.
    """

    def __init__(
        self,
        runs: Sequence[np.ndarray],
        names: Sequence[str],
        *,
        batch_rows: int | None = None,
    ) -> None:
        self.runs = [check_array(run, name="run") for run in runs]
        self.names = tuple(str(v) for v in names)
        self.batch_rows = batch_rows

    def _batches(self, run: np.ndarray) -> Iterator[np.ndarray]:
        step = run.shape[0] if self.batch_rows is None else self.batch_rows
        for lo in range(0, run.shape[0], max(step, 1)):
            yield run[lo : lo + step]

    def sizes(self) -> tuple[list[int], tuple[str, ...]]:
        """The rows of every run and the variables."""
        return [int(run.shape[0]) for run in self.runs], self.names

    def map(
        self, task: Callable[..., Any], args: Sequence[tuple[Any, ...]]
    ) -> list[Any]:
        """``task(batches, *args[i])`` on every run, now."""
        return [
            task(self._batches(run), *a) for run, a in zip(self.runs, args, strict=True)
        ]

    def call(self, function: Callable[..., Any], *args: Any) -> Any:
        """``function(*args)``, now."""
        return function(*args)

    def share(self, value: Any) -> Any:
        """``value`` itself."""
        return value

    def compute(self, *values: Any) -> tuple[Any, ...]:
        """The values themselves."""
        return values


def run_moments(
    runs: Sequence[np.ndarray],
    names: Sequence[str],
    plan: tuple[str, int, int],
    *,
    batch_rows: int | None = None,
) -> RunMoments:
    """The merged :class:`RunMoments` of runs in memory, one accumulator per
    run, tree-merged as :mod:`faultwatch.dask` merges partitions.

    Parameters
    ----------
    runs : sequence of ndarray of shape (n_i, m)
    names : sequence of str
    plan : (kind, past, future)
        From ``Detector.moments_plan()``.
    batch_rows : int, optional
        Feed each run in batches of this many rows (default: at once).

    Returns
    -------
    RunMoments
    """
    kind, past, future = plan
    pieces = []
    for run in runs:
        accumulator = RunMomentsAccumulator(kind, names, past=past, future=future)
        array = check_array(run, name="run")
        step = array.shape[0] if batch_rows is None else batch_rows
        for lo in range(0, array.shape[0], max(step, 1)):
            accumulator.update(array[lo : lo + step])
        pieces.append(accumulator.finish())
    return tree_reduce(pieces, merge_run_moments)
