"""Fresh plant families, held out from every decision (issue 24, item 4).

The held-out families of :mod:`faultwatch.studies.families` were seen while plant
defaults were chosen, so they are no longer a blind test. The families here were
written down (and committed) before any detector was run on them, and are meant
to be scored **once**, after the defaults are final. Besides their own plant
instance, levels, seeds and fault sizes, each differs from every earlier family
in how the data are generated:

- a **profile shape** no earlier family has: ``sweep`` moves its set-points and
  inputs through a frequency sweep (chirp, slow to fast), ``operator`` through a
  staircase of operator moves that overshoot each new level for a moment;
- **coloured noise**: the process disturbance (the motor's load torque, the
  tank's outflow, i.e. an inflow/outflow disturbance) is first-order
  autoregressive with a correlation time of 0.05-10 s instead of white, and one or
  two sensors have correlated noise (tacho ripple, level slosh, current, flow);
- a **coarser DAQ card**: 12 or 13 bits over ±10 V instead of 16;
- **another sample time**: 10 ms (2x the suite's 5 ms) or 2.5 ms (0.5x).

The runs are scored exactly as the families study scores its runs
(:func:`~faultwatch.studies.families.run_families`: each detector fitted on the
family's own fault-free training runs, ``envelope`` and ``envelope+nominal``), and
the table is printed against :data:`~faultwatch.studies.scenarios.TARGETS`.
``python -m faultwatch.studies.fresh OUT [--quick]`` writes ``fresh.csv``,
``fresh.json``, ``fresh_runs.csv`` and ``fresh.png``.

May import: :mod:`faultwatch.studies.families`,
:mod:`faultwatch.studies.scenarios`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .families import Family, run_families
from .scenarios import TARGETS

__all__ = ["FRESH_FAMILIES", "run_fresh", "targets_line"]


def _ar1(ts: float, correlation_time: float) -> float:
    """The lag-one autocorrelation of AR(1) noise with this correlation time."""
    return round(math.exp(-ts / correlation_time), 6)


FRESH_FAMILIES: tuple[Family, ...] = (
    Family(
        "sweep",
        motor={
            "armature_resistance": 1.06,
            "armature_inductance": 1.28,
            "torque_constant": 0.94,
            "motor_inertia": 1.24,
            "load_inertia": 0.93,
            "friction": 1.08,
            "shaft_stiffness": 0.80,
        },
        tank={
            "area": 0.93,
            "valve_coefficient": 1.07,
            "pump_max_flow": 0.95,
            "pump_time_constant": 0.75,
            "pump_deadband": 1.20,
        },
        profile="chirp",
        noise=(0.85, 1.15),
        speed_levels=(560.0, 720.0, 900.0, 1080.0, 1240.0, 1380.0),
        volt_levels=(2.8, 3.9, 5.0, 6.1, 7.3),
        level_levels=(4.4, 5.8, 7.2, 8.6, 9.8),
        pump_levels=(6.7, 7.2, 7.7, 8.3),
        fault_scale=0.85,
        seed=611,
        description=(
            "frequency sweeps; 10 ms sampling, 12-bit card, wandering load "
            "(0.1 s / 10 s), correlated tacho and level noise; smaller faults"
        ),
        simulation={
            "motor": {
                "ts": 0.01,
                "substeps": 20,
                "daq_bits": 12,
                "noise_correlation": {"speed": 0.6, "load_torque": _ar1(0.01, 0.1)},
            },
            "tank": {
                "ts": 0.01,
                "daq_bits": 12,
                "noise_correlation": {"level": 0.8, "outflow": _ar1(0.01, 10.0)},
            },
        },
    ),
    Family(
        "operator",
        motor={
            "armature_resistance": 0.94,
            "armature_inductance": 0.76,
            "torque_constant": 1.05,
            "motor_inertia": 0.93,
            "load_inertia": 1.12,
            "friction": 0.96,
            "shaft_damping": 1.30,
        },
        tank={
            "area": 1.07,
            "valve_coefficient": 0.95,
            "pump_max_flow": 1.13,
            "pump_time_constant": 1.35,
        },
        profile="staircase",
        noise=(0.95, 1.25),
        speed_levels=(640.0, 810.0, 980.0, 1160.0, 1330.0),
        volt_levels=(3.3, 4.4, 5.6, 6.7, 7.7),
        level_levels=(4.8, 6.0, 7.4, 8.8, 10.2),
        pump_levels=(6.9, 7.4, 7.9, 8.4),
        fault_scale=1.1,
        seed=733,
        description=(
            "operator moves that overshoot (faults during them in closed loop); "
            "2.5 ms sampling, 13-bit card, wandering load (0.05 s / 5 s), "
            "correlated current and flow noise; larger faults, more noise"
        ),
        simulation={
            "motor": {
                "ts": 0.0025,
                "substeps": 5,
                "daq_bits": 13,
                "noise_correlation": {
                    "current": 0.7,
                    "load_torque": _ar1(0.0025, 0.05),
                },
            },
            "tank": {
                "ts": 0.0025,
                "daq_bits": 13,
                "noise_correlation": {"flow": 0.9, "outflow": _ar1(0.0025, 5.0)},
            },
        },
    ),
)


def run_fresh(
    out: Any,
    *,
    detectors: Sequence[str] = ("kalman", "residual"),
    trainings: Sequence[str] = ("envelope", "envelope+nominal"),
    quick: bool = False,
    progress: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Score the detectors once on :data:`FRESH_FAMILIES`.

    Parameters
    ----------
    out : path
        Output folder: ``fresh.csv`` / ``fresh.json`` (per family and pooled over
        the fresh families, row ``held-out``), ``fresh_runs.csv`` (per-run
        scores), ``fresh.png``.
    detectors : sequence of {"kalman", "residual"}
        Fitted with their defaults and ``inputs=["u_cmd"]``.
    trainings : sequence of {"envelope", "envelope+nominal"}
    quick : bool
        Short training runs and three scenarios per family and plant (tests only).
    progress : callable

    Returns
    -------
    dict
        What :func:`~faultwatch.studies.families.run_families` returns.
    """
    return run_families(
        Path(out),
        detectors=detectors,
        trainings=trainings,
        families=FRESH_FAMILIES,
        quick=quick,
        progress=progress,
        stem="fresh",
    )


def targets_line() -> str:
    """The targets the ``meets_targets`` column checks, in words."""
    return (
        f"targets: false alarms <= {TARGETS['far_transient']:.1%} in transients, "
        f"<= {TARGETS['far_elsewhere']:.1%} elsewhere; detection >= "
        f"{TARGETS['detection_rate']:.0%} of observable fault samples; "
        f"{TARGETS['faults_without_alarm']} faults without alarm; <= "
        f"{TARGETS['fragments_per_fault']} alarms per fault; mean delay <= 0.5 s"
    )


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m faultwatch.studies.fresh OUT [--quick]``."""
    import argparse
    import time

    parser = argparse.ArgumentParser(
        prog="python -m faultwatch.studies.fresh",
        description=__doc__.splitlines()[0],
    )
    parser.add_argument("out", help="output folder")
    parser.add_argument("--detectors", default="kalman,residual")
    parser.add_argument("--trainings", default="envelope,envelope+nominal")
    parser.add_argument(
        "--quick", action="store_true", help="short runs for tests, not a result"
    )
    args = parser.parse_args(argv)
    start = time.time()
    result = run_fresh(
        args.out,
        detectors=args.detectors.split(","),
        trainings=args.trainings.split(","),
        quick=args.quick,
        progress=lambda m: print(f"{time.time() - start:7.0f} s  {m}", flush=True),
    )
    table = result["table"]
    columns = [
        "detector",
        "training",
        "family",
        "plant",
        "far_transient",
        "far_elsewhere",
        "detection_rate",
        "observable_faults",
        "faults_without_alarm",
        "fragments_per_fault",
        "mean_delay_s",
        "meets_targets",
    ]
    print(table[columns].to_string(index=False))
    print(targets_line())
    print("family 'held-out' = the fresh families pooled")
    print(f"written: {result['csv']}, {result['json']}, {result['chart']}")
    print(f"{time.time() - start:.0f} s")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
