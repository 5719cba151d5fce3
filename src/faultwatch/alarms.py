"""Alarm signals: runs, events, and causal alarm filters.

An *alarm signal* is a 1-D boolean array, one value per sample (True = the
monitoring statistic exceeds its threshold). This module turns it into
events (:func:`alarm_runs`, :func:`alarm_events`) and conditions it with the
classic causal alarm filters of alarm management: on-/off-delays
(:func:`apply_alarm_delays`) and k-of-n voting (:func:`k_of_n`). Each filter
also has a streaming form (:class:`AlarmDelayFilter`, :class:`KOfNFilter`)
that carries a JSON-able state between chunks; chunked output equals batch
output.

May import: NumPy, :mod:`faultwatch._validation`, :mod:`faultwatch.exceptions`;
:mod:`faultwatch._kernels` inside functions.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any, Self

import numpy as np

from ._validation import check_int, check_statistic
from .exceptions import DataError

__all__ = [
    "AlarmDelayFilter",
    "AlarmEvent",
    "HysteresisState",
    "KOfNFilter",
    "alarm_events",
    "alarm_run_peaks",
    "alarm_runs",
    "apply_alarm_delays",
    "check_bool_signal",
    "check_times",
    "combine_alarms",
    "delays_kernel",
    "hysteresis",
    "k_of_n",
    "run_lengths",
]


# ---------------------------------------------------------------------------
# validation helpers (also used by faultwatch.metrics)
# ---------------------------------------------------------------------------


def check_bool_signal(values: object, *, name: str = "alarm") -> np.ndarray:
    """Return a 1-D bool array; accept bool or numbers that are all 0 or 1."""
    array = np.asarray(values)
    if array.ndim != 1:
        raise DataError(
            f"{name} must be a 1-D signal (one value per sample); got shape "
            f"{array.shape}. Pass one alarm signal at a time."
        )
    if array.dtype == np.bool_:
        return array
    if array.size == 0:
        return np.zeros(0, dtype=bool)
    if not (np.issubdtype(array.dtype, np.number)):
        raise DataError(f"{name} must be bool or 0/1 numbers; got dtype {array.dtype}.")
    bad = (array != 0) & (array != 1)
    if bad.any():
        index = int(np.flatnonzero(bad)[0])
        hint = (
            " Compare the statistic with its threshold first, e.g. alarm = t2 > limit."
            if name in ("alarm", "chunk")
            else ""
        )
        raise DataError(
            f"{name} must contain only 0/1 (or True/False); sample {index} is "
            f"{array[index].item()!r}.{hint}"
        )
    return array.astype(bool)


def check_times(time: object, n: int) -> np.ndarray:
    """Return ``time`` as floats: one finite, increasing stamp per sample."""
    array = check_statistic(time, name="time")
    if array.size != n:
        raise DataError(
            f"time has {array.size} value(s) but the alarm signal has {n}; give one "
            "time stamp per sample."
        )
    if n > 1 and not np.all(np.diff(array) > 0):
        index = int(np.flatnonzero(np.diff(array) <= 0)[0]) + 1
        raise DataError(
            f"time must be strictly increasing; time[{index}] = {array[index]} does "
            f"not exceed time[{index - 1}] = {array[index - 1]}."
        )
    return array


# ---------------------------------------------------------------------------
# runs and events
# ---------------------------------------------------------------------------


def alarm_runs(alarm: object) -> tuple[np.ndarray, np.ndarray]:
    """Find the contiguous runs of True in an alarm signal.

    Parameters
    ----------
    alarm : array-like of shape (n_samples,)
        Bool or 0/1 alarm signal.

    Returns
    -------
    starts, ends : ndarray of int
        Run ``i`` covers the half-open sample range ``[starts[i], ends[i])``.
        Both are empty when nothing alarms.

    Raises
    ------
    DataError
        If ``alarm`` is not 1-D or holds values other than 0/1.

    Examples
    --------
    >>> alarm_runs([0, 1, 1, 0, 1])
    (array([1, 4]), array([3, 5]))
    """
    values = check_bool_signal(alarm)
    padded = np.concatenate(([False], values, [False])).astype(np.int8)
    edges = np.diff(padded)
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)


@dataclass(frozen=True, slots=True)
class AlarmEvent:
    """One alarm event: a maximal run of consecutive alarmed samples.

    Parameters
    ----------
    start, end : int
        Sample indices, half-open: the event covers ``[start, end)``.
    start_time, end_time : float or None
        Time stamps of the first and of the **last** alarmed sample
        (``time[start]`` and ``time[end - 1]``); None without a time axis.
    peak : float or None
        Maximum of the statistic within the event.
    peak_index : int or None
        Sample index of the (first) maximum.
    statistic : str
        Name of the monitored statistic, e.g. ``"t2"`` or ``"q"``.
    ratio : float or None
        ``peak / threshold[peak_index]``: how far the statistic went beyond
        its limit (> 1 when the alarm means "statistic above limit").
    """

    start: int
    end: int
    start_time: float | None = None
    end_time: float | None = None
    peak: float | None = None
    peak_index: int | None = None
    statistic: str = "t2"
    ratio: float | None = None

    @property
    def n_samples(self) -> int:
        """Number of alarmed samples, ``end - start``."""
        return self.end - self.start

    def to_dict(self) -> dict[str, Any]:
        """Return the event as a JSON-able dict of plain Python values."""
        return asdict(self)


def alarm_run_peaks(
    severity: np.ndarray, starts: np.ndarray, ends: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The largest ``severity`` of each run ``starts[i]:ends[i]`` and its row.

    One compiled pass (:func:`faultwatch._kernels.run_peaks`): ``np.argmax``
    of each slice, the first of equal values, a NaN counting as the largest.

    Parameters
    ----------
    severity : ndarray of shape (n_samples,)
    starts, ends : ndarray of int
        The runs, as :func:`alarm_runs` gives them.

    Returns
    -------
    peaks : ndarray of float
    rows : ndarray of int
        The sample of each peak.
    """
    from ._kernels import run_peaks

    starts = np.ascontiguousarray(starts, dtype=np.int64)
    peaks = np.empty(starts.size)
    where = np.empty(starts.size, dtype=np.int64)
    if starts.size:
        run_peaks(
            np.ascontiguousarray(severity, dtype=np.float64),
            starts,
            np.ascontiguousarray(ends, dtype=np.int64),
            peaks,
            where,
        )
    return peaks, starts + where


def alarm_events(
    alarm: object,
    statistic: object = None,
    *,
    threshold: object = None,
    time: object = None,
    name: str = "t2",
) -> list[AlarmEvent]:
    """List the alarm events of an alarm signal.

    Parameters
    ----------
    alarm : array-like of shape (n_samples,)
        Bool or 0/1 alarm signal.
    statistic : array-like of shape (n_samples,), optional
        The monitored statistic; gives each event's ``peak``.
    threshold : float or array-like of shape (n_samples,), optional
        The (fixed or adaptive) threshold, > 0; gives each event's ``ratio``.
        Needs ``statistic``.
    time : array-like of shape (n_samples,), optional
        Strictly increasing time stamps; gives ``start_time``/``end_time``.
    name : str, default "t2"
        Name stored in each event's ``statistic`` field.

    Returns
    -------
    list of AlarmEvent
        In time order; empty when nothing alarms.

    Raises
    ------
    DataError
        On length mismatches, non-finite values, a non-positive threshold, or
        a threshold without a statistic.
    """
    values = check_bool_signal(alarm)
    n = values.size
    starts, ends = alarm_runs(values)
    times = None if time is None else check_times(time, n)
    peaks = peak_index = ratios = None
    if threshold is not None and statistic is None:
        raise DataError(
            "threshold was given without statistic; the ratio peak / threshold "
            "needs both. Pass the statistic as the second argument."
        )
    if statistic is not None:
        stat = check_statistic(statistic, name="statistic")
        if stat.size != n:
            raise DataError(
                f"statistic has {stat.size} value(s) but the alarm signal has {n}."
            )
        if starts.size:
            masked = np.where(values, stat, -np.inf)
            # each segment [starts[i], starts[i+1]) holds event i plus normal
            # samples, which are masked out
            peaks = np.maximum.reduceat(masked, starts)
            marker = np.zeros(n, dtype=np.int64)
            marker[starts] = 1
            event_id = np.cumsum(marker) - 1
            at_peak = values & (stat == peaks[np.maximum(event_id, 0)])
            candidate = np.where(at_peak, np.arange(n), n)
            peak_index = np.minimum.reduceat(candidate, starts)
        if threshold is not None:
            limit = np.asarray(threshold, dtype=np.float64)
            if limit.ndim == 0:
                limit = np.full(n, float(limit))
            limit = check_statistic(limit, name="threshold")
            if limit.size != n:
                raise DataError(
                    f"threshold has {limit.size} value(s) but the alarm signal has "
                    f"{n}; give a scalar or one value per sample."
                )
            if (limit <= 0).any():
                index = int(np.flatnonzero(limit <= 0)[0])
                raise DataError(
                    f"threshold must be > 0 to form peak / threshold; sample {index} "
                    f"is {limit[index]}."
                )
            if peak_index is not None:
                ratios = peaks / limit[peak_index]
    events = []
    for i, (start, end) in enumerate(zip(starts.tolist(), ends.tolist(), strict=True)):
        events.append(
            AlarmEvent(
                start=start,
                end=end,
                start_time=None if times is None else float(times[start]),
                end_time=None if times is None else float(times[end - 1]),
                peak=None if peaks is None else float(peaks[i]),
                peak_index=None if peak_index is None else int(peak_index[i]),
                statistic=name,
                ratio=None if ratios is None else float(ratios[i]),
            )
        )
    return events


# ---------------------------------------------------------------------------
# causal filters: kernels
# ---------------------------------------------------------------------------


def run_lengths(flags: np.ndarray, carry: int) -> np.ndarray:
    """Length of the run of True ending at each sample (``carry`` before start).

    Parameters
    ----------
    flags : ndarray of bool, shape (n,)
    carry : int
        Length of the run of True that ended just before the first sample (the
        state carried from the previous chunk).

    Returns
    -------
    ndarray of int, shape (n,)
        0 where ``flags`` is False; else the number of consecutive True samples
        up to and including this one, plus ``carry`` while the first run lasts.
    """
    index = np.arange(flags.size)
    last_false = np.maximum.accumulate(np.where(flags, -1 - carry, index))
    return index - last_false


def hysteresis(
    exceed: np.ndarray,
    release: np.ndarray,
    *,
    on_delay: int = 0,
    off_delay: int = 0,
    active: bool = False,
    run_exceed: int = 0,
    run_release: int = 0,
) -> tuple[np.ndarray, bool, int, int]:
    """On-delay, hysteresis and off-delay, causal, with carried state.

    The alarm is raised after ``on_delay + 1`` consecutive samples in ``exceed``
    and cleared after ``off_delay + 1`` consecutive samples in ``release``; at
    each sample the latest trigger decides (a raise wins over a clear at the
    same sample), and before any trigger the carried ``active`` holds. With
    ``release = ~exceed`` these are the classic on/off delays
    (:func:`apply_alarm_delays`). A batch is one chunk of the stream: feeding
    the returned state into the next call continues it exactly.

    Parameters
    ----------
    exceed, release : ndarray of bool, shape (n,)
        Raise and clear conditions (e.g. ``index > 1`` and ``index < 0.25``).
    on_delay, off_delay : int
        Extra consecutive samples needed to raise / clear.
    active : bool
        Alarm state before the first sample.
    run_exceed, run_release : int
        Run lengths of ``exceed`` / ``release`` ending just before the first
        sample.

    Returns
    -------
    alarm : ndarray of bool
    active, run_exceed, run_release
        The state to carry into the next chunk (runs capped at delay + 1).

    Examples
    --------
    >>> import numpy as np
    >>> index = np.array([0.1, 1.5, 0.8, 0.5, 0.2, 0.1])
    >>> hysteresis(index > 1, index < 0.25)[0].astype(int).tolist()
    [0, 1, 1, 1, 0, 0]
    """
    exceed = np.asarray(exceed, dtype=bool)
    release = np.asarray(release, dtype=bool)
    exceed_runs = run_lengths(exceed, run_exceed)
    release_runs = run_lengths(release, run_release)
    raise_ = exceed_runs > on_delay
    clear = (release_runs > off_delay) & ~raise_
    trigger = np.where(raise_, 1, np.where(clear, 0, -1))
    index = np.arange(exceed.size)
    latest = np.maximum.accumulate(np.where(trigger >= 0, index, -1))
    alarm = np.where(latest >= 0, trigger[np.maximum(latest, 0)] == 1, active)
    if exceed.size:
        active = bool(alarm[-1])
        run_exceed = min(int(exceed_runs[-1]), on_delay + 1)
        run_release = min(int(release_runs[-1]), off_delay + 1)
    return alarm.astype(bool), active, run_exceed, run_release


@dataclass
class HysteresisState:
    """Carried state of :func:`hysteresis` as one JSON-able object.

    Attributes
    ----------
    active : bool
        Alarm on or off after the last sample.
    above, below : int
        Run lengths of ``exceed`` / ``release`` ending at the last sample.
    """

    active: bool = False
    above: int = 0
    below: int = 0

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {
            "active": bool(self.active),
            "above": int(self.above),
            "below": int(self.below),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> HysteresisState:
        """Inverse of :meth:`to_dict`."""
        return cls(bool(data["active"]), int(data["above"]), int(data["below"]))

    def advance(
        self, exceed: object, release: object, on_delay: int, off_delay: int
    ) -> tuple[np.ndarray, HysteresisState]:
        """:func:`hysteresis` on one chunk, starting from this state.

        Returns
        -------
        alarm : ndarray of bool
        state : HysteresisState
            The state after the chunk (this one is left unchanged).
        """
        alarm, active, above, below = hysteresis(
            exceed,
            release,
            on_delay=on_delay,
            off_delay=off_delay,
            active=self.active,
            run_exceed=self.above,
            run_release=self.below,
        )
        return alarm, HysteresisState(active, above, below)


def delays_kernel(
    exceed: np.ndarray,
    on_delay: int,
    off_delay: int,
    active: bool,
    run_exceed: int,
    run_normal: int,
) -> tuple[np.ndarray, bool, int, int]:
    """On/off delays: :func:`hysteresis` with ``release = ~exceed``.

    The kernel of :class:`AlarmDelayFilter` and of the streaming monitor's
    alarm delays: pure, with the state carried from chunk to chunk.

    Parameters
    ----------
    exceed : ndarray of bool, shape (n,)
    on_delay, off_delay : int
        As :func:`hysteresis`.
    active : bool
        Whether the alarm is raised before the first sample.
    run_exceed, run_normal : int
        The runs of exceeding and normal samples that ended before the first
        sample.

    Returns
    -------
    alarm : ndarray of bool, shape (n,)
    active : bool
    run_exceed, run_normal : int
        The state after the last sample.
    """
    return hysteresis(
        exceed,
        ~exceed,
        on_delay=on_delay,
        off_delay=off_delay,
        active=active,
        run_exceed=run_exceed,
        run_release=run_normal,
    )


def combine_alarms(exceed: Mapping[str, np.ndarray], rule: str) -> np.ndarray:
    """Combine per-statistic exceedances into one alarm by a rule.

    Parameters
    ----------
    exceed : dict of str to bool ndarray
        ``statistic > limit`` of each statistic, all of the same length.
    rule : str
        A statistic's name (that statistic alone); ``"either"`` or ``"any"``
        (any statistic); ``"both"`` or ``"all"`` (every statistic); or names
        joined by ``"-or-"`` (e.g. ``"t2_residual-or-q"``).

    Returns
    -------
    ndarray of bool

    Raises
    ------
    DataError
        If the rule names an unknown statistic.
    """
    names = list(exceed)
    if rule in ("either", "any"):
        chosen, how = names, "any"
    elif rule in ("both", "all"):
        chosen, how = names, "all"
    else:
        chosen, how = rule.split("-or-"), "any"
    unknown = [name for name in chosen if name not in exceed]
    if unknown or not chosen:
        raise DataError(
            f"Unknown alarm rule {rule!r}; expected a statistic of {names}, names "
            "joined by '-or-', 'either'/'any' or 'both'/'all'."
        )
    stacked = np.vstack([np.asarray(exceed[name], dtype=bool) for name in chosen])
    return stacked.any(axis=0) if how == "any" else stacked.all(axis=0)


def _k_of_n_kernel(
    exceed: np.ndarray, k: int, n: int, history: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    full = np.concatenate([history, exceed])
    counts = np.concatenate(([0], np.cumsum(full, dtype=np.int64)))
    end = np.arange(history.size + 1, full.size + 1)
    begin = np.maximum(end - n, 0)
    alarm = counts[end] - counts[begin] >= k
    return alarm, full[max(full.size - (n - 1), 0) :].copy()


# ---------------------------------------------------------------------------
# causal filters: public batch functions
# ---------------------------------------------------------------------------


def apply_alarm_delays(
    alarm: object, *, on_delay: int = 0, off_delay: int = 0
) -> np.ndarray:
    """Apply an on-delay and an off-delay to an alarm signal (causal).

    Parameters
    ----------
    alarm : array-like of shape (n_samples,)
        Raw bool or 0/1 exceedance signal (statistic above its limit).
    on_delay : int, default 0
        The alarm is raised only when the exceedance has lasted
        ``on_delay + 1`` consecutive samples, i.e. ``on_delay`` samples after
        it began; shorter bursts never alarm.
    off_delay : int, default 0
        Once raised, the alarm is held until the signal has been normal for
        ``off_delay + 1`` consecutive samples: it stays on during the first
        ``off_delay`` normal samples (an exceedance in between restarts the
        count).

    Returns
    -------
    ndarray of shape (n_samples,), dtype bool
        Filtered alarm. ``on_delay=off_delay=0`` returns the input.

    Raises
    ------
    DataError
        If ``alarm`` is not a 1-D 0/1 signal or a delay is negative.

    See Also
    --------
    AlarmDelayFilter : the same filter for chunked streams.

    Notes
    -----
    The output at ``t`` uses samples ``<= t`` only. The filter starts with the
    alarm off and no exceedance history.

    Examples
    --------
    >>> raw = [1, 1, 0, 1, 1, 1, 0, 0, 0, 0]
    >>> apply_alarm_delays(raw, on_delay=2, off_delay=2).astype(int)
    array([0, 0, 0, 0, 0, 1, 1, 1, 0, 0])
    """
    return AlarmDelayFilter(on_delay=on_delay, off_delay=off_delay).update(alarm)


def k_of_n(exceed: object, k: int, n: int) -> np.ndarray:
    """Alarm when at least ``k`` of the last ``n`` samples exceed (causal).

    Parameters
    ----------
    exceed : array-like of shape (n_samples,)
        Raw bool or 0/1 exceedance signal.
    k : int
        Required number of exceedances, ``1 <= k <= n``.
    n : int
        Length of the voting window (the current sample and the ``n - 1``
        before it).

    Returns
    -------
    ndarray of shape (n_samples,), dtype bool

    Raises
    ------
    DataError
        If ``exceed`` is not a 1-D 0/1 signal, or not ``1 <= k <= n``.

    See Also
    --------
    KOfNFilter : the same filter for chunked streams.

    Notes
    -----
    Before ``n`` samples have been seen, the missing samples count as normal
    (the window is the samples available so far), so the first alarm can
    come after ``k`` samples. ``k_of_n(x, 1, 1)`` returns ``x``.

    Examples
    --------
    >>> k_of_n([1, 0, 1, 0, 0, 1, 1], k=2, n=3)
    array([False, False,  True, False, False, False,  True])
    """
    return KOfNFilter(k=k, n=n).update(exceed)


# ---------------------------------------------------------------------------
# causal filters: streaming classes
# ---------------------------------------------------------------------------


class _ChunkFilter:
    """What the streaming alarm filters share: chunks, state dicts and their checks.

    Subclasses implement ``_filter(values)`` on a checked bool chunk, ``_state()``
    (the stream state as JSON-able entries) and ``_restore(*entries)``, and name
    their configuration (``_config_names``), state entries (``_state_names``) and
    state kind (``_kind``, for messages).
    """

    _kind = "filter"
    _config_names: tuple[str, ...] = ()
    _state_names: tuple[str, ...] = ()

    def _filter(self, values: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def _state(self) -> dict[str, Any]:  # pragma: no cover
        raise NotImplementedError

    def _restore(self, *entries: Any) -> None:  # pragma: no cover
        raise NotImplementedError

    def update(self, chunk: object) -> np.ndarray:
        """Filter the next chunk of the exceedance signal.

        Parameters
        ----------
        chunk : array-like of shape (n_chunk,)
            Bool or 0/1 exceedances (may be empty).

        Returns
        -------
        ndarray of shape (n_chunk,), dtype bool
        """
        return self._filter(check_bool_signal(chunk, name="chunk"))

    def state_dict(self) -> dict[str, Any]:
        """Return the filter's configuration and stream state as a JSON-able dict.

        Returns
        -------
        dict
            The configuration (the delays; or ``k`` and ``n``), then the state
            (whether the alarm is on and the current exceedance / normal run
            lengths, capped at ``delay + 1``; or the last ``n - 1`` samples).
        """
        config = {name: getattr(self, name) for name in self._config_names}
        return {**config, **self._state()}

    def load_state_dict(self, state: dict[str, Any]) -> Self:
        """Restore a state written by :meth:`state_dict`.

        Parameters
        ----------
        state : dict
            The saved state.

        Returns
        -------
        self

        Raises
        ------
        DataError
            If the state is malformed or was saved with another configuration
            (other delays, or another ``k``/``n``).
        """
        try:
            config = tuple(state[name] for name in self._config_names)
            entries = tuple(state[name] for name in self._state_names)
        except (KeyError, TypeError) as exc:
            raise DataError(f"{self._kind} state is malformed ({exc!r}).") from None
        mine = tuple(getattr(self, name) for name in self._config_names)
        if config != mine:

            def show(items: tuple[Any, ...]) -> str:
                pairs = zip(self._config_names, items, strict=True)
                return ", ".join(f"{name}={value}" for name, value in pairs)

            raise DataError(
                f"state was saved with {show(config)}; this filter has {show(mine)}."
            )
        self._restore(*entries)
        return self


class AlarmDelayFilter(_ChunkFilter):
    """On-/off-delay alarm filter for chunked streams.

    The batch form is :func:`apply_alarm_delays`; see it for the exact
    semantics of ``on_delay`` and ``off_delay``. Feeding a signal through
    :meth:`update` in chunks of any sizes gives exactly the batch result.

    Parameters
    ----------
    on_delay : int, default 0
        Extra consecutive exceedances needed before the alarm is raised.
    off_delay : int, default 0
        Extra consecutive normal samples needed before the alarm clears.

    Raises
    ------
    DataError
        If a delay is negative.

    Examples
    --------
    >>> filt = AlarmDelayFilter(on_delay=1)
    >>> filt.update([1, 1]), filt.update([1, 0])
    (array([False,  True]), array([ True, False]))
    >>> filt.state_dict()
    {'on_delay': 1, 'off_delay': 0, 'active': False, 'run_exceed': 0, 'run_normal': 1}
    """

    _kind = "alarm-delay"
    _config_names = ("on_delay", "off_delay")
    _state_names = ("active", "run_exceed", "run_normal")

    def __init__(self, *, on_delay: int = 0, off_delay: int = 0) -> None:
        self.on_delay = check_int(on_delay, "on_delay", 0)
        self.off_delay = check_int(off_delay, "off_delay", 0)
        self.reset()

    def reset(self) -> AlarmDelayFilter:
        """Start over: alarm off, no history.

        Returns
        -------
        self
        """
        self._active = False
        self._run_exceed = 0
        self._run_normal = 0
        return self

    def _filter(self, values: np.ndarray) -> np.ndarray:
        out, self._active, self._run_exceed, self._run_normal = delays_kernel(
            values,
            self.on_delay,
            self.off_delay,
            self._active,
            self._run_exceed,
            self._run_normal,
        )
        return out

    def _state(self) -> dict[str, Any]:
        return {
            "active": self._active,
            "run_exceed": self._run_exceed,
            "run_normal": self._run_normal,
        }

    def _restore(self, active: Any, run_exceed: Any, run_normal: Any) -> None:
        if not isinstance(active, bool):
            raise DataError(f"state 'active' must be a bool; got {active!r}.")
        self._run_exceed = check_int(run_exceed, "run_exceed", 0)
        self._run_normal = check_int(run_normal, "run_normal", 0)
        self._active = active


class KOfNFilter(_ChunkFilter):
    """k-of-n voting alarm filter for chunked streams.

    The batch form is :func:`k_of_n`; feeding a signal through :meth:`update`
    in chunks of any sizes gives exactly the batch result.

    Parameters
    ----------
    k : int
        Required number of exceedances in the window, ``1 <= k <= n``.
    n : int
        Window length in samples.

    Raises
    ------
    DataError
        If not ``1 <= k <= n``.
    """

    _kind = "k-of-n"
    _config_names = ("k", "n")
    _state_names = ("history",)

    def __init__(self, *, k: int, n: int) -> None:
        self.n = check_int(n, "n", 1)
        self.k = check_int(k, "k", 1)
        if self.k > self.n:
            raise DataError(
                f"k must not exceed n (at least k of the last n samples); got "
                f"k={k}, n={n}."
            )
        self.reset()

    def reset(self) -> KOfNFilter:
        """Start over with no history.

        Returns
        -------
        self
        """
        self._history = np.zeros(0, dtype=bool)
        return self

    def _filter(self, values: np.ndarray) -> np.ndarray:
        out, self._history = _k_of_n_kernel(values, self.k, self.n, self._history)
        return out

    def _state(self) -> dict[str, Any]:
        return {"history": [int(v) for v in self._history]}

    def _restore(self, history: Any) -> None:
        values = check_bool_signal(np.asarray(history, dtype=np.int64), name="history")
        if values.size > self.n - 1:
            raise DataError(
                f"state 'history' holds {values.size} samples; at most n - 1 = "
                f"{self.n - 1} are kept."
            )
        self._history = values
