"""Input and set-point profiles: constant, step, square wave, breakpoints, callables,
frequency sweeps (chirps) and operator staircases with overshooting moves.

A profile maps sample times to values. Every profile used by :func:`simulate` is
sampled once at the sample instants ``t_k = k * ts`` and held constant between
samples (zero-order hold, like the DAQ card's analogue output).

May import: NumPy, :mod:`faultwatch.exceptions`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..exceptions import DataError

__all__ = [
    "Profile",
    "as_profile",
    "breakpoints",
    "chirp",
    "constant",
    "square_wave",
    "staircase",
    "step",
]


def _finite(value: object, name: str) -> float:
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a real number; got {value!r}.") from None
    if not np.isfinite(number):
        raise DataError(f"{name} must be finite; got {number}. Pass a finite value.")
    return number


@dataclass(frozen=True, slots=True)
class Profile:
    """A signal of time, evaluated at sample instants.

    Build one with :func:`constant`, :func:`step`, :func:`square_wave`,
    :func:`breakpoints`, :func:`chirp` or :func:`staircase`, or wrap a callable
    with :func:`as_profile`.

    Attributes
    ----------
    kind : str
        ``"constant"``, ``"step"``, ``"square_wave"``, ``"breakpoints"``,
        ``"chirp"``, ``"staircase"`` or ``"callable"``.
    function : callable
        Maps an array of times [s] to an array of values of the same shape.
    description : dict
        JSON-able description of the profile (used in labels).
    """

    kind: str
    function: Callable[[np.ndarray], np.ndarray]
    description: dict[str, Any]

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """Evaluate the profile at times ``t`` [s]; return finite floats."""
        times = np.asarray(t, dtype=np.float64)
        values = np.asarray(self.function(times), dtype=np.float64)
        if values.shape == ():
            values = np.full(times.shape, float(values))
        if values.shape != times.shape:
            raise DataError(
                f"the {self.kind} profile returned shape {values.shape} for times of "
                f"shape {times.shape}; a profile callable must return one value per "
                "time (vectorise it, e.g. with numpy functions)."
            )
        if not np.isfinite(values).all():
            index = int(np.flatnonzero(~np.isfinite(values))[0])
            raise DataError(
                f"the {self.kind} profile is not finite at t = {times.flat[index]} s; "
                "every input or set-point value must be a finite number."
            )
        return values


def constant(value: float) -> Profile:
    """Return a constant profile.

    Parameters
    ----------
    value : float
        The value at every time.

    Returns
    -------
    Profile
    """
    level = _finite(value, "value")
    return Profile(
        "constant",
        lambda t: np.full(np.shape(t), level),
        {"kind": "constant", "value": level},
    )


def step(initial: float, final: float, at: float) -> Profile:
    """Return a step from ``initial`` to ``final`` at time ``at``.

    Parameters
    ----------
    initial, final : float
        Values before and from ``at`` on.
    at : float
        Step time [s], ``>= 0``.

    Returns
    -------
    Profile
    """
    before = _finite(initial, "initial")
    after = _finite(final, "final")
    when = _finite(at, "at")
    if when < 0:
        raise DataError(f"the step time must be >= 0 s; got at={when}.")
    return Profile(
        "step",
        lambda t: np.where(t >= when, after, before),
        {"kind": "step", "initial": before, "final": after, "at": when},
    )


def square_wave(
    low: float, high: float, period: float, *, start: float = 0.0, duty: float = 0.5
) -> Profile:
    """Return a square wave between ``low`` and ``high``.

    The profile is ``low`` before ``start``. From ``start`` on, each period begins
    with ``high`` for ``duty * period`` seconds, then ``low`` for the rest.

    Parameters
    ----------
    low, high : float
        The two levels.
    period : float
        Period [s], ``> 0``.
    start : float
        Time of the first rising edge [s], ``>= 0``.
    duty : float
        Fraction of each period spent at ``high``, in (0, 1).

    Returns
    -------
    Profile
    """
    lo = _finite(low, "low")
    hi = _finite(high, "high")
    per = _finite(period, "period")
    t0 = _finite(start, "start")
    frac = _finite(duty, "duty")
    if per <= 0:
        raise DataError(f"period must be > 0 s; got {per}.")
    if t0 < 0:
        raise DataError(f"start must be >= 0 s; got {t0}.")
    if not 0 < frac < 1:
        raise DataError(f"duty must lie in (0, 1); got {frac}.")

    def evaluate(t: np.ndarray) -> np.ndarray:
        # Work in whole periods so that edges fall exactly on multiples of ts.
        phase = np.mod(t - t0, per)
        in_high = (phase < frac * per - 1e-12 * per) | (per - phase < 1e-12 * per)
        return np.where((t >= t0 - 1e-12) & in_high, hi, lo)

    return Profile(
        "square_wave",
        evaluate,
        {
            "kind": "square_wave",
            "low": lo,
            "high": hi,
            "period": per,
            "start": t0,
            "duty": frac,
        },
    )


def breakpoints(points: object) -> Profile:
    """Return a piecewise-constant profile from ``(time, value)`` breakpoints.

    Each value holds from its time until the next breakpoint; before the first
    breakpoint the first value holds.

    Parameters
    ----------
    points : array-like of shape (n_points, 2)
        Rows of ``(time [s], value)`` with strictly increasing times.

    Returns
    -------
    Profile

    Raises
    ------
    DataError
        If the array has the wrong shape, is not finite, or its times are not
        strictly increasing.
    """
    try:
        table = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(
            "breakpoints must be numeric (time, value) pairs; got "
            f"{type(points).__name__}."
        ) from None
    if table.ndim != 2 or table.shape[1] != 2 or table.shape[0] < 1:
        raise DataError(
            "breakpoints must have shape (n_points, 2) = rows of (time, value); got "
            f"shape {table.shape}."
        )
    if not np.isfinite(table).all():
        raise DataError("breakpoints contain NaN or inf; give finite times and values.")
    times = table[:, 0].copy()
    values = table[:, 1].copy()
    if np.any(np.diff(times) <= 0):
        raise DataError(
            "breakpoint times must be strictly increasing; sort the rows by time and "
            "drop duplicates."
        )

    def evaluate(t: np.ndarray) -> np.ndarray:
        index = np.searchsorted(times, t + 1e-12, side="right") - 1
        return values[np.clip(index, 0, None)]

    return Profile(
        "breakpoints",
        evaluate,
        {"kind": "breakpoints", "points": table.tolist()},
    )


def chirp(
    low: float,
    high: float,
    period_start: float,
    period_end: float,
    sweep: float,
    *,
    phase: float = 0.0,
) -> Profile:
    """Return a sinusoid between ``low`` and ``high`` whose frequency sweeps.

    The frequency moves geometrically from ``1 / period_start`` at ``t = 0`` to
    ``1 / period_end`` at ``t = sweep`` and stays there afterwards; the phase is
    continuous. The value is ``mid + amp * sin(phi(t) + phase)`` with
    ``mid, amp`` the centre and half-range of ``[low, high]``.

    Parameters
    ----------
    low, high : float
        The range swept, ``low < high``.
    period_start, period_end : float
        Periods [s] at the start and at the end of the sweep, ``> 0``.
    sweep : float
        Length of the sweep [s], ``> 0``.
    phase : float
        Phase at ``t = 0`` [rad].

    Returns
    -------
    Profile
    """
    lo = _finite(low, "low")
    hi = _finite(high, "high")
    p0 = _finite(period_start, "period_start")
    p1 = _finite(period_end, "period_end")
    length = _finite(sweep, "sweep")
    phi0 = _finite(phase, "phase")
    if not lo < hi:
        raise DataError(f"chirp needs low < high; got low={lo}, high={hi}.")
    if p0 <= 0 or p1 <= 0 or length <= 0:
        raise DataError(
            "chirp periods and sweep length must be > 0 s; got "
            f"period_start={p0}, period_end={p1}, sweep={length}."
        )
    mid, amp = 0.5 * (lo + hi), 0.5 * (hi - lo)
    f0, f1 = 1.0 / p0, 1.0 / p1
    ratio = f1 / f0

    def cycles(t: np.ndarray) -> np.ndarray:
        """Cycles completed by time ``t`` (the integral of the frequency)."""
        inside = np.clip(t, 0.0, length)
        if abs(ratio - 1.0) < 1e-12:
            swept = f0 * inside
            at_end = f0 * length
        else:
            k = math.log(ratio) / length
            swept = f0 * np.expm1(k * inside) / k
            at_end = f0 * math.expm1(k * length) / k
        return np.where(t > length, at_end + f1 * (t - length), swept)

    def evaluate(t: np.ndarray) -> np.ndarray:
        return mid + amp * np.sin(2.0 * np.pi * cycles(t) + phi0)

    return Profile(
        "chirp",
        evaluate,
        {
            "kind": "chirp",
            "low": lo,
            "high": hi,
            "period_start": p0,
            "period_end": p1,
            "sweep": length,
            "phase": phi0,
        },
    )


def staircase(
    initial: float,
    moves: object,
    *,
    overshoot: object = 0.0,
    hold: object = 0.0,
) -> Profile:
    """Return the set-point an operator dials in: level moves that overshoot.

    Each move to a new level first goes past it by ``overshoot`` times the step
    (``level + overshoot * (level - previous)``), stays there ``hold`` seconds,
    then settles on the level, as a hand on a dial does. With ``overshoot = 0``
    this is a plain staircase (piecewise constant).

    Parameters
    ----------
    initial : float
        The level before the first move.
    moves : array-like of shape (n_moves, 2)
        Rows of ``(time [s], level)`` with strictly increasing times ``>= 0``.
    overshoot : float or array-like of shape (n_moves,)
        Overshoot of each move as a fraction of its step, ``>= 0``.
    hold : float or array-like of shape (n_moves,)
        Seconds each overshoot lasts, ``>= 0`` and shorter than the time to the
        next move.

    Returns
    -------
    Profile
    """
    start = _finite(initial, "initial")
    try:
        table = np.asarray(moves, dtype=np.float64).reshape(-1, 2)
        over = np.broadcast_to(
            np.asarray(overshoot, dtype=np.float64), (table.shape[0],)
        )
        held = np.broadcast_to(np.asarray(hold, dtype=np.float64), (table.shape[0],))
    except (TypeError, ValueError):
        raise DataError(
            "staircase needs moves as (time, level) rows and one overshoot and "
            "hold per move (or one for all)."
        ) from None
    if not (
        np.isfinite(table).all() and np.isfinite(over).all() and np.isfinite(held).all()
    ):
        raise DataError("staircase moves, overshoot and hold must be finite.")
    times, levels = table[:, 0], table[:, 1]
    if times.size and (times[0] < 0 or np.any(np.diff(times) <= 0)):
        raise DataError(
            "staircase move times must be >= 0 and strictly increasing; sort them."
        )
    if np.any(over < 0) or np.any(held < 0):
        raise DataError("staircase overshoot and hold must be >= 0.")
    if np.any(held[:-1] >= np.diff(times)):
        raise DataError(
            "each staircase overshoot must end (hold) before the next move."
        )
    points = [(0.0, start)] if not times.size or times[0] > 0 else []
    previous = start
    for when, level, fraction, seconds in zip(times, levels, over, held, strict=True):
        peak = level + fraction * (level - previous)
        if seconds > 0 and peak != level:
            points.append((float(when), float(peak)))
            points.append((float(when + seconds), float(level)))
        else:
            points.append((float(when), float(level)))
        previous = level
    inner = breakpoints(points)
    return Profile(
        "staircase",
        inner.function,
        {
            "kind": "staircase",
            "initial": start,
            "moves": table.tolist(),
            "overshoot": over.tolist(),
            "hold": held.tolist(),
        },
    )


def as_profile(value: object, *, name: str = "profile") -> Profile:
    """Turn a number, :class:`Profile`, callable or breakpoint array into a profile.

    Parameters
    ----------
    value : float, Profile, callable or array-like of shape (n_points, 2)
        A constant, a ready profile, a vectorised function of time, or
        ``(time, value)`` breakpoints (see :func:`breakpoints`).
    name : str
        Name used in error messages.

    Returns
    -------
    Profile
    """
    if isinstance(value, Profile):
        return value
    if isinstance(value, bool):
        raise TypeError(f"{name} must be a number, profile, callable or breakpoints.")
    if isinstance(value, int | float | np.integer | np.floating):
        return constant(float(value))
    if callable(value):
        function = value
        return Profile(
            "callable",
            lambda t: function(t),
            {"kind": "callable", "name": getattr(value, "__name__", "callable")},
        )
    try:
        return breakpoints(value)
    except TypeError:
        raise TypeError(
            f"{name} must be a number, a Profile, a callable of time, or an array of "
            f"(time, value) breakpoints; got {type(value).__name__}."
        ) from None
