"""The command-driven residual detector: a simulation model and its residuals.

:class:`ResidualMonitor` (``--method residual``) is faultwatch's earlier
command-driven detector, the default before the Kalman detector
(:mod:`faultwatch.kalman`), which is the default when commands are named: on the
development family it meets more of the suite's targets (docs/detector.md compares
the two).

The thesis' adaptive thresholds adapt to the *statistic*; a persistent fault then
raises its own threshold and the alarm drops out. :class:`ResidualMonitor` adapts to
the *commands* instead:

1. **A simulation model of normal operation.** Each measured output is predicted
   from the history of the commanded inputs (the controller output / open-loop
   input as sent) by a bank of first-order filters of ``u`` and ``u²`` with time
   constants on a geometric grid (a Hammerstein model with orthonormal-basis-like
   dynamics), fitted by least squares on fault-free data. The model never sees the
   measured outputs, so a fault is not absorbed: the residual ``y - ŷ`` stays as
   long as the fault stays. In closed loop, a sensor fault makes the controller
   move the command, and an actuator fault makes the plant answer the command
   differently: both break the command-to-output relation.
2. **Scaled, smoothed residuals.** Residuals are divided by their out-of-fold
   scale on the training data and smoothed by an EWMA (``lam``), which lowers the
   noise so that small biases and slow drifts stand out.
3. **Two statistics of the residual vector**: T² (Mahalanobis distance with the
   out-of-fold covariance) and Q (the squared norm).
4. **Limits that widen only after commanded changes.** The model is less exact in
   transients. The limits are a function of the command *activity*
   ``a(t) = max_i |u_i - lowpass(u_i)| / s_i`` (how far the input is from its own
   recent past, over the model's settling time), learnt as high quantiles of the
   out-of-fold statistics in bins of activity, made non-decreasing, times a
   margin. A fault does not move the commands' activity in open loop, and in
   closed loop only while the controller is reacting — so the limits cannot follow
   a persistent fault up.
5. **Alarm logic**: an alarm starts after ``on_delay + 1`` samples above the
   limit, and ends once both statistics stay below their release levels (the
   ``release_quantile`` of normal out-of-fold values, capped by the limits)
   for ``off_delay + 1`` samples, so one fault gives one alarm.

Every step is causal and carries its state, so streaming in chunks gives the batch
result.

May import: NumPy, pandas, SciPy, :mod:`faultwatch._base`, :mod:`faultwatch._kernels`,
:mod:`faultwatch._validation`, :mod:`faultwatch.alarms`, :mod:`faultwatch.exceptions`,
:mod:`faultwatch.hinge`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise
from typing import Any, ClassVar

import numpy as np
import pandas as pd
from scipy.signal import lfilter

from ._base import Detector, Result, register_detector
from ._kernels import low_pass_bank
from ._validation import check_array, check_is_fitted, frame_to_array
from .alarms import hysteresis
from .exceptions import DataError
from .hinge import hinge_basis, hinge_knots

__all__ = ["ResidualMonitor", "ResidualState"]


def _as_frames(X: object) -> list[pd.DataFrame]:
    if isinstance(X, pd.DataFrame):
        return [X]
    if (
        isinstance(X, list | tuple)
        and X
        and all(isinstance(x, pd.DataFrame) for x in X)
    ):
        return list(X)
    raise DataError(
        "ResidualMonitor needs a DataFrame (or a list of DataFrames, one per "
        "training run) with named columns, so that inputs and outputs can be told "
        "apart."
    )


@dataclass
class ResidualState:
    """What a stream carries between chunks (JSON-able through :meth:`to_dict`)."""

    filters: np.ndarray  # (n_filters,) state of each feature filter
    activity: np.ndarray  # (n_inputs,) low-pass state of each input
    ewma: np.ndarray  # (n_outputs,) EWMA state
    in_alarm: bool = False
    above: int = 0  # consecutive samples above the limit
    below: int = 0  # consecutive samples below the release level
    n_seen: int = 0

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {
            "filters": self.filters.tolist(),
            "activity": self.activity.tolist(),
            "ewma": self.ewma.tolist(),
            "in_alarm": bool(self.in_alarm),
            "above": int(self.above),
            "below": int(self.below),
            "n_seen": int(self.n_seen),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ResidualState:
        """Inverse of :meth:`to_dict`."""
        try:
            return cls(
                filters=np.asarray(data["filters"], dtype=np.float64),
                activity=np.asarray(data["activity"], dtype=np.float64),
                ewma=np.asarray(data["ewma"], dtype=np.float64),
                in_alarm=bool(data["in_alarm"]),
                above=int(data["above"]),
                below=int(data["below"]),
                n_seen=int(data["n_seen"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"Corrupt ResidualMonitor state: {exc!r}.") from None


@dataclass
class _Design:
    taus: np.ndarray  # filter time constants [samples]
    poles: np.ndarray  # a_k = exp(-1/tau_k)


def _low_pass_bank(
    columns: np.ndarray,
    poles: np.ndarray,
    filters: np.ndarray | None,
    out: np.ndarray,
    offset: int = 0,
) -> np.ndarray:
    """Low-pass every column with every pole, ``y[t] = a y[t-1] + (1 - a) x[t]``.

    Writes column ``j`` filtered with pole ``i`` into ``out[:, offset + j * k + i]``
    and returns the final filter states in the same order. ``filters`` holds the
    states carried from the previous chunk (None: start steady at the first row).
    One compiled pass over the rows (:func:`faultwatch._kernels.low_pass_bank`),
    with the floating-point steps of ``scipy.signal.lfilter`` on each column.
    """
    columns = np.ascontiguousarray(columns, dtype=np.float64)
    poles = np.ascontiguousarray(poles, dtype=np.float64)
    k = poles.size
    if filters is None:
        state = (
            np.repeat(columns[0], k)
            if columns.shape[0]
            else np.zeros(columns.shape[1] * k)
        )
    else:
        state = np.array(filters, dtype=np.float64).reshape(columns.shape[1] * k)
    low_pass_bank(columns, poles, state, out, int(offset))
    return state


@register_detector
class ResidualMonitor(Detector):
    """Command-driven residual detector with activity-dependent limits.

    Parameters
    ----------
    inputs : sequence of str
        The commanded plant inputs (controller output / open-loop input as sent,
        e.g. ``u_cmd``). Set-points are not plant inputs: leave them out (``exclude``).
    exclude : sequence of str
        Columns that are neither inputs nor monitored outputs (time, set-points).
    max_time_constant : int, optional
        Longest filter time constant in samples; default: 1/8 of the longest
        training run, at most 2**16.
    lam : float, default 0.2
        EWMA weight λ of the residual smoothing.
    quantile : float, default 0.999
        Quantile of the out-of-fold training statistics in each activity bin.
    margin : float, optional
        Factor on the learnt limit curves. Default: calibrated on the training
        data — the smallest factor (in steps of 5 %, from 0.5 to 4) at which the
        full alarm logic, run on the out-of-fold training residuals, alarms on at
        most ``target_alarm_rate`` of the training samples.
    target_alarm_rate : float, default 0.001
        Out-of-fold training alarm rate that calibrates ``margin``.
    n_bins : int, default 12
        Activity bins of the limit curve.
    release_quantile : float, default 0.99
        An alarm ends when both statistics fall below this quantile of their
        normal (out-of-fold training) values in the current activity bin, or below
        their limits if those are lower (hysteresis that normal operation always
        releases).
    on_delay : int, default 1
        Extra samples above the limit before an alarm starts.
    off_delay : int, optional
        Extra samples below the release level before an alarm ends; default
        ``round(2/lam)``.
    n_folds : int, default 5
        Contiguous folds for the out-of-fold residuals that set scales and limits.
    ridge : float, default 1e-8
        Relative ridge regularisation of the least-squares fit.
    n_knots : int, default 7
        Hinge knots of the input nonlinearity, at evenly spaced quantiles (2 % to
        98 %) of the training inputs.
    cross_outputs : bool, default False
        Also model each output from the filtered *other* measured outputs (their
        value and square). A level then follows the measured inflow, so after an
        actuator fault the model is not left with minutes of wrong memory; a
        sensor fault still shows, in its own residual and in those it feeds.

    Attributes
    ----------
    inputs_, outputs_ : list of str
    design_ : dict
        Filter time constants (samples).
    weights_ : ndarray of shape (n_features, n_outputs)
    residual_scale_ : ndarray of shape (n_outputs,)
    precision_ : ndarray of shape (n_outputs, n_outputs)
        Inverse covariance of the smoothed scaled residuals.
    activity_scale_ : ndarray of shape (n_inputs,)
    settling_samples_ : int
        Settling time of the fitted model (the activity low-pass time constant).
    bin_edges_, t2_curve_, q_curve_ : ndarray
        The limit curves over activity.
    training_alarm_rate_ : float
        Out-of-fold alarm rate on the training data.
    """

    def __init__(
        self,
        *,
        inputs: Sequence[str] = ("u_cmd",),
        exclude: Sequence[str] = ("time", "timestamp", "setpoint"),
        max_time_constant: int | None = None,
        lam: float = 0.2,
        quantile: float = 0.999,
        margin: float | None = None,
        target_alarm_rate: float = 0.001,
        n_bins: int = 12,
        release_quantile: float = 0.99,
        on_delay: int = 1,
        off_delay: int | None = None,
        n_folds: int = 5,
        ridge: float = 1e-8,
        n_knots: int = 7,
        cross_outputs: bool = False,
    ) -> None:
        self.inputs = inputs
        self.exclude = exclude
        self.max_time_constant = max_time_constant
        self.lam = lam
        self.quantile = quantile
        self.margin = margin
        self.target_alarm_rate = target_alarm_rate
        self.n_bins = n_bins
        self.release_quantile = release_quantile
        self.on_delay = on_delay
        self.off_delay = off_delay
        self.n_folds = n_folds
        self.ridge = ridge
        self.n_knots = n_knots
        self.cross_outputs = cross_outputs

    method = "residual"
    renamed_params: ClassVar[dict[str, str]] = {"ewma": "lam"}
    state_type = ResidualState
    fitted_attribute = "weights_"
    needs_commands = True

    # -- features ---------------------------------------------------------------
    def _split(
        self, frame: pd.DataFrame, *, fitting: bool
    ) -> tuple[np.ndarray, np.ndarray]:
        columns = [str(c) for c in frame.columns]
        if fitting:
            missing = [c for c in self.inputs if c not in columns]
            if missing:
                raise DataError(
                    f"Command column(s) {missing} not in the data "
                    f"(columns: {columns}). "
                    "Name the commanded inputs with --commands."
                )
            inputs = [str(c) for c in self.inputs]
            outputs = [
                c for c in columns if c not in inputs and c not in set(self.exclude)
            ]
            if not outputs:
                raise DataError(
                    "No measured outputs left to monitor besides the commands."
                )
            return frame[inputs], frame[outputs]  # type: ignore[return-value]
        expected = [*self.inputs_, *self.outputs_]
        missing = [c for c in expected if c not in columns]
        if missing:
            raise DataError(
                f"The data lacks variable(s) {missing} of the model "
                f"(expects {expected})."
            )
        extra = [c for c in columns if c not in expected and c not in set(self.exclude)]
        if extra:
            raise DataError(
                f"Column(s) {extra} are not in the model (expects {expected}). Remove "
                "them or pass --ignore-extra."
            )
        return frame[self.inputs_], frame[self.outputs_]  # type: ignore[return-value]

    def _arrays(self, frame: pd.DataFrame, *, fitting: bool, min_samples: int = 1):
        inputs, outputs = self._split(frame, fitting=fitting)
        u = check_array(
            frame_to_array(inputs),
            name="commands",
            feature_names=list(inputs.columns),
            min_samples=min_samples,
        )
        y = check_array(
            frame_to_array(outputs),
            name="outputs",
            feature_names=list(outputs.columns),
            min_samples=min_samples,
        )
        return u, y

    def _phi(self, u: np.ndarray) -> np.ndarray:
        """Piecewise-linear static terms of the inputs: z and hinges max(z - k, 0).

        ``z`` is the autoscaled input; the hinge knots sit at quantiles of the
        training inputs, so dead zones and saturations (a pump that delivers
        nothing below a voltage) are represented exactly. Only piecewise-linear
        terms are filtered: the mean of a noisy controller output then passes
        through unchanged, whatever the noise level.
        """
        return hinge_basis((u - self.input_mean_) / self.input_scale_, self.knots_)

    def _n_features(self) -> int:
        p = (1 + self.knots_.shape[0]) * len(self.inputs_)
        k = self.design_.poles.size
        return 1 + p + p * k + len(self.inputs_) * k

    def _features(
        self, u: np.ndarray, filters: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Filter-bank features and the final filter states.

        Columns: 1, the static terms, every static term low-passed with every time
        constant, and the square of each low-passed ``z`` (a Wiener term: squared
        *after* filtering, so noise on the command is averaged out first).
        ``filters`` is the state of every filter (None: start at the steady state
        of the first sample).
        """
        phi = self._phi(u)
        poles = self.design_.poles
        n, p = phi.shape
        k = poles.size
        m = len(self.inputs_)
        out = np.empty((n, 1 + p + p * k + m * k))
        out[:, 0] = 1.0
        out[:, 1 : 1 + p] = phi
        new_state = _low_pass_bank(phi, poles, filters, out, 1 + p)
        # Wiener terms: z is column j = 0 .. m-1 of phi (inputs first)
        base = 1 + p + p * k
        for j in range(m):
            out[:, base + j * k : base + (j + 1) * k] = (
                out[:, 1 + p + j * k : 1 + p + (j + 1) * k] ** 2
            )
        return out, new_state

    def _cross_features(
        self, y: np.ndarray, filters: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Filtered value and square of every output (columns per output, tau).

        Start (``filters`` None): steady at the first measured sample.
        """
        z = (y - self.output_mean_) / self.output_scale_
        psi = np.hstack([z, z**2])
        poles = self.design_.poles
        out = np.empty((psi.shape[0], psi.shape[1] * poles.size))
        new_state = _low_pass_bank(psi, poles, filters, out)
        return out, new_state

    def _cross_mask(self) -> np.ndarray:
        """(n_cross_features, n_outputs): True where output j may use the column."""
        m = len(self.outputs_)
        k = self.design_.poles.size
        owner = np.tile(np.repeat(np.arange(m), k), 2)  # value block, then squares
        return owner[:, None] != np.arange(m)[None, :]

    def _predict(
        self, u: np.ndarray, y: np.ndarray, filters: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Model outputs and the new filter state (commands, then outputs).

        The feature matrix is built and multiplied block by block of
        :attr:`_PREDICT_ROWS` rows with the filter states carried (the streaming
        path within one call), so it is never held whole: the same numbers
        as one block, in cache-sized pieces.
        """
        n_cmd = self.design_.poles.size * (1 + self.knots_.shape[0]) * len(self.inputs_)
        cmd_state = None if filters is None else filters[:n_cmd]
        out_state = (
            None
            if filters is None or not self.cross_outputs or filters.size == n_cmd
            else filters[n_cmd:]
        )
        n = u.shape[0]
        rows = self._PREDICT_ROWS if n else 1
        parts = []
        for lo in range(0, max(n, 1), rows):
            F, cmd_state = self._features(u[lo : lo + rows], cmd_state)
            part = F @ self.weights_
            if self.cross_outputs:
                X, out_state = self._cross_features(y[lo : lo + rows], out_state)
                part = part + X @ self.cross_weights_
            parts.append(part)
        prediction = parts[0] if len(parts) == 1 else np.concatenate(parts)
        if not self.cross_outputs:
            return prediction, cmd_state
        return prediction, np.concatenate([cmd_state, out_state])

    #: Rows per block of :meth:`_predict` (features of 4096 rows stay in cache).
    _PREDICT_ROWS = 4096

    def _fit_cross(self, arrays, starts) -> list[np.ndarray]:
        """Fit command + cross-output models; return out-of-fold residuals per run."""
        folds = self.n_folds
        mask = self._cross_mask()
        m = len(self.outputs_)
        blocks = []  # per fold: A, B, C, rc, rx
        per_run = []
        for (u, y), s0 in zip(arrays, starts, strict=True):
            F, _ = self._features(u, self._steady_filters(s0))
            X, _ = self._cross_features(y, None)
            edges = np.linspace(0, len(F), folds + 1).astype(int)
            per_run.append(edges)
            for fold in range(folds):
                a, b = edges[fold], edges[fold + 1]
                Fs, Xs, ys = F[a:b], X[a:b], y[a:b]
                parts = (Fs.T @ Fs, Fs.T @ Xs, Xs.T @ Xs, Fs.T @ ys, Xs.T @ ys)
                if len(blocks) <= fold:
                    blocks.append([p.copy() for p in parts])
                else:
                    for acc, part in zip(blocks[fold], parts, strict=True):
                        acc += part
        total = [sum(b[i] for b in blocks) for i in range(5)]

        def solve(parts):
            A, B, C, rc, rx = parts
            Wc = np.zeros((A.shape[0], m))
            Wx = np.zeros((C.shape[0], m))
            for j in range(m):
                S = mask[:, j]
                G = np.block([[A, B[:, S]], [B[:, S].T, C[np.ix_(S, S)]]])
                G[np.diag_indices_from(G)] += (
                    float(self.ridge) * np.trace(G) / G.shape[0]
                )
                w = np.linalg.solve(G, np.concatenate([rc[:, j], rx[S, j]]))
                Wc[:, j] = w[: A.shape[0]]
                Wx[S, j] = w[A.shape[0] :]
            return Wc, Wx

        fold_weights = [
            solve([t - f for t, f in zip(total, blocks[k], strict=True)])
            for k in range(folds)
        ]
        self.weights_, self.cross_weights_ = solve(total)
        oof = []
        for (u, y), s0, edges in zip(arrays, starts, per_run, strict=True):
            F, _ = self._features(u, self._steady_filters(s0))
            X, _ = self._cross_features(y, None)
            r = np.empty_like(y)
            for fold in range(folds):
                a, b = edges[fold], edges[fold + 1]
                Wc, Wx = fold_weights[fold]
                r[a:b] = y[a:b] - F[a:b] @ Wc - X[a:b] @ Wx
            oof.append(r)
        return oof

    def _activity(
        self, u: np.ndarray, state: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``|LP_fast(u) - LP_slow(u)| / s``: how far the input is from its recent past.

        The slow low-pass has the model's settling time, the fast one 1/16 of it
        (it removes the noise of a controller output). State: both filters.
        """
        slow_tau = max(float(self.settling_samples_), 2.0)
        fast_tau = max(slow_tau / 16.0, 1.0)
        m = u.shape[1]
        if state is None:
            state = np.concatenate([u[0], u[0]])
        elif state.size == m:  # a fresh record: slow filter at the inferred start input
            state = np.concatenate([u[0], state])
        outputs = []
        for tau, start in ((fast_tau, state[:m]), (slow_tau, state[m:])):
            a = np.exp(-1.0 / tau)
            low, _ = lfilter([1.0 - a], [1.0, -a], u, axis=0, zi=(a * start)[None, :])
            outputs.append(low)
        activity = np.max(
            np.abs(outputs[0] - outputs[1]) / self.activity_scale_, axis=1
        )
        return activity, np.concatenate([outputs[0][-1], outputs[1][-1]])

    def _ewma(
        self, r: np.ndarray, state: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        lam = float(self.lam)
        start = np.zeros(r.shape[1]) if state is None else state
        e, _ = lfilter(
            [lam], [1.0, lam - 1.0], r, axis=0, zi=((1.0 - lam) * start)[None, :]
        )
        return e, e[-1].copy()

    # -- fitting ----------------------------------------------------------------
    def fit(self, X: object, y: object = None) -> ResidualMonitor:
        """Learn the model, scales and limit curves from fault-free runs.

        Parameters
        ----------
        X : DataFrame or list of DataFrame
            Fault-free training runs covering the operating envelope the plant
            will visit (every set-point level and step size, both directions, a
            start-up, the noise levels). Each run is filtered from its own start.
        y : ignored

        Returns
        -------
        self
        """
        if not 0 < float(self.lam) <= 1:
            raise DataError(f"lam must lie in (0, 1]; got {self.lam}.")
        if not 0.5 < float(self.quantile) < 1:
            raise DataError(f"quantile must lie in (0.5, 1); got {self.quantile}.")
        frames = _as_frames(X)
        arrays = [self._arrays(f, fitting=True, min_samples=50) for f in frames]
        first_in, first_out = self._split(frames[0], fitting=True)
        self.inputs_ = [str(c) for c in first_in.columns]
        self.outputs_ = [str(c) for c in first_out.columns]
        for frame in frames[1:]:
            _, cols_out = self._split(frame, fitting=True)
            if list(cols_out.columns) != self.outputs_:
                raise DataError("All training runs must have the same columns.")
        u_all = np.vstack([a[0] for a in arrays])
        y_all = np.vstack([a[1] for a in arrays])
        self.input_mean_ = u_all.mean(axis=0)
        self.input_scale_ = u_all.std(axis=0, ddof=1)
        if np.any(self.input_scale_ <= 1e-12):
            bad = [self.inputs_[i] for i in np.flatnonzero(self.input_scale_ <= 1e-12)]
            raise DataError(
                f"Command(s) {bad} never change in the training data, so their effect "
                "cannot be learnt. Train on runs that visit the operating envelope."
            )
        z_all = (u_all - self.input_mean_) / self.input_scale_
        self.knots_ = hinge_knots(z_all, self.n_knots)
        output_scale = y_all.std(axis=0, ddof=1)
        self.output_mean_ = y_all.mean(axis=0)
        self.output_scale_ = output_scale
        self.output_range_ = np.quantile(y_all, [0.005, 0.995], axis=0)
        if np.any(output_scale <= 1e-12):
            bad = [self.outputs_[i] for i in np.flatnonzero(output_scale <= 1e-12)]
            raise DataError(f"Output(s) {bad} are constant in the training data.")
        longest = max(a[0].shape[0] for a in arrays)
        max_tau = self.max_time_constant or min(2**16, max(2, longest // 8))
        taus = 2.0 ** np.arange(0, np.floor(np.log2(max_tau)) + 1)
        self.design_ = _Design(taus=taus, poles=np.exp(-1.0 / taus))
        # How does each training run start: steady at its first command, or at
        # rest? Pick per run the start that explains its first settling window
        # best under a model fitted on the *other* runs (so that a run cannot
        # confirm its own wrong guess), refit; twice.
        starts = [np.asarray(u[0], dtype=np.float64) for u, _ in arrays]
        self.residual_scale_ = y_all.std(axis=0, ddof=1)
        window = max(10, int(self.design_.taus[-1] // 4))
        for _ in range(2):
            grams = []
            for (u, y), s0 in zip(arrays, starts, strict=True):
                F, _ = self._features(u, self._steady_filters(s0))
                grams.append((F.T @ F, F.T @ y))
            total_G = sum(g for g, _ in grams)
            total_b = sum(b for _, b in grams)
            for k, (u, y) in enumerate(arrays):
                if len(arrays) > 1:
                    weights = self._solve_gram(
                        total_G - grams[k][0], total_b - grams[k][1]
                    )
                else:
                    weights = self._solve_gram(total_G, total_b)
                best, best_error = starts[k], np.inf
                low, high = np.quantile(y, [0.01, 0.99], axis=0)
                if np.all((y[0] < low) | (y[0] > high)):
                    # every output starts outside the run's own range: a start-up
                    starts[k] = np.zeros_like(u[0])
                    continue
                for candidate in (np.zeros_like(u[0]), u[0], u[:window].mean(axis=0)):
                    F, _ = self._features(u[:window], self._steady_filters(candidate))
                    error = float(
                        (
                            ((y[:window] - F @ weights) / self.residual_scale_) ** 2
                        ).mean()
                    )
                    if error < best_error:
                        best, best_error = candidate, error
                starts[k] = best
            del grams
        self.weights_ = self._solve_gram(total_G, total_b)
        features = [
            self._features(u, self._steady_filters(s0))[0]
            for (u, _), s0 in zip(arrays, starts, strict=True)
        ]
        self._training_starts = starts
        self.settling_samples_ = self._settling_samples()  # of the command-only model
        if self.cross_outputs:
            oof = self._fit_cross(arrays, starts)
        else:
            self.weights_, oof = huber_fit(
                features, [y for _, y in arrays], self.n_folds, self.ridge
            )
        del features
        residuals = np.vstack(oof)
        median = np.median(residuals, axis=0)
        self.residual_scale_ = 1.4826 * np.median(np.abs(residuals - median), axis=0)
        self.residual_scale_ = np.where(
            self.residual_scale_ > 0,
            self.residual_scale_,
            residuals.std(axis=0) + 1e-12,
        )
        self.activity_scale_ = self.input_scale_.copy()
        smoothed, activity = [], []
        for (u, _), r, s0 in zip(arrays, oof, starts, strict=True):
            smoothed.append(self._ewma(r / self.residual_scale_, None)[0])
            activity.append(self._activity(u, s0)[0])
        E = np.vstack(smoothed)
        A = np.concatenate(activity)
        covariance = np.atleast_2d(np.cov(E, rowvar=False))
        self.precision_ = np.linalg.pinv(covariance)
        t2 = np.einsum("ij,jk,ik->i", E, self.precision_, E)
        q = np.einsum("ij,ij->i", E, E)
        (
            self.bin_edges_,
            self.t2_curve_,
            self.q_curve_,
            self.t2_release_curve_,
            self.q_release_curve_,
        ) = activity_curves(A, t2, q, self.n_bins, self.quantile, self.release_quantile)
        self.off_delay_ = (
            round(2.0 / float(self.lam))
            if self.off_delay is None
            else int(self.off_delay)
        )
        lengths = np.cumsum([0] + [len(e) for e in smoothed])
        base_t2, base_q = self.t2_curve_.copy(), self.q_curve_.copy()
        if self.margin is not None:
            self.margin_ = float(self.margin)
        else:
            self.margin_ = 4.0
            for factor in np.arange(0.5, 4.0 + 1e-9, 0.05):
                self.t2_curve_, self.q_curve_ = factor * base_t2, factor * base_q
                rate = self._alarm_rate(t2, q, A, lengths)
                if rate <= self.target_alarm_rate:
                    self.margin_ = float(factor)
                    break
        self.t2_curve_, self.q_curve_ = self.margin_ * base_t2, self.margin_ * base_q
        self.oof_alarm_rate_ = self._alarm_rate(t2, q, A, lengths)
        alarms = [self.evaluate(f).alarm for f in frames]
        self.training_alarm_rate_ = float(np.mean(np.concatenate(alarms)))
        return self

    def _solve_gram(self, G: np.ndarray, b: np.ndarray) -> np.ndarray:
        A = G.copy()
        A[np.diag_indices_from(A)] += float(self.ridge) * np.trace(A) / A.shape[0]
        return np.linalg.solve(A, b)

    def _settling_samples(self) -> int:
        """Time for the fitted model's step responses to settle within 5 %."""
        horizon = int(min(8 * self.design_.taus[-1], 2**18))
        worst = 1
        for i in range(len(self.inputs_)):
            for level in (-1.0, 1.0):
                u = np.tile(self.input_mean_, (horizon, 1))
                u[1:, i] += level * self.input_scale_[i]
                F, _ = self._features(u, None)
                y = F @ self.weights_
                change = y - y[0]
                final = change[-1]
                tolerance = 0.05 * np.maximum(np.abs(final), 1e-12)
                outside = np.abs(change - final) > tolerance
                for j in range(outside.shape[1]):
                    idx = np.flatnonzero(outside[:, j])
                    if idx.size:
                        worst = max(worst, int(idx[-1]) + 1)
        return worst

    def _alarm_rate(self, t2, q, activity, lengths) -> float:
        """Alarm rate of the full alarm logic on out-of-fold training statistics."""
        t2_limit, q_limit = self._limits(activity)
        exceed = (t2 > t2_limit) | (q > q_limit)
        t2_release, q_release = self._release_levels(activity, t2_limit, q_limit)
        release = (t2 < t2_release) & (q < q_release)
        alarms = 0
        for a, b in pairwise(lengths):
            alarm, _ = _alarm_logic(
                exceed[a:b], release[a:b], self.on_delay, self.off_delay_, False, 0, 0
            )
            alarms += int(alarm.sum())
        return alarms / max(int(lengths[-1]), 1)

    def _release_levels(self, activity, t2_limit, q_limit):
        index = _activity_bin(self.bin_edges_, activity)
        return (
            np.minimum(self.t2_release_curve_[index], t2_limit),
            np.minimum(self.q_release_curve_[index], q_limit),
        )

    def _limits(self, activity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        index = _activity_bin(self.bin_edges_, activity)
        return self.t2_curve_[index], self.q_curve_[index]

    # -- scoring ----------------------------------------------------------------
    def _steady_filters(self, u0: np.ndarray) -> np.ndarray:
        """Filter states of a plant resting at the constant input ``u0``."""
        phi = self._phi(np.atleast_2d(u0))[0]
        return np.repeat(
            phi, self.design_.poles.size
        )  # layout: term j, pole i -> j*k+i

    def _initial_filters(
        self, u: np.ndarray, y: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Start a record where the plant is: the steady input that explains ``y[0]``.

        Candidates: the plant at rest (zero input), and steady states at inputs on a
        grid over the training range (each input in turn, the others at the first
        command). The first command alone is a poor guide: a controller output is
        noisy. Uses the first sample only, so it is causal.

        Returns
        -------
        filters, start_input
            The filter states and the steady input chosen (the activity's start).
        """
        if np.all((y[0] < self.output_range_[0]) | (y[0] > self.output_range_[1])):
            # every output starts outside the training range: a start-up from rest
            rest = np.zeros(u.shape[1])
            state = self._steady_filters(rest)
            if self.cross_outputs:
                _, cross_state = self._cross_features(y[:1], None)
                state = np.concatenate([state, cross_state])
            return state, rest
        candidates = [np.zeros(u.shape[1]), u[0]]
        for i in range(u.shape[1]):
            low = self.input_mean_[i] - 3 * self.input_scale_[i]
            high = self.input_mean_[i] + 3 * self.input_scale_[i]
            for value in np.linspace(low, high, 121):
                candidate = u[0].copy()
                candidate[i] = value
                candidates.append(candidate)
        states = np.array([self._steady_filters(c) for c in candidates])
        features = np.vstack(
            [
                self._features(np.atleast_2d(c), st)[0]
                for c, st in zip(candidates, states, strict=True)
            ]
        )
        prediction = features @ self.weights_
        cross_state = None
        if self.cross_outputs:
            X, cross_state = self._cross_features(y[:1], None)
            prediction = prediction + X[0] @ self.cross_weights_
        errors = ((y[0] - prediction) / self.residual_scale_) ** 2
        best = int(np.argmin(errors.sum(axis=1)))
        start_input = np.array(candidates[best])
        if cross_state is None:
            return states[best], start_input
        return np.concatenate([states[best], cross_state]), start_input

    def evaluate(self, X: object, *, state: ResidualState | None = None) -> Result:
        """Residuals, statistics, limits and alarms of each sample.

        Parameters
        ----------
        X : DataFrame or ndarray
            Commands and outputs (other excluded columns are ignored); an array
            has the columns of :attr:`feature_names_in_` in that order.
        state : ResidualState, optional
            State of the previous chunk of the same stream.

        Returns
        -------
        Result
            Statistics ``t2`` and ``q`` of the smoothed, scaled residual vector
            against limits that depend on the command activity (column
            ``activity``); ``alarm`` after the on-delay, hysteresis and
            off-delay logic; blame: the smoothed scaled residual of each output.
        """
        check_is_fitted(self, "weights_")
        if isinstance(X, np.ndarray):
            names = list(self.feature_names_in_)
            array = np.atleast_2d(X)
            if array.ndim != 2 or array.shape[1] != len(names):
                raise DataError(
                    f"X has shape {np.shape(X)}; expected (n, {len(names)}) "
                    f"columns {names}."
                )
            X = pd.DataFrame(array, columns=names)
        frame = _as_frames(X)[0]
        u, y = self._arrays(frame, fitting=False)
        if state is None:
            filters, activity_state = self._initial_filters(u, y)
            ewma_state = None
            in_alarm, above, below, n_seen = False, 0, 0, 0
        else:
            filters, activity_state, ewma_state = (
                state.filters,
                state.activity,
                state.ewma,
            )
            in_alarm, above, below, n_seen = (
                state.in_alarm,
                state.above,
                state.below,
                state.n_seen,
            )
        prediction, filters = self._predict(u, y, filters)
        r = (y - prediction) / self.residual_scale_
        e, ewma_state = self._ewma(r, ewma_state)
        activity, activity_state = self._activity(u, activity_state)
        t2 = np.einsum("ij,jk,ik->i", e, self.precision_, e)
        q = np.einsum("ij,ij->i", e, e)
        t2_limit, q_limit = self._limits(activity)
        alarm_t2 = t2 > t2_limit
        alarm_q = q > q_limit
        exceed = alarm_t2 | alarm_q
        t2_release, q_release = self._release_levels(activity, t2_limit, q_limit)
        release = (t2 < t2_release) & (q < q_release)
        alarm, (in_alarm, above, below) = _alarm_logic(
            exceed, release, self.on_delay, self.off_delay_, in_alarm, above, below
        )
        new_state = ResidualState(
            filters=filters,
            activity=activity_state,
            ewma=ewma_state,
            in_alarm=in_alarm,
            above=above,
            below=below,
            n_seen=n_seen + u.shape[0],
        )
        return Result(
            statistics={"t2": t2, "q": q},
            limits={"t2": t2_limit, "q": q_limit},
            exceed={"t2": alarm_t2, "q": alarm_q},
            alarm=alarm,
            rule="either",
            state=new_state,
            blame=pd.DataFrame(e, columns=self.outputs_),
            columns={"activity": activity},
            index=frame.index,
        )

    @property
    def feature_names_in_(self) -> np.ndarray:
        """Variables the model reads: the commands, then the outputs."""
        check_is_fitted(self, "weights_")
        return np.asarray([*self.inputs_, *self.outputs_], dtype=object)

    def blame_names(self) -> list[str]:
        """The outputs: blame is per measured output."""
        self.check_fitted()
        return list(self.outputs_)

    def summary(self) -> str:
        """One line describing the fitted model."""
        self.check_fitted()
        return (
            f"residual detector: inputs {self.inputs_}, outputs {self.outputs_}; "
            f"settling {self.settling_samples_} samples; training alarm rate "
            f"{100 * self.training_alarm_rate_:.3f} %"
        )

    def contributions(self, X: object, rows: object = None) -> pd.Series:
        """Mean |smoothed scaled residual| of each output over ``rows``: the blame."""
        values = self.evaluate(X).blame.abs()
        if rows is not None:
            values = values.iloc[rows]
        return values.mean().sort_values(ascending=False)

    # -- persistence ------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Parameters and fitted arrays as plain JSON-able data."""
        check_is_fitted(self, "weights_")
        params = self.get_params()
        params["inputs"] = list(params["inputs"])
        params["exclude"] = list(params["exclude"])
        return {
            "params": params,
            "inputs": self.inputs_,
            "outputs": self.outputs_,
            "taus": self.design_.taus.tolist(),
            "input_mean": self.input_mean_.tolist(),
            "input_scale": self.input_scale_.tolist(),
            "knots": self.knots_.tolist(),
            "weights": self.weights_.tolist(),
            "cross_weights": (
                self.cross_weights_.tolist() if self.cross_outputs else None
            ),
            "output_mean": self.output_mean_.tolist(),
            "output_scale": self.output_scale_.tolist(),
            "output_range": self.output_range_.tolist(),
            "residual_scale": self.residual_scale_.tolist(),
            "precision": self.precision_.tolist(),
            "activity_scale": self.activity_scale_.tolist(),
            "settling_samples": int(self.settling_samples_),
            "bin_edges": self.bin_edges_.tolist(),
            "t2_curve": self.t2_curve_.tolist(),
            "q_curve": self.q_curve_.tolist(),
            "t2_release_curve": self.t2_release_curve_.tolist(),
            "q_release_curve": self.q_release_curve_.tolist(),
            "off_delay": int(self.off_delay_),
            "margin": float(self.margin_),
            "oof_alarm_rate": float(self.oof_alarm_rate_),
            "training_alarm_rate": float(self.training_alarm_rate_),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ResidualMonitor:
        """Rebuild a fitted detector from :meth:`to_dict` output."""
        params = dict(cls.current_params(data["params"]))
        monitor = cls(**params)
        monitor.inputs_ = list(data["inputs"])
        monitor.outputs_ = list(data["outputs"])
        taus = np.asarray(data["taus"], dtype=np.float64)
        monitor.design_ = _Design(taus=taus, poles=np.exp(-1.0 / taus))
        for name in (
            "input_mean",
            "input_scale",
            "residual_scale",
            "activity_scale",
            "bin_edges",
            "t2_curve",
            "q_curve",
            "t2_release_curve",
            "q_release_curve",
        ):
            setattr(monitor, name + "_", np.asarray(data[name], dtype=np.float64))
        monitor.weights_ = np.asarray(data["weights"], dtype=np.float64)
        monitor.output_mean_ = np.asarray(data["output_mean"], dtype=np.float64)
        monitor.output_scale_ = np.asarray(data["output_scale"], dtype=np.float64)
        monitor.output_range_ = np.asarray(data["output_range"], dtype=np.float64)
        if monitor.cross_outputs:
            monitor.cross_weights_ = np.asarray(data["cross_weights"], dtype=np.float64)
        monitor.precision_ = np.asarray(data["precision"], dtype=np.float64)
        monitor.settling_samples_ = int(data["settling_samples"])
        monitor.off_delay_ = int(data["off_delay"])
        monitor.margin_ = float(data["margin"])
        monitor.oof_alarm_rate_ = float(data["oof_alarm_rate"])
        monitor.training_alarm_rate_ = float(data["training_alarm_rate"])
        monitor.knots_ = np.asarray(data["knots"], dtype=np.float64)
        if monitor.weights_.shape != (monitor._n_features(), len(monitor.outputs_)):
            raise DataError("Corrupt ResidualMonitor: weights do not match the design.")
        return monitor


def huber_fit(
    features: list[np.ndarray], ys: list[np.ndarray], n_folds: int, ridge: float
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Huber-weighted least squares (IRLS): the weights and out-of-fold residuals.

    A stretch of training data that the model cannot represent (a start-up
    from an empty vessel, far outside the operating range) would otherwise
    pull the fit everywhere; Huber weights ``min(1, 2 s / |r|)`` (``s`` the
    robust residual scale of each output) limit its pull. Folds: ``n_folds``
    contiguous blocks inside every run.
    """
    m = ys[0].shape[1]
    folds = n_folds
    edges = [np.linspace(0, len(F), folds + 1).astype(int) for F in features]
    weights = [np.ones_like(y) for y in ys]

    def grams(weights):
        G = np.zeros((folds, m, features[0].shape[1], features[0].shape[1]))
        b = np.zeros((folds, m, features[0].shape[1]))
        for F, y, w, e in zip(features, ys, weights, edges, strict=True):
            for fold in range(folds):
                Fs, ys_, ws = (
                    F[e[fold] : e[fold + 1]],
                    y[e[fold] : e[fold + 1]],
                    w[e[fold] : e[fold + 1]],
                )
                for j in range(m):
                    weighted = Fs * ws[:, j : j + 1]
                    G[fold, j] += Fs.T @ weighted
                    b[fold, j] += weighted.T @ ys_[:, j]
        return G, b

    def solve(G, b):
        W = np.empty((G.shape[-1], m))
        for j in range(m):
            A = G[j].copy()
            A[np.diag_indices_from(A)] += float(ridge) * np.trace(A) / A.shape[0]
            W[:, j] = np.linalg.solve(A, b[j])
        return W

    for _ in range(3):
        G, b = grams(weights)
        W = solve(G.sum(axis=0), b.sum(axis=0))
        residuals = [y - F @ W for F, y in zip(features, ys, strict=True)]
        stacked = np.vstack(residuals)
        scale = 1.4826 * np.median(np.abs(stacked - np.median(stacked, axis=0)), axis=0)
        scale = np.where(scale > 0, scale, stacked.std(axis=0) + 1e-12)
        weights = [
            np.minimum(1.0, 2.0 * scale / np.maximum(np.abs(r), 1e-300))
            for r in residuals
        ]
    G, b = grams(weights)
    coef = solve(G.sum(axis=0), b.sum(axis=0))
    oof = []
    fold_weights = [
        solve(G.sum(axis=0) - G[k], b.sum(axis=0) - b[k]) for k in range(folds)
    ]
    for F, y, e in zip(features, ys, edges, strict=True):
        r = np.empty_like(y)
        for fold in range(folds):
            a, z = e[fold], e[fold + 1]
            r[a:z] = y[a:z] - F[a:z] @ fold_weights[fold]
        oof.append(r)
    return coef, oof


def activity_curves(
    activity: np.ndarray,
    t2: np.ndarray,
    q: np.ndarray,
    n_bins: int,
    quantile: float,
    release_quantile: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Limit and release curves over the command activity.

    Bin edges (0, then quantiles of the activity above its median), and per bin
    the ``quantile`` and ``release_quantile`` of ``t2`` and ``q`` (a bin with
    under 20 samples takes the previous bin's), made non-decreasing. Returns
    ``edges, t2_curve, q_curve, t2_release_curve, q_release_curve``.
    """
    quiet = activity <= np.quantile(activity, 0.5)
    edges = np.unique(np.quantile(activity[~quiet], np.linspace(0, 1, n_bins)))
    edges = np.concatenate([[0.0], edges])
    t2_curve, q_curve, t2_rel, q_rel = [], [], [], []
    for k in range(edges.size):
        low = edges[k]
        high = edges[k + 1] if k + 1 < edges.size else np.inf
        in_bin = (activity >= low) & (activity < high) if k else activity <= edges[1]
        if in_bin.sum() < 20:
            t2_curve.append(t2_curve[-1] if t2_curve else np.quantile(t2, quantile))
            q_curve.append(q_curve[-1] if q_curve else np.quantile(q, quantile))
            t2_rel.append(t2_rel[-1] if t2_rel else np.quantile(t2, release_quantile))
            q_rel.append(q_rel[-1] if q_rel else np.quantile(q, release_quantile))
            continue
        t2_curve.append(np.quantile(t2[in_bin], quantile))
        q_curve.append(np.quantile(q[in_bin], quantile))
        t2_rel.append(np.quantile(t2[in_bin], release_quantile))
        q_rel.append(np.quantile(q[in_bin], release_quantile))
    return (
        edges,
        np.maximum.accumulate(np.asarray(t2_curve)),
        np.maximum.accumulate(np.asarray(q_curve)),
        np.maximum.accumulate(np.asarray(t2_rel)),
        np.maximum.accumulate(np.asarray(q_rel)),
    )


def _activity_bin(edges: np.ndarray, activity: np.ndarray) -> np.ndarray:
    """Index of the activity bin of each sample (bins start at ``edges``)."""
    return np.clip(
        np.searchsorted(edges, activity, side="right") - 1, 0, edges.size - 1
    )


def _alarm_logic(
    exceed: np.ndarray,
    release: np.ndarray,
    on_delay: int,
    off_delay: int,
    in_alarm: bool,
    above: int,
    below: int,
) -> tuple[np.ndarray, tuple[bool, int, int]]:
    """On-delay, hysteresis and off-delay (:func:`faultwatch.alarms.hysteresis`).

    An alarm starts after ``on_delay + 1`` consecutive exceedances and ends after
    ``off_delay + 1`` consecutive samples in the release region.
    """
    alarm, in_alarm, above, below = hysteresis(
        exceed,
        release,
        on_delay=on_delay,
        off_delay=off_delay,
        active=in_alarm,
        run_exceed=above,
        run_release=below,
    )
    return alarm, (in_alarm, above, below)
