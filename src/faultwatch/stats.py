"""Monitoring statistics of a PCA model and their control limits.

Pure kernels on arrays: the estimator (:class:`faultwatch.PCAMonitor`), the online
monitor and the benchmarks all call these, so batch and streaming share one path.

May import: NumPy, SciPy, :mod:`faultwatch.exceptions`.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy import stats

from .exceptions import DataError

__all__ = [
    "adaptive_z",
    "hotelling_t2",
    "spe",
    "spe_limit",
    "spe_limit_box",
    "spe_limit_jackson_mudholkar",
    "t2_limit",
]


def hotelling_t2(scores: np.ndarray, eigenvalues: np.ndarray) -> np.ndarray:
    """Hotelling's T² of each sample, thesis eq. (3.10).

    Parameters
    ----------
    scores : ndarray of shape (n_samples, a)
        Scores ``t = z P`` of autoscaled samples on the retained loadings.
    eigenvalues : ndarray of shape (a,)
        Eigenvalues of the retained components (the score variances).

    Returns
    -------
    ndarray of shape (n_samples,)
        ``T² = Σ_k t_k² / λ_k``.
    """
    return np.einsum("ij,ij->i", scores, scores / eigenvalues)


def spe(residuals: np.ndarray) -> np.ndarray:
    """Q statistic (squared prediction error) of each sample, thesis eq. (3.12).

    Parameters
    ----------
    residuals : ndarray of shape (n_samples, m)
        Residuals ``r = (I - P Pᵀ) z``.

    Returns
    -------
    ndarray of shape (n_samples,)
        ``Q = rᵀ r``, always the squared norm.
    """
    return np.einsum("ij,ij->i", residuals, residuals)


def _check_confidence(confidence: float) -> float:
    confidence = float(confidence)
    if not 0.0 < confidence < 1.0:
        raise DataError(f"confidence must lie in (0, 1); got {confidence}.")
    return confidence


def t2_limit(n_components: int, n_samples: int, confidence: float = 0.99) -> float:
    """Control limit of T² from the F distribution, thesis eq. (3.11).

    ``T²_α = a (n-1)(n+1) / (n (n-a)) · F_α(a, n-a)``, the limit for a new sample
    when the mean and covariance were estimated from ``n`` training samples.

    Parameters
    ----------
    n_components : int
        Number of retained components ``a``.
    n_samples : int
        Number of training samples ``n``.
    confidence : float
        ``1 - α``, e.g. 0.99.

    Returns
    -------
    float

    Raises
    ------
    DataError
        If ``n <= a`` (the F distribution would have no denominator degrees of
        freedom and the limit would silently be NaN).
    """
    confidence = _check_confidence(confidence)
    a, n = int(n_components), int(n_samples)
    if a < 1:
        raise DataError(f"n_components must be at least 1; got {a}.")
    if n <= a:
        raise DataError(
            f"The T² limit needs more training samples than components; got "
            f"n_samples={n}, n_components={a}. Use more training data or fewer "
            "components."
        )
    f_quantile = stats.f.ppf(confidence, a, n - a)
    return float(a * (n - 1) * (n + 1) / (n * (n - a)) * f_quantile)


def _thetas(residual_eigenvalues: np.ndarray) -> tuple[float, float, float]:
    lam = np.asarray(residual_eigenvalues, dtype=np.float64)
    lam = lam[lam > 0]
    if lam.size == 0:
        raise DataError(
            "The Q limit needs at least one residual component with positive "
            "variance; all components are retained or the residual variance is zero. "
            "Retain fewer components."
        )
    return float(lam.sum()), float((lam**2).sum()), float((lam**3).sum())


def spe_limit_jackson_mudholkar(
    residual_eigenvalues: np.ndarray, confidence: float = 0.99
) -> float:
    """Control limit of Q by Jackson & Mudholkar (1979), thesis eq. (3.13)-(3.14).

    ``Q_α = θ1 [c_α sqrt(2 θ2 h0²)/θ1 + 1 + θ2 h0 (h0-1)/θ1²]^(1/h0)`` with
    ``θ_i = Σ_{j>a} λ_j^i`` and ``h0 = 1 - 2 θ1 θ3 / (3 θ2²)``.

    Parameters
    ----------
    residual_eigenvalues : ndarray
        Eigenvalues of the discarded components ``λ_{a+1} .. λ_m``.
    confidence : float
        ``1 - α``; ``c_α = Φ⁻¹(1 - α)``.

    Returns
    -------
    float

    Notes
    -----
    The thesis prints the first term as ``h0 c_α sqrt(2θ2)/θ1``, which is the same
    as ``c_α sqrt(2 θ2 h0²)/θ1`` for ``h0 > 0``. When ``h0 <= 0`` (very uneven
    residual eigenvalues) the approximation is undefined and the moment-matched
    (Box) limit is returned instead, as documented by Jackson (1991).
    """
    confidence = _check_confidence(confidence)
    theta1, theta2, theta3 = _thetas(residual_eigenvalues)
    h0 = 1.0 - 2.0 * theta1 * theta3 / (3.0 * theta2**2)
    if h0 <= 0.0:
        return spe_limit_box(residual_eigenvalues, confidence)
    c_alpha = stats.norm.ppf(confidence)
    bracket = (
        c_alpha * np.sqrt(2.0 * theta2 * h0**2) / theta1
        + 1.0
        + theta2 * h0 * (h0 - 1.0) / theta1**2
    )
    return float(theta1 * bracket ** (1.0 / h0))


def spe_limit_box(residual_eigenvalues: np.ndarray, confidence: float = 0.99) -> float:
    """Moment-matched (Box, 1954) chi-square limit of Q: ``g χ²_α(h)``.

    ``g = θ2/θ1`` and ``h = θ1²/θ2`` match the mean and variance of Q.

    Parameters
    ----------
    residual_eigenvalues : ndarray
        Eigenvalues of the discarded components.
    confidence : float
        ``1 - α``.

    Returns
    -------
    float
    """
    confidence = _check_confidence(confidence)
    theta1, theta2, _ = _thetas(residual_eigenvalues)
    g = theta2 / theta1
    h = theta1**2 / theta2
    return float(g * stats.chi2.ppf(confidence, h))


def spe_limit(
    residual_eigenvalues: np.ndarray,
    confidence: float = 0.99,
    method: str = "jackson-mudholkar",
) -> float:
    """Control limit of Q by the named method.

    Parameters
    ----------
    residual_eigenvalues : ndarray
        Eigenvalues of the discarded components.
    confidence : float
        ``1 - α``.
    method : {"jackson-mudholkar", "box"}
        Jackson–Mudholkar (thesis 3.13–3.14) or the moment-matched chi-square.

    Returns
    -------
    float
    """
    if method == "jackson-mudholkar":
        return spe_limit_jackson_mudholkar(residual_eigenvalues, confidence)
    if method == "box":
        return spe_limit_box(residual_eigenvalues, confidence)
    raise DataError(
        f"Unknown Q limit method {method!r}; expected 'jackson-mudholkar' or 'box'."
    )


def adaptive_z(confidence: float) -> float:
    """Coefficient ``z = Φ⁻¹(1 - α/2)`` of the adaptive threshold, thesis eq. (3.20).

    Parameters
    ----------
    confidence : float
        ``1 - α``; the thesis uses 0.97, which gives ``z = 2.17``.

    Returns
    -------
    float
    """
    return _adaptive_z(_check_confidence(confidence))


@functools.lru_cache(maxsize=64)
def _adaptive_z(confidence: float) -> float:
    # a pure function of one float, asked for on every scored chunk: cached
    alpha = 1.0 - confidence
    return float(stats.norm.ppf(1.0 - alpha / 2.0))
