"""Run a plant in open or closed loop with noise, DAQ quantisation and faults.

Besides the thesis' setting (white noise, a 16-bit card, Ts = 5 ms) the simulator
takes a card of another resolution (``daq_bits``), coloured (first-order
autoregressive) noise on any channel (``noise_correlation``) and any sample time.

May import: NumPy, pandas, :mod:`faultwatch.exceptions`,
:mod:`faultwatch.plants._base`, :mod:`faultwatch.plants._control`,
:mod:`faultwatch.plants._faults`, :mod:`faultwatch.plants._profiles`.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd

from ..exceptions import DataError
from ._base import Plant, State
from ._control import PIDController
from ._faults import Fault, build_effects
from ._profiles import Profile, as_profile

__all__ = [
    "DAQ_BITS",
    "DAQ_RANGE",
    "SimulationResult",
    "ar1_noise",
    "quantize",
    "simulate",
]

#: The NI PCI-6229 analogue input: 16 bits over ±10 V (thesis Table 4.4).
DAQ_BITS = 16
DAQ_RANGE = (-10.0, 10.0)
_LSB = (DAQ_RANGE[1] - DAQ_RANGE[0]) / 2**DAQ_BITS  # 20 V / 65536, exact in binary
_MAX_CODE = 2**DAQ_BITS - 1


def _check_bits(bits: object) -> int:
    if isinstance(bits, bool) or not isinstance(bits, int | np.integer):
        raise TypeError(f"daq_bits must be an integer; got {bits!r}.")
    if not 2 <= int(bits) <= 24:
        raise DataError(f"daq_bits must lie in [2, 24]; got {bits}.")
    return int(bits)


def _grid(bits: int) -> tuple[float, int]:
    """The LSB [V] and the largest code of a ``bits``-bit card over ±10 V."""
    if bits == DAQ_BITS:
        return _LSB, _MAX_CODE
    return (DAQ_RANGE[1] - DAQ_RANGE[0]) / 2**bits, 2**bits - 1


def quantize(volts: np.ndarray, bits: int = DAQ_BITS) -> np.ndarray:
    """Return DAQ readings of ``volts``: clipped to ±10 V, ``bits``-bit quantised.

    Parameters
    ----------
    volts : ndarray
        Sensor voltages [V].
    bits : int
        Resolution of the card; 16 (the thesis' card) by default.

    Returns
    -------
    ndarray
        ``LSB * code - 10`` with ``code = clip(round((v + 10) / LSB), 0,
        2**bits - 1)`` and ``LSB = 20 / 2**bits`` V (20/65536 V at 16 bits); 0 V
        reads exactly 0.
    """
    lsb, max_code = _grid(_check_bits(bits))
    codes = np.clip(
        np.round((np.asarray(volts, dtype=np.float64) - DAQ_RANGE[0]) / lsb),
        0,
        max_code,
    )
    return codes * lsb + DAQ_RANGE[0]


def _quantize_scalar(
    volts: float, lsb: float = _LSB, max_code: int = _MAX_CODE
) -> float:
    code = round((volts - DAQ_RANGE[0]) / lsb)
    code = min(max(code, 0), max_code)
    return code * lsb + DAQ_RANGE[0]


def ar1_noise(normals: np.ndarray, correlation: float) -> np.ndarray:
    """Filter unit white noise into first-order autoregressive (AR(1)) noise.

    ``x_0 = e_0``, ``x_k = a x_{k-1} + sqrt(1 - a^2) e_k``: the output keeps unit
    variance (it starts stationary) and its lag-``j`` autocorrelation is ``a**j``.
    A correlation time ``tau`` [s] at sample time ``ts`` is ``a = exp(-ts / tau)``.

    Parameters
    ----------
    normals : ndarray of shape (n,)
        Standard-normal draws ``e_k``.
    correlation : float
        The lag-one autocorrelation ``a``, in (-1, 1); 0 returns ``normals``.

    Returns
    -------
    ndarray of shape (n,)
    """
    a = float(correlation)
    if a == 0.0:
        return np.asarray(normals, dtype=np.float64)
    gain = math.sqrt(1.0 - a * a)
    draws = np.asarray(normals, dtype=np.float64).tolist()
    out = [0.0] * len(draws)
    if draws:
        x = out[0] = draws[0]
        for k in range(1, len(draws)):
            x = a * x + gain * draws[k]
            out[k] = x
    return np.asarray(out, dtype=np.float64)


@dataclass(frozen=True)
class _RunSpec:
    plant: Plant
    n_samples: int
    ts: float
    closed_loop: bool
    profile: Profile
    controller: PIDController | None
    faults: tuple[Fault, ...]
    noise_std: dict[str, float]
    standard_normals: np.ndarray
    quantize: bool
    initial: str | tuple[float, ...]
    substeps: int
    seed: int | None
    daq_bits: int = DAQ_BITS
    noise_correlation: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class SimulationResult:
    """The outcome of :func:`simulate`.

    Attributes
    ----------
    data : pandas.DataFrame
        What the DAQ card records: ``time`` [s], the measured signals in
        engineering units (DC motor: ``speed`` [rpm], ``current`` [A]; tank:
        ``level`` [cm], ``flow`` [L/min]), ``setpoint`` (closed loop only, in the
        controlled signal's unit) and ``u_cmd`` [V], the input as commanded (the
        controller output or the open-loop input, before any actuator fault).
    labels : dict
        JSON-able description of the run: ``faults`` (list of dicts with ``type``,
        ``signal``, ``start``, ``end``, ``intervals`` and the fault's parameters),
        ``operating_changes`` (times [s] at which the set-point or open-loop input
        changes), and the settings (plant, mode, ts, noise, seed, ...).
    truth : pandas.DataFrame
        Noise-free quantities: ``time``, the true value of each signal (what a
        perfect, fault-free sensor would read), ``u_applied`` [V] (after actuator
        faults), the actual disturbance and the plant states.
    plant : Plant
        The simulated plant.
    """

    data: pd.DataFrame
    labels: dict[str, Any]
    truth: pd.DataFrame
    plant: Plant
    _spec: _RunSpec = field(repr=False, compare=False)

    def fault_free(self) -> SimulationResult:
        """Return the same run without its faults, with the same noise realisation."""
        return _run(dataclasses.replace(self._spec, faults=()))

    def with_faults(self, faults: Sequence[Fault]) -> SimulationResult:
        """Return the same run (same noise realisation) with other ``faults``."""
        checked = _check_faults(
            self._spec.plant, faults, self._spec.n_samples * self._spec.ts
        )
        return _run(dataclasses.replace(self._spec, faults=checked))

    def write(
        self, csv_path: str | Path, labels_path: str | Path | None = None
    ) -> tuple[Path, Path]:
        """Write ``data`` as CSV and ``labels`` as JSON.

        Parameters
        ----------
        csv_path : str or Path
            Where to write the data (no index column).
        labels_path : str or Path, optional
            Where to write the labels; default ``<csv stem>.labels.json`` next to
            the CSV.

        Returns
        -------
        (Path, Path)
            The two paths written.
        """
        csv_file = Path(csv_path)
        label_file = (
            Path(labels_path)
            if labels_path is not None
            else csv_file.with_name(csv_file.stem + ".labels.json")
        )
        self.data.to_csv(csv_file, index=False)
        label_file.write_text(
            json.dumps(self.labels, indent=2) + "\n", encoding="utf-8"
        )
        return csv_file, label_file


# ---------------------------------------------------------------------------- checks
def _check_faults(plant: Plant, faults: object, duration: float) -> tuple[Fault, ...]:
    if isinstance(faults, Fault):
        faults = (faults,)
    try:
        items = tuple(faults)  # type: ignore[arg-type]
    except TypeError:
        raise TypeError(
            f"faults must be a sequence of Fault objects; got {faults!r}."
        ) from None
    for fault in items:
        if not isinstance(fault, Fault):
            raise TypeError(
                f"faults must hold Fault objects (e.g. SensorBias(...)); got {fault!r}."
            )
        if fault.target == "sensor":
            signal = fault.signal  # type: ignore[attr-defined]
            if signal not in plant.signals:
                raise DataError(
                    f"{type(fault).__name__} targets signal {signal!r}, which the "
                    f"{plant.name} plant does not measure; choose one of "
                    f"{list(plant.signals)}."
                )
        if fault.start >= duration:
            raise DataError(
                f"{type(fault).__name__} starts at {fault.start} s, at or after the "
                "end "
                f"of the {duration:g} s run; start it earlier or simulate longer."
            )
    return items


def _noise_std(plant: Plant, noise: object) -> dict[str, float]:
    channels = plant.noise_channels
    if isinstance(noise, str):
        if noise == "default":
            return {c: float(plant.default_noise[c]) for c in channels}
        if noise == "none":
            return dict.fromkeys(channels, 0.0)
        raise DataError(
            "noise must be 'default', 'none' or a mapping of standard deviations; "
            f"got {noise!r}."
        )
    if not isinstance(noise, Mapping):
        raise TypeError(
            f"noise must be 'default', 'none' or a mapping {{channel: std}}; got "
            f"{noise!r}."
        )
    unknown = sorted(set(noise) - set(channels))
    if unknown:
        raise DataError(
            f"unknown noise channel(s) {unknown} for the {plant.name} plant; valid "
            f"channels are {list(channels)}."
        )
    std = {c: float(plant.default_noise[c]) for c in channels}
    for key, value in noise.items():
        number = float(value)
        if not (math.isfinite(number) and number >= 0):
            raise DataError(f"noise[{key!r}] must be a finite std >= 0; got {value!r}.")
        std[key] = number
    return std


def _noise_correlation(plant: Plant, correlation: object) -> dict[str, float]:
    if correlation is None:
        return {}
    if not isinstance(correlation, Mapping):
        raise TypeError(
            "noise_correlation must be a mapping {channel: lag-one autocorrelation}; "
            f"got {correlation!r}."
        )
    unknown = sorted(set(correlation) - set(plant.noise_channels))
    if unknown:
        raise DataError(
            f"unknown noise channel(s) {unknown} for the {plant.name} plant; valid "
            f"channels are {list(plant.noise_channels)}."
        )
    out: dict[str, float] = {}
    for key in plant.noise_channels:
        if key not in correlation:
            continue
        value = correlation[key]
        number = float(value)
        if not (math.isfinite(number) and -1.0 < number < 1.0):
            raise DataError(
                f"noise_correlation[{key!r}] must lie in (-1, 1); got {value!r}."
            )
        if number != 0.0:
            out[key] = number
    return out


def _rng(rng: object) -> tuple[np.random.Generator, int | None]:
    if isinstance(rng, np.random.Generator):
        return rng, None
    if rng is None:
        return np.random.default_rng(), None
    if isinstance(rng, bool) or not isinstance(rng, int | np.integer):
        raise TypeError(
            f"rng must be a numpy Generator, an int seed or None; got {rng!r}."
        )
    return np.random.default_rng(int(rng)), int(rng)


def simulate(
    plant: Plant,
    duration: float,
    *,
    u: object = None,
    setpoint: object = None,
    controller: PIDController | None = None,
    faults: Sequence[Fault] = (),
    noise: Mapping[str, float] | Literal["default", "none"] = "default",
    quantize: bool = True,
    initial: Literal["rest", "steady"] | Sequence[float] = "rest",
    rng: np.random.Generator | int | None = None,
    ts: float = 0.005,
    substeps: int | None = None,
    daq_bits: int = DAQ_BITS,
    noise_correlation: Mapping[str, float] | None = None,
) -> SimulationResult:
    """Simulate ``plant`` for ``duration`` seconds, sampled every ``ts`` seconds.

    Give exactly one of ``u`` (open loop) and ``setpoint`` (closed loop). Each
    sample ``k`` (``t_k = k ts``): the sensors are read (true value + noise, sensor
    faults, ``daq_bits``-bit ±10 V quantisation of the sensor voltage, conversion
    back to engineering units); the controller (closed loop) computes the command
    from the reading; the command, after actuator faults, is held over
    ``[t_k, t_{k+1})`` while the plant is integrated with fixed-step RK4.

    Parameters
    ----------
    plant : Plant
        A :class:`DCMotor` or :class:`TankProcess`.
    duration : float
        Run length [s]; ``round(duration / ts)`` samples are recorded.
    u : float, Profile, callable or array-like of (time, value), optional
        Open-loop input [V] (see :func:`as_profile`); must stay within
        ``plant.input_limits``.
    setpoint : float, Profile, callable or array-like of (time, value), optional
        Closed-loop set-point of ``plant.controlled_signal`` in its engineering unit
        (motor speed [rpm], tank level [cm]).
    controller : PIDController, optional
        Closed-loop controller; default ``plant.default_controller()``.
    faults : sequence of Fault
        Faults to inject, any combination.
    noise : {"default", "none"} or mapping
        Standard deviations of the Gaussian measurement noise of each signal
        (engineering units) and of the process-disturbance noise (channel
        ``plant.disturbance_name``, held per sample). A mapping overrides the
        plant's defaults (``plant.default_noise``) for the channels it names.
    quantize : bool
        Apply the DAQ card's ±10 V quantisation (and clipping).
    initial : {"rest", "steady"} or sequence of float
        Initial state: at rest (motor stopped / vessel empty), at the equilibrium
        for the first input or set-point (the controller's integrator is loaded so
        the start is bumpless), or explicit values of ``plant.state_names``.
    rng : numpy.random.Generator, int or None
        Source of the noise. All noise is drawn at the start, as one
        ``(n_samples, n_channels)`` standard-normal array, before and independent
        of the faults, so a run and its fault-free twin share the noise exactly.
    ts : float
        Sample time [s]; 5 ms as in the thesis. Profiles, faults and the
        controller are in seconds, so any sample time works.
    substeps : int, optional
        RK4 steps per sample; default ``plant.default_substeps`` (10 for the
        motor, 1 for the tank). Keep ``ts / substeps`` near 0.5 ms for the motor
        (its electrical time constant is 0.7 ms) when changing ``ts``.
    daq_bits : int
        Resolution of the card over ±10 V: 16 bits as in the thesis (LSB 0.3 mV);
        12 bits gives an LSB of 4.9 mV (1.4 rpm, 4.9 mA, 0.012 cm, 4.9 mL/min).
    noise_correlation : mapping, optional
        Lag-one autocorrelation per sample, in (-1, 1), of the noise of the
        channels it names (measurement signals or ``plant.disturbance_name``):
        each channel's standard normals are filtered into AR(1) noise of the same
        standard deviation (:func:`ar1_noise`). On the disturbance channel this
        is a load that wanders (motor load torque, tank outflow/inflow) instead of
        a ripple held per sample. Default: white noise on every channel.

    Returns
    -------
    SimulationResult
        ``data``, ``labels``, ``truth``; ``fault_free()`` gives the twin.

    Raises
    ------
    DataError
        For an input outside the actuator range, a fault on a signal the plant does
        not measure or starting after the run, an unreachable set-point with
        ``initial="steady"``, or bad noise settings.
    TypeError
        For arguments of the wrong type.

    Notes
    -----
    Deterministic for a given integer seed. The fault-free twin of a run is
    ``result.fault_free()`` (or the same call with ``faults=()`` and the same
    seed). Integration is a per-sample loop over plain Python floats: the plant
    is nonlinear and, in closed loop, each sample depends on the previous reading.

    References
    ----------
    Thesis eq. 4.1-4.7 (motor), section 4.2 (tank), Table 4.4 (DAQ card).
    """
    if not isinstance(plant, Plant):
        raise TypeError(
            f"plant must be a DCMotor or TankProcess; got {type(plant).__name__}."
        )
    for name, value in (("duration", duration), ("ts", ts)):
        if isinstance(value, bool) or not isinstance(
            value, int | float | np.integer | np.floating
        ):
            raise TypeError(f"{name} must be a number of seconds; got {value!r}.")
        if not (math.isfinite(value) and value > 0):
            raise DataError(
                f"{name} must be a finite number of seconds > 0; got {value}."
            )
    n_samples = round(float(duration) / float(ts))
    if n_samples < 2:
        raise DataError(
            f"duration {duration} s at ts = {ts} s gives {n_samples} sample(s); at "
            "least 2 "
            "are needed."
        )
    if (u is None) == (setpoint is None):
        raise DataError(
            "give exactly one of u (open-loop input) and setpoint (closed loop); got "
            + ("neither." if u is None else "both.")
        )
    closed_loop = setpoint is not None
    if controller is not None and not closed_loop:
        raise DataError("a controller needs a setpoint; for open loop pass u only.")
    if closed_loop:
        if controller is None:
            controller = plant.default_controller()
        elif not isinstance(controller, PIDController):
            raise TypeError(
                f"controller must be a PIDController; got {type(controller).__name__}."
            )
        lower, upper = controller.output_limits
        low_limit, high_limit = plant.input_limits
        if lower < low_limit - 1e-12 or upper > high_limit + 1e-12:
            raise DataError(
                f"the controller's output_limits ({lower}, {upper}) exceed the "
                f"{plant.name} actuator range [{low_limit}, {high_limit}] "
                f"{plant.input_unit}; set output_limits inside it."
            )
    profile = as_profile(
        setpoint if closed_loop else u, name="setpoint" if closed_loop else "u"
    )
    if substeps is None:
        substeps = plant.default_substeps
    if (
        isinstance(substeps, bool)
        or not isinstance(substeps, int | np.integer)
        or substeps < 1
    ):
        raise DataError(f"substeps must be an integer >= 1; got {substeps!r}.")
    if isinstance(initial, str):
        if initial not in ("rest", "steady"):
            raise DataError(
                f"initial must be 'rest', 'steady' or a state vector; got {initial!r}."
            )
        initial_spec: str | tuple[float, ...] = initial
    else:
        values = np.asarray(initial, dtype=np.float64).ravel()
        if values.shape != (len(plant.state_names),) or not np.isfinite(values).all():
            raise DataError(
                f"an explicit initial state must hold {len(plant.state_names)} finite "
                f"values {list(plant.state_names)}; got {initial!r}."
            )
        initial_spec = tuple(float(v) for v in values)
    checked = _check_faults(plant, faults, n_samples * float(ts))
    std = _noise_std(plant, noise)
    bits = _check_bits(daq_bits)
    correlation = _noise_correlation(plant, noise_correlation)
    generator, seed = _rng(rng)
    normals = generator.standard_normal((n_samples, len(plant.noise_channels)))
    spec = _RunSpec(
        plant=plant,
        n_samples=n_samples,
        ts=float(ts),
        closed_loop=closed_loop,
        profile=profile,
        controller=controller,
        faults=checked,
        noise_std=std,
        standard_normals=normals,
        quantize=bool(quantize),
        initial=initial_spec,
        substeps=int(substeps),
        seed=seed,
        daq_bits=bits,
        noise_correlation=correlation,
    )
    return _run(spec)


def _operating_changes(
    values: np.ndarray, t: np.ndarray, from_rest: bool
) -> list[float]:
    changed = np.flatnonzero(np.diff(values) != 0) + 1
    starts = changed[~np.isin(changed - 1, changed)]
    times = [float(t[k]) for k in starts]
    if from_rest and values[0] != 0:
        times.insert(0, 0.0)
    return times


def _run(spec: _RunSpec) -> SimulationResult:
    plant, n, ts = spec.plant, spec.n_samples, spec.ts
    t = np.arange(n) * ts
    profile_values = spec.profile(t)
    if not spec.closed_loop:
        lower, upper = plant.input_limits
        bad = (profile_values < lower - 1e-9) | (profile_values > upper + 1e-9)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise DataError(
                f"the open-loop input is {profile_values[k]} {plant.input_unit} at t = "
                f"{t[k]:g} s, outside the actuator range [{lower}, {upper}] "
                f"{plant.input_unit}; keep it inside (the DAQ cannot deliver more)."
            )
    effects = build_effects(spec.faults, t, plant.signals)
    normals = spec.standard_normals
    if spec.noise_correlation:
        normals = normals.copy()
        for j, channel in enumerate(plant.noise_channels):
            if channel in spec.noise_correlation:
                normals[:, j] = ar1_noise(
                    normals[:, j], spec.noise_correlation[channel]
                )
    noise = normals * np.array([spec.noise_std[c] for c in plant.noise_channels])
    lsb, max_code = _grid(spec.daq_bits)
    disturbance = effects.disturbance + noise[:, -1]

    # ----------------------------------------------------------- initial state
    u_start = 0.0
    if isinstance(spec.initial, tuple):
        x0: State = spec.initial
    elif spec.initial == "rest":
        x0 = plant.rest_state()
    elif spec.closed_loop:
        u_start = plant.steady_input(
            float(profile_values[0]), float(effects.disturbance[0])
        )
        lower, upper = spec.controller.output_limits  # type: ignore[union-attr]
        if not lower <= u_start <= upper:
            raise DataError(
                f"the set-point {profile_values[0]} "
                f"{plant.units[plant.controlled_signal]} "
                f"needs a steady input of {u_start:.4g} {plant.input_unit}, outside "
                "the "
                f"controller's output limits [{lower}, {upper}]; choose a reachable "
                "set-point."
            )
        x0 = plant.steady_state(u_start, float(effects.disturbance[0]))
    else:
        x0 = plant.steady_state(float(profile_values[0]), float(effects.disturbance[0]))

    # ----------------------------------------------------------- time loop
    advance = plant.make_advance(ts, spec.substeps)
    gain_a = effects.actuator_gain.tolist()
    offset_a = effects.actuator_offset.tolist()
    dist = disturbance.tolist()
    commands = profile_values.tolist()
    rows: list[State] = []
    applied = [0.0] * n
    x = x0
    feedback: list[float] | None = None
    if spec.closed_loop:
        signal = plant.controlled_signal
        index = plant.signals.index(signal)
        gain_s = effects.sensor_gain[signal].tolist()
        offset_s = effects.sensor_offset[signal].tolist()
        cut = effects.sensor_disconnected[signal].tolist()
        noise_s = noise[:, index].tolist()
        volts = plant.sensor_gains[signal]
        quantized = spec.quantize
        step = spec.controller.make_step(ts, initial_output=u_start)  # type: ignore[union-attr]
        read = plant.controlled_output
        setpoints = commands
        commands = [0.0] * n
        feedback = [0.0] * n
        for k in range(n):
            rows.append(x)
            y = 0.0 if cut[k] else gain_s[k] * (read(x) + noise_s[k]) + offset_s[k]
            if quantized:
                y = _quantize_scalar(y * volts, lsb, max_code) / volts
            feedback[k] = y
            command = step(setpoints[k], y)
            commands[k] = command
            applied[k] = gain_a[k] * command + offset_a[k]
            x = advance(x, applied[k], dist[k])
    else:
        for k in range(n):
            rows.append(x)
            applied[k] = gain_a[k] * commands[k] + offset_a[k]
            x = advance(x, applied[k], dist[k])
    states = np.array(rows, dtype=np.float64)
    if not np.isfinite(states).all():  # pragma: no cover - guards a numerical blow-up
        raise DataError(
            "the simulation diverged (non-finite state); increase substeps or check "
            "the "
            "plant parameters."
        )

    # ----------------------------------------------------------- sensors
    true = plant.true_outputs(states)
    measured: dict[str, np.ndarray] = {}
    for i, signal in enumerate(plant.signals):
        reading = (
            effects.sensor_gain[signal] * (true[signal] + noise[:, i])
            + effects.sensor_offset[signal]
        )
        reading[effects.sensor_disconnected[signal]] = 0.0
        if spec.quantize:
            volts = plant.sensor_gains[signal]
            reading = quantize(reading * volts, spec.daq_bits) / volts
        measured[signal] = reading
    if feedback is not None:
        measured[plant.controlled_signal] = np.asarray(feedback)

    columns: dict[str, np.ndarray] = {"time": t, **measured}
    if spec.closed_loop:
        columns["setpoint"] = profile_values
    columns["u_cmd"] = np.asarray(commands, dtype=np.float64)
    data = pd.DataFrame(columns)
    truth = pd.DataFrame(
        {
            "time": t,
            **true,
            "u_applied": np.asarray(applied),
            plant.disturbance_name: disturbance,
            **{name: states[:, j] for j, name in enumerate(plant.state_names)},
        }
    )

    duration = n * ts
    fault_labels = []
    for fault in spec.faults:
        if fault.target == "sensor":
            target = fault.signal  # type: ignore[attr-defined]
        elif fault.target == "actuator":
            target = plant.input_name
        else:
            target = plant.disturbance_name
        fault_labels.append(fault.to_label(signal=target, duration=duration))
    labels: dict[str, Any] = {
        "plant": plant.name,
        "mode": "closed_loop" if spec.closed_loop else "open_loop",
        "ts": ts,
        "duration": duration,
        "n_samples": n,
        "signals": dict(plant.units),
        "input": {"name": plant.input_name, "unit": plant.input_unit},
        "initial": spec.initial
        if isinstance(spec.initial, str)
        else list(spec.initial),
        "noise": dict(spec.noise_std),
        "quantize": spec.quantize,
        **({"daq_bits": spec.daq_bits} if spec.daq_bits != DAQ_BITS else {}),
        **(
            {"noise_correlation": dict(spec.noise_correlation)}
            if spec.noise_correlation
            else {}
        ),
        "seed": spec.seed,
        "faults": fault_labels,
        "operating_changes": _operating_changes(
            profile_values, t, from_rest=spec.initial == "rest"
        ),
    }
    if spec.closed_loop:
        labels["setpoint"] = spec.profile.description
        labels["controller"] = dataclasses.asdict(spec.controller)  # type: ignore[arg-type]
        labels["controller"]["output_limits"] = list(
            labels["controller"]["output_limits"]
        )
    else:
        labels["input"]["profile"] = spec.profile.description
    return SimulationResult(
        data=data, labels=labels, truth=truth, plant=plant, _spec=spec
    )
