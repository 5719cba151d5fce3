"""SKAB: the scorer against SKAB's published predictions, hand-worked NAB cases,
the benchmark end to end, and the drift-aware detector's streaming contract.

The SKAB data is GPL-3.0 and never shipped with faultwatch: the tests that need
it read ``../shared/skab`` relative to the repository root and are skipped when
it is absent.
"""

from __future__ import annotations

import itertools
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from faultwatch.alarms import hysteresis
from faultwatch.cli import main as cli_main
from faultwatch.drift import DriftAwareMonitor, DriftAwareState, moving_sums
from faultwatch.exceptions import DataError
from faultwatch.studies import skab
from faultwatch.studies.skab import (
    TRAIN_ROWS,
    ChangePointCounts,
    binary_counts,
    change_point_counts,
    discover_skab,
    nab_window_score,
    predicted_change_points,
    read_skab,
    score_predictions,
)

SKAB = Path(__file__).resolve().parents[1].parent / "shared" / "skab"
needs_skab = pytest.mark.skipif(
    not (SKAB / "valve1").is_dir(),
    reason=f"SKAB data (GPL-3.0, not shipped) not found at {SKAB}",
)

#: The README's table of SKAB's published predictions on valve1 + valve2:
#: folder -> (F1, FAR %, MAR %, NAB standard).
PUBLISHED_SUBSET = {
    "Conv_AE": (0.76, 14.94, 31.33, 19.71),
    "MSET": (0.77, 40.72, 14.96, 15.94),
    "T2-q": (0.75, 26.83, 26.19, 27.80),
    "LSTM_AE": (0.70, 30.09, 31.92, 24.87),
    "T2": (0.61, 19.20, 48.76, 17.99),
    "MSCRED": (0.24, 57.65, 80.42, 36.58),
    "Isolation_Forest": (0.20, 1.17, 88.61, 25.83),
}


def _times(seconds: list[int] | np.ndarray) -> pd.DatetimeIndex:
    return pd.DatetimeIndex(
        pd.Timestamp("2020-03-09 10:00:00") + pd.to_timedelta(seconds, "s")
    )


# -- the scorer on SKAB's published predictions ---------------------------------------


@pytest.fixture(scope="module")
def valve_files():
    if not (SKAB / "valve1").is_dir():
        pytest.skip(f"SKAB data (GPL-3.0, not shipped) not found at {SKAB}")
    return [f for f in discover_skab(SKAB) if f.group in ("valve1", "valve2")]


def _published_scores(files, folder: str) -> dict:
    truths = [f.frame.iloc[TRAIN_ROWS:] for f in files]
    alarms = [
        pd.read_csv(
            SKAB / "published" / folder / f.group / f"{f.name}.csv",
            index_col="datetime",
            parse_dates=True,
        )["alarm"]
        for f in files
    ]
    return score_predictions(truths, alarms)


@needs_skab
@pytest.mark.parametrize("folder", sorted(PUBLISHED_SUBSET))
def test_scorer_reproduces_the_published_outlier_metrics(valve_files, folder):
    f1, far, mar, _ = PUBLISHED_SUBSET[folder]
    result = _published_scores(valve_files, folder)
    assert (
        round(result["f1"], 2),
        round(result["far"], 2),
        round(result["mar"], 2),
    ) == (f1, far, mar)


@needs_skab
@pytest.mark.parametrize("folder", sorted(set(PUBLISHED_SUBSET) - {"Isolation_Forest"}))
def test_scorer_reproduces_the_published_nab_standard(valve_files, folder):
    result = _published_scores(valve_files, folder)
    assert round(result["nab_standard"], 2) == PUBLISHED_SUBSET[folder][3]


@needs_skab
def test_isolation_forest_nab_differs_from_the_readme_and_why_is_recorded(valve_files):
    # The README prints 25.83; the prediction files here give 13.12 with the
    # protocol that reproduces every other row (353 false change points: the
    # forest's alarm flickers). No variant of the protocol tried gives 25.83
    # (docs/benchmarks/skab.md); the number is pinned so a change is noticed.
    result = _published_scores(valve_files, "Isolation_Forest")
    assert round(result["nab_standard"], 2) == 13.12
    assert result["false_cp"] == 353


@needs_skab
def test_alarm_on_every_row_scores_as_the_readme_says(valve_files):
    truths = [f.frame.iloc[TRAIN_ROWS:] for f in valve_files]
    alarms = [pd.Series(1, index=t.index) for t in truths]
    result = score_predictions(truths, alarms)
    assert (
        round(result["f1"], 2),
        round(result["far"], 2),
        round(result["mar"], 2),
        round(result["nab_standard"], 2),
    ) == (0.70, 100.0, 0.0, -1.39)


# -- hand-worked NAB examples ----------------------------------------------------------


def test_window_score_ends_and_middle():
    assert nab_window_score(0.0, 1.0, -0.11) == pytest.approx(1.0)
    assert nab_window_score(1.0, 1.0, -0.11) == pytest.approx(-0.11)
    # middle: point k = 500 of 1000, x = pi (500/999 - 1/2)
    x = math.pi * (500 / 999 - 0.5)
    expected = 0.555 * (1 - math.tanh(x) / math.tanh(math.pi / 2)) - 0.11
    assert nab_window_score(0.5, 1.0, -0.11) == pytest.approx(expected, abs=1e-12)
    assert nab_window_score(0.5, 1.0, -0.11) == pytest.approx(0.444049, abs=1e-6)


def test_one_window_detected_at_once_with_two_false_positives():
    # true change point at 100 s; alarm on 20-29 s (2 false CPs: on and off),
    # on again at 100 s (the detection), off at 130 s (inside the window: not
    # counted), on at 200 s (false, after the window)
    t = np.arange(0, 300)
    truth = pd.Series((t == 100).astype(int), index=_times(t))
    alarm = ((t >= 20) & (t < 30)) | ((t >= 100) & (t < 130)) | (t >= 200)
    counts = change_point_counts(truth, pd.Series(alarm.astype(int), index=_times(t)))
    assert (counts.windows, counts.detected, counts.missed, counts.false) == (
        1,
        1,
        0,
        3,
    )
    assert counts.delays == (0.0,)
    # S = 1 - 3 * 0.11 = 0.67; NAB = 100 (S + 1) / 2
    assert counts.nab("standard") == pytest.approx(83.5)
    assert counts.nab("low_fp") == pytest.approx(100 * (1 - 3 * 0.22 + 1) / 2)
    # LowFN: null = -2, perfect = 1: 100 (0.67 + 2) / 3
    assert counts.nab("low_fn") == pytest.approx(100 * (2.67) / 3)


def test_missed_window_and_late_detection():
    t = np.arange(0, 400)
    truth = pd.Series(((t == 50) | (t == 250)).astype(int), index=_times(t))
    alarm = (t >= 280).astype(int)  # misses 50 s; detects 250 s after 30 s
    counts = change_point_counts(truth, pd.Series(alarm, index=_times(t)))
    assert (counts.windows, counts.detected, counts.missed, counts.false) == (
        2,
        1,
        1,
        0,
    )
    assert counts.positions == (0.5,)
    raw = nab_window_score(0.5, 1.0, -0.11) - 1.0
    assert counts.nab("standard") == pytest.approx(100 * (raw + 2) / 4)


def test_overlapping_windows_start_where_the_previous_ends():
    # change points 30 s apart: the second window is [t1 + 60 s, t2 + 60 s]
    t = np.arange(0, 200)
    truth = pd.Series(((t == 10) | (t == 40)).astype(int), index=_times(t))
    alarm = (t >= 50).astype(int)  # one switch at 50 s: inside the first window only
    counts = change_point_counts(truth, pd.Series(alarm, index=_times(t)))
    assert (counts.detected, counts.missed, counts.false) == (1, 1, 0)
    assert counts.positions == (40 / 60,)


def test_no_alarm_scores_zero_and_the_first_row_is_a_change_point():
    t = np.arange(0, 100)
    truth = pd.DataFrame(
        {"anomaly": (t >= 50).astype(int), "changepoint": (t == 50).astype(int)},
        index=_times(t),
    )
    none = score_predictions([truth], [pd.Series(0, index=truth.index)])
    assert none["nab_standard"] == 0.0
    assert none["false_cp"] == 0
    assert none["f1"] == 0.0
    cps = predicted_change_points(pd.Series([1, 1, 0, 1], index=_times([0, 1, 2, 3])))
    assert cps.tolist() == [1, 0, 1, 1]


def test_binary_counts_use_the_common_timestamps_only():
    truth = pd.Series([0, 1, 1, 0, 0], index=_times([0, 1, 2, 3, 4]))
    alarm = pd.Series([1, 0, 1, 0], index=_times([1, 2, 3, 4]))  # row 0 not predicted
    counts = binary_counts(truth, alarm)
    assert (counts.tp, counts.tn, counts.fp, counts.fn) == (1, 1, 1, 1)
    metrics = counts.metrics()
    assert metrics["f1"] == pytest.approx(1 / (1 + (1 + 1) / 2))
    assert metrics["far"] == pytest.approx(50.0)
    assert metrics["mar"] == pytest.approx(50.0)
    assert math.isnan(ChangePointCounts().metrics()["nab_standard"])  # no windows


def test_reader_names_the_problem(tmp_path):
    bad = tmp_path / "x.csv"
    bad.write_text("time;a\n2020-01-01 00:00:00;1\n")
    with pytest.raises(DataError, match="datetime"):
        read_skab(bad)
    text = tmp_path / "y.csv"
    text.write_text("datetime;a\n2020-01-01 00:00:00;1\n2020-01-01 00:00:01;oops\n")
    with pytest.raises(DataError, match=r"'a'.*line 3"):
        read_skab(text)
    with pytest.raises(DataError, match="no such folder"):
        discover_skab(tmp_path / "missing")


# -- the benchmark end to end ---------------------------------------------------


@needs_skab
def test_benchmark_runs_end_to_end_on_two_files(tmp_path):
    data = tmp_path / "data"
    for group, name in (("valve1", "0"), ("valve2", "1")):
        (data / group).mkdir(parents=True)
        shutil.copy(SKAB / group / f"{name}.csv", data / group / f"{name}.csv")
    (data / "anomaly-free").mkdir()
    lines = (SKAB / "anomaly-free" / "anomaly-free.csv").read_text().splitlines()[:1001]
    (data / "anomaly-free" / "anomaly-free.csv").write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    argv = [
        "benchmark",
        "skab",
        "--data",
        str(data),
        "--out",
        str(out),
        "--detectors",
        "drift,pca",
        "--quiet",
    ]
    assert cli_main(argv) == 0
    result = json.loads((out / "skab.json").read_text())
    assert result["default"] == "drift"
    assert set(result["detectors"]) == {"drift", "pca"}
    groups = result["detectors"]["drift"]["groups"]
    assert {"valve1", "valve2", "anomaly-free", "leaderboard", "all_files"} <= set(
        groups
    )
    assert groups["leaderboard"]["n_files"] == 2  # anomaly-free has no labels
    assert result["roles"]["valve1"] == "development"
    prediction = pd.read_csv(out / "predictions" / "valve1" / "0.csv")
    assert list(prediction.columns) == ["datetime", "alarm"]
    assert len(prediction) == len(read_skab(data / "valve1" / "0.csv")) - TRAIN_ROWS
    assert set(prediction["alarm"]) <= {0, 1}
    for name in ("skab.png", "skab_alarms.png", "skab.html"):
        assert (out / name).stat().st_size > 1000
    # the runner's numbers are the scorer's on the written predictions
    truth = read_skab(data / "valve1" / "0.csv").iloc[TRAIN_ROWS:]
    alarm = pd.read_csv(
        out / "predictions" / "valve1" / "0.csv", index_col="datetime", parse_dates=True
    )["alarm"]
    assert score_predictions([truth], [alarm])["f1"] == pytest.approx(
        groups["valve1"]["f1"]
    )


# -- the drift-aware detector ---------------------------------------------------


def _plant(n: int, seed: int) -> pd.DataFrame:
    """A stationary signal, a wandering (random-walk) one, and an AR(1) one."""
    rng = np.random.default_rng(seed)
    ar = np.zeros(n)
    for t in range(1, n):
        ar[t] = 0.6 * ar[t - 1] + rng.normal()
    return pd.DataFrame(
        {
            "flow": rng.normal(size=n),
            "temperature": np.cumsum(rng.normal(scale=0.05, size=n))
            + 0.1 * rng.normal(size=n),
            "vibration": ar,
        }
    )


@pytest.fixture(scope="module")
def fitted():
    return {
        "default": DriftAwareMonitor().fit(_plant(400, 1)),
        "relearn": DriftAwareMonitor(
            relearn_rate=0.01, relearn_hold=5, on_delay=1, off_delay=2
        ).fit(_plant(400, 1)),
    }


def _faulty(n: int = 600) -> pd.DataFrame:
    data = _plant(n, 2)
    data.loc[300:, "flow"] += 3.0
    return data


@pytest.mark.parametrize("kind", ["default", "relearn"])
@settings(
    max_examples=6,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(cuts=st.lists(st.integers(1, 599), min_size=1, max_size=4, unique=True))
def test_chunked_evaluation_equals_batch(fitted, kind, cuts):
    detector = fitted[kind]
    data = _faulty()
    batch = detector.evaluate(data)
    bounds = [0, *sorted(cuts), len(data)]
    state, parts = None, []
    for lo, hi in itertools.pairwise(bounds):
        part = detector.evaluate(data.iloc[lo:hi], state=state)
        # the state survives JSON between chunks
        state = DriftAwareState.from_dict(json.loads(json.dumps(part.state.to_dict())))
        parts.append(part)
    np.testing.assert_array_equal(np.concatenate([p.alarm for p in parts]), batch.alarm)
    for name in batch.statistics:
        np.testing.assert_array_equal(
            np.concatenate([p.statistics[name] for p in parts]), batch.statistics[name]
        )


def test_to_dict_round_trip_gives_identical_results(fitted):
    detector = fitted["default"]
    text = json.dumps(detector.to_dict(), allow_nan=False)
    loaded = DriftAwareMonitor.from_dict(json.loads(text))
    assert loaded.fingerprint() == detector.fingerprint()
    a, b = detector.evaluate(_faulty()), loaded.evaluate(_faulty())
    np.testing.assert_array_equal(a.alarm, b.alarm)
    np.testing.assert_array_equal(a.statistics["residual"], b.statistics["residual"])
    assert list(loaded.feature_names_in_) == ["flow", "temperature", "vibration"]


def test_a_model_saved_with_the_old_name_release_still_loads(fitted):
    detector = fitted["default"]
    data = json.loads(json.dumps(detector.to_dict(), allow_nan=False))
    params = data["params"]
    params["release"] = params.pop("release_quantile")  # as saved before the rename
    loaded = DriftAwareMonitor.from_dict(data)
    assert loaded.release_quantile == detector.release_quantile
    assert "release" not in loaded.get_params()
    assert loaded.fingerprint() == detector.fingerprint()
    np.testing.assert_array_equal(
        loaded.evaluate(_faulty()).alarm, detector.evaluate(_faulty()).alarm
    )


def test_a_model_file_saved_with_the_old_name_release_loads_through_the_loader(
    fitted, tmp_path
):
    """The model loader checks the saved parameters against today's names
    (``Detector.renamed_params``), so an old file is not refused as corrupt."""
    from faultwatch.io import load_model, save_model, save_model_file

    detector = fitted["default"]
    path = tmp_path / "old.json"
    save_model(path, detector)
    document = json.loads(path.read_text())
    params = document["monitor"]["params"]
    params["release"] = params.pop("release_quantile")  # as saved before the rename
    save_model_file(path, document["kind"], document)
    loaded = load_model(path).monitor
    assert loaded.fingerprint() == detector.fingerprint()


def test_a_step_is_held_and_a_wandering_variable_is_accepted(fitted):
    detector = fitted["default"]
    result = detector.evaluate(_faulty())
    assert result.alarm[:300].mean() < 0.1
    assert result.alarm[310:].mean() > 0.9
    assert result.blame.iloc[310:].abs().mean().idxmax() == "flow"
    # the wandering temperature is judged by its innovations (Σφ near 1)
    assert detector.ar_coef_[1].sum() > 0.9 > abs(detector.ar_coef_[0].sum())
    assert "temperature" in detector.summary()


def test_evaluate_is_pure_and_warm_up_rows_never_alarm(fitted):
    detector = fitted["default"]
    before = detector.fingerprint()
    result = detector.evaluate(_faulty().iloc[:50])
    assert detector.fingerprint() == before
    assert not result.alarm[: detector.n_warmup_].any()
    assert result.warming_up[: detector.n_warmup_].all()


def test_bad_parameters_and_data_are_refused():
    with pytest.raises(DataError, match="combine"):
        DriftAwareMonitor(combine="sum").fit(_plant(400, 1))
    with pytest.raises(DataError, match="release_quantile"):
        DriftAwareMonitor(release_quantile=1.5).fit(_plant(400, 1))
    with pytest.raises(DataError, match="at least"):
        DriftAwareMonitor().fit(_plant(40, 1))
    constant = _plant(400, 1).assign(flow=3.0)
    with pytest.raises(DataError, match="flow"):
        DriftAwareMonitor().fit(constant)


def test_kernels_hysteresis_and_moving_sums():
    index = np.array([0.1, 1.5, 0.9, 0.5, 0.2, 1.2, 1.3, 0.1])
    alarm, *_ = hysteresis(index > 1, index < 0.3)
    assert alarm.astype(int).tolist() == [0, 1, 1, 1, 0, 1, 1, 0]
    delayed, *_ = hysteresis(index > 1, index < 0.3, on_delay=1)
    assert delayed.astype(int).tolist() == [0, 0, 0, 0, 0, 0, 1, 0]
    first, state = (
        hysteresis(index[:3] > 1, index[:3] < 0.3)[0],
        hysteresis(index[:3] > 1, index[:3] < 0.3)[1:],
    )
    second = hysteresis(
        index[3:] > 1,
        index[3:] < 0.3,
        active=state[0],
        run_exceed=state[1],
        run_release=state[2],
    )[0]
    np.testing.assert_array_equal(np.concatenate([first, second]), alarm)
    values = np.arange(12.0).reshape(6, 2)
    sums = moving_sums(np.zeros((2, 2)), values, 3)
    np.testing.assert_array_equal(sums[2], values[0:3].sum(axis=0))


@needs_skab
def test_default_detector_on_one_development_file():
    f = next(f for f in discover_skab(SKAB) if f.key == "valve1/1")
    detector = DriftAwareMonitor().fit(f.sensors.iloc[:TRAIN_ROWS])
    alarm = pd.Series(
        detector.evaluate(f.sensors).alarm[TRAIN_ROWS:].astype(int),
        index=f.frame.index[TRAIN_ROWS:],
    )
    result = score_predictions([f.frame.iloc[TRAIN_ROWS:]], [alarm])
    assert result["f1"] > 0.8
    assert result["false_cp"] < 10


@needs_skab
def test_cli_with_no_options_reads_skab_files_as_they_are(tmp_path, capsys):
    """``faultwatch fit`` / ``monitor`` on SKAB's own file format, no options: the
    ``;`` separator is sniffed, ``datetime`` is the time, the label columns are left
    out, and the alarms are the benchmark's default detector's."""
    source = SKAB / "valve1" / "3.csv"
    lines = source.read_text().splitlines(keepends=True)
    train = tmp_path / "train.csv"
    train.write_text("".join(lines[: 1 + TRAIN_ROWS]))  # header + the 400 rows
    model, out = tmp_path / "model.json", tmp_path / "out.csv"
    assert cli_main(["fit", str(train), "-o", str(model)]) == 0
    printed = capsys.readouterr().out
    assert "fitted drift" in printed and "anomaly, changepoint" in printed
    assert cli_main(["monitor", str(model), str(source), "-o", str(out)]) == 0
    alarm = pd.read_csv(out)["alarm"].to_numpy()[TRAIN_ROWS:]
    sensors = read_skab(source)[list(skab.SENSORS)]
    expected = (
        DriftAwareMonitor().fit(sensors.iloc[:TRAIN_ROWS]).evaluate(sensors).alarm
    )
    np.testing.assert_array_equal(alarm, expected[TRAIN_ROWS:].astype(int))
