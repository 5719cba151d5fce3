"""Held-out families: an honest validation protocol for the detectors.

The scenario suite (:mod:`faultwatch.studies.suite`) uses one plant, one set of
levels and one fault size per type; a method tuned on it may have learnt the suite.
Here the runs are split into **families that share no generator settings**: each
family has

- its own **plant instance**, with the physical parameters perturbed by 10-20 %
  (motor: resistance, inductance, inertias, friction; tank: vessel area, valve
  coefficient, pump gain and lag);
- its own **profiles** (random steps, ramps, sinusoidal set-points, or records
  that start mid-operation at a steady state), set-point and input **levels**,
  **noise** scales (0.8-1.2x) and **fault sizes**, start times and durations;
- its own **fault-free training runs**: one closed-loop operating-range run per
  noise scale (every level, step sizes in both directions), one open-loop range
  run, one start-up from rest; optionally also a steady run at the nominal point.

A family may also change the simulator's settings for all its runs
(``Family.simulation``: sample time, DAQ resolution, coloured noise); the families
here keep the thesis' rig, the fresh ones of :mod:`faultwatch.studies.fresh` do not.

Methods, parameters and defaults are chosen on the ``development`` family only; the
others are held out. :func:`run_families` fits every detector on each family's own
training runs (so the method, not one fitted model, must generalise), scores each
family's runs with the suite's scoring (:func:`~faultwatch.studies.scenarios.score_run`:
observable samples against a fault-free twin with the same noise, transients 1 s /
25 s after an operating change) and reports development against held-out, and the
gap. The fault types are the suite's catalogue
(:func:`~faultwatch.studies.scenarios.fault_catalogue`), sized by the family.

May import: NumPy, pandas, matplotlib (for the chart), :mod:`faultwatch.plants`,
:mod:`faultwatch.kalman`, :mod:`faultwatch.residual` and
:mod:`faultwatch.studies.scenarios`; never :mod:`faultwatch.cli` or the other
studies. Nothing in the library imports this module.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import plants as P
from .scenarios import (
    TARGETS,
    Scenario,
    ScenarioRun,
    fault_catalogue,
    plant_noise,
    pooled_scores,
    run_scenario,
    score_run,
)

__all__ = [
    "FAMILIES",
    "Family",
    "family_plant",
    "family_run",
    "family_scenarios",
    "family_training",
    "run_families",
    "summarise",
]

DEVELOPMENT = "development"


@dataclass(frozen=True)
class Family:
    """The generator settings of one family (no two families share any)."""

    name: str
    motor: dict[str, float]  # factors on DCMotorParams fields
    tank: dict[str, float]  # factors on TankParams fields
    profile: str  # "steps", "ramps", "sines", "warm", "chirp", "staircase"
    noise: tuple[float, ...]  # noise scales (training covers all)
    speed_levels: tuple[float, ...]  # rpm, closed loop
    volt_levels: tuple[float, ...]  # V, open loop motor
    level_levels: tuple[float, ...]  # cm, closed loop tank
    pump_levels: tuple[float, ...]  # V, open loop tank
    fault_scale: float  # fault sizes relative to the suite's
    seed: int
    description: str = ""
    #: extra keyword arguments of ``plants.simulate`` for every run of the family,
    #: per plant ("motor", "tank"): e.g. ``ts``, ``substeps``, ``daq_bits``,
    #: ``noise_correlation``; empty: the simulator's defaults (5 ms, 16 bits, white)
    simulation: dict[str, dict[str, Any]] = field(default_factory=dict)


FAMILIES: tuple[Family, ...] = (
    Family(
        DEVELOPMENT,
        motor={
            "armature_resistance": 1.10,
            "armature_inductance": 0.90,
            "motor_inertia": 1.15,
            "load_inertia": 1.15,
            "friction": 0.90,
        },
        tank={"area": 1.12, "valve_coefficient": 0.90, "pump_max_flow": 1.05},
        profile="steps",
        noise=(0.8, 1.0, 1.2),
        speed_levels=(600.0, 800.0, 1000.0, 1150.0, 1300.0, 1400.0),
        volt_levels=(3.0, 4.0, 5.0, 6.0, 7.0, 8.0),
        level_levels=(4.0, 5.0, 6.0, 7.5, 9.0, 10.0),
        pump_levels=(6.5, 7.0, 7.5, 8.0, 8.5),
        fault_scale=1.0,
        seed=101,
        description="random set-point steps; suite-like fault sizes",
    ),
    Family(
        "ramps",
        motor={
            "armature_resistance": 0.88,
            "armature_inductance": 1.20,
            "motor_inertia": 0.85,
            "load_inertia": 0.85,
            "friction": 1.15,
        },
        tank={"area": 0.88, "valve_coefficient": 1.12, "pump_time_constant": 1.2},
        profile="ramps",
        noise=(0.8, 1.0),
        speed_levels=(650.0, 850.0, 1050.0, 1250.0, 1350.0),
        volt_levels=(3.5, 4.5, 5.5, 6.5, 7.5),
        level_levels=(4.5, 5.5, 7.0, 8.5, 9.5),
        pump_levels=(6.8, 7.3, 7.8, 8.3),
        fault_scale=0.8,
        seed=202,
        description="set-point and input ramps; smaller faults",
    ),
    Family(
        "sines",
        motor={
            "armature_resistance": 1.18,
            "motor_inertia": 1.20,
            "load_inertia": 1.20,
            "friction": 1.20,
            "armature_inductance": 1.1,
        },
        tank={"area": 1.18, "valve_coefficient": 0.85, "pump_max_flow": 0.92},
        profile="sines",
        noise=(1.0, 1.2),
        speed_levels=(700.0, 900.0, 1100.0, 1300.0),
        volt_levels=(4.0, 5.0, 6.0, 7.0),
        level_levels=(5.0, 6.5, 8.0, 9.0),
        pump_levels=(7.0, 7.5, 8.0),
        fault_scale=1.2,
        seed=303,
        description="sinusoidal set-points; larger faults, more noise",
    ),
    Family(
        "warm",
        motor={
            "armature_resistance": 0.90,
            "armature_inductance": 0.80,
            "motor_inertia": 0.82,
            "load_inertia": 0.82,
            "friction": 0.85,
        },
        tank={"area": 0.85, "valve_coefficient": 1.15, "pump_max_flow": 1.08},
        profile="warm",
        noise=(0.9, 1.1),
        speed_levels=(620.0, 780.0, 950.0, 1120.0, 1280.0, 1420.0),
        volt_levels=(3.2, 4.2, 5.2, 6.2, 7.2),
        level_levels=(4.2, 5.2, 6.4, 7.8, 9.2),
        pump_levels=(6.6, 7.1, 7.6, 8.1),
        fault_scale=0.9,
        seed=404,
        description="records that start mid-operation at a steady state",
    ),
)


def family_plant(family: Family, plant: str) -> P.Plant:
    """The family's perturbed plant instance."""
    if plant == "motor":
        base = P.DCMotorParams()
        changes: dict[str, Any] = {}
        for name, factor in family.motor.items():
            value = getattr(base, name)
            changes[name] = (
                tuple(v * factor for v in value)
                if name == "friction"
                else value * factor
            )
        return P.DCMotor(replace(base, **changes))
    base = P.TankParams()
    changes = {
        name: getattr(base, name) * factor for name, factor in family.tank.items()
    }
    return P.TankProcess(replace(base, **changes))


# ---------------------------------------------------------------------------
# profiles
# ---------------------------------------------------------------------------


def _steps(
    levels: Sequence[float],
    dwell: tuple[float, float],
    duration: float,
    rng: np.random.Generator,
    first: float | None = None,
) -> P.Profile:
    current = float(levels[len(levels) // 2]) if first is None else float(first)
    points = [(0.0, current)]
    t = float(rng.uniform(*dwell))
    while t < duration:
        current = float(rng.choice([v for v in levels if v != current]))
        points.append((t, current))
        t += float(rng.uniform(*dwell))
    return P.breakpoints(points)


def _ramps(
    levels: Sequence[float],
    dwell: tuple[float, float],
    ramp: float,
    duration: float,
    rng: np.random.Generator,
    first: float | None = None,
) -> P.Profile:
    """Hold a level, ramp linearly (``ramp`` seconds) to another, hold, ..."""
    current = float(levels[len(levels) // 2]) if first is None else float(first)
    knots_t, knots_v = [0.0], [current]
    t = float(rng.uniform(*dwell))
    while t < duration:
        target = float(rng.choice([v for v in levels if v != current]))
        knots_t += [t, t + ramp]
        knots_v += [current, target]
        current = target
        t += ramp + float(rng.uniform(*dwell))
    knots_t.append(max(duration, knots_t[-1]) + 1.0)
    knots_v.append(current)
    times, values = np.asarray(knots_t), np.asarray(knots_v)

    def profile(t: np.ndarray) -> np.ndarray:
        return np.interp(t, times, values)

    return P.as_profile(profile)


def _sine(low: float, high: float, period: float, phase: float) -> P.Profile:
    mid, amp = 0.5 * (low + high), 0.5 * (high - low)

    def profile(t: np.ndarray) -> np.ndarray:
        return mid + amp * np.sin(2 * np.pi * t / period + phase)

    return P.as_profile(profile)


def _chirp(
    levels: Sequence[float], plant: str, duration: float, rng: np.random.Generator
) -> P.Profile:
    """A frequency sweep over the levels' range, slow to fast (random start phase)."""
    slow, fast = (6.0, 0.8) if plant == "motor" else (500.0, 80.0)
    return P.chirp(
        min(levels),
        max(levels),
        slow,
        fast,
        duration,
        phase=float(rng.uniform(0, 2 * np.pi)),
    )


def _staircase(
    levels: Sequence[float],
    plant: str,
    duration: float,
    rng: np.random.Generator,
    first: float,
) -> P.Profile:
    """Operator moves between random levels, each overshooting by 15-40 % of its
    step for a short while (random dwell times)."""
    dwell = (1.2, 3.5) if plant == "motor" else (50.0, 130.0)
    hold = (0.15, 0.6) if plant == "motor" else (8.0, 25.0)
    current, moves, overshoot, held = float(first), [], [], []
    t = float(rng.uniform(*dwell))
    while t < duration:
        current = float(rng.choice([v for v in levels if v != current]))
        moves.append((t, current))
        overshoot.append(float(rng.uniform(0.15, 0.4)))
        held.append(float(rng.uniform(*hold)))
        t += float(rng.uniform(*dwell))
    return P.staircase(first, moves, overshoot=overshoot, hold=held)


def _profile(
    family: Family,
    plant: str,
    loop: str,
    duration: float,
    rng: np.random.Generator,
    *,
    moving: bool,
) -> P.Profile:
    """A test profile of the family: constant (a fault at a steady level) or moving."""
    levels = (
        (family.speed_levels if plant == "motor" else family.level_levels)
        if loop == "closed"
        else (family.volt_levels if plant == "motor" else family.pump_levels)
    )
    level = float(rng.choice(levels))
    if not moving:
        return P.constant(level)
    dwell = (1.5, 4.0) if plant == "motor" else (60.0, 140.0)
    if family.profile == "ramps":
        ramp = 0.5 if plant == "motor" else 30.0
        return _ramps(levels, dwell, ramp, duration, rng, level)
    if family.profile == "sines":
        period = 4.0 if plant == "motor" else 240.0
        return _sine(min(levels), max(levels), period, float(rng.uniform(0, 2 * np.pi)))
    if family.profile == "chirp":
        return _chirp(levels, plant, duration, rng)
    if family.profile == "staircase":
        return _staircase(levels, plant, duration, rng, level)
    return _steps(levels, dwell, duration, rng, level)


# ---------------------------------------------------------------------------
# runs
# ---------------------------------------------------------------------------


@dataclass
class FamilyRun:
    """A scenario of a family, simulated on the family's plant."""

    scenario: Scenario
    plant: P.Plant
    run: ScenarioRun = field(repr=False)


def family_training(
    family: Family, plant: str, *, scale: float = 1.0
) -> dict[str, list[P.SimulationResult]]:
    """The family's fault-free training runs: ``envelope`` and ``nominal``.

    ``envelope``: a closed-loop operating-range run per noise scale (random steps
    over every level, both directions), an open-loop range run and a start-up from
    rest. ``nominal``: one steady run at the middle level.
    """
    instance = family_plant(family, plant)
    options = family.simulation.get(plant, {})
    rng = np.random.default_rng(family.seed * 7 + (0 if plant == "motor" else 1))
    long = (120.0 if plant == "motor" else 1200.0) * scale
    dwell = (1.0, 4.0) if plant == "motor" else (40.0, 120.0)
    levels = family.speed_levels if plant == "motor" else family.level_levels
    volts = family.volt_levels if plant == "motor" else family.pump_levels
    nominal = float(levels[len(levels) // 2])
    envelope = []
    for k, noise in enumerate(family.noise):
        envelope.append(
            P.simulate(
                instance,
                long,
                setpoint=_steps(levels, dwell, long, rng),
                noise=plant_noise(instance, noise),
                initial="steady",
                rng=family.seed * 100 + k,
                **options,
            )
        )
    envelope.append(
        P.simulate(
            instance,
            long,
            u=_steps(volts, dwell, long, rng),
            noise=plant_noise(instance, 1.0),
            initial="steady",
            rng=family.seed * 100 + 10,
            **options,
        )
    )
    envelope.append(
        P.simulate(
            instance,
            long / 4,
            setpoint=P.constant(nominal),
            initial="rest",
            noise=plant_noise(instance, 1.0),
            rng=family.seed * 100 + 11,
            **options,
        )
    )
    steady = [
        P.simulate(
            instance,
            long / 2,
            setpoint=P.constant(nominal),
            initial="steady",
            noise=plant_noise(instance, 1.0),
            rng=family.seed * 100 + 12,
            **options,
        )
    ]
    return {"envelope": envelope, "nominal": steady}


def _fault_makers(
    plant: str, instance: P.Plant, family: Family
) -> list[tuple[str, Callable[[float, float], P.Fault], str]]:
    span = (
        max(family.speed_levels) - min(family.speed_levels)
        if plant == "motor"
        else max(family.level_levels) - min(family.level_levels)
    )
    return [
        (fault.name, fault.make, fault.loops)
        for fault in fault_catalogue(plant, span, family.fault_scale)
        if "families" in fault.studies
    ]


def family_scenarios(
    family: Family, plant: str, *, quick: bool = False
) -> list[Scenario]:
    """The family's test runs of one plant: every fault type in open and closed
    loop (faults at a steady level; in the ``warm`` family also during set-point
    changes), fault-free runs with the family's profile, records that start at a
    steady state at several levels of the envelope, and a start-up from rest."""
    rng = np.random.default_rng(family.seed + (0 if plant == "motor" else 500))
    instance = family_plant(family, plant)
    motor = plant == "motor"
    duration = 20.0 if motor else 400.0
    t_lo, t_hi = (6.0, 10.0) if motor else (180.0, 220.0)
    d_lo, d_hi = (3.0, 6.0) if motor else (60.0, 120.0)
    counter = iter(range(10_000))
    out: list[Scenario] = []

    def add(
        name,
        loop,
        profile,
        faults=(),
        noise=1.0,
        initial="steady",
        length=duration,
        description="",
    ):
        out.append(
            Scenario(
                name=f"{family.name}-{plant}-{loop}-{name}",
                plant=plant,
                loop=loop,
                duration=length,
                profile=profile,
                faults=tuple(faults),
                noise_scale=noise,
                initial=initial,
                seed=family.seed * 1000 + (0 if motor else 500) + next(counter),
                description=description,
            )
        )

    moving_faults = family.profile in ("warm", "ramps", "staircase")
    for name, make, loops in _fault_makers(plant, instance, family):
        for loop in ("open", "closed"):
            if loops not in ("both", loop):
                continue
            start = float(np.round(rng.uniform(t_lo, t_hi), 2))
            length = float(np.round(rng.uniform(d_lo, d_hi), 2))
            noise = float(rng.choice(family.noise))
            profile = _profile(
                family,
                plant,
                loop,
                duration,
                rng,
                moving=moving_faults and loop == "closed",
            )
            add(
                name,
                loop,
                profile,
                [make(start, length)],
                noise,
                description=f"{name} from {start:g} s for {length:g} s",
            )
    long = 120.0 if motor else 900.0
    for loop in ("closed", "open"):
        add(
            "free",
            loop,
            _profile(family, plant, loop, long, rng, moving=True),
            noise=max(family.noise),
            length=long,
            description="fault-free, moving profile",
        )
    levels = family.speed_levels if motor else family.level_levels
    for level in (levels[0], levels[len(levels) // 2], levels[-1]):
        add(
            f"warm-{level:g}",
            "closed",
            P.constant(float(level)),
            noise=min(family.noise),
            length=10.0 if motor else 200.0,
            description="record starting at a steady state (warm start)",
        )
    add(
        "coldstart",
        "closed",
        P.constant(float(levels[len(levels) // 2])),
        initial="rest",
        length=10.0 if motor else 200.0,
        description="start-up from rest",
    )
    if quick:
        keep = {5, len(out) - 5, len(out) - 2}
        out = [s for i, s in enumerate(out) if i in keep]
    return out


def family_run(family: Family, scenario: Scenario, instance: P.Plant) -> ScenarioRun:
    """Simulate a family's scenario on its plant instance with the family's
    simulator settings (:attr:`Family.simulation`), and its fault-free twin.

    :func:`~faultwatch.studies.scenarios.run_scenario` with the settings passed
    to ``plants.simulate``.
    """
    return run_scenario(
        scenario, instance, simulation=family.simulation.get(scenario.plant)
    )


# ---------------------------------------------------------------------------
# detectors and the runner
# ---------------------------------------------------------------------------


def _frames(runs: Sequence[P.SimulationResult]) -> list[pd.DataFrame]:
    return [
        r.data.drop(columns=[c for c in ("time", "setpoint") if c in r.data.columns])
        for r in runs
    ]


def _fit(detector: str, frames: list[pd.DataFrame], params: dict[str, Any]):
    if detector == "kalman":
        from ..kalman import KalmanMonitor

        return KalmanMonitor(inputs=["u_cmd"], **params).fit(frames)
    if detector == "residual":
        from ..residual import ResidualMonitor

        return ResidualMonitor(inputs=["u_cmd"], **params).fit(frames)
    raise ValueError(f"unknown detector {detector!r}")


def _alarm(model: Any, frame: pd.DataFrame) -> np.ndarray:
    data = frame.drop(columns=[c for c in ("time", "setpoint") if c in frame.columns])
    return np.asarray(model.evaluate(data).alarm, dtype=bool)


def summarise(rows: list[dict[str, Any]]) -> pd.DataFrame:
    """Development vs held-out table from per-run score rows.

    One row per detector, training setting, family (and ``held-out`` pooled over
    the held-out families, and ``gap`` = held-out minus development) and plant
    (``all`` pooled).
    """
    frame = pd.DataFrame(rows)
    tables = []
    for (detector, training), group in frame.groupby(
        ["detector", "training"], sort=True
    ):
        held = group[group.family != DEVELOPMENT]
        for family, sub in [*list(group.groupby("family")), ("held-out", held)]:
            if sub.empty:
                continue
            pooled = pooled_scores(
                sub.drop(columns=["detector"])
                .assign(detector=detector)
                .to_dict("records")
            )
            pooled.insert(0, "family", family)
            pooled.insert(0, "training", training)
            tables.append(pooled)
    table = pd.concat(tables, ignore_index=True)
    metrics = [
        "far_transient",
        "far_elsewhere",
        "detection_rate",
        "faults_without_alarm",
        "fragments_per_fault",
        "mean_delay_s",
    ]
    gaps = []
    for (detector, training, plant), group in table.groupby(
        ["detector", "training", "plant"]
    ):
        dev = group[group.family == DEVELOPMENT]
        held = group[group.family == "held-out"]
        if dev.empty or held.empty:
            continue
        gap = {
            "detector": detector,
            "training": training,
            "family": "gap",
            "plant": plant,
        }
        for metric in metrics:
            a, b = dev.iloc[0][metric], held.iloc[0][metric]
            gap[metric] = (
                None
                if a is None or b is None or (isinstance(a, float) and math.isnan(a))
                else float(b) - float(a)
            )
        gaps.append(gap)
    if gaps:
        table = pd.concat([table, pd.DataFrame(gaps)], ignore_index=True)
    order = {DEVELOPMENT: 0, "held-out": 2, "gap": 3}
    table["_o"] = table.family.map(lambda f: order.get(f, 1))
    table = table.sort_values(["detector", "training", "plant", "_o", "family"]).drop(
        columns="_o"
    )
    return table.reset_index(drop=True)


def _meets(row: pd.Series) -> bool:
    delay = row.get("mean_delay_s")
    return bool(
        row.far_transient <= TARGETS["far_transient"]
        and row.far_elsewhere <= TARGETS["far_elsewhere"]
        and row.detection_rate >= TARGETS["detection_rate"]
        and row.faults_without_alarm == 0
        and row.fragments_per_fault <= TARGETS["fragments_per_fault"]
        and (
            delay is None
            or (isinstance(delay, float) and math.isnan(delay))
            or delay <= 0.5
        )
    )


def _chart(
    table: pd.DataFrame,
    path: Path,
    title: str = "development family vs held-out families",
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = table[(table.plant == "all") & table.family.isin([DEVELOPMENT, "held-out"])]
    metrics = [
        ("far_transient", "false alarms, transients", 0.01),
        ("far_elsewhere", "false alarms, elsewhere", 0.005),
        ("detection_rate", "observable fault samples detected", 0.95),
        ("faults_without_alarm", "observable faults without alarm", 0),
    ]
    labels = [
        f"{d}\n{t}"
        for d, t in data[["detector", "training"]]
        .drop_duplicates()
        .itertuples(index=False)
    ]
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.6))
    for ax, (metric, title, target) in zip(axes, metrics, strict=True):
        for k, family in enumerate((DEVELOPMENT, "held-out")):
            values = data[data.family == family][metric].to_numpy(dtype=float)
            x = np.arange(values.size) + (k - 0.5) * 0.38
            ax.bar(x, values, width=0.38, label=family)
        ax.axhline(target, color="k", lw=0.8, ls="--")
        ax.set_xticks(np.arange(len(labels)), labels, fontsize=7)
        ax.set_title(title, fontsize=9)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{title} (dashed: target)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_families(
    out: Any,
    *,
    detectors: Sequence[str] = ("kalman", "residual"),
    trainings: Sequence[str] = ("envelope", "envelope+nominal"),
    families: Sequence[Family] = FAMILIES,
    plants: Sequence[str] = ("motor", "tank"),
    params: dict[str, dict[str, Any]] | None = None,
    quick: bool = False,
    progress: Callable[[str], None] = print,
    stem: str = "families",
) -> dict[str, Any]:
    """Fit each detector on each family's own training runs and score its runs.

    Parameters
    ----------
    out : path
        Output folder: ``families.csv`` / ``families.json`` (the development vs
        held-out table with the gap), ``families_runs.csv`` (per-run scores),
        ``families.png`` (chart); ``stem`` replaces ``families`` in the names.
    detectors : sequence of {"kalman", "residual"}
    trainings : sequence of {"envelope", "envelope+nominal"}
        The operating-range runs alone, or with a steady nominal run as well.
    families : sequence of Family
    plants : sequence of {"motor", "tank"}
    params : dict, optional
        Detector name -> constructor parameters (besides ``inputs``).
    quick : bool
        Short training runs and a few scenarios per family (tests).
    progress : callable
    stem : str
        Start of the output file names.

    Returns
    -------
    dict
        ``table`` (DataFrame), ``rows`` (per-run scores), paths.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    params = params or {}
    rows: list[dict[str, Any]] = []
    for family in families:
        for plant in plants:
            progress(f"[{family.name}/{plant}] training runs")
            training = family_training(family, plant, scale=0.1 if quick else 1.0)
            models: dict[tuple[str, str], Any] = {}
            for detector in detectors:
                for setting in trainings:
                    runs = list(training["envelope"])
                    if setting == "envelope+nominal":
                        runs += training["nominal"]
                    progress(f"[{family.name}/{plant}] fitting {detector} ({setting})")
                    models[(detector, setting)] = _fit(
                        detector, _frames(runs), params.get(detector, {})
                    )
            instance = family_plant(family, plant)
            scenarios = family_scenarios(family, plant, quick=quick)
            for i, scenario in enumerate(scenarios, 1):
                progress(
                    f"[{family.name}/{plant}] [{i}/{len(scenarios)}] {scenario.name}"
                )
                run = family_run(family, scenario, instance)
                for (detector, setting), model in models.items():
                    score = score_run(run, _alarm(model, run.data))
                    rows.append(
                        {
                            "run": scenario.name,
                            "family": family.name,
                            "plant": plant,
                            "loop": scenario.loop,
                            "detector": detector,
                            "training": setting,
                            **score,
                        }
                    )
    table = summarise(rows)
    table["meets_targets"] = [
        (_meets(r) if r.family != "gap" else None) for _, r in table.iterrows()
    ]
    runs_frame = pd.DataFrame(rows)
    runs_frame.assign(
        fragments=runs_frame.fragments.map(str),
        delays=runs_frame.delays.map(lambda d: ";".join(f"{x:g}" for x in d)),
    ).to_csv(out / f"{stem}_runs.csv", index=False)
    table.to_csv(out / f"{stem}.csv", index=False)
    (out / f"{stem}.json").write_text(
        json.dumps(
            {
                "families": [
                    {
                        "name": f.name,
                        "profile": f.profile,
                        "noise": list(f.noise),
                        "fault_scale": f.fault_scale,
                        "motor": f.motor,
                        "tank": f.tank,
                        "description": f.description,
                        **({"simulation": f.simulation} if f.simulation else {}),
                    }
                    for f in families
                ],
                "development": DEVELOPMENT,
                "table": json.loads(table.to_json(orient="records")),
            },
            indent=1,
        )
        + "\n"
    )
    if stem == "families":
        _chart(table, out / f"{stem}.png")
    else:
        _chart(table, out / f"{stem}.png", f"{stem}: the families pooled")
    return {
        "table": table,
        "rows": rows,
        "csv": out / f"{stem}.csv",
        "json": out / f"{stem}.json",
        "chart": out / f"{stem}.png",
        "runs": out / f"{stem}_runs.csv",
    }


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m faultwatch.studies.families OUT [--detectors kalman,residual]``."""
    import argparse
    import time

    parser = argparse.ArgumentParser(
        prog="python -m faultwatch.studies.families",
        description=__doc__.splitlines()[0],
    )
    parser.add_argument("out", help="output folder")
    parser.add_argument("--detectors", default="kalman,residual")
    parser.add_argument("--trainings", default="envelope,envelope+nominal")
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    start = time.time()
    result = run_families(
        args.out,
        detectors=args.detectors.split(","),
        trainings=args.trainings.split(","),
        quick=args.quick,
        progress=lambda m: print(f"{time.time() - start:7.0f} s  {m}", flush=True),
    )
    table = result["table"]
    print(table[table.plant == "all"].to_string(index=False))
    print(f"written: {result['csv']}, {result['json']}, {result['chart']}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
