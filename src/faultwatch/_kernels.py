"""Compiled per-sample kernels (numba) and the one way to write them.

Recursions whose step is not linear (a CUSUM's ``max(0, ·)``, a filter bank
whose outputs feed a product, the per-block T² and Q of PCA with their
matrix products) run here as small pure functions compiled by
`numba <https://numba.pydata.org>`_. Linear recursions (EWMA, MEWMA, first-order
low-pass filters on whole columns) stay with :func:`scipy.signal.lfilter`.

The convention, for every kernel in the library:

- **Decorate with** :func:`kernel` (never ``numba.njit`` directly). It compiles
  on the first call, not at import, so ``import faultwatch.<module>`` does not
  import numba; the machine code is cached on disk (``cache=True``: the
  ``__pycache__`` beside this file, else numba's user cache directory; if no
  cache directory is writable, as on a read-only install without a home, it
  compiles in memory at every start).
- **A kernel is a pure function of float64/int64/bool scalars and C-contiguous
  float64 arrays**: no Python objects, no keyword arguments, no defaults. The
  Python wrapper beside it validates, converts (``np.ascontiguousarray``),
  allocates the outputs and passes them in, so each kernel is compiled for one
  type signature only (a second layout would compile a second time).
- **The same floating-point operations, in the same order, as the NumPy code
  it replaces**, so results stay equal (bit for bit where the NumPy code did no
  BLAS reduction; the tests compare each kernel with an independent plain
  NumPy/Python reference on random inputs, and chunked with whole calls). No
  ``fastmath`` (it would reorder sums and contract to FMA).
- **State in, state out**: a kernel that carries state across chunks takes it
  as arrays and writes the final state back (into arrays the wrapper owns), as
  the chunked kernels of :mod:`faultwatch.sequential` do.

Compilation takes about 0.1-1 s per kernel on the first call after a change
(measured in ``docs/architecture.md``, "Fast kernels"); later processes load
the cached code in a few milliseconds. ``NUMBA_DISABLE_JIT=1`` runs every
kernel as plain Python (slow; for debugging).

It may import NumPy and numba (numba inside :func:`kernel`'s first call only);
nothing of faultwatch.

May import: NumPy and numba (the kernels compile on first call); no faultwatch
module.
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = [
    "cusum_kernel",
    "kernel",
    "low_pass_bank",
    "mewma_norm_kernel",
    "pca_block_statistics",
    "quadratic_form_kernel",
    "window_moments",
]


class _Kernel:
    """A function compiled by numba on its first call (see :func:`kernel`)."""

    def __init__(self, func: Callable[..., Any]) -> None:
        functools.update_wrapper(self, func)
        self.py_func = func
        self._compiled: Callable[..., Any] | None = None
        self._lock = threading.Lock()

    def _compile(self) -> Callable[..., Any]:
        with self._lock:
            if self._compiled is None:
                import numba

                try:
                    compiled = numba.njit(cache=True, nogil=True)(self.py_func)
                except RuntimeError:  # no writable cache directory anywhere
                    compiled = numba.njit(cache=False, nogil=True)(self.py_func)
                self._compiled = compiled
            return self._compiled

    def __call__(self, *args: Any) -> Any:
        compiled = self._compiled
        if compiled is None:
            compiled = self._compile()
        return compiled(*args)

    @property
    def dispatcher(self) -> Any:
        """The numba dispatcher (compiles nothing until called); for tests."""
        return self._compile()


def kernel(func: Callable[..., Any]) -> _Kernel:
    """Mark ``func`` as a compiled kernel: ``numba.njit(cache=True)`` on first use.

    Parameters
    ----------
    func : callable
        A pure function of scalars and C-contiguous float64 arrays, in the
        subset of Python and NumPy that numba compiles.

    Returns
    -------
    callable
        Calls the compiled ``func``; ``.py_func`` is the plain Python function.

    Examples
    --------
    >>> import numpy as np
    >>> @kernel
    ... def running_max(values, out):
    ...     best = -np.inf
    ...     for i in range(values.shape[0]):
    ...         best = max(best, values[i])
    ...         out[i] = best
    >>> out = np.empty(3)
    >>> running_max(np.array([1.0, 3.0, 2.0]), out)
    >>> out.tolist()
    [1.0, 3.0, 3.0]
    """
    return _Kernel(func)


# ---------------------------------------------------------------------------
# sequential: CUSUM and quadratic forms
# ---------------------------------------------------------------------------
@kernel
def cusum_kernel(
    e: np.ndarray,
    nu: float,
    cap: float,
    up: np.ndarray,
    down: np.ndarray,
    g: np.ndarray,
    statistic: np.ndarray,
) -> None:
    """Two-sided CUSUM of each channel (:func:`faultwatch.sequential.cusum`).

    ``e`` (n, p); each sum is kept in ``[0, cap]``; ``up``/``down`` (p,) hold the
    state before the first sample and are overwritten with the state after the
    last; ``g`` (n, 2, p) and ``statistic`` (n,) are filled (``max`` of ``g[k]``).
    """
    n, p = e.shape
    for k in range(n):
        best = 0.0
        for j in range(p):
            a = up[j] + e[k, j] - nu
            b = down[j] - e[k, j] - nu
            a = a if a > 0.0 else 0.0
            b = b if b > 0.0 else 0.0
            a = a if a < cap else cap
            b = b if b < cap else cap
            up[j] = a
            down[j] = b
            g[k, 0, j] = a
            g[k, 1, j] = b
            if a > best:
                best = a
            if b > best:
                best = b
        statistic[k] = best


@kernel
def quadratic_form_kernel(z: np.ndarray, W: np.ndarray, out: np.ndarray) -> None:
    """``out[k] = Σ_i Σ_j W[i, j] (z[k, i] z[k, j])``, summed in that order."""
    n, p = z.shape
    for k in range(n):
        acc = 0.0
        for i in range(p):
            for j in range(p):
                acc += W[i, j] * (z[k, i] * z[k, j])
        out[k] = acc


@kernel
def mewma_norm_kernel(
    values: np.ndarray, lam: float, z: np.ndarray, c: np.ndarray, out: np.ndarray
) -> None:
    """MEWMA ``z_t = (1 - λ) z_{t-1} + λ v_t`` and ``out_t = ‖z_t‖² / c_t``.

    ``z`` (p,) holds the vector before the first row and is overwritten with the
    last one. The step is the one of ``scipy.signal.lfilter([λ], [1, λ - 1], v,
    zi=(1 - λ) z)``, bit for bit; the norm is summed over the channels in order.
    """
    n, p = values.shape
    keep = 1.0 - lam
    for t in range(n):
        acc = 0.0
        for j in range(p):
            y = keep * z[j] + lam * values[t, j]
            z[j] = y
            acc += y * y
        out[t] = acc / c[t]


# ---------------------------------------------------------------------------
# filter bank (residual detector)
# ---------------------------------------------------------------------------
@kernel
def low_pass_bank(
    columns: np.ndarray,
    poles: np.ndarray,
    state: np.ndarray,
    out: np.ndarray,
    offset: int,
) -> None:
    """Every column low-passed with every pole, ``y_t = (1 - a) x_t + a y_{t-1}``.

    Column ``j`` filtered with pole ``i`` goes to ``out[:, offset + j * k + i]``
    (``k`` poles). ``state`` (p * k,) holds ``y`` before the first row and is
    overwritten with ``y`` after the last. The step is the one of
    ``scipy.signal.lfilter([1 - a], [1, -a], x, zi=[a * y_prev])``:
    ``y = (1 - a) x + a y_prev``, bit for bit.
    """
    n, p = columns.shape
    k = poles.shape[0]
    gains = np.empty(k)
    for i in range(k):
        gains[i] = 1.0 - poles[i]
    for t in range(n):
        for j in range(p):
            x = columns[t, j]
            base = j * k
            for i in range(k):
                y = gains[i] * x + poles[i] * state[base + i]
                state[base + i] = y
                out[t, offset + base + i] = y


# ---------------------------------------------------------------------------
# PCA: T² and Q in one block pass
# ---------------------------------------------------------------------------
@kernel
def pca_block_statistics(
    X: np.ndarray,
    mean: np.ndarray,
    inv_scale: np.ndarray,
    P: np.ndarray,
    PT: np.ndarray,
    inv_lam: np.ndarray,
    block: int,
    t2: np.ndarray,
    q: np.ndarray,
) -> bool:
    """T² (3.10) and Q (3.12) of raw rows, block by block; True if all finite.

    Per block of ``block`` rows, held in three reused cache-sized buffers:
    ``Z = (X - mean) · inv_scale`` (centring and scaling in one pass), the
    scores ``S = Z P`` and the reconstruction ``S Pᵀ`` (two BLAS products of a
    size that stays single-threaded), then ``T² = Σ S² / λ`` and
    ``Q = ‖Z - S Pᵀ‖²`` from the buffers. Every block is a full one (the last
    is padded with zero rows), so each row goes through the same products
    whatever the number of rows. A NaN or inf anywhere in a row makes its Q
    non-finite, so the return value also checks the input.
    """
    n, m = X.shape
    a = P.shape[1]
    m4 = m - m % 4
    block = max(1, min(block, n))
    Z = np.empty((block, m))
    S = np.empty((block, a))
    R = np.empty((block, m))
    finite = True
    for lo in range(0, n, block):
        hi = min(n, lo + block)
        rows = hi - lo
        if rows < block:  # the last, shorter block: the rows after it are zeros
            Z[rows:] = 0.0
        for i in range(rows):
            for j in range(m):
                Z[i, j] = (X[lo + i, j] - mean[j]) * inv_scale[j]
        np.dot(Z, P, S)
        np.dot(S, PT, R)
        for i in range(rows):
            acc = 0.0
            for c in range(a):
                v = S[i, c]
                acc += v * v * inv_lam[c]
            t2[lo + i] = acc
            # Q in four interleaved partial sums (the CPU adds them side by
            # side; a fixed order, so a row's Q does not depend on its block)
            a0 = a1 = a2 = a3 = 0.0
            for j in range(0, m4, 4):
                r0 = Z[i, j] - R[i, j]
                r1 = Z[i, j + 1] - R[i, j + 1]
                r2 = Z[i, j + 2] - R[i, j + 2]
                r3 = Z[i, j + 3] - R[i, j + 3]
                a0 += r0 * r0
                a1 += r1 * r1
                a2 += r2 * r2
                a3 += r3 * r3
            for j in range(m4, m):
                r0 = Z[i, j] - R[i, j]
                a0 += r0 * r0
            acc = (a0 + a1) + (a2 + a3)
            q[lo + i] = acc
            if not np.isfinite(acc):
                finite = False
    return finite


@kernel
def center_block(
    X: np.ndarray, lo: int, hi: int, mean: np.ndarray, out: np.ndarray
) -> None:
    """Mean of rows ``lo:hi`` of ``X`` into ``mean`` and the rows minus it into
    ``out[: hi - lo]`` (the block's own centring, for blocked scatter matrices)."""
    m = X.shape[1]
    for j in range(m):
        mean[j] = 0.0
    for i in range(lo, hi):
        for j in range(m):
            mean[j] += X[i, j]
    rows = hi - lo
    for j in range(m):
        mean[j] /= rows
    for i in range(rows):
        for j in range(m):
            out[i, j] = X[lo + i, j] - mean[j]


# ---------------------------------------------------------------------------
# moving windows
# ---------------------------------------------------------------------------


@kernel
def window_moments(
    values: np.ndarray,
    block: np.ndarray,
    previous: np.ndarray,
    n_seen: int,
    window: int,
    mean: np.ndarray,
    std: np.ndarray,
    count: np.ndarray,
) -> None:
    """Moving-window mean, sample std and count of each of ``values`` (3.15)-(3.16).

    The stream so far has ``n_seen`` values; ``block`` holds the last
    ``n_seen % window`` of them (the current, incomplete block, aligned to the
    absolute sample index) and ``previous`` the complete block before it
    (``window`` values, or empty at the start). The sum over the window ending
    at a value is the prefix sum of its block plus the suffix sum of the block
    before (zeros before the first): each a sequential sum in the order
    ``np.cumsum`` adds, so the floats equal the NumPy form whatever the
    chunking. Variance ``(Σx² - n μ²)/(n - 1)``, 0 for one value.
    """
    w = window
    offset = block.shape[0]
    total = offset + values.shape[0]
    before = np.zeros(w)
    if previous.shape[0] == w:
        before[:] = previous
    suffix1 = np.zeros(w)
    suffix2 = np.zeros(w)
    for start in range(0, total, w):
        if start > 0:  # the block before is the complete one just passed
            for p in range(w):
                k = start - w + p
                before[p] = block[k] if k < offset else values[k - offset]
        acc1 = before[w - 1]
        acc2 = before[w - 1] * before[w - 1]
        suffix1[w - 1] = 0.0
        suffix2[w - 1] = 0.0
        for p in range(w - 2, -1, -1):
            suffix1[p] = acc1
            suffix2[p] = acc2
            if p > 0:
                acc1 += before[p]
                acc2 += before[p] * before[p]
        prefix1 = 0.0
        prefix2 = 0.0
        for p in range(min(w, total - start)):
            k = start + p
            x = block[k] if k < offset else values[k - offset]
            if p == 0:
                prefix1 = x
                prefix2 = x * x
            else:
                prefix1 += x
                prefix2 += x * x
            if k >= offset:
                i = k - offset
                c = float(min(n_seen + i + 1, w))
                m = (prefix1 + suffix1[p]) / c
                mean[i] = m
                count[i] = c
                if c > 1.0:
                    var = ((prefix2 + suffix2[p]) - c * (m * m)) / (c - 1.0)
                    std[i] = np.sqrt(var) if var > 0.0 else 0.0
                else:
                    std[i] = 0.0


# ---------------------------------------------------------------------------
# alarm events
# ---------------------------------------------------------------------------


@kernel
def run_peaks(
    severity: np.ndarray,
    starts: np.ndarray,
    ends: np.ndarray,
    peak: np.ndarray,
    where: np.ndarray,
) -> None:
    """The largest ``severity`` of each run ``starts[i]:ends[i]`` into
    ``peak[i]`` and its first position (relative to the run's start) into
    ``where[i]``: ``np.argmax`` of each slice, a NaN counting as the largest."""
    for i in range(starts.shape[0]):
        s = starts[i]
        best = severity[s]
        k = 0
        if best == best:
            for j in range(s + 1, ends[i]):
                v = severity[j]
                if v != v:
                    best = v
                    k = j - s
                    break
                if v > best:
                    best = v
                    k = j - s
        peak[i] = best
        where[i] = k
