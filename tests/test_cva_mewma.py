"""Tests of faultwatch.cva_mewma: the MEWMA kernel, streaming, persistence, limits."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pandas as pd
import pytest

from faultwatch._base import detector_for_method
from faultwatch.cva_mewma import (
    CVAMEWMAMonitor,
    CVAMEWMAState,
    mewma_chart,
    moving_average,
)
from faultwatch.exceptions import DataError


def _process(n: int, seed: int) -> pd.DataFrame:
    """Four correlated, autocorrelated variables (a two-state latent AR process)."""
    rng = np.random.default_rng(seed)
    latent = np.zeros((n, 2))
    noise = rng.normal(size=(n, 2))
    for t in range(1, n):
        latent[t] = np.array([[0.9, 0.1], [-0.1, 0.8]]) @ latent[t - 1] + noise[t]
    mixing = np.array([[1.0, 0.5, -0.3, 0.8], [0.2, -0.9, 0.7, 0.1]])
    values = latent @ mixing + 0.3 * rng.normal(size=(n, 4))
    return pd.DataFrame(values, columns=["a", "b", "c", "d"])


@pytest.fixture(scope="module")
def train() -> pd.DataFrame:
    return _process(1500, 1)


@pytest.fixture(scope="module")
def test_data() -> pd.DataFrame:
    data = _process(600, 2)
    data.loc[300:, "c"] += 1.0 * data["c"].std()  # a bias from row 300
    return data


# -- the kernels -------------------------------------------------------------------


def _naive_mewma(values: np.ndarray, lam: float) -> np.ndarray:
    """Lowry et al. (1992) by hand: z_t = lam v_t + (1 - lam) z_{t-1}, z_0 = 0, and
    T2_t = z_t' Sigma_t^-1 z_t with Sigma_t = lam^2 sum_{i<t} (1 - lam)^(2i) I."""
    z = np.zeros(values.shape[1])
    out = []
    variance = 0.0
    for t, v in enumerate(values):
        z = lam * v + (1.0 - lam) * z
        variance += lam**2 * (1.0 - lam) ** (2 * t)
        out.append(float(z @ z) / variance)
    return np.array(out)


@pytest.mark.parametrize("lam", [0.05, 0.2, 0.3, 1.0])
def test_mewma_kernel_equals_a_naive_loop_batch_and_chunked(lam):
    rng = np.random.default_rng(3)
    values = rng.normal(size=(200, 6))
    expected = _naive_mewma(values, lam)
    batch, _ = mewma_chart(values, lam, np.zeros(6), 0)
    np.testing.assert_allclose(batch, expected, rtol=1e-10)
    parts, z, seen = [], np.zeros(6), 0
    for lo, hi in [(0, 1), (1, 2), (2, 57), (57, 57), (57, 200)]:
        part, z = mewma_chart(values[lo:hi], lam, z, seen)
        parts.append(part)
        seen += hi - lo
    np.testing.assert_array_equal(np.concatenate(parts), batch)


def test_mewma_statistic_has_mean_p_on_white_noise():
    """With the exact covariance, E[T2_t] = p at every t, from the first sample."""
    rng = np.random.default_rng(4)
    values = rng.normal(size=(4000, 30, 5))
    stats = np.array([mewma_chart(v, 0.2, np.zeros(5), 0)[0] for v in values[:, :, :]])
    # rows are streams; the mean over 4000 streams at t = 1, 2, ... is p = 5
    np.testing.assert_allclose(stats.mean(axis=0), 5.0, rtol=0.06)


def test_moving_average_equals_a_naive_loop_batch_and_chunked():
    rng = np.random.default_rng(5)
    values = rng.normal(size=(50, 2))
    window = 7
    expected = np.array(
        [values[max(0, i - window + 1) : i + 1].mean(axis=0) for i in range(50)]
    )
    batch, _ = moving_average(values, window, np.empty((0, 2)))
    np.testing.assert_allclose(batch, expected, rtol=1e-13)
    parts, recent = [], np.empty((0, 2))
    for lo, hi in [(0, 2), (2, 3), (3, 3), (3, 20), (20, 50)]:
        part, recent = moving_average(values[lo:hi], window, recent)
        parts.append(part)
    np.testing.assert_allclose(np.vstack(parts), batch, rtol=1e-13)


# -- the detector --------------------------------------------------------------------

DESIGNS = [
    {"lags": 2},
    {"lags": 2, "lam": 0.2, "window": 5},
    {"lags": 2, "chart_states": True},
]


@pytest.fixture(scope="module")
def fitted(train) -> dict[int, CVAMEWMAMonitor]:
    return {i: CVAMEWMAMonitor(**p).fit(train) for i, p in enumerate(DESIGNS)}


def test_registered_under_its_method():
    assert detector_for_method("cva-mewma") is CVAMEWMAMonitor


@pytest.mark.parametrize("design", range(len(DESIGNS)))
def test_chunked_evaluation_equals_batch_with_random_cuts(fitted, test_data, design):
    detector = fitted[design]
    batch = detector.evaluate(test_data)
    rng = np.random.default_rng(10 + design)
    for _ in range(5):
        cuts = np.sort(rng.choice(np.arange(1, len(test_data)), size=6, replace=False))
        bounds = [0, *cuts.tolist(), len(test_data)]
        parts, state = [], None
        for lo, hi in itertools.pairwise(bounds):
            part = detector.evaluate(test_data.iloc[lo:hi], state=state)
            parts.append(part)
            text = json.dumps(part.state.to_dict())
            state = CVAMEWMAState.from_dict(json.loads(text))
        alarm = np.concatenate([p.alarm for p in parts])
        np.testing.assert_array_equal(alarm, batch.alarm)
        for name, values in batch.statistics.items():
            joined = np.concatenate([p.statistics[name] for p in parts])
            np.testing.assert_allclose(
                joined, values, rtol=1e-10, atol=1e-12, err_msg=name
            )
        warm = np.concatenate([p.warming_up for p in parts])
        np.testing.assert_array_equal(warm, batch.warming_up)


def test_result_fields(fitted, test_data):
    detector = fitted[1]
    result = detector.evaluate(test_data)
    assert list(result.statistics) == [
        "combined",
        "t2_residual_smooth",
        "q_smooth",
        "mewma_residual",
        "mewma_error",
    ]
    assert result.rule == "combined"
    assert result.warming_up[: detector.n_warmup_].all()
    assert not result.warming_up[detector.n_warmup_ :].any()
    assert not result.alarm[: detector.n_warmup_].any()
    assert result.alarm[400:].mean() > 0.9
    assert result.alarm[:300].mean() < 0.05
    np.testing.assert_allclose(
        result.combined,
        np.max(
            [result.statistics[n] / result.limits[n] for n in detector.chart_names_],
            axis=0,
        ),
    )
    # the blame is the CVA bias blame of the inner CVA model
    expected = detector.cva_.evaluate(test_data).blame
    np.testing.assert_allclose(result.blame.to_numpy(), expected.to_numpy(), rtol=1e-12)
    assert result.blame.iloc[350:].mean().idxmax() == "c"
    assert "CVA-MEWMA on 4 variables" in detector.summary()


@pytest.mark.parametrize("design", range(len(DESIGNS)))
def test_json_round_trip(fitted, test_data, design):
    detector = fitted[design]
    text = json.dumps(detector.to_dict(), allow_nan=False)
    loaded = CVAMEWMAMonitor.from_dict(json.loads(text))
    assert loaded.fingerprint() == detector.fingerprint()
    a, b = loaded.evaluate(test_data), detector.evaluate(test_data)
    np.testing.assert_array_equal(a.alarm, b.alarm)
    for name in a.statistics:
        np.testing.assert_array_equal(a.statistics[name], b.statistics[name])
    broken = json.loads(text)
    broken["chart_limits"] = broken["chart_limits"][:-1]
    with pytest.raises(DataError, match="Corrupt"):
        CVAMEWMAMonitor.from_dict(broken)
    del broken["error_whitener"]
    with pytest.raises(DataError, match="Corrupt"):
        CVAMEWMAMonitor.from_dict(broken)
    with pytest.raises(DataError, match="Corrupt"):
        CVAMEWMAState.from_dict({"cva": {}, "n_seen": 0})


def test_one_run_in_a_list_fits_as_the_run(train):
    a = CVAMEWMAMonitor(lags=2).fit(train)
    b = CVAMEWMAMonitor(lags=2).fit([train])
    assert a.fingerprint() == b.fingerprint()


@pytest.mark.parametrize(
    "params",
    [
        {"lam": 0.0},
        {"lam": 1.5},
        {"quantile": 1.2},
        {"window": 0},
        {"n_folds": 1},
        {"history": -1},
    ],
)
def test_bad_parameters_are_refused(train, params):
    with pytest.raises(DataError):
        CVAMEWMAMonitor(lags=2, **params).fit(train)


@pytest.mark.parametrize(
    ("quantile", "params", "seed"),
    [
        (0.9, {}, 0),
        (0.95, {}, 1),
        (0.95, {"window": 5, "lam": 0.2}, 2),
    ],
)
def test_limit_calibration_false_alarm_share(quantile, params, seed):
    """Held-out false-alarm share is about 1 - quantile, on the calibration values
    (by construction) and on a long independent normal record."""
    detector = CVAMEWMAMonitor(lags=2, quantile=quantile, **params).fit(
        _process(3000, seed)
    )
    expected = 1.0 - quantile
    calibration = np.mean(detector.calibration_index_ > detector.limit_)
    assert calibration == pytest.approx(expected, abs=0.002)
    result = detector.evaluate(_process(20000, 100 + seed))
    live = ~result.warming_up
    assert result.alarm[live].mean() == pytest.approx(expected, abs=0.3 * expected)
