"""Fault diagnosis: which variables drive an out-of-control T² or Q (SPE).

Pure kernels on the arrays of a fitted PCA monitor:

* ``Z`` -- autoscaled data of shape (n_samples, n_variables), scaled with the
  training mean and standard deviation (``ddof=1``);
* ``P`` -- retained loadings of shape (n_variables, n_components), orthonormal
  columns;
* ``lam`` -- the retained eigenvalues, shape (n_components,).

With ``t = z P`` the thesis defines ``T² = t Λ⁻¹ tᵀ`` (eq. 3.10) and
``Q = ‖(I - P Pᵀ) z‖²`` (eq. 3.12, always the squared norm). Write
``D = P Λ⁻¹ Pᵀ`` so that ``T² = zᵀ D z``.

Which contributions add up to the statistic:

=================================  ===============================  ==========
function / method                   sums over variables to           sign
=================================  ===============================  ==========
``t2_contributions("complete")``    T²                               any
``t2_contributions("diagonal")``    T²                               >= 0
``t2_contributions("thesis")``      T² after squaring each value     >= 0
``spe_contributions``               Q                                >= 0
``reconstruction_contributions``    not the statistic (see Notes)    >= 0
=================================  ===============================  ==========

Every function returns a :class:`pandas.DataFrame` (same index and columns)
when ``Z`` is a DataFrame, and an ndarray otherwise. Summaries over a range of
rows (a fault window) are row means: see :func:`mean_contributions`.

References
----------
.. [1] C. F. Alcala and S. J. Qin, "Reconstruction-based contribution for
   process monitoring", Automatica 45(7), 2009.
.. [2] C. F. Alcala and S. J. Qin, "Analysis and generalization of fault
   diagnosis methods for process monitoring", J. Process Control 21(3), 2011.

May import: NumPy, pandas, :mod:`faultwatch._validation`,
:mod:`faultwatch.exceptions`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
import pandas as pd

from ._validation import check_array
from .exceptions import DataError

__all__ = [
    "T2_METHODS",
    "mean_contributions",
    "rank_contributions",
    "reconstruction_contributions",
    "residual_variance_ratio",
    "spe_contributions",
    "t2_contributions",
]

#: Accepted values of ``method`` in :func:`t2_contributions`.
T2_METHODS: tuple[str, ...] = ("complete", "diagonal", "thesis")

# Columns of P must be orthonormal to this absolute tolerance on PᵀP - I.
_ORTHONORMAL_TOL = 1e-6
# Relative size under which a residual variance or a diagonal entry of M
# counts as zero.
_ZERO_RTOL = 1e-10


# --------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------
def _names_of(Z: object) -> list[str] | None:
    if isinstance(Z, pd.DataFrame):
        return [str(c) for c in Z.columns]
    return None


def _check_data(Z: object, name: str, *, min_samples: int = 1) -> np.ndarray:
    if not isinstance(Z, pd.DataFrame) and np.ndim(Z) == 1:  # type: ignore[arg-type]
        raise DataError(
            f"{name} must be 2-D (n_samples, n_variables); got a 1-D array. "
            f"For a single observation z pass z.reshape(1, -1)."
        )
    return check_array(
        Z, name=name, feature_names=_names_of(Z), min_samples=min_samples
    )


def _check_loadings(P: object, n_variables: int) -> np.ndarray:
    loadings = np.asarray(P, dtype=np.float64)
    if loadings.ndim != 2:
        raise DataError(
            f"P must be 2-D (n_variables, n_components); got shape {loadings.shape}. "
            "Pass a single component as P.reshape(-1, 1)."
        )
    if loadings.shape[0] != n_variables:
        raise DataError(
            f"P has {loadings.shape[0]} rows, but the data has {n_variables} "
            "variables; P must be (n_variables, n_components). Did you pass P.T?"
        )
    if not np.isfinite(loadings).all():
        raise DataError("P contains NaN or inf; pass the loadings of a fitted model.")
    gram = loadings.T @ loadings
    deviation = np.abs(gram - np.eye(loadings.shape[1])).max(initial=0.0)
    if deviation > _ORTHONORMAL_TOL:
        raise DataError(
            "The columns of P must be orthonormal (PᵀP = I, eigenvectors of the "
            f"correlation matrix); max |PᵀP - I| is {deviation:.3g}. Pass the "
            "retained eigenvectors, not scaled loadings or scores."
        )
    return loadings


def _check_eigenvalues(lam: object, n_components: int) -> np.ndarray:
    eigenvalues = np.asarray(lam, dtype=np.float64)
    if eigenvalues.ndim != 1 or eigenvalues.shape[0] != n_components:
        raise DataError(
            f"lam must be 1-D with one eigenvalue per retained component "
            f"({n_components}); got shape {eigenvalues.shape}."
        )
    if not np.isfinite(eigenvalues).all() or (eigenvalues <= 0).any():
        raise DataError(
            "lam must hold finite, strictly positive eigenvalues (T² divides by "
            f"them); got {eigenvalues}. Retain only components with λ > 0."
        )
    return eigenvalues


def _wrap(result: np.ndarray, like: object) -> np.ndarray | pd.DataFrame:
    if isinstance(like, pd.DataFrame):
        return pd.DataFrame(result, index=like.index, columns=like.columns)
    return result


def _residuals(Z: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Return ``Z (I - P Pᵀ)`` without forming the m-by-m matrix (eq. 3.25)."""
    return Z - (Z @ P) @ P.T


# --------------------------------------------------------------------------
# T² and SPE contributions
# --------------------------------------------------------------------------
def t2_contributions(
    Z: np.ndarray | pd.DataFrame,
    P: np.ndarray,
    lam: np.ndarray,
    *,
    method: Literal["complete", "diagonal", "thesis"] = "complete",
) -> np.ndarray | pd.DataFrame:
    r"""Contribution of each variable to Hotelling's T² of each sample.

    Parameters
    ----------
    Z : array-like or DataFrame of shape (n_samples, n_variables)
        Autoscaled data (training mean and ``ddof=1`` standard deviation).
    P : array-like of shape (n_variables, n_components)
        Retained loadings, orthonormal columns.
    lam : array-like of shape (n_components,)
        Eigenvalues of the retained components, all > 0.
    method : {"complete", "diagonal", "thesis"}
        With :math:`D = P \Lambda^{-1} P^T` (so :math:`T^2 = z^T D z`, eq. 3.10):

        ``"complete"``
            :math:`c_i = z_i (D z)_i`, the complete decomposition [2]_. Sums
            exactly to T²; a single value can be negative.
        ``"diagonal"``
            :math:`c_i = ((D^{1/2} z)_i)^2` with the symmetric square root
            :math:`D^{1/2} = P \Lambda^{-1/2} P^T` [2]_. Non-negative, and
            also sums exactly to T².
        ``"thesis"``
            :math:`c_i = |(t \Lambda^{-1/2} P^T)_i|`, the thesis' form
            (section 3.2.5.1). Non-negative; it equals the square root of the
            ``"diagonal"`` value, so the *squares* sum to T², the values
            themselves do not. The thesis plots the mean over a range of
            samples: apply :func:`mean_contributions` to the result.

    Returns
    -------
    ndarray or DataFrame of shape (n_samples, n_variables)
        A DataFrame with ``Z``'s index and columns when ``Z`` is one.

    Raises
    ------
    DataError
        If the shapes disagree, ``P`` is not orthonormal, an eigenvalue is not
        positive, the data hold NaN/inf, or ``method`` is unknown.

    See Also
    --------
    reconstruction_contributions : RBC, which does not smear a fault onto
        correlated variables as much.
    mean_contributions : average over a fault window.

    References
    ----------
    .. [2] C. F. Alcala and S. J. Qin, J. Process Control 21(3), 2011.

    Examples
    --------
    >>> import numpy as np
    >>> P = np.array([[1.0], [0.0]]); lam = np.array([4.0])
    >>> t2_contributions(np.array([[2.0, 5.0]]), P, lam)
    array([[1., 0.]])
    """
    if method not in T2_METHODS:
        raise DataError(f"method must be one of {T2_METHODS}; got {method!r}.")
    data = _check_data(Z, "Z")
    loadings = _check_loadings(P, data.shape[1])
    eigenvalues = _check_eigenvalues(lam, loadings.shape[1])
    if method == "complete":
        result = data * ((data @ loadings / eigenvalues) @ loadings.T)
    else:
        # (D^{1/2} z)ᵀ = t Λ^{-1/2} Pᵀ: a row vector per sample.
        half = (data @ loadings / np.sqrt(eigenvalues)) @ loadings.T
        result = half**2 if method == "diagonal" else np.abs(half)
    return _wrap(result, Z)


def spe_contributions(
    Z: np.ndarray | pd.DataFrame, P: np.ndarray
) -> np.ndarray | pd.DataFrame:
    r"""Contribution of each variable to Q (SPE): its squared residual.

    :math:`c_i = e_i^2` with :math:`e = (I - P P^T) z` (eq. 3.12), so each
    row sums to Q of that sample.

    Parameters
    ----------
    Z : array-like or DataFrame of shape (n_samples, n_variables)
        Autoscaled data.
    P : array-like of shape (n_variables, n_components)
        Retained loadings, orthonormal columns (zero columns allowed: Q is
        then ``‖z‖²``).

    Returns
    -------
    ndarray or DataFrame of shape (n_samples, n_variables)
        Non-negative contributions.

    Raises
    ------
    DataError
        If the shapes disagree, ``P`` is not orthonormal, or the data hold
        NaN/inf.

    Examples
    --------
    >>> import numpy as np
    >>> P = np.array([[1.0], [1.0]]) / np.sqrt(2)
    >>> spe_contributions(np.array([[1.0, -1.0]]), P)
    array([[1., 1.]])
    """
    data = _check_data(Z, "Z")
    loadings = _check_loadings(P, data.shape[1])
    return _wrap(_residuals(data, loadings) ** 2, Z)


def residual_variance_ratio(
    Z_new: np.ndarray | pd.DataFrame,
    Z_train: np.ndarray | pd.DataFrame,
    P: np.ndarray,
) -> np.ndarray | pd.Series:
    r"""Ratio of residual variances, test over training, per variable.

    The thesis' Q contribution (section 3.2.5.2): residuals
    :math:`E_{new} = X_{new}(I - P P^T)` (eq. 3.25) and
    :math:`E_{old} = X_{old}(I - P P^T)` (eq. 3.26), then
    :math:`\mathrm{var}(E_{new}) / \mathrm{var}(E_{old})` column by column
    (sample variances, ``ddof=1``). A value well above 1 marks a variable
    whose residual grew.

    Parameters
    ----------
    Z_new : array-like or DataFrame of shape (n_new, n_variables)
        Autoscaled test data, at least 2 rows.
    Z_train : array-like or DataFrame of shape (n_train, n_variables)
        Autoscaled training data the model was fitted on, at least 2 rows.
    P : array-like of shape (n_variables, n_components)
        Retained loadings, orthonormal columns.

    Returns
    -------
    ndarray or Series of shape (n_variables,)
        A Series indexed by the columns when ``Z_new`` is a DataFrame.

    Raises
    ------
    DataError
        If a variable's training residual variance is zero (at most
        ``1e-10`` times the variable's own training variance): the model
        explains that variable perfectly, so its ratio is undefined. The
        message names the variables; retain fewer components. Also raised
        for shape mismatches, non-orthonormal ``P`` and NaN/inf.

    Examples
    --------
    >>> import numpy as np
    >>> P = np.array([[1.0], [1.0]]) / np.sqrt(2)
    >>> Z_train = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, -1.0]])
    >>> residual_variance_ratio(2 * Z_train, Z_train, P)
    array([4., 4.])
    """
    names = _names_of(Z_new) or _names_of(Z_train)
    new = _check_data(Z_new, "Z_new", min_samples=2)
    train = _check_data(Z_train, "Z_train", min_samples=2)
    if new.shape[1] != train.shape[1]:
        raise DataError(
            f"Z_new has {new.shape[1]} variables but Z_train has "
            f"{train.shape[1]}; both must have the model's variables."
        )
    loadings = _check_loadings(P, train.shape[1])
    var_new = _residuals(new, loadings).var(axis=0, ddof=1)
    var_old = _residuals(train, loadings).var(axis=0, ddof=1)
    scale = train.var(axis=0, ddof=1)
    zero = var_old <= _ZERO_RTOL * scale
    if zero.any():
        labels = names or [f"column {j}" for j in range(train.shape[1])]
        bad = ", ".join(repr(labels[j]) for j in np.flatnonzero(zero))
        raise DataError(
            f"The training residual variance is zero for {bad}: the retained "
            "components explain these variables perfectly, so var(E_new)/var(E_old) "
            "is undefined. Retain fewer components, or use spe_contributions."
        )
    ratio = var_new / var_old
    if isinstance(Z_new, pd.DataFrame):
        return pd.Series(ratio, index=Z_new.columns, name="residual_variance_ratio")
    return ratio


def reconstruction_contributions(
    Z: np.ndarray | pd.DataFrame,
    P: np.ndarray,
    lam: np.ndarray | None = None,
    *,
    index: Literal["spe", "t2"] = "spe",
) -> np.ndarray | pd.DataFrame:
    r"""Reconstruction-based contributions (RBC) of each variable.

    :math:`RBC_i = (\xi_i^T M z)^2 / (\xi_i^T M \xi_i)` [1]_, with
    :math:`\xi_i` the i-th unit vector and :math:`M = I - P P^T` for Q (SPE,
    eq. 3.12) or :math:`M = D = P \Lambda^{-1} P^T` for T² (eq. 3.10).
    :math:`RBC_i` is how much the index falls when variable i is
    reconstructed (moved along :math:`\xi_i` to minimise the index), so a
    fault of size :math:`f` along :math:`\xi_j` alone gives variable j the
    largest expected RBC.

    Parameters
    ----------
    Z : array-like or DataFrame of shape (n_samples, n_variables)
        Autoscaled data.
    P : array-like of shape (n_variables, n_components)
        Retained loadings, orthonormal columns.
    lam : array-like of shape (n_components,), optional
        Retained eigenvalues; required when ``index="t2"``.
    index : {"spe", "t2"}
        The monitoring index to reconstruct.

    Returns
    -------
    ndarray or DataFrame of shape (n_samples, n_variables)
        Non-negative contributions. They do not sum to the index.

    Raises
    ------
    DataError
        For an unknown ``index``, ``index="t2"`` without ``lam``, shape
        mismatches, non-orthonormal ``P``, non-positive eigenvalues, NaN/inf.

    Notes
    -----
    When :math:`\xi_i^T M \xi_i` is zero (at most ``1e-10`` times the largest
    diagonal entry of M), a change along variable i is invisible to the index:
    for Q, variable i lies wholly in the principal subspace; for T², wholly in
    the residual subspace. Then :math:`M \xi_i = 0` too (M is positive
    semi-definite), the index cannot be lowered by reconstructing variable i,
    and its RBC is defined as **0**, never NaN.

    References
    ----------
    .. [1] C. F. Alcala and S. J. Qin, Automatica 45(7), 2009.

    Examples
    --------
    >>> import numpy as np
    >>> P = np.array([[1.0], [1.0]]) / np.sqrt(2)
    >>> reconstruction_contributions(np.array([[1.0, -1.0]]), P)
    array([[2., 2.]])
    """
    if index not in ("spe", "t2"):
        raise DataError(f"index must be 'spe' or 't2'; got {index!r}.")
    data = _check_data(Z, "Z")
    loadings = _check_loadings(P, data.shape[1])
    if index == "spe":
        projected = _residuals(data, loadings)  # rows are (M z)ᵀ, M symmetric
        diagonal = 1.0 - np.sum(loadings**2, axis=1)
    else:
        if lam is None:
            raise DataError("index='t2' needs the retained eigenvalues: pass lam=... .")
        eigenvalues = _check_eigenvalues(lam, loadings.shape[1])
        projected = (data @ loadings / eigenvalues) @ loadings.T
        diagonal = np.sum(loadings**2 / eigenvalues, axis=1)
    largest = diagonal.max(initial=0.0)
    visible = (diagonal > _ZERO_RTOL * largest) & (largest > 0)
    result = np.zeros_like(data)
    result[:, visible] = projected[:, visible] ** 2 / diagonal[visible]
    return _wrap(result, Z)


# --------------------------------------------------------------------------
# summaries
# --------------------------------------------------------------------------
def mean_contributions(
    contributions: np.ndarray | pd.DataFrame,
    rows: slice | Sequence[int] | np.ndarray | None = None,
) -> np.ndarray | pd.Series:
    """Mean of per-sample contributions over a range of rows (a fault window).

    The summary used throughout faultwatch is the arithmetic **mean over
    rows**: it keeps the units of the per-sample values, so the mean of
    ``"complete"``/``"diagonal"`` T² contributions (or of SPE contributions)
    still sums to the mean statistic over the window. The thesis' T² plot
    (section 3.2.5.1) is the mean of the ``"thesis"`` values, already
    absolute.

    Parameters
    ----------
    contributions : array-like or DataFrame of shape (n_samples, n_variables)
        Output of one of the contribution functions.
    rows : slice, sequence of int, or boolean array of shape (n_samples,), optional
        Rows to average; all rows if omitted. Positions, not index labels.

    Returns
    -------
    ndarray or Series of shape (n_variables,)
        A Series indexed by the columns when given a DataFrame.

    Raises
    ------
    DataError
        If the selection is empty or the values hold NaN/inf.

    Examples
    --------
    >>> import numpy as np
    >>> mean_contributions(np.array([[1.0, 0.0], [3.0, 2.0]]))
    array([2., 1.])
    """
    values = _check_data(contributions, "contributions")
    if rows is None:
        selected = values
    else:
        selector = rows if isinstance(rows, slice) else np.asarray(rows)
        if not isinstance(selector, slice) and selector.ndim != 1:
            raise DataError(
                f"rows must be a slice, 1-D positions or a 1-D boolean mask; got "
                f"shape {selector.shape}."
            )
        try:
            selected = values[selector]
        except IndexError as exc:
            raise DataError(
                f"rows does not fit {values.shape[0]} samples ({exc}); give "
                "positions in range or a boolean mask of length n_samples."
            ) from None
    if selected.shape[0] == 0:
        raise DataError(
            f"rows selects no samples out of {values.shape[0]}; select at least "
            "one row."
        )
    mean = selected.mean(axis=0)
    if isinstance(contributions, pd.DataFrame):
        return pd.Series(mean, index=contributions.columns, name="contribution")
    return mean


def rank_contributions(
    values: np.ndarray | pd.Series | Sequence[float],
    names: Sequence[str] | None = None,
    *,
    top: int | None = None,
) -> pd.DataFrame:
    """Rank variables by contribution, largest first.

    Parameters
    ----------
    values : array-like or Series of shape (n_variables,)
        One contribution per variable, e.g. one row of a contribution array
        or the output of :func:`mean_contributions`.
    names : sequence of str, optional
        Variable names; defaults to the Series index, else ``x1, x2, ...``.
    top : int, optional
        Keep only the ``top`` highest-ranked variables.

    Returns
    -------
    DataFrame
        Columns ``variable``, ``contribution``, ``share`` and ``rank``,
        sorted by decreasing contribution (ties keep the input order).
        ``share`` is the contribution divided by the total of the *positive*
        contributions (so negative complete-decomposition terms get a
        negative share); it is 0 everywhere when no contribution is
        positive. ``rank`` starts at 1.

    Raises
    ------
    DataError
        If ``values`` is not 1-D, holds NaN/inf, ``names`` has the wrong
        length, or ``top`` is not a positive integer.

    Examples
    --------
    >>> rank_contributions([1.0, 3.0], ["a", "b"])
      variable  contribution  share  rank
    0        b           3.0   0.75     1
    1        a           1.0   0.25     2
    """
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 1:
        raise DataError(
            f"values must be 1-D (one contribution per variable); got shape "
            f"{array.shape}. Summarise rows first with mean_contributions(...)."
        )
    if not np.isfinite(array).all():
        raise DataError("values contain NaN or inf; contributions must be finite.")
    if names is None:
        if isinstance(values, pd.Series):
            labels = [str(v) for v in values.index]
        else:
            labels = [f"x{j + 1}" for j in range(array.shape[0])]
    else:
        labels = [str(v) for v in names]
    if len(labels) != array.shape[0]:
        raise DataError(
            f"names has {len(labels)} entries but values has {array.shape[0]}; "
            "give one name per variable."
        )
    if top is not None and (
        isinstance(top, bool) or not isinstance(top, (int, np.integer)) or top < 1
    ):
        raise DataError(f"top must be a positive integer or None; got {top!r}.")
    positive_total = array[array > 0].sum()
    share = array / positive_total if positive_total > 0 else np.zeros_like(array)
    order = np.argsort(-array, kind="stable")
    if top is not None:
        order = order[:top]
    return pd.DataFrame(
        {
            "variable": [labels[j] for j in order],
            "contribution": array[order],
            "share": share[order],
            "rank": np.arange(1, order.shape[0] + 1),
        }
    )
