"""Labelled scenarios of the plant lab and how a detector's alarms are scored on them.

Shared by the scenario suite (:mod:`faultwatch.studies.suite`) and the held-out
families (:mod:`faultwatch.studies.families`):

- :class:`Scenario` (the recipe of one run) and :class:`ScenarioRun` (the run,
  its fault-free twin, the observable samples and the fault regions);
- :func:`simulate_scenario` and :func:`run_scenario`, on the nominal plant or on a
  given plant instance;
- :func:`observable_mask`: the samples where a measured signal differs from the
  fault-free twin (same noise) by more than 3 noise standard deviations;
  :func:`fault_regions`: each fault interval with its after-effect;
- :func:`score_run` and :func:`pooled_scores`: the per-run counts and the pooled
  metrics, and the :data:`TARGETS` they are held to;
- :func:`fault_catalogue`: the one list of fault types both studies draw from
  (the families scale the sizes; each study takes its own subset and names).

Moved unchanged from :mod:`faultwatch.studies.suite` (the families study imported
it from there).

May import: NumPy, pandas, :mod:`faultwatch.plants`, :mod:`faultwatch.metrics`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from .. import plants as P
from ..metrics import merge_intervals

__all__ = [
    "AFTER_EFFECT_GAP_SECONDS",
    "TARGETS",
    "TRANSIENT_SECONDS",
    "FaultType",
    "Scenario",
    "ScenarioRun",
    "fault_catalogue",
    "fault_regions",
    "nominal_plant",
    "observable_mask",
    "plant_noise",
    "pooled_scores",
    "run_scenario",
    "score_run",
    "simulate_scenario",
]

#: Seconds after an operating change that count as a transient, per plant.
TRANSIENT_SECONDS = {"motor": 1.0, "tank": 25.0}
#: a fault's after-effect may start a moment after its end (the plant's fastest lag:
#: the motor's electrical time constant, the tank's 0.5 s pump lag), or flicker below
#: the 3-sigma line while it fades: gaps up to this long are bridged (seconds)
AFTER_EFFECT_GAP_SECONDS = {"motor": 0.05, "tank": 0.5}

#: What the pooled scores are held to (issue 4).
TARGETS = {
    "far_transient": 0.01,
    "far_elsewhere": 0.005,
    "detection_rate": 0.95,
    "faults_without_alarm": 0,
    "fragments_per_fault": 1.05,
    "mean_delay_s": {"motor": 0.1, "tank": 2.0},
}


@dataclass(frozen=True)
class Scenario:
    """The recipe of one run."""

    name: str
    plant: str  # "motor" or "tank"
    loop: str  # "open" or "closed"
    duration: float
    profile: P.Profile
    faults: tuple[P.Fault, ...] = ()
    noise_scale: float = 1.0
    initial: str = "steady"
    seed: int = 0
    description: str = ""


@dataclass
class ScenarioRun:
    """A simulated scenario with its fault-free twin and labels."""

    scenario: Scenario
    run: P.SimulationResult
    twin: P.SimulationResult | None
    observable: np.ndarray
    fault_regions: list[tuple[int, int]] = field(default_factory=list)

    @property
    def data(self) -> pd.DataFrame:
        return self.run.data


def nominal_plant(name: str) -> P.Plant:
    """The plant lab's nominal ``"motor"`` or ``"tank"``."""
    return P.DCMotor() if name == "motor" else P.TankProcess()


def plant_noise(plant: P.Plant, scale: float) -> dict[str, float]:
    """The plant's default noise standard deviations times ``scale``."""
    return {k: v * scale for k, v in plant.default_noise.items()}


def simulate_scenario(
    scenario: Scenario,
    plant: P.Plant | None = None,
    *,
    simulation: dict[str, Any] | None = None,
) -> P.SimulationResult:
    """Simulate a scenario (deterministic for its seed) on ``plant`` (default:
    the nominal plant of ``scenario.plant``); ``simulation``: further keywords
    of ``plants.simulate`` (a family's DAQ card, coloured noise)."""
    plant = nominal_plant(scenario.plant) if plant is None else plant
    loop = (
        {"setpoint": scenario.profile}
        if scenario.loop == "closed"
        else {"u": scenario.profile}
    )
    return P.simulate(
        plant,
        scenario.duration,
        faults=scenario.faults,
        noise=plant_noise(plant, scenario.noise_scale),
        initial=scenario.initial,
        rng=scenario.seed,
        **loop,
        **(simulation or {}),
    )


def observable_mask(
    run: P.SimulationResult, twin: P.SimulationResult, noise: dict[str, float]
) -> np.ndarray:
    """Samples where a measured signal differs from the twin by > 3 noise std."""
    mask = np.zeros(len(run.data), dtype=bool)
    for signal in run.plant.signals:
        diff = np.abs(run.data[signal].to_numpy() - twin.data[signal].to_numpy())
        mask |= diff > 3.0 * noise[signal]
    return mask


def fault_regions(
    run: P.SimulationResult, observable: np.ndarray, plant: str | None = None
) -> list[tuple[int, int]]:
    """Each fault interval, extended by its after-effect: the observable samples
    right after it, bridging gaps of up to ``AFTER_EFFECT_GAP_SECONDS`` (a plant's
    response starts a moment after the fault ends, and a fading difference flickers
    around the 3-sigma line)."""
    time = run.data["time"].to_numpy()
    n = time.size
    name = plant or run.plant.name
    step = float(time[1] - time[0]) if n > 1 else 1.0
    gap = round(AFTER_EFFECT_GAP_SECONDS.get(name, 0.0) / step)
    regions = []
    for fault in run.labels["faults"]:
        spans = fault.get("intervals") or [(fault["start"], fault["end"])]
        for start, end in spans:
            end = time[-1] + 1 if end is None else end
            i0 = int(np.searchsorted(time, start - 1e-9))
            i1 = int(np.searchsorted(time, end - 1e-9))
            while i1 < n:
                ahead = np.flatnonzero(observable[i1 : i1 + gap + 1])
                if not ahead.size:
                    break
                i1 += int(ahead[0]) + 1
            if i1 > i0:
                regions.append((i0, i1))
    return merge_intervals(regions)


def run_scenario(
    scenario: Scenario,
    plant: P.Plant | None = None,
    *,
    simulation: dict[str, Any] | None = None,
) -> ScenarioRun:
    """Simulate a scenario and, if it has faults, its fault-free twin (on
    ``plant``, default the nominal plant; ``simulation`` as in
    :func:`simulate_scenario`)."""
    run = simulate_scenario(scenario, plant, simulation=simulation)
    plant = run.plant
    if not scenario.faults:
        return ScenarioRun(scenario, run, None, np.zeros(len(run.data), dtype=bool), [])
    twin = run.fault_free()
    observable = observable_mask(run, twin, plant_noise(plant, scenario.noise_scale))
    return ScenarioRun(
        scenario, run, twin, observable, fault_regions(run, observable, scenario.plant)
    )


# ---------------------------------------------------------------------------
# the fault catalogue
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class FaultType:
    """One fault type of the plant lab, as the studies inject it.

    Attributes
    ----------
    name : str
        Its name in the held-out families' runs.
    loops : {"open", "closed", "both"}
        The loops it is injected in.
    make : callable
        ``make(start, duration) -> Fault``.
    suite_name : str
        Its name in the scenario suite's runs.
    studies : frozenset of {"suite", "families"}
        The studies that inject it.
    """

    name: str
    loops: str
    make: Callable[[float, float], P.Fault]
    suite_name: str
    studies: frozenset[str] = frozenset({"suite", "families"})


_SUITE = frozenset({"suite"})
_FAMILIES = frozenset({"families"})


def fault_catalogue(plant: str, span: float, scale: float = 1.0) -> list[FaultType]:
    """Every fault type of a plant, in the order the studies inject them.

    Parameters
    ----------
    plant : {"motor", "tank"}
    span : float
        Range of the controlled signal's levels (rpm or cm); sensor biases are a
        fraction of it.
    scale : float
        Fault sizes relative to the suite's (the held-out families use 0.8-1.2).
    """
    s = scale
    if plant == "motor":
        return [
            FaultType(
                "actuator-disconnection",
                "both",
                lambda a, d: P.ActuatorDisconnection(start=a, duration=d),
                "actuator-disconnection",
            ),
            FaultType(
                "actuator-offset",
                "both",
                lambda a, d: P.ActuatorOffset(offset=-1.0 * s, start=a, duration=d),
                "actuator-offset",
            ),
            FaultType(
                "actuator-loss",
                "both",
                lambda a, d: P.ActuatorGain(gain=1 - 0.3 * s, start=a, duration=d),
                "actuator-loss-30",
            ),
            FaultType(
                "speed-disconnection",
                "both",
                lambda a, d: P.SensorDisconnection(signal="speed", start=a, duration=d),
                "speed-disconnection",
            ),
            FaultType(
                "current-disconnection",
                "open",
                lambda a, d: P.SensorDisconnection(
                    signal="current", start=a, duration=d
                ),
                "current-disconnection",
            ),
            FaultType(
                "speed-bias-5pct",
                "both",
                lambda a, d: P.SensorBias(
                    signal="speed", bias=0.05 * span * s, start=a, duration=d
                ),
                "speed-bias-5pct",
            ),
            FaultType(
                "speed-bias-20pct",
                "closed",
                lambda a, d: P.SensorBias(
                    signal="speed", bias=-0.2 * span * s, start=a, duration=d
                ),
                "speed-bias-20pct",
                _SUITE,
            ),
            FaultType(
                "current-bias",
                "open",
                lambda a, d: P.SensorBias(
                    signal="current", bias=0.03 * s, start=a, duration=d
                ),
                "current-bias",
            ),
            FaultType(
                "speed-drift",
                "both",
                lambda a, d: P.SensorDrift(
                    signal="speed", slope=8.0 * s, start=a, duration=d
                ),
                "speed-drift-slow",
            ),
            FaultType(
                "speed-gain",
                "both",
                lambda a, d: P.SensorGain(
                    signal="speed", gain=1 + 0.05 * s, start=a, duration=d
                ),
                "speed-gain",
            ),
            FaultType(
                "load",
                "both",
                lambda a, d: P.LoadDisturbance(amount=0.004 * s, start=a, duration=d),
                "load",
            ),
            FaultType(
                "speed-pulses",
                "both",
                lambda a, d: P.SensorPulses(
                    signal="speed",
                    pulses=(
                        (a, 0.4, 70.0 * s),
                        (a + 1.5, 0.4, -90.0 * s),
                        (a + 3.0, 0.4, 110.0 * s),
                    ),
                ),
                "speed-pulses",
                _FAMILIES,
            ),
        ]
    return [
        FaultType(
            "pump-disconnection",
            "both",
            lambda a, d: P.ActuatorDisconnection(start=a, duration=d),
            "pump-disconnection",
        ),
        FaultType(
            "pump-offset",
            "both",
            lambda a, d: P.ActuatorOffset(offset=-0.8 * s, start=a, duration=d),
            "pump-offset",
        ),
        FaultType(
            "pump-loss",
            "both",
            lambda a, d: P.ActuatorGain(gain=1 - 0.3 * s, start=a, duration=d),
            "pump-loss-30",
        ),
        FaultType(
            "level-disconnection",
            "both",
            lambda a, d: P.SensorDisconnection(signal="level", start=a, duration=d),
            "level-disconnection",
        ),
        FaultType(
            "flow-disconnection",
            "open",
            lambda a, d: P.SensorDisconnection(signal="flow", start=a, duration=d),
            "flow-disconnection",
        ),
        FaultType(
            "level-bias-5pct",
            "both",
            lambda a, d: P.SensorBias(
                signal="level", bias=0.05 * span * s, start=a, duration=d
            ),
            "level-bias-5pct",
        ),
        FaultType(
            "flow-bias",
            "both",
            lambda a, d: P.SensorBias(
                signal="flow", bias=0.25 * s, start=a, duration=d
            ),
            "flow-bias",
        ),
        FaultType(
            "level-drift",
            "both",
            lambda a, d: P.SensorDrift(
                signal="level", slope=0.005 * s, start=a, duration=d
            ),
            "level-drift-slow",
        ),
        FaultType(
            "outflow-leak",
            "closed",
            lambda a, d: P.LoadDisturbance(amount=0.3 * s, start=a, duration=d),
            "outflow-leak",
        ),
    ]


# ---------------------------------------------------------------------------
# scoring
# ---------------------------------------------------------------------------


def score_run(run: ScenarioRun, alarm: np.ndarray) -> dict[str, Any]:
    """Metrics of one alarm signal on one scenario run.

    Returns
    -------
    dict
        Counts (so that pooled rates can be formed) and per-run rates:
        ``n_transient, fa_transient, n_elsewhere, fa_elsewhere, n_observable,
        detected_observable, observable_faults, faults_without_alarm, fragments,
        delays`` (seconds from the first observable sample to the first alarm, per
        observable fault) and ``isas``.
    """
    data = run.data
    time = data["time"].to_numpy()
    n = time.size
    alarm = np.asarray(alarm, dtype=bool)
    in_fault = np.zeros(n, dtype=bool)
    for start, end in run.fault_regions:
        in_fault[start:end] = True
    transient = np.zeros(n, dtype=bool)
    for change in run.run.labels.get("operating_changes", []):
        transient |= (time >= change) & (
            time < change + TRANSIENT_SECONDS[run.scenario.plant]
        )
    normal = ~in_fault
    fragments, delays, missed, n_faults = [], [], 0, 0
    for start, end in run.fault_regions:
        observed = run.observable[start:end]
        if not observed.any():
            continue
        n_faults += 1
        inside = alarm[start:end]
        if not inside.any():
            missed += 1
        # alarm fragments overlapping the region
        edges = np.diff(np.concatenate([[0], inside.astype(np.int8), [0]]))
        fragments.append(int((edges == 1).sum()))
        first_observable = int(np.flatnonzero(observed)[0])
        after = np.flatnonzero(inside[first_observable:])
        if after.size:
            delays.append(float(after[0]) * float(time[1] - time[0]))
    observable = run.observable & in_fault
    return {
        "n_transient": int((normal & transient).sum()),
        "fa_transient": int((alarm & normal & transient).sum()),
        "n_elsewhere": int((normal & ~transient).sum()),
        "fa_elsewhere": int((alarm & normal & ~transient).sum()),
        "n_observable": int(observable.sum()),
        "detected_observable": int((alarm & observable).sum()),
        "observable_faults": n_faults,
        "faults_without_alarm": missed,
        "fragments": fragments,
        "delays": delays,
        "isas": float(alarm.sum()),
    }


def pooled_scores(rows: list[dict[str, Any]]) -> pd.DataFrame:
    """Pool per-run counts into the suite's metrics, per detector (and per plant)."""
    frame = pd.DataFrame(rows)
    out = []
    for (detector, plant), group in list(frame.groupby(["detector", "plant"])) + [
        ((d, "all"), g) for d, g in frame.groupby("detector")
    ]:
        fragments = [f for fs in group["fragments"] for f in fs]
        delays = [d for ds in group["delays"] for d in ds]
        out.append(
            {
                "detector": detector,
                "plant": plant,
                "far_transient": group.fa_transient.sum()
                / max(group.n_transient.sum(), 1),
                "far_elsewhere": group.fa_elsewhere.sum()
                / max(group.n_elsewhere.sum(), 1),
                "detection_rate": group.detected_observable.sum()
                / max(group.n_observable.sum(), 1),
                "observable_faults": int(group.observable_faults.sum()),
                "faults_without_alarm": int(group.faults_without_alarm.sum()),
                "fragments_per_fault": float(np.sum(fragments))
                / max(len(fragments), 1),
                "mean_delay_s": float(np.mean(delays)) if delays else None,
                "isas": float(group.isas.sum()),
            }
        )
    return pd.DataFrame(out).sort_values(["plant", "detector"]).reset_index(drop=True)
