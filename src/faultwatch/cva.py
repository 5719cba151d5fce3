"""Canonical variate analysis (CVA) monitoring, after Russell, Chiang and Braatz (2000).

:class:`CVAMonitor` is the textbook CVA monitor with fixed (F and
Jackson–Mudholkar) limits. :class:`CalibratedCVAMonitor` is faultwatch's
recommended detector for slow, autocorrelated processes such as the Tennessee
Eastman plant: the same CVA model, a short moving average of its residual
statistics, and limits set as empirical quantiles of out-of-sample statistics from
block cross-validation *within the normal training data*.

The model (all on data autoscaled with the training mean and ``ddof=1`` standard
deviation):

- past vector ``p_t = [z(t-1); ...; z(t-h)]`` and future vector
  ``f_t = [z(t); ...; z(t+h_f-1)]``;
- covariances ``Σpp, Σff, Σfp``; the scaled Hankel matrix
  ``H = Σff^{-1/2} Σfp Σpp^{-1/2} = U S Vᵀ`` (SVD; ``S`` holds the canonical
  correlations);
- state ``x_t = J p_t`` with ``J = V_kᵀ Σpp^{-1/2}`` (``k`` states) and residual
  canonical variates ``r_t = L p_t`` with ``L = V_{k+1..}ᵀ Σpp^{-1/2}``; both
  have identity covariance on the training data;
- ``T²_s = ‖x_t‖²`` (state space), ``T²_r = ‖r_t‖²`` (residual space), and
  ``Q = ‖z(t) - C x_t‖²``, the error of predicting the current sample from the
  state (``C`` by least squares on the training data).

Only the past enters ``x_t`` and ``r_t``, so every statistic at ``t`` uses samples
``<= t``: the monitor is causal and streams chunk by chunk with a
:class:`faultwatch.dynamic.LagState`.

Both are fitted on runs that live apart (the partitioned-fit hook of
:class:`~faultwatch._base.Detector`): :class:`CVAMonitor` from the merged
moments of its past/future vectors, :class:`CalibratedCVAMonitor` by folds (the
moments of every fold's training data per run, each fold's model from their
merge, the held-out statistics scored where each run is read).

May import: NumPy, pandas, :mod:`faultwatch._base`, :mod:`faultwatch._validation`,
:mod:`faultwatch.alarms`, :mod:`faultwatch.dynamic`, :mod:`faultwatch.exceptions`,
:mod:`faultwatch.moments`, :mod:`faultwatch.stats`.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from ._base import (
    Detector,
    Result,
    as_runs,
    check_columns,
    check_moments_plan,
    register_detector,
)
from ._validation import as_named_array, check_int, check_is_fitted
from .alarms import combine_alarms
from .dynamic import (
    LagExpander,
    LaggedState,
    LagState,
    explicit_lags,
    select_lags_ku,
)
from .exceptions import DataError
from .moments import (
    RunMoments,
    RunSource,
    WindowPieces,
    feed_run,
    hankel_stacks,
    merge_run_moments,
    row_ranges,
    tree_reduce,
)
from .stats import spe_limit, t2_limit

__all__ = [
    "CVA_ALARM_RULES",
    "CVAMonitor",
    "CVAState",
    "CalibratedCVAMonitor",
    "CalibratedCVAState",
]

#: Statistics a :class:`CVAMonitor` alarm may be raised on, and the rule of
#: :func:`faultwatch.alarms.combine_alarms` each stands for.
_CVA_RULES = {
    "t2s": "t2_states",
    "t2r": "t2_residual",
    "q": "q",
    "t2r-or-q": "t2_residual-or-q",
    "any": "any",
}
CVA_ALARM_RULES = tuple(_CVA_RULES)

#: Eigenvalues of Σpp or Σff below this share of the largest are floored there
#: before the inverse square root (a rank-deficient covariance stays finite).
_EIGEN_FLOOR = 1e-12


def inverse_sqrt(covariance: np.ndarray) -> np.ndarray:
    """``Σ^{-1/2}`` of a symmetric covariance, its eigenvalues floored at
    ``1e-12`` of the largest (collinear variables stay finite)."""
    eigenvalues, vectors = np.linalg.eigh(covariance)
    floor = _EIGEN_FLOOR * max(float(eigenvalues.max()), 1e-300)
    eigenvalues = np.maximum(eigenvalues, floor)
    return (vectors / np.sqrt(eigenvalues)) @ vectors.T


def _as_array(
    X: object, names: list[str] | None
) -> tuple[np.ndarray, pd.Index | None, list[str]]:
    return as_named_array(X, names)  # type: ignore[return-value]


def _run_blocks(n: int, folds: int) -> list[tuple[int, int] | None]:
    """The contiguous cross-validation blocks of a run of ``n`` rows.

    ``np.array_split`` of the row numbers into ``folds`` blocks: block ``f`` as
    ``(start, stop)``, or None when the run is too short to have one.
    """
    blocks: list[tuple[int, int] | None] = []
    for block in np.array_split(np.arange(n), folds):
        blocks.append(None if block.size == 0 else (int(block[0]), int(block[-1]) + 1))
    return blocks


def _held_out_history(start: int, past: int, window: int) -> int:
    """First row a held-out block starting at ``start`` is scored from."""
    return max(0, start - past - window + 1)


def _held_out_smoothed(
    model: CVAMonitor, rows: np.ndarray, start: int, window: int
) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed held-out ``T²_r`` and ``Q`` of one block (calibration values).

    Parameters
    ----------
    model : CVAMonitor
        The fold's model (fitted without the block).
    rows : ndarray of shape (n, m)
        The run from :func:`_held_out_history` to the block's end.
    start : int
        Where the block starts within ``rows``.
    window : int
        Moving-average length.

    Returns
    -------
    t2_residual, q : ndarray
        The moving averages of the windows that end inside the block.
    """
    _, t2r, qs, warming, _, _ = model.statistics(rows)
    live = ~warming
    values = np.column_stack([t2r, qs])[live]
    smooth = np.column_stack([_moving_average(values[:, j], window) for j in range(2)])
    # keep the windows that end inside the held-out block
    ends = np.flatnonzero(live)[window - 1 :]
    inside = ends >= start
    return smooth[inside, 0], smooth[inside, 1]


def block_folds(
    arrays: list[np.ndarray],
    names: list[str],
    folds: int,
    gap: int,
    lags: int,
    n_states: int,
) -> Iterator[tuple[CVAMonitor, list[np.ndarray], list[tuple[np.ndarray, int, int]]]]:
    """Contiguous block cross-validation over runs, for calibrating limits.

    Fold ``f`` holds out block ``f`` of every run; a CVA model with the given
    lags and states is fitted on the rest of every run, leaving ``gap`` rows
    out on each side of each held-out block (so no past/future pair overlaps
    it). Yields the model, its training segments and the held-out
    ``(run, start, stop)`` blocks.
    """
    splits = [_run_blocks(a.shape[0], folds) for a in arrays]
    for fold in range(folds):
        segments = []
        held_out = []
        for array, blocks in zip(arrays, splits, strict=True):
            n = array.shape[0]
            block = blocks[fold]
            if block is None:
                segments.append(array)
                continue
            start, stop = block
            segments += [array[: max(0, start - gap)], array[min(n, stop + gap) :]]
            held_out.append((array, start, stop))
        segments = [s for s in segments if s.shape[0] > 0]
        model = CVAMonitor(lags=lags, n_states=n_states).fit_segments(segments, names)
        yield model, segments, held_out


@dataclass(frozen=True)
class _CVAScores:
    blame: np.ndarray
    t2_states: np.ndarray
    t2_residual: np.ndarray
    q: np.ndarray
    errors: np.ndarray
    warming_up: np.ndarray
    state: CVAState
    index: pd.Index | None


def runs_as_arrays(X: object) -> tuple[list[np.ndarray], list[str]]:
    """Training runs as arrays with one set of variable names."""
    runs = as_runs(X)
    array, _, names = _as_array(runs[0], None)
    arrays = [array]
    for number, run in enumerate(runs[1:], start=1):
        if isinstance(run, pd.DataFrame):
            check_columns([str(c) for c in run.columns], names, source=f"run {number}")
        arrays.append(_as_array(run, names)[0])
    return arrays, names


class CVAState(LaggedState):
    """Stream state of a :class:`CVAMonitor`: the last ``h`` autoscaled rows."""


@register_detector
class CVAMonitor(Detector):
    """Canonical variate analysis monitor (Russell, Chiang and Braatz 2000).

    Parameters
    ----------
    lags : int or "ku", default "ku"
        Past horizon ``h`` (rows in the past vector). ``"ku"`` chooses it from
        the training data with :func:`faultwatch.dynamic.select_lags_ku`
        (at least 1).
    future_lags : int or None, default None
        Future horizon ``h_f``; None uses ``h``.
    n_states : int or "auto", default "auto"
        Number of states ``k``. ``"auto"``: the canonical correlations that are
        at least ``state_threshold`` (at least 1, at most ``h m - 1``).
    state_threshold : float, default 0.9
        Threshold of the ``"auto"`` rule.
    confidence : float, default 0.99
        Confidence of the fixed limits.
    alarm_rule : {"t2s", "t2r", "q", "t2r-or-q", "any"}, default "any"
        Which statistic raises :attr:`Result.alarm`.

    Attributes
    ----------
    mean_, scale_ : ndarray of shape (m,)
        Autoscaling.
    lags_, future_lags_, n_states_ : int
    lag_selection_ : LagSelection or None
        The Ku et al. outcome when ``lags="ku"``.
    canonical_correlations_ : ndarray
        Singular values of the scaled Hankel matrix, decreasing.
    state_matrix_ : ndarray of shape (k, h m)
        ``J``.
    residual_matrix_ : ndarray of shape (h m - k, h m)
        ``L``.
    output_matrix_ : ndarray of shape (k, m)
        ``C``: least-squares prediction of ``z(t)`` from the state.
    t2_states_limit_, t2_residual_limit_, q_limit_ : float
        ``T²_s`` and ``T²_r`` limits by eq. (3.11) with ``a = k`` and
        ``a = h m - k`` and ``n`` the number of past/future pairs; ``Q`` by
        Jackson–Mudholkar (3.13) on the eigenvalues of the training
        prediction-error covariance (Q is a weighted sum of χ²₁ variables with
        exactly those weights).
    n_samples_, n_pairs_, n_features_in_ : int
    feature_names_in_ : list of str

    Notes
    -----
    Russell et al. define ``T²_s`` and ``T²_r`` as here; for ``Q`` they use a
    residual of the past vector, which in the whitened space carries the same
    information as ``T²_r``. We take the state-space prediction error of the
    current sample instead, a residual that is not a function of ``T²_r``.
    The ``"auto"`` state rule is ours; Russell et al. chose ``k`` by AIC.

    References
    ----------
    E. L. Russell, L. H. Chiang and R. D. Braatz, "Fault detection in industrial
    processes using canonical variate analysis and dynamic principal component
    analysis", Chemometrics and Intelligent Laboratory Systems 51 (2000) 81-93.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> A = np.array([[0.9, 0.2], [-0.1, 0.7]])
    >>> C = rng.normal(size=(5, 2))
    >>> x, Y = np.zeros(2), np.empty((1000, 5))
    >>> for t in range(1000):
    ...     x = A @ x + rng.normal(size=2)
    ...     Y[t] = C @ x + 0.1 * rng.normal(size=5)
    >>> monitor = CVAMonitor(lags=2).fit(Y[:600])
    >>> biased = Y[600:] + [0.0, 0.0, 0.0, 1.0, 0.0]   # sensor 3 reads 1.0 high
    >>> bool(monitor.evaluate(biased).alarm.mean() > 0.9)
    True
    """

    def __init__(
        self,
        lags: int | str = "ku",
        *,
        future_lags: int | None = None,
        n_states: int | str = "auto",
        state_threshold: float = 0.9,
        confidence: float = 0.99,
        alarm_rule: str = "any",
    ) -> None:
        self.lags = lags
        self.future_lags = future_lags
        self.n_states = n_states
        self.state_threshold = state_threshold
        self.confidence = confidence
        self.alarm_rule = alarm_rule

    method = "cva"
    state_type = CVAState
    fitted_attribute = "state_matrix_"

    # -- fitting ----------------------------------------------------------------
    def fit(self, X: object, y: object = None) -> CVAMonitor:
        """Learn the CVA model and its limits from normal training data.

        Parameters
        ----------
        X : array-like or DataFrame of shape (n_samples, n_features), or a list
            Fault-free data, oldest row first; a list of runs is fitted without
            any past/future pair spanning two runs.
        y : ignored

        Returns
        -------
        self

        Raises
        ------
        DataError
            NaN/inf, a constant variable, bad parameters, or too few samples
            for the horizons and the number of states.
        """
        arrays, names = runs_as_arrays(X)
        return self.fit_segments(arrays, names)

    def fit_segments(self, segments: list[np.ndarray], names: list[str]) -> CVAMonitor:
        """Fit on one or more contiguous segments (no past/future pair spans two)."""
        if self.alarm_rule not in _CVA_RULES:
            raise DataError(
                f"Unknown alarm rule {self.alarm_rule!r}; expected one of "
                f"{CVA_ALARM_RULES}."
            )
        joined = np.vstack(segments)
        m = joined.shape[1]
        mean = joined.mean(axis=0)
        scale = joined.std(axis=0, ddof=1) if joined.shape[0] > 1 else np.zeros(m)
        constant = scale <= 1e-12 * np.maximum(1.0, np.abs(mean))
        if constant.any():
            bad = [names[i] for i in np.flatnonzero(constant)]
            raise DataError(
                f"Variable(s) {bad} are constant in the training data, so they cannot "
                "be autoscaled. Remove them."
            )
        self.lag_selection_ = None
        if self.lags == "ku":
            self.lag_selection_ = select_lags_ku(joined)
            past = max(1, self.lag_selection_.lags)
        elif isinstance(self.lags, int | np.integer) and not isinstance(
            self.lags, bool
        ):
            past = int(self.lags)
            if past < 1:
                raise DataError(f"lags must be at least 1 for CVA; got {past}.")
        else:
            raise DataError(
                f"lags must be a positive integer or 'ku'; got {self.lags!r}."
            )
        future = past if self.future_lags is None else int(self.future_lags)
        if future < 1:
            raise DataError(f"future_lags must be at least 1; got {future}.")
        scaled = [(s - mean) / scale for s in segments]
        pairs = [
            hankel_stacks(z, past, future)
            for z in scaled
            if z.shape[0] >= past + future
        ]
        n_pairs = sum(p.shape[0] for p, _ in pairs)
        dim = past * m
        if n_pairs <= dim + 1:
            raise DataError(
                f"CVA with {past} past lag(s) of {m} variables needs more than "
                f"{dim + 1} past/future pairs; the data give {n_pairs}. Use more "
                "data or fewer lags."
            )
        P = np.vstack([p for p, _ in pairs])
        F = np.vstack([f for _, f in pairs])
        s_pp = P.T @ P / (n_pairs - 1)
        s_ff = F.T @ F / (n_pairs - 1)
        s_fp = F.T @ P / (n_pairs - 1)
        correlations, k, J, L = self._canonical_directions(s_pp, s_ff, s_fp, dim)
        states = P @ J.T
        current = F[:, :m]
        C, *_ = np.linalg.lstsq(states, current, rcond=None)
        errors = current - states @ C
        error_eigenvalues = np.linalg.eigvalsh(errors.T @ errors / (n_pairs - 1))
        self.mean_ = mean
        self.scale_ = scale
        self.lags_ = past
        self.future_lags_ = future
        self.n_states_ = k
        self.canonical_correlations_ = correlations
        self.state_matrix_ = J
        self.residual_matrix_ = L
        self.output_matrix_ = C
        self.n_samples_ = int(joined.shape[0])
        self.n_pairs_ = int(n_pairs)
        self.n_features_in_ = m
        self.feature_names_in_ = list(names)
        self.t2_states_limit_ = t2_limit(k, n_pairs, self.confidence)
        self.t2_residual_limit_ = t2_limit(dim - k, n_pairs, self.confidence)
        self.q_limit_ = spe_limit(error_eigenvalues[::-1], self.confidence)
        return self

    # -- the partitioned-fit hook (Detector.partitioned_fit) -------------------------
    partitioned_fit = "moments"

    def moments_plan(self) -> tuple[str, int, int]:
        """The moments of the past/future vectors: ``("pairs", lags, future)``.

        Raises
        ------
        DataError
            ``lags="ku"`` (chosen from the data in one place) or bad horizons.
        """
        lags = explicit_lags(self.lags, minimum=1, fit="moments", example=2)
        future = lags if self.future_lags is None else int(self.future_lags)
        if future < 1:
            raise DataError(f"future_lags must be at least 1; got {future}.")
        return "pairs", lags, future

    def fit_run_moments(self, moments: RunMoments) -> CVAMonitor:
        """Fit from merged :class:`~faultwatch.moments.RunMoments` of kind
        ``"pairs"``: the covariances of the autoscaled past/future vectors, the
        output matrix ``C`` by the normal equations (equal to the least squares
        of :meth:`fit`, since the states are white); equals :meth:`fit` on the
        runs to rounding. Returns self."""
        check_moments_plan(self, moments)
        if self.alarm_rule not in _CVA_RULES:
            raise DataError(
                f"Unknown alarm rule {self.alarm_rule!r}; expected one of "
                f"{CVA_ALARM_RULES}."
            )
        names = list(moments.names)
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
        correlations, k, J, L = self._canonical_directions(s_pp, s_ff, s_fp, dim)
        gram = J @ s_pp @ J.T  # covariance of the states
        cross = J @ s_fp[:m].T  # states x current sample
        C = np.linalg.solve(gram, cross)
        errors = s_ff[:m, :m] - cross.T @ C
        error_eigenvalues = np.linalg.eigvalsh((errors + errors.T) / 2)
        self.mean_ = mean
        self.scale_ = scale
        self.lag_selection_ = None
        self.lags_ = past
        self.future_lags_ = future
        self.n_states_ = k
        self.canonical_correlations_ = correlations
        self.state_matrix_ = J
        self.residual_matrix_ = L
        self.output_matrix_ = C
        self.n_samples_ = int(rows.n)
        self.n_pairs_ = int(n_pairs)
        self.n_features_in_ = m
        self.feature_names_in_ = list(names)
        self.t2_states_limit_ = t2_limit(k, n_pairs, self.confidence)
        self.t2_residual_limit_ = t2_limit(dim - k, n_pairs, self.confidence)
        self.q_limit_ = spe_limit(error_eigenvalues[::-1], self.confidence)
        return self

    def _canonical_directions(
        self, s_pp: np.ndarray, s_ff: np.ndarray, s_fp: np.ndarray, dim: int
    ) -> tuple[np.ndarray, int, np.ndarray, np.ndarray]:
        """Canonical correlations of future on past and the state projections.

        The SVD of ``S_ff^-1/2 S_fp S_pp^-1/2`` (Russell et al. 2000): returns the
        correlations, the number of states ``k``, ``J`` (the first ``k`` past
        directions) and ``L`` (the rest), both applied after ``S_pp^-1/2``.
        """
        w_p = inverse_sqrt(s_pp)
        w_f = inverse_sqrt(s_ff)
        _, correlations, vt = np.linalg.svd(w_f @ s_fp @ w_p)
        v = vt.T
        k = self._choose_states(correlations, dim)
        return correlations, k, v[:, :k].T @ w_p, v[:, k:].T @ w_p

    def _choose_states(self, correlations: np.ndarray, dim: int) -> int:
        rule = self.n_states
        if rule == "auto":
            threshold = float(self.state_threshold)
            if not 0.0 < threshold < 1.0:
                raise DataError(f"state_threshold must lie in (0, 1); got {threshold}.")
            k = int(np.sum(correlations >= threshold))
            return int(min(max(k, 1), dim - 1))
        if isinstance(rule, bool) or not isinstance(rule, int | np.integer):
            raise DataError(
                f"n_states must be a positive integer or 'auto'; got {rule!r}."
            )
        if not 1 <= rule <= dim - 1:
            raise DataError(
                f"n_states={rule} must lie in [1, {dim - 1}] (the past vector has "
                f"{dim} entries and one residual direction is needed)."
            )
        return int(rule)

    # -- scoring ----------------------------------------------------------------
    def _score(self, X: object, state: CVAState | None) -> _CVAScores:
        check_is_fitted(self, "state_matrix_")
        array, index, _ = _as_array(X, self.feature_names_in_)
        Z = (array - self.mean_) / self.scale_
        expander = LagExpander(self.lags_, order="time")
        lagged = expander.transform(Z, state=None if state is None else state.lag)
        m = self.n_features_in_
        current = lagged.values[:, :m]
        past = lagged.values[:, m:]
        states = past @ self.state_matrix_.T
        residual = past @ self.residual_matrix_.T
        errors = current - states @ self.output_matrix_
        return _CVAScores(
            blame=self.bias_blame(residual, errors),
            t2_states=np.einsum("ij,ij->i", states, states),
            t2_residual=np.einsum("ij,ij->i", residual, residual),
            q=np.einsum("ij,ij->i", errors, errors),
            errors=errors,
            warming_up=lagged.warming_up,
            state=CVAState(lagged.state),
            index=index,
        )

    def bias_blame(self, residual: np.ndarray, errors: np.ndarray) -> np.ndarray:
        """Reconstruction-based contribution of a persistent bias on each variable.

        A bias ``β`` on variable ``j`` moves the current sample by ``β ξ_j`` and
        every lag of the past by the same (``β s_j``). So the residual canonical
        variates move along ``g_j = L s_j`` and the prediction error along
        ``d_j = ξ_j - Cᵀ J s_j``. The blame of ``j`` is how much ``T²_r`` and
        ``Q`` fall, each relative to its limit, when that bias is reconstructed
        (Alcala & Qin 2009, with the fault's signature as direction):
        ``(g_jᵀ r)² / (g_jᵀ g_j) / l_r + (d_jᵀ e)² / (d_jᵀ d_j) / l_q``. A sensor
        fault that the past carries into the other predictions is so blamed on
        its own sensor.
        """
        m = self.n_features_in_
        stacked = np.tile(np.eye(m), (self.lags_, 1))  # s_j as columns
        total = np.zeros((errors.shape[0], m))
        parts = (
            (residual, self.residual_matrix_ @ stacked, self.t2_residual_limit_),
            (
                errors,
                np.eye(m) - self.output_matrix_.T @ (self.state_matrix_ @ stacked),
                self.q_limit_,
            ),
        )
        for values, directions, limit in parts:
            norms = np.einsum("ij,ij->j", directions, directions)
            norms = np.where(norms > 1e-12 * max(norms.max(), 1e-300), norms, np.inf)
            total += (values @ directions) ** 2 / norms / limit
        return total

    def statistics(
        self, X: object, *, state: CVAState | None = None
    ) -> tuple[
        np.ndarray, np.ndarray, np.ndarray, np.ndarray, CVAState, pd.Index | None
    ]:
        """``T²_s``, ``T²_r``, ``Q``, warm-up flags, new state and index of ``X``."""
        s = self._score(X, state)
        return s.t2_states, s.t2_residual, s.q, s.warming_up, s.state, s.index

    def evaluate(self, X: object, *, state: CVAState | None = None) -> Result:
        """Statistics, limits and alarms of each sample of ``X``.

        Parameters
        ----------
        X : array-like or DataFrame of shape (n, m)
            Rows to score, continuing the stream of ``state`` if given.
        state : CVAState, optional
            The previous chunk's ``result.state``; chunked calls equal one call.

        Returns
        -------
        Result
            Statistics ``t2_states``, ``t2_residual``, ``q``; column
            ``warming_up`` (the first ``h`` rows of a stream, whose past is
            edge-padded: no alarms); blame: the reconstruction-based
            contribution of a bias on each variable to ``T²_r`` and ``Q``.
        """
        s = self._score(X, state)
        live = ~s.warming_up
        statistics = {"t2_states": s.t2_states, "t2_residual": s.t2_residual, "q": s.q}
        limits = {
            "t2_states": self.t2_states_limit_,
            "t2_residual": self.t2_residual_limit_,
            "q": self.q_limit_,
        }
        exceed = {name: (statistics[name] > limits[name]) & live for name in statistics}
        return Result(
            statistics=statistics,
            limits=limits,
            exceed=exceed,
            alarm=combine_alarms(exceed, _CVA_RULES[self.alarm_rule]),
            rule=self.alarm_rule,
            state=s.state,
            blame=pd.DataFrame(s.blame, columns=self.feature_names_in_),
            columns={"warming_up": s.warming_up},
            index=s.index,
        )

    def summary(self) -> str:
        """One line describing the fitted model."""
        self.check_fitted()
        return (
            f"CVA on {self.n_features_in_} variables and {self.n_samples_} samples: "
            f"{self.lags_} lag(s), {self.n_states_} state(s)"
        )

    # -- persistence ------------------------------------------------------------
    _ARRAYS = (
        "mean_",
        "scale_",
        "canonical_correlations_",
        "state_matrix_",
        "residual_matrix_",
        "output_matrix_",
    )
    _SCALARS = (
        "lags_",
        "future_lags_",
        "n_states_",
        "n_samples_",
        "n_pairs_",
        "n_features_in_",
        "t2_states_limit_",
        "t2_residual_limit_",
        "q_limit_",
    )

    def to_dict(self) -> dict[str, Any]:
        """Parameters and fitted arrays as plain JSON-able data."""
        self.check_fitted()
        data: dict[str, Any] = {
            "params": self.get_params(),
            "variables": list(self.feature_names_in_),
            "lag_selection": None
            if self.lag_selection_ is None
            else self.lag_selection_.to_dict(),
        }
        for name in self._ARRAYS:
            data[name.rstrip("_")] = getattr(self, name).tolist()
        for name in self._SCALARS:
            data[name.rstrip("_")] = getattr(self, name)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CVAMonitor:
        """Rebuild a fitted monitor from :meth:`to_dict` output."""
        monitor = cls(**data["params"])
        monitor.feature_names_in_ = [str(v) for v in data["variables"]]
        monitor.lag_selection_ = None
        if data.get("lag_selection") is not None:
            from .dynamic import LagSelection

            monitor.lag_selection_ = LagSelection.from_dict(data["lag_selection"])
        for name in cls._ARRAYS:
            setattr(monitor, name, np.asarray(data[name.rstrip("_")], dtype=np.float64))
        for name in cls._SCALARS:
            value = data[name.rstrip("_")]
            setattr(
                monitor, name, float(value) if name.endswith("limit_") else int(value)
            )
        m, k = monitor.n_features_in_, monitor.n_states_
        dim = monitor.lags_ * m
        if monitor.state_matrix_.shape != (k, dim) or monitor.output_matrix_.shape != (
            k,
            m,
        ):
            raise DataError("Corrupt CVAMonitor: matrix shapes do not match.")
        return monitor

    def config(self) -> dict[str, Any]:
        """Fitted settings as JSON-able data (for reports)."""
        check_is_fitted(self, "state_matrix_")
        return {
            "lags": self.lags_,
            "future_lags": self.future_lags_,
            "n_states": self.n_states_,
            "lag_selection": None
            if self.lag_selection_ is None
            else self.lag_selection_.to_dict(),
            "confidence": self.confidence,
            "t2_states_limit": self.t2_states_limit_,
            "t2_residual_limit": self.t2_residual_limit_,
            "q_limit": self.q_limit_,
            "n_pairs": self.n_pairs_,
        }


# ----------------------------------------------------------------------------
# The calibrated, smoothed detector
# ----------------------------------------------------------------------------
# ---------------------------------------------------------------------------
# the passes of CalibratedCVAMonitor.fit_folds (tasks run where a run is read)
# ---------------------------------------------------------------------------


def _run_fold_moments(
    batches: Iterator[np.ndarray],
    names: tuple[str, ...],
    n: int,
    past: int,
    folds: int,
    gap: int,
) -> tuple[RunMoments, list[RunMoments]]:
    """One run's share of the cross-validation, in one pass over the run.

    Fold ``f`` holds out block ``f`` of every run (:func:`_run_blocks`) and is
    fitted on the rest of every run, leaving out ``gap`` rows on each side of
    the block and no past/future pair across the cut. The windows are
    accumulated in pieces between the cuts, so every fold's moments are merges
    (no subtraction).

    Returns
    -------
    total : RunMoments
        Kind ``"pairs"``, of the whole run.
    training : list of RunMoments
        Per fold, the run's training part (the whole run when it is too short to
        have a block ``f``).
    """
    future = past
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
    rows = WindowPieces(1, row_cuts)
    windows = WindowPieces(
        width, window_cuts, lambda z: np.hstack(hankel_stacks(z, past, future))
    )
    feed_run(batches, n, [rows, windows])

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


def _merge_fold_moments(a: tuple, b: tuple) -> tuple[RunMoments, list[RunMoments]]:
    return merge_run_moments(a[0], b[0]), [
        merge_run_moments(x, y) for x, y in zip(a[1], b[1], strict=True)
    ]


def _fit_fold_models(
    root: tuple, detector: CalibratedCVAMonitor, past: int
) -> tuple[CVAMonitor, list[CVAMonitor]]:
    """The full CVA model and each fold's (same lags and states)."""
    total, training = root
    cva = CVAMonitor(
        lags=past, n_states=detector.n_states, alarm_rule="t2r-or-q"
    ).fit_run_moments(total)
    k = cva.n_states_
    models = [CVAMonitor(lags=past, n_states=k).fit_run_moments(t) for t in training]
    return cva, models


def _run_held_out(
    batches: Iterator[np.ndarray],
    n: int,
    models: list[CVAMonitor],
    past: int,
    window: int,
    folds: int,
) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """The smoothed held-out statistics of each of this run's blocks."""
    blocks = [
        (f, _held_out_history(b[0], past, window), b[0], b[1])
        for f, b in enumerate(_run_blocks(n, folds))
        if b is not None
    ]
    ranges = [(h, stop) for _, h, _, stop in blocks]
    out = {}
    reader = row_ranges(batches, ranges)
    for (f, history, start, _), rows in zip(blocks, reader, strict=True):
        out[f] = _held_out_smoothed(models[f], rows, start - history, window)
    return out


def _moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Mean of each full window of ``values`` (length ``len - window + 1``).

    Each window is summed on its own, so the result does not depend on how a
    stream was chunked.
    """
    if values.size < window:
        return np.empty(0)
    return np.lib.stride_tricks.sliding_window_view(values, window).sum(axis=1) / window


@dataclass
class CalibratedCVAState:
    """Stream state of a :class:`CalibratedCVAMonitor`.

    Attributes
    ----------
    cva : CVAState
        The CVA lag buffer.
    n_seen : int
        Rows processed so far.
    recent : ndarray of shape (k, 2)
        The last ``window - 1`` (or fewer) live ``(T²_r, Q)`` values.
    """

    cva: CVAState
    n_seen: int = 0
    recent: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {
            "cva": self.cva.to_dict(),
            "n_seen": self.n_seen,
            "recent": self.recent.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CalibratedCVAState:
        """Inverse of :meth:`to_dict`."""
        try:
            recent = np.asarray(data["recent"], dtype=np.float64).reshape(-1, 2)
            return cls(CVAState.from_dict(data["cva"]), int(data["n_seen"]), recent)
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"Corrupt calibrated-CVA state: {exc!r}.") from None


@register_detector
class CalibratedCVAMonitor(Detector):
    """CVA with smoothed residual statistics and cross-validated limits.

    Everything is learnt from the normal training data passed to :meth:`fit`:

    1. the CVA model (:class:`CVAMonitor`: lags by Ku et al., states by the
       ``"auto"`` rule);
    2. out-of-sample statistics by contiguous block cross-validation: the
       training record is cut into ``n_folds`` blocks; for each block a CVA model
       with the same lags and states is fitted on the other blocks (leaving
       out ``gap`` rows on each side of the held-out block, so no past/future
       pair overlaps it) and scores the block, with the rows just before it as
       history;
    3. the moving average of ``T²_r`` and ``Q`` over ``window`` samples of each
       held-out block; the limit of each is its ``quantile`` among the pooled
       held-out values, and the limit of the combined index
       ``max(T²_r,smooth / l_r, Q_smooth / l_q)`` is again its ``quantile``.

    Held-out statistics come from models fitted on less data than the final
    one, so they are, if anything, larger than the final model's on new normal
    data: the limits err on the conservative side.

    Parameters
    ----------
    lags : int or "ku", default "ku"
        Past and future horizon of the CVA model.
    n_states : int or "auto", default "auto"
        CVA states (see :class:`CVAMonitor`).
    window : int, default 10
        Moving-average length in samples (30 min on the Tennessee Eastman
        data). 1 means no smoothing.
    n_folds : int, default 5
        Cross-validation blocks.
    quantile : float, default 0.99
        Quantile of the held-out statistics used as limits; the expected
        false-alarm rate of the combined index is about ``1 - quantile``.

    Attributes
    ----------
    cva_ : CVAMonitor
        The model fitted on all training data.
    t2_residual_limit_, q_limit_ : float
        Calibrated limits of the smoothed statistics.
    limit_ : float
        Limit of the combined index.
    calibration_index_ : ndarray
        Held-out combined index values (for trade-off curves).
    n_warmup_ : int
        ``lags + window - 1``.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> A = np.array([[0.9, 0.2], [-0.1, 0.7]])
    >>> C = rng.normal(size=(5, 2))
    >>> x, Y = np.zeros(2), np.empty((1000, 5))
    >>> for t in range(1000):
    ...     x = A @ x + rng.normal(size=2)
    ...     Y[t] = C @ x + 0.1 * rng.normal(size=5)
    >>> detector = CalibratedCVAMonitor(lags=2, window=5).fit(Y[:600])
    >>> biased = Y[600:] + [0.0, 0.0, 0.0, 0.5, 0.0]
    >>> bool(detector.evaluate(biased).alarm.mean() > 0.9)
    True
    """

    def __init__(
        self,
        *,
        lags: int | str = "ku",
        n_states: int | str = "auto",
        window: int = 10,
        n_folds: int = 5,
        quantile: float = 0.99,
    ) -> None:
        self.lags = lags
        self.n_states = n_states
        self.window = window
        self.n_folds = n_folds
        self.quantile = quantile

    method = "calibrated-cva"
    state_type = CalibratedCVAState
    fitted_attribute = "limit_"

    def _check_params(self) -> tuple[int, int, float]:
        window = check_int(self.window, "window", 1)
        folds = check_int(self.n_folds, "n_folds", 2)
        q = float(self.quantile)
        if not 0.0 < q <= 1.0:
            raise DataError(f"quantile must lie in (0, 1]; got {q}.")
        return int(window), int(folds), q

    def fit(self, X: object, y: object = None) -> CalibratedCVAMonitor:
        """Fit the CVA model and calibrate the limits by block cross-validation.

        Parameters
        ----------
        X : array-like or DataFrame of shape (n_samples, n_features)
            Normal operating data only, oldest row first.
        y : ignored

        Returns
        -------
        self

        Raises
        ------
        DataError
            Bad parameters or data, or blocks too short for the model.
        """
        window, folds, _ = self._check_params()
        arrays, names = runs_as_arrays(X)
        cva = CVAMonitor(lags=self.lags, n_states=self.n_states, alarm_rule="t2r-or-q")
        cva.fit_segments(arrays, names)
        past, k = cva.lags_, cva.n_states_
        gap = 2 * past + window
        held_r: list[np.ndarray] = []
        held_q: list[np.ndarray] = []
        for model, _, held_out in block_folds(arrays, names, folds, gap, past, k):
            for array, start, stop in held_out:
                history = _held_out_history(start, past, window)
                r, qs = _held_out_smoothed(
                    model, array[history:stop], start - history, window
                )
                held_r.append(r)
                held_q.append(qs)
        return self._calibrate(cva, np.concatenate(held_r), np.concatenate(held_q))

    # -- the partitioned-fit hook (Detector.partitioned_fit) -------------------------
    partitioned_fit = "folds"

    def fold_plan(self) -> dict[str, Any]:
        """The checked parameters of a fit by folds: ``past``, ``window``,
        ``folds`` and ``gap``.

        Raises
        ------
        DataError
            ``lags="ku"`` (chosen from the data in one place) or a bad parameter.
        """
        past = explicit_lags(self.lags, minimum=1, fit="partitions", example=3)
        window, folds, _ = self._check_params()
        return {
            "past": past,
            "window": window,
            "folds": folds,
            "gap": 2 * past + window,
        }

    def fit_folds(self, runs: RunSource) -> CalibratedCVAMonitor:
        """Fit by folds over runs that live apart, in three passes: the row
        counts (which fix the blocks); per run the moments of the run and of
        its part of every fold's training data, from whose merge the full
        model and each fold's are fitted; per run the smoothed held-out
        statistics of its blocks. Equals :meth:`fit` on the runs to rounding.

        Parameters
        ----------
        runs : faultwatch.moments.RunSource

        Returns
        -------
        self
        """
        plan = self.fold_plan()
        past, window, folds, gap = (
            plan["past"],
            plan["window"],
            plan["folds"],
            plan["gap"],
        )
        counts, names = runs.sizes()
        leaves = runs.map(
            _run_fold_moments, [(names, n, past, folds, gap) for n in counts]
        )
        root = tree_reduce(leaves, lambda a, b: runs.call(_merge_fold_moments, a, b))
        ((cva, models),) = runs.compute(runs.call(_fit_fold_models, root, self, past))
        shared = runs.share(models)
        outs = runs.compute(
            *runs.map(_run_held_out, [(n, shared, past, window, folds) for n in counts])
        )
        r_all, q_all = [], []
        for fold in range(folds):
            for out in outs:
                if fold in out:
                    r_all.append(out[fold][0])
                    q_all.append(out[fold][1])
        return self._calibrate(cva, np.concatenate(r_all), np.concatenate(q_all))

    @property
    def n_training_rows_(self) -> int:
        """The rows its CVA model was fitted on."""
        self.check_fitted()
        return int(self.cva_.n_samples_)

    def _calibrate(
        self, cva: CVAMonitor, r_all: np.ndarray, q_all: np.ndarray
    ) -> CalibratedCVAMonitor:
        """Set the limits from the pooled held-out values (fold-major order)."""
        _, _, q = self._check_params()
        window = int(self.window)
        past = cva.lags_
        if r_all.size < 10:
            raise DataError(
                f"Only {r_all.size} held-out values for calibration; use more "
                "training data, fewer folds or a shorter window."
            )
        self.cva_ = cva
        self.t2_residual_limit_ = float(np.quantile(r_all, q))
        self.q_limit_ = float(np.quantile(q_all, q))
        combined = np.maximum(r_all / self.t2_residual_limit_, q_all / self.q_limit_)
        self.calibration_t2_residual_ = r_all
        self.calibration_q_ = q_all
        self.calibration_index_ = combined
        self.limit_ = float(np.quantile(combined, q))
        self.n_warmup_ = past + window - 1
        self.n_features_in_ = cva.n_features_in_
        self.feature_names_in_ = cva.feature_names_in_
        return self

    def evaluate(self, X: object, *, state: CalibratedCVAState | None = None) -> Result:
        """Smoothed statistics, combined index and alarms of each sample.

        Parameters
        ----------
        X : array-like or DataFrame of shape (n, m)
        state : CalibratedCVAState, optional
            The previous chunk's ``result.state``; chunked calls equal one call.

        Returns
        -------
        Result
            Statistic ``combined`` = ``max(T²_r,smooth / l_r, Q_smooth / l_q)``
            against the calibrated limit; columns ``t2_residual``, ``q`` (raw),
            ``t2_residual_smooth``, ``q_smooth`` (moving averages over the last
            ``window`` live samples, over the samples available while warming
            up) and ``warming_up`` (the first ``h + window - 1`` rows of a
            stream: no alarms); blame as :meth:`CVAMonitor.evaluate`.
        """
        check_is_fitted(self, "limit_")
        window = int(self.window)
        if state is None:
            state = CalibratedCVAState(CVAState(LagState(self.cva_.lags_)))
        scores = self.cva_._score(X, state.cva)
        t2r, q, warming = scores.t2_residual, scores.q, scores.warming_up
        n = q.size
        raw = np.column_stack([t2r, q])
        live = ~warming
        joined = np.vstack([state.recent, raw[live]])
        offset = state.recent.shape[0]
        smooth = raw.copy()  # warm-up rows keep their raw values
        if joined.shape[0]:
            # average over the last `window` live values (fewer at a stream's start)
            sums = np.zeros_like(joined)
            if joined.shape[0] >= window:
                full = np.lib.stride_tricks.sliding_window_view(joined, window, axis=0)
                sums[window - 1 :] = full.sum(axis=2)
            for i in range(min(window - 1, joined.shape[0])):
                sums[i] = joined[: i + 1].sum(axis=0)
            counts = np.minimum(np.arange(1, joined.shape[0] + 1), window)
            averages = sums / counts[:, None]
            smooth[live] = averages[offset:]
        combined = np.maximum(
            smooth[:, 0] / self.t2_residual_limit_, smooth[:, 1] / self.q_limit_
        )
        position = state.n_seen + np.arange(n)
        warm = position < self.n_warmup_
        alarm = (combined > self.limit_) & ~warm
        keep = min(window - 1, joined.shape[0])
        new_recent = joined[joined.shape[0] - keep :] if keep else np.empty((0, 2))
        new_state = CalibratedCVAState(
            scores.state, state.n_seen + n, new_recent.copy()
        )
        return Result(
            statistics={"combined": combined},
            limits={"combined": self.limit_},
            exceed={"combined": alarm},
            alarm=alarm,
            rule="combined",
            state=new_state,
            blame=pd.DataFrame(scores.blame, columns=self.feature_names_in_),
            columns={
                "t2_residual": t2r,
                "q": q,
                "t2_residual_smooth": smooth[:, 0],
                "q_smooth": smooth[:, 1],
                "warming_up": warm,
            },
            index=scores.index,
        )

    def summary(self) -> str:
        """One line describing the fitted model."""
        self.check_fitted()
        return (
            f"calibrated CVA on {self.n_features_in_} variables: "
            f"{self.cva_.summary()}; "
            f"{self.window}-sample moving average, limits from {self.n_folds}-fold "
            "block cross-validation"
        )

    def to_dict(self) -> dict[str, Any]:
        """Parameters, the CVA model and the calibrated limits as JSON-able data."""
        self.check_fitted()
        return {
            "params": self.get_params(),
            "cva": self.cva_.to_dict(),
            "t2_residual_limit": self.t2_residual_limit_,
            "q_limit": self.q_limit_,
            "limit": self.limit_,
            "n_warmup": self.n_warmup_,
            "calibration_t2_residual": self.calibration_t2_residual_.tolist(),
            "calibration_q": self.calibration_q_.tolist(),
            "calibration_index": self.calibration_index_.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CalibratedCVAMonitor:
        """Rebuild a fitted detector from :meth:`to_dict` output."""
        detector = cls(**data["params"])
        detector.cva_ = CVAMonitor.from_dict(data["cva"])
        detector.t2_residual_limit_ = float(data["t2_residual_limit"])
        detector.q_limit_ = float(data["q_limit"])
        detector.limit_ = float(data["limit"])
        detector.n_warmup_ = int(data["n_warmup"])
        for name in ("calibration_t2_residual", "calibration_q", "calibration_index"):
            setattr(detector, name + "_", np.asarray(data[name], dtype=np.float64))
        detector.n_features_in_ = detector.cva_.n_features_in_
        detector.feature_names_in_ = detector.cva_.feature_names_in_
        return detector

    def config(self) -> dict[str, Any]:
        """Fitted settings as JSON-able data (for reports)."""
        check_is_fitted(self, "limit_")
        return {
            "model": "CVA (Russell et al. 2000) on autoscaled data",
            "cva": self.cva_.config(),
            "statistics": ["t2_residual", "q"],
            "smoothing": f"moving average over {self.window} samples",
            "calibration": (
                f"{self.n_folds}-fold contiguous block cross-validation within the "
                f"training data; limits = {self.quantile} quantile of held-out values"
            ),
            "t2_residual_limit": self.t2_residual_limit_,
            "q_limit": self.q_limit_,
            "combined_limit": self.limit_,
            "n_warmup": self.n_warmup_,
            "n_calibration_values": int(self.calibration_index_.size),
        }
