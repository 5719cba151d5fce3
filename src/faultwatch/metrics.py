"""Scoring alarm signals against known fault intervals.

The thesis (sections 5.2.1 and 5.2.2, Tables 5.1 and 5.2) compares
monitoring methods by *false alarms* (alarms while the plant is healthy,
notably during set-point transients), *missing data* (an alarm that drops
out while the fault lasts) and the Integral Squared Alarm Signal (eq. 5.1).
This module computes those quantities, and the usual detection rate and
delay, from

* an alarm signal: a 1-D bool or 0/1 array, one value per sample;
* the faults: a list of half-open sample intervals ``[(start, end), ...]``
  or a boolean fault mask of the same length as the alarm;
* optionally, an ``ignore`` mask of samples that are not scored (for example
  the warm-up of a monitor, or samples where the plant is not observable)
  and a ``transient`` mask (set-point changes) for the false-alarm rate
  during transients.

A rate whose denominator is empty (e.g. a detection rate when there is no
fault) is undefined: the functions raise :class:`~faultwatch.exceptions.DataError`
and :func:`evaluate_alarms` reports ``None``; no NaN is ever returned.

May import: NumPy, :mod:`faultwatch._validation`, :mod:`faultwatch.alarms`,
:mod:`faultwatch.exceptions`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from ._validation import check_statistic
from .alarms import alarm_runs, check_bool_signal, check_times
from .exceptions import DataError

__all__ = [
    "AlarmScore",
    "alarm_fragments",
    "detection_delay",
    "detection_rate",
    "evaluate_alarms",
    "false_alarm_rate",
    "intervals_to_mask",
    "isas",
    "mask_to_intervals",
    "merge_intervals",
    "missed_detection_rate",
    "time_intervals_to_samples",
]


# ---------------------------------------------------------------------------
# conversions and validation
# ---------------------------------------------------------------------------


def _check_intervals(intervals: object, n: int) -> np.ndarray:
    """Validate sample intervals; return an int array of shape (k, 2)."""
    array = np.asarray(intervals)
    if array.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    if array.ndim != 2 or array.shape[1] != 2:
        raise DataError(
            f"fault intervals must be a list of (start, end) pairs; got an array of "
            f"shape {array.shape}. Write one interval as [(start, end)]."
        )
    if array.dtype == np.bool_ or not np.issubdtype(array.dtype, np.number):
        raise DataError(
            "fault intervals must hold integer sample indices; got dtype "
            f"{array.dtype}."
        )
    if not np.isfinite(array).all() or not np.all(array == np.round(array)):
        raise DataError(
            "fault intervals must hold whole sample indices; convert times with "
            "time_intervals_to_samples(time, intervals)."
        )
    array = array.astype(np.int64)
    starts, ends = array[:, 0], array[:, 1]
    for i in range(array.shape[0]):  # per interval, for a precise message
        start, end = int(starts[i]), int(ends[i])
        if start > end:
            raise DataError(
                f"fault interval {i} = ({start}, {end}) is reversed; intervals are "
                "half-open (start, end) with start < end."
            )
        if start == end:
            raise DataError(
                f"fault interval {i} = ({start}, {end}) is empty; intervals are "
                "half-open (start, end) with start < end."
            )
        if start < 0 or end > n:
            raise DataError(
                f"fault interval {i} = ({start}, {end}) is outside the record of "
                f"{n} samples; expected 0 <= start < end <= {n}."
            )
    order = np.argsort(starts, kind="stable")
    overlap = starts[order][1:] < ends[order][:-1]
    if overlap.any():
        j = int(np.flatnonzero(overlap)[0])
        a, b = int(order[j]), int(order[j + 1])
        raise DataError(
            f"fault intervals {a} = {tuple(array[a].tolist())} and {b} = "
            f"{tuple(array[b].tolist())} overlap; merge them into one interval."
        )
    return array


def intervals_to_mask(intervals: object, n: int) -> np.ndarray:
    """Turn half-open sample intervals into a boolean mask.

    Parameters
    ----------
    intervals : sequence of (int, int)
        ``[(start, end), ...]`` with ``0 <= start < end <= n``, not overlapping.
    n : int
        Length of the mask (number of samples).

    Returns
    -------
    ndarray of shape (n,), dtype bool
        True on every sample inside an interval.

    Raises
    ------
    DataError
        If an interval is reversed, empty, out of range, or overlaps another.

    Examples
    --------
    >>> intervals_to_mask([(1, 3)], 5).astype(int)
    array([0, 1, 1, 0, 0])
    """
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
        raise DataError(f"n must be a non-negative int; got {n!r}.")
    array = _check_intervals(intervals, int(n))
    marks = np.zeros(int(n) + 1, dtype=np.int64)
    np.add.at(marks, array[:, 0], 1)
    np.add.at(marks, array[:, 1], -1)
    return np.cumsum(marks[:-1]) > 0


def mask_to_intervals(mask: object) -> list[tuple[int, int]]:
    """Turn a boolean mask into its half-open runs ``[(start, end), ...]``.

    Parameters
    ----------
    mask : array-like of shape (n_samples,)
        Bool or 0/1 mask.

    Returns
    -------
    list of (int, int)
        Maximal runs of True; adjacent True samples form one interval.

    Raises
    ------
    DataError
        If ``mask`` is not a 1-D 0/1 signal.

    Examples
    --------
    >>> mask_to_intervals([0, 1, 1, 0, 1])
    [(1, 3), (4, 5)]
    """
    starts, ends = alarm_runs(mask)
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def merge_intervals(intervals: Iterable[tuple[Any, Any]]) -> list[tuple[Any, Any]]:
    """Sort intervals and merge the ones that overlap or touch.

    Parameters
    ----------
    intervals : iterable of (start, end)
        Intervals of any comparable numbers (samples or seconds), in any order.

    Returns
    -------
    list of (start, end)
        Sorted, disjoint intervals covering the same points.

    Examples
    --------
    >>> merge_intervals([(5, 8), (0, 2), (1, 3), (3, 4)])
    [(0, 4), (5, 8)]
    """
    merged: list[tuple[Any, Any]] = []
    for start, end in sorted(intervals):
        if merged and start <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(merged[-1][1], end))
        else:
            merged.append((start, end))
    return merged


def time_intervals_to_samples(time: object, intervals: object) -> list[tuple[int, int]]:
    """Convert time intervals ``[t_start, t_end)`` to sample intervals.

    Sample ``i`` belongs to an interval when ``t_start <= time[i] < t_end``.

    Parameters
    ----------
    time : array-like of shape (n_samples,)
        Strictly increasing time stamps of the samples.
    intervals : sequence of (float, float)
        ``[(t_start, t_end), ...]`` with ``t_start < t_end``, e.g. the thesis'
        "disconnecting the speed sensor for 0.25 s at 1.1 s" is ``[(1.1, 1.35)]``.

    Returns
    -------
    list of (int, int)
        Half-open sample intervals.

    Raises
    ------
    DataError
        If ``time`` is not strictly increasing, an interval is reversed, or an
        interval contains no sample.

    Examples
    --------
    >>> time_intervals_to_samples([0.0, 0.5, 1.0, 1.5, 2.0], [(0.5, 1.5)])
    [(1, 3)]
    """
    stamps = check_statistic(time, name="time")
    stamps = check_times(stamps, stamps.size)
    array = np.asarray(intervals, dtype=np.float64)
    if array.size == 0:
        return []
    if array.ndim != 2 or array.shape[1] != 2:
        raise DataError(
            f"time intervals must be a list of (t_start, t_end) pairs; got shape "
            f"{array.shape}. Write one interval as [(t_start, t_end)]."
        )
    if not np.isfinite(array).all():
        raise DataError("time intervals must be finite numbers.")
    starts = np.searchsorted(stamps, array[:, 0], side="left")
    ends = np.searchsorted(stamps, array[:, 1], side="left")
    for i, (t0, t1) in enumerate(array.tolist()):
        if t0 >= t1:
            raise DataError(
                f"time interval {i} = ({t0}, {t1}) is reversed or empty; expected "
                "t_start < t_end."
            )
        if starts[i] == ends[i]:
            raise DataError(
                f"time interval {i} = ({t0}, {t1}) contains no sample; the record "
                f"covers {stamps[0]} .. {stamps[-1]}."
            )
    result = list(zip(starts.tolist(), ends.tolist(), strict=True))
    _check_intervals(result, stamps.size)  # overlap check
    return result


def _faults(faults: object, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Return (fault mask, intervals) from intervals or a mask."""
    if faults is None:
        return np.zeros(n, dtype=bool), np.zeros((0, 2), dtype=np.int64)
    array = np.asarray(faults)
    if array.ndim == 1 and array.size > 0:
        if array.size != n:
            raise DataError(
                f"fault mask has {array.size} value(s) but the alarm signal has {n}. "
                "A single interval must be written as [(start, end)]."
            )
        mask = check_bool_signal(array, name="fault mask")
        starts, ends = alarm_runs(mask)
        return mask, np.stack([starts, ends], axis=1).astype(np.int64)
    intervals = _check_intervals(array, n)
    return intervals_to_mask(intervals, n), intervals


def _mask(values: object, n: int, name: str) -> np.ndarray:
    if values is None:
        return np.zeros(n, dtype=bool)
    mask = check_bool_signal(values, name=name)
    if mask.size != n:
        raise DataError(
            f"{name} has {mask.size} value(s) but the alarm signal has {n}."
        )
    return mask


def _alarm(alarm: object) -> np.ndarray:
    return check_bool_signal(alarm, name="alarm")


def _alarm_and_faults(
    alarm: object, faults: object
) -> tuple[np.ndarray, int, np.ndarray, np.ndarray]:
    """The checked alarm, its length, the fault mask and the fault intervals."""
    values = _alarm(alarm)
    fault, intervals = _faults(faults, values.size)
    return values, values.size, fault, intervals


def _prefix_counts(mask: np.ndarray) -> np.ndarray:
    """``counts[i]`` = number of True in ``mask[:i]`` (length n + 1)."""
    return np.concatenate(([0], np.cumsum(mask, dtype=np.int64)))


def _rate_or_none(numerator: np.ndarray, denominator: np.ndarray) -> float | None:
    """``#(numerator & denominator) / #denominator``; None when nothing is scored."""
    total = int(denominator.sum())
    return int((numerator & denominator).sum()) / total if total else None


def _rate(numerator: np.ndarray, denominator: np.ndarray, undefined: str) -> float:
    """:func:`_rate_or_none`, raising ``DataError(undefined)`` instead of None."""
    rate = _rate_or_none(numerator, denominator)
    if rate is None:
        raise DataError(undefined)
    return rate


# ---------------------------------------------------------------------------
# rates
# ---------------------------------------------------------------------------


def false_alarm_rate(
    alarm: object,
    faults: object,
    *,
    ignore: object = None,
    within: object = None,
) -> float:
    """Share of scored fault-free samples that alarm.

    Parameters
    ----------
    alarm : array-like of shape (n_samples,)
        Bool or 0/1 alarm signal.
    faults : sequence of (int, int) or array-like of bool
        Fault intervals ``[(start, end), ...]`` (half-open) or a fault mask;
        an empty list means a fault-free record.
    ignore : array-like of bool, optional
        Samples that are not scored.
    within : array-like of bool, optional
        Score only these samples, e.g. the transient samples of a set-point
        change (the thesis' main false-alarm case).

    Returns
    -------
    float
        ``#(alarm & ~fault & ~ignore & within) / #(~fault & ~ignore & within)``.

    Raises
    ------
    DataError
        On bad input, or when no sample is scored (the rate is undefined).

    Examples
    --------
    >>> false_alarm_rate([1, 0, 0, 1, 1, 0], [(3, 5)])
    0.25
    """
    values, n, fault, _ = _alarm_and_faults(alarm, faults)
    scored = ~fault & ~_mask(ignore, n, "ignore")
    if within is not None:
        scored &= _mask(within, n, "within")
    return _rate(
        values,
        scored,
        "no scored fault-free sample: the false-alarm rate is undefined. Check "
        "the fault intervals and the ignore/within masks.",
    )


def detection_rate(alarm: object, faults: object, *, ignore: object = None) -> float:
    """Share of scored fault samples that alarm.

    Parameters
    ----------
    alarm : array-like of shape (n_samples,)
        Bool or 0/1 alarm signal.
    faults : sequence of (int, int) or array-like of bool
        Fault intervals (half-open) or a fault mask.
    ignore : array-like of bool, optional
        Samples that are not scored.

    Returns
    -------
    float
        ``#(alarm & fault & ~ignore) / #(fault & ~ignore)``.

    Raises
    ------
    DataError
        On bad input, or when there is no scored fault sample.

    Examples
    --------
    >>> detection_rate([1, 0, 0, 1, 1, 0], [(2, 6)])
    0.5
    """
    values, n, fault, _ = _alarm_and_faults(alarm, faults)
    return _rate(
        values,
        fault & ~_mask(ignore, n, "ignore"),
        "no scored fault sample: the detection rate is undefined for a "
        "fault-free record. Use false_alarm_rate, or evaluate_alarms (which "
        "reports None).",
    )


def missed_detection_rate(
    alarm: object, faults: object, *, ignore: object = None
) -> float:
    """Share of scored fault samples without alarm, ``1 - detection_rate``.

    Parameters
    ----------
    alarm : array-like of shape (n_samples,)
        Bool or 0/1 alarm signal.
    faults : sequence of (int, int) or array-like of bool
        Fault intervals (half-open) or a fault mask.
    ignore : array-like of bool, optional
        Samples that are not scored.

    Returns
    -------
    float

    Raises
    ------
    DataError
        As for :func:`detection_rate`.
    """
    return 1.0 - detection_rate(alarm, faults, ignore=ignore)


# ---------------------------------------------------------------------------
# per-fault quantities
# ---------------------------------------------------------------------------


def detection_delay(
    alarm: object, faults: object, *, time: object = None
) -> tuple[np.ndarray, np.ndarray]:
    """Delay from the start of each fault to its first alarm inside the fault.

    Parameters
    ----------
    alarm : array-like of shape (n_samples,)
        Bool or 0/1 alarm signal.
    faults : sequence of (int, int) or array-like of bool
        Fault intervals (half-open) or a fault mask (its runs are the faults).
    time : array-like of shape (n_samples,), optional
        Strictly increasing time stamps; the delay is then
        ``time[first_alarm] - time[start]`` instead of a sample count.

    Returns
    -------
    delay : ndarray of shape (n_faults,), dtype float
        Delay per fault, in samples (or time units). A fault with no alarm
        inside its interval is "never detected": ``np.inf``.
    detected : ndarray of shape (n_faults,), dtype bool
        Whether each fault alarmed at least once.

    Raises
    ------
    DataError
        On bad input.

    Notes
    -----
    An alarm that began before the fault and is still on at its start gives
    delay 0. Alarms after the fault's end do not count.

    Examples
    --------
    >>> detection_delay([0, 0, 0, 1, 0, 0], [(1, 4), (4, 6)])
    (array([ 2., inf]), array([ True, False]))
    """
    values, n, _, intervals = _alarm_and_faults(alarm, faults)
    starts, ends = intervals[:, 0], intervals[:, 1]
    alarmed = np.flatnonzero(values)
    # first alarmed sample at or after each start; n (a sentinel) if none
    first = np.append(alarmed, n)[np.searchsorted(alarmed, starts, side="left")]
    detected = first < ends
    if time is None:
        delay = (first - starts).astype(np.float64)
    else:
        stamps = check_times(time, n)
        delay = stamps[np.minimum(first, max(n - 1, 0))] - stamps[starts]
    delay = np.where(detected, delay, np.inf)
    return delay, detected


def alarm_fragments(alarm: object, faults: object) -> np.ndarray:
    """Count the separate alarm runs inside each fault interval.

    Parameters
    ----------
    alarm : array-like of shape (n_samples,)
        Bool or 0/1 alarm signal.
    faults : sequence of (int, int) or array-like of bool
        Fault intervals (half-open) or a fault mask.

    Returns
    -------
    ndarray of shape (n_faults,), dtype int
        0 for a missed fault, 1 for an alarm that, once raised, holds (or
        ends early without coming back), ``> 1`` for an interrupted alarm --
        the thesis' "missing data" / "missing fault signal components".
        The alarm is clipped to each interval, so a run that starts before the
        fault counts as one fragment inside it.

    Raises
    ------
    DataError
        On bad input.

    Examples
    --------
    >>> alarm_fragments([0, 1, 0, 1, 1, 0, 1, 0], [(1, 7)])
    array([3])
    """
    values, _, _, intervals = _alarm_and_faults(alarm, faults)
    starts, ends = intervals[:, 0], intervals[:, 1]
    rising = values & ~np.concatenate(([False], values[:-1]))
    cumulative = _prefix_counts(rising)
    if starts.size == 0:
        return np.zeros(0, dtype=np.int64)
    inside = cumulative[ends] - cumulative[starts + 1]  # rises in (start, end)
    return inside + values[starts].astype(np.int64)


def isas(alarm: object, *, scale: float = 1.0) -> float:
    """Integral Squared Alarm Signal, thesis eq. (5.1): ``scale * sum(z(n)**2)``.

    Parameters
    ----------
    alarm : array-like of shape (n_samples,)
        The alarm signal ``z(n)``: bool/0-1, or real-valued (e.g. an alarm
        carrying an amplitude).
    scale : float, default 1.0
        Multiplier of the sum. ``scale=1e-3`` expresses the index "regulated
        by 10^3" as in the thesis' Table 5.2 (see Notes).

    Returns
    -------
    float

    Raises
    ------
    DataError
        If ``alarm`` is not a finite 1-D signal or ``scale`` is not a finite
        positive number.

    Notes
    -----
    For a 0/1 alarm, ``ISAS`` is simply the number of alarmed samples (the
    alarm's duration in samples), so a larger value means "alarm on for
    longer" -- better inside faults, worse if the alarm includes false
    alarms; read it next to the false-alarm rate.

    *Table 5.2.* The thesis prints values such as 1.7423, 60.705 and 574.63
    and says they are "regulated by 10^3". They cannot be counts of a 0/1
    alarm: a count times 10^3 or divided by 10^3 would be a whole number or a
    multiple of 0.001, but 1.7423 x 10^3 = 1742.3 is neither, and for the
    0.25 s sensor fault of experiment 2 (50 samples at the stated 5 ms
    sampling period) a unit-amplitude alarm gives at most 50 plus the false
    alarms, not 411.12 (T_comb, which has no false alarms). We therefore read
    the table as ``ISAS / 10^3`` of an alarm signal with a non-unit amplitude
    (the thesis does not state it; its Simulink alarm output), i.e.
    ``isas(z, scale=1e-3)``. The table's numbers cannot be reproduced from the
    text, so no test relies on them.

    References
    ----------
    Thesis section 5.2.2, eq. (5.1) and Table 5.2.

    Examples
    --------
    >>> isas([0, 1, 1, 0, 1])
    3.0
    >>> isas([0.0, 2.0, 4.0], scale=0.5)
    10.0
    """
    if isinstance(scale, bool) or not isinstance(scale, int | float | np.number):
        raise DataError(f"scale must be a number; got {type(scale).__name__}.")
    if not math.isfinite(float(scale)) or scale <= 0:
        raise DataError(f"scale must be a finite number > 0; got {scale}.")
    values = np.asarray(alarm)
    if values.dtype == np.bool_:
        values = values.astype(np.float64)
    z = check_statistic(values, name="alarm")
    return float(scale) * float(np.dot(z, z))


# ---------------------------------------------------------------------------
# everything at once
# ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class AlarmScore:
    """Scores of one alarm signal against the known faults.

    Rates are None when undefined (empty denominator), never NaN.

    Parameters
    ----------
    n_samples : int
        Length of the record.
    n_scored : int
        Samples not ignored.
    n_faults : int
        Number of fault intervals.
    false_alarm_rate : float or None
        Alarmed share of scored fault-free samples.
    transient_false_alarm_rate : float or None
        The same restricted to ``transient`` samples (None without them).
    steady_false_alarm_rate : float or None
        The same restricted to non-transient samples (None without
        ``transient``).
    detection_rate : float or None
        Alarmed share of scored fault samples.
    missed_detection_rate : float or None
        ``1 - detection_rate``.
    detection_delays : tuple of float
        Per fault, samples (or time units) from its start to its first alarm;
        ``inf`` if never detected.
    detected : tuple of bool
        Per fault, whether it alarmed.
    fragments : tuple of int
        Per fault, the number of separate alarm runs inside it.
    faults_missed : int
        Faults with no alarm.
    faults_fragmented : int
        Faults whose alarm is interrupted (more than one fragment), the
        thesis' "missing data".
    n_alarm_events : int
        Runs of alarm in the whole record.
    n_false_alarm_events : int
        Alarm runs wholly outside the faults (and not wholly ignored).
    isas : float
        Integral Squared Alarm Signal, eq. (5.1), times ``isas_scale``.
    """

    n_samples: int
    n_scored: int
    n_faults: int
    false_alarm_rate: float | None
    transient_false_alarm_rate: float | None
    steady_false_alarm_rate: float | None
    detection_rate: float | None
    missed_detection_rate: float | None
    detection_delays: tuple[float, ...]
    detected: tuple[bool, ...]
    fragments: tuple[int, ...]
    faults_missed: int
    faults_fragmented: int
    n_alarm_events: int
    n_false_alarm_events: int
    isas: float

    @property
    def mean_detection_delay(self) -> float | None:
        """Mean delay over the detected faults (None if none was detected)."""
        pairs = zip(self.detection_delays, self.detected, strict=True)
        delays = [delay for delay, hit in pairs if hit]
        return sum(delays) / len(delays) if delays else None

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-able dict; a never-detected fault's delay becomes None.

        Returns
        -------
        dict
        """
        out: dict[str, Any] = {}
        for field in fields(self):
            value = getattr(self, field.name)
            if isinstance(value, tuple):
                value = list(value)
            out[field.name] = value
        out["detection_delays"] = [
            None if math.isinf(d) else d for d in self.detection_delays
        ]
        out["mean_detection_delay"] = self.mean_detection_delay
        return out


def evaluate_alarms(
    alarm: object,
    faults: object,
    *,
    time: object = None,
    transient: object = None,
    ignore: object = None,
    isas_scale: float = 1.0,
) -> AlarmScore:
    """Score an alarm signal: false alarms, detection, delay, fragments, ISAS.

    Parameters
    ----------
    alarm : array-like of shape (n_samples,)
        Bool or 0/1 alarm signal.
    faults : sequence of (int, int) or array-like of bool
        Fault intervals (half-open) or a fault mask; ``[]`` for a fault-free
        record (e.g. the thesis' transient tests).
    time : array-like of shape (n_samples,), optional
        Time stamps; detection delays are then in time units.
    transient : array-like of bool, optional
        Transient samples, for ``transient_false_alarm_rate`` and
        ``steady_false_alarm_rate``.
    ignore : array-like of bool, optional
        Samples not scored by the rates and the false-alarm event count.
    isas_scale : float, default 1.0
        ``scale`` passed to :func:`isas`.

    Returns
    -------
    AlarmScore

    Raises
    ------
    DataError
        On bad input (length mismatch, bad intervals, non-0/1 alarm).

    Examples
    --------
    >>> score = evaluate_alarms([1, 0, 0, 1, 0, 1, 1, 0], [(3, 7)])
    >>> score.fragments, score.n_false_alarm_events, score.false_alarm_rate
    ((2,), 1, 0.25)
    """
    values, n, fault, intervals = _alarm_and_faults(alarm, faults)
    skip = _mask(ignore, n, "ignore")
    scored = ~skip
    healthy = ~fault & scored
    steady = transient_rate = None
    if transient is not None:
        trans = _mask(transient, n, "transient")
        transient_rate = _rate_or_none(values, healthy & trans)
        steady = _rate_or_none(values, healthy & ~trans)
    detection = _rate_or_none(values, fault & scored)
    delays, detected = detection_delay(values, intervals, time=time)
    fragments = alarm_fragments(values, intervals)
    starts, ends = alarm_runs(values)
    fault_count = _prefix_counts(fault)
    scored_count = _prefix_counts(scored)
    false_events = (fault_count[ends] - fault_count[starts] == 0) & (
        scored_count[ends] - scored_count[starts] > 0
    )
    return AlarmScore(
        n_samples=n,
        n_scored=int(scored.sum()),
        n_faults=int(intervals.shape[0]),
        false_alarm_rate=_rate_or_none(values, healthy),
        transient_false_alarm_rate=transient_rate,
        steady_false_alarm_rate=steady,
        detection_rate=detection,
        missed_detection_rate=None if detection is None else 1.0 - detection,
        detection_delays=tuple(float(d) for d in delays),
        detected=tuple(bool(d) for d in detected),
        fragments=tuple(int(f) for f in fragments),
        faults_missed=int((~detected).sum()),
        faults_fragmented=int((fragments > 1).sum()),
        n_alarm_events=int(starts.size),
        n_false_alarm_events=int(false_events.sum()),
        isas=isas(values, scale=isas_scale),
    )
