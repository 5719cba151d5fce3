"""PCA scoring of rows with missing values: the conditional-mean scores.

Plain functions over a fitted :class:`~faultwatch.monitor.PCAMonitor` (its
public fitted attributes), used by ``PCAMonitor.missing_statistics`` and by
``PCAMonitor.evaluate(X, missing="score")``:

- :func:`missing_input`: a table that may hold NaN (never inf or text) as a
  float array, its columns checked against the model's variables;
- :func:`missing_statistics`: T², Q and their limits of each row from the
  variables present (trimmed score regression, Arteaga & Ferrer 2002);
- :func:`pattern_limits`: the score map and the limits of one pattern of
  present variables;
- :func:`evaluate_missing`: the time-varying thresholds and alarms of such rows.

May import: NumPy, pandas, :mod:`faultwatch._base`, :mod:`faultwatch._validation`,
:mod:`faultwatch.alarms`, :mod:`faultwatch.exceptions`, :mod:`faultwatch.stats`,
:mod:`faultwatch.thresholds`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pandas as pd

from ._base import Result, check_columns
from ._validation import frame_to_array
from .alarms import combine_alarms
from .exceptions import DataError
from .stats import spe_limit, t2_limit
from .thresholds import time_varying_threshold

__all__ = [
    "evaluate_missing",
    "missing_input",
    "missing_statistics",
    "pattern_limits",
]

#: T² and Q of complete raw rows (the monitor's scoring kernel).
RowStatistics = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def missing_input(
    X: object, variables: Sequence[str]
) -> tuple[np.ndarray, pd.Index | None]:
    """``X`` as a float array that may hold NaN (never inf or text).

    Parameters
    ----------
    X : array-like or DataFrame of shape (n, m)
    variables : sequence of str
        The model's variables; a DataFrame's columns are matched by name.

    Returns
    -------
    array : ndarray of shape (n, m)
    index : pandas.Index or None
        A DataFrame's index.

    Raises
    ------
    DataError
        Other columns, text, inf, or a wrong shape.
    """
    names = [str(v) for v in variables]
    index = None
    if isinstance(X, pd.DataFrame):
        columns = [str(c) for c in X.columns]
        if columns != names:
            check_columns(columns, names, source="X")
            X = X[names]
        index = X.index
        array = frame_to_array(X, name="X")
    else:
        try:
            array = np.asarray(X, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise DataError(f"X must be numeric ({exc}).") from None
    if array.ndim != 2 or array.shape[1] != len(names):
        raise DataError(f"X must have shape (n, {len(names)}); got {array.shape}.")
    if np.isinf(array).any():
        rows, cols = np.nonzero(np.isinf(array))
        raise DataError(
            f"X contains inf at row {int(rows[0])}, variable "
            f"'{names[int(cols[0])]}'. Remove infinite values first."
        )
    return array, index


def missing_statistics(
    model: Any, array: np.ndarray, complete_statistics: RowStatistics
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """T², Q and their fixed limits for rows with missing values.

    A row with observed variables ``o`` (autoscaled ``z_o``) is scored by
    the conditional mean of its scores given ``z_o`` under the model's
    correlation matrix ``R = P Λ Pᵀ`` (trimmed score regression with the
    full covariance, Arteaga & Ferrer 2002; projection to the model plane,
    Nelson, Taylor & MacGregor 1996, is its special case without the
    residual covariance):

    ``t̂ = Λ_a P_oᵀ R_oo⁻¹ z_o``, ``C_t = Λ_a P_oᵀ R_oo⁻¹ P_o Λ_a``,
    ``T² = t̂ᵀ C_t⁺ t̂`` with the limit of (3.11) for ``rank C_t``
    components; the observed residual ``e_o = z_o - P_o t̂`` gives
    ``Q = e_oᵀ e_o``, whose limit is Jackson–Mudholkar's (or Box's) from the
    eigenvalues of its covariance ``M R_oo Mᵀ``, ``M = I - P_o Λ_a P_oᵀ
    R_oo⁻¹``. A complete row gets exactly (3.10), (3.12) and the model's
    limits. Rows with fewer than ``a + 1`` variables present, or no
    residual direction left, are not scored (NaN, ``scored`` False).

    Parameters
    ----------
    model : PCAMonitor
        Fitted.
    array : ndarray of shape (n, m)
        From :func:`missing_input`: may hold NaN, not inf.
    complete_statistics : callable
        T² and Q of complete raw rows (the model's scoring kernel).

    Returns
    -------
    t2, q, t2_limit, q_limit : ndarray of shape (n,)
        NaN for rows not scored.
    scored : ndarray of bool, shape (n,)

    References
    ----------
    Nelson, P. R. C., Taylor, P. A., MacGregor, J. F. (1996). Missing data
    methods in PCA and PLS: score calculations with incomplete
    observations. Chemometrics and Intelligent Laboratory Systems 35, 45–65.
    Arteaga, F., Ferrer, A. (2002). Dealing with missing data in MSPC:
    several methods, different interpretations, some examples. Journal of
    Chemometrics 16, 408–418.
    """
    n = array.shape[0]
    a = int(model.n_components_)
    absent = np.isnan(array)
    complete = ~absent.any(axis=1)
    t2 = np.full(n, np.nan)
    q = np.full(n, np.nan)
    t2_lim = np.full(n, np.nan)
    q_lim = np.full(n, np.nan)
    scored = np.zeros(n, dtype=bool)
    if complete.any():
        t2[complete], q[complete] = complete_statistics(
            np.ascontiguousarray(array[complete])
        )
        t2_lim[complete] = model.t2_limit_
        q_lim[complete] = model.q_limit_
        scored[complete] = True
    rows = np.flatnonzero(~complete)
    if not rows.size:
        return t2, q, t2_lim, q_lim, scored
    P_all, lam_all = model.loadings_, model.eigenvalues_
    R = (P_all * lam_all) @ P_all.T
    P, lam = P_all[:, :a], lam_all[:a]
    patterns, inverse = np.unique(absent[rows], axis=0, return_inverse=True)
    inverse = np.asarray(inverse).reshape(-1)
    for k, pattern in enumerate(patterns):
        observed = np.flatnonzero(~pattern)
        members = rows[inverse == k]
        limits = pattern_limits(model, R, P, lam, observed, a)
        if limits is None:
            continue
        G, C_pinv, t2_limit_o, q_limit_o, _ = limits
        Z = (array[np.ix_(members, observed)] - model.mean_[observed]) / (
            model.scale_[observed]
        )
        scores = Z @ G.T
        t2[members] = np.einsum("ij,jk,ik->i", scores, C_pinv, scores)
        residual = Z - scores @ P[observed].T
        q[members] = np.einsum("ij,ij->i", residual, residual)
        t2_lim[members] = t2_limit_o
        q_lim[members] = q_limit_o
        scored[members] = True
    return t2, q, t2_lim, q_lim, scored


def pattern_limits(
    model: Any,
    R: np.ndarray,
    P: np.ndarray,
    lam: np.ndarray,
    observed: np.ndarray,
    a: int,
) -> tuple[np.ndarray, np.ndarray, float, float, int] | None:
    """Score map, score covariance pseudo-inverse and limits of one pattern.

    Parameters
    ----------
    model : PCAMonitor
        Fitted (its ``n_samples_``, ``confidence``, ``q_limit_method``).
    R : ndarray of shape (m, m)
        The model's correlation matrix ``P Λ Pᵀ``.
    P, lam : ndarray
        The retained loadings (m, a) and eigenvalues (a,).
    observed : ndarray of int
        The variables present.
    a : int
        Retained components.

    Returns
    -------
    (G, C_pinv, t2_limit, q_limit, rank) or None
        None when the pattern cannot be scored.
    """
    k = observed.size
    if k < a + 1:
        return None
    R_oo = R[np.ix_(observed, observed)]
    R_inv = np.linalg.pinv(R_oo, rcond=1e-10, hermitian=True)
    P_o = P[observed]
    G = (lam[:, None] * P_o.T) @ R_inv  # (a, k): t̂ = G z_o
    C_t = G @ R_oo @ G.T
    C_t = 0.5 * (C_t + C_t.T)
    values, vectors = np.linalg.eigh(C_t)
    keep = values > 1e-10 * max(float(values.max()), 1e-300)
    rank = int(keep.sum())
    if rank == 0:
        return None
    C_pinv = (vectors[:, keep] / values[keep]) @ vectors[:, keep].T
    M = np.eye(k) - P_o @ G
    residual_cov = M @ R_oo @ M.T
    residual_eigs = np.linalg.eigvalsh(0.5 * (residual_cov + residual_cov.T))
    residual_eigs = residual_eigs[residual_eigs > 1e-10 * float(lam[0])]
    if not residual_eigs.size:
        return None
    t2_limit_o = t2_limit(rank, model.n_samples_, model.confidence)
    q_limit_o = spe_limit(residual_eigs[::-1], model.confidence, model.q_limit_method)
    return G, C_pinv, float(t2_limit_o), float(q_limit_o), rank


def evaluate_missing(
    model: Any,
    array: np.ndarray,
    index: pd.Index | None,
    complete_statistics: RowStatistics,
    settings: tuple[str, str, int, float],
    state: Any,
) -> Result:
    """``PCAMonitor.evaluate`` of rows that may have missing values.

    Time-varying thresholds run on the scored rows only, on each row's
    statistic rescaled to the complete-data limit (``T² · T_α / T_α,o``),
    and the threshold is scaled back, so a row with missing values is
    judged against its own limit.

    Parameters
    ----------
    model : PCAMonitor
        Fitted.
    array, index
        From :func:`missing_input`.
    complete_statistics : callable
        As :func:`missing_statistics`.
    settings : (kind, rule, window, z)
        The threshold kind, alarm rule, window and z of this call.
    state : MonitorState
        The previous chunk's state (a fresh one to start).

    Returns
    -------
    Result
        ``scored`` False where a row could not be scored.
    """
    t2, q, t2_lim, q_lim, scored = missing_statistics(model, array, complete_statistics)
    kind, rule, w, z = settings
    t2_ratio = model.t2_limit_ / t2_lim[scored]
    q_ratio = model.q_limit_ / q_lim[scored]
    t2_thr = time_varying_threshold(
        t2[scored] * t2_ratio,
        model.t2_limit_,
        kind=kind,
        window=w,
        z=z,
        state=state.t2,
    )
    q_thr = time_varying_threshold(
        q[scored] * q_ratio,
        model.q_limit_,
        kind=kind,
        window=w,
        z=z,
        state=state.q,
    )
    t2_limit_rows = np.full(t2.size, np.nan)
    q_limit_rows = np.full(q.size, np.nan)
    t2_limit_rows[scored] = np.asarray(t2_thr.threshold) / t2_ratio
    q_limit_rows[scored] = np.asarray(q_thr.threshold) / q_ratio
    alarm_t2 = np.zeros(t2.size, dtype=bool)
    alarm_q = np.zeros(q.size, dtype=bool)
    alarm_t2[scored] = t2[scored] > t2_limit_rows[scored]
    alarm_q[scored] = q[scored] > q_limit_rows[scored]
    alarm = combine_alarms({"t2": alarm_t2, "q": alarm_q}, rule) & scored
    return Result(
        statistics={"t2": t2, "q": q},
        limits={"t2": t2_limit_rows, "q": q_limit_rows},
        exceed={"t2": alarm_t2, "q": alarm_q},
        alarm=alarm,
        rule=rule,
        state=model.state_type(t2=t2_thr.state, q=q_thr.state),
        index=index,
        threshold=kind,
        scored=scored,
    )
