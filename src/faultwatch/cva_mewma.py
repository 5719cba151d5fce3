"""CVA with MEWMA charts of its whitened residuals: :class:`CVAMEWMAMonitor`.

This module holds

- :class:`CVAMEWMAMonitor` (``method = "cva-mewma"``): the CVA model of
  :class:`faultwatch.cva.CVAMonitor` (Russell, Chiang and Braatz 2000), a
  multivariate EWMA chart (Lowry et al. 1992) of its residual canonical variates
  and of its whitened one-step prediction errors, optionally moving averages of
  ``T²_r`` and ``Q`` (as :class:`faultwatch.cva.CalibratedCVAMonitor`) and a
  MEWMA of the states, combined as the largest normalised chart, with every
  limit an empirical quantile of held-out values from block cross-validation
  within the normal training data;
- :class:`CVAMEWMAState`: its stream state (JSON-able);
- :func:`moving_average`: the causal moving average with carried state that the
  optional smoothed charts use.

The MEWMA recursion is the one of :func:`faultwatch.sequential.mewma`, run with
its statistic in one compiled pass (:func:`faultwatch._kernels.mewma_norm_kernel`:
carried state, the same floating-point operations whatever the chunking).

May import: NumPy, pandas, :mod:`faultwatch._base`, :mod:`faultwatch._kernels`,
:mod:`faultwatch._validation`, :mod:`faultwatch.cva`, :mod:`faultwatch.dynamic`,
:mod:`faultwatch.exceptions`, :mod:`faultwatch.moments`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from ._base import Detector, Result, register_detector
from ._kernels import mewma_norm_kernel
from ._validation import as_named_array, check_int, check_is_fitted
from .cva import (
    CVAMonitor,
    CVAState,
    block_folds,
    inverse_sqrt,
    runs_as_arrays,
)
from .dynamic import LagExpander, LagState
from .exceptions import DataError
from .moments import hankel_stacks

__all__ = ["CVAMEWMAMonitor", "CVAMEWMAState", "mewma_chart", "moving_average"]


# ----------------------------------------------------------------------------
# kernels (pure; state in, state out)
# ----------------------------------------------------------------------------
def mewma_chart(
    values: np.ndarray, lam: float, z0: np.ndarray, n_before: int
) -> tuple[np.ndarray, np.ndarray]:
    """MEWMA statistic of vectors with identity covariance, with carried state.

    ``z_t = λ v_t + (1 - λ) z_{t-1}`` (``z_0 = 0`` at a stream's start) and
    ``T²_t = ‖z_t‖² / c_t`` with the exact ``c_t = λ (1 - (1 - λ)^{2t}) / (2 - λ)``
    (Lowry et al. 1992, eq. for ``Σ_z``), ``t`` counting from 1 at the stream's
    first vector.

    Parameters
    ----------
    values : ndarray of shape (n, p)
        The next vectors ``v_t`` (identity covariance under normal operation).
    lam : float
        Weight λ in (0, 1].
    z0 : ndarray of shape (p,)
        ``z`` before the first row (zeros at a stream's start).
    n_before : int
        Vectors of the stream before this chunk.

    Returns
    -------
    statistic : ndarray of shape (n,)
    z_last : ndarray of shape (p,)
        The state for the next chunk.

    References
    ----------
    C. A. Lowry, W. H. Woodall, C. W. Champ and S. E. Rigdon, "A multivariate
    exponentially weighted moving average control chart", Technometrics 34
    (1992) 46-53.
    """
    n = values.shape[0]
    if n == 0:
        return np.zeros(0), np.array(z0, dtype=np.float64)
    c = _mewma_factor(float(lam), n_before, n)
    z_last = np.array(z0, dtype=np.float64).reshape(-1)
    statistic = np.empty(n)
    mewma_norm_kernel(
        np.ascontiguousarray(values, dtype=np.float64), float(lam), z_last, c, statistic
    )
    return statistic, z_last


def _mewma_factor(lam: float, n_before: int, n: int) -> np.ndarray:
    """``c_t = λ (1 - (1 - λ)^{2t}) / (2 - λ)`` for ``t = n_before + 1 .. + n``.

    Once ``(1 - λ)^{2t} < 2^-60``, ``1 - (1 - λ)^{2t}`` rounds to exactly 1, so
    the power is evaluated only before that (the same numbers, far fewer calls
    of ``pow``).
    """
    c = np.full(n, lam / (2.0 - lam))
    decay = 1.0 - lam
    if decay <= 0.0:
        return c
    # (1 - λ)^{2t} < 2^-60 for t > 30 ln 2 / -ln(1 - λ); a margin of 2 samples
    limit = 30.0 * np.log(2.0) / -np.log(decay) + 2.0
    count = int(min(n, max(0.0, np.ceil(limit) - n_before)))
    if count > 0:
        t = n_before + np.arange(1, count + 1)
        c[:count] = lam * (1.0 - decay ** (2 * t)) / (2.0 - lam)
    return c


def moving_average(
    values: np.ndarray, window: int, recent: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Mean of the last ``window`` rows (fewer at a stream's start), causal.

    Each full window is summed on its own, so the result does not depend on how
    a stream is chunked.

    Parameters
    ----------
    values : ndarray of shape (n, k)
        The next rows.
    window : int
        Window length (>= 1).
    recent : ndarray of shape (j, k)
        The last ``min(window - 1, rows so far)`` rows of the stream.

    Returns
    -------
    averages : ndarray of shape (n, k)
    recent : ndarray
        The state for the next chunk.
    """
    joined = np.vstack([recent, values])
    offset = recent.shape[0]
    sums = np.zeros_like(joined)
    if joined.shape[0] >= window:
        full = np.lib.stride_tricks.sliding_window_view(joined, window, axis=0)
        sums[window - 1 :] = full.sum(axis=2)
    # while fewer than `window - 1` rows came before, `recent` holds the stream
    # from its first row, so these partial sums start at the stream's start
    for i in range(min(window - 1, joined.shape[0])):
        sums[i] = joined[: i + 1].sum(axis=0)
    counts = np.minimum(np.arange(1, joined.shape[0] + 1), window)
    keep = min(window - 1, joined.shape[0])
    return (sums / counts[:, None])[offset:], joined[joined.shape[0] - keep :].copy()


def _error_whitener(cva: CVAMonitor, segments: list[np.ndarray]) -> np.ndarray:
    """Inverse square root of the prediction-error covariance on ``segments``."""
    m, past, future = cva.n_features_in_, cva.lags_, cva.future_lags_
    errors = []
    for segment in segments:
        z = (segment - cva.mean_) / cva.scale_
        if z.shape[0] < past + future:
            continue
        P, F = hankel_stacks(z, past, future)
        errors.append(F[:, :m] - (P @ cva.state_matrix_.T) @ cva.output_matrix_)
    E = np.vstack(errors)
    return inverse_sqrt(E.T @ E / (E.shape[0] - 1))


# ----------------------------------------------------------------------------
# state
# ----------------------------------------------------------------------------
@dataclass
class CVAMEWMAState:
    """Stream state of a :class:`CVAMEWMAMonitor`.

    Attributes
    ----------
    cva : CVAState
        The CVA lag buffer (the last ``h`` autoscaled rows).
    n_seen : int
        Rows processed so far.
    z : list of ndarray
        The last MEWMA vector of each MEWMA chart, in chart order.
    recent : ndarray of shape (j, 2)
        The last ``window - 1`` (or fewer) live ``(T²_r, Q)`` values (empty
        without moving averages).
    """

    cva: CVAState
    n_seen: int = 0
    z: list[np.ndarray] = field(default_factory=list)
    recent: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (floats round-trip exactly through ``json``)."""
        return {
            "cva": self.cva.to_dict(),
            "n_seen": self.n_seen,
            "z": [v.tolist() for v in self.z],
            "recent": self.recent.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CVAMEWMAState:
        """Inverse of :meth:`to_dict`."""
        try:
            z = [np.asarray(v, dtype=np.float64).reshape(-1) for v in data["z"]]
            recent = np.asarray(data["recent"], dtype=np.float64).reshape(-1, 2)
            return cls(CVAState.from_dict(data["cva"]), int(data["n_seen"]), z, recent)
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"Corrupt CVA-MEWMA state: {exc!r}.") from None


# ----------------------------------------------------------------------------
# the detector
# ----------------------------------------------------------------------------
@dataclass(frozen=True)
class _Charts:
    values: np.ndarray  # (n, n_charts), 0 on rows without a full past
    t2_residual: np.ndarray
    q: np.ndarray
    blame: np.ndarray
    live: np.ndarray
    state: CVAMEWMAState
    index: pd.Index | None


@register_detector
class CVAMEWMAMonitor(Detector):
    """CVA residuals charted by MEWMA, with limits from block cross-validation.

    Everything is learnt from the normal training data passed to :meth:`fit`:

    1. the CVA model (:class:`faultwatch.cva.CVAMonitor`: lags by Ku et al.,
       states by the ``"auto"`` rule), and the covariance of its one-step
       prediction error ``z(t) - C x_t`` on the training pairs, used to whiten
       it (``e_t``);
    2. the charts, each on the rows of a stream with a full past:

       - ``mewma_residual``: MEWMA with weight ``lam`` of the residual canonical
         variates ``r_t`` (identity covariance on the training data);
       - ``mewma_error``: MEWMA of the whitened prediction error ``e_t``;
       - ``mewma_states`` (``chart_states=True``): MEWMA of the states ``x_t``;
       - ``t2_residual_smooth`` and ``q_smooth`` (``window`` given): moving
         averages of ``T²_r`` and ``Q`` over ``window`` samples;

       each MEWMA statistic is ``‖z_t‖² / c_t`` with the exact time-varying
       covariance factor of Lowry et al. (1992), so the chart is calibrated from
       the first sample of a stream;
    3. out-of-sample chart values by contiguous block cross-validation: each
       run is cut into ``n_folds`` blocks; fold ``f`` fits a CVA model with the
       same lags and states on every run without its block ``f`` (leaving out
       ``2 h + warmup`` rows either side, so no past/future pair overlaps it),
       and scores a fresh stream that starts ``history`` rows before the block;
       the values on the block (after the stream's warm-up) are pooled;
    4. the limit of each chart is its ``quantile`` among the pooled held-out
       values; the combined index ``max_j(chart_j / limit_j)`` alarms above its
       own held-out ``quantile``.

    Parameters
    ----------
    lags : int or "ku", default "ku"
        Past and future horizon ``h`` of the CVA model.
    n_states : int or "auto", default "auto"
        CVA states (see :class:`faultwatch.cva.CVAMonitor`).
    lam : float, default 0.3
        MEWMA weight λ in (0, 1]; smaller remembers longer (1 = no memory).
    window : int or None, default None
        If given, also chart moving averages of ``T²_r`` and ``Q`` over this
        many samples.
    chart_states : bool, default False
        Also chart a MEWMA of the states (reacts to slow drifts fast, but also
        to the slow normal drifts of a plant: more false alarms).
    n_folds : int, default 5
        Cross-validation blocks per run.
    quantile : float, default 0.99
        Quantile of the held-out values used as limits; the expected
        false-alarm rate of the combined index is about ``1 - quantile``.
    history : int, default 40
        Rows before each held-out block with which its calibration stream
        starts (the charts' memory is then in its normal state at the block).
    warmup : int, default 10
        Rows after the ``h`` edge-padded ones of a stream without alarms.

    Attributes
    ----------
    cva_ : CVAMonitor
        The CVA model fitted on all training data.
    error_whitener_ : ndarray of shape (m, m)
        Inverse square root of the training prediction-error covariance.
    chart_names_ : list of str
        The charts, in order.
    chart_limits_ : ndarray of shape (n_charts,)
        Calibrated limit of each chart.
    limit_ : float
        Limit of the combined index.
    calibration_values_ : ndarray of shape (n_held_out, n_charts)
        Pooled held-out chart values.
    calibration_index_ : ndarray of shape (n_held_out,)
        Held-out combined index (for trade-off curves).
    n_warmup_ : int
        ``h + warmup``: rows of a stream without alarms.
    n_features_in_ : int
    feature_names_in_ : list of str

    Notes
    -----
    Held-out values come from models fitted on less data than the final one, so
    they are, if anything, larger than the final model's on new normal data: the
    limits err on the conservative side.

    References
    ----------
    C. A. Lowry, W. H. Woodall, C. W. Champ and S. E. Rigdon, "A multivariate
    exponentially weighted moving average control chart", Technometrics 34
    (1992) 46-53.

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
    >>> detector = CVAMEWMAMonitor(lags=2).fit(Y[:600])
    >>> biased = Y[600:] + [0.0, 0.0, 0.0, 0.5, 0.0]
    >>> bool(detector.evaluate(biased).alarm.mean() > 0.9)
    True
    """

    method = "cva-mewma"
    state_type = CVAMEWMAState
    fitted_attribute = "limit_"

    def __init__(
        self,
        *,
        lags: int | str = "ku",
        n_states: int | str = "auto",
        lam: float = 0.3,
        window: int | None = None,
        chart_states: bool = False,
        n_folds: int = 5,
        quantile: float = 0.99,
        history: int = 40,
        warmup: int = 10,
    ) -> None:
        self.lags = lags
        self.n_states = n_states
        self.lam = lam
        self.window = window
        self.chart_states = chart_states
        self.n_folds = n_folds
        self.quantile = quantile
        self.history = history
        self.warmup = warmup

    # -- parameters -------------------------------------------------------------
    def _check_params(self) -> None:
        lam = float(self.lam)
        if not 0.0 < lam <= 1.0:
            raise DataError(f"lam must lie in (0, 1]; got {self.lam}.")
        if self.window is not None:
            check_int(self.window, "window", 1)
        check_int(self.n_folds, "n_folds", 2)
        check_int(self.history, "history", 0)
        check_int(self.warmup, "warmup", 0)
        q = float(self.quantile)
        if not 0.0 < q <= 1.0:
            raise DataError(f"quantile must lie in (0, 1]; got {self.quantile}.")

    def _chart_names(self) -> list[str]:
        names = [] if self.window is None else ["t2_residual_smooth", "q_smooth"]
        names += ["mewma_residual", "mewma_error"]
        if self.chart_states:
            names.append("mewma_states")
        return names

    def _new_state(self, cva: CVAMonitor) -> CVAMEWMAState:
        sizes = [cva.residual_matrix_.shape[0], cva.n_features_in_]
        if self.chart_states:
            sizes.append(cva.n_states_)
        zeros = [np.zeros(p) for p in sizes]
        return CVAMEWMAState(CVAState(LagState(cva.lags_)), 0, zeros)

    # -- the charts of one chunk ------------------------------------------------
    def _charts(
        self,
        cva: CVAMonitor,
        whitener: np.ndarray,
        X: object,
        state: CVAMEWMAState,
        *,
        blame: bool = True,
    ) -> _Charts:
        array, index, _ = as_named_array(X, cva.feature_names_in_)
        m = cva.n_features_in_
        Z = (array - cva.mean_) / cva.scale_
        lagged = LagExpander(cva.lags_, order="time").transform(Z, state=state.cva.lag)
        current, past = lagged.values[:, :m], lagged.values[:, m:]
        states = past @ cva.state_matrix_.T
        residual = past @ cva.residual_matrix_.T
        errors = current - states @ cva.output_matrix_
        t2r = np.einsum("ij,ij->i", residual, residual)
        q = np.einsum("ij,ij->i", errors, errors)
        live = ~np.asarray(lagged.warming_up, dtype=bool)
        # the rows without a full past are the first ones of a stream: the live
        # rows are the chunk from `first` on
        first = live.size - int(np.count_nonzero(live))
        n_live_before = max(0, state.n_seen - cva.lags_)
        columns: list[np.ndarray] = []
        recent = state.recent
        if self.window is not None:
            smooth, recent = moving_average(
                np.column_stack([t2r[first:], q[first:]]),
                int(self.window),
                state.recent,
            )
            columns += [smooth[:, 0], smooth[:, 1]]
        sources = [residual, errors @ whitener.T]
        if self.chart_states:
            sources.append(states)
        z_new = []
        for source, z0 in zip(sources, state.z, strict=True):
            values, z_last = mewma_chart(
                source[first:], float(self.lam), z0, n_live_before
            )
            columns.append(values)
            z_new.append(z_last)
        charts = np.zeros((array.shape[0], len(columns)))
        for j, values in enumerate(columns):
            charts[first:, j] = values
        n = array.shape[0]
        return _Charts(
            values=charts,
            t2_residual=t2r,
            q=q,
            blame=cva.bias_blame(residual, errors) if blame else np.empty((n, 0)),
            live=live,
            state=CVAMEWMAState(
                CVAState(lagged.state), state.n_seen + n, z_new, recent
            ),
            index=index,
        )

    # -- fitting ----------------------------------------------------------------
    def fit(self, X: object, y: object = None) -> CVAMEWMAMonitor:
        """Fit the CVA model and calibrate the charts by block cross-validation.

        Parameters
        ----------
        X : array-like or DataFrame of shape (n_samples, n_features), or a list
            Normal operating data, oldest row first; a list of runs is fitted
            without any past/future pair or calibration stream spanning two runs.
        y : ignored

        Returns
        -------
        self

        Raises
        ------
        DataError
            Bad parameters or data, blocks too short for the model, or a
            degenerate calibration (a chart limit of 0).
        """
        self._check_params()
        arrays, names = runs_as_arrays(X)
        cva = CVAMonitor(lags=self.lags, n_states=self.n_states, alarm_rule="t2r-or-q")
        cva.fit_segments(arrays, names)
        past, k = cva.lags_, cva.n_states_
        n_warmup = past + int(self.warmup)
        gap = 2 * past + int(self.warmup)
        folds = int(self.n_folds)
        held: list[np.ndarray] = []
        for model, segments, held_out in block_folds(
            arrays, names, folds, gap, past, k
        ):
            whitener = _error_whitener(model, segments)
            for array, start, stop in held_out:
                first = max(0, start - int(self.history))
                fresh = self._new_state(model)
                charts = self._charts(
                    model, whitener, array[first:stop], fresh, blame=False
                )
                position = np.arange(first, stop)
                keep = (position >= start) & (position - first >= n_warmup)
                held.append(charts.values[keep])
        pooled = np.vstack(held)
        if pooled.shape[0] < 10:
            raise DataError(
                f"Only {pooled.shape[0]} held-out values for calibration; use more "
                "training data, fewer folds or a shorter warm-up."
            )
        q = float(self.quantile)
        limits = np.quantile(pooled, q, axis=0)
        if not np.all(limits > 0):
            raise DataError(
                f"Degenerate calibration: chart limits {limits.tolist()} (a chart is "
                "0 on all held-out data)."
            )
        index = np.max(pooled / limits, axis=1)
        self.cva_ = cva
        self.error_whitener_ = _error_whitener(cva, arrays)
        self.chart_names_ = self._chart_names()
        self.chart_limits_ = limits
        self.calibration_values_ = pooled
        self.calibration_index_ = index
        self.n_warmup_ = n_warmup
        self.n_features_in_ = cva.n_features_in_
        self.feature_names_in_ = cva.feature_names_in_
        self.limit_ = float(np.quantile(index, q))
        return self

    # -- scoring ----------------------------------------------------------------
    def evaluate(self, X: object, *, state: CVAMEWMAState | None = None) -> Result:
        """Charts, combined index and alarms of each sample; pure and causal.

        Parameters
        ----------
        X : array-like or DataFrame of shape (n, m)
            Rows to score, continuing the stream of ``state`` if given.
        state : CVAMEWMAState, optional
            The previous chunk's ``result.state``; chunked calls equal one call.

        Returns
        -------
        Result
            Statistic ``combined`` = ``max_j(chart_j / limit_j)`` against
            :attr:`limit_` (the alarm, rule ``combined``), and each chart against
            its own limit; columns ``t2_residual`` and ``q`` (raw CVA
            statistics) and ``warming_up`` (the first ``h + warmup`` rows of a
            stream: no alarms; charts are 0 on the first ``h`` rows, which
            have no full past); blame: the CVA bias blame
            (:meth:`faultwatch.cva.CVAMonitor.bias_blame`) of each variable.
        """
        check_is_fitted(self, "limit_")
        cva = self.cva_
        state = self._new_state(cva) if state is None else state
        charts = self._charts(cva, self.error_whitener_, X, state)
        n = charts.q.size
        normalised = charts.values / self.chart_limits_
        combined = normalised.max(axis=1) if n else np.zeros(0)
        warm = state.n_seen + np.arange(n) < self.n_warmup_
        alarm = (combined > self.limit_) & ~warm
        statistics = {"combined": combined}
        limits: dict[str, Any] = {"combined": self.limit_}
        exceed = {"combined": alarm}
        for j, name in enumerate(self.chart_names_):
            statistics[name] = charts.values[:, j]
            limits[name] = float(self.chart_limits_[j])
            exceed[name] = (charts.values[:, j] > self.chart_limits_[j]) & ~warm
        return Result(
            statistics=statistics,
            limits=limits,
            exceed=exceed,
            alarm=alarm,
            rule="combined",
            state=charts.state,
            blame=pd.DataFrame(charts.blame, columns=self.feature_names_in_),
            columns={
                "t2_residual": charts.t2_residual,
                "q": charts.q,
                "warming_up": warm,
            },
            index=charts.index,
        )

    def summary(self) -> str:
        """One line describing the fitted model."""
        self.check_fitted()
        extra = "" if self.window is None else f", {self.window}-sample moving averages"
        return (
            f"CVA-MEWMA on {self.n_features_in_} variables: {self.cva_.summary()}; "
            f"MEWMA λ={self.lam} of {', '.join(self.chart_names_)}{extra}; limits "
            f"from {self.n_folds}-fold block cross-validation"
        )

    # -- persistence ------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Parameters, the CVA model and the calibrated limits as JSON-able data."""
        self.check_fitted()
        return {
            "params": self.get_params(),
            "cva": self.cva_.to_dict(),
            "error_whitener": self.error_whitener_.tolist(),
            "chart_names": list(self.chart_names_),
            "chart_limits": self.chart_limits_.tolist(),
            "limit": self.limit_,
            "n_warmup": self.n_warmup_,
            "calibration_values": self.calibration_values_.tolist(),
            "calibration_index": self.calibration_index_.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CVAMEWMAMonitor:
        """Rebuild a fitted detector from :meth:`to_dict` output.

        Raises
        ------
        DataError
            If the data are incomplete or inconsistent.
        """
        try:
            detector = cls(**data["params"])
            detector.cva_ = CVAMonitor.from_dict(data["cva"])
            m = detector.cva_.n_features_in_
            detector.error_whitener_ = np.asarray(
                data["error_whitener"], dtype=np.float64
            ).reshape(m, m)
            detector.chart_names_ = [str(v) for v in data["chart_names"]]
            detector.chart_limits_ = np.asarray(data["chart_limits"], dtype=np.float64)
            detector.limit_ = float(data["limit"])
            detector.n_warmup_ = int(data["n_warmup"])
            detector.calibration_values_ = np.asarray(
                data["calibration_values"], dtype=np.float64
            ).reshape(-1, len(detector.chart_names_))
            detector.calibration_index_ = np.asarray(
                data["calibration_index"], dtype=np.float64
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"Corrupt CVA-MEWMA model: {exc!r}.") from None
        if detector.chart_names_ != detector._chart_names() or (
            detector.chart_limits_.shape != (len(detector.chart_names_),)
        ):
            raise DataError(
                "Corrupt CVA-MEWMA model: charts do not match the parameters."
            )
        detector.n_features_in_ = m
        detector.feature_names_in_ = detector.cva_.feature_names_in_
        return detector

    def config(self) -> dict[str, Any]:
        """Fitted settings as JSON-able data (for reports)."""
        check_is_fitted(self, "limit_")
        return {
            "model": "CVA (Russell et al. 2000) on autoscaled data; MEWMA charts "
            "(Lowry et al. 1992)",
            "cva": self.cva_.config(),
            "charts": list(self.chart_names_),
            "lam": self.lam,
            "window": self.window,
            "calibration": (
                f"{self.n_folds}-fold contiguous block cross-validation within the "
                f"training data (streams start {self.history} rows before each block); "
                f"limits = {self.quantile} quantile of held-out values"
            ),
            "chart_limits": dict(
                zip(self.chart_names_, self.chart_limits_.tolist(), strict=True)
            ),
            "combined_limit": self.limit_,
            "n_warmup": self.n_warmup_,
            "n_calibration_values": int(self.calibration_index_.size),
        }
