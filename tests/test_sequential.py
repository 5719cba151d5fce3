"""Sequential kernels: equal to naive loops, and chunked == batch exactly."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from faultwatch.alarms import HysteresisState, hysteresis
from faultwatch.exceptions import DataError
from faultwatch.sequential import cusum, mewma


def _naive_mewma(eps, lam, W):
    z = np.zeros(eps.shape[1])
    out = []
    for row in eps:
        z = (1 - lam) * z + lam * row
        out.append(z @ W @ z)
    return np.array(out)


def _naive_cusum(eps, nu):
    up = np.zeros(eps.shape[1])
    down = np.zeros(eps.shape[1])
    out = []
    for row in eps:
        up = np.maximum(0, up + row - nu)
        down = np.maximum(0, down - row - nu)
        out.append(max(up.max(), down.max()))
    return np.array(out)


def _naive_hysteresis(exceed, release, on, off):
    active, above, below, out = False, 0, 0, []
    for e, r in zip(exceed, release, strict=True):
        above = above + 1 if e else 0
        below = below + 1 if r else 0
        if above >= on + 1:
            active = True
        elif below >= off + 1:
            active = False
        out.append(active)
    return np.array(out)


def _cuts(n, data):
    points = sorted(data.draw(st.lists(st.integers(0, n), max_size=5)))
    return [0, *points, n]


def test_mewma_matches_a_naive_loop_and_its_default_precision():
    rng = np.random.default_rng(0)
    eps = rng.normal(size=(300, 3))
    W = np.linalg.inv(np.cov(rng.normal(size=(50, 3)), rowvar=False))
    t2, z, last = mewma(eps, 0.2, W)
    np.testing.assert_allclose(t2, _naive_mewma(eps, 0.2, W), rtol=1e-12)
    np.testing.assert_array_equal(last, z[-1])
    # default precision: the asymptotic (2 - lam)/lam of white unit vectors
    t2d, _, _ = mewma(eps, 0.2)
    np.testing.assert_allclose(t2d, _naive_mewma(eps, 0.2, np.eye(3) * 9.0), rtol=1e-12)
    # white unit noise: mean T2 near p
    long = rng.normal(size=(40_000, 3))
    assert mewma(long, 0.2)[0][100:].mean() == pytest.approx(3.0, rel=0.05)


def test_cusum_matches_a_naive_loop():
    rng = np.random.default_rng(1)
    eps = rng.normal(size=(400, 2))
    eps[200:, 1] += 1.0
    stat, g, last = cusum(eps, 0.5)
    np.testing.assert_allclose(stat, _naive_cusum(eps, 0.5), rtol=1e-12)
    np.testing.assert_array_equal(last, g[-1])
    assert stat[350] > stat[150]


def test_hysteresis_matches_a_naive_loop():
    rng = np.random.default_rng(2)
    x = np.cumsum(rng.normal(size=2000)) * 0.2
    exceed, release = x > 1.0, x < 0.5
    for on, off in [(0, 0), (2, 5), (4, 1)]:
        alarm, *_ = hysteresis(exceed, release, on_delay=on, off_delay=off)
        np.testing.assert_array_equal(
            alarm, _naive_hysteresis(exceed, release, on, off)
        )


@settings(max_examples=15, deadline=None)
@given(data=st.data())
def test_kernels_chunked_equal_batch_exactly(data):
    rng = np.random.default_rng(3)
    n = 240
    eps = rng.normal(size=(n, 2))
    eps[100:160] += 2.5
    cuts = _cuts(n, data)
    t2_b, _, _ = mewma(eps, 0.15)
    cs_b, _, _ = cusum(eps, 0.5)
    exceed, release = t2_b > 12.0, t2_b < 4.0
    al_b, _ = HysteresisState().advance(exceed, release, 2, 3)
    z, g, h = None, None, HysteresisState()
    t2s, css, als = [], [], []
    for a, b in itertools.pairwise(cuts):
        t2, _, z = mewma(eps[a:b], 0.15, z0=z)
        cs, _, g = cusum(eps[a:b], 0.5, g)
        al, h = HysteresisState.from_dict(h.to_dict()).advance(
            exceed[a:b], release[a:b], 2, 3
        )
        t2s.append(t2)
        css.append(cs)
        als.append(al)
    np.testing.assert_array_equal(np.concatenate(t2s), t2_b)
    np.testing.assert_array_equal(np.concatenate(css), cs_b)
    np.testing.assert_array_equal(np.concatenate(als), al_b)


def test_bad_parameters_are_refused():
    with pytest.raises(DataError, match="lam"):
        mewma(np.zeros((3, 1)), 0.0)
    with pytest.raises(DataError, match="drift"):
        cusum(np.zeros((3, 1)), -1.0)
