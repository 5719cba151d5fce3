"""A labelled scenario suite on the plant lab, and its scoring.

:func:`build_suite` makes a seeded, reproducible suite of runs of both plants, open
and closed loop, with every fault type at several sizes (small ones included),
fault times and durations, set-point levels and long fault-free runs with many
set-point changes; :func:`training_runs` makes the fault-free training runs (one
at the nominal point, and an envelope set covering every level, step size and
direction, a cold start and the range of noise levels).

Some faults are invisible by design (a closed loop compensates an actuator offset
in a fraction of a second). Each faulty run is therefore simulated again without
its fault, with the same noise; the **observable** samples are those where a
measured signal differs from its fault-free twin by more than 3 noise standard
deviations. Detection is scored on observable samples; fault samples that are not
observable count neither as misses nor as false alarms. A fault's effect can
outlast it (a plant recovering after an actuator fault); observable samples right
after a fault (until the twin is matched again) belong to that fault.

:func:`run_suite` runs the suite and writes its report (``faultwatch experiment
suite``, :mod:`faultwatch.cli.lab`).

Moved from ``faultwatch.scenarios`` (kept one release as a re-export).
May import: numpy, pandas and any library module of faultwatch (``plants``,
``monitor``, ``residual``, ``wavelets``, ``stats``, ``plotting``, ``report``);
never :mod:`faultwatch.cli`. Nothing in the library imports this module.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from .. import plants as P
from ..metrics import merge_intervals

__all__ = [
    "Scenario",
    "ScenarioRun",
    "build_suite",
    "observable_mask",
    "score_run",
    "training_runs",
]

TRANSIENT_SECONDS = {"motor": 1.0, "tank": 25.0}
#: a fault's after-effect may start a moment after its end (the plant's fastest lag:
#: the motor's electrical time constant, the tank's 0.5 s pump lag), or flicker below
#: the 3-sigma line while it fades: gaps up to this long are bridged (seconds)
AFTER_EFFECT_GAP_SECONDS = {"motor": 0.05, "tank": 0.5}
SPEED_LEVELS = (600.0, 800.0, 1000.0, 1112.0, 1300.0, 1440.0)  # rpm, closed loop
VOLT_LEVELS = (3.0, 4.0, 5.0, 6.0, 7.0, 8.0)  # V, open loop motor
LEVEL_LEVELS = (4.0, 5.0, 6.0, 7.5, 9.0, 10.0)  # cm, closed loop tank
PUMP_LEVELS = (6.5, 7.0, 7.5, 8.0, 8.5)  # V, open loop tank
NOISE_SCALES = (0.7, 1.0, 1.4)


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


def _plant(name: str) -> P.Plant:
    return P.DCMotor() if name == "motor" else P.TankProcess()


def _noise(plant: P.Plant, scale: float) -> dict[str, float]:
    return {k: v * scale for k, v in plant.default_noise.items()}


def simulate_scenario(scenario: Scenario) -> P.SimulationResult:
    """Simulate a scenario (deterministic for its seed)."""
    plant = _plant(scenario.plant)
    loop = (
        {"setpoint": scenario.profile}
        if scenario.loop == "closed"
        else {"u": scenario.profile}
    )
    return P.simulate(
        plant,
        scenario.duration,
        faults=scenario.faults,
        noise=_noise(plant, scenario.noise_scale),
        initial=scenario.initial,
        rng=scenario.seed,
        **loop,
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


def _regions(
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


def run_scenario(scenario: Scenario) -> ScenarioRun:
    """Simulate a scenario and, if it has faults, its fault-free twin."""
    run = simulate_scenario(scenario)
    plant = run.plant
    if not scenario.faults:
        return ScenarioRun(scenario, run, None, np.zeros(len(run.data), dtype=bool), [])
    twin = run.fault_free()
    observable = observable_mask(run, twin, _noise(plant, scenario.noise_scale))
    return ScenarioRun(
        scenario, run, twin, observable, _regions(run, observable, scenario.plant)
    )


def _steps(
    levels: Sequence[float],
    dwell: tuple[float, float],
    duration: float,
    seed: int,
    start: float = 0.0,
) -> P.Profile:
    """Random set-point steps visiting ``levels`` (every step size and direction)."""
    rng = np.random.default_rng(seed)
    points = [(0.0, float(levels[len(levels) // 2]))]
    t = start if start > 0 else float(rng.uniform(*dwell))
    current = points[0][1]
    while t < duration:
        choices = [v for v in levels if v != current]
        current = float(rng.choice(choices))
        points.append((t, current))
        t += float(rng.uniform(*dwell))
    return P.breakpoints(points)


def training_runs(
    seed: int = 1000, *, scale: float = 1.0, plants: Sequence[str] = ("motor", "tank")
) -> dict[str, dict[str, list[P.SimulationResult]]]:
    """Fault-free training runs of each plant: ``nominal`` and ``envelope``.

    The envelope set covers what the suite visits: closed loop over every set-point
    level with steps of every size in both directions, open loop over the input
    levels, a cold start from rest, and the three noise levels.
    """
    out: dict[str, dict[str, list[P.SimulationResult]]] = {}
    for plant_name in plants:
        plant = _plant(plant_name)
        long = (240.0 if plant_name == "motor" else 2400.0) * scale
        dwell = (1.0, 4.0) if plant_name == "motor" else (40.0, 120.0)
        levels = SPEED_LEVELS if plant_name == "motor" else LEVEL_LEVELS
        volts = VOLT_LEVELS if plant_name == "motor" else PUMP_LEVELS
        nominal_sp = 1112.0 if plant_name == "motor" else 5.0
        runs = []
        for k, scale in enumerate(NOISE_SCALES):
            runs.append(
                P.simulate(
                    plant,
                    long / 2,
                    setpoint=_steps(levels, dwell, long / 2, seed + k),
                    noise=_noise(plant, scale),
                    initial="steady",
                    rng=seed + k,
                )
            )
        runs.append(
            P.simulate(
                plant,
                long / 2,
                u=_steps(volts, dwell, long / 2, seed + 10),
                noise=_noise(plant, 1.0),
                initial="steady",
                rng=seed + 10,
            )
        )
        cold = long / 8
        runs.append(
            P.simulate(
                plant,
                cold,
                setpoint=P.constant(nominal_sp),
                initial="rest",
                noise=_noise(plant, 1.0),
                rng=seed + 11,
            )
        )
        nominal = [
            P.simulate(
                plant,
                long / 4,
                setpoint=P.constant(nominal_sp),
                initial="steady",
                noise=_noise(plant, 1.0),
                rng=seed + 12,
            )
        ]
        out[plant_name] = {"nominal": nominal, "envelope": runs}
    return out


def build_suite(seed: int = 0, *, quick: bool = False) -> list[Scenario]:
    """The scenario suite: at least 40 labelled runs (``quick``: a small fixed
    sub-suite).

    Motor runs last 20 s with faults from about 8 s; tank runs 400 s with faults
    from about 200 s; fault-free runs of 120 s (motor) and 900 s (tank) have many
    set-point changes. Sizes include the small ones: 30 % actuator loss, sensor
    bias of 5 % of the signal's range, slow drifts.
    """
    rng = np.random.default_rng(seed)
    scenarios: list[Scenario] = []
    counter = iter(range(10_000))

    def add(
        name,
        plant,
        loop,
        duration,
        profile,
        faults=(),
        noise=1.0,
        initial="steady",
        description="",
    ):
        scenarios.append(
            Scenario(
                name=name,
                plant=plant,
                loop=loop,
                duration=duration,
                profile=profile,
                faults=tuple(faults),
                noise_scale=noise,
                initial=initial,
                seed=seed * 1000 + next(counter),
                description=description,
            )
        )

    def t0(low, high):
        return float(np.round(rng.uniform(low, high), 2))

    def add_fault_runs(plant, faults, duration, starts, durations, levels):
        """One run per fault and loop it applies to; ``levels[loop]`` are the
        constant set-points (closed) or inputs (open) drawn from."""
        for name, make, loops in faults:
            for loop in ("open", "closed"):
                if loops not in ("both", loop):
                    continue
                start, length = t0(*starts), t0(*durations)
                noise = float(rng.choice(NOISE_SCALES))
                profile = P.constant(float(rng.choice(levels[loop])))
                add(
                    f"{plant}-{loop}-{name}",
                    plant,
                    loop,
                    duration,
                    profile,
                    [make(start, length)],
                    noise,
                    description=f"{name} from {start:g} s for {length:g} s",
                )

    # ---- motor ---------------------------------------------------------------
    md = 20.0
    speed_range = SPEED_LEVELS[-1] - SPEED_LEVELS[0]
    motor_faults: list[tuple[str, Callable[[float, float], P.Fault], str]] = [
        (
            "actuator-disconnection",
            lambda s, d: P.ActuatorDisconnection(start=s, duration=d),
            "both",
        ),
        (
            "actuator-offset",
            lambda s, d: P.ActuatorOffset(offset=-1.0, start=s, duration=d),
            "both",
        ),
        (
            "actuator-loss-30",
            lambda s, d: P.ActuatorGain(gain=0.7, start=s, duration=d),
            "both",
        ),
        (
            "speed-disconnection",
            lambda s, d: P.SensorDisconnection(signal="speed", start=s, duration=d),
            "both",
        ),
        (
            "current-disconnection",
            lambda s, d: P.SensorDisconnection(signal="current", start=s, duration=d),
            "open",
        ),
        (
            "speed-bias-5pct",
            lambda s, d: P.SensorBias(
                signal="speed", bias=0.05 * speed_range, start=s, duration=d
            ),
            "both",
        ),
        (
            "speed-bias-20pct",
            lambda s, d: P.SensorBias(
                signal="speed", bias=-0.2 * speed_range, start=s, duration=d
            ),
            "closed",
        ),
        (
            "current-bias",
            lambda s, d: P.SensorBias(signal="current", bias=0.03, start=s, duration=d),
            "open",
        ),
        (
            "speed-drift-slow",
            lambda s, d: P.SensorDrift(signal="speed", slope=8.0, start=s, duration=d),
            "both",
        ),
        (
            "speed-gain",
            lambda s, d: P.SensorGain(signal="speed", gain=1.05, start=s, duration=d),
            "both",
        ),
        (
            "load",
            lambda s, d: P.LoadDisturbance(amount=0.004, start=s, duration=d),
            "both",
        ),
    ]
    add_fault_runs(
        "motor",
        motor_faults,
        md,
        (6, 10),
        (3, 7),
        {"closed": SPEED_LEVELS, "open": VOLT_LEVELS},
    )
    # faults during set-point tracking
    for name, make in [
        ("speed-bias-5pct", motor_faults[5][1]),
        ("actuator-loss-30", motor_faults[2][1]),
        ("speed-disconnection", motor_faults[3][1]),
    ]:
        start, duration = t0(7, 9), t0(3, 5)
        add(
            f"motor-closed-tracking-{name}",
            "motor",
            "closed",
            md,
            _steps(SPEED_LEVELS, (2.0, 4.0), md, int(rng.integers(1 << 30))),
            [make(start, duration)],
            1.0,
            description=f"{name} during set-point steps",
        )
    add(
        "motor-open-intermittent",
        "motor",
        "open",
        md,
        P.constant(6.0),
        [
            P.SensorPulses(
                signal="speed",
                pulses=((5.0, 0.5, 60.0), (9.0, 0.5, 90.0), (13.0, 0.5, 120.0)),
            )
        ],
        description="speed pulses of 60, 90, 120 rpm for 0.5 s at 5, 9, 13 s "
        "(thesis 5.1.4)",
    )
    add(
        "motor-closed-coldstart-bias",
        "motor",
        "closed",
        md,
        P.constant(1112.0),
        [
            P.SensorBias(
                signal="speed", bias=0.05 * speed_range, start=10.0, duration=5.0
            )
        ],
        initial="rest",
        description="cold start, then a 5 % speed bias",
    )
    # long fault-free runs
    add(
        "motor-closed-long-free",
        "motor",
        "closed",
        120.0,
        _steps(SPEED_LEVELS, (1.0, 4.0), 120.0, int(rng.integers(1 << 30))),
        description="120 s, set-point steps every 1-4 s",
    )
    add(
        "motor-open-long-free",
        "motor",
        "open",
        120.0,
        _steps(VOLT_LEVELS, (1.0, 4.0), 120.0, int(rng.integers(1 << 30))),
        noise=1.4,
        description="120 s, input steps every 1-4 s, high noise",
    )
    add(
        "motor-closed-square-free",
        "motor",
        "closed",
        120.0,
        P.square_wave(600.0, 1440.0, 4.0),
        noise=0.7,
        description="120 s square-wave set-point",
    )

    # ---- tank ----------------------------------------------------------------
    td = 400.0
    level_range = LEVEL_LEVELS[-1] - LEVEL_LEVELS[0]
    tank_faults: list[tuple[str, Callable[[float, float], P.Fault], str]] = [
        (
            "pump-disconnection",
            lambda s, d: P.ActuatorDisconnection(start=s, duration=d),
            "both",
        ),
        (
            "pump-offset",
            lambda s, d: P.ActuatorOffset(offset=-0.8, start=s, duration=d),
            "both",
        ),
        (
            "pump-loss-30",
            lambda s, d: P.ActuatorGain(gain=0.7, start=s, duration=d),
            "both",
        ),
        (
            "level-disconnection",
            lambda s, d: P.SensorDisconnection(signal="level", start=s, duration=d),
            "both",
        ),
        (
            "flow-disconnection",
            lambda s, d: P.SensorDisconnection(signal="flow", start=s, duration=d),
            "open",
        ),
        (
            "level-bias-5pct",
            lambda s, d: P.SensorBias(
                signal="level", bias=0.05 * level_range, start=s, duration=d
            ),
            "both",
        ),
        (
            "flow-bias",
            lambda s, d: P.SensorBias(signal="flow", bias=0.25, start=s, duration=d),
            "both",
        ),
        (
            "level-drift-slow",
            lambda s, d: P.SensorDrift(
                signal="level", slope=0.005, start=s, duration=d
            ),
            "both",
        ),
        (
            "outflow-leak",
            lambda s, d: P.LoadDisturbance(amount=0.3, start=s, duration=d),
            "closed",
        ),
    ]
    add_fault_runs(
        "tank",
        tank_faults,
        td,
        (180, 220),
        (60, 120),
        {"closed": LEVEL_LEVELS, "open": PUMP_LEVELS},
    )
    add(
        "tank-closed-tracking-level-bias",
        "tank",
        "closed",
        td,
        _steps(LEVEL_LEVELS, (80.0, 140.0), td, int(rng.integers(1 << 30))),
        [
            P.SensorBias(
                signal="level", bias=0.05 * level_range, start=210.0, duration=80.0
            )
        ],
        description="5 % level bias during set-point steps",
    )
    add(
        "tank-closed-long-free",
        "tank",
        "closed",
        900.0,
        _steps(LEVEL_LEVELS, (40.0, 120.0), 900.0, int(rng.integers(1 << 30))),
        description="900 s, set-point steps every 40-120 s",
    )
    add(
        "tank-open-long-free",
        "tank",
        "open",
        900.0,
        _steps(PUMP_LEVELS, (60.0, 150.0), 900.0, int(rng.integers(1 << 30))),
        noise=1.4,
        description="900 s, pump steps, high noise",
    )
    if quick:
        keep = {
            "motor-open-speed-bias-5pct",
            "motor-closed-actuator-loss-30",
            "motor-closed-tracking-speed-bias-5pct",
            "motor-closed-long-free",
            "tank-closed-pump-disconnection",
            "tank-open-level-bias-5pct",
            "tank-closed-long-free",
        }
        scenarios = [s for s in scenarios if s.name in keep]
    return scenarios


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


# ---------------------------------------------------------------------------
# detectors compared on the suite, and the suite runner
# ---------------------------------------------------------------------------
THESIS_DETECTORS = ("Q_alpha", "T_alpha", "T_comb", "T_vsa", "T_comb_wavelet")
RECOMMENDED = "recommended"
#: The earlier recommended detector (ResidualMonitor), scored beside it.
RESIDUAL = "residual"
_MEASURED = {"motor": ["speed", "current"], "tank": ["level", "flow"]}


def _without_setpoint(frame: pd.DataFrame) -> pd.DataFrame:
    return frame.drop(columns=[c for c in ("time", "setpoint") if c in frame.columns])


def fit_detectors(
    training: dict[str, list[P.SimulationResult]], plant: str
) -> dict[str, Any]:
    """Fit the recommended detector (the Kalman detector, what ``faultwatch fit
    --commands u_cmd`` gives), the earlier residual detector and the thesis' PCA
    on a plant's envelope runs."""
    from ..kalman import KalmanMonitor
    from ..monitor import PCAMonitor
    from ..residual import ResidualMonitor
    from ..wavelets import WaveletDenoiser

    envelope = training["envelope"]
    runs = [_without_setpoint(r.data) for r in envelope]
    recommended = KalmanMonitor(inputs=["u_cmd"]).fit(runs)
    residual = ResidualMonitor(inputs=["u_cmd"]).fit(runs)
    columns = _MEASURED[plant]
    stacked = pd.concat([r.data[columns] for r in envelope], ignore_index=True)
    pca = PCAMonitor(n_components="cpv", confidence=0.95, window=200).fit(stacked)
    denoiser = WaveletDenoiser(sigma_source="record")
    clean = pd.concat(
        [denoiser.fit_transform(r.data[columns]) for r in envelope], ignore_index=True
    )
    pca_wavelet = PCAMonitor(n_components="cpv", confidence=0.95, window=200).fit(clean)
    return {
        "recommended": recommended,
        "residual": residual,
        "pca": pca,
        "pca_wavelet": pca_wavelet,
        "denoiser": denoiser,
        "columns": columns,
    }


def detector_alarms(
    models: dict[str, Any], frame: pd.DataFrame
) -> dict[str, np.ndarray]:
    """Alarm signal of every detector on one run."""
    from ..stats import adaptive_z

    measured = _without_setpoint(frame)
    out = {
        RECOMMENDED: models["recommended"].evaluate(measured).alarm,
        RESIDUAL: models["residual"].evaluate(measured).alarm,
    }
    columns = models["columns"]
    pca = models["pca"]
    t2, q = pca.statistics(frame[columns])
    z = adaptive_z(0.97)
    for name, statistic, kind in (
        ("Q_alpha", "q", "fixed"),
        ("T_alpha", "t2", "fixed"),
        ("T_comb", "t2", "combined"),
        ("T_vsa", "t2", "vsa"),
    ):
        result = pca.evaluate_statistics(
            t2, q, threshold=kind, adaptive_confidence=0.97
        )
        out[name] = result.alarm_q if statistic == "q" else result.alarm_t2
    clean = models["denoiser"].transform(frame[columns])
    t2w, qw = models["pca_wavelet"].statistics(clean)
    out["T_comb_wavelet"] = (
        models["pca_wavelet"]
        .evaluate_statistics(t2w, qw, threshold="combined")
        .alarm_t2
    )
    del z
    return out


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


TARGETS = {
    "far_transient": 0.01,
    "far_elsewhere": 0.005,
    "detection_rate": 0.95,
    "faults_without_alarm": 0,
    "fragments_per_fault": 1.05,
    "mean_delay_s": {"motor": 0.1, "tank": 2.0},
}


def run_suite(
    out: Any,
    *,
    quick: bool = False,
    seed: int = 0,
    families: bool = False,
    progress: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run the scenario suite for every detector; write scores, per-run CSVs, report.

    Parameters
    ----------
    out : path
        Output folder: ``scores.csv``, ``runs.csv``, ``runs/<name>.csv`` (per-run
        alarms of every detector), ``report.html``.
    quick : bool
        The small fixed sub-suite (for tests).
    seed : int
    families : bool
        Also run the held-out families study
        (:func:`faultwatch.studies.families.run_families`, the recommended
        detector, both training settings) into ``out/families`` and report its
        development vs held-out table and their gap beside the suite's.
    progress : callable

    Returns
    -------
    dict
        Paths and the pooled score table (``"table"``); with ``families``, also
        ``"families"`` (that study's table).
    """
    from pathlib import Path

    from ..plotting import monitoring_grid
    from ..report import HtmlReport

    out = Path(out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    progress("simulating the training runs")
    training = training_runs(scale=0.5 if quick else 1.0)
    models = {}
    for plant in ("motor", "tank"):
        progress(f"fitting the detectors of the {plant}")
        models[plant] = fit_detectors(training[plant], plant)
    scenarios = build_suite(seed, quick=quick)
    rows, traces = [], {}
    for i, scenario in enumerate(scenarios, 1):
        progress(f"[{i}/{len(scenarios)}] {scenario.name}")
        run = run_scenario(scenario)
        alarms = detector_alarms(models[scenario.plant], run.data)
        per_run = pd.DataFrame(
            {
                "time": run.data["time"],
                "observable": run.observable.astype(int),
                **{k: v.astype(int) for k, v in alarms.items()},
            }
        )
        per_run.to_csv(out / "runs" / f"{scenario.name}.csv", index=False)
        for detector, alarm in alarms.items():
            score = score_run(run, alarm)
            rows.append(
                {
                    "run": scenario.name,
                    "plant": scenario.plant,
                    "loop": scenario.loop,
                    "detector": detector,
                    **score,
                }
            )
        traces[scenario.name] = (run, alarms)
    table = pooled_scores(rows)
    runs_frame = pd.DataFrame(rows)
    runs_frame.assign(
        fragments=runs_frame.fragments.map(str),
        delays=runs_frame.delays.map(lambda d: ";".join(f"{x:g}" for x in d)),
    ).to_csv(out / "runs.csv", index=False)
    table.to_csv(out / "scores.csv", index=False)
    report = HtmlReport(
        "faultwatch scenario suite",
        subtitle="The recommended detector beside the thesis' detectors",
    )
    report.add_paragraph(
        f"{len(scenarios)} runs of both plants (open and closed loop, every fault "
        "type, small and large faults, set-point tracking, long fault-free runs). "
        "Detection is scored on observable samples (a measured signal differs from the "
        "fault-free twin by more than 3 noise standard deviations). Transients: 1 s "
        "(motor) or 25 s (tank) after an operating change. All detectors are trained "
        "on the same fault-free envelope runs; the thesis' PCA uses the measured "
        "signals, 95 % limits, z = 2.17, a 200-sample window."
    )
    report.add_table(table, caption="Pooled scores per detector and plant", index=False)
    report.add_table(
        pd.DataFrame([{"metric": k, "target": str(v)} for k, v in TARGETS.items()]),
        caption="Targets (issue 4)",
        index=False,
    )
    held_out = None
    if families:
        from .families import run_families

        progress("held-out families (the recommended detector)")
        held_out = run_families(
            out / "families", detectors=("kalman",), quick=quick, progress=progress
        )["table"]
        report.add_heading("Development family vs held-out families", 2)
        report.add_paragraph(
            "Each family is its own plant instance (parameters perturbed 10-20 %) "
            "with its own profiles, levels, noise, fault sizes and fault-free "
            "training runs; methods and defaults were chosen on the development "
            "family only. 'gap' is held-out minus development. Per family: "
            "families/families.csv."
        )
        report.add_table(
            held_out[held_out.family.isin(["development", "held-out", "gap"])],
            caption="The recommended detector: development, held-out (pooled) and "
            "the gap",
            index=False,
        )
    for detector in (RECOMMENDED, RESIDUAL, *THESIS_DETECTORS):
        mine = runs_frame[runs_frame.detector == detector].copy()
        mine["badness"] = (
            mine.fa_elsewhere
            + mine.fa_transient
            + (mine.n_observable - mine.detected_observable)
        )
        worst = mine.sort_values("badness", ascending=False).head(2)
        report.add_heading(f"{detector}: its worst runs", 2)
        for name in worst.run:
            run, alarms = traces[name]
            time = run.data["time"].to_numpy()
            regions = [
                (time[a], time[min(b, len(time) - 1)]) for a, b in run.fault_regions
            ]
            panels = [
                {
                    "name": f"{d} alarm",
                    "statistic": alarms[d].astype(float),
                    "threshold": np.full(len(time), 0.5),
                    "alarm": alarms[d],
                }
                for d in (detector, "observable")
                if d in alarms
            ]
            panels.insert(
                0,
                {
                    "name": "observable",
                    "statistic": run.observable.astype(float),
                    "threshold": np.full(len(time), 0.5),
                    "alarm": run.observable,
                },
            )
            fig = monitoring_grid(
                time, panels[:2], fault_intervals=regions, title=f"{name}: {detector}"
            )
            report.add_figure(fig, caption=f"{name} ({run.scenario.description})")
    report.write(out / "report.html")
    result = {
        "scores": out / "scores.csv",
        "runs": out / "runs.csv",
        "report": out / "report.html",
        "table": table,
    }
    if held_out is not None:
        result["families"] = held_out
    return result
