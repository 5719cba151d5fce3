"""The Kalman detector :class:`KalmanMonitor`, estimator of :mod:`faultwatch.kalman`.

The class holds the parameters, the column handling, :meth:`KalmanMonitor.fit`
(which runs the steps of :class:`~faultwatch.kalman.identification.Identification`
and :class:`~faultwatch.kalman.calibration.Calibration`), scoring
(:meth:`KalmanMonitor.evaluate`: the filters of
:class:`~faultwatch.kalman.filtering.Filtering`, then the alarm step
:meth:`KalmanMonitor._decide`, which returns a
:class:`~faultwatch.kalman.model.Decision`) and persistence. The method is
described in :mod:`faultwatch.kalman`.

May import: NumPy, pandas, :mod:`faultwatch._base`, :mod:`faultwatch._validation`,
:mod:`faultwatch.exceptions`, :mod:`faultwatch.hinge`, :mod:`faultwatch.sequential`,
:mod:`faultwatch.kalman.calibration`, :mod:`faultwatch.kalman.filtering`,
:mod:`faultwatch.kalman.identification`, :mod:`faultwatch.kalman.model`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
import pandas as pd

from .._base import Detector, Result, as_runs, register_detector
from .._validation import check_array, frame_to_array
from ..exceptions import DataError
from ..hinge import hinge_basis, hinge_knots
from ..sequential import cusum, mewma
from .calibration import Calibration
from .filtering import Filtering
from .identification import Identification
from .model import Decision, KalmanState, OutputModel, finite_or_none

__all__ = ["KalmanMonitor"]


@register_detector
class KalmanMonitor(Identification, Calibration, Filtering, Detector):
    """Identified output-error models, a Kalman filter and a MEWMA of its innovations.

    Parameters
    ----------
    inputs : sequence of str
        The commanded columns (``--commands``): plant inputs such as ``u_cmd``, and
        set-points if given (recognised and not used to predict the plant).
    exclude : sequence of str
        Columns that are neither commands nor monitored outputs.
    max_poles : int, default 2
        Largest number of poles per output model (chosen by cross-validation).
    n_knots : int, default 7
        Hinge knots of the full input basis (quantiles of the training inputs);
        the cross-validation also tries 3 knots and none.
    lam : float, default 0.2
        MEWMA weight λ.
    retention : float, default 0.8
        Share of a persistent bias the steady-state filter keeps in its innovation;
        sets the process noise of each output (1.0: no process noise).
    protect : float, default 4.0
        Skip the measurement update of an output whose whitened innovation is
        beyond this many standard deviations.
    smooth_protect : float or None, default 6.0
        Also skip it while the EWMA (weight ``lam``) of an identified output's
        whitened innovations is beyond this many times its white-noise spread
        ``sqrt(λ / (2 - λ))``: a moderate persistent fault (below ``protect``
        per sample) is then not absorbed into the state, so it leaves no tail
        when it ends. None: per-sample protection only. (Not applied to a
        physics-shaped output, which has its own recovery logic.)
    step_hold : float or None, default 1.0
        A physics-shaped output locked out by its innovation is re-anchored at
        the measurement (once the memoryless equilibrium check has passed for
        three of its low-pass time constants) only if the locked-out innovation
        has also moved, since the lockout settled, by more than this many times
        the check's band. A sensor step (a bias) keeps the innovation at the
        step whatever the plant does, so it is not re-anchored: in closed loop
        the controller's transient can pass the memoryless check by coincidence,
        and a re-anchored filter would cut the alarm and unlearn the bias after
        the fault (a tail). A filter that drifted from the plant during a fault
        sees its innovation change and is re-anchored as before. None: the check
        alone.
    cusum_hold : bool, default True
        An alarm ends only once a two-sided CUSUM of each channel's whitened
        innovations (Page 1954; Basseville & Nikiforov 1993, §2.2) has also
        fallen below its hold level: a slow drift or a fault whose MEWMA
        statistic dips below the release level for a moment keeps one alarm,
        while the sum grows only as long as the shift exceeds the reference
        ``cusum_drift``. Reference, hold level (the ``release_quantile`` of the
        cross-validated training statistic) and cap (hold level plus the
        off-delay) are set by :meth:`_fit_cusum`. False: the MEWMA alone.
    cusum_drift : float or None, default None
        The CUSUM's reference in whitened standard deviations. None: for each
        channel the mean shift at which it alone holds the MEWMA statistic at its
        release level, ``sqrt(release / W_jj)``.
    clip : float, default 8.0
        Whitened innovations enter the MEWMA limited to this many standard
        deviations (times the channel's normal MEWMA spread relative to white
        noise, if larger), so that it forgets a large fault within a few samples
        while one channel alone can still exceed the limit.
    quantile : float, default 0.999
        Quantile of each fold's cross-validated T² that sets the limit.
    margin : float, default 1.0
        Smallest factor on the pooled cross-validated quantile; raised in steps of
        5 % until the alarm logic on the cross-validated training statistics alarms
        on at most ``target_alarm_rate`` of the samples.
    target_alarm_rate : float, default 0.001
    release_quantile : float, default 0.98
        Quantile of the cross-validated T² below which an alarm may end (and of
        the CUSUM hold level; it sets the CUSUM reference too). 0.99 until
        2026-12-25 (docs/detector.md, "Session 10: plant gaps": a slow drift
        growing through the limit gave fewer alarms with 0.98); models saved
        before keep their fitted release level and hold.
    on_delay : int, optional
        Extra samples above the limit before an alarm starts; default
        ``round(1/lam)`` (the MEWMA's time constant).
    off_delay : int, optional
        Extra samples below the release level before an alarm ends; default
        ``round(2/lam)``.
    region_bins : int or None, default 8
        Operating regions for the innovations' normal spread: quantile bins of the
        (first) plant input over the training samples. In each region the
        cross-validated training innovations' MEWMA spread relative to white noise
        (at least 1; a region holding under 1 % of the samples takes the
        channel's largest) divides the whitened innovations, so a region where
        the identified model is poorer (a pump's dead band, a saturation) is
        judged by its own normal spread and the limit need not be set by it.
        None: one region.
    n_folds : int, default 5
        Cross-validation folds: fold ``f`` holds the ``f``-th of ``n_folds``
        contiguous blocks of every run.
    envelope_margin : float or None, default 0.1
        A measured output further outside the range it had in training than this
        share of that range raises the alarm by itself (statistic ``envelope``,
        limit 1): the identified models extrapolate there, so their innovations
        cannot vouch for normal operation (a vessel overfilled while its level
        sensor read zero looks self-consistent once the sensor is back). None
        switches the check off.
    rest_start : bool, default False
        True: a record whose first measured outputs are nearer the plant at rest
        (the steady state of zero commands) than the first command's steady
        state starts the filter at rest, as a step from zero commands (an
        open-loop start-up: the state does not jump to a measurement far from
        the first command's steady state and then follow the wrong dynamics).
        An option, not the default (docs/detector.md, "Session 10: plant gaps");
        models saved before it load with it off.

    Attributes
    ----------
    inputs_ : list of str
        The command columns read.
    plant_inputs_ : list of str
        The commands that drive the models (set-points removed).
    references_ : list of str
        Commands recognised as set-points.
    outputs_ : list of str
    models_ : list of OutputModel
    precision_ : ndarray
        Inverse covariance of the MEWMA vector.
    limit_, release_ : float
    cusum_reference_ : ndarray
        The CUSUM's reference per output (whitened standard deviations).
    cusum_level_, cusum_cap_ : float
        Its hold level and cap (infinite with ``cusum_hold`` False).
    cv_ : dict
        Cross-validation record (chosen time constants, knots, CV errors).
    """

    method: ClassVar[str] = "kalman"
    renamed_params: ClassVar[dict[str, str]] = {"ewma": "lam"}
    state_type: ClassVar[type] = KalmanState
    needs_commands: ClassVar[bool] = True
    supports_missing: ClassVar[bool] = True
    fitted_attribute: ClassVar[str] = "models_"

    def __init__(
        self,
        *,
        inputs: Sequence[str] = ("u_cmd",),
        exclude: Sequence[str] = ("time", "timestamp", "setpoint"),
        max_poles: int = 2,
        n_knots: int = 7,
        lam: float = 0.2,
        retention: float = 0.8,
        protect: float = 4.0,
        smooth_protect: float | None = 6.0,
        step_hold: float | None = 1.0,
        cusum_hold: bool = True,
        cusum_drift: float | None = None,
        clip: float = 8.0,
        quantile: float = 0.999,
        margin: float = 1.0,
        target_alarm_rate: float = 0.001,
        release_quantile: float = 0.98,
        on_delay: int | None = None,
        off_delay: int | None = None,
        n_folds: int = 5,
        envelope_margin: float | None = 0.1,
        region_bins: int | None = 8,
        rest_start: bool = False,
    ) -> None:
        self.inputs = inputs
        self.exclude = exclude
        self.max_poles = max_poles
        self.n_knots = n_knots
        self.lam = lam
        self.retention = retention
        self.protect = protect
        self.smooth_protect = smooth_protect
        self.step_hold = step_hold
        self.cusum_hold = cusum_hold
        self.cusum_drift = cusum_drift
        self.clip = clip
        self.quantile = quantile
        self.margin = margin
        self.target_alarm_rate = target_alarm_rate
        self.release_quantile = release_quantile
        self.on_delay = on_delay
        self.off_delay = off_delay
        self.envelope_margin = envelope_margin
        self.n_folds = n_folds
        self.region_bins = region_bins
        self.rest_start = rest_start

    def _split_fit(self, frame: pd.DataFrame) -> tuple[list[str], list[str]]:
        """The commands present in a training run, and its outputs."""
        columns = [str(c) for c in frame.columns]
        inputs = [str(c) for c in self.inputs]
        excluded = set(map(str, self.exclude)) - set(inputs)
        outputs = [c for c in columns if c not in inputs and c not in excluded]
        if not outputs:
            raise DataError("No measured outputs left to monitor besides the commands.")
        return [c for c in inputs if c in columns], outputs

    def _arrays(
        self, X: object, *, allow_missing: bool = False
    ) -> tuple[np.ndarray, np.ndarray, pd.Index | None]:
        """Commands and outputs of a record in model column order (NaN cells kept
        when ``allow_missing``; inf and text are always refused)."""
        names = [*self.inputs_, *self.outputs_]

        def check(values: np.ndarray) -> np.ndarray:
            if not allow_missing:
                return check_array(values, name="X", feature_names=names)
            values = np.atleast_2d(np.asarray(values, dtype=np.float64))
            holes = np.isnan(values)
            check_array(np.where(holes, 0.0, values), name="X", feature_names=names)
            return values

        if isinstance(X, np.ndarray):
            array = np.atleast_2d(np.asarray(X, dtype=np.float64))
            if array.ndim != 2 or array.shape[1] != len(names):
                raise DataError(
                    f"X has shape {np.shape(X)}; expected (n, {len(names)}) "
                    f"columns {names}."
                )
            array = check(array)
            index = None
        elif isinstance(X, pd.DataFrame):
            columns = [str(c) for c in X.columns]
            if any(c not in columns for c in self.references_):
                X = X.assign(**{c: 0.0 for c in self.references_ if c not in columns})
                columns = [str(c) for c in X.columns]
            missing = [c for c in names if c not in columns]
            if missing:
                raise DataError(
                    f"The data lacks variable(s) {missing} of the model "
                    f"(expects {names})."
                )
            extra = [
                c for c in columns if c not in names and c not in set(self.exclude)
            ]
            if extra:
                raise DataError(
                    f"Column(s) {extra} are not in the model (expects {names}). Remove "
                    "them or pass --ignore-extra."
                )
            frame = X.copy()
            frame.columns = columns
            array = check(frame_to_array(frame[names]))
            index = X.index
        else:
            raise DataError(
                "KalmanMonitor needs a DataFrame with named columns or an "
                "array in the model's column order."
            )
        m = len(self.inputs_)
        return array[:, :m], array[:, m:], index

    @property
    def feature_names_in_(self) -> np.ndarray:
        """Variables the model reads: the commands, then the outputs."""
        self.check_fitted()
        return np.asarray([*self.inputs_, *self.outputs_], dtype=object)

    @property
    def optional_variables_(self) -> list[str]:
        """Variables a record may lack: the recognised set-points (never used to
        predict; ``evaluate`` fills them in when absent)."""
        self.check_fitted()
        return list(self.references_)

    def blame_names(self) -> list[str]:
        """Blame is per monitored output."""
        self.check_fitted()
        return list(self.outputs_)

    def _phi(self, u: np.ndarray) -> np.ndarray:
        """Input basis: each autoscaled plant input and its hinges."""
        return hinge_basis(self._z(u), self.knots_)

    def _z(self, u: np.ndarray) -> np.ndarray:
        return (u[:, self.plant_index_] - self.input_mean_) / self.input_scale_

    def _check_params(self) -> None:
        if not 0 < float(self.lam) <= 1:
            raise DataError(f"lam must lie in (0, 1]; got {self.lam}.")
        if not 0.5 < float(self.quantile) < 1:
            raise DataError(f"quantile must lie in (0.5, 1); got {self.quantile}.")
        if not 0 < float(self.retention) <= 1:
            raise DataError(f"retention must lie in (0, 1]; got {self.retention}.")
        if int(self.max_poles) < 0 or int(self.n_knots) < 0:
            raise DataError("max_poles and n_knots must be >= 0.")
        if float(self.protect) <= 0:
            raise DataError(f"protect must be > 0; got {self.protect}.")
        if self.smooth_protect is not None and not float(self.smooth_protect) > 0:
            raise DataError(
                f"smooth_protect must be > 0 or None; got {self.smooth_protect}."
            )
        if self.step_hold is not None and not float(self.step_hold) >= 0:
            raise DataError(f"step_hold must be >= 0 or None; got {self.step_hold}.")
        if not isinstance(self.cusum_hold, bool | np.bool_):
            raise DataError(
                f"cusum_hold must be True or False; got {self.cusum_hold!r}."
            )
        if not isinstance(self.rest_start, bool | np.bool_):
            raise DataError(
                f"rest_start must be True or False; got {self.rest_start!r}."
            )
        if self.cusum_drift is not None and not float(self.cusum_drift) > 0:
            raise DataError(f"cusum_drift must be > 0 or None; got {self.cusum_drift}.")
        if self.envelope_margin is not None and not float(self.envelope_margin) >= 0:
            raise DataError(
                f"envelope_margin must be >= 0 or None; got {self.envelope_margin}."
            )

    def fit(self, X: object, y: object = None) -> KalmanMonitor:
        """Identify the models and learn the limits from fault-free runs.

        Parameters
        ----------
        X : DataFrame or list of DataFrame
            Fault-free runs covering the operating envelope (levels, step sizes and
            directions, the noise levels; a start-up if records may start at rest).
        y : ignored

        Returns
        -------
        self
        """
        self._check_params()
        frames = as_runs(X)
        if not all(isinstance(f, pd.DataFrame) for f in frames):
            raise DataError("KalmanMonitor needs DataFrames (named columns) to fit.")
        inputs = [str(c) for c in self.inputs]
        present, outputs = self._split_fit(frames[0])
        seen = set(present)
        for frame in frames[1:]:
            have, cols = self._split_fit(frame)
            if cols != outputs:
                raise DataError("All training runs must have the same columns.")
            seen |= set(have)
        missing = [c for c in inputs if c not in seen]
        if missing:
            columns = [str(c) for c in frames[0].columns]
            raise DataError(
                f"Command column(s) {missing} not in the data (columns: {columns}). "
                "Name the commanded inputs with --commands."
            )
        self.inputs_, self.outputs_ = inputs, outputs
        runs, has = [], []
        for frame in frames:
            cols = [str(c) for c in frame.columns]
            f = frame.copy()
            f.columns = cols
            here = [c for c in inputs if c in cols]
            arr = check_array(
                frame_to_array(f[[*here, *outputs]]),
                name="training run",
                feature_names=[*here, *outputs],
                min_samples=50,
            )
            u = np.zeros((arr.shape[0], len(inputs)))  # an absent command reads 0
            for k, c in enumerate(here):
                u[:, inputs.index(c)] = arr[:, k]
            runs.append((u, arr[:, len(here) :]))
            has.append([c in cols for c in inputs])
        self._has = np.asarray(has, dtype=bool)
        u_all = np.vstack([r[0] for r in runs])
        y_all = np.vstack([r[1] for r in runs])
        constant = [
            name
            for name, sd in zip(outputs, y_all.std(axis=0), strict=True)
            if not sd > 0
        ]
        if constant:
            raise DataError(
                f"Output column(s) {constant} are constant in the training "
                "data; leave them out with --exclude."
            )
        refs = self._references(runs)
        plant = [i for i in range(len(inputs)) if i not in refs] or list(
            range(len(inputs))
        )
        absent = [inputs[i] for i in plant if not self._has[:, i].all()]
        if absent:
            raise DataError(
                f"Command column(s) {absent} are missing from some training runs; "
                "only a "
                "set-point (a command an output tracks) may be absent."
            )
        del self._has
        self.references_ = [inputs[i] for i in refs if i not in plant]
        self.plant_index_ = np.asarray(plant, dtype=int)
        self.plant_inputs_ = [inputs[i] for i in plant]
        v = u_all[:, self.plant_index_]
        self.input_mean_ = v.mean(axis=0)
        self.input_range_ = np.vstack([v.min(axis=0), v.max(axis=0)])
        self.input_scale_ = v.std(axis=0)
        if np.any(self.input_scale_ <= 1e-12):
            raise DataError(
                f"The command(s) {self.plant_inputs_} are constant in the "
                "training data; the model needs them to vary."
            )
        z = (v - self.input_mean_) / self.input_scale_
        n_k = int(self.n_knots)
        self.knots_ = hinge_knots(z, n_k, inside_range=True)
        self.output_range_ = np.vstack([y_all.min(axis=0), y_all.max(axis=0)])
        self._identify(runs)
        self._calibrate(runs)
        return self

    @property
    def cusum_cap_(self) -> float:
        """Cap of each CUSUM sum: the hold level plus the off-delay."""
        return self.cusum_level_ + float(self._off_delay())

    def _on_delay(self) -> int:
        return (
            int(self.on_delay)
            if self.on_delay is not None
            else round(1 / float(self.lam))
        )

    def _off_delay(self) -> int:
        return (
            int(self.off_delay)
            if self.off_delay is not None
            else round(2 / float(self.lam))
        )

    def _clip(self, eps: np.ndarray) -> np.ndarray:
        """Whitened innovations limited to +-clip: a large fault is still far
        beyond the limit, and the MEWMA forgets it within a few samples."""
        c = float(self.clip) * getattr(self, "clip_scale_", np.ones(eps.shape[1]))
        return np.clip(eps, -c[None, :], c[None, :])

    def evaluate(
        self,
        X: object,
        *,
        state: KalmanState | None = None,
        missing: str = "error",
    ) -> Result:
        """Innovations, T², limit and alarm of each sample (pure, causal, chunkable).

        Parameters
        ----------
        X : DataFrame or ndarray
            Commands and outputs; an array has the columns of
            :attr:`feature_names_in_` in that order.
        state : KalmanState, optional
            The previous chunk's ``result.state``; None starts a new record.
        missing : {"error", "score"}
            ``"score"``: NaN cells are missing values. A missing output is
            predicted only (no measurement update; its innovation is NaN and adds
            nothing to the MEWMA, which decays); a missing command holds its last
            value, as a PLC's zero-order hold does. A row with every output
            missing, or a command never seen yet, is not scored (``scored``
            False, NaN statistics).

        Returns
        -------
        Result
            ``statistics={"t2": ...}``, ``columns`` with each output's innovation
            (``innovation_<name>``), ``blame`` per output.
        """
        self.check_fitted()
        if missing not in ("error", "score"):
            raise DataError(f"missing must be 'error' or 'score'; got {missing!r}.")
        u, y, index = self._arrays(X, allow_missing=missing == "score")
        n = u.shape[0]
        skip, scored, last = None, None, None
        if missing == "score":
            u, y, skip, scored, last = self._hold(u, y, state)
        if state is None:
            if n == 0:
                raise DataError("Empty record.")
            state = self._initial_state(
                u[0], y[0] if skip is None else np.where(skip[0], np.nan, y[0])
            )
        filtered = self._filter(u, y, state, skip)
        eps, innov = filtered.eps, filtered.innov
        if skip is not None:
            eps = np.where(skip, 0.0, eps)
            innov = np.where(skip, np.nan, innov)
        eps = self._regional(eps, self._z(u)[:, 0])
        envelope = self._envelope(y if skip is None else np.where(skip, np.nan, y))
        outside = envelope > 1.0
        decision = self._decide(eps, outside, scored, state)
        t2 = decision.t2
        if scored is not None:
            envelope = np.where(scored, envelope, np.nan)
        new_state = KalmanState(
            x=filtered.x,
            P=filtered.P,
            phi_last=filtered.phi_last if n else state.phi_last,
            z=decision.z_last.tolist(),
            alarm=decision.alarm_state,
            n_seen=state.n_seen + n,
            aux=filtered.aux,
            loop=filtered.loop,
            z_hist=filtered.z_hist,
            last=list(map(float, last)) if last is not None else list(state.last),
            cusum=(
                decision.cusum_last.tolist()
                if decision.cusum_last is not None
                else list(state.cusum)
            ),
        )
        blame = pd.DataFrame((decision.z / self.z_scale_) ** 2, columns=self.outputs_)
        if index is not None:
            blame.index = index
        columns = {
            f"innovation_{name}": innov[:, j] for j, name in enumerate(self.outputs_)
        }
        if decision.cusum is not None:
            columns["cusum"] = decision.cusum
        if self.envelope_margin is None:
            statistics, limits = {"t2": t2}, {"t2": self.limit_}
            exceeds, rule = {"t2": decision.exceed}, "t2"
        else:
            statistics = {"t2": t2, "envelope": envelope}
            limits = {"t2": self.limit_, "envelope": 1.0}
            exceeds = {"t2": t2 > self.limit_, "envelope": outside}
            rule = "either"
        return Result(
            statistics=statistics,
            limits=limits,
            exceed=exceeds,
            alarm=decision.alarm,
            rule=rule,
            state=new_state,
            blame=blame,
            columns=columns,
            index=index,
            scored=scored,
        )

    def _decide(
        self,
        eps: np.ndarray,
        outside: np.ndarray,
        scored: np.ndarray | None,
        state: KalmanState,
    ) -> Decision:
        """From regionally scaled whitened innovations to the alarm (pure, chunkable).

        The MEWMA statistic ``T²`` starts an alarm above ``limit_`` (or an output
        outside its envelope); the alarm ends after ``off_delay + 1`` samples with
        ``T²`` below ``release_``, inside the envelope and, with ``cusum_hold``,
        the CUSUM below ``cusum_level_`` (see :meth:`_fit_cusum`).

        Returns a :class:`~faultwatch.kalman.model.Decision` (``cusum`` and
        ``cusum_last`` None without the CUSUM hold; ``t2`` and ``cusum`` NaN on
        rows not scored).
        """
        clipped = self._clip(eps)
        t2, z, z_last = mewma(
            clipped,
            float(self.lam),
            self.precision_,
            np.asarray(state.z, dtype=np.float64),
        )
        exceed = (t2 > self.limit_) | outside
        release = (t2 < self.release_) & ~outside
        sums = g_last = None
        if self.cusum_hold:
            p = len(self.models_)
            g0 = np.asarray(state.cusum, dtype=np.float64).reshape(-1)
            g0 = g0.reshape(2, p) if g0.size == 2 * p else np.zeros((2, p))
            sums, _, g_last = cusum(
                clipped / self.cusum_reference_, 1.0, g0, cap=self.cusum_cap_
            )
            release &= sums <= self.cusum_level_
        if scored is not None:
            t2 = np.where(scored, t2, np.nan)
            sums = None if sums is None else np.where(scored, sums, np.nan)
            exceed &= scored
            release &= scored  # an unscored row neither starts nor ends an alarm
        alarm, hyst = state.alarm.advance(
            exceed, release, self._on_delay(), self._off_delay()
        )
        return Decision(
            t2=t2,
            z=z,
            z_last=z_last,
            cusum=sums,
            cusum_last=g_last,
            exceed=exceed,
            alarm=alarm,
            alarm_state=hyst,
        )

    def _hold(
        self, u: np.ndarray, y: np.ndarray, state: KalmanState | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[float]]:
        """Missing cells filled with the last value seen (from ``state.last`` for
        the first rows; a command never seen takes its training mean, and its
        rows are not scored). Returns filled commands and outputs, the mask of
        missing outputs, the rows that can be scored and the last values seen
        (NaN where none yet: the next chunk's ``state.last``)."""
        values = np.hstack([u, y])
        holes = np.isnan(values)
        previous = np.asarray(state.last if state is not None else [], dtype=float)
        if previous.size != values.shape[1]:
            previous = np.full(values.shape[1], np.nan)
        rows = np.arange(values.shape[0])[:, None]
        seen = np.where(holes, -1, rows)
        np.maximum.accumulate(seen, axis=0, out=seen)
        filled = np.where(
            seen >= 0,
            values[np.maximum(seen, 0), np.arange(values.shape[1])],
            previous[None, :],
        )
        m = u.shape[1]
        plant = np.zeros(m, dtype=bool)
        plant[self.plant_index_] = True
        unknown = np.isnan(filled[:, :m]) & plant[None, :]
        means = np.zeros(m)
        means[self.plant_index_] = self.input_mean_
        commands = np.where(np.isnan(filled[:, :m]), means[None, :], filled[:, :m])
        outputs_missing = holes[:, m:]
        centre = 0.5 * (self.output_range_[0] + self.output_range_[1])
        outputs = np.where(np.isnan(filled[:, m:]), centre[None, :], filled[:, m:])
        scored = ~outputs_missing.all(axis=1) & ~unknown.any(axis=1)
        last = filled[-1] if filled.shape[0] else previous
        return commands, outputs, outputs_missing, scored, last.tolist()

    def _envelope(self, y: np.ndarray) -> np.ndarray:
        """Largest ``|y - centre| / (half range + margin x range)`` over the outputs,
        with the training range of each output: above 1 outside the envelope."""
        if self.envelope_margin is None:
            return np.zeros(y.shape[0])
        low, high = self.output_range_
        span = np.maximum(high - low, 1e-12)
        half = 0.5 * span + float(self.envelope_margin) * span
        ratio = np.abs(y - 0.5 * (low + high)) / half
        return np.max(np.nan_to_num(ratio, nan=0.0), axis=1, initial=0.0)

    def summary(self) -> str:
        """One line describing the fitted model."""
        self.check_fitted()
        parts = [
            (
                f"{name}: {m.taus.size} pole(s) tau={np.round(m.taus, 1).tolist()}"
                if m.kind != "physics"
                else f"{name}: fed by {self.outputs_[m.driver]}, sqrt outflow"
            )
            for name, m in zip(self.outputs_, self.models_, strict=True)
        ]
        refs = f"; set-points {self.references_} not used" if self.references_ else ""
        return (
            f"KalmanMonitor on {self.plant_inputs_} -> {self.outputs_} "
            f"({'; '.join(parts)}"
            f"{refs}); limit {self.limit_:.3g}"
        )

    def to_dict(self) -> dict[str, Any]:
        """Parameters and fitted arrays as JSON-able data."""
        self.check_fitted()
        params = self.get_params()
        params["inputs"] = list(params["inputs"])
        params["exclude"] = list(params["exclude"])
        return {
            "params": params,
            "inputs": list(self.inputs_),
            "outputs": list(self.outputs_),
            "plant_index": self.plant_index_.tolist(),
            "references": list(self.references_),
            "input_mean": self.input_mean_.tolist(),
            "input_scale": self.input_scale_.tolist(),
            "input_range": self.input_range_.tolist(),
            "knots": self.knots_.tolist(),
            "output_range": self.output_range_.tolist(),
            "models": [m.to_dict() for m in self.models_],
            "precision": self.precision_.tolist(),
            "z_scale": self.z_scale_.tolist(),
            "clip_scale": self.clip_scale_.tolist(),
            "region_edges": self.region_edges_.tolist(),
            "region_scale": self.region_scale_.tolist(),
            "limit": float(self.limit_),
            "release": float(self.release_),
            "training_alarm_rate": float(self.training_alarm_rate_),
            "margin": float(self.margin_),
            "cusum_reference": self.cusum_reference_.tolist(),
            "cusum_level": finite_or_none(self.cusum_level_),
            "cv": self.cv_,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> KalmanMonitor:
        """Rebuild a fitted detector from :meth:`to_dict` output."""
        try:
            # a model saved before the EWMA gate or the step hold was calibrated
            # without them
            params = {
                "smooth_protect": None,
                "step_hold": None,
                "cusum_hold": False,
                "rest_start": False,
                **cls.current_params(data["params"]),
            }
            monitor = cls(**params)
            monitor.inputs_ = list(data["inputs"])
            monitor.outputs_ = list(data["outputs"])
            monitor.plant_index_ = np.asarray(data["plant_index"], dtype=int)
            monitor.plant_inputs_ = [monitor.inputs_[i] for i in monitor.plant_index_]
            monitor.references_ = list(data["references"])
            k = monitor.plant_index_.size
            monitor.input_mean_ = np.asarray(data["input_mean"], dtype=np.float64)
            monitor.input_scale_ = np.asarray(data["input_scale"], dtype=np.float64)
            monitor.input_range_ = np.asarray(
                data["input_range"], dtype=np.float64
            ).reshape(2, k)
            monitor.knots_ = np.asarray(data["knots"], dtype=np.float64).reshape(-1, k)
            monitor.output_range_ = np.asarray(data["output_range"], dtype=np.float64)
            monitor.models_ = [OutputModel.from_dict(m) for m in data["models"]]
            monitor.precision_ = np.asarray(data["precision"], dtype=np.float64)
            monitor.z_scale_ = np.asarray(data["z_scale"], dtype=np.float64)
            monitor.clip_scale_ = np.asarray(data["clip_scale"], dtype=np.float64)
            # models saved before the regional spread: one region, scale 1
            monitor.region_edges_ = np.asarray(
                data.get("region_edges", []), dtype=np.float64
            )
            monitor.region_scale_ = np.asarray(
                data.get("region_scale", [[1.0] * len(data["outputs"])]),
                dtype=np.float64,
            ).reshape(monitor.region_edges_.size + 1, len(data["outputs"]))
            monitor.limit_ = float(data["limit"])
            monitor.release_ = float(data["release"])
            monitor.training_alarm_rate_ = float(data["training_alarm_rate"])
            monitor.margin_ = float(data["margin"])
            # models saved before the CUSUM hold: none
            hold = data.get("cusum_level")
            monitor.cusum_reference_ = np.asarray(
                data.get("cusum_reference", [1.0] * len(data["outputs"])),
                dtype=np.float64,
            )
            monitor.cusum_level_ = math.inf if hold is None else float(hold)
            monitor.cv_ = dict(data["cv"])
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"Corrupt KalmanMonitor model: {exc!r}.") from None
        if len(monitor.models_) != len(monitor.outputs_):
            raise DataError(
                "Corrupt KalmanMonitor model: one model per output expected."
            )
        return monitor
