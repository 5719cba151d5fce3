"""Plant simulators, fault injection and the thesis' experiment runs.

* :class:`DCMotor` — the electromechanical plant of thesis 4.1 (eq. 4.1-4.7);
* :class:`TankProcess` — the pump / vessel level process of thesis 4.2;
* :func:`simulate` — open or closed loop (:class:`PIDController`), white or
  coloured (AR(1)) measurement and process noise, DAQ quantisation (16 bits or
  another resolution), any sample time and any combination of faults;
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
from ._profiles import (
    Profile,
    as_profile,
    breakpoints,
    chirp,
    constant,
    square_wave,
    staircase,
    step,
)
from ._simulate import (
    DAQ_BITS,
    DAQ_RANGE,
    SimulationResult,
    ar1_noise,
    quantize,
    simulate,
)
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
    "ar1_noise",
    "as_profile",
    "breakpoints",
    "chirp",
    "constant",
    "friction_torque",
    "quantize",
    "simulate",
    "square_wave",
    "staircase",
    "step",
]
