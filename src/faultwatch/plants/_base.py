"""The interface every simulated plant implements (internal).

May import: NumPy, :mod:`faultwatch.plants._control`.
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np

from ._control import PIDController

__all__ = ["Plant"]

State = tuple[float, ...]


class Plant(abc.ABC):
    """A simulated plant: continuous dynamics, sensors, actuator and DAQ scaling.

    Concrete plants are :class:`~faultwatch.plants.DCMotor` and
    :class:`~faultwatch.plants.TankProcess`. The attributes below are read by
    :func:`~faultwatch.plants.simulate`.

    Attributes
    ----------
    name : str
        Short identifier used in labels.
    input_name, input_unit : str
        The manipulated input (actuator) and its unit.
    input_limits : tuple of float
        Range of the input the DAQ / power stage can deliver.
    signals : tuple of str
        Measured signals, in data-column order.
    units : dict
        Engineering unit of each measured signal.
    sensor_gains : dict
        Sensor output [V] per engineering unit, for DAQ quantisation.
    controlled_signal : str
        The signal a closed loop controls.
    disturbance_name, disturbance_unit : str
        The process disturbance (load torque or extra outflow) and its unit.
    default_noise : dict
        Standard deviation of the measurement noise of each signal (engineering
        units) and of the process-disturbance noise (``disturbance_name``).
    state_names : tuple of str
        Names (with units) of the continuous states.
    default_substeps : int
        Integration steps per sample.
    params_type : type
        The dataclass of the plant's physical parameters (``params``).
    """

    name: str
    input_name: str
    input_unit: str
    input_limits: tuple[float, float]
    signals: tuple[str, ...]
    units: dict[str, str]
    sensor_gains: dict[str, float]
    controlled_signal: str
    disturbance_name: str
    disturbance_unit: str
    default_noise: dict[str, float]
    state_names: tuple[str, ...]
    default_substeps: int
    params_type: ClassVar[type]

    def __init__(self, params: Any = None) -> None:
        if params is None:
            params = self.params_type()
        if not isinstance(params, self.params_type):
            raise TypeError(
                f"params must be a {self.params_type.__name__}; got "
                f"{type(params).__name__}."
            )
        self.params = params
        self.sensor_gains = self._sensor_gains(params)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.params!r})"

    @abc.abstractmethod
    def _sensor_gains(self, params: Any) -> dict[str, float]:
        """Sensor output [V] per engineering unit of each signal, from ``params``."""

    @property
    def noise_channels(self) -> tuple[str, ...]:
        """Noise channels in the fixed order they are drawn from the generator."""
        return (*self.signals, self.disturbance_name)

    @abc.abstractmethod
    def rest_state(self) -> State:
        """Return the state at rest (motor stopped / vessel empty, pump stopped)."""

    @abc.abstractmethod
    def steady_state(self, u: float, disturbance: float = 0.0) -> State:
        """Return the equilibrium state for a constant input ``u``."""

    @abc.abstractmethod
    def steady_input(self, setpoint: float, disturbance: float = 0.0) -> float:
        """Return the constant input holding the controlled signal at ``setpoint``."""

    @abc.abstractmethod
    def make_advance(
        self, ts: float, substeps: int
    ) -> Callable[[State, float, float], State]:
        """Return ``advance(state, u, disturbance) -> state`` over one sample."""

    @abc.abstractmethod
    def true_outputs(self, states: np.ndarray) -> dict[str, np.ndarray]:
        """Return the noise-free sensed quantity of each signal (engineering units)."""

    @abc.abstractmethod
    def controlled_output(self, state: State) -> float:
        """Return the noise-free controlled signal for one state (scalar)."""

    @abc.abstractmethod
    def default_controller(self) -> PIDController:
        """Return the default closed-loop controller of this plant."""
