"""A drift-aware detector for data without commanded inputs: :class:`DriftAwareMonitor`.

This module holds :class:`DriftAwareMonitor` (``faultwatch fit --method drift``),
its stream state :class:`DriftAwareState`, and the moving sums aligned to the
stream it is built from (the hysteresis is :func:`faultwatch.alarms.hysteresis`).

Plant data without a labelled command (historian exports, SKAB's pump testbed)
mixes fast, stationary signals (flow, pressure, voltage) with slow ones that
wander in normal operation (motor and fluid temperature). A model of the
*level* of every signal alarms on each new thermal state; a model of the level
that is re-learnt while it runs forgets the faults it is meant to hold. The
detector here asks, for each variable, how far the signal is from what **its own
recent past** predicts:

1. **Autoscaling** with the training mean and ``ddof=1`` standard deviation:
   ``z = (x - mean) / scale``.
2. **Autoregressive prediction per variable** (order ``p``), fitted on the
   normal training rows by ridge-regularised least squares:
   ``ẑ_j(t) = c_j + Σ_{k=1..p} φ_{jk} z_j(t-k)`` and the residual
   ``r_j(t) = z_j(t) - ẑ_j(t)`` (Box & Jenkins 1976, ch. 3). The fitted
   coefficients decide, variable by variable and from the training data
   alone, how drift is treated: a step ``Δ`` in the level of variable ``j``
   leaves the persistent residual ``Δ (1 - Σ_k φ_jk)``. A stationary signal
   (``Σφ ≈ 0``) is judged by its level, so a fault holds the alarm for as long
   as it lasts; a signal that wanders like a random walk (``Σφ ≈ 1``) is judged
   by its innovations, so a new thermal state is accepted once it has settled.
   This is the drift-awareness; its cost is that a persistent fault on a
   wandering variable is seen only while it develops.
3. **Smoothing**: the moving average of the residual vector over the last
   ``window`` samples, ``s(t)``, and of the autoscaled data, ``u(t)``.
4. **Statistics**: the Mahalanobis distances ``D_r = sᵀ Σ_s⁻¹ s`` and
   ``D_l = uᵀ Σ_u⁻¹ u`` with the covariances of ``s`` and ``u`` on the
   training data (Hotelling's T² with all components, thesis eq. 3.10).
5. **Limits by block cross-validation inside the training data**: the training
   record is cut into ``n_folds`` contiguous blocks; for each, the whole model
   (scaling, autoregressions, covariances) is refitted on the other rows
   (leaving ``p + window`` rows out on each side) and scores the held-out
   block with the rows before it as history. The limits ``l_r`` and ``l_l``
   are the ``quantile`` of the held-out values (as in
   :class:`faultwatch.cva.CalibratedCVAMonitor`). Held-out statistics include
   the drift the training record shows, so the limits are not the optimistic
   in-sample ones.
6. **Alarm index** ``max(D_r / l_r, D_l / (κ l_l))``: the residual statistic,
   with the level statistic as a backstop at ``κ = level_factor`` times its
   limit for gross, persistent level faults on a variable the autoregression
   would otherwise accept.
7. **Hysteresis**: the alarm is raised when the index exceeds 1 (for
   ``on_delay + 1`` samples) and cleared only when it falls back to a typical
   normal value, the ``release_quantile`` of the held-out index (for
   ``off_delay + 1`` samples), so one event gives one alarm rather than a
   flicker of change points.
8. **Optional protected re-learning** (``relearn_rate > 0``): once the alarm
   has been off for ``relearn_hold`` samples, the offsets of ``s`` and ``u`` are
   re-anchored by an exponentially weighted mean at that rate; nothing is
   learnt while the alarm is on or within the hold-off (the protected update
   of river's ``anomaly.ThresholdFilter``/``protect_anomaly_detector``). Off by
   default: on SKAB's development files it cut false alarms (FAR 10.2 to 6.7 %
   at ``1/300``) but missed more fault rows (MAR 22.4 to 28.6 %); it is what
   keeps a long normal run from latching the alarm (``docs/benchmarks/skab.md``).
9. **Frozen-tag check** (``frozen_window``, on by default): the test of
   :mod:`faultwatch.frozen` on the raw values. Per tag, ``s_j(t)``, the
   standard deviation of the first differences over the last
   ``frozen_window`` rows, against ``σ_j``, its value over the training runs;
   the statistic ``F(t) = max_j min(σ_j / s_j(t), 2 / ρ)`` over the checked
   tags (``ρ = frozen_ratio``) has the limit ``1 / ρ``: a tag is frozen when
   its increments vary less than ``ρ`` times as much as in training. On such a
   row the alarm index is ``max(index, ρ F(t))`` (between 1 and 2, so the
   alarm is raised through the same hysteresis and clears once the tag moves
   again and the index falls below the release level), and each frozen tag's
   blame gains its ``ρ σ_j / s_j(t)``. Tags whose own training windows fall
   below ``2 ρ σ_j`` (quantised, mostly constant) are not checked. A stuck
   sensor keeps a plausible level, which the statistics above may accept; in
   the selection study (``docs/selection.md``) the check caught 37 of the 38
   stuck TEP tags the detector missed without it.

Every step uses samples ``<= t`` only; a stream evaluated chunk by chunk with
the carried :class:`DriftAwareState` gives exactly the batch result (the moving
sums add each window's values in the same order whatever the chunking).

References
----------
G. E. P. Box and G. M. Jenkins, *Time Series Analysis: Forecasting and
Control*, Holden-Day 1976 (autoregressive prediction).
W. Ku, R. H. Storer and C. Georgakis, "Disturbance detection and isolation by
dynamic principal component analysis", Chemom. Intell. Lab. Syst. 30 (1995)
179-196 (monitoring each sample with its recent past).

The model is also fitted by folds over runs that live apart (the
partitioned-fit hook of :class:`~faultwatch._base.Detector`,
:meth:`DriftAwareMonitor.fit_folds`), from the mergeable :class:`DriftMoments`
of every piece's training data.

May import: NumPy, pandas, :mod:`faultwatch._base`, :mod:`faultwatch._validation`,
:mod:`faultwatch.alarms`, :mod:`faultwatch.exceptions`, :mod:`faultwatch.frozen`,
:mod:`faultwatch.moments`, :mod:`faultwatch.sequential`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import pandas as pd

from ._base import Detector, Result, as_runs, register_detector
from ._validation import as_named_array, check_int, check_is_fitted
from .alarms import hysteresis
from .exceptions import DataError
from .frozen import (
    FrozenTraining,
    TrainingAccumulator,
    collapse,
    empty_frozen_training,
    frozen_scale,
    frozen_training,
    increment_spread,
    merge_frozen_training,
    tail_after,
)
from .moments import (
    Moments,
    RunSource,
    StackedMoments,
    WindowPieces,
    empty_moments,
    empty_stacked_moments,
    feed_run,
    lag_stack,
    merge_moments,
    merge_stacked_moments,
    row_ranges,
    tree_complement,
    tree_levels,
    tree_reduce,
)
from .sequential import moving_sums

__all__ = [
    "COMBINE_RULES",
    "DriftAwareMonitor",
    "DriftAwareState",
    "moving_sums",
]

#: Eigenvalues of a covariance below this share of the largest are floored there
#: before inversion (collinear variables stay finite).
_EIGEN_FLOOR = 1e-10


# ---------------------------------------------------------------------------
# kernels
# ---------------------------------------------------------------------------
def _precision(covariance: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric covariance with its small eigenvalues floored."""
    eigenvalues, vectors = np.linalg.eigh(covariance)
    floor = _EIGEN_FLOOR * max(float(eigenvalues.max()), 1e-300)
    eigenvalues = np.maximum(eigenvalues, floor)
    return (vectors / eigenvalues) @ vectors.T


def _quadratic(
    values: np.ndarray, precision: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``vᵀ P v`` per row and its per-variable terms ``v_j (P v)_j`` (no BLAS, so
    every row is computed the same way whatever the chunk)."""
    weighted = np.einsum("ij,jk->ik", values, precision)
    terms = values * weighted
    return terms.sum(axis=1), terms


# ---------------------------------------------------------------------------
# the fitted core (used for the final model and for every fold)
# ---------------------------------------------------------------------------
@dataclass
class _Core:
    mean: np.ndarray
    scale: np.ndarray
    intercept: np.ndarray
    coef: np.ndarray  # (m, p): coef[j, k-1] multiplies z_j(t-k)
    residual_precision: np.ndarray
    level_precision: np.ndarray
    residual_var: np.ndarray
    level_var: np.ndarray


def _lagged(z: np.ndarray, order: int) -> np.ndarray:
    """``(n - order, m, order)``: entry ``[i, j, k-1] = z[i + order - k, j]``."""
    n = z.shape[0]
    return np.stack([z[order - k : n - k] for k in range(1, order + 1)], axis=2)


def _core(
    mean: np.ndarray,
    scale: np.ndarray,
    intercept: np.ndarray,
    coef: np.ndarray,
    cov_s: np.ndarray,
    cov_u: np.ndarray,
) -> _Core:
    """The fitted core from the residual and level covariances (their
    precisions, and variances floored at ``_EIGEN_FLOOR`` of the largest)."""
    floor_s = _EIGEN_FLOOR * max(float(np.diag(cov_s).max()), 1e-300)
    floor_u = _EIGEN_FLOOR * max(float(np.diag(cov_u).max()), 1e-300)
    return _Core(
        mean=mean,
        scale=scale,
        intercept=intercept,
        coef=coef,
        residual_precision=_precision(cov_s),
        level_precision=_precision(cov_u),
        residual_var=np.maximum(np.diag(cov_s).copy(), floor_s),
        level_var=np.maximum(np.diag(cov_u).copy(), floor_u),
    )


def _fit_core(
    segments: list[np.ndarray], order: int, window: int, ridge: float, names: list[str]
) -> _Core:
    """Scaling, autoregressions and covariances from contiguous normal segments."""
    data = np.vstack(segments)
    mean = data.mean(axis=0)
    scale = data.std(axis=0, ddof=1)
    tiny = scale <= 1e-12 * np.maximum(1.0, np.abs(mean))
    if tiny.any():
        bad = [names[i] for i in np.flatnonzero(tiny)]
        raise DataError(
            f"Variable(s) {bad} are constant in the training data; a drift-aware "
            "model cannot scale them. Remove them (e.g. --drop-constant)."
        )
    m = data.shape[1]
    zs = [(s - mean) / scale for s in segments]
    # autoregressions: rows with a full history inside their segment
    targets = np.vstack([z[order:] for z in zs])
    lagged = np.concatenate([_lagged(z, order) for z in zs], axis=0)
    n_rows = targets.shape[0]
    intercept = np.zeros(m)
    coef = np.zeros((m, order))
    penalty = ridge * n_rows * np.eye(order + 1)
    penalty[0, 0] = 0.0
    for j in range(m):
        design = np.column_stack([np.ones(n_rows), lagged[:, j, :]])
        solution = np.linalg.solve(
            design.T @ design + penalty, design.T @ targets[:, j]
        )
        intercept[j], coef[j] = solution[0], solution[1:]
    # residual and level moving averages over full windows inside segments
    smooth_r, smooth_u = [], []
    for z in zs:
        residual = (
            z[order:] - intercept - np.einsum("ijk,jk->ij", _lagged(z, order), coef)
        )
        if residual.shape[0] >= window:
            zero = np.zeros((window - 1, m))
            smooth_r.append(moving_sums(zero, residual, window)[window - 1 :] / window)
            smooth_u.append(moving_sums(zero, z[order:], window)[window - 1 :] / window)
    if not smooth_r or sum(s.shape[0] for s in smooth_r) < m + 2:
        raise DataError(
            f"Too little training data for a drift-aware model with order={order} and "
            f"window={window}: give more normal rows, or a lower order or window."
        )
    s = np.vstack(smooth_r)
    u = np.vstack(smooth_u)
    cov_s = np.cov(s, rowvar=False).reshape(m, m)
    cov_u = np.cov(u, rowvar=False).reshape(m, m)
    return _core(mean, scale, intercept, coef, cov_s, cov_u)


def _check_lengths(lengths: list[int], params: dict[str, Any]) -> None:
    """Refuse training runs too short for the folds (as :meth:`fit` does)."""
    order, window, folds = params["order"], params["window"], params["n_folds"]
    need = order + window + 1
    total = sum(lengths)
    if total < folds * need:
        raise DataError(
            f"The training data has {total} rows; a drift-aware model with "
            f"order={order}, window={window} and {folds} folds needs at least "
            f"{folds * need}."
        )
    if not any(n > need for n in lengths):
        raise DataError(
            f"Every training run has {need} rows or fewer; a drift-aware model "
            f"with order={order} and window={window} needs a longer run."
        )


def _fold_pieces(lengths: list[int], folds: int) -> list[tuple[int, int, int]]:
    """The held-out pieces of the cross-validation, in fold order.

    The rows of all runs, end to end, are cut into ``folds`` contiguous blocks
    (``np.array_split``); each block's part in each run it meets is one piece
    ``(run, lo, hi)`` (rows ``lo:hi`` of that run), held out by its own model.
    """
    starts = np.cumsum([0, *lengths])
    pieces = []
    for block in np.array_split(np.arange(starts[-1]), folds):
        for i in range(len(lengths)):
            lo = max(int(block[0]), int(starts[i])) - int(starts[i])
            hi = min(int(block[-1]) + 1, int(starts[i + 1])) - int(starts[i])
            if hi > lo:
                pieces.append((i, lo, hi))
    return pieces


def _core_from_moments(
    rows: Any,
    ar: Any,
    windows: Any,
    order: int,
    window: int,
    ridge: float,
    names: list[str],
) -> _Core:
    """:func:`_fit_core` from mergeable moments (equal to rounding).

    Parameters
    ----------
    rows : Moments
        Count, mean and scatter of the training rows.
    ar : StackedMoments
        Per variable, the moments of ``[x_j(t), x_j(t-1), ..., x_j(t-order)]``
        over the rows with a full history inside their segment.
    windows : Moments
        The moments of the lag vectors ``[x_j(t), ..., x_j(t-order-window+1)]``
        of all variables (variable-major), over the rows with a full history of
        ``order + window - 1`` inside their segment: the smoothed residual and
        level at ``t`` are linear in it.
    order, window, ridge, names
        As :func:`_fit_core`.
    """
    n = rows.n
    mean = rows.mean
    m = mean.size
    scale = np.sqrt(np.maximum(np.diag(rows.scatter), 0.0) / (n - 1))
    tiny = scale <= 1e-12 * np.maximum(1.0, np.abs(mean))
    if tiny.any():
        bad = [names[i] for i in np.flatnonzero(tiny)]
        raise DataError(
            f"Variable(s) {bad} are constant in the training data; a drift-aware "
            "model cannot scale them. Remove them (e.g. --drop-constant)."
        )
    n_rows = ar.n
    intercept = np.zeros(m)
    coef = np.zeros((m, order))
    penalty = ridge * n_rows * np.eye(order + 1)
    penalty[0, 0] = 0.0
    for j in range(m):
        offset = (ar.mean[j] - mean[j]) / scale[j]  # mean of z over the windows
        products = ar.scatter[j] / scale[j] ** 2 + n_rows * np.outer(offset, offset)
        gram = np.empty((order + 1, order + 1))
        gram[0, 0] = n_rows
        gram[0, 1:] = gram[1:, 0] = n_rows * offset[1:]
        gram[1:, 1:] = products[1:, 1:]
        rhs = np.concatenate([[n_rows * offset[0]], products[1:, 0]])
        solution = np.linalg.solve(gram + penalty, rhs)
        intercept[j], coef[j] = solution[0], solution[1:]
    if windows.n < m + 2:
        raise DataError(
            f"Too little training data for a drift-aware model with order={order} and "
            f"window={window}: give more normal rows, or a lower order or window."
        )
    width = order + window
    # s_j(t) and u_j(t) as weights on x_j(t - d), d = 0 .. width - 1
    level = np.zeros(width)
    level[:window] = 1.0 / window
    residual_map = np.zeros((m, m * width))
    level_map = np.zeros((m, m * width))
    for j in range(m):
        weights = level.copy()
        for k in range(1, order + 1):
            weights[k : k + window] -= coef[j, k - 1] / window
        residual_map[j, j * width : (j + 1) * width] = weights / scale[j]
        level_map[j, j * width : (j + 1) * width] = level / scale[j]
    covariance = windows.scatter / (windows.n - 1)
    cov_s = residual_map @ covariance @ residual_map.T
    cov_u = level_map @ covariance @ level_map.T
    cov_s = (cov_s + cov_s.T) / 2
    cov_u = (cov_u + cov_u.T) / 2
    return _core(mean, scale, intercept, coef, cov_s, cov_u)


# ---------------------------------------------------------------------------
# mergeable moments and the passes of DriftAwareMonitor.fit_folds
# ---------------------------------------------------------------------------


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
        empty_moments(), empty_stacked_moments(), empty_moments(), tuple(names)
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


def _run_fold_moments(
    batches: Iterable[np.ndarray],
    names: Sequence[str],
    n: int,
    order: int,
    window: int,
    pieces: Sequence[tuple[int, int]],
    frozen_window: int | None = None,
) -> tuple[DriftMoments, list[DriftMoments], FrozenTraining]:
    """One run's share of the cross-validation, in one pass over the run.

    The model of a held-out piece of this run (:func:`_fold_pieces`) is fitted
    on every other run and on what remains of this one after leaving ``order +
    window`` rows out on each side of the piece (a remainder of ``order +
    window`` rows or fewer is dropped).

    Returns
    -------
    total : DriftMoments
        The whole run.
    training : list of DriftMoments
        Per piece, the run's part of that piece's training data.
    frozen : FrozenTraining
        The frozen-tag test's summary of the whole run (of no rows when
        ``frozen_window`` is None).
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
        "rows": WindowPieces(1, cuts["rows"]),
        "ar": WindowPieces(
            order + 1, cuts["ar"], lambda z: lag_stack(z, order), stacked=True
        ),
        "windows": WindowPieces(
            order + window,
            cuts["windows"],
            lambda z: lag_stack(z, lags).reshape(z.shape[0] - lags, -1),
        ),
    }
    frozen = TrainingAccumulator(len(names), frozen_window or 3)

    def observed(source: Iterable[np.ndarray]) -> Iterable[np.ndarray]:
        for batch in source:
            if frozen_window is not None:
                frozen.update(batch)
            yield batch

    feed_run(observed(batches), n, list(accumulators.values()))
    names = tuple(str(v) for v in names)

    def part(ranges: dict[str, list[tuple[int, int]]]) -> DriftMoments:
        rows, ar, windows = (accumulators[k].select(ranges[k]) for k in widths)
        return DriftMoments(rows, ar, windows, names)

    total = part({k: [(0, n)] for k in widths})
    return total, [part(ranges) for ranges in specs], frozen.summary


def _core_of(moments: DriftMoments, params: dict[str, Any]) -> _Core:
    return _core_from_moments(
        moments.rows,
        moments.ar,
        moments.windows,
        params["order"],
        params["window"],
        params["ridge"],
        list(moments.names),
    )


def _fold_leaf(result: tuple, keep: bool, names: tuple[str, ...]) -> DriftMoments:
    return result[0] if keep else empty_drift_moments(names)


def _fold_training(result: tuple, k: int) -> DriftMoments:
    return result[1][k]


def _fold_frozen(result: tuple) -> FrozenTraining:
    return result[2]


def _fit_piece(
    params: dict[str, Any], training: DriftMoments, *others: DriftMoments
) -> _Core | None:
    """One held-out piece's model: this run's remainder and the other runs;
    None where the in-memory fit skips the piece (no data, or a DataError)."""
    moments = training
    for other in others:
        moments = merge_drift_moments(other, moments)
    if moments.rows.n == 0:
        return None
    try:
        return _core_of(moments, params)
    except DataError:
        return None


def _run_held_out(
    batches: Iterable[np.ndarray],
    detector: DriftAwareMonitor,
    params: dict[str, Any],
    pieces: list[tuple[int, int, Any]],
) -> list[tuple[np.ndarray, ...] | None]:
    """The held-out statistics of this run's pieces (None: skipped)."""
    gap = params["order"] + params["window"]
    vectors = params["combine"] == "max"
    live = [(lo, hi, core) for lo, hi, core in pieces if core is not None]
    ranges = [(max(0, lo - gap), hi) for lo, hi, _ in live]
    scored = iter(
        detector._held_out(core, rows, lo - max(0, lo - gap), params, vectors)
        for (lo, _, core), rows in zip(live, row_ranges(batches, ranges), strict=True)
    )
    return [None if core is None else next(scored) for _, _, core in pieces]


# ---------------------------------------------------------------------------
# stream state
# ---------------------------------------------------------------------------
def _array(data: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
    array = np.asarray(data, dtype=np.float64)
    if array.size == 0 and 0 in shape:
        return np.zeros(shape)
    try:
        return array.reshape(shape)
    except ValueError:
        raise DataError(
            f"Corrupt drift-aware state: {what} has shape {array.shape}; "
            f"expected {shape}."
        ) from None


@dataclass
class DriftAwareState:
    """What a :class:`DriftAwareMonitor` stream carries between chunks.

    Attributes
    ----------
    n_seen : int
        Rows scored so far.
    history : ndarray of shape (order, m)
        The last ``order`` autoscaled rows (edge-padded with the stream's
        first row at its start).
    residuals, levels : ndarray of shape (window - 1, m)
        The last ``window - 1`` residual and autoscaled rows (zeros before the
        stream's start).
    active : bool
        Whether the alarm is on.
    run_exceed, run_release : int
        Run lengths of the raise / clear conditions.
    offset_residual, offset_level : ndarray of shape (m,)
        Re-learnt offsets (zeros unless ``relearn_rate > 0``).
    since_alarm : int
        Samples since the alarm was last on.
    frozen_tail : ndarray of shape (k, m)
        The last ``k <= frozen_window - 1`` raw rows, for the frozen-tag check
        (empty when it is off; a state saved without it starts the check
        afresh).
    """

    n_seen: int
    history: np.ndarray
    residuals: np.ndarray
    levels: np.ndarray
    active: bool = False
    run_exceed: int = 0
    run_release: int = 0
    offset_residual: np.ndarray = field(default_factory=lambda: np.zeros(0))
    offset_level: np.ndarray = field(default_factory=lambda: np.zeros(0))
    since_alarm: int = 0
    frozen_tail: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (floats round-trip exactly through ``json``; the
        frozen-tag tail only when it holds rows)."""
        data = {
            "n_seen": int(self.n_seen),
            "history": self.history.tolist(),
            "residuals": self.residuals.tolist(),
            "levels": self.levels.tolist(),
            "active": bool(self.active),
            "run_exceed": int(self.run_exceed),
            "run_release": int(self.run_release),
            "offset_residual": self.offset_residual.tolist(),
            "offset_level": self.offset_level.tolist(),
            "since_alarm": int(self.since_alarm),
        }
        if self.frozen_tail.shape[0]:
            data["frozen_tail"] = self.frozen_tail.tolist()
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DriftAwareState:
        """Inverse of :meth:`to_dict`."""
        try:
            residuals = np.asarray(data["residuals"], dtype=np.float64)
            offset = np.asarray(data["offset_residual"], dtype=np.float64).ravel()
            m = offset.size
            history = np.asarray(data["history"], dtype=np.float64)
            tail = np.asarray(data.get("frozen_tail", []), dtype=np.float64)
            return cls(
                n_seen=int(data["n_seen"]),
                history=history.reshape(-1, m) if m else history,
                residuals=residuals.reshape(-1, m) if m else residuals,
                levels=np.asarray(data["levels"], dtype=np.float64).reshape(-1, m)
                if m
                else np.asarray(data["levels"], dtype=np.float64),
                active=bool(data["active"]),
                run_exceed=int(data["run_exceed"]),
                run_release=int(data["run_release"]),
                offset_residual=offset,
                offset_level=np.asarray(data["offset_level"], dtype=np.float64).ravel(),
                since_alarm=int(data["since_alarm"]),
                frozen_tail=tail.reshape(-1, m) if m else tail.reshape(0, 0),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"Corrupt drift-aware state: {exc!r}.") from None


# ---------------------------------------------------------------------------
# the detector
# ---------------------------------------------------------------------------
#: Ways to combine the variables of a smoothed vector into one statistic.
COMBINE_RULES = ("max", "mahalanobis")


@dataclass
class _Scored:
    """Smoothed residuals and levels of one chunk (before any offset)."""

    s: np.ndarray
    u: np.ndarray
    warming: np.ndarray
    state: DriftAwareState
    frozen: np.ndarray | None = None  # F(t), the frozen-tag statistic
    frozen_terms: np.ndarray | None = None  # each frozen tag's part of the index


def _check_params(detector: DriftAwareMonitor) -> dict[str, Any]:
    """The parameters of ``detector``, checked and converted."""
    out: dict[str, Any] = {
        "order": check_int(detector.order, "order", 1),
        "window": check_int(detector.window, "window", 1),
        "n_folds": check_int(detector.n_folds, "n_folds", 2),
        "on_delay": check_int(detector.on_delay, "on_delay", 0),
        "off_delay": check_int(detector.off_delay, "off_delay", 0),
        "relearn_hold": check_int(detector.relearn_hold, "relearn_hold", 0),
    }
    if detector.combine not in COMBINE_RULES:
        raise DataError(
            f"combine must be one of {COMBINE_RULES}; got {detector.combine!r}."
        )
    out["combine"] = detector.combine
    floats = {
        "quantile": detector.quantile,
        "release_quantile": detector.release_quantile,
        "relearn_rate": detector.relearn_rate,
        "ridge": detector.ridge,
        "frozen_ratio": detector.frozen_ratio,
    }
    for name, value in floats.items():
        try:
            out[name] = float(value)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise DataError(f"{name} must be a number; got {value!r}.") from None
        if not math.isfinite(out[name]):
            raise DataError(f"{name} must be finite; got {value!r}.")
    if not 0.0 < out["quantile"] <= 1.0:
        raise DataError(f"quantile must lie in (0, 1]; got {detector.quantile}.")
    if not 0.0 <= out["release_quantile"] <= 1.0:
        raise DataError(
            f"release_quantile must lie in [0, 1]; got {detector.release_quantile}."
        )
    if not 0.0 <= out["relearn_rate"] < 1.0:
        raise DataError(
            f"relearn_rate must lie in [0, 1); got {detector.relearn_rate}."
        )
    if out["ridge"] < 0.0:
        raise DataError(f"ridge must be non-negative; got {detector.ridge}.")
    if not 0.0 < out["frozen_ratio"] < 0.5:
        raise DataError(
            f"frozen_ratio must lie in (0, 0.5); got {detector.frozen_ratio}."
        )
    out["frozen_window"] = (
        None
        if detector.frozen_window is None
        else check_int(detector.frozen_window, "frozen_window", 3)
    )
    out["level_factor"] = None
    if detector.level_factor is not None:
        message = (
            "level_factor must be a positive number or None; "
            f"got {detector.level_factor!r}."
        )
        try:
            factor = float(detector.level_factor)
        except (TypeError, ValueError):
            raise DataError(message) from None
        if not (math.isfinite(factor) and factor > 0.0):
            raise DataError(message)
        out["level_factor"] = factor
    return out


def _frozen_part(
    detector: DriftAwareMonitor,
    array: np.ndarray,
    tail: np.ndarray,
    scored: _Scored,
    params: dict[str, Any],
) -> None:
    """The frozen-tag statistic ``F(t)`` and each frozen tag's part of the
    index (``ρ σ_j / s_j(t)`` where it exceeds 1, else 0) into ``scored``;
    the carried tail into its state."""
    n, m = array.shape
    window, ratio = params["frozen_window"], params["frozen_ratio"]
    statistic, terms = np.zeros(n), None
    checked = detector.frozen_checked_
    if checked.any() and n:
        every = bool(checked.all())
        spread, _ = increment_spread(
            array if every else array[:, checked],
            window,
            tail if every else tail[:, checked],
        )
        values = collapse(spread, detector.frozen_scale_[checked], ratio)
        statistic = values[:, 0].copy()  # the row maximum, column by column
        for j in range(1, values.shape[1]):  # (faster than max(axis=1) on few)
            np.maximum(statistic, values[:, j], out=statistic)
        frozen = values > 1.0 / ratio
        if frozen.any():
            terms = np.zeros((n, m))
            terms[:, checked] = np.where(frozen, ratio * values, 0.0)
    scored.frozen, scored.frozen_terms = statistic, terms
    scored.state.frozen_tail = tail_after(tail, array, window)


def _with_frozen(
    index: np.ndarray, blame: np.ndarray, scored: _Scored, rows: slice
) -> tuple[np.ndarray, np.ndarray]:
    """The index and blame with the frozen tags' parts (rows ``rows``)."""
    if scored.frozen_terms is None:
        return index, blame
    terms = scored.frozen_terms[rows]
    frozen = terms.any(axis=1)
    if not frozen.any():  # rows with no frozen tag keep their floats
        return index, blame
    index, blame = index.copy(), blame.copy()
    index[frozen] = np.maximum(index[frozen], terms[frozen].max(axis=1))
    blame[frozen] += terms[frozen]
    return index, blame


@register_detector
class DriftAwareMonitor(Detector):
    """Drift-aware monitoring of data without commanded inputs.

    Per-variable autoregressive prediction residuals and autoscaled levels,
    both smoothed by a moving average, combined into two statistics with limits
    from block cross-validation inside the training data, an alarm index with
    a level backstop, a frozen-tag check, and on/off hysteresis (the module
    docstring has the equations). faultwatch's default for data without
    commands.

    Parameters
    ----------
    order : int, default 5
        Autoregressive order ``p`` of each variable's prediction.
    window : int, default 5
        Moving-average length of the residuals and levels, in samples.
    combine : {"mahalanobis", "max"}, default "mahalanobis"
        How a smoothed vector becomes one statistic. ``"mahalanobis"``:
        ``vᵀ Σ⁻¹ v`` (Hotelling's T² with all components); ``"max"``: each
        variable's squared standardised value over its own cross-validated
        limit, the largest of them (more sensitive to a fault on one variable,
        and on SKAB's development files many more false alarms).
    n_folds : int, default 5
        Cross-validation blocks for the limits.
    quantile : float, default 1.0
        Quantile of the held-out statistics used as each limit (1.0: the
        largest held-out value).
    release_quantile : float, default 0.8
        Hysteresis: the alarm clears when the index falls below this quantile
        of the index on the held-out training data (a typical normal value),
        ``release_level_``; it is raised when the index exceeds 1. (Named
        ``release`` before; a model saved with that name still loads.)
    level_factor : float or None, default 8.0
        The level statistic alarms beyond this multiple of its limit; None
        switches the level backstop off.
    on_delay, off_delay : int, default 0
        Extra consecutive samples needed to raise / clear the alarm.
    relearn_rate : float, default 0.0
        Rate of the protected re-learning of the offsets (0 = off).
    relearn_hold : int, default 60
        Samples the alarm must have been off before re-learning resumes.
    ridge : float, default 1e-3
        Ridge penalty of the autoregressions (per training row).
    frozen_window : int or None, default 30
        Rows per window of the frozen-tag check (at least 3; each window has
        ``frozen_window - 1`` first differences); None switches it off. A
        model saved before the check existed loads with it off.
    frozen_ratio : float, default 0.1
        A checked tag is frozen while the standard deviation of its first
        differences over the window is below this share of its training value;
        tags whose own training windows fall below twice the share are not
        checked. In ``(0, 0.5)``.

    Attributes
    ----------
    mean_, scale_ : ndarray of shape (m,)
        Training mean and ``ddof=1`` standard deviation.
    ar_intercept_, ar_coef_ : ndarray of shape (m,), (m, order)
        Autoregression of each autoscaled variable on its own past.
    residual_precision_, level_precision_ : ndarray of shape (m, m)
        Inverse covariances of the smoothed residuals and levels.
    residual_var_, level_var_ : ndarray of shape (m,)
        Their variances.
    residual_variable_limits_, level_variable_limits_ : ndarray of shape (m,)
        Per-variable cross-validated limits of the squared standardised values
        (``combine="max"``; ones otherwise).
    residual_limit_, level_limit_ : float
        Cross-validated limits of the two statistics.
    release_level_ : float
        The index below which an alarm clears.
    calibration_residual_, calibration_level_ : ndarray
        The held-out statistics the limits were taken from.
    n_warmup_ : int
        ``order + window - 1``: rows at a stream's start that never alarm.
    frozen_scale_ : ndarray of shape (m,)
        ``σ_j``: the ``ddof=1`` standard deviation of each variable's first
        differences over the training runs (within each run; zeros when the
        frozen-tag check is off).
    frozen_checked_ : ndarray of bool, shape (m,)
        The variables the frozen-tag check watches (all False when it is off).
    feature_names_in_ : ndarray of str
    n_features_in_ : int
    n_samples_ : int

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> drift = np.cumsum(rng.normal(scale=0.05, size=1400))     # wanders
    >>> noise = rng.normal(size=(1400, 2))
    >>> X = np.column_stack([noise[:, 0], drift + 0.1 * noise[:, 1]])
    >>> detector = DriftAwareMonitor().fit(X[:400])
    >>> faulty = X[400:].copy()
    >>> faulty[500:, 0] += 2.0                  # a step on the stationary one
    >>> alarm = detector.evaluate(faulty).alarm
    >>> bool(alarm[:500].mean() < 0.1), bool(alarm[520:].mean() > 0.9)
    (True, True)
    """

    method = "drift"
    renamed_params: ClassVar[dict[str, str]] = {"release": "release_quantile"}
    state_type = DriftAwareState
    fitted_attribute = "residual_limit_"

    def __init__(
        self,
        *,
        order: int = 5,
        window: int = 5,
        combine: str = "mahalanobis",
        n_folds: int = 5,
        quantile: float = 1.0,
        release_quantile: float = 0.8,
        level_factor: float | None = 8.0,
        on_delay: int = 0,
        off_delay: int = 0,
        relearn_rate: float = 0.0,
        relearn_hold: int = 60,
        ridge: float = 1e-3,
        frozen_window: int | None = 30,
        frozen_ratio: float = 0.1,
    ) -> None:
        self.order = order
        self.window = window
        self.combine = combine
        self.n_folds = n_folds
        self.quantile = quantile
        self.release_quantile = release_quantile
        self.level_factor = level_factor
        self.on_delay = on_delay
        self.off_delay = off_delay
        self.relearn_rate = relearn_rate
        self.relearn_hold = relearn_hold
        self.ridge = ridge
        self.frozen_window = frozen_window
        self.frozen_ratio = frozen_ratio

    # -- parameters -------------------------------------------------------------
    def _checked(self) -> dict[str, Any]:
        return _check_params(self)

    # -- fitting ----------------------------------------------------------------
    def fit(self, X: object, y: object = None) -> DriftAwareMonitor:
        """Fit the model and calibrate the limits by block cross-validation.

        Parameters
        ----------
        X : array-like or DataFrame of shape (n, m), or a list of them
            Normal operating data, oldest row first; several runs are never
            joined by the autoregressions or the moving averages.
        y : ignored

        Returns
        -------
        self

        Raises
        ------
        DataError
            Bad parameters, non-finite or non-numeric data, a constant
            variable, or too little data for the folds.
        """
        params = self._checked()
        order, window = params["order"], params["window"]
        runs, names = [], None
        for i, run in enumerate(as_runs(X)):
            array, _, run_names = as_named_array(run, names, name=f"training run {i}")
            names = run_names if names is None else names
            runs.append(array)
        assert names is not None
        lengths = [r.shape[0] for r in runs]
        _check_lengths(lengths, params)
        long_runs = [r for r in runs if r.shape[0] > order + window + 1]
        core = _fit_core(long_runs, order, window, params["ridge"], names)
        held = self._cross_validate(runs, params, names)
        frozen = (
            None
            if params["frozen_window"] is None
            else frozen_training(runs, params["frozen_window"])
        )
        return self._finish(core, held, names, sum(lengths), params, frozen)

    # -- the partitioned-fit hook (Detector.partitioned_fit) -------------------------
    partitioned_fit = "folds"

    def fold_plan(self) -> dict[str, Any]:
        """The checked parameters (as :meth:`fit` checks them).

        Raises
        ------
        DataError
            A bad parameter.
        """
        return self._checked()

    def fit_folds(self, runs: RunSource) -> DriftAwareMonitor:
        """Fit by folds over runs that live apart, in three passes: the row
        counts (which fix the pieces); per run the moments of the run and of its
        part of each of its pieces' training data; per run the held-out
        statistics of its pieces. Each piece's model is fitted from this run's
        remainder merged with the subtrees of the moments tree that hold every
        other run (:func:`~faultwatch.moments.tree_complement`), so no moments
        are subtracted. Equals :meth:`fit` on the runs to rounding.

        Parameters
        ----------
        runs : faultwatch.moments.RunSource

        Returns
        -------
        self
        """
        params = self.fold_plan()
        order, window = params["order"], params["window"]
        counts, names = runs.sizes()
        _check_lengths(counts, params)
        pieces = _fold_pieces(counts, params["n_folds"])
        local: list[list[tuple[int, int]]] = [[] for _ in counts]
        for i, lo, hi in pieces:
            local[i].append((lo, hi))
        frozen_window = params["frozen_window"]
        results = runs.map(
            _run_fold_moments,
            [
                (names, n, order, window, local[i], frozen_window)
                for i, n in enumerate(counts)
            ],
        )

        def merge(a: Any, b: Any) -> Any:
            return runs.call(merge_drift_moments, a, b)

        short = order + window
        levels = tree_levels(
            [
                runs.call(_fold_leaf, r, n > short, names)
                for r, n in zip(results, counts, strict=True)
            ],
            merge,
        )
        if all((n > short) == (n > short + 1) for n in counts):
            final_total = levels[-1][0]
        else:  # a run of exactly order + window + 1 rows: in the folds, not the model
            final_total = tree_reduce(
                [
                    runs.call(_fold_leaf, r, n > short + 1, names)
                    for r, n in zip(results, counts, strict=True)
                ],
                merge,
            )
        final = runs.call(_core_of, final_total, params)
        frozen_total = tree_reduce(
            [runs.call(_fold_frozen, r) for r in results],
            lambda a, b: runs.call(merge_frozen_training, a, b),
        )
        cores = []
        seen = [0] * len(counts)
        for i, _, _ in pieces:
            k = seen[i]
            seen[i] += 1
            training = runs.call(_fold_training, results[i], k)
            cores.append(
                runs.call(_fit_piece, params, training, *tree_complement(levels, i))
            )
        core, frozen, *piece_cores = runs.compute(final, frozen_total, *cores)
        per_run: list[list[tuple[int, int, Any]]] = [[] for _ in counts]
        for (i, lo, hi), piece_core in zip(pieces, piece_cores, strict=True):
            per_run[i].append((lo, hi, piece_core))
        outs = runs.compute(
            *runs.map(
                _run_held_out, [(self, params, per_run[i]) for i in range(len(counts))]
            )
        )
        seen = [0] * len(counts)
        parts_out: list[list[np.ndarray]] = [[], [], [], []]
        for i, _, _ in pieces:
            out = outs[i][seen[i]]
            seen[i] += 1
            if out is not None:
                for collected, values in zip(parts_out, out, strict=True):
                    collected.append(values)
        if not parts_out[0]:
            stats: tuple[np.ndarray | None, ...] = (None, None, None, None)
        else:
            stats = tuple(np.concatenate(p, axis=0) for p in parts_out)
            if params["combine"] != "max":
                stats = (stats[0], None, stats[2], None)
        if frozen_window is None:
            frozen = None
        return self._finish(core, stats, list(names), sum(counts), params, frozen)

    def _finish(
        self,
        core: _Core,
        held: tuple[np.ndarray | None, ...],
        names: list[str],
        total: int,
        params: dict[str, Any],
        frozen: FrozenTraining | None = None,
    ) -> DriftAwareMonitor:
        """Set the model and the limits from the held-out statistics.

        ``held`` is ``(D_r, s² / var, D_l, u² / var)`` of every fold in fold
        order; the per-variable arrays may be None unless ``combine="max"``.
        ``frozen`` is the frozen-tag summary of the training runs (None: the
        check is off).
        """
        q = params["quantile"]
        if held[0] is None or held[0].shape[0] < 10:
            count = 0 if held[0] is None else held[0].shape[0]
            raise DataError(
                f"Only {count} held-out values for the limits; give more "
                "training data, fewer folds, or a lower order or window."
            )
        order, window = params["order"], params["window"]
        m = len(names)
        self.feature_names_in_ = np.asarray(names, dtype=object)
        self.n_features_in_ = m
        self.n_samples_ = int(total)
        self.mean_, self.scale_ = core.mean, core.scale
        self.ar_intercept_, self.ar_coef_ = core.intercept, core.coef
        self.residual_precision_, self.level_precision_ = (
            core.residual_precision,
            core.level_precision,
        )
        self.residual_var_, self.level_var_ = core.residual_var, core.level_var
        limits = []
        for values, vectors in ((held[0], held[1]), (held[2], held[3])):
            if params["combine"] == "max":
                assert vectors is not None
                per_variable = np.maximum(np.quantile(vectors, q, axis=0), 1e-300)
                statistic = (vectors / per_variable).max(axis=1)
            else:
                per_variable = np.ones(m)
                statistic = values
            limits.append(
                (per_variable, statistic, float(max(np.quantile(statistic, q), 1e-300)))
            )
        (self.residual_variable_limits_, self.calibration_residual_, residual_limit) = (
            limits[0]
        )
        (self.level_variable_limits_, self.calibration_level_, self.level_limit_) = (
            limits[1]
        )
        self.n_warmup_ = order + window - 1
        self.frozen_scale_, self.frozen_checked_ = frozen_scale(
            empty_frozen_training(m) if frozen is None else frozen,
            params["frozen_ratio"],
        )
        self.residual_limit_ = residual_limit
        held_index = self._index(
            self.calibration_residual_, self.calibration_level_, params
        )
        self.release_level_ = float(
            min(np.quantile(held_index, params["release_quantile"]), 1.0)
        )
        return self

    def _cross_validate(
        self, runs: list[np.ndarray], params: dict[str, Any], names: list[str]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Held-out ``D_r``, standardised ``s²``, ``D_l`` and ``u²`` of every fold."""
        order, window = params["order"], params["window"]
        gap = order + window
        parts: list[list[np.ndarray]] = [[], [], [], []]
        for i, lo, hi in _fold_pieces([r.shape[0] for r in runs], params["n_folds"]):
            run = runs[i]
            segments = [r for k, r in enumerate(runs) if k != i]
            segments += [run[: max(0, lo - gap)], run[min(len(run), hi + gap) :]]
            segments = [seg for seg in segments if seg.shape[0] > order + window]
            if not segments:
                continue
            try:
                core = _fit_core(segments, order, window, params["ridge"], names)
            except DataError:
                continue
            history = max(0, lo - gap)
            held = self._held_out(core, run[history:hi], lo - history, params)
            for part, values in zip(parts, held, strict=True):
                part.append(values)
        m = runs[0].shape[1]
        if not parts[0]:
            return np.zeros(0), np.zeros((0, m)), np.zeros(0), np.zeros((0, m))
        return tuple(np.concatenate(p, axis=0) for p in parts)  # type: ignore[return-value]

    def _held_out(
        self,
        core: _Core,
        rows: np.ndarray,
        start: int,
        params: dict[str, Any],
        vectors: bool = True,
    ) -> tuple[np.ndarray, ...]:
        """``D_r``, ``s² / var``, ``D_l``, ``u² / var`` of one held-out piece.

        ``rows`` run from the piece's history to its end and the piece starts at
        row ``start`` of them; ``vectors=False`` leaves the per-variable arrays
        empty (they matter only for ``combine="max"``).
        """
        scored = self._smooth(core, rows, None, params)
        keep = (np.arange(rows.shape[0]) >= start) & ~scored.warming
        s, u = scored.s[keep], scored.u[keep]
        empty = np.zeros((s.shape[0], 0))
        return (
            _quadratic(s, core.residual_precision)[0],
            s * s / core.residual_var if vectors else empty,
            _quadratic(u, core.level_precision)[0],
            u * u / core.level_var if vectors else empty,
        )

    # -- scoring ----------------------------------------------------------------
    def _smooth(
        self,
        core: _Core,
        array: np.ndarray,
        state: DriftAwareState | None,
        params: dict[str, Any],
    ) -> _Scored:
        """Smoothed residuals and levels of one chunk, and the carried buffers."""
        order, window = params["order"], params["window"]
        n, m = array.shape
        if state is None:
            state = DriftAwareState(
                n_seen=0,
                history=np.zeros((order, m)),
                residuals=np.zeros((window - 1, m)),
                levels=np.zeros((window - 1, m)),
                offset_residual=np.zeros(m),
                offset_level=np.zeros(m),
            )
        z = (array - core.mean) / core.scale
        history = (
            np.repeat(z[:1], order, axis=0)
            if state.n_seen == 0 and n
            else state.history
        )
        joined = np.vstack([history, z])
        lagged = _lagged(joined, order) if n else np.zeros((0, m, order))
        residual = z - core.intercept - np.einsum("ijk,jk->ij", lagged, core.coef)
        position = state.n_seen + np.arange(n)
        counts = np.minimum(position + 1, window).astype(np.float64)[:, None]
        s = moving_sums(state.residuals, residual, window) / counts
        u = moving_sums(state.levels, z, window) / counts
        keep = window - 1
        new = DriftAwareState(
            n_seen=state.n_seen + n,
            history=joined[joined.shape[0] - order :].copy(),
            residuals=np.vstack([state.residuals, residual])[residual.shape[0] :].copy()
            if keep
            else np.zeros((0, m)),
            levels=np.vstack([state.levels, z])[z.shape[0] :].copy()
            if keep
            else np.zeros((0, m)),
            active=state.active,
            run_exceed=state.run_exceed,
            run_release=state.run_release,
            offset_residual=state.offset_residual.copy(),
            offset_level=state.offset_level.copy(),
            since_alarm=state.since_alarm,
        )
        return _Scored(s, u, position < order + window - 1, new)

    def _statistic(
        self, v: np.ndarray, which: str, params: dict[str, Any]
    ) -> tuple[np.ndarray, np.ndarray]:
        """One statistic per row and each variable's term (its blame)."""
        if which == "residual":
            precision, var, limits = (
                self.residual_precision_,
                self.residual_var_,
                self.residual_variable_limits_,
            )
        else:
            precision, var, limits = (
                self.level_precision_,
                self.level_var_,
                self.level_variable_limits_,
            )
        if params["combine"] == "max":
            terms = v * v / (var * limits)
            return (terms.max(axis=1) if terms.shape[0] else np.zeros(0)), terms
        return _quadratic(v, precision)

    def _index(
        self, d_r: np.ndarray, d_l: np.ndarray, params: dict[str, Any]
    ) -> np.ndarray:
        index = d_r / self.residual_limit_
        if params["level_factor"] is not None:
            index = np.maximum(
                index, d_l / (params["level_factor"] * self.level_limit_)
            )
        return index

    def _blame(
        self, t_r: np.ndarray, t_l: np.ndarray, params: dict[str, Any]
    ) -> np.ndarray:
        blame = t_r / self.residual_limit_
        if params["level_factor"] is not None:
            blame = blame + t_l / (params["level_factor"] * self.level_limit_)
        return blame

    def _alarms(
        self, scored: _Scored, state: DriftAwareState | None, params: dict[str, Any]
    ) -> tuple[np.ndarray, ...]:
        """Statistics, index, alarm and blame; updates ``scored.state``."""
        new, warming = scored.state, scored.warming
        o_r, o_l = new.offset_residual, new.offset_level
        if params["relearn_rate"] > 0.0:
            return self._alarms_relearning(scored, params)
        d_r, t_r = self._statistic(scored.s - o_r, "residual", params)
        d_l, t_l = self._statistic(scored.u - o_l, "level", params)
        index, blame = _with_frozen(
            self._index(d_r, d_l, params),
            self._blame(t_r, t_l, params),
            scored,
            slice(None),
        )
        alarm, new.active, new.run_exceed, new.run_release = hysteresis(
            (index > 1.0) & ~warming,
            (index < self.release_level_) | warming,
            on_delay=params["on_delay"],
            off_delay=params["off_delay"],
            active=new.active,
            run_exceed=new.run_exceed,
            run_release=new.run_release,
        )
        on = np.flatnonzero(alarm)
        new.since_alarm = (
            (alarm.size - 1 - int(on[-1])) if on.size else new.since_alarm + alarm.size
        )
        return d_r, d_l, index, alarm, blame

    def _alarms_relearning(
        self, scored: _Scored, params: dict[str, Any]
    ) -> tuple[np.ndarray, ...]:
        """The sequential path: offsets re-learnt while the alarm is off."""
        new, warming = scored.state, scored.warming
        n, m = scored.s.shape
        rate, hold = params["relearn_rate"], params["relearn_hold"]
        d_r, d_l, index = np.empty(n), np.empty(n), np.empty(n)
        t_r, t_l, blame = np.empty((n, m)), np.empty((n, m)), np.empty((n, m))
        alarm = np.zeros(n, dtype=bool)
        for t in range(n):
            row = slice(t, t + 1)
            sr = scored.s[row] - new.offset_residual
            su = scored.u[row] - new.offset_level
            d_r[row], t_r[row] = self._statistic(sr, "residual", params)
            d_l[row], t_l[row] = self._statistic(su, "level", params)
            index[row], blame[row] = _with_frozen(
                self._index(d_r[row], d_l[row], params),
                self._blame(t_r[row], t_l[row], params),
                scored,
                row,
            )
            one, new.active, new.run_exceed, new.run_release = hysteresis(
                np.array([index[t] > 1.0 and not warming[t]]),
                np.array([index[t] < self.release_level_ or warming[t]]),
                on_delay=params["on_delay"],
                off_delay=params["off_delay"],
                active=new.active,
                run_exceed=new.run_exceed,
                run_release=new.run_release,
            )
            alarm[t] = one[0]
            new.since_alarm = 0 if alarm[t] else new.since_alarm + 1
            if not alarm[t] and not warming[t] and new.since_alarm > hold:
                new.offset_residual = new.offset_residual + rate * sr[0]
                new.offset_level = new.offset_level + rate * su[0]
        return d_r, d_l, index, alarm, blame

    def evaluate(self, X: object, *, state: DriftAwareState | None = None) -> Result:
        """Statistics, limits, alarm index and alarms of each sample.

        Parameters
        ----------
        X : array-like or DataFrame of shape (n, m)
            New data; a DataFrame's columns are matched by name.
        state : DriftAwareState, optional
            The previous chunk's ``result.state``; None starts a new stream.

        Returns
        -------
        Result
            ``statistics``: ``residual`` and ``level``, and ``frozen`` (the
            frozen-tag statistic ``F``, limit ``1 / frozen_ratio``) when the
            check is on; ``limits``: the residual limit and ``level_factor``
            times the level limit; ``columns``: ``index`` (the alarm index)
            and ``warming_up``; ``blame``: each variable's share of the index;
            ``rule`` ``"either"`` (with hysteresis).

        Raises
        ------
        NotFittedError, DataError
        """
        check_is_fitted(self, "residual_limit_")
        params = self._checked()
        array, index, names = as_named_array(X, list(self.feature_names_in_))
        m = array.shape[1]
        if state is not None:
            if not isinstance(state, DriftAwareState):
                raise DataError(
                    f"state must be a DriftAwareState; got {type(state).__name__}."
                )
            if state.offset_residual.shape != (m,) or state.history.shape != (
                params["order"],
                m,
            ):
                raise DataError(
                    "The state does not belong to this model (its shapes differ)."
                )
        tail = np.zeros((0, m))
        if state is not None and state.frozen_tail.shape[0]:
            tail = state.frozen_tail
            window = params["frozen_window"]
            if tail.shape[1] != m or window is None or tail.shape[0] >= window:
                raise DataError(
                    "The state does not belong to this model (its frozen-tag "
                    "tail differs)."
                )
        scored = self._smooth(self._core(), array, state, params)
        if params["frozen_window"] is not None:
            _frozen_part(self, array, tail, scored, params)
        d_r, d_l, alarm_index, alarm, blame = self._alarms(scored, state, params)
        warming = scored.warming
        factor = params["level_factor"]
        # without the backstop the level statistic is reported but never alarms
        level_limit = (
            np.finfo(np.float64).max if factor is None else factor * self.level_limit_
        )
        statistics = {"residual": d_r, "level": d_l}
        limits = {"residual": self.residual_limit_, "level": level_limit}
        exceed = {
            "residual": (d_r > self.residual_limit_) & ~warming,
            "level": (d_l > level_limit) & ~warming,
        }
        if scored.frozen is not None:
            frozen_limit = 1.0 / params["frozen_ratio"]
            statistics["frozen"] = scored.frozen
            limits["frozen"] = frozen_limit
            exceed["frozen"] = (scored.frozen > frozen_limit) & ~warming
        return Result(
            statistics=statistics,
            limits=limits,
            exceed=exceed,
            alarm=alarm,
            rule="either",
            state=scored.state,
            blame=pd.DataFrame(blame, columns=names),
            columns={"index": alarm_index, "warming_up": warming},
            index=index,
        )

    def _core(self) -> _Core:
        return _Core(
            self.mean_,
            self.scale_,
            self.ar_intercept_,
            self.ar_coef_,
            self.residual_precision_,
            self.level_precision_,
            self.residual_var_,
            self.level_var_,
        )

    # -- persistence ------------------------------------------------------------
    _ARRAYS = (
        "mean",
        "scale",
        "ar_intercept",
        "ar_coef",
        "residual_precision",
        "level_precision",
        "residual_var",
        "level_var",
        "residual_variable_limits",
        "level_variable_limits",
        "calibration_residual",
        "calibration_level",
    )

    def to_dict(self) -> dict[str, Any]:
        """Parameters and fitted arrays as JSON-able data.

        With the frozen-tag check off, its parameters and arrays are left out,
        so the model reads as one saved before the check existed (same file,
        same fingerprint).
        """
        check_is_fitted(self, "residual_limit_")
        params = self.get_params()
        frozen = params["frozen_window"] is not None
        if not frozen:
            del params["frozen_window"], params["frozen_ratio"]
        data: dict[str, Any] = {
            "params": params,
            "variables": [str(v) for v in self.feature_names_in_],
            "n_samples": int(self.n_samples_),
            "residual_limit": float(self.residual_limit_),
            "level_limit": float(self.level_limit_),
            "release_level": float(self.release_level_),
        }
        for name in self._ARRAYS:
            data[name] = getattr(self, name + "_").tolist()
        if frozen:
            data["frozen_scale"] = self.frozen_scale_.tolist()
            data["frozen_checked"] = [bool(v) for v in self.frozen_checked_]
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DriftAwareMonitor:
        """Rebuild a fitted detector from :meth:`to_dict` output (also of a model
        saved when ``release_quantile`` was named ``release``, and of one saved
        before the frozen-tag check existed: it loads with the check off)."""
        try:
            saved = cls.current_params(data["params"])
            if isinstance(saved, dict) and "frozen_window" not in saved:
                saved = {**saved, "frozen_window": None}
            detector = cls(**saved)
            params = detector._checked()
            names = [str(v) for v in data["variables"]]
            m, p = len(names), params["order"]
            shapes = {
                "ar_coef": (m, p),
                "residual_precision": (m, m),
                "level_precision": (m, m),
            }
            for name in cls._ARRAYS:
                if name.startswith("calibration"):
                    value = np.asarray(data[name], dtype=np.float64).ravel()
                else:
                    value = _array(data[name], shapes.get(name, (m,)), name)
                setattr(detector, name + "_", value)
            detector.feature_names_in_ = np.asarray(names, dtype=object)
            detector.n_features_in_ = m
            detector.n_samples_ = int(data["n_samples"])
            detector.level_limit_ = float(data["level_limit"])
            detector.release_level_ = float(data["release_level"])
            detector.n_warmup_ = p + params["window"] - 1
            if params["frozen_window"] is None:
                detector.frozen_scale_ = np.zeros(m)
                detector.frozen_checked_ = np.zeros(m, dtype=bool)
            else:
                detector.frozen_scale_ = _array(data["frozen_scale"], (m,), "scale")
                checked = np.asarray(data["frozen_checked"], dtype=bool).ravel()
                if checked.shape != (m,):
                    raise DataError(
                        f"Corrupt drift-aware model: frozen_checked has "
                        f"{checked.size} entries for {m} variables."
                    )
                detector.frozen_checked_ = checked
            detector.residual_limit_ = float(data["residual_limit"])
        except (KeyError, TypeError) as exc:
            raise DataError(f"Corrupt drift-aware model: {exc!r}.") from None
        return detector

    def summary(self) -> str:
        """One line describing the fitted model."""
        check_is_fitted(self, "residual_limit_")
        persistence = self.ar_coef_.sum(axis=1)
        wandering = [
            str(n)
            for n, s in zip(self.feature_names_in_, persistence, strict=True)
            if s > 0.9
        ]
        frozen = ""  # a model without the check reads as before
        if self.frozen_window is not None:
            unchecked = [
                str(n)
                for n, k in zip(
                    self.feature_names_in_, self.frozen_checked_, strict=True
                )
                if not k
            ]
            frozen = (
                f"; frozen-tag check over {self.frozen_window} rows at "
                f"{self.frozen_ratio:g} on {int(self.frozen_checked_.sum())} "
                f"variable(s) (not checked: {', '.join(unchecked) or 'none'})"
            )
        return (
            f"DriftAwareMonitor on {self.n_features_in_} variable(s), "
            f"AR order {self.order}, "
            f"window {self.window}, combine {self.combine}; residual limit "
            f"{self.residual_limit_:.3g}, level limit {self.level_limit_:.3g} "
            f"(x{self.level_factor}); judged mainly by innovations (Σφ > 0.9): "
            f"{', '.join(wandering) or 'none'}{frozen}"
        )
