"""The plant-gap development scenarios (faultwatch.studies.gaps): the groups they
hold, the ramp profile, and the per-source scoring checked against hand counts."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from faultwatch.studies.gaps import (
    GROUPS,
    gap_scenarios,
    group_of,
    interpolated,
    meets,
    source_table,
)
from faultwatch.studies.scenarios import run_scenario, score_run


def test_groups_and_what_they_hold():
    scenarios = gap_scenarios(0)
    names = [s.name for s in scenarios]
    assert len(names) == len(set(names))
    by_group = {g: [s for s in scenarios if group_of(s) == g] for g in GROUPS}
    drifts = by_group["tank-flow-drift"]
    assert len(drifts) == 8
    assert all(s.loop == "closed" and s.plant == "tank" for s in drifts)
    faults = [f for s in drifts for f in s.faults]
    assert all(f.kind == "sensor_drift" and f.signal == "flow" for f in faults)
    # slower than the catalogue's 0.25 L/min bias reached in 100 s, both signs
    slopes = sorted(f.slope for f in faults)
    assert slopes[0] < 0 < slopes[-1] and min(map(abs, slopes)) == 0.0005
    opened = by_group["motor-open-transients"]
    assert len(opened) == 9 and all(not s.faults for s in opened)
    assert sum(s.initial == "rest" for s in opened) == 2
    small = by_group["motor-closed-small"]
    assert len(small) == 16 and all(s.loop == "closed" for s in small)
    # deterministic
    assert [s.name for s in gap_scenarios(0)] == names


def test_interpolated_profile_by_hand():
    profile = interpolated([(0.0, 3.0), (1.0, 3.0), (3.0, 8.0)])
    t = np.array([0.0, 0.5, 1.0, 2.0, 3.0, 10.0])
    np.testing.assert_allclose(profile(t), [3.0, 3.0, 3.0, 5.5, 8.0, 8.0])


@pytest.fixture(scope="module")
def drift_run():
    scenario = gap_scenarios(0, groups=["tank-flow-drift"])[1]  # 6 cm, 5e-4
    return run_scenario(scenario)


def test_a_slow_drift_region_and_hand_counted_alarms(drift_run):
    run = drift_run
    time = run.data["time"].to_numpy()
    (start, end), *rest = run.fault_regions
    assert not rest
    # the drift lasts 150-450 s; 0.0005 L/min/s reaches the 3-sigma line
    # (0.15 L/min) only at its very end
    assert time[start] == pytest.approx(150.0)
    assert time[end - 1] == pytest.approx(450.0, abs=1.0)
    observed = np.flatnonzero(run.observable)
    assert observed.size and time[observed[0]] > 440.0
    # three alarms inside the region, one after it: 3 fragments, the delay is
    # from the first observable sample to the next alarm sample
    alarm = np.zeros(time.size, dtype=bool)
    for a, b in ((200.0, 210.0), (300.0, 301.0), (445.0, 449.0), (500.0, 502.0)):
        alarm[(time >= a) & (time < b)] = True
    score = score_run(run, alarm)
    assert score["fragments"] == [3]
    first = time[observed[0]]
    if first < 449.0:  # the next alarm sample at or after it, by hand
        expected = [max(445.0 - first, 0.0)]
        assert score["delays"] == [pytest.approx(expected[0], abs=1e-6)]
    else:  # no alarm in the region after it
        assert score["delays"] == []
    assert score["fa_elsewhere"] == 2.0 / 0.005  # 500-502 s, 400 samples


def _run_row(fragments, delays, fa=0, n=1000, **extra):
    return {
        "plant": extra.pop("plant", "tank"),
        "n_transient": 100,
        "fa_transient": 0,
        "n_elsewhere": n,
        "fa_elsewhere": fa,
        "n_observable": 10,
        "detected_observable": 10,
        "observable_faults": len(fragments),
        "faults_without_alarm": 0,
        "fragments": fragments,
        "delays": delays,
        "isas": 0.0,
        **extra,
    }


def test_source_table_pools_each_source_by_hand():
    suite = pd.DataFrame([_run_row([1], [0.2]), _run_row([1], [0.4], plant="motor")])
    families = pd.DataFrame(
        [
            _run_row([2], [1.0], family="development", training="envelope"),
            _run_row([1, 1], [0.0, 0.2], family="development", training="envelope"),
            _run_row([1], [0.1], fa=9, family="ramps", training="envelope"),
        ]
    )
    gaps = pd.DataFrame([_run_row([5], [19.6]), _run_row([1], [0.0])])
    table = source_table(suite, families, gaps).set_index("source")
    assert list(table.index) == [
        "suite",
        "development/envelope",
        "ramps/envelope",
        "gaps",
    ]
    # development: 2 + 1 + 1 alarms over 3 faults; delays (1.0 + 0.0 + 0.2) / 3
    assert table.loc["development/envelope", "fragments_per_fault"] == pytest.approx(
        4 / 3
    )
    assert table.loc["development/envelope", "mean_delay_s"] == pytest.approx(0.4)
    assert table.loc["development/envelope", "met"] == "111101"
    # ramps: 9 of 1000 samples elsewhere (target 0.5 %)
    assert table.loc["ramps/envelope", "far_elsewhere"] == pytest.approx(0.009)
    assert table.loc["ramps/envelope", "met"] == "101111"
    # gaps: (5 + 1) / 2 alarms per fault, (19.6 + 0) / 2 s delay: both missed
    assert table.loc["gaps", "met"] == "111100"
    assert table.loc["suite", "met"] == "111111"


def test_meets_uses_the_plant_delay_target():
    row = pd.Series(
        {
            "plant": "tank",
            "far_transient": 0.01,
            "far_elsewhere": 0.005,
            "detection_rate": 0.95,
            "faults_without_alarm": 0,
            "fragments_per_fault": 1.05,
            "mean_delay_s": 1.9,
        }
    )
    assert all(meets(row).values())  # tank: 2 s; every bound is inclusive
    assert not meets(row.replace("tank", "all"))["mean_delay_s"]  # pooled: 0.5 s
    assert meets(row.replace(1.9, np.nan))["mean_delay_s"]  # no fault, no delay
