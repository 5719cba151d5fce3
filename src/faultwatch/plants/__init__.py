"""Plant simulators, fault injection and the thesis' experiment runs.

* :class:`DCMotor` — the electromechanical plant of thesis 4.1 (eq. 4.1-4.7);
* :class:`TankProcess` — the pump / vessel level process of thesis 4.2;
* :func:`simulate` — open or closed loop (:class:`PIDController`), measurement
  noise, 16-bit DAQ quantisation and any combination of faults;
* :mod:`faultwatch.plants.thesis` — the runs of the thesis' chapter 5.

Parameter choices are documented in ``docs/plants.md``.

May import: its own submodules (``faultwatch.plants._*`` and
:mod:`faultwatch.plants.thesis`) only.
"""

from __future__ import annotations

from ._base import Plant
from ._control import PIDController
from ._faults import (
    ActuatorDisconnection,
    ActuatorGain,
    ActuatorOffset,
    Fault,
    LoadDisturbance,
    SensorBias,
    SensorDisconnection,
    SensorDrift,
    SensorGain,
    SensorPulses,
)
from ._motor import DCMotor, DCMotorParams, friction_torque
from ._profiles import Profile, as_profile, breakpoints, constant, square_wave, step
from ._simulate import DAQ_BITS, DAQ_RANGE, SimulationResult, quantize, simulate
from ._tank import TankParams, TankProcess

__all__ = [
    "DAQ_BITS",
    "DAQ_RANGE",
    "ActuatorDisconnection",
    "ActuatorGain",
    "ActuatorOffset",
    "DCMotor",
    "DCMotorParams",
    "Fault",
    "LoadDisturbance",
    "PIDController",
    "Plant",
    "Profile",
    "SensorBias",
    "SensorDisconnection",
    "SensorDrift",
    "SensorGain",
    "SensorPulses",
    "SimulationResult",
    "TankParams",
    "TankProcess",
    "as_profile",
    "breakpoints",
    "constant",
    "friction_torque",
    "quantize",
    "simulate",
    "square_wave",
    "step",
]
