"""Rules for the number of principal components, thesis section 3.2.6.

Each rule takes the eigenvalues of the correlation matrix (sorted in decreasing
order) and returns a number of components ``a`` with ``1 <= a <= m - 1`` (one
residual direction at least, so Q has a limit). PRESS needs the data itself.

May import: NumPy, :mod:`faultwatch.exceptions`.
"""

from __future__ import annotations

import numpy as np

from .exceptions import DataError

__all__ = [
    "COMPONENT_RULES",
    "aic_profile",
    "broken_stick",
    "broken_stick_expected",
    "cumulative_percent_variance",
    "n_components_aic",
    "n_components_broken_stick",
    "n_components_cpv",
    "n_components_press",
    "n_components_size_of_variance",
    "press_profile",
]

COMPONENT_RULES = (
    "cpv",
    "broken-stick",
    "variance-0.7",
    "variance-1.0",
    "press",
    "aic",
    "bic",
)


def _clip(a: int, m: int) -> int:
    return int(min(max(a, 1), m - 1))


def cumulative_percent_variance(eigenvalues: np.ndarray) -> np.ndarray:
    """CPV(a) for a = 1..m as a fraction, thesis eq. (3.8) (divided by 100)."""
    lam = np.asarray(eigenvalues, dtype=np.float64)
    return np.cumsum(lam) / lam.sum()


def n_components_cpv(eigenvalues: np.ndarray, target: float = 0.90) -> int:
    """Fewest components whose cumulative percent variance reaches ``target``, (3.8).

    Parameters
    ----------
    eigenvalues : ndarray of shape (m,)
        Sorted in decreasing order.
    target : float
        Fraction in (0, 1], e.g. 0.90 for the thesis' 90 %.

    Returns
    -------
    int
    """
    if not 0.0 < target <= 1.0:
        raise DataError(f"CPV target must lie in (0, 1]; got {target}.")
    cpv = cumulative_percent_variance(eigenvalues)
    a = int(np.searchsorted(cpv, target - 1e-12) + 1)
    return _clip(a, cpv.size)


def broken_stick_expected(m: int) -> np.ndarray:
    """Expected share of the a-th longest piece of a randomly broken stick, (3.30).

    ``g_a = (1/p) Σ_{i=a}^{p} 1/i`` for ``a = 1..p``.
    """
    inverse = 1.0 / np.arange(1, m + 1)
    return np.cumsum(inverse[::-1])[::-1] / m


def broken_stick(eigenvalues: np.ndarray) -> np.ndarray:
    """Boolean mask of components whose variance share exceeds ``g_a``, (3.30)."""
    lam = np.asarray(eigenvalues, dtype=np.float64)
    return lam / lam.sum() > broken_stick_expected(lam.size)


def n_components_broken_stick(eigenvalues: np.ndarray) -> int:
    """Components kept by the broken stick rule (3.30): the leading run that
    beats it."""
    keep = broken_stick(eigenvalues)
    a = int(np.argmin(keep)) if not keep.all() else keep.size
    return _clip(a, keep.size)


def n_components_size_of_variance(
    eigenvalues: np.ndarray, fraction: float = 0.7
) -> int:
    """Components with variance at least ``fraction`` of the mean variance, (3.31).

    Parameters
    ----------
    eigenvalues : ndarray of shape (m,)
    fraction : float
        0.7 (Jolliffe's rule for covariance) or 1.0 (Kaiser's rule).
    """
    lam = np.asarray(eigenvalues, dtype=np.float64)
    return _clip(int(np.sum(lam >= fraction * lam.mean())), lam.size)


def aic_profile(
    eigenvalues: np.ndarray, n_samples: int, criterion: str = "aic"
) -> np.ndarray:
    """Information criterion of probabilistic PCA for a = 1..m-1.

    The log-likelihood of the probabilistic PCA model (Tipping & Bishop, 1999) with
    ``a`` components and isotropic noise ``σ² = mean(λ_{a+1..m})`` is
    ``-n/2 [Σ_{j<=a} ln λ_j + (m-a) ln σ² + m ln 2π + m]``; its number of free
    parameters is ``k = m a - a(a-1)/2 + 1``. AIC = ``-2 ln L + 2 k`` (the thesis
    names AIC after Lee et al., 2004); BIC = ``-2 ln L + k ln n``.

    Parameters
    ----------
    eigenvalues : ndarray of shape (m,)
    n_samples : int
    criterion : {"aic", "bic"}

    Returns
    -------
    ndarray of shape (m-1,)
        The criterion for a = 1 .. m-1.

    Notes
    -----
    Both assume equal noise variance in every autoscaled variable. With many
    samples, AIC tends to keep components that only model uneven noise; BIC's
    larger penalty is consistent.
    """
    if criterion not in ("aic", "bic"):
        raise DataError(f"criterion must be 'aic' or 'bic'; got {criterion!r}.")
    lam = np.maximum(np.asarray(eigenvalues, dtype=np.float64), 1e-300)
    m, n = lam.size, int(n_samples)
    penalty = 2.0 if criterion == "aic" else np.log(n)
    out = np.empty(m - 1)
    for a in range(1, m):
        sigma2 = lam[a:].mean()
        log_likelihood = (
            -0.5
            * n
            * (
                np.log(lam[:a]).sum()
                + (m - a) * np.log(sigma2)
                + m * np.log(2 * np.pi)
                + m
            )
        )
        k = m * a - a * (a - 1) / 2 + 1
        out[a - 1] = -2.0 * log_likelihood + penalty * k
    return out


def n_components_aic(
    eigenvalues: np.ndarray, n_samples: int, criterion: str = "aic"
) -> int:
    """Number of components minimising :func:`aic_profile`."""
    return int(np.argmin(aic_profile(eigenvalues, n_samples, criterion)) + 1)


def _autoscale(X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    mean = X.mean(axis=0)
    scale = X.std(axis=0, ddof=1)
    scale[scale == 0] = 1.0
    return (X - mean) / scale, mean, scale


def press_profile(X: np.ndarray, n_groups: int = 7) -> np.ndarray:
    """PRESS_a for a = 0..m-1 by time-wise cross-validation, thesis eq. (3.27).

    The samples are split into ``n_groups`` contiguous groups (the thesis'
    "time-wise" groups). Each group in turn is held out, the model (autoscaling
    and eigenvectors) is fitted on the rest, and every held-out value ``z_ij`` is
    predicted from the *other* variables of its sample with ``a`` components:
    scores are estimated from ``z_i,-j`` by least squares on the loadings without
    row ``j``, and ``ẑ_ij = p_j t``. The squared prediction errors of a sample
    form its cross-validated SPE.

    Parameters
    ----------
    X : ndarray of shape (n, m)
        Raw (unscaled) training data.
    n_groups : int
        Number of cross-validation groups ``g``.

    Returns
    -------
    ndarray of shape (m,)
        ``PRESS_a = Σ SPE_a / (n m)`` for a = 0 .. m-1.

    Notes
    -----
    Projecting a held-out sample on the model fitted without it, and taking its Q,
    does not cross-validate anything: that Q falls with every added component,
    noise included (Bro et al., 2008, Chemometrics and Intelligent Laboratory
    Systems 94, 85-93, call this row-wise scheme flawed). Predicting each variable
    from the others, as here, does not see the value it predicts, so PRESS_a rises
    again once the added components model noise.
    """
    n, m = X.shape
    if n_groups < 2 or n_groups > n // 2:
        raise DataError(
            f"PRESS needs 2 <= n_groups <= n_samples/2; got n_groups={n_groups} "
            f"with {n} samples."
        )
    press = np.zeros(m)
    for held_out in np.array_split(np.arange(n), n_groups):
        keep = np.ones(n, dtype=bool)
        keep[held_out] = False
        Z_fit, mean, scale = _autoscale(X[keep])
        _, vectors = np.linalg.eigh(Z_fit.T @ Z_fit)
        vectors = vectors[:, ::-1]
        Z_out = (X[held_out] - mean) / scale
        press[0] += (Z_out**2).sum()
        for a in range(1, m):
            P = vectors[:, :a]
            B = np.zeros((m, m))  # column j: coefficients predicting z_j from z_-j
            for j in range(m):
                others = np.r_[0:j, j + 1 : m]
                P_others = P[others]
                coef, *_ = np.linalg.lstsq(P_others.T @ P_others, P[j], rcond=None)
                B[others, j] = P_others @ coef
            press[a] += ((Z_out - Z_out @ B) ** 2).sum()
    return press / (n * m)


def n_components_press(X: np.ndarray, n_groups: int = 7) -> int:
    """Components kept by Wold's PRESS criterion, thesis eq. (3.28)-(3.29).

    The a-th component is kept while
    ``Θ = (PRESS_{a-1} - PRESS_a) D_R / (D_M PRESS_a) > 1`` with
    ``D_M = n + p - 2a`` and ``D_R = p(n-1) - Σ_{i=1}^{a} (n + p - 2i)``.
    """
    n, p = X.shape
    press = press_profile(X, n_groups)
    a = 0
    for candidate in range(1, p):
        d_m = n + p - 2 * candidate
        d_r = p * (n - 1) - sum(n + p - 2 * i for i in range(1, candidate + 1))
        if press[candidate] <= 0 or d_r <= 0:
            break
        theta = (
            (press[candidate - 1] - press[candidate]) * d_r / (d_m * press[candidate])
        )
        if theta <= 1.0:
            break
        a = candidate
    return _clip(a, p)
