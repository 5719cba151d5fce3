"""KalmanMonitor's rest start (``rest_start``, an option, off by default): a record
that starts from rest is filtered as a step from zero commands; warm starts,
chunking and model files saved before it are unchanged."""

from __future__ import annotations

import numpy as np
import pytest

from faultwatch import plants as P
from faultwatch.kalman import KalmanMonitor
from faultwatch.studies.families import FAMILIES, family_plant, family_training

FAMILY = FAMILIES[0]  # the development family


def _frame(run):
    return run.data.drop(columns=[c for c in ("time", "setpoint") if c in run.data])


@pytest.fixture(scope="module")
def motor():
    runs = family_training(FAMILY, "motor", scale=0.25)["envelope"]
    model = KalmanMonitor(inputs=["u_cmd"], rest_start=True).fit(
        [_frame(r) for r in runs]
    )
    return model, family_plant(FAMILY, "motor")


def _without_rest(model):
    """The same fitted model as a file saved before ``rest_start`` existed."""
    data = model.to_dict()
    del data["params"]["rest_start"]
    return KalmanMonitor.from_dict(data)


def test_a_model_saved_before_it_loads_with_it_off(motor):
    model, _ = motor
    assert KalmanMonitor().rest_start is False  # the default
    assert model.rest_start is True
    assert model.to_dict()["params"]["rest_start"] is True
    old = _without_rest(model)
    assert old.rest_start is False
    assert KalmanMonitor.from_dict(model.to_dict()).rest_start is True


def test_the_rest_test_by_hand(motor):
    model, _ = motor
    u0 = np.array([6.0])
    at_rest = model._steady_output(np.zeros(1))
    at_u0 = model._steady_output(u0)
    assert model._starts_at_rest(u0, at_rest)
    assert not model._starts_at_rest(u0, at_u0)
    # nearer rest on the one output measured
    assert model._starts_at_rest(u0, np.array([at_rest[0], np.nan]))
    assert not model._starts_at_rest(u0, np.array([np.nan, np.nan]))
    # zero commands: rest is the first command's steady state
    assert not model._starts_at_rest(np.zeros(1), at_rest)


def test_an_open_loop_start_from_rest_raises_no_alarm(motor):
    model, plant = motor
    run = P.simulate(
        plant, 6.0, u=P.breakpoints([(0.0, 6.0), (3.0, 4.0)]), initial="rest", rng=3
    )
    frame = _frame(run)
    new = model.evaluate(frame)
    old = _without_rest(model).evaluate(frame)
    assert old.alarm[:200].sum() > 20  # the earlier start jumped to the data
    assert new.alarm.sum() == 0
    # chunked == batch from a rest start
    first = model.evaluate(frame.iloc[:137])
    rest = model.evaluate(frame.iloc[137:], state=first.state)
    np.testing.assert_array_equal(
        np.concatenate([first.t2, rest.t2]), np.asarray(new.t2)
    )
    np.testing.assert_array_equal(
        np.concatenate([first.alarm, rest.alarm]), np.asarray(new.alarm)
    )


@pytest.mark.parametrize("level", [700.0, 1100.0, 1400.0])
def test_a_warm_start_is_filtered_exactly_as_before(motor, level):
    model, plant = motor
    run = P.simulate(plant, 4.0, setpoint=level, initial="steady", rng=5)
    frame = _frame(run)
    np.testing.assert_array_equal(
        np.asarray(model.evaluate(frame).t2),
        np.asarray(_without_rest(model).evaluate(frame).t2),
    )


def test_the_release_quantile_default_and_models_saved_with_the_old_one(motor):
    """The default release quantile is 0.98 (session 10); a model saved with 0.99
    keeps its fitted release level and hold (release_quantile is used by fit
    only), so it loads and scores as it did."""
    model, plant = motor
    assert KalmanMonitor().release_quantile == 0.98
    assert model.release_quantile == 0.98
    runs = family_training(FAMILY, "motor", scale=0.25)["envelope"]
    old = KalmanMonitor(inputs=["u_cmd"], release_quantile=0.99).fit(
        [_frame(r) for r in runs]
    )
    assert old.release_ > model.release_  # a higher quantile, a higher level
    saved = old.to_dict()
    loaded = KalmanMonitor.from_dict(saved)
    assert loaded.release_quantile == 0.99 and loaded.release_ == old.release_
    assert loaded.cusum_level_ == old.cusum_level_
    run = P.simulate(
        plant,
        8.0,
        setpoint=1000.0,
        faults=[P.SensorBias(signal="speed", bias=40.0, start=3.0, duration=3.0)],
        initial="steady",
        rng=11,
    )
    frame = _frame(run)
    np.testing.assert_array_equal(
        np.asarray(loaded.evaluate(frame).alarm), np.asarray(old.evaluate(frame).alarm)
    )
