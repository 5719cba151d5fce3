"""The fault injector: sizes in training sd on exactly the labelled rows, frozen
values, endings, determinism by seed, and the case grid."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from faultwatch.exceptions import DataError
from faultwatch.studies import inject

TRAIN = 100


def _recording(rows: int = 400, seed: int = 1) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    index = pd.date_range("2020-01-01", periods=rows, freq="s", name="datetime")
    return pd.DataFrame(
        {
            "Accelerometer1RMS": 0.2 + 0.01 * rng.standard_normal(rows),
            "Pressure": 1.0 + 0.05 * rng.standard_normal(rows),
            "Temperature": 70.0 + np.cumsum(0.01 * rng.standard_normal(rows)),
        },
        index=index,
    )


def _one(kind: str, ending: str = "return", seed: int = 3, size: float = 3.0):
    return inject.inject_fault(
        _recording(),
        kind=kind,
        tag="Pressure",
        size_sd=size,
        onset=150,
        end=250,
        train_rows=TRAIN,
        ending=ending,
        seed=seed,
    )


def test_bias_shifts_exactly_the_labelled_rows_of_that_tag_by_k_training_sd():
    base = _recording()
    frame, labels, description = _one("bias", size=3.0)
    sd = base["Pressure"].iloc[:TRAIN].std(ddof=1)
    assert description["sd"] == pytest.approx(sd)
    delta = frame - base
    labelled = labels.to_numpy() == 1
    assert np.flatnonzero(labelled).tolist() == list(range(150, 250))
    np.testing.assert_allclose(delta["Pressure"].to_numpy()[labelled], 3.0 * sd)
    assert (delta["Pressure"].to_numpy()[~labelled] == 0).all()
    assert (delta.drop(columns="Pressure").to_numpy() == 0).all()
    assert frame.index.equals(base.index) and labels.index.equals(base.index)


def test_the_input_frame_is_not_changed():
    base = _recording()
    copy = base.copy()
    inject.inject_fault(
        base,
        kind="bias",
        tag="Pressure",
        size_sd=2,
        onset=150,
        end=200,
        train_rows=TRAIN,
    )
    pd.testing.assert_frame_equal(base, copy)


def test_stuck_repeats_the_last_value_before_the_onset():
    base = _recording()
    frame, _, _ = _one("stuck")
    stuck = frame["Pressure"].to_numpy()[150:250]
    assert (stuck == base["Pressure"].iloc[149]).all()
    np.testing.assert_array_equal(
        frame["Pressure"].to_numpy()[250:], base["Pressure"].to_numpy()[250:]
    )


def test_drift_ramps_to_k_sd_and_settle_keeps_half_of_it():
    base = _recording()
    sd = base["Pressure"].iloc[:TRAIN].std(ddof=1)
    frame, labels, _ = _one("drift", ending="settle", size=4.0)
    delta = (frame - base)["Pressure"].to_numpy()
    assert delta[249] == pytest.approx(4.0 * sd)
    assert np.all(np.diff(delta[150:250]) > 0)
    np.testing.assert_allclose(delta[250:], inject.SETTLE_FRACTION * 4.0 * sd)
    assert labels.iloc[250:].sum() == 0


@pytest.mark.parametrize("kind", ["noise", "intermittent"])
def test_random_kinds_are_deterministic_by_seed(kind):
    a, _, _ = _one(kind, seed=7)
    b, _, _ = _one(kind, seed=7)
    c, _, _ = _one(kind, seed=8)
    pd.testing.assert_frame_equal(a, b)
    assert not a.equals(c)


def test_vibration_adds_band_power_on_accelerometers_only():
    base = _recording()
    frame, _, _ = inject.inject_fault(
        base,
        kind="vibration",
        tag="Accelerometer1RMS",
        size_sd=4,
        onset=150,
        end=250,
        train_rows=TRAIN,
    )
    grown = frame["Accelerometer1RMS"].to_numpy()[150:250]
    assert (grown > base["Accelerometer1RMS"].to_numpy()[150:250]).all()
    with pytest.raises(DataError, match="accelerometer"):
        _one("vibration")


def test_a_window_in_the_training_rows_is_refused():
    with pytest.raises(DataError, match="training"):
        inject.inject_fault(
            _recording(),
            kind="bias",
            tag="Pressure",
            size_sd=1,
            onset=50,
            end=80,
            train_rows=TRAIN,
        )


def test_fault_cases_cover_every_kind_tag_size_and_are_deterministic():
    layout = inject.InjectionLayout(TRAIN, (20, 60), (40, 80), 50, 10)
    base = _recording()
    cases = inject.fault_cases(base, layout, sizes=(2.0, 4.0), seed=5)
    again = inject.fault_cases(base, layout, sizes=(2.0, 4.0), seed=5)
    kinds = {(c.description["kind"], c.description["tag"]) for c in cases}
    assert ("vibration", "Accelerometer1RMS") in kinds
    assert ("vibration", "Pressure") not in kinds
    # per tag: bias, drift x 2 endings x 2 sizes, stuck once, 3 kinds x 2 sizes
    per_tag = 2 * 2 * 2 + 1 + 3 * 2
    assert len(cases) == 3 * per_tag + 2
    for case, twin in zip(cases, again, strict=True):
        pd.testing.assert_frame_equal(case.frame, twin.frame)
        assert case.description == twin.description
        d = case.description
        assert d["onset"] >= TRAIN + 20 and d["end"] - d["onset"] >= 40
        assert len(case.frame) == d["end"] + 50
        pd.testing.assert_frame_equal(case.frame.iloc[:TRAIN], base.iloc[:TRAIN])


def test_tep_recording_is_d00_then_d00_te():
    frame = inject.tep_normal_recording()
    assert frame.shape == (1460, 52)


def test_bias_on_the_real_tep_recording_shifts_only_its_labelled_rows():
    base = inject.tep_normal_recording()
    cases = inject.fault_cases(
        base, inject.TEP_LAYOUT, tags=["xmeas_09"], kinds=("bias",), sizes=(2.0,)
    )
    assert [c.description["ending"] for c in cases] == ["return", "settle"]
    frame, labels, description = cases[0]
    sd = base["xmeas_09"].iloc[: inject.TEP_LAYOUT.train_rows].std(ddof=1)
    delta = (frame - base.iloc[: len(frame)]).to_numpy().copy()
    rows = labels.to_numpy() == 1
    np.testing.assert_allclose(delta[rows, base.columns.get_loc("xmeas_09")], 2 * sd)
    delta[rows, base.columns.get_loc("xmeas_09")] = 0
    assert not delta.any()
    assert description["onset"] >= inject.TEP_LAYOUT.train_rows + 100


def test_held_out_kinds_gain_and_quantised():
    frame = _recording()
    training = frame["Pressure"].iloc[:TRAIN]
    mean, sd = training.mean(), training.std(ddof=1)
    gain, labels, _ = _one("gain", size=6.0)
    rows = labels.to_numpy() == 1
    before = frame["Pressure"].to_numpy()[rows] - mean
    np.testing.assert_allclose(gain["Pressure"].to_numpy()[rows] - mean, 2.5 * before)
    quantised, _, _ = _one("quantised", size=3.0)
    values = quantised["Pressure"].to_numpy()[rows] / (1.5 * sd)
    np.testing.assert_allclose(values, np.round(values), atol=1e-9)
    np.testing.assert_array_equal(
        quantised["Pressure"].to_numpy()[~rows], frame["Pressure"].to_numpy()[~rows]
    )


def test_the_development_grid_never_injects_the_held_out_kinds():
    cases = inject.fault_cases(
        _recording(2000),
        inject.InjectionLayout(TRAIN, (50, 100), (100, 200), 100, 20),
        sizes=(4.0,),
    )
    kinds = {c.description["kind"] for c in cases}
    assert not kinds & set(inject.HELD_OUT_KINDS)
    held = inject.fault_cases(
        _recording(2000),
        inject.InjectionLayout(TRAIN, (50, 100), (100, 200), 100, 20),
        kinds=inject.HELD_OUT_KINDS,
        sizes=(3.0,),
    )
    assert {c.description["kind"] for c in held} == set(inject.HELD_OUT_KINDS)
