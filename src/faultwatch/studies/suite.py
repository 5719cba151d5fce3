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

The scenarios, their scoring and the fault catalogue are in
:mod:`faultwatch.studies.scenarios` (shared with the held-out families).

May import: NumPy, pandas, :mod:`faultwatch.plants`, :mod:`faultwatch.kalman`,
:mod:`faultwatch.monitor`, :mod:`faultwatch.residual`, :mod:`faultwatch.wavelets`,
:mod:`faultwatch.stats`, :mod:`faultwatch.plotting`, :mod:`faultwatch.report`,
:mod:`faultwatch.studies.scenarios` and :mod:`faultwatch.studies.families`; never
:mod:`faultwatch.cli`. Nothing in the library imports this module.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pandas as pd

from .. import plants as P
from .scenarios import (
    TARGETS,
    Scenario,
    fault_catalogue,
    nominal_plant,
    plant_noise,
    pooled_scores,
    run_scenario,
    score_run,
)

__all__ = [
    "build_suite",
    "detector_alarms",
    "fit_detectors",
    "run_suite",
    "training_runs",
]

SPEED_LEVELS = (600.0, 800.0, 1000.0, 1112.0, 1300.0, 1440.0)  # rpm, closed loop
VOLT_LEVELS = (3.0, 4.0, 5.0, 6.0, 7.0, 8.0)  # V, open loop motor
LEVEL_LEVELS = (4.0, 5.0, 6.0, 7.5, 9.0, 10.0)  # cm, closed loop tank
PUMP_LEVELS = (6.5, 7.0, 7.5, 8.0, 8.5)  # V, open loop tank
NOISE_SCALES = (0.7, 1.0, 1.4)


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
        plant = nominal_plant(plant_name)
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
                    noise=plant_noise(plant, scale),
                    initial="steady",
                    rng=seed + k,
                )
            )
        runs.append(
            P.simulate(
                plant,
                long / 2,
                u=_steps(volts, dwell, long / 2, seed + 10),
                noise=plant_noise(plant, 1.0),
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
                noise=plant_noise(plant, 1.0),
                rng=seed + 11,
            )
        )
        nominal = [
            P.simulate(
                plant,
                long / 4,
                setpoint=P.constant(nominal_sp),
                initial="steady",
                noise=plant_noise(plant, 1.0),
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
    motor_faults = [
        (fault.suite_name, fault.make, fault.loops)
        for fault in fault_catalogue("motor", speed_range)
        if "suite" in fault.studies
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
    motor_makers = {name: make for name, make, _ in motor_faults}
    for name in ("speed-bias-5pct", "actuator-loss-30", "speed-disconnection"):
        make = motor_makers[name]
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
    tank_faults = [
        (fault.suite_name, fault.make, fault.loops)
        for fault in fault_catalogue("tank", level_range)
        if "suite" in fault.studies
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
