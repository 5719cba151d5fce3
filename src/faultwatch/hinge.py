"""The hinge (piecewise-linear) input basis of the command-driven models.

Both command-driven detectors (:mod:`faultwatch.residual` and
:mod:`faultwatch.kalman`) describe a static input nonlinearity (a dead band, a
saturation, a curved steady-state map) by each autoscaled input ``z`` and its
hinges ``max(z - κ, 0)`` at knots ``κ`` placed at quantiles of the training
inputs:

- :func:`hinge_knots`: the knots of each input;
- :func:`hinge_basis`: the columns ``[z, max(z - κ_1, 0), max(z - κ_2, 0), ...]``,
  one block of ``z.shape[1]`` columns per knot.

May import: NumPy.
"""

from __future__ import annotations

import numpy as np

__all__ = ["hinge_basis", "hinge_knots"]


def hinge_knots(
    z: np.ndarray, n_knots: int, *, inside_range: bool = False
) -> np.ndarray:
    """Hinge knots of each input: quantiles 2 % to 98 % of its samples.

    Parameters
    ----------
    z : ndarray of shape (n_samples, n_inputs)
        Autoscaled training inputs.
    n_knots : int
        Knots per input.
    inside_range : bool, default False
        Take the quantiles of the samples strictly inside each input's range
        (where at least ``10 * n_knots`` are), so that a command resting at a
        saturation limit does not put knots on the limit, where they represent
        nothing. False: of all samples.

    Returns
    -------
    ndarray of shape (n_knots, n_inputs)

    Examples
    --------
    >>> z = np.linspace(-1.0, 1.0, 101)[:, None]
    >>> hinge_knots(z, 3).ravel().tolist()
    [-0.96, 0.0, 0.96]
    """
    levels = np.linspace(0.02, 0.98, n_knots)
    if not inside_range:
        return np.quantile(z, levels, axis=0)
    if not n_knots:
        return np.zeros((0, z.shape[1]))
    out = np.empty((n_knots, z.shape[1]))
    for i in range(z.shape[1]):
        col = z[:, i]
        inner = col[(col > col.min()) & (col < col.max())]
        out[:, i] = np.quantile(inner if inner.size >= 10 * n_knots else col, levels)
    return out


def hinge_basis(z: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """Each input and its hinges: ``[z, max(z - knots[0], 0), ...]``.

    Parameters
    ----------
    z : ndarray of shape (n_samples, n_inputs)
        Autoscaled inputs.
    knots : ndarray of shape (n_knots, n_inputs)
        From :func:`hinge_knots`.

    Returns
    -------
    ndarray of shape (n_samples, n_inputs * (1 + n_knots))
        Column block ``k + 1`` holds the hinges at knot ``k`` of every input.

    Examples
    --------
    >>> hinge_basis(np.array([[-1.0], [2.0]]), np.array([[0.0]])).tolist()
    [[-1.0, 0.0], [2.0, 2.0]]
    """
    n, m = z.shape
    out = np.empty((n, m * (1 + knots.shape[0])))
    out[:, :m] = z
    for k in range(knots.shape[0]):
        np.maximum(z - knots[k], 0.0, out=out[:, (k + 1) * m : (k + 2) * m])
    return out
