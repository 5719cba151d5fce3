"""ResidualMonitor (the earlier command-driven detector): streaming, persistence."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from faultwatch import DataError
from faultwatch import plants as P
from faultwatch.io import load_model, save_model
from faultwatch.residual import ResidualMonitor, ResidualState, _alarm_logic


@pytest.fixture(scope="module")
def motor_model():
    from faultwatch.studies.suite import training_runs

    motor_runs = training_runs(scale=0.5, plants=("motor",))["motor"]["envelope"]
    frames = [
        r.data.drop(columns=["time", "setpoint"], errors="ignore") for r in motor_runs
    ]
    return ResidualMonitor(inputs=["u_cmd"]).fit(frames)


def _test_run(faults=()):
    return P.simulate(
        P.DCMotor(),
        12.0,
        setpoint=P.breakpoints([(0, 900.0), (4, 1250.0)]),
        rng=11,
        initial="steady",
        faults=faults,
    )


def test_detects_a_speed_sensor_bias_in_closed_loop_without_false_alarms(motor_model):
    clean = _test_run().data.drop(columns=["time", "setpoint"])
    assert motor_model.evaluate(clean).alarm.mean() < 0.01
    faulty = _test_run(
        [P.SensorBias(signal="speed", bias=100.0, start=6.0, duration=4.0)]
    )
    result = motor_model.evaluate(faulty.data.drop(columns=["time", "setpoint"]))
    inside = result.alarm[1200:2000]
    first = int(np.flatnonzero(inside)[0])
    assert first <= 100  # within 0.5 s of the onset
    assert inside[first:].all()  # the closed loop hides the bias; the command does not
    edges = np.diff(np.concatenate([[0], inside.astype(int), [0]]))
    assert (edges == 1).sum() == 1  # one unbroken alarm
    assert result.blame.abs().iloc[1200:2000].mean().idxmax() in {"speed", "current"}


@settings(max_examples=15, deadline=None)
@given(cuts=st.lists(st.integers(0, 2400), max_size=6))
def test_chunked_equals_batch(motor_model, cuts):
    data = _test_run([P.ActuatorGain(gain=0.7, start=5.0, duration=3.0)]).data.drop(
        columns=["time", "setpoint"]
    )
    batch = motor_model.evaluate(data).to_frame()
    state, parts = None, []
    for chunk in np.split(np.arange(len(data)), sorted(cuts)):
        if chunk.size == 0:
            continue
        result = motor_model.evaluate(data.iloc[chunk], state=state)
        state = ResidualState.from_dict(json.loads(json.dumps(result.state.to_dict())))
        parts.append(result.to_frame())
    pd.testing.assert_frame_equal(
        pd.concat(parts), batch, check_exact=False, rtol=1e-10, atol=1e-10
    )


def test_save_load_identical(motor_model, tmp_path):
    save_model(tmp_path / "m.json", motor_model)
    loaded = load_model(tmp_path / "m.json").monitor
    data = _test_run().data.drop(columns=["time", "setpoint"])
    pd.testing.assert_frame_equal(
        loaded.evaluate(data).to_frame(),
        motor_model.evaluate(data).to_frame(),
        check_exact=True,
    )


def test_a_model_saved_with_the_old_name_of_lambda_loads(motor_model):
    old = motor_model.to_dict()
    params = old["params"]
    old["params"] = {("ewma" if k == "lam" else k): v for k, v in params.items()}
    loaded = ResidualMonitor.from_dict(json.loads(json.dumps(old)))
    assert loaded.lam == motor_model.lam == 0.2
    assert loaded.to_dict() == motor_model.to_dict()
    data = _test_run().data.drop(columns=["time", "setpoint"])
    np.testing.assert_array_equal(
        loaded.evaluate(data).statistics["t2"],
        motor_model.evaluate(data).statistics["t2"],
    )


def test_alarm_logic_by_hand():
    exceed = np.array([0, 1, 1, 1, 0, 0, 0, 0, 1, 0], dtype=bool)
    release = ~exceed
    alarm, _ = _alarm_logic(
        exceed, release, on_delay=1, off_delay=1, in_alarm=False, above=0, below=0
    )
    # starts at the 2nd exceedance (index 2), ends after 2 release samples (index 5)
    np.testing.assert_array_equal(alarm.astype(int), [0, 0, 1, 1, 1, 0, 0, 0, 0, 0])


def test_bad_input(motor_model):
    with pytest.raises(DataError, match="Command column"):
        ResidualMonitor(inputs=["volts"]).fit(
            pd.DataFrame({"a": np.arange(100.0), "b": np.ones(100)})
        )
    with pytest.raises(DataError, match="never change"):
        ResidualMonitor(inputs=["u"]).fit(
            pd.DataFrame({"u": np.ones(100), "y": np.arange(100.0)})
        )
    data = _test_run().data.drop(columns=["time", "setpoint"])
    with pytest.raises(DataError, match="lacks"):
        motor_model.evaluate(data.drop(columns="current"))
    bad = data.copy()
    bad.iloc[3, 1] = np.nan
    with pytest.raises(DataError, match="NaN"):
        motor_model.evaluate(bad)


def test_online_monitor_streams_the_recommended_detector(motor_model):
    from faultwatch.streaming import OnlineMonitor

    data = _test_run([P.SensorBias(signal="speed", bias=100.0, start=6.0)]).data.drop(
        columns=["time", "setpoint"]
    )
    batch = motor_model.evaluate(data)
    online = OnlineMonitor(motor_model)
    alarms = [
        online.update(data.iloc[i : i + 37]).alarm for i in range(0, len(data), 37)
    ]
    np.testing.assert_array_equal(np.concatenate(alarms), batch.alarm)
    assert batch.alarm[1300:].mean() > 0.95
    json.dumps(online.state_dict())


def test_watch_streams_the_recommended_detector(motor_model, tmp_path):
    import sqlite3

    from faultwatch.cli import main

    save_model(
        tmp_path / "m.json", motor_model, metadata={"excluded_columns": ["setpoint"]}
    )
    run = P.simulate(
        P.DCMotor(),
        10.0,
        setpoint=P.constant(1112.0),
        rng=5,
        initial="steady",
        faults=[P.ActuatorGain(gain=0.7, start=5.0, duration=3.0)],
    )
    run.data.to_csv(tmp_path / "live.csv", index=False)
    assert (
        main(
            [
                "watch",
                str(tmp_path / "m.json"),
                "--input",
                str(tmp_path / "live.csv"),
                "--alarms",
                str(tmp_path / "a.sqlite"),
            ]
        )
        == 0
    )
    rows = (
        sqlite3.connect(tmp_path / "a.sqlite")
        .execute("select start_time, end_time, top_variables from events")
        .fetchall()
    )
    assert len(rows) == 1
    start, end, top = rows[0]
    assert 5.0 <= float(start) < 5.5 and 8.0 <= float(end) < 9.0
    assert json.loads(top)[0][0] in {"speed", "current"}
