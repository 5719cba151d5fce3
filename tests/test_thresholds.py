"""Time-varying thresholds (3.21), (3.22), (3.24): branches, causality, chunking."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from faultwatch import DataError
from faultwatch.thresholds import (
    WindowState,
    moving_window_stats,
    time_varying_threshold,
)


def test_moving_window_matches_pandas_rolling():
    rng = np.random.default_rng(0)
    x = rng.chisquare(3, size=3001) * 5
    mean, std, count, _ = moving_window_stats(x, 50)
    rolling = pd.Series(x).rolling(50, min_periods=1)
    np.testing.assert_allclose(mean, rolling.mean(), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(
        std[1:], rolling.std().to_numpy()[1:], rtol=1e-9, atol=1e-12
    )
    assert std[0] == 0.0
    np.testing.assert_array_equal(count[:3], [1, 2, 3])
    assert count[-1] == 50


def test_thresholds_are_causal():
    rng = np.random.default_rng(1)
    x = rng.chisquare(2, size=500)
    base = time_varying_threshold(x, 5.0, kind="vsa", window=20).threshold
    changed = x.copy()
    changed[300:] *= 100.0
    after = time_varying_threshold(changed, 5.0, kind="vsa", window=20).threshold
    np.testing.assert_array_equal(base[:300], after[:300])
    assert not np.array_equal(base[300:], after[300:])


def test_adaptive_and_combined_by_hand():
    # window 4, constant 1,1,1,1 then 9: window (1,1,1,9): mean 3, std 4
    x = np.array([1.0, 1.0, 1.0, 1.0, 9.0])
    z = 2.0
    adp = time_varying_threshold(x, 2.5, kind="adaptive", window=4, z=z).threshold
    assert adp[3] == pytest.approx(1.0)  # mean 1, std 0
    assert adp[4] == pytest.approx(3.0 + z * 4.0)
    comb = time_varying_threshold(x, 2.5, kind="combined", window=4, z=z).threshold
    assert comb[3] == pytest.approx(2.5)  # (3.22) branch T_alpha >= T_adp
    assert comb[4] == pytest.approx(3.0 + z * 4.0)  # branch T_alpha < T_adp
    # warm-up: the window grows from the start; a single value gives the fixed limit
    assert adp[0] == 2.5
    np.testing.assert_allclose(adp[1:3], 1.0)
    strict = time_varying_threshold(
        x, 2.5, kind="adaptive", window=4, z=z, min_periods=4
    )
    np.testing.assert_array_equal(strict.threshold[:3], 2.5)


def test_vsa_three_branches_by_hand():
    z = 2.17
    w = 4
    limit = 5.0
    # branch 1: T_alpha >= mu + z sigma  (quiet window)
    quiet = np.array([1.0, 1.1, 0.9, 1.0])
    # branch 2: T_alpha < T_adp and sigma < mu: high, steady window
    steady = np.array([10.0, 11.0, 9.0, 10.0])
    # branch 3: sigma >= mu: one spike in a quiet window
    spiky = np.array([0.1, 0.1, 0.1, 20.0])
    for x, expected in [
        (quiet, limit),
        (steady, np.mean(steady) + z * np.std(steady, ddof=1)),
        (spiky, np.mean(spiky) * (1 + z)),
    ]:
        result = time_varying_threshold(x, limit, kind="vsa", window=w, z=z)
        assert result.threshold[-1] == pytest.approx(expected, rel=1e-12)
    # branch 3 is the literal (3.24): it may fall below T_alpha
    # window of ten: nine zeros and a 10: mu = 1, sigma = sqrt(10) > mu,
    # mu + z sigma = 7.86 > T_alpha = 5, so the threshold is mu (1 + z) = 3.17 < 5
    spike = np.zeros(10)
    spike[-1] = 10.0
    low = time_varying_threshold(spike, 5.0, kind="vsa", window=10, z=2.17)
    assert low.threshold[-1] == pytest.approx(3.17)


def test_fixed_is_constant():
    result = time_varying_threshold(np.arange(10.0), 3.0, kind="fixed")
    np.testing.assert_array_equal(result.threshold, 3.0)
    assert result.state is None


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 700),
    window=st.integers(2, 90),
    kind=st.sampled_from(["adaptive", "combined", "vsa"]),
    cuts=st.lists(st.integers(0, 700), max_size=12),
    seed=st.integers(0, 10_000),
)
def test_chunked_equals_batch(n, window, kind, cuts, seed):
    rng = np.random.default_rng(seed)
    x = rng.lognormal(size=n) * 3
    batch = time_varying_threshold(x, 4.0, kind=kind, window=window)
    state = None
    pieces = []
    for chunk in np.split(x, sorted(c for c in cuts if c <= n)):
        part = time_varying_threshold(chunk, 4.0, kind=kind, window=window, state=state)
        # the state survives a JSON round trip
        state = WindowState.from_dict(json.loads(json.dumps(part.state.to_dict())))
        pieces.append(part.threshold)
    np.testing.assert_allclose(
        np.concatenate(pieces), batch.threshold, rtol=1e-12, atol=1e-12
    )


def test_no_drift_over_long_series():
    # block-aligned window sums: a huge early value does not leave rounding residue
    x = np.ones(100_000)
    x[10] = 1e12
    mean, std, _, _ = moving_window_stats(x, 100)
    assert mean[-1] == 1.0
    assert std[-1] == 0.0


def test_bad_arguments():
    with pytest.raises(DataError, match="Unknown threshold kind"):
        time_varying_threshold(np.ones(5), 1.0, kind="magic")
    with pytest.raises(DataError, match="window must be at least 2"):
        time_varying_threshold(np.ones(5), 1.0, kind="adaptive", window=1)
    with pytest.raises(DataError, match="non-finite"):
        time_varying_threshold(np.array([1.0, np.nan]), 1.0, kind="adaptive")
    with pytest.raises(DataError, match="positive finite"):
        time_varying_threshold(np.ones(5), -1.0, kind="combined")
    with pytest.raises(DataError, match="Corrupt"):
        WindowState.from_dict(
            {"window": 4, "n_seen": 3, "block": [], "previous_block": []}
        )


def _numpy_window_moments(values, window):
    """The block-aligned window sums in plain NumPy (the form the compiled
    kernel replaced): prefix sums of each block plus suffix sums of the block
    before, then (3.15)-(3.16)."""
    w = window
    n_blocks = -(-values.size // w)
    blocks = np.zeros(n_blocks * w)
    blocks[: values.size] = values
    blocks = blocks.reshape(n_blocks, w)
    sums = []
    for power in (1, 2):
        current = blocks**power
        before = np.concatenate([np.zeros((1, w)), current[:-1]])
        suffix = np.zeros_like(before)
        suffix[:, :-1] = np.cumsum(before[:, :0:-1], axis=1)[:, ::-1]
        sums.append((np.cumsum(current, axis=1) + suffix).ravel()[: values.size])
    count = np.minimum(np.arange(values.size) + 1, w).astype(float)
    mean = sums[0] / count
    with np.errstate(invalid="ignore", divide="ignore"):
        var = np.where(count > 1, (sums[1] - count * mean**2) / (count - 1), 0.0)
    return mean, np.sqrt(np.maximum(var, 0.0)), count


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(1, 400),
    window=st.integers(2, 37),
    cuts=st.lists(st.integers(0, 400), max_size=6),
    seed=st.integers(0, 2**16),
)
def test_compiled_window_moments_equal_the_numpy_form_bit_for_bit(
    n, window, cuts, seed
):
    x = np.random.default_rng(seed).chisquare(3, size=n) * 7.0
    expected = _numpy_window_moments(x, window)
    bounds = sorted({0, n, *(c for c in cuts if c < n)})
    state = WindowState(window=window)
    parts = []
    for lo, hi in itertools.pairwise(bounds):
        mean, std, count, state = moving_window_stats(x[lo:hi], window, state)
        parts.append((mean, std, count))
    for got, want in zip(zip(*parts, strict=True), expected, strict=True):
        np.testing.assert_array_equal(np.concatenate(got), want)
    assert state.n_seen == n
    np.testing.assert_array_equal(state.block, x[n - n % window :])
    full = n - n % window
    want_previous = x[full - window : full] if full >= window else np.empty(0)
    np.testing.assert_array_equal(state.previous_block, want_previous)
