"""Checks at the boundary: arrays and tables are validated once, with clear errors.

May import: NumPy, pandas, :mod:`faultwatch.exceptions`; :mod:`faultwatch._base`
inside functions.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .exceptions import DataError, NotFittedError

__all__ = [
    "as_named_array",
    "check_array",
    "check_int",
    "check_is_fitted",
    "check_statistic",
    "frame_to_array",
]


def _describe_location(mask: np.ndarray, names: Sequence[str] | None) -> str:
    rows, cols = np.nonzero(mask)
    row, col = int(rows[0]), int(cols[0])
    name = names[col] if names is not None else f"column {col}"
    count = int(mask.sum())
    return f"{count} value(s); first at row {row}, variable '{name}'"


def check_array(
    X: object,
    *,
    name: str = "X",
    n_features: int | None = None,
    feature_names: Sequence[str] | None = None,
    min_samples: int = 1,
    finite: bool = True,
) -> np.ndarray:
    """Return ``X`` as a finite 2-D float array, or raise :class:`DataError`.

    Parameters
    ----------
    X : array-like of shape (n_samples, n_features)
        The data. A 1-D array is rejected (say ``X.reshape(-1, 1)``).
    name : str
        Name used in messages.
    n_features : int, optional
        Required number of columns (a fitted model's).
    feature_names : sequence of str, optional
        Column names used in messages.
    min_samples : int
        Fewest rows accepted.
    finite : bool, default True
        Check for NaN and inf. False skips that pass over the data for a caller
        whose own single pass detects non-finite input (the PCA kernels: a NaN
        or inf makes a result non-finite) and then calls this function again
        with the default to raise the same error.

    Returns
    -------
    ndarray of shape (n_samples, n_features), dtype float64
    """
    try:
        array = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DataError(
            f"{name} must be numeric; could not convert it to numbers ({exc}). "
            "Clean non-numeric cells first, or read the file with faultwatch.io."
        ) from None
    if array.ndim != 2:
        raise DataError(
            f"{name} must be 2-D (n_samples, n_features); got an array of shape "
            f"{array.shape}. Reshape a single variable with X.reshape(-1, 1)."
        )
    if n_features is not None and array.shape[1] != n_features:
        raise DataError(
            f"{name} has {array.shape[1]} features, but the model expects {n_features}."
        )
    if array.shape[0] < min_samples:
        raise DataError(
            f"{name} has {array.shape[0]} sample(s); at least {min_samples} are needed."
        )
    if finite and not np.isfinite(array).all():
        bad_nan = np.isnan(array)
        if bad_nan.any():
            where = _describe_location(bad_nan, feature_names)
            raise DataError(
                f"{name} contains NaN ({where}). Drop or fill missing values first "
                "(the CLI's --nan-policy option does this)."
            )
        where = _describe_location(~np.isfinite(array), feature_names)
        raise DataError(f"{name} contains inf ({where}). Remove infinite values first.")
    return array


def check_int(value: object, name: str, minimum: int | None = None) -> int:
    """Return ``value`` as an int, or raise.

    Parameters
    ----------
    value : object
        Must be an integer (a bool is refused).
    name : str
        The parameter's name, for messages.
    minimum : int, optional
        Smallest accepted value.

    Raises
    ------
    TypeError
        If ``value`` is not an integer.
    DataError
        If it is below ``minimum``.
    """
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise TypeError(f"{name} must be an int; got {type(value).__name__}.")
    if minimum is not None and value < minimum:
        raise DataError(f"{name} must be at least {minimum}; got {value}.")
    return int(value)


def check_statistic(values: object, *, name: str = "statistic") -> np.ndarray:
    """Return a finite 1-D float array (a monitoring statistic), or raise."""
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 1:
        raise DataError(f"{name} must be 1-D; got shape {array.shape}.")
    if not np.isfinite(array).all():
        index = int(np.flatnonzero(~np.isfinite(array))[0])
        raise DataError(f"{name} has a non-finite value at sample {index}.")
    return array


def check_is_fitted(estimator: object, attribute: str) -> None:
    """Raise :class:`NotFittedError` unless ``estimator`` has ``attribute``."""
    if not hasattr(estimator, attribute):
        raise NotFittedError(
            f"This {type(estimator).__name__} is not fitted yet; call fit(X) first."
        )


def frame_to_array(frame: object, *, name: str = "X") -> np.ndarray:
    """Convert a DataFrame to float64, naming the first non-numeric cell if any.

    Historian exports often hold words such as ``"I/O Timeout"`` in a numeric
    column; this says which column, which row and which text, instead of a
    conversion traceback.
    """
    import pandas as pd

    if not isinstance(frame, pd.DataFrame):
        raise TypeError(
            f"{name} must be a pandas DataFrame; got {type(frame).__name__}."
        )
    types = pd.api.types
    if all(types.is_bool_dtype(d) or types.is_numeric_dtype(d) for d in frame.dtypes):
        # nothing to convert: the same values as the column-wise conversion below
        return frame.to_numpy(dtype=np.float64, na_value=np.nan)
    for column in frame.columns:
        series = frame[column]
        if pd.api.types.is_bool_dtype(series) or pd.api.types.is_numeric_dtype(series):
            continue
        converted = pd.to_numeric(series, errors="coerce")
        bad = converted.isna() & series.notna()
        if bad.any():
            row = bad.to_numpy().nonzero()[0][0]
            raise DataError(
                f"{name}: variable '{column}' holds non-numeric text "
                f"({int(bad.sum())} cell(s); first at row {row}: "
                f"{str(series.iloc[row])!r}). Clean the export, or treat such cells "
                "as missing (CLI: --non-numeric missing) and choose a --nan-policy."
            )
    return frame.apply(pd.to_numeric, errors="coerce").to_numpy(
        dtype=np.float64, na_value=np.nan
    )


def as_named_array(
    X: object,
    names: Sequence[str] | None = None,
    *,
    name: str = "X",
    finite: bool = True,
) -> tuple[np.ndarray, object, list[str]]:
    """A detector's input as a finite float array with its variable names.

    Parameters
    ----------
    X : array-like or DataFrame of shape (n, m)
        A DataFrame's columns are matched to ``names`` by name (any order; a
        missing or unexpected column is an error); an array must have the
        columns of ``names`` in that order.
    names : sequence of str, optional
        The fitted model's variables; None when fitting (a DataFrame's columns,
        else ``x0, x1, ...``).
    name : str
        Name used in messages.
    finite : bool, default True
        Check for NaN and inf (see :func:`check_array`).

    Returns
    -------
    array : ndarray of shape (n, m)
    index : pandas.Index or None
        The DataFrame's index.
    names : list of str

    Raises
    ------
    DataError
        Wrong variables, non-numeric text, NaN or inf (naming row and column).
    """
    import pandas as pd

    from ._base import check_columns

    expected = None if names is None else [str(v) for v in names]
    if isinstance(X, pd.DataFrame):
        columns = [str(c) for c in X.columns]
        if expected is not None and columns != expected:
            check_columns(columns, expected, source=name)
            X = X[expected]
            columns = expected
        array = check_array(
            frame_to_array(X, name=name),
            name=name,
            feature_names=columns,
            finite=finite,
        )
        return array, X.index, columns
    array = check_array(
        X,
        name=name,
        n_features=None if expected is None else len(expected),
        feature_names=expected,
        finite=finite,
    )
    return array, None, expected or [f"x{i}" for i in range(array.shape[1])]
