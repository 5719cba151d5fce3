"""The frozen-tag test: a stuck sensor seen as a collapse of its increments.

A sensor that sticks (a frozen transmitter, a historian that repeats its last
value, a dead analog input) keeps a plausible level, so a model of the level or
of the dynamics may accept it; what it loses is its **variation**. This module
holds the test as pure functions on arrays:

- :func:`increment_spread`: per row and tag, the sample standard deviation
  (``ddof=1``) of the ``window - 1`` first differences over the last ``window``
  rows, causal, with the last ``window - 1`` rows carried from chunk to chunk
  (state in, state out: a stream cut into chunks gives the batch numbers, each
  window's value is computed from its own rows in a fixed order);
- :class:`FrozenTraining`, :func:`frozen_training`, :func:`merge_frozen_training`:
  what the test learns from normal training runs, mergeable across runs that
  live apart (the count, mean and centred sum of squares of every tag's first
  differences; the smallest windowed spread; the largest magnitude), with
  differences and windows taken **within** each run, never across two;
- :func:`frozen_scale`: the training scale ``σ_j`` of each tag's increments
  and which tags the test checks;
- :func:`collapse`: the per-row statistic ``c_j(t) = σ_j / s_j(t)`` (how many
  times less the increments vary than in training), capped at ``2 / ratio``.

The test (a persistence or "flat line" test of sensor quality control applied
to the first differences, with the reference variation learnt from the
training data): tag ``j`` is **frozen** at row ``t`` when its windowed spread
``s_j(t)`` falls below ``ratio · σ_j``, i.e. ``c_j(t) > 1 / ratio``. Taking
differences removes the slow level, so a tag that drifts in normal operation
is not mistaken for one that stopped moving. A tag is checked only if it varies
in training (``σ_j > 10⁻¹² max(1, max |x_j|)``), has at least one full training
window, and none of its own training windows already falls below ``2 · ratio``
times ``σ_j`` (quantised or mostly constant tags, which would alarm in normal
operation).

References
----------
I. Zahumenský, *Guidelines on Quality Control Procedures for Data from
Automatic Weather Stations*, WMO CIMO/OPAG-SURFACE/ET ST&MT-1, Doc. 6.1(2),
2004 (the persistence test: the variability of a measurement over a period
below a minimum marks it suspect).
U.S. Integrated Ocean Observing System, *Manual for Real-Time Quality Control
of In-situ Temperature and Salinity Data* (QARTOD), 2015/2020 (the flat line
test: repeated, unchanging values from a stuck sensor).

May import: NumPy, :mod:`faultwatch._kernels`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from ._kernels import kernel

__all__ = [
    "FrozenTraining",
    "TrainingAccumulator",
    "collapse",
    "empty_frozen_training",
    "frozen_scale",
    "frozen_training",
    "increment_spread",
    "merge_frozen_training",
    "spread_kernel",
    "tail_after",
]


@kernel
def spread_kernel(steps: np.ndarray, k: int, out: np.ndarray) -> None:
    """``out[j, i]``: the ``ddof=1`` standard deviation of ``steps[j, i : i + k]``.

    Two passes per window, each adding the ``k`` values in order (the mean,
    then the centred squares): the floats of a window do not depend on the
    others, so any chunking of a stream gives the same values. ``steps`` is
    ``(m, rows + k - 1)``, ``out`` ``(m, rows)``, both C-contiguous float64.
    """
    m, rows = out.shape
    for j in range(m):
        for i in range(rows):
            total = 0.0
            for lag in range(k):
                total += steps[j, i + lag]
            mean = total / k
            squares = 0.0
            for lag in range(k):
                delta = steps[j, i + lag] - mean
                squares += delta * delta
            out[j, i] = np.sqrt(squares / (k - 1))


def tail_after(tail: np.ndarray, values: np.ndarray, window: int) -> np.ndarray:
    """The last ``window - 1`` rows of ``[tail; values]`` (fewer at a stream's start).

    Parameters
    ----------
    tail : ndarray of shape (k, m)
        The rows carried so far (``k <= window - 1``).
    values : ndarray of shape (n, m)
        The next rows.
    window : int

    Returns
    -------
    ndarray of shape (min(k + n, window - 1), m)
    """
    keep = window - 1
    joined = np.vstack([tail, values[max(0, values.shape[0] - keep) :]])
    return joined[max(0, joined.shape[0] - keep) :].copy()


def increment_spread(
    values: np.ndarray, window: int, tail: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Standard deviation of the first differences over the last ``window`` rows.

    Parameters
    ----------
    values : ndarray of shape (n, m)
        The next rows of one stream (raw values).
    window : int
        Rows per window (at least 3): each window has ``window - 1``
        differences.
    tail : ndarray of shape (k, m), optional
        The last ``k <= window - 1`` rows before ``values`` (what the previous
        call returned); None or empty starts the stream.

    Returns
    -------
    spread : ndarray of shape (n, m)
        ``s_j(t)``, the ``ddof=1`` standard deviation of ``x_j(u) - x_j(u-1)``
        for ``u = t - window + 2 .. t``; NaN on rows with fewer than ``window``
        rows of the stream up to them.
    tail : ndarray
        The last ``window - 1`` rows (fewer at the start), for the next call.

    Notes
    -----
    The window's mean is the sum of its differences added in order, divided
    by ``window - 1``; the centred squares are added in order too
    (:func:`spread_kernel`), so a value depends only on its own window's rows,
    not on where the stream was cut.
    """
    values = np.asarray(values, dtype=np.float64)
    n, m = values.shape
    carried = np.zeros((0, m)) if tail is None else np.asarray(tail, dtype=np.float64)
    k = window - 1
    held = carried.shape[0]
    start = max(held, k)  # the first row of [carried; values] with a full window
    count = held + n - start
    spread = np.full((n, m), np.nan)
    if count > 0 and m:
        joined = np.empty((m, held + n))  # variable-major: each window contiguous
        joined[:, :held] = carried.T
        joined[:, held:] = values.T
        steps = np.diff(joined[:, start - k :], axis=1)
        out = np.empty((m, count))
        spread_kernel(steps, int(k), out)
        spread[n - count :] = out.T
    return spread, tail_after(carried, values, window)


@dataclass(frozen=True)
class FrozenTraining:
    """What the frozen-tag test learns from normal runs (mergeable).

    Attributes
    ----------
    n : int
        First differences counted (within runs), per tag the same.
    mean : ndarray of shape (m,)
        Their mean.
    squares : ndarray of shape (m,)
        Their centred sum of squares ``Σ (d - mean)²``.
    lowest : ndarray of shape (m,)
        The smallest :func:`increment_spread` of any full window inside a run
        (inf where no run has ``window`` rows).
    peak : ndarray of shape (m,)
        The largest ``|x_j|`` of the training rows (for the test of a tag that
        does not vary).
    """

    n: int
    mean: np.ndarray
    squares: np.ndarray
    lowest: np.ndarray
    peak: np.ndarray


def empty_frozen_training(m: int) -> FrozenTraining:
    """No rows (the neutral element of :func:`merge_frozen_training`)."""
    return FrozenTraining(0, np.zeros(m), np.zeros(m), np.full(m, np.inf), np.zeros(m))


def merge_frozen_training(a: FrozenTraining, b: FrozenTraining) -> FrozenTraining:
    """Merge the summaries of two disjoint sets of runs (Chan et al.'s update)."""
    if a.n == 0 or b.n == 0:
        counted = b if a.n == 0 else a
        return FrozenTraining(
            counted.n,
            counted.mean,
            counted.squares,
            np.minimum(a.lowest, b.lowest),
            np.maximum(a.peak, b.peak),
        )
    n = a.n + b.n
    delta = b.mean - a.mean
    return FrozenTraining(
        n,
        a.mean + delta * (b.n / n),
        a.squares + b.squares + delta * delta * (a.n * b.n / n),
        np.minimum(a.lowest, b.lowest),
        np.maximum(a.peak, b.peak),
    )


class TrainingAccumulator:
    """:class:`FrozenTraining` of one run read in batches (rows in order).

    Parameters
    ----------
    m : int
        Tags.
    window : int
    """

    def __init__(self, m: int, window: int) -> None:
        self.window = int(window)
        self.tail = np.zeros((0, m))
        self.summary = empty_frozen_training(m)

    def update(self, batch: np.ndarray) -> None:
        """Add the run's next rows."""
        values = np.asarray(batch, dtype=np.float64)
        if values.shape[0] == 0:
            return
        # a run's first batch is differenced in its own memory layout, so one
        # run in one batch gives the floats of ``np.diff(run, axis=0).std()``
        steps = np.diff(
            values if self.tail.shape[0] == 0 else np.vstack([self.tail[-1:], values]),
            axis=0,
        )
        spread, tail = increment_spread(values, self.window, self.tail)
        lowest = (
            np.nanmin(spread, axis=0)
            if np.isfinite(spread).any()
            else np.full(values.shape[1], np.inf)
        )
        lowest = np.where(np.isnan(lowest), np.inf, lowest)
        part = FrozenTraining(
            steps.shape[0],
            steps.mean(axis=0) if steps.shape[0] else np.zeros(values.shape[1]),
            ((steps - steps.mean(axis=0)) ** 2).sum(axis=0)
            if steps.shape[0]
            else np.zeros(values.shape[1]),
            lowest,
            np.abs(values).max(axis=0),
        )
        self.summary = merge_frozen_training(self.summary, part)
        self.tail = tail


def frozen_training(
    runs: Sequence[np.ndarray] | Iterable[np.ndarray], window: int
) -> FrozenTraining:
    """:class:`FrozenTraining` of normal runs held in memory.

    Parameters
    ----------
    runs : sequence of ndarray of shape (n_i, m)
        Contiguous runs; differences and windows never join two of them.
    window : int

    Returns
    -------
    FrozenTraining
        With one run, ``mean`` and ``squares`` are computed as
        ``np.diff(run, axis=0).std(ddof=1)`` computes them.
    """
    arrays = [np.asarray(r, dtype=np.float64) for r in runs]
    m = arrays[0].shape[1]
    total = empty_frozen_training(m)
    for run in arrays:
        accumulator = TrainingAccumulator(m, window)
        accumulator.update(run)
        total = merge_frozen_training(total, accumulator.summary)
    return total


def frozen_scale(
    training: FrozenTraining, ratio: float
) -> tuple[np.ndarray, np.ndarray]:
    """Training scale of each tag's increments and which tags are checked.

    Parameters
    ----------
    training : FrozenTraining
    ratio : float
        The test's ratio (module docstring).

    Returns
    -------
    scale : ndarray of shape (m,)
        ``σ_j``, the ``ddof=1`` standard deviation of the training
        differences (0 with fewer than two).
    checked : ndarray of bool, shape (m,)
        Tags that vary in training, have a full training window, and whose
        smallest training window is at least ``2 · ratio · σ_j``.
    """
    m = training.mean.shape[0]
    if training.n < 2:
        return np.zeros(m), np.zeros(m, dtype=bool)
    scale = np.sqrt(training.squares / (training.n - 1))
    varies = scale > 1e-12 * np.maximum(1.0, training.peak)
    unit = np.where(varies, scale, 1.0)
    lowest = training.lowest / unit
    checked = varies & np.isfinite(lowest) & (lowest >= 2.0 * ratio)
    return scale, checked


def collapse(spread: np.ndarray, scale: np.ndarray, ratio: float) -> np.ndarray:
    """``c_j(t) = σ_j / s_j(t)``, capped at ``2 / ratio``; 0 without a window.

    Parameters
    ----------
    spread : ndarray of shape (n, m)
        :func:`increment_spread` of the checked tags.
    scale : ndarray of shape (m,)
        Their ``σ_j`` (positive).
    ratio : float

    Returns
    -------
    ndarray of shape (n, m)
        A tag is frozen where the value exceeds ``1 / ratio``; a constant
        window reads ``2 / ratio``.
    """
    cap = 2.0 / ratio
    with np.errstate(divide="ignore", invalid="ignore"):
        value = np.minimum(scale / spread, cap)
    return np.where(np.isnan(spread), 0.0, value)
