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

Costs: the detector is re-evaluated once per re-anchoring. Evaluation is of a
whole stream (not chunked yet: carrying the offset, the event's peak and the
last ``window`` rows would make it chunkable).

**Guarded adaptation** is :class:`faultwatch.DriftAwareMonitor`'s own protected
re-learning (``relearn_rate``, ``relearn_hold``): an exponentially weighted
update of its offsets on rows at least ``relearn_hold`` rows after the last
alarm, frozen during and after alarms, the rate bounding how fast the reference
moves.

May import: NumPy, pandas, :mod:`faultwatch` (public names),
:mod:`faultwatch.exceptions`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

import faultwatch

from ..exceptions import DataError

__all__ = [
    "NEW_STATE_EVENT",
    "Candidate",
    "NewStateResult",
    "NewSteadyState",
    "candidate_grid",
    "exceedance_ratio",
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
        One per re-anchoring: ``kind`` (:data:`NEW_STATE_EVENT`), ``row``,
        ``at`` (the index value), ``offset_sd`` (tag -> new reference minus
        training mean, in training sd) and ``drifted`` (the tags whose
        reference moved by more than 1 sd, largest first).
    references : list of ndarray
        Every reference offset in force, the training one (zeros) first.
    """

    alarm: np.ndarray
    ratio: np.ndarray
    events: list[dict[str, Any]]
    references: list[np.ndarray]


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

    def fit(self, X: pd.DataFrame) -> NewSteadyState:
        """Fit the wrapped detector and record the training levels.

        Parameters
        ----------
        X : DataFrame
            Normal training rows.

        Returns
        -------
        NewSteadyState
            self.
        """
        values = np.asarray(X, dtype=np.float64)
        self.detector.fit(X)
        self.columns_ = list(X.columns)
        self.mean_ = values.mean(axis=0)
        self.scale_ = values.std(axis=0, ddof=1)
        self.diff_scale_ = np.diff(values, axis=0).std(axis=0, ddof=1)
        if len(values) < 2 * self.window:
            raise DataError(
                f"the new-steady-state rule needs at least {2 * self.window} training "
                f"rows (twice its window); got {len(values)}."
            )
        self.shift_limit_ = self.max_shift * np.nanmax(self._half_shift(values), axis=0)
        return self

    def _half_shift(self, values: np.ndarray) -> np.ndarray:
        """Per row and tag: ``|mean(last half) - mean(first half)|`` of the window."""
        half = self.window // 2
        recent = pd.DataFrame(values).rolling(half).mean()
        return (recent - recent.shift(self.window - half)).abs().to_numpy()

    def _stationary(self, values: np.ndarray) -> np.ndarray:
        """Per row: are the ``window`` rows ending here stationary on every tag?"""
        shift_ok = self._half_shift(values) <= self.shift_limit_
        diffs = pd.DataFrame(np.diff(values, axis=0, prepend=values[:1]))
        diff_sd = diffs.rolling(self.window - 1).std().to_numpy()
        checked = self.diff_scale_ > 0
        ratio = diff_sd[:, checked] / self.diff_scale_[checked]
        noise_ok = (ratio >= 1.0 / self.noise_ratio) & (ratio <= self.noise_ratio)
        shift_all = shift_ok[:, self.scale_ > 0].all(axis=1)
        return shift_all & noise_ok.all(axis=1)

    def evaluate(self, X: pd.DataFrame) -> NewStateResult:
        """Score a whole stream (training rows may come first) with the rule.

        Parameters
        ----------
        X : DataFrame
            The stream, with the training columns.

        Returns
        -------
        NewStateResult
        """
        X = X[self.columns_]
        raw = X.to_numpy(dtype=np.float64)
        n = len(raw)
        stationary = self._stationary(raw)
        alarm = np.zeros(n, dtype=bool)
        ratio = np.zeros(n)
        offset = np.zeros(raw.shape[1])
        references = [offset.copy()]
        events: list[dict[str, Any]] = []
        half = self.window // 2
        training_alarm = np.zeros(n, dtype=bool)
        pos, state, last_anchor = 0, None, -self.window
        event_start, peak = -1, 0.0
        while pos < n:
            shifted = pd.DataFrame(raw[pos:] - offset, columns=self.columns_)
            result = self.detector.evaluate(shifted, state=state)
            seg_alarm = np.asarray(result.alarm, dtype=bool)
            seg_ratio = exceedance_ratio(result)
            if pos == 0:
                training_alarm = seg_alarm
            elif self.remember:
                seg_alarm = seg_alarm & training_alarm[pos:]
            anchor = None
            for i in range(n - pos):
                t = pos + i
                alarm[t], ratio[t] = seg_alarm[i], seg_ratio[i]
                if not alarm[t]:
                    event_start, peak = -1, 0.0
                    continue
                if event_start < 0:
                    event_start = t
                peak = max(peak, ratio[t])
                if (
                    t - event_start + 1 >= self.window
                    and t - last_anchor >= self.window
                    and stationary[t]
                    and ratio[t - half + 1 : t + 1].mean() <= self.recede * peak
                ):
                    anchor = t
                    break
            if anchor is None:
                break
            recent = raw[anchor - self.window + 1 : anchor + 1]
            previous = offset
            offset = recent.mean(axis=0) - self.mean_
            references.append(offset.copy())
            scaled = offset / np.where(self.scale_ > 0, self.scale_, 1.0)
            order = np.argsort(-np.abs(scaled))
            events.append(
                {
                    "kind": NEW_STATE_EVENT,
                    "row": int(anchor),
                    "at": X.index[anchor],
                    "offset_sd": dict(zip(self.columns_, scaled.tolist(), strict=True)),
                    "previous_offset_sd": (
                        previous / np.where(self.scale_ > 0, self.scale_, 1.0)
                    ).tolist(),
                    "drifted": [self.columns_[j] for j in order if abs(scaled[j]) > 1],
                }
            )
            warm = pd.DataFrame(recent - offset, columns=self.columns_)
            state = self.detector.evaluate(warm).state
            alarm[anchor] = False
            last_anchor, event_start, peak = anchor, -1, 0.0
            pos = anchor + 1
        return NewStateResult(alarm, ratio, events, references)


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
    """

    name: str
    method: str
    params: Mapping[str, Any] = field(default_factory=dict)
    new_state: Mapping[str, Any] | None = None
    note: str = ""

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
        if self.new_state is None:
            return _FittedCandidate(detector.fit(train), None)
        return _FittedCandidate(
            None, NewSteadyState(detector, **dict(self.new_state)).fit(train)
        )


class _FittedCandidate:
    """A fitted candidate: a bare detector or a :class:`NewSteadyState`."""

    def __init__(self, detector: Any, wrapped: NewSteadyState | None) -> None:
        self.detector = detector
        self.wrapped = wrapped
        self.last_events: list[dict[str, Any]] = []

    def alarm(self, frame: pd.DataFrame) -> np.ndarray:
        """The alarm on every row of ``frame`` (one causal stream)."""
        if self.wrapped is None:
            return np.asarray(self.detector.evaluate(frame).alarm, dtype=bool)
        result = self.wrapped.evaluate(frame)
        self.last_events = result.events
        return result.alarm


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
    return grid + more
