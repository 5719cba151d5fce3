"""Pump / vessel level process (thesis 4.2, Table 4.3).

May import: NumPy, :mod:`faultwatch.exceptions`, :mod:`faultwatch.plants._base`,
:mod:`faultwatch.plants._control`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np

from ..exceptions import DataError
from ._base import Plant, State
from ._control import PIDController

__all__ = ["TankParams", "TankProcess"]

# 1 L/min = 1000 cm^3 / 60 s.
_LPM_TO_CM3_S = 1000.0 / 60.0


@dataclass(frozen=True, slots=True, kw_only=True)
class TankParams:
    """Physical parameters of the pump / vessel process (docs/plants.md).

    Parameters
    ----------
    area : float
        Vessel cross-section [cm²]; 16 cm diameter.
    height : float
        Vessel height [cm]; ``area * height`` ≈ 5 L (Table 4.3).
    pump_max_flow : float
        Pump flow at ``pump_max_voltage`` [L/min] (Table 4.3: 6 L/min at 12 V).
    pump_max_voltage : float
        Pump supply for full flow [V].
    pump_deadband : float
        Voltage below which the pump delivers nothing [V]; above it the flow rises
        linearly to ``pump_max_flow``.
    pump_time_constant : float
        First-order lag of the pump flow [s].
    valve_coefficient : float
        Needle-valve outflow ``q = c sqrt(h)`` [L/min per sqrt(cm)].
    level_gain : float
        Level-sensor (LVDT) output [V/cm].
    flow_gain : float
        Flow-sensor output after frequency-to-voltage conversion [V per L/min].
    """

    area: float = math.pi * 8.0**2
    height: float = 25.0
    pump_max_flow: float = 6.0
    pump_max_voltage: float = 12.0
    pump_deadband: float = 1.0
    pump_time_constant: float = 0.5
    valve_coefficient: float = 3.0 / math.sqrt(5.0)
    level_gain: float = 0.4
    flow_gain: float = 1.0

    def __post_init__(self) -> None:
        for item in fields(self):
            value = getattr(self, item.name)
            if not (isinstance(value, int | float) and math.isfinite(value)):
                raise DataError(
                    f"TankParams.{item.name} must be finite; got {value!r}."
                )
            if item.name == "pump_deadband":
                if not 0 <= value < self.pump_max_voltage:
                    raise DataError(
                        "TankParams.pump_deadband must lie in [0, "
                        "pump_max_voltage); got "
                        f"{value}."
                    )
            elif value <= 0:
                raise DataError(f"TankParams.{item.name} must be > 0; got {value}.")


class TankProcess(Plant):
    """The process-control plant of thesis 4.2: pump, 5 L vessel, needle valve.

    States ``(h [cm], q_in [L/min])``::

        A dh/dt = q_in - c sqrt(h) - q_d          (mass balance)
        tau_p dq_in/dt = q_pump(V) - q_in         (pump lag)
        q_pump(V) = q_max (V - V_0) / (V_max - V_0) for V > V_0, else 0

    ``q_d`` is an extra outflow (the load disturbance), drawn only while the vessel
    holds liquid; the level is kept in ``[0, height]``. The pump voltage is the
    input (0-12 V). Measured signals:

    * ``level`` [cm]: the LVDT level sensor, ``level_gain`` V/cm;
    * ``flow`` [L/min]: the feed-line flow sensor, ``flow_gain`` V per L/min.

    Parameters
    ----------
    params : TankParams, optional
        Physical parameters; default ``TankParams()``.
    """

    name = "tank"
    input_name = "pump_voltage"
    input_unit = "V"
    input_limits = (0.0, 12.0)
    signals = ("level", "flow")
    units = {"level": "cm", "flow": "L/min"}  # noqa: RUF012
    controlled_signal = "level"
    disturbance_name = "outflow"
    disturbance_unit = "L/min"
    #: level 0.03 cm (0.012 V on the LVDT), flow 0.05 L/min, outflow turbulence
    #: 0.02 L/min.
    default_noise = {"level": 0.03, "flow": 0.05, "outflow": 0.02}  # noqa: RUF012
    state_names = ("level_cm", "pump_flow_l_min")
    default_substeps = 1

    params_type = TankParams

    def _sensor_gains(self, params: TankParams) -> dict[str, float]:
        return {"level": params.level_gain, "flow": params.flow_gain}

    def pump_flow(self, voltage: float) -> float:
        """Return the steady pump flow [L/min] at ``voltage`` [V]."""
        p = self.params
        return max(
            0.0,
            p.pump_max_flow
            * (voltage - p.pump_deadband)
            / (p.pump_max_voltage - p.pump_deadband),
        )

    def rest_state(self) -> State:
        """Return the empty vessel with the pump stopped."""
        return (0.0, 0.0)

    def steady_state(self, u: float, disturbance: float = 0.0) -> State:
        """Return the equilibrium ``(h, q_in)`` for pump voltage ``u`` [V].

        Parameters
        ----------
        u : float
            Pump voltage [V].
        disturbance : float
            Constant extra outflow [L/min].

        Returns
        -------
        tuple of float

        Raises
        ------
        DataError
            If the vessel would overflow (no equilibrium inside the vessel).
        """
        p = self.params
        flow = self.pump_flow(u)
        net = max(flow - disturbance, 0.0)
        level = (net / p.valve_coefficient) ** 2
        if level > p.height:
            raise DataError(
                f"at {u} V the pump delivers {flow:.3g} L/min and the vessel would "
                f"overflow (equilibrium level {level:.3g} cm > height {p.height} cm); "
                "use a lower pump voltage."
            )
        return (level, flow)

    def steady_input(self, setpoint: float, disturbance: float = 0.0) -> float:
        """Return the pump voltage [V] that holds the level at ``setpoint`` [cm]."""
        p = self.params
        if not 0 <= setpoint <= p.height:
            raise DataError(
                f"level set-point {setpoint} cm is outside the vessel [0, "
                f"{p.height}] cm."
            )
        flow = p.valve_coefficient * math.sqrt(setpoint) + disturbance
        return p.pump_deadband + flow / p.pump_max_flow * (
            p.pump_max_voltage - p.pump_deadband
        )

    def make_advance(
        self, ts: float, substeps: int
    ) -> Callable[[State, float, float], State]:
        """Return the fixed-step RK4 integrator over one sample of ``ts`` seconds."""
        p = self.params
        k_level = _LPM_TO_CM3_S / p.area  # cm/s per L/min
        c = p.valve_coefficient
        inv_tau = 1.0 / p.pump_time_constant
        top = p.height
        sqrt = math.sqrt
        h = ts / substeps
        h2, h6 = h / 2.0, h / 6.0
        steps = range(substeps)

        def deriv(
            level: float, q: float, target: float, d: float
        ) -> tuple[float, float]:
            if level > 0.0:
                out = c * sqrt(level) + d
            else:
                out = 0.0
            return (k_level * (q - out), (target - q) * inv_tau)

        def advance(x: State, v: float, d: float) -> State:
            level, q = x
            target = self.pump_flow(v)
            for _ in steps:
                k1 = deriv(level, q, target, d)
                k2 = deriv(level + h2 * k1[0], q + h2 * k1[1], target, d)
                k3 = deriv(level + h2 * k2[0], q + h2 * k2[1], target, d)
                k4 = deriv(level + h * k3[0], q + h * k3[1], target, d)
                level += h6 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0])
                q += h6 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1])
                level = min(max(level, 0.0), top)
            return (level, q)

        return advance

    def true_outputs(self, states: np.ndarray) -> dict[str, np.ndarray]:
        """Return the noise-free level [cm] and feed flow [L/min] for rows of states."""
        return {"level": states[:, 0].copy(), "flow": states[:, 1].copy()}

    def controlled_output(self, state: State) -> float:
        """Return the noise-free level [cm] of one state."""
        return state[0]

    def default_controller(self) -> PIDController:
        """Return the default PID level controller (output 0-12 V).

        ``kp = 10 V/cm``, ``ki = 1.5 V/(cm·s)``, ``kd = 3 V·s/cm`` with a 1 s
        derivative filter (docs/plants.md).
        """
        return PIDController(
            kp=10.0,
            ki=1.5,
            kd=3.0,
            derivative_filter=1.0,
            output_limits=self.input_limits,
        )
