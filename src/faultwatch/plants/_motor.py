"""DC motor driving a load through a flexible shaft (thesis eq. 4.1-4.7).

May import: NumPy, SciPy, :mod:`faultwatch.exceptions`,
:mod:`faultwatch.plants._base`, :mod:`faultwatch.plants._control`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np
from scipy.optimize import brentq

from ..exceptions import DataError
from ._base import Plant, State
from ._control import PIDController

__all__ = ["DCMotor", "DCMotorParams", "friction_torque"]

RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)

# Steady speed line n [rev/s] = 4.25 V - 1.5 through Table 4.2's 2 V -> 7 rev/s,
# 6 V -> 24 rev/s and 10 V -> 41 rev/s, i.e. the 420 rpm and 1440 rpm of the
# experiments (see docs/plants.md).
_TABLE_SLOPE = 4.25 * 2 * math.pi  # rad/s per V
_TABLE_INTERCEPT = -1.5 * 2 * math.pi  # rad/s
_KM = 0.035  # N·m/A (Table 4.1: 3.5 N·cm/A)
_R_TOTAL = 6.2 + 1.0  # armature + 1 ohm current-sense resistor
_DEN = (_KM / _R_TOTAL) / _TABLE_SLOPE  # Km^2/R + b  [N·m·s/rad]
_VISCOUS_TOTAL = _DEN - _KM**2 / _R_TOTAL  # b = Rm + RL
_COULOMB_TOTAL = -_TABLE_INTERCEPT * _DEN  # 2 * alpha0
_JM = 0.0196 * _KM**2 / 6.2  # Table 4.1 time constant: tau_m = Jm Ra / Km^2


@dataclass(frozen=True, slots=True, kw_only=True)
class DCMotorParams:
    """Physical parameters of the DC motor, shaft and load (SI units).

    Defaults reproduce Table 4.1 where it gives a value and Table 4.2's steady
    speeds otherwise; docs/plants.md derives each one.

    Parameters
    ----------
    armature_resistance : float
        ``R_a`` [ohm], Table 4.1.
    sense_resistance : float
        Current-sense resistor in series with the armature [ohm] (thesis 4.1).
    armature_inductance : float
        ``L_a`` [H] (assumed: electrical time constant 0.7 ms).
    torque_constant : float
        ``K_m`` [N·m/A], also the back-EMF constant [V·s/rad], Table 4.1.
    motor_inertia, load_inertia : float
        ``J_m``, ``J_L`` [kg·m²].
    motor_viscous, load_viscous : float
        ``R_m``, ``R_L`` [N·m·s/rad].
    shaft_stiffness : float
        ``k_s`` [N·m/rad] (torsional mode at 30 Hz).
    shaft_damping : float
        ``B_s`` [N·m·s/rad] (torsional damping ratio 0.1).
    friction : tuple of 6 float
        ``(alpha_0, ..., alpha_5)`` of eq. 4.6 for each shaft end [N·m, N·m, s/rad,
        N·m, N·m, s/rad].
    friction_smoothing : float
        Speed [rad/s] below which the sign functions of eq. 4.7 are replaced by a
        linear ramp, so the simulation does not chatter at standstill.
    tacho_gain : float
        Tachogenerator output [V] per rpm of the load shaft (5.18 V at 1440 rpm).
    current_gain : float
        Current-sense output [V/A] (the 1 ohm resistor).
    """

    armature_resistance: float = 6.2
    sense_resistance: float = 1.0
    armature_inductance: float = 5.0e-3
    torque_constant: float = _KM
    motor_inertia: float = _JM
    load_inertia: float = _JM
    motor_viscous: float = _VISCOUS_TOTAL / 2
    load_viscous: float = _VISCOUS_TOTAL / 2
    shaft_stiffness: float = (2 * math.pi * 30.0) ** 2 * (_JM / 2)
    shaft_damping: float = 2 * 0.1 * (2 * math.pi * 30.0) * (_JM / 2)
    friction: tuple[float, float, float, float, float, float] = (
        _COULOMB_TOTAL / 2,
        0.3 * _COULOMB_TOTAL / 2,
        0.1,
        1.2 * _COULOMB_TOTAL / 2,
        0.36 * _COULOMB_TOTAL / 2,
        0.12,
    )
    friction_smoothing: float = 1.0
    tacho_gain: float = 5.18 / 1440.0
    current_gain: float = 1.0

    def __post_init__(self) -> None:
        for item in fields(self):
            value = getattr(self, item.name)
            values = value if item.name == "friction" else (value,)
            if item.name == "friction" and len(values) != 6:
                raise DataError(
                    "DCMotorParams.friction must hold the six constants "
                    "alpha_0..alpha_5 "
                    f"of eq. 4.6; got {len(values)} values."
                )
            for v in values:
                if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                    raise DataError(
                        f"DCMotorParams.{item.name} must be finite and >= 0; got "
                        f"{value!r}."
                    )
        for name in (
            "armature_inductance",
            "torque_constant",
            "motor_inertia",
            "load_inertia",
            "friction_smoothing",
            "tacho_gain",
            "current_gain",
        ):
            if getattr(self, name) <= 0:
                raise DataError(
                    f"DCMotorParams.{name} must be > 0; got {getattr(self, name)}."
                )
        if self.armature_resistance + self.sense_resistance <= 0:
            raise DataError(
                "DCMotorParams: the armature circuit resistance must be > 0."
            )
        object.__setattr__(self, "friction", tuple(float(v) for v in self.friction))

    @property
    def resistance(self) -> float:
        """Total armature-circuit resistance ``R_a + R_sense`` [ohm]."""
        return self.armature_resistance + self.sense_resistance


def friction_torque(omega: float, params: DCMotorParams) -> float:
    """Return the nonlinear friction torque ``T_f(omega)`` of eq. 4.6-4.7 [N·m].

    Parameters
    ----------
    omega : float
        Shaft speed [rad/s].
    params : DCMotorParams
        Friction constants ``alpha_0..alpha_5`` and the smoothing speed.

    Returns
    -------
    float

    Notes
    -----
    For ``|omega| >= friction_smoothing`` this is eq. 4.6 exactly:
    ``(a0 + a1 exp(-a2 |w|)) sgn1(w) + (a3 + a4 exp(-a5 |w|)) sgn2(w)``. Below, the
    step of the sign functions (4.7) is replaced by a linear ramp through zero.
    """
    a0, a1, a2, a3, a4, a5 = params.friction
    eps = params.friction_smoothing
    if omega >= 0.0:
        level = a0 + a1 * math.exp(-a2 * omega)
        return level if omega >= eps else level * omega / eps
    level = a3 + a4 * math.exp(a5 * omega)
    return -level if omega <= -eps else level * omega / eps


class DCMotor(Plant):
    """The electromechanical plant of thesis 4.1: DC motor, long shaft and load.

    States ``(i_a [A], omega_m [rad/s], omega_L [rad/s], theta_m - theta_L [rad])``
    follow eq. 4.1-4.5 with the friction (4.6)-(4.7) on both shaft ends. The
    armature voltage is the input (±10 V from the DAQ card). Measured signals:

    * ``speed`` [rpm]: the tachogenerator on the load shaft, ``tacho_gain`` V/rpm;
    * ``current`` [A]: the voltage over the 1 ohm sense resistor.

    Parameters
    ----------
    params : DCMotorParams, optional
        Physical parameters; default ``DCMotorParams()``.
    """

    name = "dc_motor"
    input_name = "armature_voltage"
    input_unit = "V"
    input_limits = (-10.0, 10.0)
    signals = ("speed", "current")
    units = {"speed": "rpm", "current": "A"}  # noqa: RUF012
    controlled_signal = "speed"
    disturbance_name = "load_torque"
    disturbance_unit = "N·m"
    #: speed 5.5 rpm (≈ 0.02 V of tacho ripple), current 5 mA, load-torque
    #: ripple 0.2 mN·m (≈ 5 % of the running friction torque).
    default_noise = {"speed": 5.5, "current": 0.005, "load_torque": 2.0e-4}  # noqa: RUF012
    state_names = (
        "current_a",
        "omega_motor_rad_s",
        "omega_load_rad_s",
        "shaft_twist_rad",
    )
    default_substeps = 10

    params_type = DCMotorParams

    def _sensor_gains(self, params: DCMotorParams) -> dict[str, float]:
        return {"speed": params.tacho_gain, "current": params.current_gain}

    # ------------------------------------------------------------------ steady state
    def _load_torque_at(self, omega: float, disturbance: float) -> float:
        p = self.params
        return (
            (p.motor_viscous + p.load_viscous) * omega
            + 2.0 * friction_torque(omega, p)
            + disturbance
        )

    def rest_state(self) -> State:
        """Return the state at standstill with no current."""
        return (0.0, 0.0, 0.0, 0.0)

    def _state_at_speed(self, omega: float, disturbance: float) -> State:
        p = self.params
        current = self._load_torque_at(omega, disturbance) / p.torque_constant
        shaft = (
            p.load_viscous * omega + friction_torque(omega, p) + disturbance
        )  # eq. 4.3 at rest: T_s = R_L w + T_f(w) + T_d
        return (current, omega, omega, shaft / p.shaft_stiffness)

    def steady_state(self, u: float, disturbance: float = 0.0) -> State:
        """Return the equilibrium at armature voltage ``u`` [V] and a load torque.

        Parameters
        ----------
        u : float
            Armature voltage [V].
        disturbance : float
            Constant load torque [N·m].

        Returns
        -------
        tuple of float
            ``(i_a, omega_m, omega_L, twist)``.
        """
        p = self.params
        km, res = p.torque_constant, p.resistance

        def balance(omega: float) -> float:
            return km * (u - km * omega) / res - self._load_torque_at(
                omega, disturbance
            )

        bound = (km * abs(u) / res + abs(disturbance)) / (km**2 / res) + 1.0
        omega = float(brentq(balance, -bound, bound, xtol=1e-13, rtol=1e-15))
        return self._state_at_speed(omega, disturbance)

    def steady_speed(self, voltage: float) -> float:
        """Return the steady load-shaft speed [rpm] at armature ``voltage`` [V]."""
        return self.steady_state(voltage)[2] * RAD_S_TO_RPM

    def steady_input(self, setpoint: float, disturbance: float = 0.0) -> float:
        """Return the armature voltage [V] holding the speed at ``setpoint`` [rpm]."""
        p = self.params
        omega = setpoint / RAD_S_TO_RPM
        current = self._load_torque_at(omega, disturbance) / p.torque_constant
        return p.resistance * current + p.torque_constant * omega

    # ------------------------------------------------------------------ dynamics
    def make_advance(
        self, ts: float, substeps: int
    ) -> Callable[[State, float, float], State]:
        """Return the fixed-step RK4 integrator over one sample of ``ts`` seconds."""
        p = self.params
        res, la, km = p.resistance, p.armature_inductance, p.torque_constant
        inv_la, inv_jm, inv_jl = 1.0 / la, 1.0 / p.motor_inertia, 1.0 / p.load_inertia
        rm, rl, ks, bs = (
            p.motor_viscous,
            p.load_viscous,
            p.shaft_stiffness,
            p.shaft_damping,
        )
        a0, a1, a2, a3, a4, a5 = p.friction
        eps = p.friction_smoothing
        exp = math.exp
        h = ts / substeps
        h2, h6 = h / 2.0, h / 6.0
        steps = range(substeps)

        def tf(w: float) -> float:
            if w >= 0.0:
                level = a0 + a1 * exp(-a2 * w)
                return level if w >= eps else level * w / eps
            level = a3 + a4 * exp(a5 * w)
            return -level if w <= -eps else level * w / eps

        def deriv(
            i: float, wm: float, wl: float, th: float, v: float, d: float
        ) -> tuple[float, float, float, float]:
            shaft = ks * th + bs * (wm - wl)  # eq. 4.4
            return (
                (v - res * i - km * wm) * inv_la,  # eq. 4.1
                (km * i - shaft - rm * wm - tf(wm)) * inv_jm,  # eq. 4.2, T_m = K_m i_a
                (shaft - rl * wl - d - tf(wl)) * inv_jl,  # eq. 4.3
                wm - wl,  # eq. 4.5
            )

        def advance(x: State, v: float, d: float) -> State:
            i, wm, wl, th = x
            for _ in steps:
                k1 = deriv(i, wm, wl, th, v, d)
                k2 = deriv(
                    i + h2 * k1[0],
                    wm + h2 * k1[1],
                    wl + h2 * k1[2],
                    th + h2 * k1[3],
                    v,
                    d,
                )
                k3 = deriv(
                    i + h2 * k2[0],
                    wm + h2 * k2[1],
                    wl + h2 * k2[2],
                    th + h2 * k2[3],
                    v,
                    d,
                )
                k4 = deriv(
                    i + h * k3[0], wm + h * k3[1], wl + h * k3[2], th + h * k3[3], v, d
                )
                i += h6 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0])
                wm += h6 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1])
                wl += h6 * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2])
                th += h6 * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3])
            return (i, wm, wl, th)

        return advance

    def true_outputs(self, states: np.ndarray) -> dict[str, np.ndarray]:
        """Return the noise-free speed [rpm] and current [A] for rows of states."""
        return {"speed": states[:, 2] * RAD_S_TO_RPM, "current": states[:, 0].copy()}

    def controlled_output(self, state: State) -> float:
        """Return the noise-free load-shaft speed [rpm] of one state."""
        return state[2] * RAD_S_TO_RPM

    def default_controller(self) -> PIDController:
        """Return the default PI speed controller (output ±10 V).

        ``kp = 1.6e-3 V/rpm`` and ``ki = 0.04 V/(rpm·s)``: the integral time
        ``kp/ki = 40 ms`` cancels the mechanical time constant (≈ 43 ms), giving a
        closed-loop time constant of about 0.1 s (docs/plants.md).
        """
        return PIDController(kp=1.6e-3, ki=0.04, output_limits=self.input_limits)
