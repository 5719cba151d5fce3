"""The fresh families (issue 24): unlike every earlier family, their simulator
settings reach the runs, and the runner's plumbing works in --quick mode.

Nothing here asserts or prints a detection number: the fresh families are scored
once, by the full run, after the defaults are final.
"""

from __future__ import annotations

import contextlib
import io
import json
import math

import numpy as np
import pandas as pd
import pytest

from faultwatch.studies.families import (
    FAMILIES,
    family_plant,
    family_run,
    family_scenarios,
    family_training,
)
from faultwatch.studies.fresh import FRESH_FAMILIES, main

SUITE_TS = 0.005
DISTURBANCE = {"motor": "load_torque", "tank": "outflow"}


def _lag1(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=np.float64) - np.mean(x)
    return float(np.dot(x[:-1], x[1:]) / np.dot(x, x))


def test_fresh_families_share_no_generator_setting_with_any_family():
    assert len(FRESH_FAMILIES) >= 2
    every = (*FAMILIES, *FRESH_FAMILIES)
    for attr in (
        "name",
        "profile",
        "seed",
        "noise",
        "speed_levels",
        "volt_levels",
        "level_levels",
        "pump_levels",
        "fault_scale",
    ):
        values = [getattr(f, attr) for f in every]
        assert len(set(values)) == len(values), attr
    old_profiles = {f.profile for f in FAMILIES}
    for family in FRESH_FAMILIES:
        assert family.profile not in old_profiles
        for plant in ("motor", "tank"):
            factors = getattr(family, plant)
            assert len(factors) >= 4
            for other in every:
                if other is family:
                    continue
                theirs = getattr(other, plant)
                for name, factor in factors.items():
                    assert theirs.get(name) != factor, (family.name, other.name, name)


def test_fresh_families_change_the_rig():
    seen_ts = set()
    for family in FRESH_FAMILIES:
        assert not any(f.simulation for f in FAMILIES)
        for plant in ("motor", "tank"):
            options = family.simulation[plant]
            assert options["ts"] != SUITE_TS
            assert options["daq_bits"] < 16
            assert DISTURBANCE[plant] in options["noise_correlation"]
            assert len(options["noise_correlation"]) >= 2  # and a sensor
            seen_ts.add(options["ts"])
    assert {2 * SUITE_TS, SUITE_TS / 2} <= seen_ts


@pytest.mark.parametrize("family", FRESH_FAMILIES, ids=lambda f: f.name)
@pytest.mark.parametrize("plant", ["motor", "tank"])
def test_the_settings_reach_the_runs(family, plant):
    options = family.simulation[plant]
    instance = family_plant(family, plant)
    training = family_training(family, plant, scale=0.1)
    scenarios = family_scenarios(family, plant)
    free = next(s for s in scenarios if s.name.endswith("closed-free"))
    faulty = next(s for s in scenarios if s.faults and s.loop == "open")
    runs = [*training["envelope"], *training["nominal"]]
    runs += [family_run(family, free, instance).run]
    faulty_run = family_run(family, faulty, instance)
    runs.append(faulty_run.run)
    assert faulty_run.twin is not None and faulty_run.fault_regions
    lsb = 20.0 / 2 ** options["daq_bits"]
    for run in runs:
        labels = run.labels
        assert labels["ts"] == options["ts"]
        assert labels["daq_bits"] == options["daq_bits"]
        assert labels["noise_correlation"] == options["noise_correlation"]
        assert np.allclose(np.diff(run.data["time"]), options["ts"])
        for signal in instance.signals:
            volts = run.data[signal].to_numpy() * instance.sensor_gains[signal]
            codes = (volts + 10.0) / lsb
            assert np.allclose(codes, np.round(codes), atol=1e-6), signal
    # the noise colour, on the fault-free moving run (long enough to estimate it)
    clean = runs[-2]
    for channel, correlation in options["noise_correlation"].items():
        if channel == DISTURBANCE[plant]:
            series = clean.truth[channel].to_numpy()
        else:
            series = (clean.data[channel] - clean.truth[channel]).to_numpy()
        assert _lag1(series) == pytest.approx(correlation, abs=0.05), channel
    assert clean.labels["setpoint"]["kind"] == family.profile  # the new shape


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("fresh")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        # both detectors and plants; one training setting keeps the test short
        assert main([str(out), "--quick", "--trainings", "envelope"]) == 0
    return out, printed.getvalue()


def test_quick_run_writes_the_table_for_every_detector_and_training(quick):
    out, printed = quick
    for name in ("fresh.csv", "fresh.json", "fresh_runs.csv", "fresh.png"):
        assert (out / name).stat().st_size > 0, name
    assert "targets:" in printed and "written:" in printed
    table = pd.read_csv(out / "fresh.csv")
    names = {f.name for f in FRESH_FAMILIES}
    assert set(table.family) == names | {"held-out"}
    assert set(table.plant) == {"motor", "tank", "all"}
    combos = set(zip(table.detector, table.training, strict=True))
    assert combos == {("kalman", "envelope"), ("residual", "envelope")}
    for column in ("far_transient", "far_elsewhere", "detection_rate"):
        values = table[column].to_numpy(dtype=float)
        assert np.isfinite(values).all() and ((values >= 0) & (values <= 1)).all()
    assert table.meets_targets.isin([True, False]).all()
    runs = pd.read_csv(out / "fresh_runs.csv")
    assert set(runs.family) == names
    document = json.loads((out / "fresh.json").read_text())
    listed = {f["name"]: f for f in document["families"]}
    assert set(listed) == names
    for family in FRESH_FAMILIES:
        assert listed[family.name]["simulation"] == json.loads(
            json.dumps(family.simulation)
        )
    for row in document["table"]:
        delay = row["mean_delay_s"]
        assert delay is None or math.isfinite(delay)
