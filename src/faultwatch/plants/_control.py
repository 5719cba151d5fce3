"""Discrete PI / PID controller with output saturation and anti-windup.

May import: the standard library, :mod:`faultwatch.exceptions`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from ..exceptions import DataError

__all__ = ["PIDController"]


@dataclass(frozen=True, slots=True, kw_only=True)
class PIDController:
    """A discrete PID controller, run by :func:`simulate` once per sample.

    At sample ``k`` with error ``e_k = r_k - y_k``::

        u_k = clip(kp * e_k + I_k + D_k, lower, upper)
        I_{k+1} = I_k + ki * ts * e_k      (skipped while saturated, see Notes)
        D_k = a * D_{k-1} - kd * (1 - a) * (y_k - y_{k-1}) / ts,
        a = derivative_filter / (derivative_filter + ts)

    The controller object only holds settings (it is frozen and reusable); its
    state lives inside each simulation.

    Parameters
    ----------
    kp : float
        Proportional gain [output unit / measured unit].
    ki : float
        Integral gain [output unit / (measured unit · s)].
    kd : float
        Derivative gain [output unit · s / measured unit]; acts on the measurement
        (no derivative kick on set-point steps).
    derivative_filter : float
        Time constant [s] of the first-order filter on the derivative term.
    output_limits : tuple of float
        ``(lower, upper)`` saturation of the output, e.g. the DAQ's ±10 V.

    Notes
    -----
    Anti-windup is conditional integration (clamping): the integrator is frozen
    while the output is saturated and the error would drive it further into
    saturation. Forward-Euler integration; derivative by backward difference.
    """

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    derivative_filter: float = 0.0
    output_limits: tuple[float, float] = (-10.0, 10.0)

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd", "derivative_filter"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise TypeError(
                    f"PIDController.{name} must be a real number; got {value!r}."
                )
            if not math.isfinite(value) or value < 0:
                raise DataError(
                    f"PIDController.{name} must be finite and >= 0; got {value}. "
                    "(A reverse-acting loop is not supported: flip the measurement.)"
                )
        try:
            lower, upper = (float(v) for v in self.output_limits)
        except (TypeError, ValueError):
            raise TypeError(
                "PIDController.output_limits must be a pair (lower, upper); got "
                f"{self.output_limits!r}."
            ) from None
        if not (math.isfinite(lower) and math.isfinite(upper) and lower < upper):
            raise DataError(
                "PIDController.output_limits must be finite with lower < upper; got "
                f"{self.output_limits!r}."
            )
        object.__setattr__(self, "output_limits", (lower, upper))

    def make_step(
        self, ts: float, *, initial_output: float = 0.0
    ) -> Callable[[float, float], float]:
        """Return a stateful ``step(setpoint, measurement) -> output`` function.

        Parameters
        ----------
        ts : float
            Sample time [s].
        initial_output : float
            Initial integrator value, so that a loop started at steady state is
            bumpless (``u_0 = initial_output`` when the error is zero).

        Returns
        -------
        callable
        """
        kp, ki, kd = float(self.kp), float(self.ki), float(self.kd)
        lower, upper = self.output_limits
        a = self.derivative_filter / (self.derivative_filter + ts)
        gain_i = ki * ts
        gain_d = kd * (1.0 - a) / ts
        state = [float(initial_output), 0.0, math.nan]  # integrator, D, previous y

        def step(setpoint: float, measurement: float) -> float:
            error = setpoint - measurement
            previous = state[2]
            if previous != previous:  # first sample: no derivative kick
                previous = measurement
            derivative = a * state[1] - gain_d * (measurement - previous)
            raw = kp * error + state[0] + derivative
            if raw > upper:
                output = upper
                if error < 0:
                    state[0] += gain_i * error
            elif raw < lower:
                output = lower
                if error > 0:
                    state[0] += gain_i * error
            else:
                output = raw
                state[0] += gain_i * error
            state[1] = derivative
            state[2] = measurement
            return output

        return step
