"""Sequential change-detection kernels on whitened vectors, with carried state.

Pure functions on arrays, in the style of :func:`faultwatch.alarms.delays_kernel`:
each takes the state left by the previous chunk and returns the new one, so a
stream scored chunk by chunk gives exactly the batch numbers (the batch call is
the streaming call on one chunk).

- :func:`mewma`: the multivariate EWMA ``z_k = (1 - λ) z_{k-1} + λ ε_k`` and its
  statistic ``T²_k = z_k' Σ_z⁻¹ z_k`` (Lowry et al. 1992);
- :func:`cusum`: two-sided CUSUM per channel, ``g⁺_k = max(0, g⁺_{k-1} + ε_k - ν)``,
  ``g⁻_k = max(0, g⁻_{k-1} - ε_k - ν)`` (Page 1954; Basseville & Nikiforov 1993,
  §2.2), and the largest of them as the statistic;
- :func:`moving_sums`: the sum of each row with the rows before it over a fixed
  window, added in a fixed order (chunk-invariant).

The recursions of :func:`mewma` run through :func:`scipy.signal.lfilter` with the
carried filter state, which performs the same floating-point operations whatever
the chunking; :func:`cusum` is a loop over samples (the ``max(0, ·)`` is not
linear), compiled by numba (:func:`faultwatch._kernels.cusum_kernel`), and so is
:func:`quadratic_form`.

May import: NumPy, SciPy, :mod:`faultwatch._kernels`, :mod:`faultwatch.exceptions`.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter

from ._kernels import cusum_kernel, quadratic_form_kernel
from .exceptions import DataError

__all__ = [
    "cusum",
    "ewma_filter",
    "mewma",
    "moving_sums",
    "quadratic_form",
]


def _as_2d(values: object, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim == 1:
        array = array[:, None]
    if array.ndim != 2:
        raise DataError(
            f"{name} must be (n_samples, n_channels); got shape {array.shape}."
        )
    return array


def mewma(
    eps: object,
    lam: float,
    precision: object | None = None,
    z0: object | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Multivariate EWMA of whitened vectors and its T² statistic.

    Parameters
    ----------
    eps : array-like of shape (n, p)
        Whitened vectors (innovations divided by their standard deviation).
    lam : float
        Weight λ in (0, 1] of the newest vector.
    precision : array-like of shape (p, p), optional
        Inverse covariance of ``z`` under normal operation; default the
        asymptotic ``(2 - λ)/λ · I`` of white unit vectors.
    z0 : array-like of shape (p,), optional
        ``z`` before the first sample (the previous chunk's last ``z``); default 0.

    Returns
    -------
    t2 : ndarray of shape (n,)
    z : ndarray of shape (n, p)
    z_last : ndarray of shape (p,)
        The state to pass as ``z0`` with the next chunk.
    """
    e = _as_2d(eps, "eps")
    lam = float(lam)
    if not 0.0 < lam <= 1.0:
        raise DataError(f"lam must lie in (0, 1]; got {lam}.")
    p = e.shape[1]
    start = np.zeros(p) if z0 is None else np.asarray(z0, dtype=np.float64).reshape(p)
    if precision is None:
        precision = np.eye(p) * (2.0 - lam) / lam
    W = np.asarray(precision, dtype=np.float64)
    if e.shape[0] == 0:
        return np.zeros(0), np.zeros((0, p)), start.copy()
    z = ewma_filter(e, lam, start)
    return quadratic_form(z, W), z, z[-1].copy()


def ewma_filter(e: np.ndarray, lam: float, z0: np.ndarray) -> np.ndarray:
    """``z_k = (1 - λ) z_{k-1} + λ e_k`` down the rows of ``e`` from ``z0``.

    The recursion of :func:`mewma` without its statistic (for callers that
    compute their own), through :func:`scipy.signal.lfilter` with the carried
    state: the same floating-point operations whatever the chunking.

    Parameters
    ----------
    e : ndarray of shape (n, p)
    lam : float
        Weight λ in (0, 1] (not checked here).
    z0 : ndarray of shape (p,)
        ``z`` before the first row.

    Returns
    -------
    ndarray of shape (n, p)
    """
    z, _ = lfilter([lam], [1.0, lam - 1.0], e, axis=0, zi=((1.0 - lam) * z0)[None, :])
    return z


def quadratic_form(z: np.ndarray, W: np.ndarray) -> np.ndarray:
    """``z_k' W z_k`` for each row, from elementwise products only, so that the
    result of a row does not depend on how many rows are computed together (a
    matrix product may take another summation path for one row than for many).

    Summed as ``Σ_i Σ_j W_ij (z_ki z_kj)`` in that order, in one compiled pass
    (:func:`faultwatch._kernels.quadratic_form_kernel`).

    Parameters
    ----------
    z : ndarray of shape (n, p)
    W : ndarray of shape (p, p)

    Returns
    -------
    ndarray of shape (n,)
    """
    z = np.ascontiguousarray(z, dtype=np.float64)
    W = np.ascontiguousarray(W, dtype=np.float64)
    if z.ndim != 2 or W.shape != (z.shape[1], z.shape[1]):
        raise DataError(
            f"quadratic_form needs z (n, p) and W (p, p); got {z.shape} and {W.shape}."
        )
    out = np.empty(z.shape[0])
    quadratic_form_kernel(z, W, out)
    return out


def cusum(
    eps: object,
    drift: float,
    g0: object | None = None,
    *,
    cap: float = math.inf,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two-sided CUSUM of each channel of whitened vectors.

    Parameters
    ----------
    eps : array-like of shape (n, p)
        Whitened vectors.
    drift : float
        Reference value ν ≥ 0 (half the smallest shift to detect, in standard
        deviations).
    g0 : array-like of shape (2, p), optional
        ``(g⁺, g⁻)`` before the first sample; default zeros.
    cap : float, default inf
        Upper bound of each sum, ``g⁺_k = min(cap, max(0, ·))``: once a shift
        has ended the sum falls back below a level ``h`` within
        ``(cap - h) / ν`` samples, however long the shift lasted.

    Returns
    -------
    statistic : ndarray of shape (n,)
        ``max_j max(g⁺_j, g⁻_j)`` at each sample.
    g : ndarray of shape (n, 2, p)
    g_last : ndarray of shape (2, p)
    """
    e = _as_2d(eps, "eps")
    n, p = e.shape
    nu = float(drift)
    if nu < 0:
        raise DataError(f"drift must be >= 0; got {nu}.")
    if not float(cap) > 0:
        raise DataError(f"cap must be > 0; got {cap}.")
    state = (
        np.zeros((2, p)) if g0 is None else np.array(g0, dtype=np.float64).reshape(2, p)
    )
    g = np.empty((n, 2, p))
    statistic = np.empty(n)
    up = np.ascontiguousarray(state[0])
    down = np.ascontiguousarray(state[1])
    cusum_kernel(np.ascontiguousarray(e), nu, float(cap), up, down, g, statistic)
    return statistic, g, np.array([up, down])


def moving_sums(carry: np.ndarray, values: np.ndarray, window: int) -> np.ndarray:
    """Sum of each row with the ``window - 1`` rows before it, chunk-invariant.

    Parameters
    ----------
    carry : ndarray of shape (window - 1, m)
        The rows before ``values`` (zeros before a stream starts).
    values : ndarray of shape (n, m)
    window : int

    Returns
    -------
    ndarray of shape (n, m)
        ``Σ_{k=0}^{window-1} joined[t + k]`` over ``joined = [carry; values]``,
        added in the order ``k = 0, 1, ...``: a window's sum does not depend on
        where a stream was cut into chunks.
    """
    joined = np.vstack([carry, values])
    n = values.shape[0]
    total = joined[0:n].copy()
    for k in range(1, window):
        total += joined[k : k + n]
    return total
