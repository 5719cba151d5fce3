"""Time-varying thresholds of the thesis: adaptive (3.21), combined (3.22), VSA (3.24).

Every threshold here is causal: the threshold at sample ``t`` uses the statistic at
samples ``<= t`` only (a moving window that ends at and includes ``t``). They apply to
T² and, as the thesis' future work asks, equally to Q.

One code path serves batch and streaming. :func:`moving_window_stats` takes an
optional :class:`WindowState` and returns the state to carry into the next chunk;
the batch call is the streaming call on one chunk. The window sums are computed on
blocks of ``window`` samples aligned to the absolute sample index (prefix sums in the
current block plus suffix sums of the previous block), so the floating-point
operations, and hence the results, do not depend on how a series is chunked, and no
error accumulates over long series as it would with one global running sum.

May import: NumPy, :mod:`faultwatch._kernels`, :mod:`faultwatch._validation`,
:mod:`faultwatch.exceptions`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import _kernels
from ._validation import check_statistic
from .exceptions import DataError

__all__ = [
    "DEFAULT_MIN_PERIODS",
    "THRESHOLD_KINDS",
    "ScalarWindow",
    "ThresholdResult",
    "WindowState",
    "moving_window_stats",
    "scalar_threshold",
    "time_varying_threshold",
]

THRESHOLD_KINDS = ("fixed", "adaptive", "combined", "vsa")

#: Default moving-window length in samples (1 s at the thesis' Ts = 5 ms).
DEFAULT_WINDOW = 200

#: Fewest values in a window before the adaptive part of a threshold is used.
DEFAULT_MIN_PERIODS = 2


@dataclass
class WindowState:
    """State carried between chunks by :func:`moving_window_stats`.

    Attributes
    ----------
    window : int
        Window length in samples.
    n_seen : int
        Samples processed so far.
    block : ndarray
        Values of the current, incomplete block (``n_seen % window`` values).
    previous_block : ndarray
        Values of the last complete block (``window`` values), or empty.
    """

    window: int
    n_seen: int = 0
    block: np.ndarray = field(default_factory=lambda: np.empty(0))
    previous_block: np.ndarray = field(default_factory=lambda: np.empty(0))

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-able dict (floats round-trip exactly through ``json``)."""
        return {
            "window": self.window,
            "n_seen": self.n_seen,
            "block": self.block.tolist(),
            "previous_block": self.previous_block.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> WindowState:
        """Rebuild a state written by :meth:`to_dict`."""
        try:
            state = cls(
                window=int(data["window"]),
                n_seen=int(data["n_seen"]),
                block=np.asarray(data["block"], dtype=np.float64),
                previous_block=np.asarray(data["previous_block"], dtype=np.float64),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"Corrupt moving-window state: {exc!r}.") from None
        if state.block.size != state.n_seen % state.window or (
            state.previous_block.size not in (0, state.window)
        ):
            raise DataError("Corrupt moving-window state: block sizes do not match.")
        return state


def _check_window(window: int) -> int:
    if isinstance(window, bool) or not isinstance(window, int | np.integer):
        raise DataError(f"window must be an integer number of samples; got {window!r}.")
    if window < 2:
        raise DataError(f"window must be at least 2 samples; got {window}.")
    return int(window)


def moving_window_stats(
    values: np.ndarray,
    window: int = DEFAULT_WINDOW,
    state: WindowState | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, WindowState]:
    """Causal moving-window mean and standard deviation, thesis eq. (3.15)-(3.16).

    Parameters
    ----------
    values : ndarray of shape (n,)
        The statistic (T², Q, ...), finite.
    window : int
        Window length in samples; the window at ``t`` covers ``t-window+1 .. t``.
        Ignored when ``state`` is given (the state's window is used).
    state : WindowState, optional
        State returned by the previous call, to continue a stream.

    Returns
    -------
    mean : ndarray of shape (n,)
    std : ndarray of shape (n,)
        Sample standard deviation (``ddof=1``; 0 where the window holds one value).
    count : ndarray of shape (n,)
        Number of values in each window (``min(t+1, window)``).
    state : WindowState
        State to pass to the next call.

    Notes
    -----
    The thesis writes the variance as ``1/(n-1) Σ T² - μ²`` (3.16); this uses the
    unbiased sample variance ``(Σ T² - n μ²)/(n-1)``, which is what (3.16) intends.
    """
    values = check_statistic(values, name="statistic")
    if state is None:
        state = WindowState(window=_check_window(window))
    w = state.window
    if values.size == 0:
        empty = np.empty(0)
        return empty, empty, empty, state
    n = values.size
    mean, std, count = np.empty(n), np.empty(n), np.empty(n)
    _kernels.window_moments(
        np.ascontiguousarray(values, dtype=np.float64),
        np.ascontiguousarray(state.block, dtype=np.float64),
        np.ascontiguousarray(state.previous_block, dtype=np.float64),
        state.n_seen,
        w,
        mean,
        std,
        count,
    )
    # new state: the last complete block and the incomplete tail, taken from
    # the last (tail + window) values of block + values
    n_joined = state.block.size + n
    tail = (state.n_seen + n) % w
    keep = min(n_joined, tail + w)
    if n >= keep:
        last = values[n - keep :]
    else:
        last = np.concatenate([state.block, values])[n_joined - keep :]
    previous = state.previous_block
    if n_joined - tail >= w:
        previous = last[:w].copy()
    new_state = WindowState(
        window=w,
        n_seen=state.n_seen + n,
        block=last[keep - tail :].copy(),
        previous_block=previous,
    )
    return mean, std, count, new_state


@dataclass(frozen=True, slots=True)
class ThresholdResult:
    """A threshold for each sample of a statistic.

    Attributes
    ----------
    threshold : ndarray of shape (n,)
    mean, std : ndarray of shape (n,)
        The moving-window statistics the threshold came from (zeros for ``fixed``).
    warming_up : ndarray of bool, shape (n,)
        True where the window held fewer than ``min_periods`` values; there the
        fixed limit is used.
    count : ndarray of shape (n,)
        Number of values in each window (``min(t+1, window)``).
    state : WindowState or None
        State to carry into the next chunk (None for ``fixed``).
    """

    threshold: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    warming_up: np.ndarray
    state: WindowState | None
    count: np.ndarray | None = None


def time_varying_threshold(
    statistic: np.ndarray,
    limit: float,
    *,
    kind: str = "combined",
    window: int = DEFAULT_WINDOW,
    z: float = 2.17,
    min_periods: int | None = None,
    state: WindowState | None = None,
) -> ThresholdResult:
    """Threshold of a monitoring statistic by the thesis' rules.

    Parameters
    ----------
    statistic : ndarray of shape (n,)
        T² or Q of each sample.
    limit : float
        The fixed limit (``T_α`` from (3.11) or ``Q_α`` from (3.13)).
    kind : {"fixed", "adaptive", "combined", "vsa"}
        - ``fixed``: ``limit`` at every sample.
        - ``adaptive``: ``T_adp = μ(t) + z σ(t)``, eq. (3.21).
        - ``combined``: ``T_comb = max(T_α, T_adp)``, eq. (3.22).
        - ``vsa``: variance-sensitive adaptive threshold, eq. (3.24):
          ``T_α`` if ``T_α >= μ + zσ``; else ``μ + zσ`` if ``σ < μ``; else
          ``μ (1 + z)``.
    window : int
        Moving-window length in samples (default 200, i.e. 1 s at Ts = 5 ms).
    z : float
        Coefficient of (3.20); :func:`faultwatch.stats.adaptive_z` (0.97 → 2.17).
    min_periods : int, default 2
        Fewest values in the window before the adaptive part is used; before that,
        the fixed limit applies and ``warming_up`` is True. Until the window is
        full it grows from the start of the series (an expanding window), as a
        stream has no history before its first sample.
    state : WindowState, optional
        Carried state from the previous chunk of the same series.

    Returns
    -------
    ThresholdResult

    Notes
    -----
    The window includes the current sample, as "samples up to t" says. The third
    branch of (3.24) is taken literally: ``μ (1+z)`` may lie below ``T_α``.
    """
    if kind not in THRESHOLD_KINDS:
        raise DataError(
            f"Unknown threshold kind {kind!r}; expected one of {THRESHOLD_KINDS}."
        )
    statistic = check_statistic(statistic)
    limit = float(limit)
    if not np.isfinite(limit) or limit <= 0:
        raise DataError(f"limit must be a positive finite number; got {limit}.")
    n = statistic.size
    if kind == "fixed":
        zeros = np.zeros(n)
        return ThresholdResult(
            np.full(n, limit), zeros, zeros, np.zeros(n, dtype=bool), None
        )
    mean, std, count, new_state = moving_window_stats(statistic, window, state)
    w = new_state.window
    min_periods = DEFAULT_MIN_PERIODS if min_periods is None else int(min_periods)
    if not 2 <= min_periods <= w:
        raise DataError(f"min_periods must lie in [2, window={w}]; got {min_periods}.")
    warming_up = count < min_periods
    adaptive = mean + z * std
    if kind == "adaptive":
        threshold = adaptive
    elif kind == "combined":
        threshold = np.maximum(limit, adaptive)
    else:  # vsa
        threshold = np.where(
            limit >= adaptive, limit, np.where(std < mean, adaptive, mean * (1.0 + z))
        )
    threshold = np.where(warming_up, limit, threshold)
    return ThresholdResult(threshold, mean, std, warming_up, new_state, count)


# ---------------------------------------------------------------------------
# one sample at a time (the online monitor's fast path)
# ---------------------------------------------------------------------------


def _suffix_sums(previous: np.ndarray, window: int, power: int) -> list[float]:
    """``suffix[p]`` = sum of ``previous[p+1:]**power``, summed from the end.

    The same NumPy expression as :func:`faultwatch.thresholds._window_sums`, so
    the floats are identical.
    """
    suffix = np.zeros(window)
    if previous.size:
        values = previous**power
        suffix[:-1] = np.cumsum(values[:0:-1])[::-1]
    return suffix.tolist()


class ScalarWindow:
    """One statistic's moving window, updated one value at a time in plain floats.

    The single-row form of :func:`moving_window_stats`: the same block-aligned
    sums in the same order, so it gives the same floats (a stream fed one row
    at a time equals the batch call).
    """

    __slots__ = ("block", "n_seen", "p1", "p2", "previous", "s1", "s2", "window")

    def __init__(self, state: WindowState) -> None:
        self.window = state.window
        self.n_seen = state.n_seen
        self.block = state.block.tolist()
        p1 = p2 = 0.0
        for value in self.block:  # the same sequential sums as np.cumsum
            p1 += value
            p2 += value * value
        self.p1, self.p2 = p1, p2
        self.previous = state.previous_block.copy()
        self.s1 = _suffix_sums(self.previous, self.window, 1)
        self.s2 = _suffix_sums(self.previous, self.window, 2)

    def push(self, value: float) -> tuple[float, float, float]:
        """Add one value; return the window's mean, std and count."""
        block = self.block
        position = len(block)
        block.append(value)
        self.p1 += value
        self.p2 += value * value
        sum1 = self.p1 + self.s1[position]
        sum2 = self.p2 + self.s2[position]
        self.n_seen += 1
        w = self.window
        count = float(self.n_seen if self.n_seen < w else w)
        mean = sum1 / count
        if count > 1.0:
            var = (sum2 - count * (mean * mean)) / (count - 1.0)
            std = math.sqrt(var) if var > 0.0 else 0.0
        else:
            std = 0.0
        if position == w - 1:
            self.previous = np.array(block)
            self.s1 = _suffix_sums(self.previous, w, 1)
            self.s2 = _suffix_sums(self.previous, w, 2)
            self.block = []
            self.p1 = self.p2 = 0.0
        return mean, std, count

    def to_state(self) -> WindowState:
        """The carried state, as :func:`moving_window_stats` returns it."""
        return WindowState(
            window=self.window,
            n_seen=self.n_seen,
            block=np.array(self.block, dtype=np.float64),
            previous_block=self.previous.copy(),
        )


def scalar_threshold(
    kind: str,
    limit: float,
    z: float,
    mean: float,
    std: float,
    count: float,
    min_periods: int,
) -> float:
    """The rules of :func:`time_varying_threshold` for one sample (3.21, 3.22, 3.24)."""
    if count < min_periods:  # warming up: the fixed limit
        return limit
    adaptive = mean + z * std
    if kind == "adaptive":
        return adaptive
    if kind == "combined":
        return limit if limit >= adaptive else adaptive
    if limit >= adaptive:  # vsa
        return limit
    return adaptive if std < mean else mean * (1.0 + z)
