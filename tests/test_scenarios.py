"""The scenario suite: deterministic, labelled with observability, and the
recommended detector meets relaxed targets on a small fixed sub-suite."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from faultwatch.studies.scenarios import run_scenario
from faultwatch.studies.suite import build_suite, run_suite


def test_suite_size_and_coverage():
    suite = build_suite(0)
    assert len(suite) >= 40
    assert {s.plant for s in suite} == {"motor", "tank"}
    assert {s.loop for s in suite} == {"open", "closed"}
    kinds = {f.kind for s in suite for f in s.faults}
    assert kinds >= {
        "actuator_disconnection",
        "actuator_offset",
        "actuator_gain",
        "sensor_disconnection",
        "sensor_bias",
        "sensor_drift",
        "sensor_gain",
        "sensor_pulses",
        "load_disturbance",
    }
    long_free = [s for s in suite if not s.faults and s.duration >= 120]
    assert len(long_free) >= 3


def test_generator_is_deterministic():
    a = run_scenario(build_suite(0)[5])
    b = run_scenario(build_suite(0)[5])
    pd.testing.assert_frame_equal(a.data, b.data)
    np.testing.assert_array_equal(a.observable, b.observable)
    assert [s.name for s in build_suite(1)] == [s.name for s in build_suite(0)]


def test_closed_loop_offset_is_mostly_unobservable():
    scenario = next(
        s for s in build_suite(0) if s.name == "motor-closed-actuator-offset"
    )
    run = run_scenario(scenario)
    start, end = run.fault_regions[0]
    # the PI loop compensates within a fraction of a second
    assert run.observable[start:end].mean() < 0.2
    assert run.observable[start : start + 40].any()


@pytest.mark.slow
def test_recommended_meets_relaxed_targets_on_the_sub_suite(tmp_path):
    result = run_suite(tmp_path, quick=True, families=True, progress=lambda line: None)
    table = result["table"].set_index(["detector", "plant"])
    motor = table.loc[("recommended", "motor")]
    assert motor.far_transient <= 0.01
    assert motor.far_elsewhere <= 0.01
    assert motor.detection_rate >= 0.9
    assert motor.faults_without_alarm == 0
    assert (
        motor.mean_delay_s <= 1.0
    )  # half-length training here; the full suite: 0.11 s
    tank = table.loc[("recommended", "tank")]
    assert tank.far_transient <= 0.01
    assert tank.detection_rate >= 0.4
    # far better than the thesis' combined threshold on the same runs
    for plant in ("motor", "tank"):
        assert (
            table.loc[("recommended", plant)].detection_rate
            > 2 * table.loc[("T_comb", plant)].detection_rate
        )
    for name in ("scores.csv", "runs.csv", "report.html"):
        assert (tmp_path / name).stat().st_size > 0
    assert len(list((tmp_path / "runs").glob("*.csv"))) == 7
    # the held-out families study beside it: development, held-out and the gap
    families = result["families"]
    assert {"development", "held-out", "gap"} <= set(families.family)
    assert (tmp_path / "families" / "families.csv").exists()
    report = (tmp_path / "report.html").read_text()
    assert "Development family vs held-out families" in report
    assert report.count("held-out") >= 2
