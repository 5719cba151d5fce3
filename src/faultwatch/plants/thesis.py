"""The experiment runs of the thesis' chapter 5, rebuilt on the simulated plants.

Each experiment gives a faulty (or, for the transient tests, fault-free) ``run`` and
a fault-free ``training`` run at the experiment's nominal operating point, as the
thesis fits its PCA model (and sets its observer band) on fault-free steady-state
data. Names:

* ``5.1-*`` — observer experiments on the motor at 6 V (thesis 5.1.1-5.1.5);
* ``5.2.1-exp1`` … ``5.2.1-exp7`` — the variance-sensitive-threshold PCA tests;
* ``5.2.2-exp1`` … ``5.2.2-exp9`` — the wavelet PCA tests (7-9 on the tank).

Set-points given in the thesis in volts are sensor volts: the tachogenerator for
the motor (5.18 V at 1440 rpm, so 4 V ≈ 1112 rpm, the thesis' "~1130 rpm") and the
level sensor for the tank (0.4 V/cm, so 2.0 V = 5 cm). Every choice the thesis
leaves open is listed in docs/plants.md.

Examples
--------
>>> from faultwatch.plants.thesis import thesis_experiment
>>> exp = thesis_experiment("5.2.1-exp2", scale=0.2)
>>> [f["type"] for f in exp.labels["faults"]]
['sensor_disconnection']

May import: NumPy, :mod:`faultwatch.exceptions`, :mod:`faultwatch.plants._faults`,
:mod:`faultwatch.plants._motor`, :mod:`faultwatch.plants._profiles`,
:mod:`faultwatch.plants._simulate`, :mod:`faultwatch.plants._tank`.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..exceptions import DataError
from ._faults import (
    ActuatorDisconnection,
    ActuatorOffset,
    Fault,
    SensorBias,
    SensorDisconnection,
    SensorDrift,
    SensorPulses,
)
from ._motor import DCMotor
from ._profiles import Profile, constant, square_wave, step
from ._simulate import SimulationResult, simulate
from ._tank import TankProcess

__all__ = [
    "EXPERIMENT_NAMES",
    "ThesisExperiment",
    "experiment_info",
    "thesis_experiment",
    "thesis_experiments",
]

_MOTOR = DCMotor()
_TANK = TankProcess()
#: Tachogenerator volts -> rpm, and level-sensor volts -> cm.
_RPM_PER_VOLT = 1.0 / _MOTOR.params.tacho_gain
_CM_PER_VOLT = 1.0 / _TANK.params.level_gain

#: Open-loop nominal input [V] and closed-loop nominal set-points (sensor volts).
_OPEN_LOOP_VOLTS = 6.0
_CLOSED_LOOP_VOLTS = 4.0
_TANK_VOLTS = 2.0

#: The actuator fault of Figures 5.16 / 5.44 / 5.54, which the thesis shows only as
#: a plot: a -2 V rectangular pulse on the armature voltage for 1.5 s from 2.0 s.
_ACTUATOR_PULSE = {"offset": -2.0, "start": 2.0, "duration": 1.5}

#: Square wave of Figures 5.22 / 5.50 / 5.61: 2 V <-> 6 V, 1 s at each level.
_SQUARE = {"low": 2.0, "high": 6.0, "period": 2.0, "start": 1.0}

_MOTOR_OBSERVER_DURATION = 10.0
_MOTOR_PCA_DURATION = 6.0


@dataclass(frozen=True)
class ThesisExperiment:
    """One thesis experiment: the run to monitor and the fault-free training run.

    Attributes
    ----------
    name : str
        Identifier, e.g. ``"5.2.2-exp7"``.
    section : str
        Thesis section.
    title : str
        Short title.
    description : str
        What is run and which faults are injected, with times in seconds.
    run : SimulationResult
        The experiment run (faulty, or fault free for the transient tests).
    training : SimulationResult
        Fault-free steady-state run at the nominal operating point, for fitting a
        PCA model or an observer band; its noise is independent of ``run``'s.
    """

    name: str
    section: str
    title: str
    description: str
    run: SimulationResult
    training: SimulationResult

    @property
    def labels(self) -> dict[str, Any]:
        """The run's labels (faults, operating changes, settings)."""
        return self.run.labels

    def fault_free(self) -> SimulationResult:
        """Return the run without its faults, with the same noise realisation."""
        twin = self.run.fault_free()
        twin.labels["experiment"] = {
            **self.run.labels["experiment"],
            "role": "fault_free_twin",
        }
        return twin


@dataclass(frozen=True)
class _Recipe:
    section: str
    title: str
    description: str
    plant: str  # "motor" or "tank"
    duration: float
    closed_loop: bool
    profile: Callable[[float], Profile]
    faults: Callable[[float], tuple[Fault, ...]]
    initial: str
    training_level: float  # u [V] (open loop) or set-point (closed loop, eng. units)


def _tacho(volts: float) -> float:
    return volts * _RPM_PER_VOLT


def _level(volts: float) -> float:
    return volts * _CM_PER_VOLT


def _square(scale: float, convert: Callable[[float], float] = float) -> Profile:
    return square_wave(
        convert(_SQUARE["low"]),
        convert(_SQUARE["high"]),
        _SQUARE["period"] * scale,
        start=_SQUARE["start"] * scale,
    )


def _actuator_pulse(s: float) -> tuple[Fault, ...]:
    return (
        ActuatorOffset(
            offset=_ACTUATOR_PULSE["offset"],
            start=_ACTUATOR_PULSE["start"] * s,
            duration=_ACTUATOR_PULSE["duration"] * s,
        ),
    )


def _disconnect(
    signal: str, start: float, duration: float
) -> Callable[[float], tuple[Fault, ...]]:
    return lambda s: (
        SensorDisconnection(signal=signal, start=start * s, duration=duration * s),
    )


def _open(volts: float) -> Callable[[float], Profile]:
    return lambda s: constant(volts)


def _none(s: float) -> tuple[Fault, ...]:
    return ()


def _recipes() -> dict[str, _Recipe]:
    r: dict[str, _Recipe] = {}
    obs = dict(
        section="5.1",
        plant="motor",
        duration=_MOTOR_OBSERVER_DURATION,
        closed_loop=False,
        initial="steady",
        training_level=_OPEN_LOOP_VOLTS,
    )
    six = _open(_OPEN_LOOP_VOLTS)
    volt = _RPM_PER_VOLT  # 1 V of tacho signal in rpm
    r["5.1-fault-free"] = _Recipe(
        title="Observer: fault free",
        description="Open loop at 6 V, no fault (thesis 5.1.1, Figure 5.2).",
        profile=six,
        faults=_none,
        **obs,  # type: ignore[arg-type]
    )
    r["5.1-abrupt"] = _Recipe(
        title="Observer: abrupt sensor fault",
        description="Open loop at 6 V; speed-sensor bias of +0.5 V (tacho) ≈ 139 rpm "
        "from 3 s to the end (thesis 5.1.2).",
        profile=six,
        faults=lambda s: (SensorBias(signal="speed", bias=0.5 * volt, start=3.0 * s),),
        **obs,  # type: ignore[arg-type]
    )
    r["5.1-incipient"] = _Recipe(
        title="Observer: incipient sensor fault",
        description="Open loop at 6 V; speed-sensor drift of +0.1 V/s (tacho) ≈ 27.8 "
        "rpm/s from 3 s to the end (thesis 5.1.3).",
        profile=six,
        faults=lambda s: (
            SensorDrift(signal="speed", slope=0.1 * volt / s, start=3.0 * s),
        ),
        **obs,  # type: ignore[arg-type]
    )
    r["5.1-intermittent"] = _Recipe(
        title="Observer: intermittent sensor fault",
        description="Open loop at 6 V; speed-sensor pulses of 1, 1.5 and 2 V (tacho) "
        "for 0.5 s at 3, 5 and 7 s (thesis 5.1.4).",
        profile=six,
        faults=lambda s: (
            SensorPulses(
                signal="speed",
                pulses=tuple(
                    (t * s, 0.5 * s, a * volt)
                    for t, a in ((3, 1.0), (5, 1.5), (7, 2.0))
                ),
            ),
        ),
        **obs,  # type: ignore[arg-type]
    )
    r["5.1-disconnection-steady"] = _Recipe(
        title="Observer: sensor disconnection in steady state",
        description="Open loop at 6 V; speed sensor disconnected at 3 s and "
        "reconnected 5 s later (thesis 5.1.5, scenario 1).",
        profile=six,
        faults=_disconnect("speed", 3.0, 5.0),
        **obs,  # type: ignore[arg-type]
    )
    r["5.1-disconnection-transient"] = _Recipe(
        title="Observer: sensor disconnection during a transient",
        description="Open loop, input step 2 V -> 6 V at 3 s; speed sensor "
        "disconnected from 3.02 s to 3.12 s, while the speed rises (thesis 5.1.5, "
        "scenario 2).",
        profile=lambda s: step(2.0, _OPEN_LOOP_VOLTS, 3.0 * s),
        faults=_disconnect("speed", 3.02, 0.1),
        **obs,  # type: ignore[arg-type]
    )

    def motor(
        section: str,
        number: int,
        title: str,
        description: str,
        closed: bool,
        profile: Callable[[float], Profile],
        faults: Callable[[float], tuple[Fault, ...]],
    ) -> None:
        r[f"{section}-exp{number}"] = _Recipe(
            section=section,
            title=title,
            description=description,
            plant="motor",
            duration=_MOTOR_PCA_DURATION,
            closed_loop=closed,
            profile=profile,
            faults=faults,
            initial="steady",
            training_level=_tacho(_CLOSED_LOOP_VOLTS) if closed else _OPEN_LOOP_VOLTS,
        )

    closed_sp = lambda s: constant(_tacho(_CLOSED_LOOP_VOLTS))  # noqa: E731
    pulse_text = (
        "a -2 V rectangular pulse on the armature voltage from 2.0 s to 3.5 s (the "
        "thesis gives the fault signal only as a figure)"
    )
    for section, sensor_fault in (("5.2.1", (3.0, 1.6)), ("5.2.2", (1.1, 0.25))):
        fig = "5.16" if section == "5.2.1" else "5.44"
        motor(
            section,
            1,
            "Open loop: actuator fault",
            f"Open loop at 6 V; actuator fault (Figure {fig}): {pulse_text}.",
            False,
            six,
            _actuator_pulse,
        )
        motor(
            section,
            2,
            "Open loop: sensor fault",
            f"Open loop at 6 V; speed sensor disconnected at {sensor_fault[0]} s for "
            f"{sensor_fault[1]} s.",
            False,
            six,
            _disconnect("speed", *sensor_fault),
        )
        motor(
            section,
            3,
            "Open loop: transient test (no fault)",
            "Open-loop input square wave 2 V <-> 6 V (1 s per level, first rise "
            "at 1 s), starting steady at 2 V; no fault.",
            False,
            lambda s: _square(s),
            _none,
        )
        motor(
            section,
            4,
            "Closed loop: actuator fault",
            "PI speed control at set-point 4 V (tacho) = 1112 rpm; actuator fault "
            f"(Figure {'5.16' if section == '5.2.1' else '5.54'}): {pulse_text}.",
            True,
            closed_sp,
            _actuator_pulse,
        )
        motor(
            section,
            5,
            "Closed loop: sensor fault",
            "PI speed control at 4 V (tacho) = 1112 rpm; speed sensor disconnected "
            "at 3.5 s for 0.5 s.",
            True,
            closed_sp,
            _disconnect("speed", 3.5, 0.5),
        )
        motor(
            section,
            6,
            "Closed loop: transient test with sensor fault",
            "PI speed control, set-point square wave 2 V <-> 6 V (tacho) = 556 <-> "
            "1668 rpm (1 s per level, first rise at 1 s); speed sensor "
            "disconnected at 1.75 s for 0.7 s, across the 2 s set-point step.",
            True,
            lambda s: _square(s, _tacho),
            _disconnect("speed", 1.75, 0.7),
        )
        if section == "5.2.1":
            motor(
                "5.2.1",
                7,
                "Open loop: simultaneous actuator and sensor faults",
                "Open loop at 6 V; armature cable disconnected 1.6-2.35 s and "
                "speed-sensor cable disconnected 1.8-2.0 s.",
                False,
                six,
                lambda s: (
                    ActuatorDisconnection(start=1.6 * s, end=2.35 * s),
                    SensorDisconnection(signal="speed", start=1.8 * s, end=2.0 * s),
                ),
            )

    def tank(
        number: int,
        title: str,
        description: str,
        duration: float,
        profile: Callable[[float], Profile],
        faults: Callable[[float], tuple[Fault, ...]],
    ) -> None:
        r[f"5.2.2-exp{number}"] = _Recipe(
            section="5.2.2",
            title=title,
            description=description,
            plant="tank",
            duration=duration,
            closed_loop=True,
            profile=profile,
            faults=faults,
            initial="rest",
            training_level=_level(_TANK_VOLTS),
        )

    level_sp = lambda s: constant(_level(_TANK_VOLTS))  # noqa: E731
    tank(
        7,
        "Tank: actuator fault",
        "PID level control, step set-point 2.0 V = 5 cm from an empty vessel; pump "
        "voltage disconnected at 21.75 s for 2.0 s.",
        60.0,
        level_sp,
        lambda s: (ActuatorDisconnection(start=21.75 * s, duration=2.0 * s),),
    )
    tank(
        8,
        "Tank: sensor fault",
        "PID level control, step set-point 2.0 V = 5 cm from an empty vessel; level "
        "sensor disconnected at 20.0 s for 2.5 s (the thesis' 'speed sensor' here "
        "is the level sensor).",
        60.0,
        level_sp,
        _disconnect("level", 20.0, 2.5),
    )
    tank(
        9,
        "Tank: transient test with actuator fault",
        "PID level control from an empty vessel, set-point 2.0 V = 5 cm, raised to "
        "3.0 V = 7.5 cm at 60 s; pump voltage disconnected at 64.0 s for 7.5 s.",
        120.0,
        lambda s: step(_level(2.0), _level(3.0), 60.0 * s),
        lambda s: (ActuatorDisconnection(start=64.0 * s, duration=7.5 * s),),
    )
    return r


_RECIPES = _recipes()

#: All experiment names, in thesis order.
EXPERIMENT_NAMES: tuple[str, ...] = tuple(_RECIPES)


def _recipe(name: str) -> _Recipe:
    try:
        return _RECIPES[name]
    except (KeyError, TypeError):
        raise DataError(
            f"unknown thesis experiment {name!r}; choose one of "
            f"{list(EXPERIMENT_NAMES)}."
        ) from None


def experiment_info(name: str) -> dict[str, Any]:
    """Return the description of an experiment without simulating it.

    Parameters
    ----------
    name : str
        One of :data:`EXPERIMENT_NAMES`.

    Returns
    -------
    dict
        ``name``, ``section``, ``title``, ``description``, ``plant``, ``mode``,
        ``duration`` [s] (at scale 1).
    """
    recipe = _recipe(name)
    return {
        "name": name,
        "section": recipe.section,
        "title": recipe.title,
        "description": recipe.description,
        "plant": _MOTOR.name if recipe.plant == "motor" else _TANK.name,
        "mode": "closed_loop" if recipe.closed_loop else "open_loop",
        "duration": recipe.duration,
    }


def _seeds(name: str, rng: object) -> tuple[np.random.Generator, np.random.Generator]:
    if isinstance(rng, np.random.Generator):
        a, b = rng.spawn(2)
        return a, b
    if rng is not None and (
        isinstance(rng, bool) or not isinstance(rng, int | np.integer)
    ):
        raise TypeError(
            f"rng must be a numpy Generator, an int seed or None; got {rng!r}."
        )
    entropy = None if rng is None else int(rng)
    sequence = np.random.SeedSequence(entropy, spawn_key=(zlib.crc32(name.encode()),))
    a, b = sequence.spawn(2)
    return np.random.default_rng(a), np.random.default_rng(b)


def thesis_experiment(
    name: str,
    *,
    scale: float = 1.0,
    rng: np.random.Generator | int | None = 0,
    noise: Any = "default",
) -> ThesisExperiment:
    """Simulate one thesis experiment and its fault-free training run.

    Parameters
    ----------
    name : str
        One of :data:`EXPERIMENT_NAMES`, e.g. ``"5.1-abrupt"``, ``"5.2.1-exp4"``.
    scale : float
        Multiplies every time of the experiment (run length, fault times, profile
        times) to make shorter runs for tests. The plant's dynamics do not scale:
        at small scales the runs may not reach steady state.
    rng : numpy.random.Generator, int or None
        Noise source. With an int the runs are reproducible, and each experiment
        gets its own independent streams (derived from the seed and the name).
    noise : {"default", "none"} or mapping
        Passed to :func:`~faultwatch.plants.simulate`.

    Returns
    -------
    ThesisExperiment

    Raises
    ------
    DataError
        For an unknown name or a scale that is not a positive number.
    """
    recipe = _recipe(name)
    if (
        isinstance(scale, bool)
        or not isinstance(scale, int | float)
        or not (math.isfinite(scale) and scale > 0)
    ):
        raise DataError(f"scale must be a finite number > 0; got {scale!r}.")
    plant = _MOTOR if recipe.plant == "motor" else _TANK
    run_rng, training_rng = _seeds(name, rng)
    duration = recipe.duration * scale
    loop = "setpoint" if recipe.closed_loop else "u"
    run = simulate(
        plant,
        duration,
        faults=recipe.faults(scale),
        initial=recipe.initial,  # type: ignore[arg-type]
        noise=noise,
        rng=run_rng,
        **{loop: recipe.profile(scale)},
    )
    training = simulate(
        plant,
        duration,
        initial="steady",
        noise=noise,
        rng=training_rng,
        **{loop: constant(recipe.training_level)},
    )
    meta = {
        "name": name,
        "section": recipe.section,
        "title": recipe.title,
        "description": recipe.description,
        "scale": float(scale),
    }
    run.labels["experiment"] = {**meta, "role": "run"}
    training.labels["experiment"] = {**meta, "role": "training"}
    return ThesisExperiment(
        name=name,
        section=recipe.section,
        title=recipe.title,
        description=recipe.description,
        run=run,
        training=training,
    )


def thesis_experiments(
    names: Sequence[str] | None = None,
    *,
    scale: float = 1.0,
    rng: int | None = 0,
    noise: Any = "default",
) -> dict[str, ThesisExperiment]:
    """Simulate several thesis experiments (default: all of them).

    Parameters
    ----------
    names : sequence of str, optional
        Experiment names; default :data:`EXPERIMENT_NAMES`.
    scale, rng, noise
        As in :func:`thesis_experiment`; an int ``rng`` gives each experiment the
        same runs as a single :func:`thesis_experiment` call with that seed.

    Returns
    -------
    dict
        Name -> :class:`ThesisExperiment`, in the order given.
    """
    chosen = EXPERIMENT_NAMES if names is None else tuple(names)
    return {n: thesis_experiment(n, scale=scale, rng=rng, noise=noise) for n in chosen}
