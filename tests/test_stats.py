"""Statistics and limits against hand-worked values and SciPy's distributions."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from faultwatch import DataError, PCAMonitor
from faultwatch.stats import (
    adaptive_z,
    hotelling_t2,
    spe,
    spe_limit_box,
    spe_limit_jackson_mudholkar,
    t2_limit,
)


def test_t2_and_q_by_hand():
    # Two autoscaled variables, loadings the diagonal directions, lambda = (1.8, 0.2)
    P = np.array([[1.0, 1.0], [1.0, -1.0]]) / np.sqrt(2.0)
    z = np.array([[1.0, 0.0]])
    scores = z @ P[:, :1]  # t1 = 1/sqrt2
    assert hotelling_t2(scores, np.array([1.8]))[0] == pytest.approx(0.5 / 1.8)
    residual = z - scores @ P[:, :1].T  # (0.5, -0.5)
    assert spe(residual)[0] == pytest.approx(0.5)


def test_t2_limit_matches_formula_3_11():
    a, n = 3, 50
    by_hand = a * (n - 1) * (n + 1) / (n * (n - a)) * stats.f.ppf(0.95, a, n - a)
    assert t2_limit(a, n, 0.95) == pytest.approx(by_hand, rel=1e-14)
    # n large: F limit tends to the chi-square quantile
    assert t2_limit(4, 10**7, 0.99) == pytest.approx(stats.chi2.ppf(0.99, 4), rel=1e-4)


def test_t2_limit_rejects_too_few_samples():
    with pytest.raises(DataError, match="more training samples than components"):
        t2_limit(5, 5)


def test_jackson_mudholkar_by_hand():
    lam = np.array([0.5, 0.3, 0.2])
    t1, t2, t3 = lam.sum(), (lam**2).sum(), (lam**3).sum()
    h0 = 1 - 2 * t1 * t3 / (3 * t2**2)
    c = stats.norm.ppf(0.99)
    by_hand = t1 * (h0 * c * np.sqrt(2 * t2) / t1 + 1 + t2 * h0 * (h0 - 1) / t1**2) ** (
        1 / h0
    )
    assert spe_limit_jackson_mudholkar(lam, 0.99) == pytest.approx(by_hand, rel=1e-14)


@pytest.mark.parametrize(
    ("lam", "rel"),
    [
        (np.linspace(1.0, 0.2, 20), 0.02),
        # few, uneven eigenvalues: both approximations are known to be a few % off
        (np.array([0.9, 0.6, 0.4, 0.25, 0.1]), 0.05),
    ],
)
def test_q_limits_match_weighted_chi_square_quantile(lam, rel):
    # Q of Gaussian residuals is sum(lambda_j * chi2_1): simulate its 99 % quantile.
    rng = np.random.default_rng(1)
    draws = (rng.standard_normal((400_000, lam.size)) ** 2) @ lam
    empirical = np.quantile(draws, 0.99)
    assert spe_limit_jackson_mudholkar(lam, 0.99) == pytest.approx(empirical, rel=rel)
    assert spe_limit_box(lam, 0.99) == pytest.approx(empirical, rel=rel)


def test_box_limit_is_moment_matched():
    lam = np.array([2.0, 1.0])
    g, h = (lam**2).sum() / lam.sum(), lam.sum() ** 2 / (lam**2).sum()
    assert spe_limit_box(lam, 0.95) == pytest.approx(g * stats.chi2.ppf(0.95, h))


def test_z_of_thesis():
    assert adaptive_z(0.97) == pytest.approx(2.17, abs=0.005)
    assert adaptive_z(0.95) == pytest.approx(1.95996, abs=1e-5)


@pytest.mark.parametrize("confidence", [0.0, 1.0, 1.5, -0.1])
def test_confidence_out_of_range(confidence):
    with pytest.raises(DataError, match="confidence"):
        t2_limit(2, 100, confidence)


def _latent_data(rng, n):
    W = np.array([[1.0, 0.8, -0.5, 0.3, 0.0, 0.6], [0.0, 0.5, 0.9, -0.7, 1.0, 0.2]])
    noise = rng.normal(size=(n, 6)) * np.array([0.3, 0.2, 0.4, 0.25, 0.35, 0.3])
    return rng.normal(size=(n, 2)) @ W + noise


def test_in_control_false_alarm_rate_is_alpha():
    rng = np.random.default_rng(7)
    rates_t2, rates_q, n_fresh = [], [], 20_000
    for _ in range(5):
        monitor = PCAMonitor(n_components=2, confidence=0.99).fit(
            _latent_data(rng, 2000)
        )
        t2, q = monitor.statistics(_latent_data(rng, n_fresh))
        rates_t2.append(np.mean(t2 > monitor.t2_limit_))
        rates_q.append(np.mean(q > monitor.q_limit_))
    total = 5 * n_fresh
    tolerance = 4 * np.sqrt(0.01 * 0.99 / total) + 0.002  # binomial + model estimation
    assert np.mean(rates_t2) == pytest.approx(0.01, abs=tolerance)
    assert np.mean(rates_q) == pytest.approx(0.01, abs=tolerance)
