"""Observer-based residual generation (thesis 2.4, eq. 2.1-2.7; experiments 5.1).

* :func:`luenberger_gain` — the observer gain ``K`` placing ``eig(A - K C)``;
* :class:`LuenbergerObserver` — a discrete-time Luenberger observer for a
  continuous linear model discretised at ``ts`` (zero-order hold), batch and
  streaming, giving the residual ``r = y - y_hat`` (eq. 2.6);
* :func:`dc_motor_state_space`, :func:`dc_motor_observer` — the linearised model
  of the DC motor of thesis 4.1 and a ready observer for it;
* :func:`fixed_band`, :func:`adaptive_band`, :func:`residual_alarms` — residual
  evaluation: a fixed band from fault-free residuals (as in 5.1.1), a causal
  moving-window band, and the 0/1 alarm signal.

May import: NumPy, pandas, SciPy, :mod:`faultwatch._validation`,
:mod:`faultwatch.exceptions` and :mod:`faultwatch.plants` (the DC motor's
parameters).
"""

from __future__ import annotations

import math
import warnings
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import pandas as pd
from scipy.signal import cont2discrete, place_poles

from ._validation import check_array, check_statistic
from .exceptions import DataError
from .plants._motor import RAD_S_TO_RPM, DCMotor, DCMotorParams, friction_torque

__all__ = [
    "AdaptiveBand",
    "LuenbergerObserver",
    "adaptive_band",
    "dc_motor_observer",
    "dc_motor_state_space",
    "fixed_band",
    "luenberger_gain",
    "residual_alarms",
]


# ---------------------------------------------------------------------------- helpers
def _matrix(value: object, name: str) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise DataError(
            f"state-space matrix {name} must be numeric; got {value!r}."
        ) from None
    if array.ndim == 1:
        array = array.reshape(1, -1) if name == "C" else array.reshape(-1, 1)
    if array.ndim != 2:
        raise DataError(
            f"state-space matrix {name} must be 2-D; got shape {array.shape}."
        )
    if not np.isfinite(array).all():
        raise DataError(f"state-space matrix {name} contains NaN or inf.")
    return array


def _check_poles(poles: object, n: int) -> np.ndarray:
    values = np.atleast_1d(np.asarray(poles, dtype=np.complex128))
    if values.ndim != 1 or values.shape[0] != n:
        raise DataError(
            f"need exactly {n} poles (one per state); got {values.size}. Give one "
            "pole per state, complex poles in conjugate pairs."
        )
    if not np.isfinite(values).all():
        raise DataError("poles must be finite.")
    return values


def _unobservable_modes(A: np.ndarray, C: np.ndarray) -> list[complex]:
    """Eigenvalues of A that fail the PBH test rank([lambda I - A; C]) = n."""
    n = A.shape[0]
    scale = max(float(np.linalg.norm(A, 2)), float(np.linalg.norm(C, 2)), 1.0)
    bad = []
    for lam in np.linalg.eigvals(A):
        stacked = np.vstack([lam * np.eye(n) - A, C.astype(np.complex128)])
        sv = np.linalg.svd(stacked, compute_uv=False)
        if sv[-1] <= 1e-10 * scale:
            bad.append(complex(lam))
    return bad


def luenberger_gain(A: object, C: object, poles: object) -> np.ndarray:
    """Return the observer gain ``K`` with ``eig(A - K C) = poles``.

    The observer pole-placement problem is the dual of state feedback: ``K`` is the
    transpose of the state-feedback gain that places ``eig(A.T - C.T K.T)``, found
    with :func:`scipy.signal.place_poles`.

    Parameters
    ----------
    A : array-like of shape (n_states, n_states)
        State matrix (continuous or discrete: the algebra is the same).
    C : array-like of shape (n_outputs, n_states)
        Output matrix.
    poles : array-like of shape (n_states,)
        Desired observer poles; complex poles in conjugate pairs. A pole may be
        repeated at most ``n_outputs`` times.

    Returns
    -------
    ndarray of shape (n_states, n_outputs)

    Raises
    ------
    DataError
        If the shapes do not match, the pair (A, C) is not observable, or the poles
        cannot be placed (wrong count, unpaired complex pole, too many repeats).

    Notes
    -----
    Observability is checked with the Popov-Belevitch-Hautus test. The thesis'
    observer (2.2) has error dynamics ``(A - K C)`` (2.5).

    References
    ----------
    Thesis eq. 2.2-2.5. A. L. Tits and Y. Yang, "Globally convergent algorithms
    for robust pole assignment by state feedback", IEEE TAC 41 (1996).
    """
    A = _matrix(A, "A")
    C = _matrix(C, "C")
    n = A.shape[0]
    if A.shape != (n, n):
        raise DataError(f"state-space matrix A must be square; got shape {A.shape}.")
    if C.shape[1] != n:
        raise DataError(
            f"state-space matrix C has the wrong number of columns; expected {n} (the "
            f"number of states) instead of {C.shape[1]}."
        )
    wanted = _check_poles(poles, n)
    bad = _unobservable_modes(A, C)
    if bad:
        raise DataError(
            f"the pair (A, C) is not observable: mode(s) {bad} cannot be seen in the "
            "outputs, so no observer gain can move them. Measure another output or "
            "remove the unobservable state."
        )
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        try:
            result = place_poles(A.T, C.T, wanted)
        except ValueError as exc:
            raise DataError(
                f"cannot place the observer poles {wanted.tolist()}: {exc}"
            ) from None
    gain = np.real_if_close(result.gain_matrix.T)
    gain = np.asarray(gain, dtype=np.float64)
    achieved = np.sort_complex(np.linalg.eigvals(A - gain @ C))
    target = np.sort_complex(wanted)
    if not np.allclose(
        achieved, target, rtol=1e-6, atol=1e-9 * max(1.0, np.abs(target).max())
    ):
        raise DataError(
            f"pole placement did not converge: asked for {target.tolist()}, got "
            f"{achieved.tolist()}. Choose distinct, better separated poles."
        )
    return gain


# ---------------------------------------------------------------------------- observer
class LuenbergerObserver:
    """Discrete-time Luenberger observer generating the residual ``r = y - y_hat``.

    The continuous model ``dx/dt = A x + B u``, ``y = C x + D u`` (thesis 2.1) is
    discretised with a zero-order hold at ``ts`` (:func:`scipy.signal.cont2discrete`)
    and observed in predictor form::

        y_hat[k]   = C x_hat[k] + D u[k]
        r[k]       = y[k] - y_hat[k]                      (2.6)
        x_hat[k+1] = Ad x_hat[k] + Bd u[k] + K r[k]       (2.2, discrete)

    so the estimation error obeys ``e[k+1] = (Ad - K C) e[k]`` (2.5).

    The model may be a linearisation: ``u`` and ``y`` are then shifted by the
    operating point, ``u - u_offset`` and ``y - y_offset``, before use.

    Parameters
    ----------
    A, B, C : array-like
        Continuous-time model, shapes (n, n), (n, m), (p, n).
    D : array-like of shape (p, m), optional
        Feed-through; default zero.
    ts : float
        Sample time [s].
    poles : array-like of shape (n,)
        Observer poles.
    pole_domain : {"continuous", "discrete"}
        ``"continuous"``: ``poles`` are s-plane poles [1/s], mapped to
        ``z = exp(s ts)``; ``"discrete"``: z-plane poles, inside the unit circle.
    u_offset : array-like of shape (m,), optional
        Input at the operating point; default zero.
    y_offset : array-like of shape (p,), optional
        Output at the operating point; default zero.
    x0 : array-like of shape (n,), "steady" or None
        Initial estimate (deviation coordinates). None: zeros (the operating
        point). "steady": the model's equilibrium for the first input sample.

    Attributes
    ----------
    Ad_, Bd_, C_, D_ : ndarray
        The discretised model.
    K_ : ndarray of shape (n, p)
        Observer gain, ``eig(Ad_ - K_ C_) = poles_``.
    poles_ : ndarray
        The discrete observer poles.
    u_offset_, y_offset_ : ndarray
        Operating-point offsets.
    state_ : ndarray or None
        Estimate carried by :meth:`update` (None until the first update).
    n_samples_seen_ : int
        Samples consumed by :meth:`update`.

    References
    ----------
    Thesis section 2.4.1, eq. 2.1-2.7.
    """

    def __init__(
        self,
        A: object,
        B: object,
        C: object,
        D: object = None,
        *,
        ts: float,
        poles: object,
        pole_domain: Literal["continuous", "discrete"] = "continuous",
        u_offset: object = None,
        y_offset: object = None,
        x0: object = None,
    ) -> None:
        a = _matrix(A, "A")
        b = _matrix(B, "B")
        c = _matrix(C, "C")
        n = a.shape[0]
        if a.shape != (n, n):
            raise DataError(
                f"state-space matrix A must be square; got shape {a.shape}."
            )
        if b.shape[0] != n:
            raise DataError(
                f"state-space matrix B has the wrong number of rows; expected {n} "
                "instead "
                f"of {b.shape[0]}."
            )
        if c.shape[1] != n:
            raise DataError(
                f"state-space matrix C has the wrong number of columns; expected {n} "
                f"instead of {c.shape[1]}."
            )
        m, p = b.shape[1], c.shape[0]
        d = np.zeros((p, m)) if D is None else _matrix(D, "D")
        if d.shape != (p, m):
            raise DataError(
                f"state-space matrix D must have shape ({p}, {m}) (outputs, "
                "inputs); got "
                f"{d.shape}."
            )
        if (
            isinstance(ts, bool)
            or not isinstance(ts, int | float)
            or not (math.isfinite(ts) and ts > 0)
        ):
            raise DataError(f"ts must be a finite sample time > 0 s; got {ts!r}.")
        ad, bd, cd, dd, _ = cont2discrete((a, b, c, d), float(ts), method="zoh")
        wanted = _check_poles(poles, n)
        if pole_domain == "continuous":
            z_poles = np.exp(wanted * ts)
        elif pole_domain == "discrete":
            if np.any(np.abs(wanted) >= 1):
                raise DataError(
                    "discrete observer poles must lie inside the unit circle; got "
                    f"{wanted.tolist()}."
                )
            z_poles = wanted
        else:
            raise DataError(
                f"pole_domain must be 'continuous' or 'discrete'; got {pole_domain!r}."
            )
        self.ts = float(ts)
        self.pole_domain = pole_domain
        self.Ad_ = ad
        self.Bd_ = bd
        self.C_ = cd
        self.D_ = dd
        self.K_ = luenberger_gain(ad, cd, z_poles)
        self.poles_ = np.linalg.eigvals(ad - self.K_ @ cd)
        self.u_offset_ = self._offset(u_offset, m, "u_offset")
        self.y_offset_ = self._offset(y_offset, p, "y_offset")
        if x0 is None or (isinstance(x0, str) and x0 == "steady"):
            self.x0_: np.ndarray | str = "steady" if x0 is not None else np.zeros(n)
        else:
            vector = np.asarray(x0, dtype=np.float64).ravel()
            if vector.shape != (n,) or not np.isfinite(vector).all():
                raise DataError(
                    f"x0 must hold {n} finite values (or be 'steady'); got {x0!r}."
                )
            self.x0_ = vector
        self.n_states_, self.n_inputs_, self.n_outputs_ = n, m, p
        self.state_: np.ndarray | None = None
        self.n_samples_seen_ = 0

    @staticmethod
    def _offset(value: object, size: int, name: str) -> np.ndarray:
        if value is None:
            return np.zeros(size)
        vector = np.atleast_1d(np.asarray(value, dtype=np.float64)).ravel()
        if vector.shape != (size,) or not np.isfinite(vector).all():
            raise DataError(f"{name} must hold {size} finite value(s); got {value!r}.")
        return vector

    def __repr__(self) -> str:
        return (
            f"LuenbergerObserver(n_states={self.n_states_}, n_inputs={self.n_inputs_}, "
            f"n_outputs={self.n_outputs_}, ts={self.ts})"
        )

    # ------------------------------------------------------------------ internals
    def _as_2d(self, values: object, width: int, name: str) -> np.ndarray:
        array = (
            values.to_numpy()
            if isinstance(values, pd.Series | pd.DataFrame)
            else values
        )
        array = (
            np.asarray(array, dtype=np.float64)
            if not isinstance(array, np.ndarray)
            else array
        )
        if array.ndim == 1:
            array = array.reshape(-1, 1)
        return check_array(array, name=name, n_features=width)

    def _steady(self, u_dev: np.ndarray) -> np.ndarray:
        n = self.n_states_
        try:
            return np.linalg.solve(np.eye(n) - self.Ad_, self.Bd_ @ u_dev)
        except np.linalg.LinAlgError:
            raise DataError(
                "x0='steady' needs a model without integrators (I - Ad invertible); "
                "give "
                "x0 explicitly."
            ) from None

    def _filter(
        self, u: np.ndarray, y: np.ndarray, x_start: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        u_dev = u - self.u_offset_
        y_dev = y - self.y_offset_
        F = self.Ad_ - self.K_ @ self.C_
        drive = u_dev @ (self.Bd_ - self.K_ @ self.D_).T + y_dev @ self.K_.T
        states = np.empty((u.shape[0], self.n_states_))
        x = x_start
        for k in range(u.shape[0]):  # a linear recursion: one mat-vec per sample
            states[k] = x
            x = F @ x + drive[k]
        residual = y_dev - (states @ self.C_.T + u_dev @ self.D_.T)
        return residual, x

    def _wrap(self, residual: np.ndarray, y: object) -> Any:
        if isinstance(y, pd.DataFrame):
            return pd.DataFrame(residual, index=y.index, columns=y.columns)
        if isinstance(y, pd.Series):
            return pd.Series(residual[:, 0], index=y.index, name=y.name)
        if np.ndim(y) == 1:
            return residual[:, 0]
        return residual

    def _start(self, u: np.ndarray) -> np.ndarray:
        if isinstance(self.x0_, str):
            return self._steady(u[0] - self.u_offset_)
        return self.x0_.copy()

    # ------------------------------------------------------------------ public
    def residuals(self, u: object, y: object) -> Any:
        """Return the residual ``r = y - y_hat`` of a whole record, from ``x0``.

        Does not change the streaming state (see :meth:`update`).

        Parameters
        ----------
        u : array-like of shape (n_samples,) or (n_samples, n_inputs)
            Inputs (the commanded input of the plant).
        y : array-like of shape (n_samples,) or (n_samples, n_outputs)
            Measured outputs.

        Returns
        -------
        ndarray or pandas object, shaped like ``y``

        Raises
        ------
        DataError
            For NaN/inf, wrong widths, or ``u`` and ``y`` of different lengths.
        """
        uu, yy = self._inputs_outputs(u, y, "records")
        residual, _ = self._filter(uu, yy, self._start(uu))
        return self._wrap(residual, y)

    def _inputs_outputs(
        self, u: object, y: object, what: str
    ) -> tuple[np.ndarray, np.ndarray]:
        """``u`` and ``y`` as checked 2-D arrays of the same length."""
        uu = self._as_2d(u, self.n_inputs_, "u")
        yy = self._as_2d(y, self.n_outputs_, "y")
        if uu.shape[0] != yy.shape[0]:
            raise DataError(
                f"u has {uu.shape[0]} samples but y has {yy.shape[0]}; pass {what} of "
                "equal length."
            )
        return uu, yy

    def update(self, u: object, y: object) -> Any:
        """Consume a chunk of samples and return its residuals (streaming).

        The estimate is carried in ``state_`` between calls: feeding a record in
        chunks gives the same residuals as :meth:`residuals` on the whole record.

        Parameters
        ----------
        u, y : array-like
            The next samples, shaped as in :meth:`residuals`.

        Returns
        -------
        ndarray or pandas object, shaped like ``y``
        """
        uu, yy = self._inputs_outputs(u, y, "chunks")
        start = self._start(uu) if self.state_ is None else self.state_
        residual, self.state_ = self._filter(uu, yy, start)
        self.n_samples_seen_ += uu.shape[0]
        return self._wrap(residual, y)

    def reset(self) -> LuenbergerObserver:
        """Forget the streaming state (the next :meth:`update` starts from ``x0``)."""
        self.state_ = None
        self.n_samples_seen_ = 0
        return self


# ---------------------------------------------------------------------------- DC motor
_MOTOR_OUTPUTS = ("speed", "current")


def dc_motor_state_space(
    params: DCMotorParams | None = None,
    operating_point: float = 6.0,
    *,
    outputs: Sequence[str] = ("speed",),
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return the DC motor's model linearised at an armature voltage.

    States (deviations from the operating point) ``x = (i_a [A], omega_m [rad/s],
    omega_L [rad/s], theta_m - theta_L [rad])``; input the armature voltage [V];
    outputs ``"speed"`` (load shaft, [rpm]) and/or ``"current"`` [A].

    Parameters
    ----------
    params : DCMotorParams, optional
        Plant parameters; default ``DCMotorParams()``.
    operating_point : float
        Armature voltage [V] of the linearisation.
    outputs : sequence of {"speed", "current"}
        Rows of ``C``, in this order.

    Returns
    -------
    A : ndarray of shape (4, 4)
    B : ndarray of shape (4, 1)
    C : ndarray of shape (n_outputs, 4)
    D : ndarray of shape (n_outputs, 1)

    Notes
    -----
    Eq. 4.1-4.5 are linear; only the friction (4.6) is linearised, as its slope
    ``dT_f/domega`` at the operating speed (the Stribeck term
    ``-a1 a2 exp(-a2 |omega|)``; nearly zero at running speed), so the constant
    Coulomb part appears only in the operating point (see
    :func:`dc_motor_observer`). The absolute shaft angles are dropped: only their
    difference drives the shaft torque (4.4), and an angle is not observable from
    speed.

    References
    ----------
    Thesis eq. 4.1-4.7.
    """
    p = DCMotorParams() if params is None else params
    if not isinstance(p, DCMotorParams):
        raise TypeError(f"params must be a DCMotorParams; got {type(p).__name__}.")
    chosen = tuple(outputs)
    if (
        not chosen
        or any(o not in _MOTOR_OUTPUTS for o in chosen)
        or len(set(chosen)) != len(chosen)
    ):
        raise DataError(
            f"outputs must be distinct names from {list(_MOTOR_OUTPUTS)}; got "
            f"{list(chosen)}."
        )
    omega = DCMotor(p).steady_state(float(operating_point))[2]
    slope = _friction_slope(omega, p)
    la, jm, jl = p.armature_inductance, p.motor_inertia, p.load_inertia
    km, res, ks, bs = (
        p.torque_constant,
        p.resistance,
        p.shaft_stiffness,
        p.shaft_damping,
    )
    A = np.array(
        [
            [-res / la, -km / la, 0.0, 0.0],
            [km / jm, -(p.motor_viscous + bs + slope) / jm, bs / jm, -ks / jm],
            [0.0, bs / jl, -(p.load_viscous + bs + slope) / jl, ks / jl],
            [0.0, 1.0, -1.0, 0.0],
        ]
    )
    B = np.array([[1.0 / la], [0.0], [0.0], [0.0]])
    rows = {"speed": [0.0, 0.0, RAD_S_TO_RPM, 0.0], "current": [1.0, 0.0, 0.0, 0.0]}
    C = np.array([rows[o] for o in chosen])
    D = np.zeros((len(chosen), 1))
    return A, B, C, D


def _friction_slope(omega: float, p: DCMotorParams) -> float:
    step = 1e-6 * max(1.0, abs(omega))
    return (friction_torque(omega + step, p) - friction_torque(omega - step, p)) / (
        2 * step
    )


def dc_motor_observer(
    operating_point: float = 6.0,
    *,
    params: DCMotorParams | None = None,
    poles: object = (-1400.0, -40.0, -50.0 + 190.0j, -50.0 - 190.0j),
    ts: float = 0.005,
    outputs: Sequence[str] = ("speed",),
    x0: object = None,
) -> LuenbergerObserver:
    """Return a Luenberger observer for the DC motor at an operating voltage.

    Parameters
    ----------
    operating_point : float
        Armature voltage [V] of the linearisation (6 V in thesis 5.1).
    params : DCMotorParams, optional
        Plant parameters.
    poles : array-like of 4 complex
        Continuous-time observer poles [1/s]. The default keeps the electrical
        pole (≈ -1394/s), makes the mechanical pole (≈ -24/s) faster and damps the
        30 Hz shaft mode (≈ -31 ± 186j /s) more (docs/plants.md).
    ts : float
        Sample time [s].
    outputs : sequence of {"speed", "current"}
        Measured outputs the observer uses.
    x0 : array-like, "steady" or None
        Initial estimate, see :class:`LuenbergerObserver`.

    Returns
    -------
    LuenbergerObserver
        With ``u_offset`` / ``y_offset`` at the operating point, so it takes the raw
        commanded voltage and the measured signals in rpm / A.
    """
    p = DCMotorParams() if params is None else params
    A, B, C, D = dc_motor_state_space(p, operating_point, outputs=outputs)
    state = DCMotor(p).steady_state(float(operating_point))
    values = {"speed": state[2] * RAD_S_TO_RPM, "current": state[0]}
    return LuenbergerObserver(
        A,
        B,
        C,
        D,
        ts=ts,
        poles=poles,
        u_offset=[float(operating_point)],
        y_offset=[values[o] for o in outputs],
        x0=x0,
    )


# ---------------------------------------------------------------------------- bands
def fixed_band(residuals: object, *, margin: float = 1.2) -> tuple[float, float]:
    """Return a fixed residual band ``(lower, upper)`` from fault-free residuals.

    As in thesis 5.1.1 (and 5.1: "thresholds ... set by considering the maximum
    values reached by the residuals over a range of tests"): the largest and
    smallest residual over all fault-free runs, each pushed away from zero by
    ``margin``: ``upper = max + (margin - 1) |max|``, ``lower = min - (margin - 1)
    |min|``. When the residual straddles zero this is ``(margin * min, margin *
    max)``.

    Parameters
    ----------
    residuals : array-like of shape (n_samples,) or sequence of such arrays
        Residuals of one or several fault-free runs.
    margin : float
        Factor ``>= 1``.

    Returns
    -------
    (float, float)

    Raises
    ------
    DataError
        For empty or non-finite residuals or ``margin < 1``.

    References
    ----------
    Thesis 5.1.1 (band of +0.06 / -0.15 on the measured system).
    """
    if not (isinstance(margin, int | float) and math.isfinite(margin) and margin >= 1):
        raise DataError(f"margin must be a finite factor >= 1; got {margin!r}.")
    if isinstance(residuals, np.ndarray | pd.Series) or (
        isinstance(residuals, Sequence) and residuals and np.ndim(residuals[0]) == 0  # type: ignore[index]
    ):
        runs = [residuals]
    else:
        runs = list(residuals)  # type: ignore[call-overload]
    if not runs:
        raise DataError("fixed_band needs at least one fault-free residual record.")
    values = np.concatenate(
        [
            check_statistic(np.asarray(r, dtype=np.float64).ravel(), name="residual")
            for r in runs
        ]
    )
    if values.size == 0:
        raise DataError("fixed_band needs at least one residual sample.")
    high, low = float(values.max()), float(values.min())
    return low - (margin - 1) * abs(low), high + (margin - 1) * abs(high)


@dataclass(frozen=True, slots=True)
class AdaptiveBand:
    """A time-varying residual band (see :func:`adaptive_band`).

    Attributes
    ----------
    lower, upper : ndarray of shape (n_samples,)
        The band at each sample.
    warmup : ndarray of bool
        Samples before a full window: there the band is the fallback band, or
        ``(-inf, inf)`` (never alarms) when no fallback was given.
    """

    lower: np.ndarray
    upper: np.ndarray
    warmup: np.ndarray


def adaptive_band(
    residual: object,
    *,
    window: int,
    z: float = 3.0,
    fallback: tuple[float, float] | None = None,
    protect: bool = False,
) -> AdaptiveBand:
    """Return a causal moving-window band ``mean ± z std`` of a residual.

    At sample ``k`` the band uses the ``window`` samples before ``k`` (not ``k``
    itself), so a fault cannot widen the band that tests it.

    Parameters
    ----------
    residual : array-like of shape (n_samples,)
        The residual.
    window : int
        Window length in samples (``>= 2``).
    z : float
        Width in standard deviations (sample std, ``ddof=1``).
    fallback : (float, float), optional
        Band used during warm-up (the first ``window`` samples), e.g. from
        :func:`fixed_band`. Without it the warm-up band is unbounded.
    protect : bool
        If True, samples outside the band are left out of later windows (the
        window holds the last ``window`` in-band samples), so a lasting fault is
        not absorbed into the band. Default False: a plain moving window.

    Returns
    -------
    AdaptiveBand

    Raises
    ------
    DataError
        For a non-finite residual, ``window < 2`` or ``z <= 0``.

    Notes
    -----
    The thesis' adaptive thresholds (3.21) apply the same moving-window idea to
    T²; this is its counterpart for an observer residual.
    """
    r = check_statistic(np.asarray(residual, dtype=np.float64).ravel(), name="residual")
    if (
        isinstance(window, bool)
        or not isinstance(window, int | np.integer)
        or window < 2
    ):
        raise DataError(f"window must be an integer >= 2 samples; got {window!r}.")
    if not (isinstance(z, int | float) and math.isfinite(z) and z > 0):
        raise DataError(f"z must be a finite number > 0; got {z!r}.")
    if fallback is None:
        base_low, base_high = -math.inf, math.inf
    else:
        base_low, base_high = (float(v) for v in fallback)
        if not base_low < base_high:
            raise DataError(
                f"fallback must be (lower, upper) with lower < upper; got {fallback}."
            )
    n = r.shape[0]
    window = int(window)
    lower = np.full(n, base_low)
    upper = np.full(n, base_high)
    warmup = np.ones(n, dtype=bool)
    if not protect:
        if n > window:
            views = np.lib.stride_tricks.sliding_window_view(r[:-1], window)
            mean = views.mean(axis=1)
            std = views.std(axis=1, ddof=1)
            lower[window:] = mean - z * std
            upper[window:] = mean + z * std
            warmup[window:] = False
        return AdaptiveBand(lower, upper, warmup)
    kept: deque[float] = deque(maxlen=window)
    for k in range(n):
        if len(kept) == window:
            values = np.fromiter(kept, dtype=np.float64, count=window)
            mean = float(values.mean())
            spread = z * float(values.std(ddof=1))
            lower[k], upper[k] = mean - spread, mean + spread
            warmup[k] = False
        if lower[k] <= r[k] <= upper[k]:
            kept.append(float(r[k]))
    return AdaptiveBand(lower, upper, warmup)


def residual_alarms(
    residual: object, band: tuple[object, object] | AdaptiveBand
) -> np.ndarray:
    """Return the alarm signal: 1 where the residual leaves the band, else 0.

    Parameters
    ----------
    residual : array-like of shape (n_samples,)
        The residual.
    band : (lower, upper) or AdaptiveBand
        Bounds: scalars (a fixed band) or arrays of shape (n_samples,).

    Returns
    -------
    ndarray of shape (n_samples,), dtype int8
        ``1`` where ``r < lower`` or ``r > upper``.

    Raises
    ------
    DataError
        For non-finite residuals or bounds of the wrong length.
    """
    r = check_statistic(np.asarray(residual, dtype=np.float64).ravel(), name="residual")
    if isinstance(band, AdaptiveBand):
        low, high = band.lower, band.upper
    else:
        try:
            low, high = band  # type: ignore[misc]
        except (TypeError, ValueError):
            raise TypeError("band must be (lower, upper) or an AdaptiveBand.") from None
    bounds = []
    for name, value in (("lower", low), ("upper", high)):
        array = np.asarray(value, dtype=np.float64)
        if array.ndim == 0:
            array = np.full(r.shape, float(array))
        if array.shape != r.shape:
            raise DataError(
                f"the {name} bound has shape {array.shape}; expected a scalar or "
                f"{r.shape} (one bound per residual sample)."
            )
        if np.isnan(array).any():
            raise DataError(f"the {name} bound contains NaN.")
        bounds.append(array)
    return ((r < bounds[0]) | (r > bounds[1])).astype(np.int8)
