"""The frozen-tag test (faultwatch.frozen) and its place in DriftAwareMonitor."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from faultwatch import DriftAwareMonitor
from faultwatch.drift import DriftAwareState
from faultwatch.exceptions import DataError
from faultwatch.frozen import (
    collapse,
    frozen_scale,
    frozen_training,
    increment_spread,
    merge_frozen_training,
    spread_kernel,
)
from faultwatch.studies.candidates import FrozenTagCheck
from faultwatch.testing import fit_partitioned

WINDOW = 30


def _noise(rows: int, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    return pd.DataFrame(rng.normal(size=(rows, 3)), columns=["a", "b", "c"])


def _frozen_stream(k: int = 300) -> pd.DataFrame:
    """Normal noise; tag ``b`` alternates ±1 on the 30 rows before ``k`` (so
    every window that reaches back before ``k`` varies), then sticks at 0 (its
    training mean) from row ``k`` on."""
    frame = _noise(700, seed=1)
    frame.loc[k - 30 : k - 1, "b"] = np.tile([1.0, -1.0], 15)
    frame.loc[k:, "b"] = 0.0
    return frame


# ---------------------------------------------------------------------------
# the maths
# ---------------------------------------------------------------------------
def test_increment_spread_is_the_std_of_the_differences_of_each_window():
    values = np.array([[0.0], [1.0], [3.0], [3.0], [2.0], [6.0]])
    spread, tail = increment_spread(values, 4)
    # windows of 4 rows, 3 differences each: rows 3, 4, 5
    assert np.isnan(spread[:3]).all()
    for t, steps in ((3, [1, 2, 0]), (4, [2, 0, -1]), (5, [0, -1, 4])):
        assert spread[t, 0] == pytest.approx(np.std(steps, ddof=1), rel=1e-15)
    assert tail.tolist() == [[3.0], [2.0], [6.0]]


def test_the_kernel_matches_numpy_on_sliding_windows():
    rng = np.random.default_rng(2)
    values = rng.normal(size=(300, 3)) * [1.0, 1e-4, 1e4] + [0.0, 5.0, -1e6]
    spread, _ = increment_spread(values, WINDOW)
    windows = np.lib.stride_tricks.sliding_window_view(values, WINDOW, axis=0)
    reference = np.diff(windows, axis=2).std(axis=2, ddof=1)  # (n - 29, 3)
    np.testing.assert_allclose(spread[WINDOW - 1 :], reference, rtol=1e-12)
    steps = np.ascontiguousarray(np.diff(values, axis=0).T[:, : 10 + WINDOW - 2])
    compiled, plain = np.empty((3, 10)), np.empty((3, 10))
    spread_kernel(steps, WINDOW - 1, compiled)
    spread_kernel.py_func(steps, WINDOW - 1, plain)
    assert np.array_equal(compiled, plain)


def test_increment_spread_chunked_equals_batch_exactly():
    rng = np.random.default_rng(3)
    values = rng.normal(size=(500, 4)) * [1.0, 1e3, 1e-3, 5.0] + [0.0, 1e6, 2.0, -7.0]
    batch, _ = increment_spread(values, WINDOW)
    for cuts in ([1, 2, 3], [29, 30, 31], [7, 100, 101, 388]):
        parts, tail = [], None
        for lo, hi in zip([0, *cuts], [*cuts, len(values)], strict=True):
            part, tail = increment_spread(values[lo:hi], WINDOW, tail)
            parts.append(part)
        assert np.array_equal(np.vstack(parts), batch, equal_nan=True)


def test_a_constant_tag_is_not_checked_and_a_constant_window_reads_the_cap():
    training = np.column_stack([np.full(200, 4.2), np.arange(200.0) % 7])
    scale, checked = frozen_scale(frozen_training([training], WINDOW), 0.1)
    assert scale[0] == 0.0 and not checked[0]
    assert checked[1]
    values = collapse(np.array([[0.0], [np.nan], [2.0]]), np.array([1.0]), 0.1)
    assert values.ravel().tolist() == [20.0, 0.0, 0.5]


def test_a_quantised_training_tag_is_not_checked():
    rng = np.random.default_rng(5)
    smooth = np.cumsum(rng.normal(scale=0.02, size=400))
    quantised = np.round(smooth / 0.5) * 0.5  # a coarse step: long flat stretches
    training = np.column_stack([rng.normal(size=400), quantised])
    _, checked = frozen_scale(frozen_training([training], WINDOW), 0.1)
    assert checked.tolist() == [True, False]
    frame = pd.DataFrame(training, columns=["noise", "step"])
    detector = DriftAwareMonitor().fit(frame)
    assert detector.frozen_checked_.tolist() == [True, False]
    stuck = frame.copy()
    stuck.loc[200:, "step"] = stuck.loc[199, "step"]
    frozen = detector.evaluate(stuck).statistics["frozen"]
    assert not (frozen > 10.0).any()  # the unchecked tag never counts


def test_training_differences_and_windows_stay_within_each_run():
    rng = np.random.default_rng(7)
    first = rng.normal(size=(200, 2))
    second = rng.normal(size=(200, 2)) + 50.0  # a jump where the runs meet
    first[-15:, 1] = 0.0  # 15 flat rows, then 15 more at the start of the next
    second[:15, 1] = 0.0
    merged = frozen_training([first, second], WINDOW)
    steps = np.vstack([np.diff(first, axis=0), np.diff(second, axis=0)])
    assert merged.n == 398
    scale, checked = frozen_scale(merged, 0.1)
    np.testing.assert_allclose(scale, steps.std(axis=0, ddof=1), rtol=1e-13)
    assert checked.tolist() == [True, True]  # no window spans the two runs
    joined = frozen_training([np.vstack([first, second])], WINDOW)
    assert frozen_scale(joined, 0.1)[1].tolist() == [True, False]
    # merging is the same as summarising the runs one by one
    one = merge_frozen_training(
        frozen_training([first], WINDOW), frozen_training([second], WINDOW)
    )
    np.testing.assert_allclose(one.squares, merged.squares, rtol=1e-13)
    # the detector, fitted on the runs, in memory and by folds
    columns = ["x", "y"]
    runs = [pd.DataFrame(first, columns=columns), pd.DataFrame(second, columns=columns)]
    fitted = DriftAwareMonitor().fit(runs)
    assert fitted.frozen_checked_.tolist() == [True, True]
    np.testing.assert_allclose(fitted.frozen_scale_, scale, rtol=1e-13)
    by_folds = fit_partitioned(DriftAwareMonitor(), runs, batch_rows=37)
    assert by_folds.frozen_checked_.tolist() == [True, True]
    np.testing.assert_allclose(by_folds.frozen_scale_, scale, rtol=1e-12)


def test_the_study_check_uses_the_same_maths():
    train = _noise(400)
    check = FrozenTagCheck(window=WINDOW, ratio=0.1).fit(train)
    detector = DriftAwareMonitor().fit(train)
    assert np.array_equal(check.diff_scale_, detector.frozen_scale_)
    assert np.array_equal(check.checked_, detector.frozen_checked_)
    stream = _frozen_stream()
    alarm, names, _ = check.evaluate(stream)
    result = detector.evaluate(stream)
    assert np.array_equal(alarm, result.exceed["frozen"]) and names == ["b"]


# ---------------------------------------------------------------------------
# the detector
# ---------------------------------------------------------------------------
def test_a_tag_frozen_from_row_k_alarms_from_row_k_plus_window_minus_one():
    k = 300
    train, stream = _noise(400), _frozen_stream(k)
    detector = DriftAwareMonitor().fit(train)
    without = DriftAwareMonitor(frozen_window=None).fit(train).evaluate(stream)
    result = detector.evaluate(stream)
    first = k + WINDOW - 1  # the first window whose 29 differences are all 0
    frozen = result.statistics["frozen"]
    assert np.flatnonzero(result.exceed["frozen"])[0] == first
    assert (frozen[first:] == 20.0).all()  # a constant window reads 2 / ratio
    assert result.limits["frozen"][0] == 10.0
    assert result.alarm[first:].all()
    assert not without.alarm[first:].any()  # only the check sees it
    assert np.array_equal(result.alarm[:first], without.alarm[:first])
    index = result.columns["index"]
    assert (index[first:] >= 2.0).all()
    assert np.array_equal(index[:first], without.columns["index"][:first])
    blame = result.blame
    assert (blame.iloc[first:].idxmax(axis=1) == "b").all()
    assert "frozen-tag check over 30 rows" in detector.summary()


def test_the_alarm_clears_once_the_tag_moves_again():
    train, stream = _noise(400), _frozen_stream(300)
    stream.loc[450:, "b"] = _noise(700, seed=9).loc[450:, "b"]
    result = DriftAwareMonitor().fit(train).evaluate(stream)
    assert result.alarm[340:450].all()
    assert not result.alarm[470:].any()


@pytest.mark.parametrize("params", [{}, {"relearn_rate": 1 / 300}])
def test_chunked_equals_batch_with_arbitrary_chunks(params):
    train, stream = _noise(400), _frozen_stream(300)
    detector = DriftAwareMonitor(**params).fit(train)
    batch = detector.evaluate(stream)
    rng = np.random.default_rng(11)
    for _ in range(4):
        cuts = np.sort(rng.choice(np.arange(1, len(stream)), size=9, replace=False))
        state, parts = None, []
        for lo, hi in zip([0, *cuts], [*cuts, len(stream)], strict=True):
            part = detector.evaluate(stream.iloc[lo:hi], state=state)
            parts.append(part)
            text = json.dumps(part.state.to_dict())
            state = DriftAwareState.from_dict(json.loads(text))
        assert np.array_equal(np.concatenate([p.alarm for p in parts]), batch.alarm)
        for name in batch.statistics:
            joined = np.concatenate([p.statistics[name] for p in parts])
            assert np.array_equal(joined, batch.statistics[name]), name
        index = np.concatenate([p.columns["index"] for p in parts])
        assert np.array_equal(index, batch.columns["index"])
        blame = pd.concat([p.blame for p in parts], ignore_index=True)
        assert np.array_equal(blame.to_numpy(), batch.blame.to_numpy())


def test_a_state_saved_without_the_tail_still_loads():
    train, stream = _noise(400), _frozen_stream(300)
    detector = DriftAwareMonitor().fit(train)
    head = detector.evaluate(stream.iloc[:100])
    saved = head.state.to_dict()
    assert len(saved["frozen_tail"]) == WINDOW - 1
    del saved["frozen_tail"]
    state = DriftAwareState.from_dict(saved)
    rest = detector.evaluate(stream.iloc[100:], state=state)
    restarted = detector.evaluate(stream.iloc[100:])
    # the check starts afresh: the frozen statistic is that of a new stream
    assert np.array_equal(rest.statistics["frozen"], restarted.statistics["frozen"])


def test_a_model_saved_before_the_check_loads_with_it_off():
    train, stream = _noise(400), _frozen_stream(300)
    current = DriftAwareMonitor().fit(train).to_dict()
    old = json.loads(json.dumps(current))
    for key in ("frozen_window", "frozen_ratio"):
        del old["params"][key]
    del old["frozen_scale"], old["frozen_checked"]
    loaded = DriftAwareMonitor.from_dict(old)
    assert loaded.frozen_window is None
    assert loaded.to_dict() == old  # the same file, so the same fingerprint
    assert "frozen" not in loaded.summary()
    result = loaded.evaluate(stream)
    off = DriftAwareMonitor(frozen_window=None).fit(train)
    assert off.to_dict() == old
    expected = off.evaluate(stream)
    assert list(result.statistics) == ["residual", "level"]
    assert np.array_equal(result.alarm, expected.alarm)
    assert np.array_equal(result.columns["index"], expected.columns["index"])
    assert "frozen_tail" not in result.state.to_dict()
    assert not result.alarm[329:].all()  # the stuck tag goes unseen, as before


def test_a_model_with_the_check_round_trips():
    detector = DriftAwareMonitor(frozen_window=20, frozen_ratio=0.2).fit(_noise(400))
    data = json.loads(json.dumps(detector.to_dict(), allow_nan=False))
    loaded = DriftAwareMonitor.from_dict(data)
    assert loaded.fingerprint() == detector.fingerprint()
    assert loaded.frozen_window == 20 and loaded.frozen_ratio == 0.2
    stream = _frozen_stream(300)
    assert np.array_equal(
        loaded.evaluate(stream).alarm, detector.evaluate(stream).alarm
    )
    broken = dict(data, frozen_checked=[True])
    with pytest.raises(DataError, match="frozen_checked"):
        DriftAwareMonitor.from_dict(broken)


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"frozen_window": 2}, "frozen_window must be at least 3"),
        ({"frozen_ratio": 0.5}, "frozen_ratio must lie in"),
        ({"frozen_ratio": 0.0}, "frozen_ratio must lie in"),
    ],
)
def test_bad_frozen_parameters_are_refused(params, message):
    with pytest.raises(DataError, match=message):
        DriftAwareMonitor(**params).fit(_noise(400))
