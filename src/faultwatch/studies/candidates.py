"""Candidate detector settings for the selection study, and the new-steady-state rule.

A candidate (:class:`Candidate`) is a *setting*, not a result: a name, a
``--method`` name with its parameters, and optionally the new-steady-state rule
wrapped around the fitted detector. :func:`candidate_grid` is the grid that
:mod:`faultwatch.studies.select` evaluates.

**The new-steady-state rule** (:class:`NewSteadyState`, a prototype for issue
24). After a fault ends, a plant often settles at a level its training never
showed, and a detector whose reference is the training level keeps alarming on
the new state. The rule, causal (it decides at row ``t`` from rows ``<= t``):
while the alarm is on, once

1. the current alarm event has lasted at least ``window`` rows (and the last
   re-anchoring is at least ``window`` rows back),
2. the last ``window`` rows are **stationary** -- on every tag, the means of the
   two halves of the window differ by at most ``max_shift`` times the largest
   such difference seen in the training rows, and the standard deviation of
   the first differences is within ``[1 / noise_ratio, noise_ratio]`` times
   its training value (so a frozen sensor, a noisy one or an oscillation is
   *not* a steady state), and
3. the statistic has **receded** -- the mean over the last ``window // 2`` rows
   of the detector's exceedance ratio (the largest ``statistic / limit``) is at
   most ``recede`` times its peak in the event (``recede = 1`` only asks that
   it is no higher than the peak),

the reference is **re-anchored**: the offset ``mean(last window rows) -
training mean`` is subtracted from every later row before the wrapped detector
sees it, the detector restarts its stream on the last ``window`` rows shifted
(so its moving windows are warm), the alarm clears, and a ``"new operating
state"`` event is recorded with the new and the previous references (all
references are kept, the training one first). A ramp still rising, a frozen or
noisy tag, or a fault that does not recede keeps its alarm. With
``remember=True`` the training reference stays in force beside the new one: a
row alarms only if it is abnormal against both (the wrapped detector also
scores the unshifted stream), so a plant that returns to its training state is
not alarmed for leaving the new one.

Costs: the detector scores the unshifted rows once and the shifted rows once
per re-anchoring. A stream evaluated chunk by chunk with the carried
:class:`NewSteadyStateState` gives the batch result when the wrapped detector
does (the window statistics are computed on their own rows).

**Guarded adaptation** is :class:`faultwatch.DriftAwareMonitor`'s own protected
re-learning (``relearn_rate``, ``relearn_hold``): an exponentially weighted
update of its offsets on rows at least ``relearn_hold`` rows after the last
alarm, frozen during and after alarms, the rate bounding how fast the reference
moves.

May import: NumPy, pandas, :mod:`faultwatch` (public names),
:mod:`faultwatch.exceptions`, :mod:`faultwatch.frozen`,
:mod:`faultwatch.sequential`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

import faultwatch

from ..exceptions import DataError
from ..frozen import (
    collapse,
    frozen_scale,
    frozen_training,
    increment_spread,
    tail_after,
)
from ..sequential import cusum

__all__ = [
    "NEW_STATE_EVENT",
    "Candidate",
    "FrozenTagCheck",
    "FrozenTagState",
    "NewStateResult",
    "NewSteadyState",
    "NewSteadyStateState",
    "ResidualCusum",
    "ResidualCusumState",
    "candidate_grid",
    "confirm_alarm",
    "exceedance_ratio",
    "hold_alarm",
    "residual_ratio",
    "round_four_grid",
    "round_three_grid",
    "round_two_grid",
]

#: The event kind of a re-anchoring.
NEW_STATE_EVENT = "new operating state"


def exceedance_ratio(result: Any) -> np.ndarray:
    """The largest ``statistic / limit`` of each row of a detector's result.

    Parameters
    ----------
    result : faultwatch.Result

    Returns
    -------
    ndarray of shape (n,)
        0 where a statistic is not finite (unscored or warming-up rows).
    """
    ratios = [
        np.asarray(result.statistics[name], dtype=np.float64)
        / np.asarray(result.limits[name], dtype=np.float64)
        for name in result.statistics
    ]
    ratio = np.max(np.vstack(ratios), axis=0)
    return np.where(np.isfinite(ratio), ratio, 0.0)


def residual_ratio(result: Any) -> np.ndarray:
    """The ``"residual"`` statistic over its limit (0 if the detector has none).

    Parameters
    ----------
    result : faultwatch.Result

    Returns
    -------
    ndarray of shape (n,)
        0 where it is not finite.
    """
    if "residual" not in result.statistics:
        return np.zeros(len(np.asarray(result.alarm)))
    ratio = np.asarray(result.statistics["residual"], dtype=np.float64) / np.asarray(
        result.limits["residual"], dtype=np.float64
    )
    return np.where(np.isfinite(ratio), ratio, 0.0)


@dataclass
class NewSteadyStateState:
    """What :meth:`NewSteadyState.evaluate` carries from one chunk to the next.

    Attributes
    ----------
    base : object
        The wrapped detector's stream state on the unshifted rows.
    shifted : object
        Its stream state on the shifted rows (used once ``anchored``).
    anchored : bool
        True once a re-anchoring happened.
    offset : ndarray of shape (m,)
        The reference in force minus the training mean.
    references : list of ndarray
        Every reference offset so far, the training one (zeros) first.
    tail : ndarray of shape (<= window, m)
        The last ``window`` raw rows.
    ratio_tail : ndarray
        The last ``window // 2 - 1`` exceedance ratios.
    residual_tail : ndarray
        The last ``window // 2 - 1`` residual ratios (:func:`residual_ratio`).
    rows_seen : int
        Rows evaluated so far (the stream's row numbers continue from here).
    event_start : int
        Row where the current alarm event began, -1 when the alarm is off.
    peak : float
        Largest exceedance ratio of the current event.
    last_anchor : int
        Row of the last re-anchoring (``-window`` before any).
    """

    base: Any
    shifted: Any
    anchored: bool
    offset: np.ndarray
    references: list[np.ndarray]
    tail: np.ndarray
    ratio_tail: np.ndarray
    residual_tail: np.ndarray
    rows_seen: int
    event_start: int
    peak: float
    last_anchor: int


@dataclass(frozen=True)
class NewStateResult:
    """Output of :meth:`NewSteadyState.evaluate`.

    Attributes
    ----------
    alarm : ndarray of bool
        The alarm after the rule.
    ratio : ndarray of float
        The wrapped detector's exceedance ratio (:func:`exceedance_ratio`) on
        the rows it saw (shifted by the reference in force).
    events : list of dict
        One per re-anchoring in this chunk: ``kind`` (:data:`NEW_STATE_EVENT`),
        ``row`` (counted from the stream's start), ``at`` (the index value),
        ``offset_sd`` (tag -> new reference minus training mean, in training
        sd), ``previous_offset_sd`` and ``drifted`` (the tags whose reference
        moved by more than 1 sd, largest first).
    references : list of ndarray
        Every reference offset in force so far, the training one (zeros) first.
    state : NewSteadyStateState
        Pass as ``state=`` with the next chunk of the same stream.
    """

    alarm: np.ndarray
    ratio: np.ndarray
    events: list[dict[str, Any]]
    references: list[np.ndarray]
    state: NewSteadyStateState


def _windows(values: np.ndarray, window: int) -> np.ndarray:
    """Every ``window`` consecutive rows: shape ``(n - window + 1, m, window)``."""
    return np.lib.stride_tricks.sliding_window_view(values, window, axis=0)


class NewSteadyState:
    """A fitted detector with the new-steady-state rule (module docstring).

    Parameters
    ----------
    detector : faultwatch.Detector
        An unfitted detector; :meth:`fit` fits it.
    window : int, default 60
        Rows that must be stationary (and the shortest event re-anchored).
    recede : float, default 0.5
        The recent exceedance ratio must be at most this share of the event's
        peak.
    max_shift : float, default 1.0
        Largest difference of the two half-window means, as a multiple of the
        largest such difference over the training rows (per tag,
        ``shift_limit_``): the training record's own autocorrelation and drift
        set what "stationary" means.
    noise_ratio : float, default 3.0
        Allowed factor between the window's and the training's standard
        deviation of first differences.
    remember : bool, default False
        After a re-anchoring, alarm only where the rows are abnormal against
        the new reference *and* against the training one: a plant back at its
        training state is normal again (the old reference is remembered).

    Notes
    -----
    Every window statistic is computed on its own rows (no running sums), so
    a stream evaluated chunk by chunk with the carried ``result.state`` gives
    the batch result exactly when the wrapped detector does.
    """

    def __init__(
        self,
        detector: Any,
        *,
        window: int = 60,
        recede: float = 0.5,
        max_shift: float = 1.0,
        noise_ratio: float = 3.0,
        remember: bool = False,
        residual_guard: bool = False,
    ) -> None:
        if window < 4:
            raise DataError(f"window must be at least 4 rows, got {window}.")
        if not 0.0 < recede <= 1.0:
            raise DataError(f"recede must be in (0, 1], got {recede}.")
        self.detector = detector
        self.window = int(window)
        self.recede = float(recede)
        self.max_shift = float(max_shift)
        self.noise_ratio = float(noise_ratio)
        self.remember = bool(remember)
        self.residual_guard = bool(residual_guard)

    def fit(self, X: pd.DataFrame) -> NewSteadyState:
        """Fit the wrapped detector and record the training levels.

        Parameters
        ----------
        X : DataFrame
            Normal training rows (at least twice ``window``).

        Returns
        -------
        NewSteadyState
            self.
        """
        values = np.asarray(X, dtype=np.float64)
        if len(values) < 2 * self.window:
            raise DataError(
                f"the new-steady-state rule needs at least {2 * self.window} training "
                f"rows (twice its window); got {len(values)}."
            )
        self.detector.fit(X)
        self.columns_ = list(X.columns)
        self.mean_ = values.mean(axis=0)
        self.scale_ = values.std(axis=0, ddof=1)
        self.diff_scale_ = np.diff(values, axis=0).std(axis=0, ddof=1)
        shifts = self._half_shift(_windows(values, self.window))
        self.shift_limit_ = self.max_shift * shifts.max(axis=0)
        return self

    def _half_shift(self, windows: np.ndarray) -> np.ndarray:
        """Per window and tag: ``|mean(last half) - mean(first half)|``."""
        half = self.window // 2
        recent = windows[:, :, self.window - half :].mean(axis=2)
        earlier = windows[:, :, :half].mean(axis=2)
        return np.abs(recent - earlier)

    def _stationary(self, values: np.ndarray) -> np.ndarray:
        """Per row: are the ``window`` rows ending here stationary on every tag?"""
        out = np.zeros(len(values), dtype=bool)
        if len(values) < self.window:
            return out
        windows = _windows(values, self.window)
        shift_ok = self._half_shift(windows) <= self.shift_limit_
        checked = self.diff_scale_ > 0
        diff_sd = np.diff(windows[:, checked, :], axis=2).std(axis=2, ddof=1)
        ratio = diff_sd / self.diff_scale_[checked]
        noise_ok = (ratio >= 1.0 / self.noise_ratio) & (ratio <= self.noise_ratio)
        steady = shift_ok[:, self.scale_ > 0].all(axis=1) & noise_ok.all(axis=1)
        out[self.window - 1 :] = steady
        return out

    def _start(self, m: int) -> NewSteadyStateState:
        return NewSteadyStateState(
            base=None,
            shifted=None,
            anchored=False,
            offset=np.zeros(m),
            references=[np.zeros(m)],
            tail=np.empty((0, m)),
            ratio_tail=np.empty(0),
            residual_tail=np.empty(0),
            rows_seen=0,
            event_start=-1,
            peak=0.0,
            last_anchor=-self.window,
        )

    def _event(
        self, row: int, at: Any, offset: np.ndarray, previous: np.ndarray
    ) -> dict[str, Any]:
        unit = np.where(self.scale_ > 0, self.scale_, 1.0)
        scaled = offset / unit
        order = np.argsort(-np.abs(scaled))
        return {
            "kind": NEW_STATE_EVENT,
            "row": int(row),
            "at": at,
            "offset_sd": dict(zip(self.columns_, scaled.tolist(), strict=True)),
            "previous_offset_sd": (previous / unit).tolist(),
            "drifted": [self.columns_[j] for j in order if abs(scaled[j]) > 1],
        }

    def evaluate(
        self, X: pd.DataFrame, *, state: NewSteadyStateState | None = None
    ) -> NewStateResult:
        """Score a stream (or its next chunk) with the rule.

        Parameters
        ----------
        X : DataFrame
            The rows, with the training columns (training rows may come first).
        state : NewSteadyStateState, optional
            The previous chunk's ``result.state``; None starts a stream.

        Returns
        -------
        NewStateResult
        """
        X = X[self.columns_]
        raw = X.to_numpy(dtype=np.float64)
        n, m = raw.shape
        old = self._start(m) if state is None else state
        k = len(old.tail)
        buffer = np.vstack([old.tail, raw])
        stationary = self._stationary(buffer)[k:]
        half = self.window // 2
        r = len(old.ratio_tail)
        ratio_buffer = np.concatenate([old.ratio_tail, np.zeros(n)])
        residual_buffer = np.concatenate([old.residual_tail, np.zeros(n)])
        base = self.detector.evaluate(
            pd.DataFrame(raw, columns=self.columns_), state=old.base
        )
        base_alarm = np.asarray(base.alarm, dtype=bool)
        alarm = np.zeros(n, dtype=bool)
        ratio = np.zeros(n)
        references = list(old.references)
        events: list[dict[str, Any]] = []
        anchored, offset, shifted = old.anchored, old.offset, old.shifted
        event_start, peak, last_anchor = old.event_start, old.peak, old.last_anchor
        first = old.rows_seen
        pos = 0
        while pos < n:
            if anchored:
                rows = pd.DataFrame(raw[pos:] - offset, columns=self.columns_)
                result = self.detector.evaluate(rows, state=shifted)
                seg_alarm = np.asarray(result.alarm, dtype=bool)
                if self.remember:
                    seg_alarm = seg_alarm & base_alarm[pos:]
            else:
                result = base
                seg_alarm = base_alarm
            seg_ratio = exceedance_ratio(result)
            seg_residual = residual_ratio(result)
            offset_in_result = 0 if anchored else pos
            anchor = None
            for i in range(pos, n):
                j = i - pos + offset_in_result
                alarm[i], ratio[i] = seg_alarm[j], seg_ratio[j]
                ratio_buffer[r + i] = ratio[i]
                residual_buffer[r + i] = seg_residual[j]
                t = first + i
                if not alarm[i]:
                    event_start, peak = -1, 0.0
                    continue
                if event_start < 0:
                    event_start = t
                peak = max(peak, ratio[i])
                if (
                    t - event_start + 1 >= self.window
                    and t - last_anchor >= self.window
                    and stationary[i]
                    and ratio_buffer[r + i - half + 1 : r + i + 1].mean()
                    <= self.recede * peak
                    and (
                        not self.residual_guard
                        or residual_buffer[r + i - half + 1 : r + i + 1].max() <= 1.0
                    )
                ):
                    anchor = i
                    break
            if anchor is None:
                if anchored:
                    shifted = result.state
                break
            recent = buffer[k + anchor - self.window + 1 : k + anchor + 1]
            previous, offset = offset, recent.mean(axis=0) - self.mean_
            references.append(offset.copy())
            events.append(
                self._event(first + anchor, X.index[anchor], offset, previous)
            )
            warm = pd.DataFrame(recent - offset, columns=self.columns_)
            shifted = self.detector.evaluate(warm).state
            anchored = True
            alarm[anchor] = False
            last_anchor, event_start, peak = first + anchor, -1, 0.0
            pos = anchor + 1
        new = NewSteadyStateState(
            base=base.state,
            shifted=shifted,
            anchored=anchored,
            offset=offset,
            references=references,
            tail=buffer[-self.window :].copy(),
            ratio_tail=ratio_buffer[max(0, len(ratio_buffer) - (half - 1)) :].copy(),
            residual_tail=residual_buffer[
                max(0, len(residual_buffer) - (half - 1)) :
            ].copy(),
            rows_seen=first + n,
            event_start=event_start,
            peak=peak,
            last_anchor=last_anchor,
        )
        return NewStateResult(alarm, ratio, events, references, new)


@dataclass
class FrozenTagState:
    """What :meth:`FrozenTagCheck.evaluate` carries: the last ``window - 1`` rows."""

    tail: np.ndarray


class FrozenTagCheck:
    """Alarm on a tag whose variation collapses: a stuck or frozen sensor.

    The test of :mod:`faultwatch.frozen` on its own (the default detector,
    :class:`faultwatch.DriftAwareMonitor`, has it built in): per tag, the
    standard deviation of the first differences over the last ``window`` rows
    is compared with its training value; the row alarms when it is below
    ``ratio`` times that value on some tag. Tags that are constant in
    training, or whose own training windows already fall below ``2 * ratio``
    (quantised or mostly constant tags), are not checked.

    Parameters
    ----------
    window : int, default 30
    ratio : float, default 0.1

    Notes
    -----
    Causal; a stream evaluated chunk by chunk with the carried state gives the
    batch result (each window's statistic is computed on its own rows).
    """

    def __init__(self, *, window: int = 30, ratio: float = 0.1) -> None:
        if window < 3:
            raise DataError(f"window must be at least 3 rows, got {window}.")
        self.window = int(window)
        self.ratio = float(ratio)

    def fit(self, X: pd.DataFrame) -> FrozenTagCheck:
        """Record the training variation of every tag.

        Parameters
        ----------
        X : DataFrame
            Normal training rows (more than ``window``).

        Returns
        -------
        FrozenTagCheck
            self.
        """
        values = np.asarray(X, dtype=np.float64)
        if len(values) <= self.window:
            raise DataError(
                f"the frozen-tag check needs more than {self.window} training rows."
            )
        self.columns_ = list(X.columns)
        training = frozen_training([values], self.window)
        self.diff_scale_, self.checked_ = frozen_scale(training, self.ratio)
        return self

    def evaluate(
        self, X: pd.DataFrame, *, state: FrozenTagState | None = None
    ) -> tuple[np.ndarray, list[str], FrozenTagState]:
        """Score a stream (or its next chunk).

        Parameters
        ----------
        X : DataFrame
        state : FrozenTagState, optional
            The previous chunk's state.

        Returns
        -------
        (ndarray of bool, list of str, FrozenTagState)
            The alarm per row, the tags found frozen in this chunk, the state.
        """
        raw = X[self.columns_].to_numpy(dtype=np.float64)
        tail = np.empty((0, raw.shape[1])) if state is None else state.tail
        alarm = np.zeros(len(raw), dtype=bool)
        frozen: list[str] = []
        if self.checked_.any():
            checked = self.checked_
            spread, _ = increment_spread(raw[:, checked], self.window, tail[:, checked])
            low = collapse(spread, self.diff_scale_[checked], self.ratio) > (
                1.0 / self.ratio
            )
            alarm = low.any(axis=1)
            names = [c for c, k in zip(self.columns_, checked, strict=True) if k]
            frozen = [names[j] for j in np.flatnonzero(low.any(axis=0))]
        return alarm, frozen, FrozenTagState(tail_after(tail, raw, self.window))


@dataclass
class ResidualCusumState:
    """What :meth:`ResidualCusum.evaluate` carries: last ``order`` rows and sums."""

    tail: np.ndarray
    sums: np.ndarray | None


class ResidualCusum:
    """A two-sided CUSUM of each tag's standardised autoregressive residual.

    Beside a multivariate statistic, which dilutes a fault on one tag among
    many, each tag gets its own test: the autoscaled tag ``z_j`` is predicted
    by an autoregression of order ``order`` (ridge least squares on the
    training rows), the residual is divided by its training standard
    deviation, and :func:`faultwatch.sequential.cusum` with reference
    ``drift`` (in residual sd) accumulates it, capped at ``2 h`` so the alarm
    clears within ``h / drift`` rows after a shift ends. The limit ``h`` is
    ``margin`` times the largest sum seen out of sample in training: the
    training rows are cut in two halves, each half's model scores the other.

    Parameters
    ----------
    order : int, default 5
    drift : float, default 0.5
    margin : float, default 1.0
    ridge : float, default 1e-3

    Notes
    -----
    Causal; chunked evaluation with the carried state gives the batch result.
    """

    def __init__(
        self,
        *,
        order: int = 5,
        drift: float = 0.5,
        margin: float = 1.0,
        ridge: float = 1e-3,
    ) -> None:
        self.order = int(order)
        self.drift = float(drift)
        self.margin = float(margin)
        self.ridge = float(ridge)

    def _design(self, z: np.ndarray) -> np.ndarray:
        """Per row ``t >= order``: ``[1, z(t-1), ..., z(t-order)]`` per tag."""
        n = len(z)
        lags = [z[self.order - k : n - k] for k in range(1, self.order + 1)]
        return np.stack([np.ones_like(lags[0]), *lags], axis=2)

    def _coefficients(self, z: np.ndarray) -> np.ndarray:
        """Per tag AR coefficients, shape ``(m, order + 1)``."""
        design = self._design(z)
        target = z[self.order :]
        out = np.empty((z.shape[1], self.order + 1))
        penalty = self.ridge * np.eye(self.order + 1)
        for j in range(z.shape[1]):
            a = design[:, j, :]
            out[j] = np.linalg.solve(a.T @ a + penalty, a.T @ target[:, j])
        return out

    def _residuals(self, z: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
        prediction = np.einsum("tjk,jk->tj", self._design(z), coefficients)
        return z[self.order :] - prediction

    def fit(self, X: pd.DataFrame) -> ResidualCusum:
        """Fit the autoregressions and set the limit.

        Parameters
        ----------
        X : DataFrame
            Normal training rows.

        Returns
        -------
        ResidualCusum
            self.
        """
        values = np.asarray(X, dtype=np.float64)
        if len(values) < 8 * (self.order + 1):
            raise DataError("too few training rows for the residual CUSUM.")
        self.columns_ = list(X.columns)
        self.mean_ = values.mean(axis=0)
        scale = values.std(axis=0, ddof=1)
        self.scale_ = np.where(scale > 0, scale, 1.0)
        z = (values - self.mean_) / self.scale_
        self.coefficients_ = self._coefficients(z)
        sd = self._residuals(z, self.coefficients_).std(axis=0, ddof=1)
        self.residual_scale_ = np.where(sd > 0, sd, 1.0)
        half = len(z) // 2
        largest = 0.0
        for fit_rows, score_rows in ((z[:half], z[half:]), (z[half:], z[:half])):
            coefficients = self._coefficients(fit_rows)
            residuals = self._residuals(score_rows, coefficients)
            sd = residuals.std(axis=0, ddof=1)
            eps = residuals / np.where(sd > 0, sd, 1.0)
            largest = max(largest, float(cusum(eps, self.drift)[0].max()))
        self.limit_ = self.margin * largest
        return self

    def evaluate(
        self, X: pd.DataFrame, *, state: ResidualCusumState | None = None
    ) -> tuple[np.ndarray, ResidualCusumState]:
        """Score a stream (or its next chunk): alarm where a sum exceeds the limit.

        Parameters
        ----------
        X : DataFrame
        state : ResidualCusumState, optional

        Returns
        -------
        (ndarray of bool, ResidualCusumState)
        """
        z = (X[self.columns_].to_numpy(dtype=np.float64) - self.mean_) / self.scale_
        tail = np.empty((0, z.shape[1])) if state is None else state.tail
        sums = None if state is None else state.sums
        buffer = np.vstack([tail, z])
        alarm = np.zeros(len(buffer), dtype=bool)
        if len(buffer) > self.order:
            eps = self._residuals(buffer, self.coefficients_) / self.residual_scale_
            statistic, _, sums = cusum(eps, self.drift, sums, cap=2.0 * self.limit_)
            alarm[self.order :] = statistic > self.limit_
        carried = buffer[max(0, len(buffer) - self.order) :].copy()
        return alarm[len(tail) :], ResidualCusumState(carried, sums)


def confirm_alarm(alarm: np.ndarray, rows: int, run: int = 0) -> tuple[np.ndarray, int]:
    """Show an alarm event only from its ``rows``-th row on (a minimum duration).

    Unlike the detector's ``on_delay`` (the index above its limit on
    consecutive rows), this counts the rows of the alarm *event*, which the
    detector's hysteresis already holds until the index falls back to a
    typical normal value. Causal: an event shorter than ``rows`` is never
    shown, a longer one is shown ``rows - 1`` rows late.

    Parameters
    ----------
    alarm : ndarray of bool
    rows : int
        Rows an event must last before it is shown (1: all shown).
    run : int
        Length of the event in progress at the start of this chunk (the
        previous call's second output).

    Returns
    -------
    (ndarray of bool, int)
        The confirmed alarm and the carried run length.
    """
    raw = np.asarray(alarm, dtype=bool)
    out = np.zeros(len(raw), dtype=bool)
    for i, on in enumerate(raw):
        run = run + 1 if on else 0
        out[i] = run >= rows
    return out, run


def hold_alarm(
    alarm: np.ndarray, hold: int, since: int | None = None
) -> tuple[np.ndarray, int | None]:
    """Keep an alarm on for ``hold`` rows after it clears (hysteresis in time).

    A re-alarm less than ``hold`` rows after the last alarmed row continues
    the same alarm instead of raising a new one. Causal.

    Parameters
    ----------
    alarm : ndarray of bool
    hold : int
        Rows the alarm stays on after its last alarmed row.
    since : int or None
        Rows since the last alarmed row at the start of this chunk (the
        previous call's second output); None: no alarm yet.

    Returns
    -------
    (ndarray of bool, int or None)
        The held alarm and the carried ``since``.
    """
    out = np.asarray(alarm, dtype=bool).copy()
    for i in range(len(out)):
        if out[i]:
            since = 0
        elif since is not None:
            since += 1
            out[i] = since <= hold
    return out, since


@dataclass(frozen=True)
class Candidate:
    """One detector setting of the selection grid.

    Attributes
    ----------
    name : str
    method : str
        A ``faultwatch fit --method`` name (``drift``, ``pca``, ...).
    params : dict
        The detector's parameters.
    new_state : dict or None
        Parameters of :class:`NewSteadyState` around it; None: the bare detector.
    note : str
        What the setting is.
    frozen : dict or None
        Parameters of :class:`FrozenTagCheck` OR-ed with the alarm; None: off.
    hold : int
        Rows the final alarm is held after it clears (:func:`hold_alarm`).
    confirm : int
        Rows an alarm event must last before it is shown
        (:func:`confirm_alarm`, applied before ``hold``); 0: off.
    residual_cusum : dict or None
        Parameters of :class:`ResidualCusum` OR-ed with the alarm; None: off.
    """

    name: str
    method: str
    params: Mapping[str, Any] = field(default_factory=dict)
    new_state: Mapping[str, Any] | None = None
    note: str = ""
    frozen: Mapping[str, Any] | None = None
    hold: int = 0
    confirm: int = 0
    residual_cusum: Mapping[str, Any] | None = None

    def fit(self, train: pd.DataFrame) -> _FittedCandidate:
        """Fit the setting on normal training rows.

        Parameters
        ----------
        train : DataFrame

        Returns
        -------
        object
            With ``alarm(frame) -> ndarray of bool`` (every row of a stream that
            starts with the training rows or not) and ``last_events``.
        """
        methods = faultwatch.detector_methods()
        if self.method not in methods:
            raise DataError(
                f"unknown method {self.method!r}; expected one of {list(methods)}."
            )
        detector = methods[self.method](**dict(self.params))
        frozen = (
            None if self.frozen is None else FrozenTagCheck(**self.frozen).fit(train)
        )
        sums = (
            None
            if self.residual_cusum is None
            else ResidualCusum(**self.residual_cusum).fit(train)
        )
        extra = {"hold": self.hold, "confirm": self.confirm, "residual_cusum": sums}
        if self.new_state is None:
            return _FittedCandidate(detector.fit(train), None, frozen, **extra)
        wrapped = NewSteadyState(detector, **dict(self.new_state)).fit(train)
        return _FittedCandidate(None, wrapped, frozen, **extra)


class _FittedCandidate:
    """A fitted candidate: a bare detector or a :class:`NewSteadyState`."""

    def __init__(
        self,
        detector: Any,
        wrapped: NewSteadyState | None,
        frozen: FrozenTagCheck | None = None,
        hold: int = 0,
        confirm: int = 0,
        residual_cusum: ResidualCusum | None = None,
    ) -> None:
        self.detector = detector
        self.residual_cusum = residual_cusum
        self.wrapped = wrapped
        self.frozen = frozen
        self.hold = int(hold)
        self.confirm = int(confirm)
        self.last_events: list[dict[str, Any]] = []
        self.last_frozen: list[str] = []

    def alarm(self, frame: pd.DataFrame) -> np.ndarray:
        """The alarm on every row of ``frame`` (one causal stream)."""
        if self.wrapped is None:
            alarm = np.asarray(self.detector.evaluate(frame).alarm, dtype=bool)
        else:
            result = self.wrapped.evaluate(frame)
            self.last_events = result.events
            alarm = result.alarm
        if self.frozen is not None:
            stuck, self.last_frozen, _ = self.frozen.evaluate(frame)
            alarm = alarm | stuck
        if self.residual_cusum is not None:
            alarm = alarm | self.residual_cusum.evaluate(frame)[0]
        if self.confirm > 1:
            alarm, _ = confirm_alarm(alarm, self.confirm)
        if self.hold > 0:
            alarm, _ = hold_alarm(alarm, self.hold)
        return alarm


def _new_state(
    name: str, method: str, params: Mapping[str, Any], **rule: Any
) -> Candidate:
    """A candidate with the new-steady-state rule, its note from the rule."""
    remember = " remembering the training reference" if rule.get("remember") else ""
    note = (
        f"{method} with the new-steady-state rule: {rule['window']} rows stationary, "
        f"ratio at most {rule['recede']:g} of its peak{remember}"
    )
    return Candidate(name, method, dict(params), dict(rule), note)


def candidate_grid(quick: bool = False) -> list[Candidate]:
    """The candidate settings, the current default first.

    Parameters
    ----------
    quick : bool, default False
        A smaller grid for development runs (the first five).

    Returns
    -------
    list of Candidate
    """
    guarded = {"relearn_rate": 1.0 / 300.0, "relearn_hold": 60}
    grid = [
        Candidate("drift", "drift", {}, None, "the default, DriftAwareMonitor()"),
        Candidate("pca", "pca", {}, None, "PCAMonitor(), fixed limits"),
        Candidate(
            "drift-guarded",
            "drift",
            guarded,
            None,
            "guarded adaptation: protected re-learning at 1/300, hold 60 rows",
        ),
        _new_state("drift-ns60-r0.5", "drift", {}, window=60, recede=0.5),
        _new_state(
            "drift-ns60-r0.5-mem", "drift", {}, window=60, recede=0.5, remember=True
        ),
    ]
    if quick:
        return grid
    more = [
        _new_state("drift-ns60-r1", "drift", {}, window=60, recede=1.0),
        _new_state(
            "drift-ns60-r0.25-mem", "drift", {}, window=60, recede=0.25, remember=True
        ),
        _new_state(
            "drift-ns120-r0.5-mem", "drift", {}, window=120, recede=0.5, remember=True
        ),
        _new_state(
            "pca-ns60-r0.5-mem", "pca", {}, window=60, recede=0.5, remember=True
        ),
        _new_state(
            "drift-guarded-ns60-r0.5-mem",
            "drift",
            guarded,
            window=60,
            recede=0.5,
            remember=True,
        ),
    ]
    return grid + more + round_two_grid()[1:]


def round_two_grid() -> list[Candidate]:
    """Round 2 of issue 24, the default first (its table is ``--round2``).

    The frozen-tag check (:class:`FrozenTagCheck`) on every one; guarded
    adaptation; the new-steady-state rule with and without the residual
    guard; a minimum event duration (``confirm``) and time hysteresis
    (``hold``); the detector's own on-delay; a per-tag residual CUSUM
    (:class:`ResidualCusum`); the residual statistic alone. Settings tried on
    the quick sources and dropped are named in ``docs/selection.md``.

    Returns
    -------
    list of Candidate
    """
    guarded = {"relearn_rate": 1.0 / 300.0, "relearn_hold": 60}
    frozen = {"window": 30, "ratio": 0.1}
    rule = {"window": 60, "recede": 0.5, "remember": True}
    guard = {**rule, "residual_guard": True}

    def named(name, params, note, new_state=None, **extra):
        return Candidate(name, "drift", params, new_state, note, frozen, **extra)

    return [
        Candidate("drift", "drift", {}, None, "the default, DriftAwareMonitor()"),
        named("drift-frozen", {}, "the default with the frozen-tag check"),
        named(
            "drift-residual-frozen",
            {"level_factor": None},
            "no level backstop (residual statistic only), frozen check",
        ),
        named(
            "drift-frozen-cusum2",
            {},
            "the default, frozen check, per-tag residual CUSUM (drift 2, margin 2)",
            residual_cusum={"drift": 2.0, "margin": 2.0},
        ),
        named("drift-guarded-frozen", guarded, "guarded adaptation, frozen check"),
        named(
            "drift-guarded-od10-frozen",
            {**guarded, "on_delay": 10},
            "guarded, the detector's on-delay 10, frozen check",
        ),
        named(
            "drift-guarded-ns-frozen",
            guarded,
            "guarded, new-steady-state rule (remembering), frozen check",
            rule,
        ),
        named(
            "drift-guarded-ns-res-frozen",
            guarded,
            "guarded, new-steady-state rule with the residual guard, frozen",
            guard,
        ),
        named(
            "drift-guarded-ns-res-frozen-c40",
            guarded,
            "guarded, rule with residual guard, frozen, events shown from row 40",
            guard,
            confirm=40,
        ),
        named(
            "drift-guarded-ns-frozen-c40-hold120",
            guarded,
            "guarded, rule, frozen, events shown from row 40, held 120 rows",
            rule,
            confirm=40,
            hold=120,
        ),
    ]


def round_three_grid() -> list[Candidate]:
    """Round 3 of issue 24 (session 10), the default first (``--round3``).

    How the alarm clears: the default's on/off hysteresis releases the alarm
    only once the index falls below the 80 % quantile of its held-out
    training values (``release_quantile=0.8``), which holds it while a plant
    settles a little off its training state after a fault. The candidates
    release nearer the limit (``release_quantile`` 0.95 or 1: below the
    largest held-out index), with an off-delay against chattering, and once
    with guarded adaptation. The default includes the frozen-tag check since
    session 10. Fixed before any round-3 run (``docs/selection.md``).

    Returns
    -------
    list of Candidate
    """
    guarded = {"relearn_rate": 1.0 / 300.0, "relearn_hold": 60}

    def released(quantile: float, off: int, extra: dict | None = None) -> Candidate:
        params = {**(extra or {}), "release_quantile": quantile, "off_delay": off}
        name = f"drift{'-guarded' if extra else ''}-rq{quantile:g}" + (
            f"-off{off}" if off else ""
        )
        note = f"release below the {quantile:g} quantile, off-delay {off}" + (
            ", guarded adaptation" if extra else ""
        )
        return Candidate(name, "drift", params, None, note)

    return [
        Candidate("drift", "drift", {}, None, "the default, DriftAwareMonitor()"),
        released(0.95, 0),
        released(1.0, 0),
        released(0.95, 10),
        released(1.0, 10),
        released(1.0, 30),
        released(1.0, 10, guarded),
    ]


def round_four_grid() -> list[Candidate]:
    """Round 4 of issue 24 (session 10), the default first (``--round 4``).

    A static statistic with the new-steady-state rule, as the independent
    feasibility probe quoted in issue 24 found promising: the level statistic
    of :class:`faultwatch.DriftAwareMonitor` (a Mahalanobis distance of the
    smoothed autoscaled levels with a cross-validated limit) alarming at its
    own limit (``level_factor=1``, or 2), with the rule remembering the
    training reference. Unlike the residual statistic, which spikes at a
    transition and recedes while a valve stays closed, a static statistic
    recedes only when the plant moves back part of the way, so the rule
    should leave valve closures alone. Fixed before any round-4 run
    (``docs/selection.md``).

    Returns
    -------
    list of Candidate
    """

    def static(factor: float, window: int | None, recede: float = 0.5) -> Candidate:
        rule = (
            None
            if window is None
            else {"window": window, "recede": recede, "remember": True}
        )
        name = f"drift-level{factor:g}" + (
            f"-ns{window}-r{recede:g}-mem" if window else ""
        )
        note = f"level statistic at {factor:g}x its limit" + (
            f", new-steady-state rule (window {window}, recede {recede:g}, remembering)"
            if window
            else ""
        )
        return Candidate(name, "drift", {"level_factor": factor}, rule, note)

    return [
        Candidate("drift", "drift", {}, None, "the default, DriftAwareMonitor()"),
        static(1.0, None),
        static(1.0, 60),
        static(1.0, 60, 0.25),
        static(1.0, 120),
        static(2.0, 60),
    ]
