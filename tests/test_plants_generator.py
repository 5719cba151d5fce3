"""The simulator's settings beyond the thesis' rig: coarser DAQ cards, coloured
(AR(1)) noise, other sample times, chirp and operator-staircase profiles; and the
defaults left exactly as they were."""

from __future__ import annotations

import hashlib

import numpy as np
import pandas as pd
import pytest

from faultwatch import plants as P
from faultwatch.exceptions import DataError

MOTOR = P.DCMotor()
TANK = P.TankProcess()


def _digest(result: P.SimulationResult) -> str:
    h = hashlib.sha256()
    for frame in (result.data, result.truth):
        h.update(",".join(frame.columns).encode())
        h.update(np.round(frame.to_numpy(dtype=np.float64), 9).tobytes())
    return h.hexdigest()[:20]


def _lag_correlation(x: np.ndarray, lag: int) -> float:
    x = np.asarray(x, dtype=np.float64) - np.mean(x)
    return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))


# ------------------------------------------------------------------ defaults unchanged
def test_default_runs_are_byte_identical_to_before_the_new_settings():
    # digests computed with the simulator as it was before daq_bits,
    # noise_correlation, chirp and staircase existed (commit d6351b9)
    runs = {
        "c1a505ebd2604b9d7399": P.simulate(
            MOTOR,
            2.0,
            u=P.square_wave(2.0, 6.0, 1.0),
            rng=1,
            faults=[P.SensorBias(signal="speed", bias=30.0, start=0.5, duration=0.5)],
        ),
        "8754c6e83248c426aa3b": P.simulate(
            MOTOR,
            2.0,
            setpoint=P.step(1000.0, 1200.0, 0.5),
            initial="steady",
            rng=2,
            faults=[P.ActuatorOffset(offset=-1.0, start=1.0, duration=0.5)],
        ),
        "5476ca6470bb38d6550f": P.simulate(
            TANK,
            40.0,
            setpoint=5.0,
            rng=3,
            faults=[
                P.SensorDrift(signal="level", slope=0.01, start=20.0, duration=10.0)
            ],
        ),
    }
    for expected, run in runs.items():
        assert _digest(run) == expected
        assert "daq_bits" not in run.labels and "noise_correlation" not in run.labels


def test_explicit_defaults_give_the_default_run():
    kwargs = dict(setpoint=1112.0, initial="steady", rng=4)
    plain = P.simulate(MOTOR, 0.5, **kwargs)
    explicit = P.simulate(
        MOTOR, 0.5, daq_bits=16, noise_correlation={"speed": 0.0}, **kwargs
    )
    pd.testing.assert_frame_equal(plain.data, explicit.data)
    pd.testing.assert_frame_equal(plain.truth, explicit.truth)
    assert plain.labels == explicit.labels
    volts = np.linspace(-11.0, 11.0, 2001)
    assert np.array_equal(P.quantize(volts), P.quantize(volts, 16))


# ---------------------------------------------------------------------- quantisation
def test_quantize_with_other_resolutions():
    for bits in (8, 12, 13):
        lsb = 20.0 / 2**bits
        assert P.quantize(np.array([0.49 * lsb]), bits)[0] == 0.0
        assert P.quantize(np.array([0.51 * lsb]), bits)[0] == lsb
        assert P.quantize(np.array([12.0]), bits)[0] == pytest.approx(10.0 - lsb)
        assert P.quantize(np.array([-12.0]), bits)[0] == -10.0


@pytest.mark.parametrize("loop", ["open", "closed"])
def test_a_coarser_card_puts_every_reading_on_its_grid(loop):
    bits = 12
    lsb = 20.0 / 2**bits
    drive = {"u": 6.0} if loop == "open" else {"setpoint": 1112.0}
    run = P.simulate(MOTOR, 1.0, initial="steady", rng=6, daq_bits=bits, **drive)
    assert run.labels["daq_bits"] == bits
    gains = {"speed": MOTOR.params.tacho_gain, "current": MOTOR.params.current_gain}
    for signal, gain in gains.items():
        codes = (run.data[signal].to_numpy() * gain + 10.0) / lsb
        assert np.allclose(codes, np.round(codes), atol=1e-6), signal
        steps = np.diff(np.unique(run.data[signal].to_numpy()))
        assert steps.min() == pytest.approx(lsb / gain, rel=1e-9), signal
    error = run.data["current"] - run.truth["current"]
    fine = P.simulate(MOTOR, 1.0, initial="steady", rng=6, **drive)
    # the same noise, read with a 16x coarser step: the reading error grows
    assert error.std() > (fine.data["current"] - fine.truth["current"]).std()


# ---------------------------------------------------------------------- coloured noise
def test_ar1_noise_has_the_set_autocorrelation_and_unit_variance():
    e = np.random.default_rng(0).standard_normal(200_000)
    for a in (0.5, 0.9, -0.3):
        x = P.ar1_noise(e, a)
        assert x[0] == e[0]
        assert np.std(x) == pytest.approx(1.0, abs=0.03)
        assert _lag_correlation(x, 1) == pytest.approx(a, abs=0.01)
        assert _lag_correlation(x, 3) == pytest.approx(a**3, abs=0.015)
    assert np.array_equal(P.ar1_noise(e, 0.0), e)


def test_coloured_measurement_and_disturbance_noise_reach_the_run():
    fault = P.SensorBias(signal="current", bias=0.02, start=5.0, duration=2.0)
    run = P.simulate(
        MOTOR,
        20.0,
        u=6.0,
        initial="steady",
        rng=7,
        quantize=False,
        faults=[fault],
        noise_correlation={"speed": 0.8, "load_torque": 0.95},
    )
    assert run.labels["noise_correlation"] == {"speed": 0.8, "load_torque": 0.95}
    clean = run.fault_free()
    speed_error = (clean.data["speed"] - clean.truth["speed"]).to_numpy()
    assert _lag_correlation(speed_error, 1) == pytest.approx(0.8, abs=0.03)
    assert speed_error.std() == pytest.approx(MOTOR.default_noise["speed"], rel=0.1)
    current_error = (clean.data["current"] - clean.truth["current"]).to_numpy()
    assert abs(_lag_correlation(current_error, 1)) < 0.05  # still white
    torque = run.truth["load_torque"].to_numpy()
    assert _lag_correlation(torque, 1) == pytest.approx(0.95, abs=0.02)
    # the twin shares the coloured noise: outside the fault the runs are equal
    outside = ~((run.data["time"] >= 5.0) & (run.data["time"] < 7.0)).to_numpy()
    assert np.array_equal(
        run.data["current"].to_numpy()[outside],
        clean.data["current"].to_numpy()[outside],
    )
    assert np.array_equal(run.data["speed"], clean.data["speed"])


def test_a_wandering_tank_outflow_moves_the_open_loop_level_more():
    common = dict(u=7.0, initial="steady", rng=8, noise={"level": 0.0, "flow": 0.0})
    white = P.simulate(TANK, 300.0, **common)
    wander = P.simulate(
        TANK, 300.0, noise_correlation={"outflow": float(np.exp(-0.005 / 10))}, **common
    )
    assert wander.truth["level"].std() > 5 * white.truth["level"].std()


def test_noise_correlation_validation():
    with pytest.raises(DataError, match="unknown noise channel"):
        P.simulate(MOTOR, 0.1, u=6.0, noise_correlation={"level": 0.5})
    with pytest.raises(DataError, match=r"\(-1, 1\)"):
        P.simulate(MOTOR, 0.1, u=6.0, noise_correlation={"speed": 1.0})
    with pytest.raises(TypeError, match="mapping"):
        P.simulate(MOTOR, 0.1, u=6.0, noise_correlation=0.5)
    with pytest.raises(DataError, match="daq_bits"):
        P.simulate(MOTOR, 0.1, u=6.0, daq_bits=1)
    with pytest.raises(TypeError, match="daq_bits"):
        P.simulate(MOTOR, 0.1, u=6.0, daq_bits=12.0)


# ----------------------------------------------------------------------- sample time
@pytest.mark.parametrize(("ts", "substeps"), [(0.01, 20), (0.0025, 5)])
def test_other_sample_times_are_honoured_and_keep_the_physics(ts, substeps):
    kwargs = dict(setpoint=P.step(1000.0, 1200.0, 0.5), initial="steady", rng=9)
    run = P.simulate(MOTOR, 2.0, ts=ts, substeps=substeps, **kwargs)
    assert len(run.data) == round(2.0 / ts) and run.labels["ts"] == ts
    assert np.allclose(np.diff(run.data["time"]), ts)
    assert run.labels["operating_changes"] == [pytest.approx(0.5)]
    # without noise the loop reaches the same speed whatever the sample time
    quiet = P.simulate(MOTOR, 2.0, ts=ts, substeps=substeps, noise="none", **kwargs)
    base = P.simulate(MOTOR, 2.0, noise="none", **kwargs)
    assert quiet.truth["speed"].iloc[-1] == pytest.approx(1200.0, abs=0.5)
    assert base.truth["speed"].iloc[-1] == pytest.approx(1200.0, abs=0.5)
    tank = P.simulate(TANK, 60.0, ts=ts, setpoint=5.0, rng=9)
    assert len(tank.data) == round(60.0 / ts)
    assert tank.truth["level"].iloc[-1] == pytest.approx(5.0, abs=0.1)


# -------------------------------------------------------------------------- profiles
def test_chirp_sweeps_its_period_within_its_range():
    profile = P.chirp(2.0, 6.0, 4.0, 0.5, 20.0)
    t = np.arange(0.0, 30.0, 0.001)
    v = profile(t)
    assert v.min() >= 2.0 - 1e-9 and v.max() <= 6.0 + 1e-9
    assert v[0] == pytest.approx(4.0)  # phase 0: starts at the middle
    rising = np.flatnonzero((v[:-1] < 4.0) & (v[1:] >= 4.0))
    # the first cycle ends where the swept frequency 0.25 exp(k t) Hz, with
    # k = ln(8) / 20 s, has integrated to one cycle
    k = np.log(8.0) / 20.0
    assert t[rising[0]] == pytest.approx(np.log(1 + 4.0 * k) / k, abs=0.002)
    periods = np.diff(t[rising])
    assert periods[-1] == pytest.approx(0.5, rel=0.01)  # fast after the sweep
    assert np.all(np.diff(periods[periods > 0.6]) < 0)  # faster and faster
    assert np.abs(np.diff(v)).max() < 0.03  # continuous
    plain = P.chirp(2.0, 6.0, 4.0, 4.0, 20.0, phase=1.0)
    assert np.allclose(plain(t), 4.0 + 2.0 * np.sin(2 * np.pi * t / 4.0 + 1.0))
    assert profile.description["kind"] == "chirp"
    with pytest.raises(DataError, match="low < high"):
        P.chirp(6.0, 2.0, 4.0, 1.0, 10.0)
    with pytest.raises(DataError, match="> 0"):
        P.chirp(2.0, 6.0, 0.0, 1.0, 10.0)


def test_staircase_overshoots_each_move_then_settles():
    profile = P.staircase(
        1000.0, [(1.0, 1200.0), (3.0, 900.0)], overshoot=[0.25, 0.5], hold=0.4
    )
    t = np.array([0.0, 0.99, 1.0, 1.39, 1.4, 2.99, 3.0, 3.39, 3.4, 9.0])
    expected = [1000, 1000, 1250, 1250, 1200, 1200, 750, 750, 900, 900]
    assert np.allclose(profile(t), expected)
    flat = P.staircase(5.0, [(10.0, 7.0)])
    assert np.allclose(flat(np.array([0.0, 9.9, 10.0])), [5.0, 5.0, 7.0])
    assert profile.description["kind"] == "staircase"
    run = P.simulate(MOTOR, 4.0, setpoint=profile, initial="steady", rng=1)
    assert run.labels["operating_changes"] == pytest.approx([1.0, 1.4, 3.0, 3.4])
    with pytest.raises(DataError, match="before the next move"):
        P.staircase(1.0, [(1.0, 2.0), (1.5, 3.0)], overshoot=0.2, hold=0.5)
    with pytest.raises(DataError, match="increasing"):
        P.staircase(1.0, [(2.0, 2.0), (1.0, 3.0)])
    with pytest.raises(DataError, match=">= 0"):
        P.staircase(1.0, [(1.0, 2.0)], overshoot=-0.1)
