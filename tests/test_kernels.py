"""Compiled kernels (faultwatch._kernels): equal to independent plain NumPy/Python
references on random inputs, chunked calls equal to one call, and the numba
conventions (first-call compilation, disk cache inside the tree, fallback)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.signal import lfilter

from faultwatch import PCAMonitor, _kernels
from faultwatch.cva_mewma import _mewma_factor, mewma_chart
from faultwatch.exceptions import DataError
from faultwatch.monitor import _mean_and_scatter
from faultwatch.residual import _low_pass_bank
from faultwatch.sequential import cusum, quadratic_form

RNG = np.random.default_rng(20261215)


def _cuts(n: int, rng: np.random.Generator) -> list[int]:
    inner = sorted(rng.choice(np.arange(1, n), size=min(5, n - 1), replace=False))
    return [0, *map(int, inner), n]


# ---------------------------------------------------------------------------
# CUSUM
# ---------------------------------------------------------------------------
def _reference_cusum(e, nu, g0, cap=math.inf):
    """Page's two-sided CUSUM, one Python float at a time, each sum at most cap."""
    n, p = e.shape
    up, down = [float(v) for v in g0[0]], [float(v) for v in g0[1]]
    g = np.zeros((n, 2, p))
    for k in range(n):
        for j in range(p):
            up[j] = min(cap, max(0.0, up[j] + float(e[k, j]) - nu))
            down[j] = min(cap, max(0.0, down[j] - float(e[k, j]) - nu))
        g[k, 0], g[k, 1] = up, down
    return g.max(axis=(1, 2)), g, np.array([up, down])


@pytest.mark.parametrize("cap", [math.inf, 3.0])
@pytest.mark.parametrize("p", [1, 2, 5])
def test_cusum_equals_the_reference_bit_for_bit(p, cap):
    e = RNG.normal(size=(3000, p)) + RNG.normal(size=p)
    nu = float(RNG.uniform(0.0, 1.0))
    g0 = np.abs(RNG.normal(size=(2, p)))
    statistic, g, last = cusum(e, nu, g0, cap=cap)
    ref_statistic, ref_g, ref_last = _reference_cusum(e, nu, g0, cap)
    if cap < math.inf:
        assert statistic.max() == cap  # the shift drives some sum to the cap
    np.testing.assert_array_equal(statistic, ref_statistic)
    np.testing.assert_array_equal(g, ref_g)
    np.testing.assert_array_equal(last, ref_last)


def test_cusum_chunked_equals_one_call():
    e = RNG.normal(size=(2000, 3))
    whole = cusum(e, 0.4)
    state, parts = None, []
    cuts = _cuts(2000, RNG)
    for a, b in itertools.pairwise(cuts):
        statistic, _, state = cusum(e[a:b], 0.4, state)
        parts.append(statistic)
    np.testing.assert_array_equal(np.concatenate(parts), whole[0])
    np.testing.assert_array_equal(state, whole[2])


def test_a_capped_cusum_falls_below_a_level_within_its_bound_after_a_shift():
    # a 3-sigma shift for 5 000 samples, then none: the capped sum is back below
    # h within (cap - h) / nu samples plus noise, the uncapped one far later
    e = np.concatenate([np.full((5000, 1), 3.0), np.zeros((400, 1))])
    capped = cusum(e, 0.5, cap=10.0)[0]
    free = cusum(e, 0.5)[0]
    assert capped[4999] == 10.0 and free[4999] == pytest.approx(2.5 * 5000)
    assert np.flatnonzero(capped[5000:] < 5.0)[0] == 10  # (10 - 5) / 0.5
    assert (free[5000:] > 5.0).all()


def test_cusum_refuses_a_cap_that_is_not_positive():
    with pytest.raises(DataError, match="cap"):
        cusum(np.zeros((3, 1)), 0.5, cap=0.0)


def test_cusum_of_no_rows_keeps_its_state():
    g0 = np.array([[0.5, 1.0], [0.0, 2.0]])
    statistic, g, last = cusum(np.zeros((0, 2)), 0.5, g0)
    assert statistic.shape == (0,) and g.shape == (0, 2, 2)
    np.testing.assert_array_equal(last, g0)


# ---------------------------------------------------------------------------
# quadratic form, MEWMA chart
# ---------------------------------------------------------------------------
def test_quadratic_form_sums_in_the_documented_order():
    z = RNG.normal(size=(500, 4))
    W = RNG.normal(size=(4, 4))
    ref = np.array(
        [
            sum(
                W[i, j] * (row[i] * row[j])
                for i in range(4)
                for j in range(4)
                # Python's sum starts from int 0: 0 + x == x exactly
            )
            for row in z
        ]
    )
    np.testing.assert_array_equal(quadratic_form(z, W), ref)
    np.testing.assert_allclose(
        quadratic_form(z, W), np.einsum("ij,jk,ik->i", z, W, z), rtol=1e-12, atol=1e-13
    )
    with pytest.raises(DataError, match="quadratic_form"):
        quadratic_form(z, W[:3])


@pytest.mark.parametrize("lam", [1e-4, 0.05, 0.3, 1.0])
@pytest.mark.parametrize("n_before", [0, 7, 10_000])
def test_mewma_factor_equals_the_formula_bit_for_bit(lam, n_before):
    t = n_before + np.arange(1, 3001)
    direct = lam * (1.0 - (1.0 - lam) ** (2 * t)) / (2.0 - lam)
    np.testing.assert_array_equal(_mewma_factor(lam, n_before, 3000), direct)


def test_mewma_chart_equals_lfilter_and_the_norm():
    values = RNG.normal(size=(4000, 3))
    z0 = RNG.normal(size=3)
    lam = 0.25
    statistic, z_last = mewma_chart(values, lam, z0, 5)
    z, _ = lfilter(
        [lam], [1.0, lam - 1.0], values, axis=0, zi=((1.0 - lam) * z0)[None, :]
    )
    t = 5 + np.arange(1, 4001)
    c = lam * (1.0 - (1.0 - lam) ** (2 * t)) / (2.0 - lam)
    np.testing.assert_array_equal(z_last, z[-1])
    np.testing.assert_allclose(statistic, (z * z).sum(axis=1) / c, rtol=1e-14)
    # chunked == one call, bit for bit
    state, before, parts = z0, 5, []
    cuts = _cuts(4000, RNG)
    for a, b in itertools.pairwise(cuts):
        part, state = mewma_chart(values[a:b], lam, state, before)
        parts.append(part)
        before += b - a
    np.testing.assert_array_equal(np.concatenate(parts), statistic)
    np.testing.assert_array_equal(state, z_last)


# ---------------------------------------------------------------------------
# filter bank
# ---------------------------------------------------------------------------
def test_low_pass_bank_equals_lfilter_bit_for_bit_and_chunks():
    columns = RNG.normal(size=(3000, 3)).cumsum(axis=0)
    poles = np.exp(-1.0 / np.array([1.5, 8.0, 60.0, 900.0]))
    k = poles.size
    out = np.full((3000, 2 + 3 * k), np.nan)
    state = _low_pass_bank(columns, poles, None, out, 2)
    assert np.isnan(out[:, :2]).all()  # the columns before `offset` untouched
    for j in range(3):
        for i, a in enumerate(poles):
            ref, _ = lfilter(
                [1.0 - a], [1.0, -a], columns[:, j], zi=[a * columns[0, j]]
            )
            np.testing.assert_array_equal(out[:, 2 + j * k + i], ref)
            assert state[j * k + i] == ref[-1]
    cuts = _cuts(3000, RNG)
    carried, chunked = None, np.empty((3000, 3 * k))
    for a, b in itertools.pairwise(cuts):
        carried = _low_pass_bank(columns[a:b], poles, carried, chunked[a:b], 0)
    np.testing.assert_array_equal(chunked, out[:, 2:])
    np.testing.assert_array_equal(carried, state)


# ---------------------------------------------------------------------------
# PCA: one block pass, one-pass scatter
# ---------------------------------------------------------------------------
def _process(n, m, rng, offset=0.0):
    latent = rng.normal(size=(n, 3)) @ rng.normal(size=(3, m))
    return (latent + 0.3 * rng.normal(size=(n, m))) * np.linspace(0.5, 9.0, m) + offset


def _reference_statistics(model, X):
    """Thesis eqs. (3.10) and (3.12), written out."""
    a = model.n_components_
    Z = (X - model.mean_) / model.scale_
    P = model.loadings_[:, :a]
    scores = Z @ P
    t2 = (scores**2 / model.eigenvalues_[:a]).sum(axis=1)
    residual = Z - scores @ P.T
    return t2, (residual**2).sum(axis=1)


@pytest.mark.parametrize(("m", "n"), [(6, 1), (6, 511), (6, 2049), (52, 3000)])
def test_pca_block_statistics_equal_the_formulas(m, n):
    model = PCAMonitor(n_components=3).fit(_process(2000, m, RNG, 100.0))
    X = _process(n, m, RNG, 100.0) + 3.0 * RNG.normal(size=(n, m))
    t2, q = model.statistics(X)
    ref_t2, ref_q = _reference_statistics(model, X)
    np.testing.assert_allclose(t2, ref_t2, rtol=1e-12)
    np.testing.assert_allclose(q, ref_q, rtol=1e-12)
    assert model._raw_statistics(X[:0])[0].shape == (0,)


def test_pca_scoring_chunked_equals_one_call_exactly():
    model = PCAMonitor(n_components=3).fit(_process(2000, 8, RNG))
    X = _process(5000, 8, RNG)
    t2, q = model.statistics(X)
    cuts = _cuts(5000, RNG)
    parts = [model.statistics(X[a:b]) for a, b in itertools.pairwise(cuts)]
    np.testing.assert_array_equal(np.concatenate([p[0] for p in parts]), t2)
    np.testing.assert_array_equal(np.concatenate([p[1] for p in parts]), q)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_pca_scoring_reports_nan_and_inf_as_before(bad):
    model = PCAMonitor(n_components=2).fit(_process(500, 5, RNG))
    X = _process(1500, 5, RNG)
    X[1234, 3] = bad
    word = "NaN" if np.isnan(bad) else "inf"
    with pytest.raises(DataError, match=f"contains {word}.*row 1234, variable 'x3'"):
        model.evaluate(X)
    with pytest.raises(DataError, match=f"contains {word}"):
        model.fit(X)


@pytest.mark.parametrize("n", [3, 1023, 1024, 1025, 25_000])
def test_one_pass_scatter_equals_the_two_pass_formula(n):
    # a large offset: x'x - n x̄x̄' would lose ~8 digits here, the merge does not
    X = _process(n, 7, np.random.default_rng(n), offset=1e4)
    mean, scatter = _mean_and_scatter(X)
    exact = np.array(
        [math.fsum(column) / n for column in X.T]
    )  # correctly rounded sums
    centred = X - exact
    np.testing.assert_allclose(mean, exact, rtol=1e-14)
    np.testing.assert_allclose(
        scatter, centred.T @ centred, rtol=1e-12, atol=1e-12 * np.abs(scatter).max()
    )


def test_fit_equals_the_eigendecomposition_of_the_correlation_matrix():
    X = _process(20_000, 9, RNG, offset=500.0)
    model = PCAMonitor(n_components=3).fit(X)
    corr = np.corrcoef(X, rowvar=False)
    eigenvalues, vectors = np.linalg.eigh(corr)
    np.testing.assert_allclose(model.eigenvalues_, eigenvalues[::-1], rtol=1e-12)
    for j in range(3):  # the retained loadings, up to sign
        v = vectors[:, -1 - j]
        np.testing.assert_allclose(
            np.abs(model.loadings_[:, j] @ v), 1.0, rtol=1e-12, atol=1e-12
        )
    np.testing.assert_allclose(model.scale_, X.std(axis=0, ddof=1), rtol=1e-13)


# ---------------------------------------------------------------------------
# the numba conventions
# ---------------------------------------------------------------------------
def test_kernels_compile_on_first_call_and_cache_inside_the_tree():
    e = np.zeros((3, 1))
    _kernels.cusum_kernel(
        e, 0.5, np.inf, np.zeros(1), np.zeros(1), np.empty((3, 2, 1)), np.empty(3)
    )  # compiled (or loaded) here, on first call
    dispatcher = _kernels.cusum_kernel.dispatcher
    assert dispatcher.signatures
    cache_path = dispatcher._cache._cache_path
    package = str(__import__("pathlib").Path(_kernels.__file__).parent)
    import numba

    assert cache_path.startswith(package) or cache_path.startswith(
        numba.config.CACHE_DIR or "\0"
    ), cache_path


def test_a_kernel_without_a_writable_cache_compiles_in_memory(monkeypatch):
    import numba

    real = numba.njit

    def no_locator(*args, **kwargs):
        if kwargs.get("cache"):
            raise RuntimeError("cannot cache function: no locator available")
        return real(*args, **kwargs)

    monkeypatch.setattr(numba, "njit", no_locator)

    @_kernels.kernel
    def add_one(values, out):
        for i in range(values.shape[0]):
            out[i] = values[i] + 1.0

    out = np.empty(3)
    add_one(np.arange(3.0), out)
    assert out.tolist() == [1.0, 2.0, 3.0]
    assert add_one.py_func.__name__ == "add_one"


def test_run_peaks_is_the_argmax_of_each_run():
    """The peak of every alarm run equals np.argmax of its slice (a NaN wins)."""
    from faultwatch.alarms import alarm_runs

    rng = np.random.default_rng(8)
    for _ in range(20):
        n = int(rng.integers(1, 300))
        severity = np.round(rng.normal(size=n), 1)  # ties: the first one counts
        severity[rng.random(n) < 0.03] = np.nan
        starts, ends = alarm_runs(rng.random(n) < 0.6)
        peak = np.empty(starts.size)
        where = np.empty(starts.size, dtype=np.int64)
        _kernels.run_peaks(severity, starts.astype(np.int64), ends, peak, where)
        for i, (s, e) in enumerate(zip(starts, ends, strict=True)):
            k = int(np.argmax(severity[s:e]))
            assert where[i] == k
            np.testing.assert_equal(peak[i], severity[s + k])
