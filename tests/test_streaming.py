"""OnlineMonitor: chunked == batch, checkpoints; out-of-core fitting == in-memory."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from faultwatch import DataError, PCAMonitor
from faultwatch._base import Detector, Result
from faultwatch.alarms import alarm_events, apply_alarm_delays
from faultwatch.io.batches import fit_table_out_of_core
from faultwatch.moments import batch_moments, merge_moments
from faultwatch.monitor import fit_from_batches
from faultwatch.streaming import OnlineMonitor
from faultwatch.wavelets import CausalWaveletDenoiser, WaveletDenoiser

ROOT = Path(__file__).resolve().parents[1]
KINDS = ("fixed", "adaptive", "combined", "vsa")


def _series(n: int, seed: int, m: int = 5) -> np.ndarray:
    rng = np.random.default_rng(seed)
    mixing = np.random.default_rng(7).normal(size=(2, m))
    X = rng.normal(size=(n, 2)) @ mixing + 0.4 * rng.normal(size=(n, m)) + 10.0
    return X


TRAIN = _series(600, seed=1)
TEST = _series(700, seed=2)
TEST[300:420, 1] += 2.5  # a fault, so that alarms and events happen
TEST[550:560] *= 1.3


def _feed(online: OnlineMonitor, X: np.ndarray, sizes: list[int]):
    parts, i = [], 0
    for size in sizes:
        if i >= len(X):
            break
        chunk = X[i : i + size]
        parts.append(online.update(chunk[0] if size == 1 and len(chunk) else chunk))
        i += size
    if i < len(X):
        parts.append(online.update(X[i:]))
    return parts


def _column(parts, name: str) -> np.ndarray:
    return np.concatenate([np.asarray(getattr(p, name)) for p in parts])


def _check_equal(parts, batch, alarm=None) -> None:
    for name in ("t2", "q", "t2_limit", "q_limit"):
        np.testing.assert_allclose(
            _column(parts, name), getattr(batch, name), rtol=1e-12, atol=0, err_msg=name
        )
    for name in ("alarm_t2", "alarm_q"):
        np.testing.assert_array_equal(_column(parts, name), getattr(batch, name))
    expected = batch.alarm if alarm is None else alarm
    np.testing.assert_array_equal(np.concatenate([p.alarm for p in parts]), expected)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    kind=st.sampled_from(KINDS),
    rule=st.sampled_from(("t2", "q", "either", "both")),
    window=st.integers(2, 40),
    sizes=st.lists(st.one_of(st.just(1), st.integers(1, 90)), min_size=1, max_size=60),
    delays=st.tuples(st.integers(0, 3), st.integers(0, 3)),
)
def test_chunked_equals_batch(kind, rule, window, sizes, delays):
    model = PCAMonitor(n_components=2, threshold=kind, window=window, alarm_rule=rule)
    model.fit(TRAIN)
    online = OnlineMonitor(model, on_delay=delays[0], off_delay=delays[1])
    parts = _feed(online, TEST, sizes)
    batch = model.evaluate(TEST)
    alarm = apply_alarm_delays(batch.alarm, on_delay=delays[0], off_delay=delays[1])
    _check_equal(parts, batch, alarm)
    # events: the closed ones plus the open one equal the batch events
    closed = [e for p in parts for e in p.closed_events]
    spans = [(e["start"], e["end"]) for e in closed]
    if online.open_event is not None:
        spans.append((online.open_event["start"], len(TEST)))
    assert spans == [(e.start, e.end) for e in alarm_events(alarm)]
    assert online.n_rows == len(TEST)


@pytest.mark.parametrize("contributions", [False, True])
def test_events_of_one_chunk_equal_the_events_of_small_chunks(contributions):
    # many short alarm runs in one chunk (the events built at once) against the
    # same rows in chunks of 2-6 (most runs opened, extended and closed across
    # chunks); chunks of two or more rows score with the same floats
    model = PCAMonitor(n_components=2, threshold="fixed", confidence=0.8).fit(TRAIN)
    stamps = [f"t{i}" for i in range(len(TEST))]
    whole = OnlineMonitor(model, contributions=contributions)
    events = list(whole.update(TEST, time=stamps).closed_events)
    small = OnlineMonitor(model, contributions=contributions)
    bounds = np.cumsum([0] + [2 + i % 5 for i in range(len(TEST))])
    bounds = [int(b) for b in bounds[bounds < len(TEST) - 1]] + [len(TEST)]
    in_pieces = [
        e
        for lo, hi in itertools.pairwise(bounds)
        for e in small.update(TEST[lo:hi], time=stamps[lo:hi]).closed_events
    ]
    assert len(events) > 20
    # blame sums add the pieces' sums: equal to rounding, the rest exactly
    summed = ("blame_sum", "top")
    for a, b in zip(events, in_pieces, strict=True):
        if contributions:
            np.testing.assert_allclose(a["blame_sum"], b["blame_sum"], rtol=1e-12)
            assert [name for name, _ in a["top"]] == [name for name, _ in b["top"]]
        strip = [{k: v for k, v in e.items() if k not in summed} for e in (a, b)]
        assert json.dumps(strip[0]) == json.dumps(strip[1])  # every field, in order
    assert len(events) == len(in_pieces)
    assert (whole.open_event is None) == (small.open_event is None)


def test_single_rows_equal_batch_for_every_threshold():
    for kind in KINDS:
        model = PCAMonitor(n_components=2, threshold=kind, window=13).fit(TRAIN)
        online = OnlineMonitor(model)
        parts = [online.update(row) for row in TEST]
        _check_equal(parts, model.evaluate(TEST))


def test_overrides_and_dataframe_columns_by_name():
    model = PCAMonitor(n_components=2).fit(pd.DataFrame(TRAIN, columns=list("abcde")))
    online = OnlineMonitor(model, threshold="vsa", window=30, alarm_rule="q")
    shuffled = pd.DataFrame(TEST, columns=list("abcde"))[list("edcba")]
    parts = [online.update(shuffled.iloc[:1]), online.update(shuffled.iloc[1:])]
    batch = model.evaluate(
        pd.DataFrame(TEST, columns=list("abcde")),
        threshold="vsa",
        window=30,
        alarm_rule="q",
    )
    _check_equal(parts, batch)
    frame = parts[1].to_frame()
    assert frame.index[0] == 1 and list(frame.columns)[-1] == "alarm"


def test_checkpoint_round_trip_through_json():
    model = PCAMonitor(n_components=2, threshold="combined", window=200).fit(TRAIN)
    first = OnlineMonitor(model, on_delay=1, off_delay=2, contributions=True)
    for row in TEST[:315]:  # stop inside the fault: an event is open
        first.update(row)
    assert first.open_event is not None
    saved = json.loads(json.dumps(first.state_dict()))
    assert saved["n_rows"] == 315 and saved["open_event"]["start"] == 300
    second = OnlineMonitor.restore(model, saved)
    assert second.n_rows == 315 and second.open_event == first.open_event
    rest_a = first.update(TEST[315:])
    rest_b = second.update(TEST[315:])
    np.testing.assert_array_equal(rest_a.t2_limit, rest_b.t2_limit)
    np.testing.assert_array_equal(rest_a.alarm, rest_b.alarm)
    assert rest_a.closed_events == rest_b.closed_events
    event = rest_b.closed_events[0]
    assert event["top"][0][0] == "x1"  # the faulty variable leads the RBC ranking


def test_checkpoint_of_another_model_is_refused():
    model = PCAMonitor(n_components=2).fit(TRAIN)
    other = PCAMonitor(n_components=3).fit(TRAIN)
    state = OnlineMonitor(model).state_dict()
    with pytest.raises(DataError, match="another model"):
        OnlineMonitor(other).load_state_dict(state)
    with pytest.raises(DataError, match="settings"):
        OnlineMonitor(model, on_delay=2).load_state_dict(state)
    with pytest.raises(DataError, match="checkpoint"):
        OnlineMonitor(model).load_state_dict({"format": "x"})


def test_bad_rows_raise_and_leave_the_state_unchanged():
    model = PCAMonitor(n_components=2, threshold="adaptive", window=10).fit(TRAIN)
    online = OnlineMonitor(model)
    online.update(TEST[:15])
    before = online.state_dict()
    bad = TEST[15].copy()
    bad[2] = np.nan
    with pytest.raises(DataError, match="NaN"):
        online.update(bad)
    with pytest.raises(DataError, match="NaN"):
        online.update(np.vstack([TEST[15], bad]))
    with pytest.raises(DataError, match="features"):
        online.update(TEST[15, :3])
    assert online.state_dict() == before


def test_causal_denoiser_matches_batch_and_offline_is_refused():
    den = CausalWaveletDenoiser(wavelet="db2", level=2).fit(TRAIN)
    model = PCAMonitor(n_components=2, threshold="combined", window=25).fit(TRAIN)
    online = OnlineMonitor(model, denoiser=den)
    parts = _feed(online, TEST, [1, 5, 40, 1, 1, 200, 17])
    _check_equal(parts, model.evaluate(den.transform(TEST)))
    restored = OnlineMonitor.restore(model, online.state_dict(), denoiser=den)
    assert restored.denoiser.state_dict() == online.denoiser.state_dict()
    with pytest.raises(DataError, match="not causal"):
        OnlineMonitor(model, denoiser=WaveletDenoiser().fit(TRAIN))


class _CountState:
    def __init__(self, count: int) -> None:
        self.count = count

    def to_dict(self):
        return {"count": self.count}

    @classmethod
    def from_dict(cls, data):
        return cls(data["count"])


class _ThresholdDetector(Detector):
    """A minimal detector of the protocol: alarm when the row sum exceeds a limit."""

    method = "row-sum-test"
    state_type = _CountState
    fitted_attribute = "feature_names_in_"

    def __init__(self, limit: float = 1.0) -> None:
        self.limit = limit

    def fit(self, X, y=None):
        self.feature_names_in_ = [f"x{i}" for i in range(np.shape(X)[1])]
        return self

    def evaluate(self, X, *, state=None):
        X = np.asarray(X, dtype=float)
        count = 0 if state is None else state.count
        total = X.sum(axis=1)
        return Result(
            statistics={"sum": total},
            limits={"sum": self.limit},
            exceed={"sum": total > self.limit},
            alarm=total > self.limit,
            rule="sum",
            state=_CountState(count + len(X)),
            blame=pd.DataFrame(X, columns=self.feature_names_in_),
        )

    def to_dict(self):
        return {"limit": self.limit, "variables": self.feature_names_in_}

    @classmethod
    def from_dict(cls, data):
        detector = cls(data["limit"])
        detector.feature_names_in_ = list(data["variables"])
        return detector


def test_any_detector_of_the_protocol_plugs_in():
    online = OnlineMonitor(_ThresholdDetector(55.0).fit(TEST), contributions=True)
    parts = _feed(online, TEST, [1, 10, 100])
    expected = TEST.sum(axis=1) > 55.0
    np.testing.assert_array_equal(np.concatenate([p.alarm for p in parts]), expected)
    assert online.state_dict()["detector_state"] == {"count": len(TEST)}


# -- out of core -------------------------------------------------------------------


def test_merge_moments_equals_one_batch():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(1000, 4)) * [1, 10, 100, 1e3] + 1e4
    parts = [batch_moments(X[a:b]) for a, b in ((0, 7), (7, 500), (500, 1000))]
    merged = merge_moments(merge_moments(parts[0], parts[1]), parts[2])
    whole = batch_moments(X)
    assert merged.n == 1000
    np.testing.assert_allclose(merged.mean, whole.mean, rtol=1e-14)
    np.testing.assert_allclose(merged.scatter, whole.scatter, rtol=1e-10)


def _assert_same_model(a: PCAMonitor, b: PCAMonitor) -> None:
    assert a.n_components_ == b.n_components_ and a.n_samples_ == b.n_samples_
    assert list(a.feature_names_in_) == list(b.feature_names_in_)
    for name in ("mean_", "scale_", "eigenvalues_", "loadings_"):
        np.testing.assert_allclose(
            getattr(a, name), getattr(b, name), rtol=1e-10, atol=1e-10, err_msg=name
        )
    assert a.t2_limit_ == pytest.approx(b.t2_limit_, rel=1e-10)
    assert a.q_limit_ == pytest.approx(b.q_limit_, rel=1e-10)


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_out_of_core_fit_equals_in_memory_fit(tmp_path, suffix):
    from faultwatch.io import read_table, write_table

    rng = np.random.default_rng(4)
    frame = pd.DataFrame(
        _series(5003, seed=5, m=7), columns=[f"s{i}" for i in range(7)]
    )
    frame.insert(0, "time", np.arange(len(frame)) * 0.1)
    frame["s3"] += rng.normal(size=len(frame))
    path = tmp_path / f"train{suffix}"
    write_table(frame, path)
    if suffix == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        pq.write_table(pa.Table.from_pandas(frame), path, row_group_size=700)
    in_memory = PCAMonitor(n_components="cpv").fit(read_table(path).data)
    out_of_core = fit_table_out_of_core(path, batch_rows=611)
    _assert_same_model(out_of_core, in_memory)
    assert out_of_core.n_samples_ == 5003


def test_fit_from_batches_and_its_errors(tmp_path):
    frame = pd.DataFrame(TRAIN, columns=list("abcde"))
    model = fit_from_batches(
        (frame.iloc[i : i + 50] for i in range(0, 600, 50)),
        monitor=PCAMonitor(n_components=2),
    )
    _assert_same_model(model, PCAMonitor(n_components=2).fit(frame))
    with pytest.raises(DataError, match="variables"):
        fit_from_batches([frame, frame[list("edcba")]])
    with pytest.raises(DataError, match="PRESS"):
        fit_from_batches([frame], monitor=PCAMonitor(n_components="press"))
    bad = tmp_path / "bad.csv"
    text = frame.to_csv(index=False).splitlines()
    text[400] = text[400].replace(text[400].split(",")[1], "I/O Timeout")
    bad.write_text("\n".join(text) + "\n")
    with pytest.raises(DataError, match=r"'b'.*row 399"):
        fit_table_out_of_core(bad, batch_rows=64)
    back = tmp_path / "back.csv"
    timed = frame.copy()
    timed.insert(0, "time", np.arange(600.0))
    timed.loc[300, "time"] = 10.0
    timed.to_csv(back, index=False)
    with pytest.raises(DataError, match="backwards at row 300"):
        fit_table_out_of_core(back, batch_rows=64)


def test_benchmark_quick_mode_writes_its_files(tmp_path):
    run = subprocess.run(
        [
            sys.executable,
            str(ROOT / "benchmarks" / "run.py"),
            "--quick",
            "--out-dir",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["quick"] is True and results["sections"]
    assert "| " in (tmp_path / "results.md").read_text()


def test_track_takes_a_result_computed_elsewhere():
    """``update`` is ``evaluate`` then ``track``: the same alarms after delays,
    the same events and the same checkpoint, chunk by chunk."""
    model = PCAMonitor(n_components=2, threshold="combined", window=40).fit(TRAIN)
    settings = {"on_delay": 2, "off_delay": 3, "contributions": True}
    updated, tracked = (
        OnlineMonitor(model, **settings),
        OnlineMonitor(model, **settings),
    )
    state = None
    for lo, hi in ((0, 1), (1, 310), (310, 311), (311, 700)):
        rows = TEST[lo:hi]
        expected = updated.update(rows, time=list(range(lo, hi)))
        result = model.evaluate(rows, state=state)
        state = result.state
        got = tracked.track(result, rows, time=list(range(lo, hi)))
        np.testing.assert_array_equal(got.alarm, expected.alarm)
        assert got.closed_events == expected.closed_events
        assert got.first_row == expected.first_row == lo
    assert tracked.state_dict() == updated.state_dict()
    holes = TEST[300:320].copy()
    holes[3, 1] = np.nan  # a row with a missing value is left out of the blame
    result = model.evaluate(holes, state=state, missing="score")
    assert tracked.track(result, holes).alarm.shape == (20,)
    with pytest.raises(DataError, match="time"):
        tracked.track(result, holes, time=[0])
