"""KalmanMonitor: warm starts, faults, set-points, streaming, persistence, limits."""

from __future__ import annotations

import copy
import json

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import solve_discrete_are

from faultwatch import plants as P
from faultwatch._base import detector_for_method
from faultwatch.exceptions import DataError
from faultwatch.kalman import KalmanMonitor, KalmanState
from faultwatch.kalman.kernels import bias_retention, process_noise
from faultwatch.studies.families import FAMILIES, family_plant, family_training

FAMILY = FAMILIES[0]  # the development family


def _frames(runs):
    return [
        r.data.drop(columns=[c for c in ("time", "setpoint") if c in r.data.columns])
        for r in runs
    ]


def _levels(runs):
    values = np.concatenate(
        [r.data["setpoint"].to_numpy() for r in runs if "setpoint" in r.data.columns]
    )
    return np.unique(values)


@pytest.fixture(scope="module")
def motor():
    training = family_training(FAMILY, "motor", scale=0.25)
    runs = training["envelope"]
    model = KalmanMonitor(inputs=["u_cmd"]).fit(_frames(runs))
    return model, family_plant(FAMILY, "motor"), _levels(runs)


@pytest.fixture(scope="module")
def tank():
    training = family_training(FAMILY, "tank", scale=0.2)
    runs = training["envelope"]
    model = KalmanMonitor(inputs=["u_cmd"]).fit(_frames(runs))
    return model, family_plant(FAMILY, "tank"), _levels(runs[:-2])


def _record(plant, duration, seed, faults=(), **loop):
    return P.simulate(
        plant, duration, initial="steady", rng=seed, faults=faults, **loop
    )


def _data(run):
    return run.data.drop(
        columns=[c for c in ("time", "setpoint") if c in run.data.columns]
    )


def test_it_is_registered_and_needs_commands():
    assert detector_for_method("kalman") is KalmanMonitor
    assert KalmanMonitor.needs_commands


def test_motor_model_is_low_order_and_fast(motor):
    model, _, _ = motor
    for m in model.models_:
        assert m.kind == "hammerstein"
        assert 1 <= m.taus.size <= 2
        # the mechanical time constant is well under a second (200 samples)
        assert m.taus.max() < 100
    assert model.training_alarm_rate_ <= model.target_alarm_rate


def test_tank_level_gets_the_physics_shaped_model(tank):
    model, _, _ = tank
    kinds = {
        name: m.kind for name, m in zip(model.outputs_, model.models_, strict=True)
    }
    assert kinds == {"level": "physics", "flow": "hammerstein"}
    level = model.models_[model.outputs_.index("level")]
    assert level.driver == model.outputs_.index("flow") and level.theta[1] < 0


@pytest.mark.parametrize("which", [0, 1, 2])
def test_motor_warm_start_at_any_level_raises_no_alarm_after_one_second(motor, which):
    model, plant, levels = motor
    level = float(levels[[0, len(levels) // 2, -1][which]])
    run = _record(plant, 6.0, 50 + which, setpoint=level)
    alarm = model.evaluate(_data(run)).alarm
    assert not alarm[200:].any()
    # open loop, at an input level inside the envelope
    volts = FAMILY.volt_levels[[0, len(FAMILY.volt_levels) // 2, -1][which]]
    run = _record(plant, 6.0, 60 + which, u=float(volts))
    assert not model.evaluate(_data(run)).alarm[200:].any()


@pytest.mark.parametrize("which", [0, 1, 2])
def test_tank_warm_start_at_any_level_raises_no_alarm_after_25_seconds(tank, which):
    model, plant, levels = tank
    level = float(levels[[0, len(levels) // 2, -1][which]])
    run = _record(plant, 90.0, 70 + which, setpoint=level)
    assert not model.evaluate(_data(run)).alarm[5000:].any()


def test_a_small_open_loop_speed_bias_gives_one_alarm_that_ends_with_it(motor):
    model, plant, _ = motor
    span = max(FAMILY.speed_levels) - min(FAMILY.speed_levels)
    fault = P.SensorBias(signal="speed", bias=0.05 * span, start=3.0, duration=2.0)
    run = _record(plant, 8.0, 5, faults=[fault], u=5.0)
    alarm = model.evaluate(_data(run)).alarm
    assert not alarm[:600].any()
    inside = alarm[600:1000]
    assert inside[20:].all() and np.flatnonzero(inside)[0] <= 20
    assert not alarm[1100:].any()  # ended with the fault (0.5 s later at most)
    assert np.count_nonzero(np.diff(alarm.astype(int)) == 1) == 1


def test_a_level_sensor_bias_in_open_loop_alarms_while_it_lasts(tank):
    model, plant, _ = tank
    fault = P.SensorBias(signal="level", bias=0.3, start=60.0, duration=40.0)
    run = _record(plant, 140.0, 9, faults=[fault], u=7.5)
    alarm = model.evaluate(_data(run)).alarm
    assert not alarm[:12000].any()
    assert alarm[12100:20000].mean() > 0.98
    assert not alarm[21000:].any()


def test_set_point_named_as_command_is_recognised_and_not_used(motor):
    training = family_training(FAMILY, "motor", scale=0.25)["envelope"][:3]
    with_sp = [r.data.drop(columns=["time"]) for r in training]
    without = [r.data.drop(columns=["time", "setpoint"]) for r in training]
    a = KalmanMonitor(inputs=["setpoint", "u_cmd"]).fit(with_sp)
    b = KalmanMonitor(inputs=["u_cmd"]).fit(without)
    assert a.references_ == ["setpoint"] and a.plant_inputs_ == ["u_cmd"]
    assert list(a.feature_names_in_) == ["setpoint", "u_cmd", "speed", "current"]
    _, plant, _ = motor
    run = _record(
        plant,
        6.0,
        3,
        setpoint=900.0,
        faults=[P.SensorBias(signal="speed", bias=60.0, start=3.0)],
    )
    ra = a.evaluate(run.data.drop(columns=["time"]))
    rb = b.evaluate(run.data.drop(columns=["time", "setpoint"]))
    np.testing.assert_allclose(ra.t2, rb.t2, rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(ra.alarm, rb.alarm)
    assert ra.alarm[700:].mean() > 0.95


@settings(max_examples=4, deadline=None)
@given(data=st.data())
def test_chunked_equals_batch_for_both_plants(motor, tank, data):
    for model, plant, n, seed, loop, fault in (
        (
            motor[0],
            motor[1],
            1200,
            1,
            {"setpoint": 1000.0},
            P.SensorBias(signal="speed", bias=80.0, start=2.5, duration=1.5),
        ),
        (
            tank[0],
            tank[1],
            4000,
            2,
            {"setpoint": 6.0},
            P.ActuatorOffset(offset=-0.8, start=8.0, duration=8.0),
        ),
    ):
        frame = _data(_record(plant, n * 0.005, seed, faults=[fault], **loop))
        batch = model.evaluate(frame)
        cuts = sorted(data.draw(st.lists(st.integers(1, n - 1), max_size=4)))
        state, parts = None, []
        for a, b in zip([0, *cuts], [*cuts, n], strict=True):
            if b <= a:
                continue
            result = model.evaluate(frame.iloc[a:b], state=state)
            state = KalmanState.from_dict(
                json.loads(json.dumps(result.state.to_dict()))
            )
            parts.append(result)
        np.testing.assert_array_equal(np.concatenate([p.t2 for p in parts]), batch.t2)
        np.testing.assert_array_equal(
            np.concatenate([p.alarm for p in parts]), batch.alarm
        )
        np.testing.assert_array_equal(
            np.concatenate([p.columns["cusum"] for p in parts]),
            batch.columns["cusum"],
        )


def test_json_round_trip_gives_identical_results_and_evaluate_is_pure(tank):
    model, plant, _ = tank
    frame = _data(
        _record(
            plant,
            40.0,
            4,
            setpoint=6.0,
            faults=[P.SensorBias(signal="flow", bias=0.25, start=20.0)],
        )
    )
    before = model.fingerprint()
    first = model.evaluate(frame)
    assert model.fingerprint() == before
    copy = KalmanMonitor.from_dict(json.loads(json.dumps(model.to_dict())))
    second = copy.evaluate(frame)
    np.testing.assert_array_equal(first.t2, second.t2)
    np.testing.assert_array_equal(first.alarm, second.alarm)
    assert copy.fingerprint() == before
    assert list(first.blame.columns) == ["level", "flow"]
    # a model saved before the EWMA gate and the step hold (neither parameter in
    # its JSON) keeps scoring without them, as it was calibrated
    old = model.to_dict()
    later = ("smooth_protect", "step_hold", "cusum_hold", "cusum_drift")
    old["params"] = {k: v for k, v in old["params"].items() if k not in later}
    for key in ("cusum_reference", "cusum_level"):
        del old[key]
    loaded = KalmanMonitor.from_dict(old)
    assert loaded.smooth_protect is None and loaded.step_hold is None
    assert loaded.cusum_hold is False and "cusum" not in loaded.evaluate(frame).columns
    assert copy.cusum_hold is True and copy.cusum_cap_ == model.cusum_cap_
    assert copy.smooth_protect == model.smooth_protect == 6.0
    assert copy.step_hold == model.step_hold == 1.0
    with pytest.raises(DataError, match="step_hold"):
        KalmanMonitor(step_hold=-1.0).fit(frame)
    with pytest.raises(DataError, match="cusum_drift must be > 0"):
        KalmanMonitor(cusum_drift=0.0).fit(frame)
    with pytest.raises(DataError, match="cusum_hold must be True or False"):
        KalmanMonitor(cusum_hold="yes").fit(frame)


def test_a_model_saved_with_the_old_name_of_lambda_loads(tank):
    model, plant, _ = tank
    frame = _data(_record(plant, 20.0, 6, setpoint=6.0))
    old = model.to_dict()
    params = old["params"]
    old["params"] = {("ewma" if k == "lam" else k): v for k, v in params.items()}
    loaded = KalmanMonitor.from_dict(json.loads(json.dumps(old)))
    assert loaded.lam == model.lam == 0.2 and "ewma" not in loaded.get_params()
    assert loaded.to_dict() == model.to_dict()
    np.testing.assert_array_equal(loaded.evaluate(frame).t2, model.evaluate(frame).t2)


def test_retention_rule_against_a_simulated_bias():
    """The steady-state filter keeps the requested share of a persistent bias; checked
    by running the innovation recursion on a step instead of the closed form."""
    poles = np.array([0.9, 0.995])
    r = 4.0
    q = process_noise(poles, r, 0.8)
    assert bias_retention(poles, q, r) == pytest.approx(0.8, abs=1e-6)
    A, C = np.diag(poles), np.ones((1, 2))
    Pm = solve_discrete_are(A.T, C.T, np.diag(q), np.array([[r]]))
    K = (Pm @ C.T / (C @ Pm @ C.T + r)).ravel()
    x = np.zeros(2)
    for _ in range(20_000):  # plant and model agree, the sensor reads +1 too much
        e = 1.0 - x.sum()
        x = poles * (x + K * e)
    assert 1.0 - x.sum() == pytest.approx(0.8, abs=1e-3)


def _first_order(rng, n_steps: int):
    """Random steps of u in [1, 5] (150 samples each) through a first-order lag
    (gain 2, time constant 20 samples, one sample of delay), from steady state."""
    from scipy.signal import lfilter

    u = np.repeat(rng.uniform(1.0, 5.0, n_steps), 150)
    pole = np.exp(-1 / 20)
    y = lfilter(
        [2 * (1 - pole)],
        [1, -pole],
        np.concatenate([[u[0]], u[:-1]]),
        zi=[2 * u[0] * pole],
    )[0]
    return u, y


def test_identification_recovers_a_first_order_plant_and_refuses_bad_data():
    rng = np.random.default_rng(0)
    u, y = _first_order(rng, 60)
    frame = pd.DataFrame({"u": u, "y": y + 0.01 * rng.normal(size=u.size)})
    model = KalmanMonitor(inputs=["u"]).fit(frame)
    m = model.models_[0]
    assert m.kind == "hammerstein"
    assert 0.005 < m.noise < 0.02  # the white noise, not the model error
    assert not model.evaluate(frame).alarm[200:].any()
    with pytest.raises(DataError, match="Command"):
        KalmanMonitor(inputs=["v"]).fit(frame)
    with pytest.raises(DataError, match="constant"):
        KalmanMonitor(inputs=["u"]).fit(frame.assign(y=1.0))


def test_an_output_outside_the_training_envelope_alarms_by_itself(tank):
    model, plant, _ = tank
    run = _record(plant, 40.0, 11, setpoint=float(np.median(FAMILY.level_levels)))
    data = _data(run)
    normal = model.evaluate(data)
    assert np.all(normal.limits["envelope"] == 1.0) and normal.rule == "either"
    assert normal.statistics["envelope"].max() < 1.0
    low, high = model.output_range_[:, 0]
    # the level read 20 % of the training range above its highest value: by hand,
    # |y - centre| / (half range + 0.1 range) = (0.5 + 0.2) / (0.5 + 0.1) = 7/6
    shifted = data.copy()
    shifted["level"] = high + 0.2 * (high - low)
    result = model.evaluate(shifted)
    np.testing.assert_allclose(result.statistics["envelope"], 7.0 / 6.0, rtol=1e-12)
    assert result.exceed["envelope"].all() and result.alarm[50:].all()
    off = copy.deepcopy(model).set_params(envelope_margin=None).evaluate(shifted)
    assert "envelope" not in off.statistics and off.rule == "t2"
    with pytest.raises(DataError, match="envelope_margin"):
        KalmanMonitor(envelope_margin=-1.0).fit(_data(run))


def test_missing_values_are_scored_by_prediction_alone_and_chunk_exactly(tank):
    model, plant, _ = tank
    run = _record(plant, 60.0, 13, setpoint=float(np.median(FAMILY.level_levels)))
    data = _data(run)
    complete = model.evaluate(data)
    # no hole: the same numbers as without missing="score"
    same = model.evaluate(data, missing="score")
    np.testing.assert_array_equal(same.t2, complete.t2)
    assert same.scored.all()
    holes = data.copy()
    holes.loc[3000:3099, "level"] = np.nan  # a level sensor gap of 0.5 s
    holes.loc[5000:5004, "u_cmd"] = np.nan  # five commands lost: held
    holes.loc[6000:6009, ["level", "flow"]] = np.nan  # nothing measured
    result = model.evaluate(holes, missing="score")
    assert len(result.alarm) == len(data) and not result.alarm.any()
    assert np.isnan(result.columns["innovation_level"][3000:3100]).all()
    assert np.isfinite(result.columns["innovation_flow"][3000:3100]).all()
    assert result.scored[3000:3100].all() and not result.scored[6000:6010].any()
    assert np.isnan(result.t2[6000:6010]).all() and np.isfinite(result.t2[:6000]).all()
    # predict-only: before the first hole the numbers are the complete ones
    np.testing.assert_array_equal(result.t2[:3000], complete.t2[:3000])
    # a held command is the previous one: the same as writing it in
    held = data.copy()
    held.loc[5000:5004, "u_cmd"] = data.loc[4999, "u_cmd"]
    np.testing.assert_array_equal(
        model.evaluate(holes.iloc[4000:5900], missing="score").t2,
        model.evaluate(held.iloc[4000:5900], missing="score").t2,
    )
    # chunks give the batch numbers, holes included
    state, parts = None, []
    for a, b in [(0, 2999), (2999, 3050), (3050, 5002), (5002, 6005), (6005, 12000)]:
        part = model.evaluate(holes.iloc[a:b], state=state, missing="score")
        state = part.state
        parts.append(part.t2)
    np.testing.assert_array_equal(np.concatenate(parts), result.t2)
    with pytest.raises(DataError, match="NaN"):
        model.evaluate(holes)
    with pytest.raises(DataError, match="missing must be"):
        model.evaluate(data, missing="drop")


def test_watch_scores_a_kalman_record_with_missing_values_like_the_batch(
    tank, tmp_path
):
    """Rows with empty cells go through the online monitor (predict only): every
    row comes out, with the numbers of ``evaluate(..., missing="score")``."""
    from faultwatch.cli import main
    from faultwatch.io import save_model

    model, plant, _ = tank
    run = _record(plant, 20.0, 17, setpoint=float(np.median(FAMILY.level_levels)))
    data = _data(run)
    data.loc[1000:1019, "level"] = np.nan
    data.loc[2500:2502, ["level", "flow"]] = np.nan
    path, live = tmp_path / "kalman.json", tmp_path / "live.csv"
    save_model(path, model)
    data.to_csv(live, index=False)
    out, db = tmp_path / "out.csv", tmp_path / "alarms.sqlite"
    argv = ["watch", str(path), "--input", str(live), "--alarms", str(db)]
    assert main([*argv, "--out", str(out), "--batch-rows", "700"]) == 0
    results = pd.read_csv(out)
    assert len(results) == len(data)
    assert results.loc[1000, "status"] == "missing: level"
    assert results.loc[1000:1019, "alarm"].notna().all()  # scored by prediction
    assert results.loc[2500:2502, "alarm"].isna().all()  # nothing measured
    expected = model.evaluate(data, missing="score")
    np.testing.assert_allclose(results["t2"], expected.t2, rtol=1e-9)


def _heteroscedastic_plant(seed: int, n_steps: int = 80):
    """A first-order plant whose model error is slow and large where u > 4 only
    (a region the identified model describes poorly), white elsewhere."""
    from scipy.signal import lfilter

    rng = np.random.default_rng(seed)
    u, y = _first_order(rng, n_steps)
    slow = lfilter([0.1], [1, -0.99], rng.normal(size=u.size))  # std ~0.7
    error = np.where(u > 4.0, 0.05 * slow, 0.0)
    return pd.DataFrame({"u": u, "y": y + error + 0.01 * rng.normal(size=u.size)})


def test_regions_judge_innovations_by_their_own_normal_spread():
    """The region where the model is poor gets the larger spread; elsewhere the
    detector is then more sensitive than with one region for all."""
    training = [_heteroscedastic_plant(seed) for seed in (1, 2, 3)]
    regional = KalmanMonitor(inputs=["u"]).fit(training)
    single = KalmanMonitor(inputs=["u"], region_bins=None).fit(training)
    edges, scale = regional.region_edges_, regional.region_scale_[:, 0]
    assert np.all(np.diff(edges) > 0) and np.all(scale >= 1.0)
    # autoscaled command: u = 4 lies at (4 - mean) / scale
    cut = (4.0 - regional.input_mean_[0]) / regional.input_scale_[0]
    poor = scale[1:][edges > cut + 0.1]
    good = scale[:-1][edges < cut - 0.1]
    assert poor.min() > 1.5 * good.max()
    assert single.region_edges_.size == 0 and np.all(single.region_scale_ == 1.0)
    # a small sensor bias (4 white-noise std) where the model is good
    test = _heteroscedastic_plant(9)
    low = (test["u"] < 3.0).to_numpy()
    biased = test.assign(y=test["y"] + np.where(low, 0.04, 0.0))
    hit_regional = regional.evaluate(biased).alarm[low].mean()
    hit_single = single.evaluate(biased).alarm[low].mean()
    assert hit_regional > hit_single + 0.05
    # and the fault-free record stays quiet in both
    assert regional.evaluate(test).alarm[300:].mean() < 0.01
    # JSON round trip keeps the regions
    again = KalmanMonitor.from_dict(json.loads(json.dumps(regional.to_dict())))
    np.testing.assert_array_equal(again.region_scale_, regional.region_scale_)
    np.testing.assert_array_equal(
        again.evaluate(biased).statistics["t2"],
        regional.evaluate(biased).statistics["t2"],
    )


def _matrix_kalman(
    y, base, drive, poles, q, r, protect, x, P, skip, lam=0.2, gate=np.inf
):
    """The textbook filter in matrix form (A = diag(poles), C = 1'), for reference;
    no update while the EWMA (weight ``lam``) of the whitened innovations of the
    measured samples is beyond ``gate``."""
    A, C, Q = np.diag(poles), np.ones((1, len(poles))), np.diag(q)
    nf = len(poles)
    x, P = np.array(x, float), np.array(P, float).reshape(nf, nf)
    eps = np.empty(y.size)
    smooth = 0.0
    for k in range(y.size):
        e = y[k] - base[k] - (C @ x).item()
        S = (C @ P @ C.T).item() + r
        eps[k] = e / np.sqrt(S)
        if not skip[k]:
            smooth = (1 - lam) * smooth + lam * eps[k]
        if not skip[k] and abs(eps[k]) <= protect and abs(smooth) <= gate:
            K = (P @ C.T).ravel() / S
            x = x + K * e
            P = P - np.outer(K, C @ P)
        x = A @ x + drive[k]
        P = A @ P @ A.T + Q
    return eps, x, P


@pytest.mark.parametrize("gate", [np.inf, 0.5])
@pytest.mark.parametrize("nf", [0, 1, 2, 3])
def test_compiled_kalman_loop_matches_the_matrix_form_and_chunks(nf, gate):
    from faultwatch.kalman.kernels import kalman_loop

    rng = np.random.default_rng(nf)
    n = 3000
    poles = list(rng.uniform(0.8, 0.99, nf))
    q = list(rng.uniform(1e-3, 1e-2, nf))
    y, base = rng.normal(size=n), 0.1 * rng.normal(size=n)
    y[1000:1400] += 1.0  # a persistent bias under `protect`: the EWMA gate shuts
    drive = 0.1 * rng.normal(size=(n, nf))
    skip = rng.random(n) < 0.1
    x0, P0 = list(rng.normal(size=nf)), (2.0 * np.eye(nf)).tolist()
    args = (poles, q, 0.5, 2.0)
    eps, _, x, P, g = kalman_loop(y, base, drive, *args, x0, P0, skip, 0.0, 0.2, gate)
    ref, x_ref, P_ref = _matrix_kalman(
        y, base, drive, *args, x0, P0, skip, lam=0.2, gate=gate
    )
    np.testing.assert_allclose(eps, ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(x, x_ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.reshape(P, (nf, nf)), P_ref, rtol=1e-9, atol=1e-12)
    if nf and np.isfinite(gate):  # the gate changed the filter
        free = kalman_loop(y, base, drive, *args, x0, P0, skip)
        assert not np.allclose(free[0], eps)
    cut = 1234
    a = kalman_loop(
        y[:cut], base[:cut], drive[:cut], *args, x0, P0, skip[:cut], 0.0, 0.2, gate
    )
    b = kalman_loop(
        y[cut:], base[cut:], drive[cut:], *args, a[2], a[3], skip[cut:], a[4], 0.2, gate
    )
    np.testing.assert_array_equal(np.concatenate([a[0], b[0]]), eps)
    assert b[4] == g


def _reference_ekf(
    y, v, alt, split, anchor, skip, theta, floor, q, r, need, pole=0.0, moved=-1.0
):
    """The documented recursion of _ekf_kernel written out in plain Python: one
    filter, and a second driver hypothesis where ``split`` is True; with
    ``moved >= 0`` re-anchoring also needs the locked-out innovation, low-passed
    from its first value, to have left the value it had after ``need`` samples."""
    a, b, c = theta
    # x, P, re-anchoring run, locked-out run, low-passed innovation, reference
    hyp = [[4.0, 1.0, 0, 0, 0.0, 0.0], [4.0, 1.0, 0, 0, 0.0, 0.0]]
    score, active, out = [0.0, 0.0], False, []
    for k in range(y.size):
        if split[k] and not active:
            hyp[1], score, active = list(hyp[0]), [0.0, 0.0], True
        elif active and not split[k]:
            if score[1] < score[0]:
                hyp[0] = list(hyp[1])
            active = False
        ws = []
        for h in range(2 if active else 1):
            x, P, count, locked, low, ref = hyp[h]
            S = P + r
            w = (y[k] - x) / np.sqrt(S)
            ws.append(w)
            if not skip[k]:
                score[h] += (w * w - score[h]) / need
                if abs(w) <= 4.0:
                    x, P, count, locked = x + P / S * (y[k] - x), P - P / S * P, 0, 0
                else:
                    locked += 1
                    e = y[k] - x
                    low = e if locked == 1 else low + (1.0 - pole) * (e - low)
                    if locked == need:
                        ref = low
                    evolved = moved < 0 or (locked > need and abs(low - ref) > moved)
                    if anchor[k] and evolved:
                        count += 1
                        if count >= need:
                            x, P, count, locked = y[k], r, 0, 0
                    else:
                        count = 0
            F = 1.0 + 0.5 * b / np.sqrt(max(x, floor))
            drive = v[k] if h == 0 else alt[k]
            x = x + a * drive + b * np.sqrt(max(x, 0.0)) + c
            hyp[h] = [x, F * F * P + q, count, locked, low, ref]
        out.append(ws[1] if active and score[1] < score[0] else ws[0])
    return np.array(out), hyp[0][:3]


@pytest.mark.parametrize("moved", [-1.0, 0.3])
def test_compiled_ekf_loop_matches_a_plain_python_reference(moved):
    from faultwatch.kalman.kernels import ekf_loop

    rng = np.random.default_rng(5)
    n = 4000
    theta = (3.7e-4, -4.5e-4, 1.5e-5)
    v = rng.uniform(0.0, 5.0, n)
    alt = v + rng.choice([0.0, 300.0], n, p=[0.7, 0.3])  # a hypothesis far off
    y = 5.0 + 0.1 * rng.normal(size=n)
    y[2000:2600] += 2.0  # a jump: protection, then re-anchoring
    anchor, skip = rng.random(n) < 0.9, rng.random(n) < 0.05
    split = np.zeros(n, dtype=bool)
    split[500:900] = split[2100:2300] = split[3000:3010] = True
    y[3200:3500] += np.linspace(0.0, 3.0, 300)  # an evolving discrepancy
    args = (y, v, alt, split, anchor, skip, theta, 0.5, 1e-6, 1e-3, 3, 0.9, moved)
    ref, (x, P, count) = _reference_ekf(*args)
    eps, _, x_end, P_end, n_end, _ = ekf_loop(
        y, v, theta, 0.5, 1e-6, 1e-3, 4.0, 4.0, 1.0, anchor, 3, 0, skip, split, alt,
        (), 0.9, moved,
    )  # fmt: skip
    np.testing.assert_allclose(eps, ref, rtol=1e-9, atol=1e-12)
    assert (x_end, P_end, n_end) == pytest.approx((x, P, count), rel=1e-9)
    # chunked with the carried state: the same numbers
    parts, state = [], (4.0, 1.0, 0, ())
    for lo, hi in ((0, 700), (700, 2150), (2150, n)):
        e, _, x1, P1, c1, doubt = ekf_loop(
            y[lo:hi], v[lo:hi], theta, 0.5, 1e-6, 1e-3, 4.0, *state[:2],
            anchor[lo:hi], 3, state[2], skip[lo:hi], split[lo:hi], alt[lo:hi],
            state[3], 0.9, moved,
        )  # fmt: skip
        parts.append(e)
        state = (x1, P1, c1, doubt)
    np.testing.assert_array_equal(np.concatenate(parts), eps)


def test_a_closed_loop_flow_sensor_bias_is_told_from_a_pump_fault(tank):
    """In closed loop a flow-sensor bias and a pump fault both lock the flow
    channel out; the level agrees with the command-driven flow in the first case
    and with the measured flow in the second, and follows that one: the alarm of
    the sensor bias ends with it, and the compensated pump fault leaves no alarm
    once the plant has settled."""
    model, plant, _ = tank
    bias = P.SensorBias(signal="flow", bias=0.25, start=60.0, duration=40.0)
    run = _record(plant, 160.0, 12, faults=[bias], setpoint=6.0)
    result = model.evaluate(_data(run))
    blame = result.blame.iloc[13000:20000].abs().median()
    assert blame["level"] < 0.2 * blame["flow"]  # the flow sensor is blamed
    assert result.alarm[12100:20000].mean() > 0.95
    assert not result.alarm[20200:].any()  # ended within 1 s of the bias
    pump = P.ActuatorOffset(offset=-0.8, start=60.0, duration=40.0)
    run = _record(plant, 160.0, 13, faults=[pump], setpoint=6.0)
    alarm = model.evaluate(_data(run)).alarm
    assert not alarm[21000:].any()


def test_a_moderate_persistent_fault_is_not_absorbed_by_the_filter(tank):
    """A flow-sensor bias of 3-4 noise standard deviations passes the per-sample
    protection; without the EWMA gate the filter absorbs about a fifth of it
    (retention 0.8), with it the innovation keeps the whole bias to its end and
    no alarm outlasts it."""
    model, plant, _ = tank
    assert model.smooth_protect == 6.0
    free = KalmanMonitor(inputs=["u_cmd"], smooth_protect=None)
    free.fit(_frames(family_training(FAMILY, "tank", scale=0.2)["envelope"]))
    noise = model.models_[model.outputs_.index("flow")].noise
    bias = P.SensorBias(signal="flow", bias=3.5 * noise, start=60.0, duration=60.0)
    data = _data(_record(plant, 160.0, 21, faults=[bias], u=7.5))
    late = slice(22000, 24000)  # the last 10 s of the bias
    kept = {}
    for name, monitor in (("gated", model), ("free", free)):
        result = monitor.evaluate(data)
        kept[name] = result.columns["innovation_flow"][late].mean() / (3.5 * noise)
        if name == "gated":
            assert result.alarm[12200:24000].mean() > 0.98
            assert not result.alarm[24200:].any()  # ended within 1 s of the bias
    assert kept["gated"] > 0.95
    assert kept["free"] < 0.9


def test_closed_loop_test_matches_a_filtered_reference_and_chunks(tank):
    """The running correlation of input and output changes (step 5b) against the
    same means from scipy's lfilter over the samples where the input moves."""
    from scipy.signal import lfilter

    model = tank[0]
    rng = np.random.default_rng(3)
    n = 5000
    u = np.cumsum(rng.normal(size=(n, 1)), axis=0)  # open loop: moves on its own
    u[3000:3010] = u[2999]  # held for a moment: no evidence either way
    y = rng.normal(size=(n, 2))
    y[2500:, 0] -= 3.0 * (
        u[2500:, 0] - u[2499:-1, 0]
    )  # changes anti-correlated, as in a loop
    closed, state = model._closed_loop(u, y, [])
    du = np.diff(np.concatenate([[u[0, 0]], u[:, 0]]))
    dy = np.diff(np.vstack([y[:1], y]), axis=0)
    moving = np.flatnonzero(du != 0)
    lam = 1.0 / 500.0
    products = np.column_stack([du[:, None] * dy, du**2, dy**2])[moving]
    means = lfilter([lam], [1.0, lam - 1.0], products, axis=0)
    last = np.searchsorted(moving, np.arange(n), side="right") - 1
    full = np.where((last >= 0)[:, None], means[np.maximum(last, 0)], 0.0)
    corr = full[:, :2] / np.sqrt(np.maximum(full[:, 2:3] * full[:, 3:], 1e-300))
    np.testing.assert_array_equal(closed, np.any(corr < -0.5, axis=1))
    assert not closed[500:2500].any() and closed[-1000:].all()
    first, mid = model._closed_loop(u[:1700], y[:1700], [])
    second, end = model._closed_loop(u[1700:], y[1700:], mid)
    np.testing.assert_array_equal(np.concatenate([first, second]), closed)
    assert end == state


def test_a_sensor_step_is_not_re_anchored_while_an_evolving_discrepancy_is():
    """Re-anchoring (``step_hold``) asks the locked-out innovation to have moved
    since the lockout settled: a constant step of the measurement (a sensor
    bias) stays in the innovation, while a discrepancy that keeps changing (a
    filter that drifted from the plant) is re-anchored as before."""
    from faultwatch.kalman.kernels import ekf_loop

    rng = np.random.default_rng(3)
    n, need = 3000, 20
    y = 5.0 + 0.01 * rng.normal(size=n)
    step = y.copy()
    step[1000:] += 1.0
    drift = y.copy()
    drift[1000:] += 1.0 + 0.002 * np.arange(n - 1000)
    anchor = np.ones(n, dtype=bool)  # the memoryless check always passes
    v = np.zeros(n)

    def whitened(record, moved):
        return ekf_loop(
            record, v, (0.0, 0.0, 0.0), 0.5, 1e-8, 1e-4, 4.0, 5.0, 1e-4,
            anchor, need, 0, None, None, None, (), np.exp(-1.0 / 10), moved,
        )[0]  # fmt: skip

    assert np.abs(whitened(step, -1.0)[1000 + 2 * need :]).max() < 6.0  # re-anchored
    held = whitened(step, 0.05)
    assert (np.abs(held[1000:]) > 4.0).all()  # the step stays in the innovation
    moving = whitened(drift, 0.05)
    assert (np.abs(moving[1000 + 4 * need :]) < 4.0).any()  # re-anchored


def test_a_closed_loop_level_sensor_bias_gives_one_alarm_while_it_lasts(tank):
    """In closed loop the controller holds the biased reading at the set-point, and
    during its transient the memoryless equilibrium check can pass by
    coincidence. The locked-out level innovation stays at the bias, so with
    ``step_hold`` the filter is not re-anchored on the biased reading: one alarm
    through the bias, the bias kept in the innovation, no tail. Without it the
    filter re-anchors, the alarm drops, and the bias is unlearnt after the fault
    ends (a tail)."""
    model, plant, _ = tank
    assert model.step_hold == 1.0
    bias = P.SensorBias(signal="level", bias=0.3, start=60.0, duration=80.0)
    data = _data(_record(plant, 200.0, 31, faults=[bias], setpoint=6.0))
    onset, end = 12000, 28000  # 60 s and 140 s at 200 samples/s
    result = model.evaluate(data)
    alarm = np.asarray(result.alarm)
    assert alarm[onset + 200 : end].all()
    assert not alarm[end + 1000 :].any()  # ended within 5 s of the bias
    assert result.columns["innovation_level"][end - 2000 : end].mean() > 0.8 * 0.3
    free = KalmanMonitor(inputs=["u_cmd"], step_hold=None)
    free.fit(_frames(family_training(FAMILY, "tank", scale=0.2)["envelope"]))
    loose = np.asarray(free.evaluate(data).alarm)
    assert loose[onset + 200 : end].mean() < 0.8
    assert loose[end + 1000 :].sum() > 1000


def test_a_stream_state_saved_before_the_step_hold_continues(tank):
    """A state saved by an earlier version (a physics output's auxiliary list
    without the lockout fields) resumes: the missing fields start empty (no
    lockout yet), which is exact when the stream was not locked out."""
    from faultwatch.kalman.model import AUX_LOCK

    model, plant, _ = tank
    j = next(i for i, m in enumerate(model.models_) if m.kind == "physics")
    frame = _data(_record(plant, 30.0, 7, setpoint=6.0))
    batch = model.evaluate(frame)
    first = model.evaluate(frame.iloc[:3000])
    saved = first.state.to_dict()
    assert len(saved["aux"][j]) == AUX_LOCK.stop
    old = copy.deepcopy(saved)
    old["aux"][j] = old["aux"][j][: AUX_LOCK.start]
    rest = model.evaluate(frame.iloc[3000:], state=KalmanState.from_dict(old))
    np.testing.assert_array_equal(
        np.concatenate([first.t2, rest.t2]), np.asarray(batch.t2)
    )


# ---------------------------------------------------------------------------
# the CUSUM hold
# ---------------------------------------------------------------------------
def test_the_cusum_reference_holds_the_mewma_at_its_release_level(motor, tank):
    from faultwatch.sequential import quadratic_form

    for model in (motor[0], tank[0]):
        p = len(model.outputs_)
        for j in range(p):
            z = np.zeros((1, p))
            z[0, j] = model.cusum_reference_[j]  # the MEWMA of a steady shift
            t2 = quadratic_form(z, model.precision_)[0]
            assert t2 == pytest.approx(model.release_, rel=1e-12)
        assert model.cusum_cap_ == model.cusum_level_ + model._off_delay()
        # the hold level is no lower than the CUSUM of white noise at that
        # quantile would be: cross-validated innovations are not whiter than that
        assert model.cusum_level_ > 0


def _whitened_shift(model, rng, shift):
    """Whitened innovations: 300 normal samples, a 6-sigma jump on the first
    output for 50, a steady shift of ``shift`` times its reference for 5 000,
    then 650 normal samples again."""
    p = len(model.outputs_)
    eps = rng.normal(size=(6000, p))
    eps[300:350, 0] += 6.0
    eps[350:5350, 0] += shift * model.cusum_reference_[0]
    return eps


@pytest.mark.parametrize("seed", [0, 1])
def test_the_cusum_level_keeps_one_alarm_through_dips_and_ends_after_the_shift(
    motor, seed
):
    model = motor[0]
    eps = _whitened_shift(model, np.random.default_rng(seed), 1.5)
    outside = np.zeros(eps.shape[0], dtype=bool)

    def alarm_of(m):
        return m._decide(eps, outside, None, KalmanState([], [], [], [0.0, 0.0]))[6]

    held = alarm_of(model)
    rises = np.flatnonzero(np.diff(held.astype(int)) == 1) + 1
    assert rises.tolist() == [rises[0]] and 300 <= rises[0] <= 310
    assert held[rises[0] : 5350].all()
    # the shift ends: the capped sums fall below the hold level within the
    # off-delay, then the off-delay itself (and the MEWMA's few samples)
    assert not held[5350 + 3 * model._off_delay() + 10 :].any()
    # the MEWMA alone lets the alarm drop while its statistic dips below the
    # release level, and it comes back: several alarms for one shift
    alone = copy.deepcopy(model)
    alone.cusum_hold = False
    free = alarm_of(alone)
    assert np.count_nonzero(np.diff(free[300:5350].astype(int)) == 1) > 1
    # below the reference the sums fall: after the jump, a shift of half of it
    # is not held (it is the MEWMA's to judge, and it is below the release level)
    eps = _whitened_shift(model, np.random.default_rng(seed), 0.5)
    small = alarm_of(model)
    assert small[350 + 3 * model._off_delay() + 10 : 5350].mean() < 0.05


def test_a_hold_level_of_zero_still_lets_an_alarm_end(motor):
    # training innovations so smooth that 99 % of the sums are 0 would give a hold
    # level of 0: the alarm must then end once every sum is back at 0
    model = copy.deepcopy(motor[0])
    model.cusum_level_ = 0.0  # the cap follows: the off-delay
    eps = np.zeros((600, len(model.outputs_)))
    eps[100:150, 0] = 8.0
    state = KalmanState([], [], [], [0.0] * len(model.outputs_))
    alarm = model._decide(eps, np.zeros(600, dtype=bool), None, state)[6]
    assert alarm[110:150].all() and not alarm[250:].any()
