"""Fault models: small frozen dataclasses injected by :func:`simulate`.

Every fault acts on the samples ``t_k`` with ``start <= t_k < end``. Sensor faults
change what the DAQ card reads (before quantisation); actuator faults change the
voltage that reaches the plant (after the controller, so ``u_cmd`` in the data is the
command as sent); load disturbances add a load torque (motor) or an extra outflow
(tank). Any combination may be injected; effects on one signal compose as
``reading = gain * (true + noise) + offset`` and a disconnection overrides all.

May import: NumPy, :mod:`faultwatch.exceptions`.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import InitVar, dataclass, fields
from typing import Any, ClassVar

import numpy as np

from ..exceptions import DataError

__all__ = [
    "ActuatorDisconnection",
    "ActuatorGain",
    "ActuatorOffset",
    "Fault",
    "LoadDisturbance",
    "SensorBias",
    "SensorDisconnection",
    "SensorDrift",
    "SensorGain",
    "SensorPulses",
]

# Relative tolerance on sample times when testing start <= t < end, so that a fault
# at 3.0 s starts at sample 600 although 600 * 0.005 is not exactly 3.0 in binary.
_TIME_TOL = 1e-9


def _real(value: object, name: str, kind: str) -> float:
    if isinstance(value, bool) or not isinstance(
        value, int | float | np.integer | np.floating
    ):
        raise TypeError(f"{kind}.{name} must be a real number; got {value!r}.")
    return float(value)


@dataclass(frozen=True, kw_only=True)
class _Effects:
    """Per-sample effect arrays built from a list of faults (internal)."""

    sensor_gain: dict[str, np.ndarray]
    sensor_offset: dict[str, np.ndarray]
    sensor_disconnected: dict[str, np.ndarray]
    actuator_gain: np.ndarray
    actuator_offset: np.ndarray
    disturbance: np.ndarray


class Fault:
    """Base class of all faults (use a concrete subclass)."""

    kind: ClassVar[str] = "fault"
    #: "sensor", "actuator" or "disturbance".
    target: ClassVar[str] = ""

    start: float
    end: float

    def intervals(self) -> list[tuple[float, float]]:
        """Return the ``(start, end)`` intervals in which the fault is active."""
        return [(self.start, self.end)]

    def active(self, t: np.ndarray) -> np.ndarray:
        """Return a boolean mask of the sample times at which the fault acts."""
        mask = np.zeros(t.shape, dtype=bool)
        for start, end in self.intervals():
            mask |= (t >= start - _TIME_TOL) & (t < end - _TIME_TOL)
        return mask

    def _params(self) -> dict[str, Any]:
        skip = {"start", "end", "signal", "pulses"}
        return {
            f.name: getattr(self, f.name) for f in fields(self) if f.name not in skip
        }  # type: ignore[arg-type]

    def to_label(self, *, signal: str, duration: float) -> dict[str, Any]:
        """Return the JSON-able label of this fault for a run of ``duration`` s."""
        label: dict[str, Any] = {
            "type": self.kind,
            "signal": signal,
            "start": float(self.start),
            "end": float(min(self.end, duration)),
            "intervals": [
                [float(a), float(min(b, duration))]
                for a, b in self.intervals()
                if a < duration
            ],
        }
        label.update({k: float(v) for k, v in self._params().items()})
        return label

    def _apply(self, t: np.ndarray, effects: _Effects) -> None:  # pragma: no cover
        raise NotImplementedError


@dataclass(frozen=True, kw_only=True)
class _IntervalFault(Fault):
    """A fault active from ``start`` to ``end`` (or for ``duration`` seconds)."""

    start: float
    end: float = math.inf
    duration: InitVar[float | None] = None

    def __post_init__(self, duration: float | None) -> None:
        name = type(self).__name__
        start = _real(self.start, "start", name)
        end = _real(self.end, "end", name)
        if duration is not None:
            length = _real(duration, "duration", name)
            if not math.isfinite(length) or length <= 0:
                raise DataError(
                    f"{name}: duration must be a finite number > 0 s; got {length}."
                )
            if math.isfinite(end):
                raise DataError(
                    f"{name}: give either end or duration, not both (got end={end}, "
                    f"duration={length})."
                )
            end = start + length
        if not math.isfinite(start) or start < 0:
            raise DataError(f"{name}: start must be a finite time >= 0 s; got {start}.")
        if not end > start or math.isnan(end):
            raise DataError(
                f"{name}: end must be later than start; got start={start}, end={end}."
            )
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "end", end)
        self._validate()

    #: Parameters that must be finite real numbers (stored as float).
    _finite_fields: ClassVar[tuple[str, ...]] = ()

    def _validate(self) -> None:
        for name in self._finite_fields:
            value = _real(getattr(self, name), name, type(self).__name__)
            _check_finite(self, name, value)
            object.__setattr__(self, name, value)


def _check_signal(fault: object, signal: object) -> None:
    if not isinstance(signal, str):
        raise TypeError(
            f"{type(fault).__name__}.signal must be a signal name (str); got "
            f"{signal!r}."
        )


def _check_finite(fault: object, name: str, value: float) -> None:
    if not math.isfinite(value):
        raise DataError(f"{type(fault).__name__}.{name} must be finite; got {value}.")


# --------------------------------------------------------------------------- actuator
@dataclass(frozen=True, kw_only=True)
class ActuatorDisconnection(_IntervalFault):
    """The actuator cable is disconnected: the plant input is 0 V.

    Parameters
    ----------
    start : float
        Start time [s].
    end : float, optional
        End time [s] (reconnection); default: never.
    duration : float, optional
        Alternative to ``end``: ``end = start + duration``.
    """

    kind: ClassVar[str] = "actuator_disconnection"
    target: ClassVar[str] = "actuator"

    def _apply(self, t: np.ndarray, effects: _Effects) -> None:
        mask = self.active(t)
        effects.actuator_gain[mask] = 0.0
        effects.actuator_offset[mask] = 0.0


@dataclass(frozen=True, kw_only=True)
class ActuatorOffset(_IntervalFault):
    """An additive offset on the plant input (a pulse when ``end`` is finite).

    Parameters
    ----------
    offset : float
        Added input [V].
    start, end, duration : float
        Active interval [s], see :class:`ActuatorDisconnection`.
    """

    kind: ClassVar[str] = "actuator_offset"
    target: ClassVar[str] = "actuator"
    offset: float

    _finite_fields: ClassVar[tuple[str, ...]] = ("offset",)

    def _apply(self, t: np.ndarray, effects: _Effects) -> None:
        effects.actuator_offset[self.active(t)] += self.offset


@dataclass(frozen=True, kw_only=True)
class ActuatorGain(_IntervalFault):
    """A partial loss of actuator effectiveness: the input is multiplied by ``gain``.

    Parameters
    ----------
    gain : float
        Remaining effectiveness, in [0, 1] (0 is a full loss).
    start, end, duration : float
        Active interval [s], see :class:`ActuatorDisconnection`.
    """

    kind: ClassVar[str] = "actuator_gain"
    target: ClassVar[str] = "actuator"
    gain: float

    def _validate(self) -> None:
        value = _real(self.gain, "gain", type(self).__name__)
        if not 0.0 <= value <= 1.0:
            raise DataError(
                f"ActuatorGain.gain is the remaining effectiveness and must lie in "
                f"[0, 1]; got {value}. Use ActuatorOffset for an added input."
            )
        object.__setattr__(self, "gain", value)

    def _apply(self, t: np.ndarray, effects: _Effects) -> None:
        mask = self.active(t)
        effects.actuator_gain[mask] *= self.gain


# --------------------------------------------------------------------------- sensors
@dataclass(frozen=True, kw_only=True)
class _SensorFault(_IntervalFault):
    signal: str
    target: ClassVar[str] = "sensor"

    def __post_init__(self, duration: float | None) -> None:
        _check_signal(self, self.signal)
        super().__post_init__(duration)


@dataclass(frozen=True, kw_only=True)
class SensorDisconnection(_SensorFault):
    """The sensor cable is disconnected: the reading is 0 (engineering units).

    Parameters
    ----------
    signal : str
        Measured signal, e.g. ``"speed"`` or ``"level"``.
    start, end, duration : float
        Active interval [s], see :class:`ActuatorDisconnection`.
    """

    kind: ClassVar[str] = "sensor_disconnection"

    def _apply(self, t: np.ndarray, effects: _Effects) -> None:
        effects.sensor_disconnected[self.signal][self.active(t)] = True


@dataclass(frozen=True, kw_only=True)
class SensorBias(_SensorFault):
    """An abrupt additive bias on a sensor reading.

    Parameters
    ----------
    signal : str
        Measured signal.
    bias : float
        Added value, in the signal's engineering units.
    start, end, duration : float
        Active interval [s].
    """

    kind: ClassVar[str] = "sensor_bias"
    bias: float

    _finite_fields: ClassVar[tuple[str, ...]] = ("bias",)

    def _apply(self, t: np.ndarray, effects: _Effects) -> None:
        effects.sensor_offset[self.signal][self.active(t)] += self.bias


@dataclass(frozen=True, kw_only=True)
class SensorDrift(_SensorFault):
    """An incipient fault: an additive ramp ``slope * (t - start)`` on a reading.

    Parameters
    ----------
    signal : str
        Measured signal.
    slope : float
        Ramp rate, in engineering units per second.
    start, end, duration : float
        Active interval [s]; after ``end`` the drift is gone.
    """

    kind: ClassVar[str] = "sensor_drift"
    slope: float

    _finite_fields: ClassVar[tuple[str, ...]] = ("slope",)

    def _apply(self, t: np.ndarray, effects: _Effects) -> None:
        mask = self.active(t)
        effects.sensor_offset[self.signal][mask] += self.slope * (t[mask] - self.start)


@dataclass(frozen=True, kw_only=True)
class SensorGain(_SensorFault):
    """A multiplicative sensor fault: the reading is ``gain`` times the normal one.

    Parameters
    ----------
    signal : str
        Measured signal.
    gain : float
        Factor, ``>= 0`` (1 is fault free).
    start, end, duration : float
        Active interval [s].
    """

    kind: ClassVar[str] = "sensor_gain"
    gain: float

    def _validate(self) -> None:
        value = _real(self.gain, "gain", type(self).__name__)
        if not (math.isfinite(value) and value >= 0):
            raise DataError(f"SensorGain.gain must be finite and >= 0; got {value}.")
        object.__setattr__(self, "gain", value)

    def _apply(self, t: np.ndarray, effects: _Effects) -> None:
        mask = self.active(t)
        effects.sensor_gain[self.signal][mask] *= self.gain


@dataclass(frozen=True, kw_only=True)
class SensorPulses(Fault):
    """An intermittent fault: additive rectangular pulses on a sensor reading.

    Parameters
    ----------
    signal : str
        Measured signal.
    pulses : sequence of (start, duration, amplitude)
        Each pulse adds ``amplitude`` (engineering units) for ``duration`` seconds
        from ``start``. Pulses must not overlap.
    """

    kind: ClassVar[str] = "sensor_pulses"
    target: ClassVar[str] = "sensor"
    signal: str
    pulses: tuple[tuple[float, float, float], ...]

    def __post_init__(self) -> None:
        _check_signal(self, self.signal)
        try:
            table = [tuple(float(v) for v in row) for row in self.pulses]
        except (TypeError, ValueError):
            raise TypeError(
                "SensorPulses.pulses must be a sequence of (start, duration, "
                "amplitude) "
                f"triples; got {self.pulses!r}."
            ) from None
        if not table or any(len(row) != 3 for row in table):
            raise DataError(
                "SensorPulses.pulses must hold at least one (start, duration, "
                f"amplitude) triple; got {self.pulses!r}."
            )
        table.sort()
        for start, length, amplitude in table:
            if not (math.isfinite(start) and start >= 0):
                raise DataError(f"SensorPulses: pulse start must be >= 0; got {start}.")
            if not (math.isfinite(length) and length > 0):
                raise DataError(
                    f"SensorPulses: pulse duration must be > 0; got {length}."
                )
            if not math.isfinite(amplitude):
                raise DataError(
                    f"SensorPulses: amplitude must be finite; got {amplitude}."
                )
        for (s0, d0, _), (s1, _, _) in itertools.pairwise(table):
            if s1 < s0 + d0 - _TIME_TOL:
                raise DataError(
                    f"SensorPulses: pulses at {s0} s and {s1} s overlap; give "
                    "non-overlapping pulses (or use two faults)."
                )
        object.__setattr__(self, "pulses", tuple(table))  # type: ignore[arg-type]

    @property
    def start(self) -> float:  # type: ignore[override]
        """Start of the first pulse [s]."""
        return self.pulses[0][0]

    @property
    def end(self) -> float:  # type: ignore[override]
        """End of the last pulse [s]."""
        return max(s + d for s, d, _ in self.pulses)

    def intervals(self) -> list[tuple[float, float]]:
        """Return the ``(start, end)`` interval of each pulse."""
        return [(s, s + d) for s, d, _ in self.pulses]

    def to_label(self, *, signal: str, duration: float) -> dict[str, Any]:
        """Return the JSON-able label, with the pulse table."""
        label = super().to_label(signal=signal, duration=duration)
        label["pulses"] = [[s, d, a] for s, d, a in self.pulses]
        return label

    def _apply(self, t: np.ndarray, effects: _Effects) -> None:
        offset = effects.sensor_offset[self.signal]
        for start, length, amplitude in self.pulses:
            mask = (t >= start - _TIME_TOL) & (t < start + length - _TIME_TOL)
            offset[mask] += amplitude


# --------------------------------------------------------------------------- load
@dataclass(frozen=True, kw_only=True)
class LoadDisturbance(_IntervalFault):
    """A process disturbance: extra load torque (motor) or extra outflow (tank).

    Parameters
    ----------
    amount : float
        Added load torque [N·m] on the load shaft (DC motor), or added outflow
        [L/min] from the vessel (tank).
    start, end, duration : float
        Active interval [s].
    """

    kind: ClassVar[str] = "load_disturbance"
    target: ClassVar[str] = "disturbance"
    amount: float

    _finite_fields: ClassVar[tuple[str, ...]] = ("amount",)

    def _apply(self, t: np.ndarray, effects: _Effects) -> None:
        effects.disturbance[self.active(t)] += self.amount


def build_effects(
    faults: tuple[Fault, ...], t: np.ndarray, signals: tuple[str, ...]
) -> _Effects:
    """Turn faults into per-sample effect arrays (internal)."""
    n = t.shape[0]
    effects = _Effects(
        sensor_gain={s: np.ones(n) for s in signals},
        sensor_offset={s: np.zeros(n) for s in signals},
        sensor_disconnected={s: np.zeros(n, dtype=bool) for s in signals},
        actuator_gain=np.ones(n),
        actuator_offset=np.zeros(n),
        disturbance=np.zeros(n),
    )
    # Gains first, so that a gain fault does not scale an offset of another fault
    # that happens to be listed earlier: reading = gain * (x + noise) + offsets.
    order = sorted(
        faults, key=lambda f: 0 if isinstance(f, SensorGain | ActuatorGain) else 1
    )
    for fault in order:
        fault._apply(t, effects)
    # A disconnected actuator passes nothing, whatever else is injected.
    for fault in faults:
        if isinstance(fault, ActuatorDisconnection):
            mask = fault.active(t)
            effects.actuator_gain[mask] = 0.0
            effects.actuator_offset[mask] = 0.0
    return effects
