"""Development scenarios for the plant gaps of issue 24 (item 6), and their scoring.

Independent plant runs measured the recommended (Kalman) detector short of two
targets: a slow flow-sensor drift in the closed-loop tank raised several alarms
with a long delay, open-loop motor transients false-alarmed, and closed-loop
motor faults were detected on fewer of their observable samples. The scenario
suite and the families have none of these: no flow-sensor drift at all, open-loop
motor inputs only as steps between the suite's six levels, closed-loop motor
faults only at the catalogue's sizes. :func:`gap_scenarios` makes runs that
resemble them, in three groups:

- ``tank-flow-drift``: closed-loop tank, flow-sensor drifts of 0.0005-0.003
  L/min/s (the 3-sigma line of the 0.05 L/min flow noise is reached after 50-300
  s) at low, middle and high levels, one with a set-point step during the drift,
  one at high noise;
- ``motor-open-transients``: open-loop motor runs without faults, input steps of
  0.25-5 V, levels between the suite's, input ramps of 1-20 V/s, short dwells, and
  two records that start from rest;
- ``motor-closed-small``: closed-loop motor faults at half and a quarter of the
  catalogue's sizes, at several speeds, also during set-point steps.

:func:`run_gaps` fits the detector on the scenario suite's envelope training runs
(:func:`faultwatch.studies.suite.training_runs`, nominal plants), scores every run
with the suite's scoring (:func:`~faultwatch.studies.scenarios.score_run`) and pools
per group (``plant`` column = group) and over all groups. These runs are
development data: they were made to reproduce the symptoms and are used to choose.

``python -m faultwatch.studies.gaps OUT [--quick] [--param name=value ...]``;
with ``--sources`` also the suite (Kalman only) and the four families in both
training settings (:func:`run_sources`: one row per source, the targets each meets,
the table the session-10 rule of docs/detector.md is applied to).

May import: NumPy, pandas, :mod:`faultwatch.plants`, :mod:`faultwatch.kalman`,
:mod:`faultwatch.studies.scenarios`, :mod:`faultwatch.studies.suite` and
:mod:`faultwatch.studies.families`; never
:mod:`faultwatch.cli`. Nothing in the library imports this module.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import plants as P
from .scenarios import (
    TARGETS,
    Scenario,
    fault_catalogue,
    pooled_scores,
    run_scenario,
    score_run,
)
from .suite import SPEED_LEVELS, training_runs

__all__ = [
    "GROUPS",
    "POOLED_DELAY_S",
    "gap_scenarios",
    "group_of",
    "interpolated",
    "main",
    "meets",
    "run_gaps",
    "run_sources",
    "run_suite_kalman",
    "source_table",
]

#: The development groups, in order.
GROUPS = ("tank-flow-drift", "motor-open-transients", "motor-closed-small")


def interpolated(points: Sequence[tuple[float, float]]) -> P.Profile:
    """A profile through ``(time, value)`` knots, linear between them (ramps), the
    last value held after the last knot."""
    times = np.asarray([p[0] for p in points], dtype=float)
    values = np.asarray([p[1] for p in points], dtype=float)

    def profile(t: np.ndarray) -> np.ndarray:
        return np.interp(t, times, values)

    return P.as_profile(profile)


def _tank_flow_drift(seed: int) -> list[Scenario]:
    runs = []
    cases = [
        # (level cm, slope L/min/s, start s, noise, set-point step (time, level))
        (4.0, 0.001, 200.0, 1.0, None),
        (6.0, 0.0005, 150.0, 1.0, None),
        (6.0, 0.002, 200.0, 1.0, None),
        (9.0, 0.001, 200.0, 1.0, None),
        (10.0, 0.003, 250.0, 1.0, None),
        (5.0, -0.001, 200.0, 1.0, None),
        (7.5, 0.001, 200.0, 1.4, None),
        (5.0, 0.001, 150.0, 1.0, (300.0, 7.5)),
    ]
    for k, (level, slope, start, noise, step) in enumerate(cases):
        profile = (
            P.constant(level)
            if step is None
            else P.breakpoints([(0.0, level), (step[0], step[1])])
        )
        name = f"tank-closed-flow-drift-{level:g}cm-{abs(slope) * 1e4:g}e-4"
        if slope < 0:
            name += "-down"
        if step is not None:
            name += "-step"
        runs.append(
            Scenario(
                name=name,
                plant="tank",
                loop="closed",
                duration=start + 400.0,
                profile=profile,
                faults=(
                    P.SensorDrift(
                        signal="flow", slope=slope, start=start, duration=300.0
                    ),
                ),
                noise_scale=noise,
                seed=seed * 1000 + 500 + k,
                description=f"flow drift {slope:g} L/min/s from {start:g} s "
                f"for 300 s at {level:g} cm",
            )
        )
    return runs


def _motor_open_transients(seed: int) -> list[Scenario]:
    rng = np.random.default_rng(seed + 7)

    def steps(levels: Sequence[float], dwell: tuple[float, float]) -> P.Profile:
        t, current, points = 0.0, float(levels[0]), [(0.0, float(levels[0]))]
        t = float(rng.uniform(*dwell))
        while t < 30.0:
            current = float(rng.choice([v for v in levels if v != current]))
            points.append((t, current))
            t += float(rng.uniform(*dwell))
        return P.breakpoints(points)

    def ramps(levels: Sequence[float], rate: float) -> P.Profile:
        t, current, knots = 1.5, float(levels[0]), [(0.0, float(levels[0]))]
        while t < 30.0:
            target = float(rng.choice([v for v in levels if v != current]))
            knots += [(t, current), (t + abs(target - current) / rate, target)]
            t = knots[-1][0] + float(rng.uniform(1.5, 3.0))
            current = target
        return interpolated(knots)

    profiles = {
        "small-steps": steps((5.0, 5.25, 5.5, 5.75, 6.0), (1.0, 3.0)),
        "between-levels": steps((3.5, 4.5, 5.5, 6.5, 7.5), (1.0, 3.0)),
        "large-steps": steps((3.0, 8.0), (1.5, 3.0)),
        "short-dwell": steps((3.0, 4.0, 5.0, 6.0, 7.0, 8.0), (0.3, 1.0)),
        "ramps-1Vps": ramps((3.0, 5.0, 8.0), 1.0),
        "ramps-4Vps": ramps((3.0, 5.5, 8.0), 4.0),
        "ramps-20Vps": ramps((3.0, 6.0, 8.0), 20.0),
    }
    runs = [
        Scenario(
            name=f"motor-open-free-{key}",
            plant="motor",
            loop="open",
            duration=30.0,
            profile=profile,
            noise_scale=noise,
            seed=seed * 1000 + 600 + k,
            description=f"open-loop input {key}, no fault",
        )
        for k, ((key, profile), noise) in enumerate(
            zip(profiles.items(), (1.0, 1.0, 1.0, 1.4, 1.0, 0.7, 1.0), strict=True)
        )
    ]
    # open-loop records that start from rest (the training's start-up is closed
    # loop only)
    for k, (key, profile) in enumerate(
        (
            ("rest-6V", P.constant(6.0)),
            ("rest-steps", P.breakpoints([(0.0, 5.0), (3.0, 7.0), (6.0, 3.0)])),
        )
    ):
        runs.append(
            Scenario(
                name=f"motor-open-free-{key}",
                plant="motor",
                loop="open",
                duration=15.0,
                profile=profile,
                initial="rest",
                seed=seed * 1000 + 650 + k,
                description=f"open-loop input {key} from rest, no fault",
            )
        )
    return runs


def _motor_closed_small(seed: int) -> list[Scenario]:
    rng = np.random.default_rng(seed + 11)
    span = SPEED_LEVELS[-1] - SPEED_LEVELS[0]
    runs = []
    k = 0
    for scale in (0.5, 0.25):
        for fault in fault_catalogue("motor", span, scale=scale):
            if fault.loops == "open" or "families" not in fault.studies:
                continue
            if fault.name in ("actuator-disconnection", "speed-disconnection"):
                continue  # no size
            level = float(rng.choice(SPEED_LEVELS))
            start = float(np.round(rng.uniform(6, 10), 2))
            length = float(np.round(rng.uniform(3, 7), 2))
            runs.append(
                Scenario(
                    name=f"motor-closed-small-{fault.name}-x{scale:g}",
                    plant="motor",
                    loop="closed",
                    duration=20.0,
                    profile=P.constant(level),
                    faults=(fault.make(start, length),),
                    noise_scale=float(rng.choice((0.7, 1.0, 1.4))),
                    seed=seed * 1000 + 700 + k,
                    description=f"{fault.name} x{scale:g} at {level:g} rpm from "
                    f"{start:g} s for {length:g} s",
                )
            )
            k += 1
    for scale, name in ((0.5, "actuator-loss"), (0.5, "speed-bias-5pct")):
        make = {f.name: f.make for f in fault_catalogue("motor", span, scale=scale)}
        start = float(np.round(rng.uniform(7, 9), 2))
        points = [(0.0, 1000.0), (3.0, 1300.0), (6.5, 800.0), (11.0, 1112.0)]
        runs.append(
            Scenario(
                name=f"motor-closed-small-tracking-{name}-x{scale:g}",
                plant="motor",
                loop="closed",
                duration=20.0,
                profile=P.breakpoints(points),
                faults=(make[name](start, 5.0),),
                seed=seed * 1000 + 700 + k,
                description=f"{name} x{scale:g} during set-point steps",
            )
        )
        k += 1
    return runs


def gap_scenarios(seed: int = 0, *, groups: Sequence[str] = GROUPS) -> list[Scenario]:
    """The development scenarios of the three gaps (see the module docstring)."""
    makers = {
        "tank-flow-drift": _tank_flow_drift,
        "motor-open-transients": _motor_open_transients,
        "motor-closed-small": _motor_closed_small,
    }
    return [s for g in groups for s in makers[g](seed)]


def group_of(scenario: Scenario) -> str:
    """The gap group a scenario belongs to."""
    if scenario.plant == "tank":
        return "tank-flow-drift"
    return "motor-open-transients" if scenario.loop == "open" else "motor-closed-small"


def _fit(
    plant: str, params: dict[str, Any], scale: float, factory: Callable | None
) -> Any:
    from ..kalman import KalmanMonitor

    envelope = training_runs(scale=scale, plants=(plant,))[plant]["envelope"]
    runs = [
        r.data.drop(columns=["time", "setpoint"], errors="ignore") for r in envelope
    ]
    if factory is not None:
        return factory(plant).fit(runs)
    return KalmanMonitor(inputs=["u_cmd"], **params).fit(runs)


def run_gaps(
    out: Any = None,
    *,
    params: dict[str, Any] | None = None,
    groups: Sequence[str] = GROUPS,
    seed: int = 0,
    quick: bool = False,
    factory: Callable[[str], Any] | None = None,
    progress: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Fit the Kalman detector (``params`` over the defaults, or ``factory(plant)``)
    on the suite's envelope runs and score it on :func:`gap_scenarios`.

    Parameters
    ----------
    out : path, optional
        Folder for ``gaps.csv`` (pooled per group and ``all``) and
        ``gaps_runs.csv`` (per run).
    params : dict, optional
        ``KalmanMonitor`` parameters over ``inputs=["u_cmd"]``.
    groups : sequence of str
    seed : int
    quick : bool
        Half-length training runs (for tests).
    factory : callable, optional
        ``factory(plant) -> detector`` (unfitted), instead of ``params``.
    progress : callable

    Returns
    -------
    dict
        ``"table"`` (pooled), ``"runs"`` (per-run rows).
    """
    params = dict(params or {})
    scenarios = gap_scenarios(seed, groups=groups)
    models: dict[str, Any] = {}
    rows = []
    for i, scenario in enumerate(scenarios, 1):
        if scenario.plant not in models:
            progress(f"fitting the {scenario.plant}")
            models[scenario.plant] = _fit(
                scenario.plant, params, 0.5 if quick else 1.0, factory
            )
        progress(f"[{i}/{len(scenarios)}] {scenario.name}")
        run = run_scenario(scenario)
        frame = run.data.drop(columns=["time", "setpoint"], errors="ignore")
        alarm = models[scenario.plant].evaluate(frame).alarm
        rows.append(
            {
                "run": scenario.name,
                "plant": group_of(scenario),
                "loop": scenario.loop,
                "detector": "kalman",
                **score_run(run, alarm),
            }
        )
    table = pooled_scores(rows)
    runs = pd.DataFrame(rows)
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        table.to_csv(out / "gaps.csv", index=False)
        runs.assign(
            fragments=runs.fragments.map(str),
            delays=runs.delays.map(lambda d: ";".join(f"{x:g}" for x in d)),
        ).to_csv(out / "gaps_runs.csv", index=False)
    return {"table": table, "runs": runs}


def run_suite_kalman(
    params: dict[str, Any] | None = None,
    *,
    seed: int = 0,
    quick: bool = False,
    progress: Callable[[str], None] = print,
) -> dict[str, Any]:
    """The scenario suite (:func:`faultwatch.studies.suite.build_suite`, its
    training runs and scoring) for the Kalman detector alone, with ``params`` over
    the defaults: the ``recommended`` rows of ``faultwatch experiment suite``."""
    from ..kalman import KalmanMonitor
    from .suite import build_suite

    training = training_runs(scale=0.5 if quick else 1.0)
    models = {}
    for plant in ("motor", "tank"):
        progress(f"fitting the {plant}")
        runs = [
            r.data.drop(columns=["time", "setpoint"], errors="ignore")
            for r in training[plant]["envelope"]
        ]
        models[plant] = KalmanMonitor(inputs=["u_cmd"], **dict(params or {})).fit(runs)
    rows = []
    scenarios = build_suite(seed, quick=quick)
    for i, scenario in enumerate(scenarios, 1):
        progress(f"[{i}/{len(scenarios)}] {scenario.name}")
        run = run_scenario(scenario)
        frame = run.data.drop(columns=["time", "setpoint"], errors="ignore")
        alarm = models[scenario.plant].evaluate(frame).alarm
        rows.append(
            {
                "run": scenario.name,
                "plant": scenario.plant,
                "loop": scenario.loop,
                "detector": "kalman",
                **score_run(run, alarm),
            }
        )
    return {"table": pooled_scores(rows), "runs": pd.DataFrame(rows)}


#: The pooled delay target of issue 24 (both plants), beside the per-plant ones.
POOLED_DELAY_S = 0.5


def meets(row: pd.Series) -> dict[str, bool]:
    """Which of the six targets a pooled row meets (the ``all`` row: mean delay
    at most :data:`POOLED_DELAY_S`; a plant's row: its own delay target)."""
    delay = TARGETS["mean_delay_s"]
    limit = delay.get(row["plant"], POOLED_DELAY_S)
    mean_delay = row["mean_delay_s"]
    return {
        "far_transient": row["far_transient"] <= TARGETS["far_transient"],
        "far_elsewhere": row["far_elsewhere"] <= TARGETS["far_elsewhere"],
        "detection_rate": row["detection_rate"] >= TARGETS["detection_rate"],
        "faults_without_alarm": row["faults_without_alarm"]
        <= TARGETS["faults_without_alarm"],
        "fragments_per_fault": row["fragments_per_fault"]
        <= TARGETS["fragments_per_fault"],
        "mean_delay_s": bool(
            mean_delay is None or pd.isna(mean_delay) or mean_delay <= limit
        ),
    }


def source_table(
    suite_runs: pd.DataFrame | None,
    family_runs: pd.DataFrame | None,
    gap_runs: pd.DataFrame | None,
) -> pd.DataFrame:
    """One pooled row (both plants) per source: the suite, each family in each
    training setting, the gap scenarios; with the targets each meets."""
    parts = []
    if suite_runs is not None:
        parts.append(("suite", suite_runs))
    if family_runs is not None:
        for (family, training), group in family_runs.groupby(
            ["family", "training"], sort=False
        ):
            parts.append((f"{family}/{training}", group))
    if gap_runs is not None:
        parts.append(("gaps", gap_runs))
    out = []
    for name, group in parts:
        rows = group.assign(detector="kalman").to_dict("records")
        table = pooled_scores(rows)
        row = table[table.plant == "all"].iloc[0]
        ok = meets(row)
        out.append(
            {
                "source": name,
                **{k: row[k] for k in ok},
                "met": "".join("1" if v else "0" for v in ok.values()),
            }
        )
    return pd.DataFrame(out)


def run_sources(
    out: Any,
    *,
    params: dict[str, Any] | None = None,
    quick: bool = False,
    progress: Callable[[str], None] = print,
) -> pd.DataFrame:
    """Every source of the session-10 rule for one candidate (``params`` over the
    Kalman defaults): the suite, the four families in both training settings
    (:func:`faultwatch.studies.families.run_families`) and the gap scenarios.
    Writes ``OUT/sources.csv`` and the per-run rows of each; returns the table of
    :func:`source_table`."""
    from .families import run_families

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    params = dict(params or {})
    progress("the scenario suite (Kalman only)")
    suite = run_suite_kalman(params, quick=quick, progress=progress)["runs"]
    progress("the four families")
    families = pd.DataFrame(
        run_families(
            out / "families",
            detectors=("kalman",),
            params={"kalman": params},
            quick=quick,
            progress=progress,
        )["rows"]
    )
    progress("the gap scenarios")
    gaps = run_gaps(out / "gaps", params=params, quick=quick, progress=progress)
    table = source_table(suite, families, gaps["runs"])
    for name, frame in (("suite_runs.csv", suite),):
        frame.assign(
            fragments=frame.fragments.map(str),
            delays=frame.delays.map(lambda d: ";".join(f"{x:g}" for x in d)),
        ).to_csv(out / name, index=False)
    table.to_csv(out / "sources.csv", index=False)
    return table


def main(argv: Sequence[str] | None = None) -> None:
    """Command line: ``python -m faultwatch.studies.gaps OUT``."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--groups", default=",".join(GROUPS))
    parser.add_argument(
        "--param",
        action="append",
        default=[],
        help="a KalmanMonitor parameter as name=JSON value (repeatable)",
    )
    parser.add_argument(
        "--sources",
        action="store_true",
        help="also the suite (Kalman only) and the four families, both trainings: "
        "OUT/sources.csv, one row per source with the targets met",
    )
    args = parser.parse_args(argv)
    params = {}
    for item in args.param:
        name, value = item.split("=", 1)
        params[name] = json.loads(value)
    if args.sources:
        table = run_sources(args.out, params=params, quick=args.quick)
        with pd.option_context("display.width", 200, "display.max_columns", 20):
            print(table)
        return
    result = run_gaps(
        args.out, params=params, groups=args.groups.split(","), quick=args.quick
    )
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print(result["table"].drop(columns=["detector", "isas"]))
        print(
            result["runs"][
                [
                    "run",
                    "fa_transient",
                    "n_transient",
                    "fa_elsewhere",
                    "n_observable",
                    "detected_observable",
                    "fragments",
                    "delays",
                ]
            ].to_string()
        )


if __name__ == "__main__":
    main()
