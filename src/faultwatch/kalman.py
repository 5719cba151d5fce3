"""Identified low-order models and a Kalman filter: innovations as residuals.

:class:`KalmanMonitor` (``faultwatch fit --method kalman``) learns, from
fault-free runs, one output-error model per measured output, driven by the
commanded plant inputs, and runs a time-varying Kalman filter on it. Its whitened
innovations go into a MEWMA; the limit and the release level of the alarm come
from cross-validated training statistics.

1. **Identification (output-error, per output).** Each output is modelled as

   ``y(k) = c + d'φ(u(k-1)) + Σ_l f_l' z(u(k-l)) + Σ_i s_i(k)`` with
   ``s_i(k+1) = p_i s_i(k) + (1 - p_i) b_i'φ(u(k))``

   a Hammerstein model: ``φ`` holds each autoscaled plant input ``z`` and hinges
   ``max(z - κ, 0)`` (dead bands, saturations, a curved steady-state map), the
   linear part has ``n_f`` real poles ``p_i = exp(-1/τ_i)`` and an FIR part of up to
   32 lags (fast decaying dynamics such as a shaft mode, without filter states).
   For given poles the model is linear in ``(c, d, f, b)``, so the simulation
   (output-error) fit is a least-squares problem. The poles (greedily, one at a
   time, from a geometric grid of time constants), their number, the hinge set and
   the FIR length are chosen by cross-validation of the simulation error over
   contiguous blocks of the runs. Gram matrices of every candidate column are
   formed once, so each candidate costs a small solve per fold. Where it measures
   better, an output gets the physics-shaped model
   ``y(k+1) = y(k) + a ŷ_l(k) + b sqrt(y(k)) + c`` instead (a level fed by another
   output's prediction and drained through a valve), run as an extended Kalman
   filter; in closed loop, while its driver's channel is in doubt, two filters run
   (driver reading right: an actuator fault the controller compensates; driver
   reading wrong: a sensor fault) and the one the output agrees with is used. See
   docs/detector.md for these and the re-anchoring rules (``step_hold``: a
   constant offset of the locked-out innovation, a sensor step, is not re-anchored).
2. **Set-points are not plant inputs.** A command that an output tracks (a
   set-point given with ``--commands setpoint,u_cmd``) is recognised (the output
   stays within 2 % of its range of it on the median sample, and it is piecewise
   constant) and not used to predict the plant: in closed loop the output follows
   the set-point even when the sensor is faulty, so a model on the set-point would
   hide sensor faults. The controller output, computed from the faulty reading,
   carries the fault's effect; the plant model from it reveals it.
3. **Kalman filter.** Each output's model is a small state-space system (one state
   per pole). The filter starts from the steady state of the first command with a
   covariance as large as the output's range, so a record that starts mid-operation
   (a warm start, any level) or from rest is located from the data within a few of
   the model's time constants. Process noise is set per output by a rule: the
   steady-state filter keeps ``retention`` (80 %) of a persistent bias in the
   innovation, i.e. the measurements correct the model only as much as a fault can
   afford. The update is skipped for an innovation beyond ``protect`` standard
   deviations (its covariance then grows), so a fault does not pull the state, and
   for an identified output also while the EWMA of its whitened innovations is
   beyond ``smooth_protect`` times its white-noise spread (a moderate persistent
   fault, under ``protect`` per sample, is not absorbed either).
4. **Statistic.** The innovations divided by their predicted standard deviation
   and by the normal spread of their operating region (quantile bins of the plant
   input; the spread from the cross-validated training innovations, at least 1)
   go into a MEWMA (``ewma`` = λ); ``T² = z' Σ_z⁻¹ z`` with ``Σ_z`` the covariance
   of ``z`` on the cross-validated training innovations.
5. **Limits and alarm.** Each training fold is filtered by the model fitted
   without it, started cold, as a new record. The limit is the ``quantile`` of
   these cross-validated T² values where the held-out model interpolates (every
   output inside the range of the other folds' data: a start-up held out is an
   extrapolation the full model does not make; so are the model's settling time
   and the MEWMA's memory after it), times a margin raised until the
   alarm logic alarms on at most ``target_alarm_rate`` of them; the release level
   is their ``release_quantile``. An alarm starts after ``on_delay + 1`` samples
   above the limit and ends after ``off_delay + 1`` samples below the release
   level (one fault, one alarm; normal operation ends it).

Why no identification package: ``nfoursid`` (N4SID) needed 20 s for a 24 000-sample
motor run, fits one linear model to one record (no offsets, dead bands or several
runs) and returned a spurious slow pole (0.986 against the physical 0.89);
python-control has Kalman gains but no identification; the equation-error (NARX)
fits of ``sysidentpy`` are biased on oversampled, noisy data (a tank level moves
1e-4 cm per sample under 0.03 cm of noise). The separable least squares here is
exact for output error, handles several runs and takes seconds for a million rows.

The per-sample recursions (the filters, the closed-loop test, the row sums that
must not depend on the chunking) are compiled kernels (:mod:`faultwatch._kernels`).

Every step of :meth:`KalmanMonitor.evaluate` is causal and carries its state
(:class:`KalmanState`, JSON-able), so chunked scoring equals batch scoring.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import pandas as pd
from scipy.linalg import solve_discrete_are
from scipy.signal import lfilter

from ._base import Detector, Result, as_runs, register_detector
from ._kernels import kernel
from ._validation import check_array, frame_to_array
from .alarms import _run_lengths
from .exceptions import DataError
from .sequential import HysteresisState, cusum, hysteresis, mewma, quadratic_form

__all__ = ["KalmanMonitor", "KalmanState"]


# ---------------------------------------------------------------------------
# state
# ---------------------------------------------------------------------------


@dataclass
class KalmanState:
    """What a stream carries between chunks (JSON-able through :meth:`to_dict`).

    Attributes
    ----------
    x : list of list of float
        Predicted model states of each output (one per pole).
    P : list of list of list of float
        Their covariance.
    phi_last : list of float
        Input basis of the previous command (the model's one-sample delay).
    z : list of float
        MEWMA state.
    alarm : HysteresisState
    n_seen : int
    """

    x: list[list[float]]
    P: list[list[list[float]]]
    phi_last: list[float]
    z: list[float]
    alarm: HysteresisState = field(default_factory=HysteresisState)
    n_seen: int = 0
    aux: list[list[float]] = field(default_factory=list)
    loop: list[float] = field(default_factory=list)
    z_hist: list[list[float]] = field(default_factory=list)
    last: list[float] = field(default_factory=list)
    cusum: list[list[float]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {
            "x": [list(map(float, v)) for v in self.x],
            "P": [[list(map(float, row)) for row in m] for m in self.P],
            "phi_last": list(map(float, self.phi_last)),
            "z": list(map(float, self.z)),
            "alarm": self.alarm.to_dict(),
            "n_seen": int(self.n_seen),
            "aux": [list(map(float, a)) for a in self.aux],
            "loop": list(map(float, self.loop)),
            "z_hist": [list(map(float, r)) for r in self.z_hist],
            "last": [None if math.isnan(v) else float(v) for v in self.last],
            "cusum": [list(map(float, row)) for row in self.cusum],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> KalmanState:
        """Inverse of :meth:`to_dict`."""
        try:
            return cls(
                x=[list(map(float, v)) for v in data["x"]],
                P=[[list(map(float, row)) for row in m] for m in data["P"]],
                phi_last=list(map(float, data["phi_last"])),
                z=list(map(float, data["z"])),
                alarm=HysteresisState.from_dict(data["alarm"]),
                n_seen=int(data["n_seen"]),
                aux=[list(map(float, a)) for a in data["aux"]],
                loop=list(map(float, data["loop"])),
                z_hist=[list(map(float, r)) for r in data["z_hist"]],
                last=[
                    math.nan if v is None else float(v) for v in data.get("last", [])
                ],
                cusum=[list(map(float, row)) for row in data.get("cusum", [])],
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"Corrupt KalmanMonitor state: {exc!r}.") from None

    def copy(self) -> KalmanState:
        return KalmanState.from_dict(self.to_dict())


# ---------------------------------------------------------------------------
# the per-output model
# ---------------------------------------------------------------------------


@dataclass
class _OutputModel:
    taus: np.ndarray  # (nf,) time constants [samples]
    basis: np.ndarray  # (M,) bool: which basis columns the model uses
    b: np.ndarray  # (nf, M) input weights of each pole (zeros where unused)
    d: np.ndarray  # (M,) weights of phi(u(k-1))
    c: float
    noise: float  # measurement noise std (R = noise**2)
    q: np.ndarray  # (nf,) process-noise variances (physics: (1,))
    p0: float  # initial state variance
    kind: str = "hammerstein"  # or "physics"
    driver: int = -1  # physics: the output whose prediction drives this one
    theta: np.ndarray = field(default_factory=lambda: np.zeros(3))  # physics (a, b, c)
    floor: float = 0.0  # physics: smallest state for the linearisation
    rho_tau: float = 1.0  # physics: low-pass time constant of the equilibrium check
    rho_scale: float = np.inf  # physics: normal spread of the equilibrium residual
    eq: np.ndarray = field(default_factory=lambda: np.zeros(0))  # sqrt(y) = eq0 q + eq1
    fir: np.ndarray = field(
        default_factory=lambda: np.zeros((0, 0))
    )  # (lags 2.., inputs)

    @property
    def poles(self) -> np.ndarray:
        return np.exp(-1.0 / self.taus)

    def to_dict(self) -> dict[str, Any]:
        return {
            "taus": self.taus.tolist(),
            "basis": self.basis.astype(int).tolist(),
            "b": self.b.tolist(),
            "d": self.d.tolist(),
            "c": float(self.c),
            "noise": float(self.noise),
            "q": self.q.tolist(),
            "p0": float(self.p0),
            "kind": self.kind,
            "driver": int(self.driver),
            "theta": self.theta.tolist(),
            "floor": float(self.floor),
            "rho_tau": float(self.rho_tau),
            "eq": self.eq.tolist(),
            "fir": self.fir.tolist(),
            "fir_inputs": int(self.fir.shape[1]),
            "rho_scale": float(self.rho_scale) if np.isfinite(self.rho_scale) else None,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> _OutputModel:
        nf = len(data["taus"])
        m = len(data["d"])
        return cls(
            taus=np.asarray(data["taus"], dtype=np.float64).reshape(nf),
            basis=np.asarray(data["basis"], dtype=bool).reshape(m),
            b=np.asarray(data["b"], dtype=np.float64).reshape(nf, m),
            d=np.asarray(data["d"], dtype=np.float64).reshape(m),
            c=float(data["c"]),
            noise=float(data["noise"]),
            q=np.asarray(data["q"], dtype=np.float64).reshape(-1),
            p0=float(data["p0"]),
            kind=str(data["kind"]),
            driver=int(data["driver"]),
            theta=np.asarray(data["theta"], dtype=np.float64).reshape(3),
            floor=float(data["floor"]),
            rho_tau=float(data["rho_tau"]),
            eq=np.asarray(data["eq"], dtype=np.float64).reshape(-1),
            fir=(
                np.asarray(data["fir"], dtype=np.float64).reshape(
                    -1, int(data["fir_inputs"])
                )
                if int(data["fir_inputs"])
                else np.zeros((0, 0))
            ),
            rho_scale=(
                np.inf if data["rho_scale"] is None else float(data["rho_scale"])
            ),
        )


@kernel
def _rowdot_kernel(X: np.ndarray, columns: np.ndarray, w: np.ndarray, out: np.ndarray):
    """``out[k] = Σ_i X[k, i] w[i]`` over ``columns``, summed in that order."""
    for k in range(X.shape[0]):
        acc = 0.0
        for i in columns:
            acc += X[k, i] * w[i]
        out[k] = acc


def _rowdot(X: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``X @ w`` for each row, summed over the non-zero weights in a fixed order, so
    a row's value does not depend on how many rows are computed together (chunked ==
    batch; a BLAS product may block differently)."""
    out = np.empty(X.shape[0])
    _rowdot_kernel(
        np.ascontiguousarray(X, dtype=np.float64),
        np.flatnonzero(w).astype(np.int64),
        np.ascontiguousarray(w, dtype=np.float64),
        out,
    )
    return out


@kernel
def _fir_kernel(full: np.ndarray, fir: np.ndarray, n_lags: int, out: np.ndarray):
    """``out[k] = Σ_l Σ_i fir[l - 2, i] full[L - l + k, i]`` over lags ``l = 2..L``
    (``L = n_lags``) whose weights are not all zero; each lag's sum first, then
    added in lag order."""
    n = out.shape[0]
    m = full.shape[1]
    for k in range(n):
        out[k] = 0.0
    for lag in range(2, n_lags + 1):
        used = False
        for i in range(m):
            if fir[lag - 2, i] != 0.0:
                used = True
        if not used:
            continue
        for k in range(n):
            acc = 0.0
            row = n_lags - lag + k
            for i in range(m):
                if fir[lag - 2, i] != 0.0:
                    acc += full[row, i] * fir[lag - 2, i]
            out[k] += acc


@kernel
def _loop_kernel(
    v: np.ndarray,
    y: np.ndarray,
    lam: float,
    prev: np.ndarray,
    sums: np.ndarray,
    closed: np.ndarray,
) -> None:
    """Running correlation of the sample-to-sample changes of a plant input ``v``
    and of each output (see :meth:`KalmanMonitor._closed_loop`): ``sums`` = the
    exponentially weighted means of ``du dy_j``, ``du²`` and ``dy_j²``, updated on
    the samples where ``v`` moves; ``closed[k]`` if some correlation is below -0.5.
    ``prev`` (1 + p) = the previous input and outputs; both arrays are
    overwritten with their values after the last sample."""
    n, p = y.shape
    keep = 1.0 - lam
    dy = np.empty(p)
    for k in range(n):
        du = v[k] - prev[0]
        prev[0] = v[k]
        for j in range(p):
            dy[j] = y[k, j] - prev[1 + j]
            prev[1 + j] = y[k, j]
        if du != 0.0:
            for j in range(p):
                sums[j] = lam * (du * dy[j]) + keep * sums[j]
            sums[p] = lam * (du * du) + keep * sums[p]
            for j in range(p):
                sums[p + 1 + j] = lam * (dy[j] * dy[j]) + keep * sums[p + 1 + j]
        flag = False
        for j in range(p):
            prod = sums[p] * sums[p + 1 + j]
            if sums[j] / math.sqrt(prod if prod > 1e-300 else 1e-300) < -0.5:
                flag = True
        closed[k] = flag


def _lowpass_regressor(phi: np.ndarray, pole: float, start: np.ndarray) -> np.ndarray:
    """x(k) with x(0) = start and x(k+1) = p x(k) + (1 - p) phi(k), for each column."""
    w, _ = lfilter([1.0 - pole], [1.0, -pole], phi, axis=0, zi=(pole * start)[None, :])
    return np.vstack([start[None, :], w[:-1]])


@kernel
def _kalman_kernel(
    y: np.ndarray,
    base: np.ndarray,
    drive: np.ndarray,
    poles: np.ndarray,
    q: np.ndarray,
    r: float,
    level: np.ndarray,
    x: np.ndarray,
    P: np.ndarray,
    eps: np.ndarray,
    innov: np.ndarray,
    smooth: np.ndarray,
    lam: float,
    gate: float,
) -> None:
    """Time-varying Kalman filter of one output's model, per sample (compiled).

    The model: states ``x_i(k+1) = p_i x_i(k) + drive_i(k)``, measurement
    ``y(k) = base(k) + Σ x_i(k) + noise`` (variance ``r``), process noise ``q_i``
    on each state. The measurement update is done only where the whitened
    innovation is within ``±level[k]`` (a level below 0 predicts only) and its
    EWMA ``smooth[0]`` (weight ``lam``, updated on every measured sample first)
    within ``±gate``; ``smooth`` carries the EWMA across chunks. ``x``
    (nf,) and ``P`` (nf, nf) hold the predicted state before the first sample
    and are overwritten with it after the last; ``eps`` and ``innov`` are filled.
    """
    n = y.shape[0]
    nf = poles.shape[0]
    c = np.empty(nf)
    for k in range(n):
        e = y[k] - base[k]
        for i in range(nf):
            e -= x[i]
        S = 0.0
        for i in range(nf):
            acc = P[i, 0] if nf else 0.0
            for j in range(1, nf):
                acc += P[i, j]
            c[i] = acc
            S += acc
        S += r
        w = e / math.sqrt(S)
        innov[k] = e
        eps[k] = w
        if level[k] >= 0.0:
            smooth[0] += lam * (w - smooth[0])
        if -level[k] <= w <= level[k] and -gate <= smooth[0] <= gate:
            for i in range(nf):
                x[i] += c[i] / S * e
            for i in range(nf):  # symmetric: the upper triangle, mirrored
                for j in range(i, nf):
                    P[i, j] -= c[i] / S * c[j]
                    P[j, i] = P[i, j]
        for i in range(nf):
            x[i] = poles[i] * x[i] + drive[k, i]
        for i in range(nf):
            for j in range(nf):
                P[i, j] = poles[i] * poles[j] * P[i, j]
            P[i, i] += q[i]


def _kalman_loop(
    y: np.ndarray,
    base: np.ndarray,
    drive: np.ndarray,
    poles: list[float],
    q: list[float],
    r: float,
    protect: float,
    x: list[float],
    P: list[list[float]],
    skip: np.ndarray | None = None,
    smooth: float = 0.0,
    lam: float = 0.2,
    gate: float = math.inf,
) -> tuple[np.ndarray, np.ndarray, list[float], list[list[float]], float]:
    """Time-varying Kalman filter of one output's model (see :func:`_kalman_kernel`).

    ``y`` (n,) measurements, ``base`` (n,) known part of the prediction, ``drive``
    (n, nf) input to each state at each sample, ``skip`` (n,) samples whose
    measurement is missing (predict only), ``smooth`` the EWMA of the whitened
    innovations so far (weight ``lam``; no update while it is beyond
    ``±gate``). Returns the whitened innovations, the innovations, the final
    predicted state and covariance, and the EWMA.
    """
    n = y.size
    nf = len(poles)
    # per-sample protection level; a missing measurement (skip) gets -1, which no
    # innovation passes: predict only
    level = np.full(n, float(protect))
    if skip is not None:
        level[np.asarray(skip, dtype=bool)] = -1.0
    xa = np.array(x, dtype=np.float64).reshape(nf)
    Pa = np.array(P, dtype=np.float64).reshape(nf, nf)
    eps = np.empty(n)
    innov = np.empty(n)
    g = np.array([float(smooth)])
    _kalman_kernel(
        np.ascontiguousarray(y, dtype=np.float64),
        np.ascontiguousarray(base, dtype=np.float64),
        np.ascontiguousarray(np.reshape(drive, (n, nf)), dtype=np.float64),
        np.asarray(poles, dtype=np.float64).reshape(nf),
        np.asarray(q, dtype=np.float64).reshape(nf),
        float(r),
        level,
        xa,
        Pa,
        eps,
        innov,
        g,
        float(lam),
        float(gate),
    )
    return eps, innov, xa.tolist(), Pa.tolist(), float(g[0])


@kernel
def _ekf_kernel(
    y: np.ndarray,
    v: np.ndarray,
    alt: np.ndarray,
    a: float,
    b: float,
    c: float,
    floor: float,
    q: float,
    r: float,
    protect: float,
    anchor: np.ndarray,
    skip: np.ndarray,
    split: np.ndarray,
    need: int,
    forget: float,
    pole: float,
    moved: float,
    state: np.ndarray,
    eps: np.ndarray,
    innov: np.ndarray,
) -> None:
    """Extended Kalman filter of a physics-shaped output, per sample (compiled),
    with a second hypothesis about its driver where ``split`` is True.

    ``state`` = (x, P, count, x', P', count', score, score', split, locked,
    low-pass, reference, locked', low-pass', reference') before the first
    sample, overwritten after the last (see :func:`_ekf_loop`)."""
    n = y.shape[0]
    xs = np.empty(2)
    Ps = np.empty(2)
    counts = np.zeros(2, dtype=np.int64)
    locks = np.zeros(2, dtype=np.int64)
    lows = np.empty(2)
    refs = np.empty(2)
    scores = np.empty(2)
    ws = np.empty(2)
    es = np.empty(2)
    xs[0], Ps[0], counts[0] = state[0], state[1], int(state[2])
    xs[1], Ps[1], counts[1] = state[3], state[4], int(state[5])
    scores[0], scores[1] = state[6], state[7]
    active = state[8] > 0.5
    locks[0], lows[0], refs[0] = int(state[9]), state[10], state[11]
    locks[1], lows[1], refs[1] = int(state[12]), state[13], state[14]
    for k in range(n):
        if split[k] and not active:  # the second hypothesis starts from the first
            xs[1], Ps[1], counts[1] = xs[0], Ps[0], counts[0]
            locks[1], lows[1], refs[1] = locks[0], lows[0], refs[0]
            scores[0] = 0.0
            scores[1] = 0.0
            active = True
        elif active and not split[k]:  # the better hypothesis continues alone
            if scores[1] < scores[0]:
                xs[0], Ps[0], counts[0] = xs[1], Ps[1], counts[1]
                locks[0], lows[0], refs[0] = locks[1], lows[1], refs[1]
            active = False
        hypotheses = 2 if active else 1
        for h in range(hypotheses):
            x = xs[h]
            P = Ps[h]
            count = counts[h]
            e = y[k] - x
            S = P + r
            w = e / math.sqrt(S)
            es[h] = e
            ws[h] = w
            if skip[k]:
                pass
            else:
                scores[h] += forget * (w * w - scores[h])
                if -protect <= w <= protect:
                    g = P / S
                    x += g * e
                    P -= g * P
                    count = 0
                    locks[h] = 0
                else:
                    locks[h] += 1  # the lockout's innovation, low-passed from
                    if locks[h] == 1:  # its first value
                        lows[h] = e
                    else:
                        lows[h] += (1.0 - pole) * (e - lows[h])
                    if locks[h] == need:  # the offset the lockout settled at
                        refs[h] = lows[h]
                    # a constant offset since then is a step of the sensor,
                    # which no plant behaviour explains: not re-anchored
                    evolved = moved < 0.0 or (
                        locks[h] > need and abs(lows[h] - refs[h]) > moved
                    )
                    if anchor[k] and evolved:
                        count += 1
                        if count >= need:
                            x = y[k]
                            P = r
                            count = 0
                            locks[h] = 0
                    else:
                        count = 0
            drive = v[k] if h == 0 else alt[k]
            root = math.sqrt(x if x > floor else floor)
            F = 1.0 + 0.5 * b / root
            x = x + a * drive + b * (math.sqrt(x) if x > 0.0 else 0.0) + c
            P = F * F * P + q
            xs[h] = x
            Ps[h] = P
            counts[h] = count
        chosen = 1 if active and scores[1] < scores[0] else 0
        eps[k] = ws[chosen]
        innov[k] = es[chosen]
    state[0], state[1], state[2] = xs[0], Ps[0], counts[0]
    state[3], state[4], state[5] = xs[1], Ps[1], counts[1]
    state[6], state[7] = scores[0], scores[1]
    state[8] = 1.0 if active else 0.0
    state[9], state[10], state[11] = locks[0], lows[0], refs[0]
    state[12], state[13], state[14] = locks[1], lows[1], refs[1]


def _ekf_loop(
    y: np.ndarray,
    v: np.ndarray,
    theta: tuple[float, float, float],
    floor: float,
    q: float,
    r: float,
    protect: float,
    x: float,
    P: float,
    anchor: np.ndarray | None = None,
    need: int = 1,
    count: int = 0,
    skip: np.ndarray | None = None,
    split: np.ndarray | None = None,
    alt: np.ndarray | None = None,
    doubt: Sequence[float] = (),
    pole: float = 0.0,
    moved: float = -1.0,
) -> tuple[np.ndarray, np.ndarray, float, float, int, list[float]]:
    """Extended Kalman filter of a physics-shaped output (see :func:`_ekf_kernel`).

    State equation ``x(k+1) = x(k) + a v(k) + b sqrt(max(x(k), 0)) + c`` (an outflow
    through a valve, ``b < 0``); measurement ``y = x + noise``. The slope of the
    square root is taken at ``max(x, floor)``. When the innovation has been beyond
    ``protect`` (update skipped) with ``anchor`` True for ``need`` samples in a row
    (the plant found consistent again by a memoryless check), the state is
    re-anchored at the measurement. ``count`` carries that run length. A sample in
    ``skip`` (missing measurement) is predicted only and leaves ``count`` as it is.

    Two hypotheses about the driver where ``split`` is True: the filter above,
    driven by ``v``, and a copy of it (started from its state when a split
    begins) driven by ``alt``. Each keeps a running mean of its squared
    whitened innovations (forgetting ``1 / need`` per sample); the one with the
    smaller mean gives the output, and when the split ends it continues alone.
    ``doubt`` carries the copy's state and the two means across chunks
    (``[x', P', count', score, score', split]``; empty: no split yet), then
    each hypothesis' lockout (``[locked, low-pass, reference]`` twice; absent:
    none yet).

    With ``moved >= 0``, re-anchoring also needs the locked-out innovation to
    have changed: each hypothesis low-passes its innovation during a lockout
    (``pole``, from its first value), takes the value after ``need`` samples as
    the lockout's reference, and counts a consistent sample toward re-anchoring
    only while the low-pass is more than ``moved`` away from it. A sensor step
    (a bias) keeps the innovation at the step, whatever the plant does, while a
    filter that drifted from the plant during a fault sees its innovation
    evolve.
    """
    a, b, c = (float(t) for t in theta)
    n = y.size
    eps = np.empty(n)
    innov = np.empty(n)
    second = (
        list(doubt[:6]) if len(doubt) >= 6 else [float(x), float(P), 0.0, 0.0, 0.0, 0.0]
    )
    lock = list(doubt[6:12]) if len(doubt) >= 12 else [0.0] * 6
    state = np.array(
        [float(x), float(P), float(count), *map(float, second), *map(float, lock)]
    )
    none = np.zeros(n, dtype=np.bool_)
    _ekf_kernel(
        np.ascontiguousarray(y, dtype=np.float64),
        np.ascontiguousarray(v, dtype=np.float64),
        np.ascontiguousarray(v if alt is None else alt, dtype=np.float64),
        a,
        b,
        c,
        float(floor),
        float(q),
        float(r),
        float(protect),
        none if anchor is None else np.ascontiguousarray(anchor, dtype=np.bool_),
        none if skip is None else np.ascontiguousarray(skip, dtype=np.bool_),
        none if split is None else np.ascontiguousarray(split, dtype=np.bool_),
        int(need),
        1.0 / max(int(need), 1),
        float(pole),
        float(moved),
        state,
        eps,
        innov,
    )
    return (
        eps,
        innov,
        float(state[0]),
        float(state[1]),
        int(state[2]),
        [float(t) for t in state[3:]],
    )


def _simulate_physics(
    v: np.ndarray, theta, x0: float, low: float, high: float
) -> np.ndarray:
    """Open-loop simulation of a physics-shaped output, kept within [low, high]."""
    a, b, c = (float(t) for t in theta)
    out = np.empty(v.size)
    vl = v.tolist()
    x = float(x0)
    sqrt = math.sqrt
    for k in range(v.size):
        out[k] = x
        x = x + a * vl[k] + b * (sqrt(x) if x > 0.0 else 0.0) + c
        x = low if x < low else (high if x > high else x)
    return out


def _retention(poles: np.ndarray, q: np.ndarray, r: float) -> float:
    """Share of a persistent output bias the steady-state filter keeps in its
    innovation."""
    nf = poles.size
    A = np.diag(poles)
    C = np.ones((1, nf))
    P = solve_discrete_are(A.T, C.T, np.diag(q), np.array([[r]]))
    S = float((C @ P @ C.T)[0, 0]) + r
    kf = (P @ C.T).ravel() / S
    h1 = 1.0 + float(np.sum(poles * kf / (1.0 - poles)))
    return 1.0 / h1


def _process_noise(poles: np.ndarray, r: float, retention: float) -> np.ndarray:
    """Process-noise variances ``s (1 - p_i²) r`` with ``s`` set so that the
    steady-state filter keeps ``retention`` of a persistent bias (bisection)."""
    if poles.size == 0:
        return np.zeros(0)
    shape = (1.0 - poles**2) * r
    if retention >= 1.0:
        return np.zeros_like(shape)
    lo, hi = -12.0, 6.0
    if _retention(poles, shape * 10**lo, r) < retention:
        return shape * 10**lo
    if _retention(poles, shape * 10**hi, r) >= retention:
        return shape * 10**hi
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if _retention(poles, shape * 10**mid, r) >= retention:
            lo = mid
        else:
            hi = mid
    return shape * 10**lo


#: The auxiliary state of a physics output (``KalmanState.aux[j]``): the two
#: low-passes of the equilibrium check, the re-anchoring run, the second driver
#: hypothesis (x, P, run, the two mean squared innovations, split flag) and the
#: samples since the driver's channel was last locked out, then each
#: hypothesis' lockout (run, low-passed innovation, reference; ``step_hold``).
#: Shorter lists come from states saved before the later fields (their
#: defaults apply). An identified output's is one number, ``_SMOOTH``: the EWMA
#: of its whitened innovations (``smooth_protect``; empty in older states: 0).
_COUNT, _QUIET = 2, 9
_DOUBT = slice(3, 9)
_LOCK = slice(10, 16)
_SMOOTH = 0


def _finite_or_none(value: float) -> float | None:
    """JSON has no infinity: an unset level is stored as null."""
    return float(value) if math.isfinite(value) else None


def _aux(values: list[float], index: int, default: float) -> float:
    """One field of an output's auxiliary state, or its default."""
    return float(values[index]) if len(values) > index else float(default)


def _robust_noise(r: np.ndarray) -> float:
    """White-noise std from the first differences (insensitive to slow model error)."""
    diff = np.diff(r)
    if diff.size < 2:
        return float(np.std(r)) or 1e-12
    mad = float(np.median(np.abs(diff - np.median(diff))))
    sd = mad / 0.6744897501960817 / math.sqrt(2.0)
    if sd <= 0:
        sd = float(np.std(diff)) / math.sqrt(2.0)
    return max(sd, 1e-12)


# ---------------------------------------------------------------------------
# the detector
# ---------------------------------------------------------------------------


@register_detector
class KalmanMonitor(Detector):
    """Identified output-error models, a Kalman filter and a MEWMA of its innovations.

    Parameters
    ----------
    inputs : sequence of str
        The commanded columns (``--commands``): plant inputs such as ``u_cmd``, and
        set-points if given (recognised and not used to predict the plant).
    exclude : sequence of str
        Columns that are neither commands nor monitored outputs.
    max_poles : int, default 2
        Largest number of poles per output model (chosen by cross-validation).
    n_knots : int, default 7
        Hinge knots of the full input basis (quantiles of the training inputs);
        the cross-validation also tries 3 knots and none.
    ewma : float, default 0.2
        MEWMA weight λ.
    retention : float, default 0.8
        Share of a persistent bias the steady-state filter keeps in its innovation;
        sets the process noise of each output (1.0: no process noise).
    protect : float, default 4.0
        Skip the measurement update of an output whose whitened innovation is
        beyond this many standard deviations.
    smooth_protect : float or None, default 6.0
        Also skip it while the EWMA (weight ``ewma``) of an identified output's
        whitened innovations is beyond this many times its white-noise spread
        ``sqrt(λ / (2 - λ))``: a moderate persistent fault (below ``protect``
        per sample) is then not absorbed into the state, so it leaves no tail
        when it ends. None: per-sample protection only. (Not applied to a
        physics-shaped output, which has its own recovery logic.)
    step_hold : float or None, default 1.0
        A physics-shaped output locked out by its innovation is re-anchored at
        the measurement (once the memoryless equilibrium check has passed for
        three of its low-pass time constants) only if the locked-out innovation
        has also moved, since the lockout settled, by more than this many times
        the check's band. A sensor step (a bias) keeps the innovation at the
        step whatever the plant does, so it is not re-anchored: in closed loop
        the controller's transient can pass the memoryless check by coincidence,
        and a re-anchored filter would cut the alarm and unlearn the bias after
        the fault (a tail). A filter that drifted from the plant during a fault
        sees its innovation change and is re-anchored as before. None: the check
        alone.
    cusum_hold : bool, default True
        An alarm ends only once a two-sided CUSUM of each channel's whitened
        innovations (Page 1954; Basseville & Nikiforov 1993, §2.2) has also
        fallen below its hold level: a slow drift or a fault whose MEWMA
        statistic dips below the release level for a moment keeps one alarm,
        while the sum grows only as long as the shift exceeds the reference
        ``cusum_drift``. Reference, hold level (the ``release_quantile`` of the
        cross-validated training statistic) and cap (hold level plus the
        off-delay) are set by :meth:`_fit_cusum`. False: the MEWMA alone.
    cusum_drift : float or None, default None
        The CUSUM's reference in whitened standard deviations. None: for each
        channel the mean shift at which it alone holds the MEWMA statistic at its
        release level, ``sqrt(release / W_jj)``.
    clip : float, default 8.0
        Whitened innovations enter the MEWMA limited to this many standard
        deviations (times the channel's normal MEWMA spread relative to white
        noise, if larger), so that it forgets a large fault within a few samples
        while one channel alone can still exceed the limit.
    quantile : float, default 0.999
        Quantile of each fold's cross-validated T² that sets the limit.
    margin : float, default 1.0
        Smallest factor on the pooled cross-validated quantile; raised in steps of
        5 % until the alarm logic on the cross-validated training statistics alarms
        on at most ``target_alarm_rate`` of the samples.
    target_alarm_rate : float, default 0.001
    release_quantile : float, default 0.99
        Quantile of the cross-validated T² below which an alarm may end.
    on_delay : int, optional
        Extra samples above the limit before an alarm starts; default
        ``round(1/ewma)`` (the MEWMA's time constant).
    off_delay : int, optional
        Extra samples below the release level before an alarm ends; default
        ``round(2/ewma)``.
    region_bins : int or None, default 8
        Operating regions for the innovations' normal spread: quantile bins of the
        (first) plant input over the training samples. In each region the
        cross-validated training innovations' MEWMA spread relative to white noise
        (at least 1; a region holding under 1 % of the samples takes the
        channel's largest) divides the whitened innovations, so a region where
        the identified model is poorer (a pump's dead band, a saturation) is
        judged by its own normal spread and the limit need not be set by it.
        None: one region.
    n_folds : int, default 5
        Cross-validation folds: fold ``f`` holds the ``f``-th of ``n_folds``
        contiguous blocks of every run.
    envelope_margin : float or None, default 0.1
        A measured output further outside the range it had in training than this
        share of that range raises the alarm by itself (statistic ``envelope``,
        limit 1): the identified models extrapolate there, so their innovations
        cannot vouch for normal operation (a vessel overfilled while its level
        sensor read zero looks self-consistent once the sensor is back). None
        switches the check off.

    Attributes
    ----------
    inputs_ : list of str
        The command columns read.
    plant_inputs_ : list of str
        The commands that drive the models (set-points removed).
    references_ : list of str
        Commands recognised as set-points.
    outputs_ : list of str
    models_ : list of _OutputModel
    precision_ : ndarray
        Inverse covariance of the MEWMA vector.
    limit_, release_ : float
    cusum_reference_ : ndarray
        The CUSUM's reference per output (whitened standard deviations).
    cusum_level_, cusum_cap_ : float
        Its hold level and cap (infinite with ``cusum_hold`` False).
    cv_ : dict
        Cross-validation record (chosen time constants, knots, CV errors).
    """

    method: ClassVar[str] = "kalman"
    state_type: ClassVar[type] = KalmanState
    needs_commands: ClassVar[bool] = True
    supports_missing: ClassVar[bool] = True
    fitted_attribute: ClassVar[str] = "models_"

    def __init__(
        self,
        *,
        inputs: Sequence[str] = ("u_cmd",),
        exclude: Sequence[str] = ("time", "timestamp", "setpoint"),
        max_poles: int = 2,
        n_knots: int = 7,
        ewma: float = 0.2,
        retention: float = 0.8,
        protect: float = 4.0,
        smooth_protect: float | None = 6.0,
        step_hold: float | None = 1.0,
        cusum_hold: bool = True,
        cusum_drift: float | None = None,
        clip: float = 8.0,
        quantile: float = 0.999,
        margin: float = 1.0,
        target_alarm_rate: float = 0.001,
        release_quantile: float = 0.99,
        on_delay: int | None = None,
        off_delay: int | None = None,
        n_folds: int = 5,
        envelope_margin: float | None = 0.1,
        region_bins: int | None = 8,
    ) -> None:
        self.inputs = inputs
        self.exclude = exclude
        self.max_poles = max_poles
        self.n_knots = n_knots
        self.ewma = ewma
        self.retention = retention
        self.protect = protect
        self.smooth_protect = smooth_protect
        self.step_hold = step_hold
        self.cusum_hold = cusum_hold
        self.cusum_drift = cusum_drift
        self.clip = clip
        self.quantile = quantile
        self.margin = margin
        self.target_alarm_rate = target_alarm_rate
        self.release_quantile = release_quantile
        self.on_delay = on_delay
        self.off_delay = off_delay
        self.envelope_margin = envelope_margin
        self.n_folds = n_folds
        self.region_bins = region_bins

    # -- columns ----------------------------------------------------------------
    def _split_fit(self, frame: pd.DataFrame) -> tuple[list[str], list[str]]:
        """The commands present in a training run, and its outputs."""
        columns = [str(c) for c in frame.columns]
        inputs = [str(c) for c in self.inputs]
        excluded = set(map(str, self.exclude)) - set(inputs)
        outputs = [c for c in columns if c not in inputs and c not in excluded]
        if not outputs:
            raise DataError("No measured outputs left to monitor besides the commands.")
        return [c for c in inputs if c in columns], outputs

    def _arrays(
        self, X: object, *, allow_missing: bool = False
    ) -> tuple[np.ndarray, np.ndarray, pd.Index | None]:
        """Commands and outputs of a record in model column order (NaN cells kept
        when ``allow_missing``; inf and text are always refused)."""
        names = [*self.inputs_, *self.outputs_]

        def check(values: np.ndarray) -> np.ndarray:
            if not allow_missing:
                return check_array(values, name="X", feature_names=names)
            values = np.atleast_2d(np.asarray(values, dtype=np.float64))
            holes = np.isnan(values)
            check_array(np.where(holes, 0.0, values), name="X", feature_names=names)
            return values

        if isinstance(X, np.ndarray):
            array = np.atleast_2d(np.asarray(X, dtype=np.float64))
            if array.ndim != 2 or array.shape[1] != len(names):
                raise DataError(
                    f"X has shape {np.shape(X)}; expected (n, {len(names)}) "
                    f"columns {names}."
                )
            array = check(array)
            index = None
        elif isinstance(X, pd.DataFrame):
            columns = [str(c) for c in X.columns]
            if any(c not in columns for c in self.references_):
                X = X.assign(**{c: 0.0 for c in self.references_ if c not in columns})
                columns = [str(c) for c in X.columns]
            missing = [c for c in names if c not in columns]
            if missing:
                raise DataError(
                    f"The data lacks variable(s) {missing} of the model "
                    f"(expects {names})."
                )
            extra = [
                c for c in columns if c not in names and c not in set(self.exclude)
            ]
            if extra:
                raise DataError(
                    f"Column(s) {extra} are not in the model (expects {names}). Remove "
                    "them or pass --ignore-extra."
                )
            frame = X.copy()
            frame.columns = columns
            array = check(frame_to_array(frame[names]))
            index = X.index
        else:
            raise DataError(
                "KalmanMonitor needs a DataFrame with named columns or an "
                "array in the model's column order."
            )
        m = len(self.inputs_)
        return array[:, :m], array[:, m:], index

    @property
    def feature_names_in_(self) -> np.ndarray:
        """Variables the model reads: the commands, then the outputs."""
        self.check_fitted()
        return np.asarray([*self.inputs_, *self.outputs_], dtype=object)

    @property
    def optional_variables_(self) -> list[str]:
        """Variables a record may lack: the recognised set-points (never used to
        predict; ``evaluate`` fills them in when absent)."""
        self.check_fitted()
        return list(self.references_)

    def blame_names(self) -> list[str]:
        """Blame is per monitored output."""
        self.check_fitted()
        return list(self.outputs_)

    # -- basis ------------------------------------------------------------------
    def _phi(self, u: np.ndarray) -> np.ndarray:
        """Input basis: each autoscaled plant input and its hinges."""
        z = self._z(u)
        n, m = z.shape
        out = np.empty((n, m * (1 + self.knots_.shape[0])))
        out[:, :m] = z
        for k in range(self.knots_.shape[0]):
            np.maximum(z - self.knots_[k], 0.0, out=out[:, (k + 1) * m : (k + 2) * m])
        return out

    @staticmethod
    def _knots(z: np.ndarray, n_k: int) -> np.ndarray:
        """Hinge knots of each input: quantiles (2 % to 98 %) of the samples strictly
        inside its range, so that a command resting at a saturation limit does not
        put knots on the limit (where they represent nothing)."""
        if not n_k:
            return np.zeros((0, z.shape[1]))
        levels = np.linspace(0.02, 0.98, n_k)
        out = np.empty((n_k, z.shape[1]))
        for i in range(z.shape[1]):
            col = z[:, i]
            inner = col[(col > col.min()) & (col < col.max())]
            out[:, i] = np.quantile(inner if inner.size >= 10 * n_k else col, levels)
        return out

    #: longest FIR of the commands (samples): fast, decaying dynamics such as a
    #: lightly damped shaft mode, without filter states
    _FIR_MAX: ClassVar[int] = 32
    _FIR_CHOICES: ClassVar[tuple[int, ...]] = (1, 8, 32)

    def _z(self, u: np.ndarray) -> np.ndarray:
        return (u[:, self.plant_index_] - self.input_mean_) / self.input_scale_

    def _fir_regressors(self, z: np.ndarray, history: np.ndarray) -> np.ndarray:
        """Columns ``z(k - l)`` for lags l = 2..FIR_MAX (blocks of inputs), with the
        ``FIR_MAX`` rows before the record in ``history`` (oldest first)."""
        L = self._FIR_MAX
        full = np.vstack([history, z])
        n, m = z.shape
        out = np.empty((n, (L - 1) * m))
        for lag in range(2, L + 1):
            out[:, (lag - 2) * m : (lag - 1) * m] = full[L - lag : L - lag + n]
        return out

    def _fir_term(
        self, z: np.ndarray, history: np.ndarray, fir: np.ndarray
    ) -> np.ndarray:
        """``sum_l fir[l - 2] . z(k - l)`` without forming the lag matrix (one
        vector operation per lag, in a fixed order: exact under chunking)."""
        n = z.shape[0]
        out = np.zeros(n)
        if fir.size == 0:
            return out
        full = np.vstack([history, z])
        _fir_kernel(
            np.ascontiguousarray(full, dtype=np.float64),
            np.ascontiguousarray(fir, dtype=np.float64),
            self._FIR_MAX,
            out,
        )
        return out

    def _basis_sets(self) -> list[np.ndarray]:
        """Candidate column masks: no hinges, every other knot pair (3 of 7), all."""
        m = len(self.plant_index_)
        n_k = self.knots_.shape[0]
        sets = []
        for keep in (set(), set(range(1, n_k, 2)), set(range(n_k))):
            mask = np.zeros(m * (1 + n_k), dtype=bool)
            mask[:m] = True
            for k in keep:
                mask[m * (1 + k) : m * (2 + k)] = True
            if not any((mask == s).all() for s in sets):
                sets.append(mask)
        return sets

    # -- fitting ----------------------------------------------------------------
    def _check_params(self) -> None:
        if not 0 < float(self.ewma) <= 1:
            raise DataError(f"ewma must lie in (0, 1]; got {self.ewma}.")
        if not 0.5 < float(self.quantile) < 1:
            raise DataError(f"quantile must lie in (0.5, 1); got {self.quantile}.")
        if not 0 < float(self.retention) <= 1:
            raise DataError(f"retention must lie in (0, 1]; got {self.retention}.")
        if int(self.max_poles) < 0 or int(self.n_knots) < 0:
            raise DataError("max_poles and n_knots must be >= 0.")
        if float(self.protect) <= 0:
            raise DataError(f"protect must be > 0; got {self.protect}.")
        if self.smooth_protect is not None and not float(self.smooth_protect) > 0:
            raise DataError(
                f"smooth_protect must be > 0 or None; got {self.smooth_protect}."
            )
        if self.step_hold is not None and not float(self.step_hold) >= 0:
            raise DataError(f"step_hold must be >= 0 or None; got {self.step_hold}.")
        if not isinstance(self.cusum_hold, bool | np.bool_):
            raise DataError(
                f"cusum_hold must be True or False; got {self.cusum_hold!r}."
            )
        if self.cusum_drift is not None and not float(self.cusum_drift) > 0:
            raise DataError(f"cusum_drift must be > 0 or None; got {self.cusum_drift}.")
        if self.envelope_margin is not None and not float(self.envelope_margin) >= 0:
            raise DataError(
                f"envelope_margin must be >= 0 or None; got {self.envelope_margin}."
            )

    def _references(self, runs) -> list[int]:
        """Indices of commands that an output tracks (set-points), judged on the runs
        that have them: piecewise constant, and some output stays within 2 % of its
        range of the command on the median sample."""
        refs = []
        for i in range(len(self.inputs_)):
            rows = [k for k in range(len(runs)) if self._has[k, i]]
            u = np.concatenate([runs[k][0][:, i] for k in rows])
            y = np.vstack([runs[k][1] for k in rows])
            steps = np.mean(np.diff(u) != 0) if u.size > 1 else 1.0
            if steps > 0.05:
                continue
            for j in range(y.shape[1]):
                span = np.quantile(y[:, j], 0.99) - np.quantile(y[:, j], 0.01)
                if span > 0 and np.median(np.abs(y[:, j] - u)) <= 0.02 * span:
                    refs.append(i)
                    break
        return refs

    def _folds(self, lengths: list[int]) -> list[list[tuple[int, int, int]]]:
        """Per run, its (start, end, fold) blocks: ``n_folds`` contiguous blocks of
        every run, fold ``f`` holding the ``f``-th block of each run. Each fold's
        model then sees every regime of the training data (each noise level, open
        and closed loop, the steady part of a start-up) but not the held-out
        stretch, which it filters from a cold start in mid-operation."""
        k = max(int(self.n_folds), 2)
        out = []
        for n in lengths:
            edges = np.linspace(0, n, k + 1).astype(int)
            out.append(
                [
                    (int(edges[i]), int(edges[i + 1]), i)
                    for i in range(k)
                    if edges[i + 1] > edges[i]
                ]
            )
        return out

    def _tau_grid(self, longest: int) -> np.ndarray:
        """Candidate time constants [samples]: steps of sqrt(2) from 0.5 to 64, then
        of 2 up to a quarter of the longest run (at most 2**17)."""
        top = max(min(longest / 4.0, 2.0**17), 2.0)
        fine = 0.5 * 2.0 ** (np.arange(15) / 2.0)
        coarse = 2.0 ** np.arange(7, 18)
        grid = np.concatenate([fine, coarse])
        return grid[grid <= top]

    def fit(self, X: object, y: object = None) -> KalmanMonitor:
        """Identify the models and learn the limits from fault-free runs.

        Parameters
        ----------
        X : DataFrame or list of DataFrame
            Fault-free runs covering the operating envelope (levels, step sizes and
            directions, the noise levels; a start-up if records may start at rest).
        y : ignored

        Returns
        -------
        self
        """
        self._check_params()
        frames = as_runs(X)
        if not all(isinstance(f, pd.DataFrame) for f in frames):
            raise DataError("KalmanMonitor needs DataFrames (named columns) to fit.")
        inputs = [str(c) for c in self.inputs]
        present, outputs = self._split_fit(frames[0])
        seen = set(present)
        for frame in frames[1:]:
            have, cols = self._split_fit(frame)
            if cols != outputs:
                raise DataError("All training runs must have the same columns.")
            seen |= set(have)
        missing = [c for c in inputs if c not in seen]
        if missing:
            columns = [str(c) for c in frames[0].columns]
            raise DataError(
                f"Command column(s) {missing} not in the data (columns: {columns}). "
                "Name the commanded inputs with --commands."
            )
        self.inputs_, self.outputs_ = inputs, outputs
        runs, has = [], []
        for frame in frames:
            cols = [str(c) for c in frame.columns]
            f = frame.copy()
            f.columns = cols
            here = [c for c in inputs if c in cols]
            arr = check_array(
                frame_to_array(f[[*here, *outputs]]),
                name="training run",
                feature_names=[*here, *outputs],
                min_samples=50,
            )
            u = np.zeros((arr.shape[0], len(inputs)))  # an absent command reads 0
            for k, c in enumerate(here):
                u[:, inputs.index(c)] = arr[:, k]
            runs.append((u, arr[:, len(here) :]))
            has.append([c in cols for c in inputs])
        self._has = np.asarray(has, dtype=bool)
        u_all = np.vstack([r[0] for r in runs])
        y_all = np.vstack([r[1] for r in runs])
        constant = [
            name
            for name, sd in zip(outputs, y_all.std(axis=0), strict=True)
            if not sd > 0
        ]
        if constant:
            raise DataError(
                f"Output column(s) {constant} are constant in the training "
                "data; leave them out with --exclude."
            )
        refs = self._references(runs)
        plant = [i for i in range(len(inputs)) if i not in refs] or list(
            range(len(inputs))
        )
        absent = [inputs[i] for i in plant if not self._has[:, i].all()]
        if absent:
            raise DataError(
                f"Command column(s) {absent} are missing from some training runs; "
                "only a "
                "set-point (a command an output tracks) may be absent."
            )
        del self._has
        self.references_ = [inputs[i] for i in refs if i not in plant]
        self.plant_index_ = np.asarray(plant, dtype=int)
        self.plant_inputs_ = [inputs[i] for i in plant]
        v = u_all[:, self.plant_index_]
        self.input_mean_ = v.mean(axis=0)
        self.input_range_ = np.vstack([v.min(axis=0), v.max(axis=0)])
        self.input_scale_ = v.std(axis=0)
        if np.any(self.input_scale_ <= 1e-12):
            raise DataError(
                f"The command(s) {self.plant_inputs_} are constant in the "
                "training data; the model needs them to vary."
            )
        z = (v - self.input_mean_) / self.input_scale_
        n_k = int(self.n_knots)
        self.knots_ = self._knots(z, n_k)
        self.output_range_ = np.vstack([y_all.min(axis=0), y_all.max(axis=0)])
        self._identify(runs)
        self._calibrate(runs)
        return self

    # identification --------------------------------------------------------------
    def _design(self, runs, starts, taus, folds, step):
        """Subsampled regressors of every candidate column, and fold labels."""
        blocks_X, blocks_Y, labels = [], [], []
        for (u, y), start, run_folds in zip(runs, starts, folds, strict=True):
            phi = self._phi(u)
            phi0 = self._phi(start[None, :])[0]
            rows = np.arange(0, u.shape[0], step)
            cols = [np.ones((rows.size, 1))]
            lagged = np.vstack([phi0[None, :], phi[:-1]])
            cols.append(lagged[rows])
            z0 = self._z(start[None, :])
            cols.append(
                self._fir_regressors(self._z(u), np.repeat(z0, self._FIR_MAX, 0))[rows]
            )
            for tau in taus:
                cols.append(
                    _lowpass_regressor(phi, float(np.exp(-1.0 / tau)), phi0)[rows]
                )
            blocks_X.append(np.hstack(cols))
            blocks_Y.append(y[rows])
            lab = np.empty(rows.size, dtype=int)
            for a, b, f in run_folds:
                lab[(rows >= a) & (rows < b)] = f
            labels.append(lab)
        return np.vstack(blocks_X), np.vstack(blocks_Y), np.concatenate(labels)

    def _identify(self, runs) -> None:
        lengths = [u.shape[0] for u, _ in runs]
        folds = self._folds(lengths)
        n_folds = max(f for rf in folds for _, _, f in rf) + 1
        taus = self._tau_grid(max(lengths))
        total_rows = sum(lengths)
        step = max(1, int(np.ceil(total_rows / 40_000)))
        M = self._phi(runs[0][0][:1]).shape[1]
        starts = [u[0][None, :][0] for u, _ in runs]
        sets = self._basis_sets()
        for _ in range(2):  # second pass: re-choose the start of each run
            Xd, Yd, lab = self._design(runs, starts, taus, folds, step)
            G = np.zeros((n_folds, Xd.shape[1], Xd.shape[1]))
            H = np.zeros((n_folds, Xd.shape[1], Yd.shape[1]))
            YY = np.zeros((n_folds, Yd.shape[1]))
            for f in range(n_folds):
                rows = lab == f
                G[f] = Xd[rows].T @ Xd[rows]
                H[f] = Xd[rows].T @ Yd[rows]
                YY[f] = np.sum(Yd[rows] ** 2, axis=0)
            Gt, Ht = G.sum(axis=0), H.sum(axis=0)
            choice = [
                self._select(Gt, Ht, G, H, YY, j, taus, M, sets)
                for j in range(Yd.shape[1])
            ]
            self._set_models(Gt, Ht, choice, taus, M)
            new_starts = [self._choose_start(u, y) for u, y in runs]
            if all(
                np.array_equal(a, b) for a, b in zip(new_starts, starts, strict=True)
            ):
                break
            starts = new_starts
        self.starts_ = starts
        self._physics(runs, folds, n_folds, [c[2] for c in choice])
        self.cv_ = {
            "kinds": [m.kind for m in self.models_],
            "drivers": [int(m.driver) for m in self.models_],
            "taus": [m.taus.tolist() for m in self.models_],
            "knots": [
                int(m.basis.sum() // max(len(self.plant_index_), 1) - 1)
                for m in self.models_
            ],
            "cv_rmse_hammerstein": [float(c[3]) for c in choice],
            "cv_rmse": [float(math.sqrt(e)) for e in self._cv_mse],
            "fir": [self._n_fir(m) if m.kind != "physics" else 0 for m in self.models_],
            "row_step": int(step),
            "folds": int(n_folds),
        }

    def _physics(self, runs, folds, n_folds: int, hammerstein_mse: list[float]) -> None:
        """Replace an output's model by the physics-shaped one where cross-validation
        says so: ``y(k+1) = y(k) + a ŷ_l(k) + b sqrt(y(k)) + c`` with ``ŷ_l`` the
        command-driven prediction of another output (a level fed by a flow and
        drained through a valve). Fitted by least squares on the differences of
        block means (equation error on averaged data: the noise of a slow output
        averages out), scored by simulating each held-out fold."""
        p = len(self.models_)
        self._cv_mse = list(hammerstein_mse)
        self._physics_grams: dict[int, tuple[np.ndarray, np.ndarray, int]] = {}
        if p < 2:
            return
        sims = [
            self._simulate(u, s) for (u, _), s in zip(runs, self.starts_, strict=True)
        ]
        total = sum(u.shape[0] for u, _ in runs)
        B = max(1, round(total / 20_000))
        candidates = []
        for j in range(p):
            span = float(self.output_range_[1, j] - self.output_range_[0, j]) or 1.0
            low = float(self.output_range_[0, j]) - span
            high = float(self.output_range_[1, j]) + span
            for src in range(p):
                if src == j:
                    continue
                G = np.zeros((n_folds, 3, 3))
                h = np.zeros((n_folds, 3))
                for (_u, y), sim, run_folds in zip(runs, sims, folds, strict=True):
                    for a, b, f in run_folds:
                        nb = (b - a) // B
                        if nb < 3:
                            continue
                        yb = y[a : a + nb * B, j].reshape(nb, B).mean(axis=1)
                        vb = sim[a : a + nb * B, src].reshape(nb, B).mean(axis=1)
                        X = np.column_stack(
                            [
                                vb[:-1],
                                np.sqrt(np.maximum(yb[:-1], 0.0)),
                                np.ones(nb - 1),
                            ]
                        )
                        G[f] += X.T @ X
                        h[f] += X.T @ np.diff(yb)
                theta = self._solve(G.sum(axis=0), h.sum(axis=0)) / B
                if not theta[1] < 0:
                    continue
                rss = count = 0.0
                for (_u, y), sim, run_folds in zip(runs, sims, folds, strict=True):
                    for a, b, f in run_folds:
                        th = self._solve(G.sum(axis=0) - G[f], h.sum(axis=0) - h[f]) / B
                        if not th[1] < 0:
                            rss = np.inf
                            break
                        out = _simulate_physics(sim[a:b, src], th, y[a, j], low, high)
                        rss += float(np.sum((y[a:b, j] - out) ** 2))
                        count += b - a
                mse = rss / max(count, 1.0)
                if mse < self._cv_mse[j]:
                    candidates.append(
                        (mse / self._cv_mse[j], j, src, theta, mse, (G, h, B))
                    )
        drivers: set[int] = set()
        physics: set[int] = set()
        for _, j, src, theta, mse, grams in sorted(candidates, key=lambda c: c[0]):
            if j in physics or j in drivers or src in physics:
                continue
            old = self.models_[j]
            median = float(np.median(np.concatenate([y[:, j] for _, y in runs])))
            self.models_[j] = _OutputModel(
                taus=np.zeros(0),
                basis=old.basis,
                b=np.zeros((0, old.d.size)),
                d=np.zeros(old.d.size),
                c=0.0,
                noise=1.0,
                q=np.zeros(1),
                p0=old.p0,
                kind="physics",
                driver=src,
                theta=np.asarray(theta, dtype=np.float64),
                floor=max(0.05 * abs(median), 1e-9),
            )
            self._cv_mse[j] = mse
            self._physics_grams[j] = grams
            physics.add(j)
            drivers.add(src)

    def _order(self) -> list[int]:
        """Outputs in filtering order: command-driven models before those they drive."""
        first = [j for j, m in enumerate(self.models_) if m.kind != "physics"]
        return first + [j for j, m in enumerate(self.models_) if m.kind == "physics"]

    @staticmethod
    def _physics_pole(m: _OutputModel, level: float) -> float:
        return 1.0 + 0.5 * float(m.theta[1]) / math.sqrt(max(level, m.floor))

    def _columns(
        self, k_taus: list[int], basis: np.ndarray, M: int, n_fir: int = 1
    ) -> np.ndarray:
        """Design columns: constant, lag-1 basis, FIR lags 2..n_fir of each input,
        then the low-passed basis of each chosen pole."""
        m = len(self.plant_index_)
        F = (self._FIR_MAX - 1) * m
        cols = [0]
        cols += [1 + i for i in np.flatnonzero(basis)]
        cols += [1 + M + i for i in range((n_fir - 1) * m)]
        for t in k_taus:
            cols += [1 + M + F + t * M + i for i in np.flatnonzero(basis)]
        return np.asarray(cols, dtype=int)

    @staticmethod
    def _solve(G: np.ndarray, h: np.ndarray) -> np.ndarray:
        A = G.copy()
        A[np.diag_indices_from(A)] += 1e-10 * np.trace(A) / A.shape[0] + 1e-300
        try:
            return np.linalg.solve(A, h)
        except np.linalg.LinAlgError:
            return np.linalg.lstsq(A, h, rcond=None)[0]

    def _cv_error(self, cols, G, H, YY, Gt, Ht, j) -> float:
        ix = np.ix_(cols, cols)
        total = 0.0
        count = 0
        for f in range(G.shape[0]):
            Gf = G[f][ix]
            if Gf[0, 0] <= 0:
                continue
            w = self._solve(Gt[ix] - Gf, Ht[cols, j] - H[f][cols, j])
            rss = YY[f, j] - 2.0 * w @ H[f][cols, j] + w @ Gf @ w
            total += max(rss, 0.0)
            count += Gf[0, 0]
        return total / max(count, 1.0)

    def _select(self, Gt, Ht, G, H, YY, j, taus, M, sets):
        best = None
        for n_fir in self._FIR_CHOICES:
            for basis in sets:
                chosen: list[int] = []
                err = self._cv_error(
                    self._columns(chosen, basis, M, n_fir), G, H, YY, Gt, Ht, j
                )
                while len(chosen) < int(self.max_poles):
                    trial = [
                        (
                            self._cv_error(
                                self._columns([*chosen, t], basis, M, n_fir),
                                G,
                                H,
                                YY,
                                Gt,
                                Ht,
                                j,
                            ),
                            t,
                        )
                        for t in range(taus.size)
                        if t not in chosen
                    ]
                    e, t = min(trial)
                    if e >= err * 0.99:
                        break
                    chosen.append(t)
                    err = e
                if best is None or err < best[2] * 0.99:
                    best = (
                        sorted(chosen, key=lambda t: taus[t]),
                        basis,
                        err,
                        math.sqrt(err),
                        n_fir,
                    )
        return best

    def _set_models(self, Gt, Ht, choice, taus, M) -> None:
        models = []
        for j, (chosen, basis, _, _, n_fir) in enumerate(choice):
            cols = self._columns(chosen, basis, M, n_fir)
            w = self._solve(Gt[np.ix_(cols, cols)], Ht[cols, j])
            c, d, fir, b = self._unpack(w, basis, M, n_fir, len(chosen))
            span = float(self.output_range_[1, j] - self.output_range_[0, j]) or 1.0
            models.append(
                _OutputModel(
                    taus=np.asarray([taus[t] for t in chosen]),
                    basis=basis.copy(),
                    b=b,
                    d=d,
                    c=c,
                    fir=fir,
                    noise=1.0,
                    q=np.zeros(len(chosen)),
                    p0=span**2,
                )
            )
        self.models_ = models

    def _unpack(self, w: np.ndarray, basis: np.ndarray, M: int, n_fir: int, nf: int):
        """Weights of the chosen columns -> (c, d, fir, b)."""
        m = len(self.plant_index_)
        sel = np.flatnonzero(basis)
        d = np.zeros(M)
        d[sel] = w[1 : 1 + sel.size]
        fir = np.zeros((self._FIR_MAX - 1, m))
        k = (n_fir - 1) * m
        fir[: n_fir - 1] = w[1 + sel.size : 1 + sel.size + k].reshape(n_fir - 1, m)
        off = 1 + sel.size + k
        b = np.zeros((nf, M))
        for i in range(nf):
            b[i, sel] = w[off + sel.size * i : off + sel.size * (i + 1)]
        return float(w[0]), d, fir, b

    @staticmethod
    def _n_fir(m: _OutputModel) -> int:
        nz = (
            np.flatnonzero(np.any(m.fir != 0, axis=1))
            if m.fir.size
            else np.zeros(0, int)
        )
        return int(nz[-1]) + 2 if nz.size else 1

    def _steady_output(self, u0: np.ndarray) -> np.ndarray:
        phi = self._phi(u0[None, :])[0]
        z0 = self._z(u0[None, :])[0]
        out = np.array(
            [
                m.c + m.d @ phi + float(np.sum(m.b @ phi)) + float(np.sum(m.fir @ z0))
                if m.fir.size
                else m.c + m.d @ phi + float(np.sum(m.b @ phi))
                for m in self.models_
            ]
        )
        for j, m in enumerate(self.models_):
            if m.kind == "physics":
                a, b, c = m.theta
                flow = a * out[m.driver] + c
                out[j] = (flow / -b) ** 2 if flow > 0 else 0.0
        return out

    def _choose_start(self, u: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The run starts at steady state of its first command, or at rest (input 0),
        whichever explains the first measured sample better."""
        span = np.maximum(self.output_range_[1] - self.output_range_[0], 1e-12)
        first = u[0].copy()
        rest = np.zeros_like(first)
        e_first = np.sum(((y[0] - self._steady_output(first)) / span) ** 2)
        e_rest = np.sum(((y[0] - self._steady_output(rest)) / span) ** 2)
        return rest if e_rest < e_first else first

    # simulation / filtering ---------------------------------------------------------
    def _simulate(self, u: np.ndarray, start: np.ndarray) -> np.ndarray:
        """Open-loop (output-error) prediction of every output from the commands."""
        phi = self._phi(u)
        phi0 = self._phi(start[None, :])[0]
        lagged = np.vstack([phi0[None, :], phi[:-1]])
        z, z0 = self._z(u), np.repeat(self._z(start[None, :]), self._FIR_MAX, 0)
        out = np.empty((u.shape[0], len(self.models_)))
        steady = None
        for j in self._order():
            m = self.models_[j]
            if m.kind == "physics":
                if steady is None:
                    steady = self._steady_output(start)
                span = float(self.output_range_[1, j] - self.output_range_[0, j]) or 1.0
                out[:, j] = _simulate_physics(
                    out[:, m.driver],
                    m.theta,
                    steady[j],
                    float(self.output_range_[0, j]) - span,
                    float(self.output_range_[1, j]) + span,
                )
                continue
            pred = m.c + _rowdot(lagged, m.d) + self._fir_term(z, z0, m.fir)
            for i, p in enumerate(m.poles):
                pred = (
                    pred
                    + _lowpass_regressor(
                        phi @ m.b[i][:, None], float(p), np.array([phi0 @ m.b[i]])
                    )[:, 0]
                )
            out[:, j] = pred
        return out

    def _initial_state(self, u0: np.ndarray) -> KalmanState:
        phi0 = self._phi(u0[None, :])[0]
        xs, Ps = [], []
        steady = self._steady_output(u0)
        for j, m in enumerate(self.models_):
            if m.kind == "physics":
                xs.append([float(steady[j])])
                Ps.append([[m.p0]])
                continue
            xs.append([float(m.b[i] @ phi0) for i in range(m.taus.size)])
            Ps.append(
                [
                    [m.p0 if i == j else 0.0 for j in range(m.taus.size)]
                    for i in range(m.taus.size)
                ]
            )
        p = len(self.models_)
        z0 = self._z(u0[None, :])[0].tolist()
        return KalmanState(
            x=xs,
            P=Ps,
            phi_last=phi0.tolist(),
            z=[0.0] * p,
            aux=[[] for _ in range(p)],
            loop=[],
            z_hist=[list(z0) for _ in range(self._FIR_MAX)],
        )

    def _filter(
        self,
        u: np.ndarray,
        y: np.ndarray,
        state: KalmanState,
        skip: np.ndarray | None = None,
    ):
        """Whitened innovations of every output; the new filter part of the state.
        ``skip`` (n, outputs): measurements that are missing (predicted only; ``y``
        holds a stand-in value there, which only the innovation reported for it
        and the auxiliary low-passes see)."""
        phi = self._phi(u)
        lagged = np.vstack([np.asarray(state.phi_last)[None, :], phi[:-1]])
        z = self._z(u)
        history = np.asarray(state.z_hist, dtype=np.float64).reshape(self._FIR_MAX, -1)
        z_hist = np.vstack([history, z])[-self._FIR_MAX :].tolist()
        eps = np.empty_like(y)
        innov = np.empty_like(y)
        p = len(self.models_)
        xs: list[Any] = [None] * p
        Ps: list[Any] = [None] * p
        aux: list[list[float]] = [list(a) for a in state.aux]
        closed, loop = None, list(state.loop)
        for j in self._order():
            m = self.models_[j]
            if m.kind == "physics":
                v = y[:, m.driver] - innov[:, m.driver]  # the driver's prediction
                if closed is None:
                    closed, loop = self._closed_loop(u, y, state.loop)
                # in closed loop, while the driver's channel is (or was, within the
                # last `need` samples) locked out, two hypotheses run: the driver's
                # reading is right (an actuator fault the controller compensates:
                # follow the measurement) or wrong (a sensor fault on the driver:
                # keep the command-driven prediction); the output is given by the
                # one it agrees with (_ekf_kernel), and that one continues after
                locked = np.abs(eps[:, m.driver]) > float(self.protect)
                need = int(np.ceil(3.0 * m.rho_tau))
                quiet = _run_lengths(~locked, int(_aux(state.aux[j], _QUIET, 10**9)))
                split = closed & (quiet < need)
                predicted = v
                reading = split if skip is None else split & ~skip[:, m.driver]
                v = np.where(reading, y[:, m.driver], v)
                others = [
                    i for i in range(p) if i != j and self.models_[i].kind != "physics"
                ]
                normal = np.all(np.abs(eps[:, others]) <= float(self.protect), axis=1)
                rho, lp = self._equilibrium(
                    m, y[:, j], y[:, m.driver], state.aux[j][:2]
                )
                # re-anchor only after 3 low-pass time constants of consistency while
                # locked out (the low-pass lags a new fault's onset)
                carry = int(_aux(state.aux[j], _COUNT, 0))
                # consistent: within the band the filter could not protect anyway
                band = max(3.0 * m.rho_scale, float(self.protect) * m.noise)
                anchor = normal & (np.abs(rho) <= band)
                e, r, x1, P1, count, doubt = _ekf_loop(
                    y[:, j],
                    v,
                    tuple(m.theta),
                    m.floor,
                    float(m.q[0]),
                    m.noise**2,
                    float(self.protect),
                    state.x[j][0],
                    state.P[j][0][0],
                    anchor,
                    need,
                    carry,
                    None if skip is None else skip[:, j],
                    split,
                    predicted,
                    [*state.aux[j][_DOUBT], *state.aux[j][_LOCK]],
                    math.exp(-1.0 / m.rho_tau),
                    -1.0 if self.step_hold is None else float(self.step_hold) * band,
                )
                last_quiet = (
                    float(quiet[-1])
                    if quiet.size
                    else _aux(state.aux[j], _QUIET, 10**9)
                )
                aux[j] = [*lp, float(count), *doubt[:6], last_quiet, *doubt[6:]]
                eps[:, j] = e
                innov[:, j] = r
                xs[j] = [x1]
                Ps[j] = [[P1]]
                continue
            poles = m.poles
            base = m.c + _rowdot(lagged, m.d) + self._fir_term(z, history, m.fir)
            drive = (
                np.column_stack([_rowdot(phi, m.b[i]) for i in range(poles.size)])
                * (1.0 - poles)[None, :]
                if poles.size
                else np.zeros((phi.shape[0], 0))
            )
            e, r, x, P, g = _kalman_loop(
                y[:, j],
                base,
                drive,
                poles.tolist(),
                m.q.tolist(),
                m.noise**2,
                float(self.protect),
                state.x[j],
                state.P[j],
                None if skip is None else skip[:, j],
                _aux(state.aux[j], _SMOOTH, 0.0),
                float(self.ewma),
                self._smooth_gate(),
            )
            aux[j] = [g]
            eps[:, j] = e
            innov[:, j] = r
            xs[j] = x
            Ps[j] = P
        return eps, innov, xs, Ps, phi[-1].tolist(), aux, loop, z_hist

    def _smooth_gate(self) -> float:
        """Largest |EWMA of the whitened innovation| at which an identified
        output's measurement update is still done (``smooth_protect`` times the
        EWMA's spread on white noise, ``sqrt(λ / (2 - λ))``)."""
        if self.smooth_protect is None:
            return math.inf
        lam = float(self.ewma)
        return float(self.smooth_protect) * math.sqrt(lam / (2.0 - lam))

    def _closed_loop(
        self, u: np.ndarray, y: np.ndarray, loop: list[float]
    ) -> tuple[np.ndarray, list[float]]:
        """Is the record in closed loop? A controller output reacts to the noise of
        the measurement it acts on within the same sample, so the running
        correlation of the sample-to-sample changes of the plant input and of some
        output is strongly negative (< -0.5); an open-loop input does not.

        State: the previous input and outputs, then the running means of
        ``du dy_j``, ``du²`` and ``dy_j²`` over the samples where the input moves
        (time constant 500 of them)."""
        v = u[:, self.plant_index_[0]]
        p = y.shape[1]
        if not loop:
            loop = [float(v[0]), *map(float, y[0]), *([0.0] * (2 * p + 1))]
        prev = np.asarray(loop[: 1 + p], dtype=np.float64).copy()
        sums = np.asarray(loop[1 + p :], dtype=np.float64).copy()
        closed = np.zeros(v.size, dtype=np.bool_)
        _loop_kernel(
            np.ascontiguousarray(v, dtype=np.float64),
            np.ascontiguousarray(y, dtype=np.float64),
            1.0 / 500.0,
            prev,
            sums,
            closed,
        )
        return closed, [*map(float, prev), *map(float, sums)]

    @staticmethod
    def _equilibrium(
        m: _OutputModel, level: np.ndarray, feed: np.ndarray, aux: list[float]
    ) -> tuple[np.ndarray, list[float]]:
        """Memoryless check of a physics output: its low-passed measurement minus the
        equilibrium ``((a q + c) / -b)²`` of its low-passed measured driver."""
        pole = math.exp(-1.0 / m.rho_tau)
        start = [float(level[0]), float(feed[0])] if not aux and level.size else aux
        if level.size == 0:
            return np.zeros(0), list(aux)
        ly, _ = lfilter([1 - pole], [1, -pole], level, zi=[pole * start[0]])
        lq, _ = lfilter([1 - pole], [1, -pole], feed, zi=[pole * start[1]])
        if m.eq.size == 2:
            root = np.maximum(m.eq[0] * lq + m.eq[1], 0.0)
        else:
            a, b, c = m.theta
            root = np.maximum(a * lq + c, 0.0) / -b
        rho = ly - root**2
        return rho, [float(ly[-1]), float(lq[-1])]

    def _fit_equilibrium(self, m: _OutputModel, j: int, runs) -> None:
        """The equilibrium map ``sqrt(y_j) = e0 q + e1`` of a physics output against
        its low-passed measured driver, fitted on the training samples the model
        calls steady (its drift over one linearised time constant is below two
        noise standard deviations), and the spread of the check there."""
        pole = math.exp(-1.0 / m.rho_tau)
        a, b, c = m.theta
        level_med = float(np.median(np.concatenate([y[:, j] for _, y in runs])))
        tau_lin = 1.0 / max(1.0 - self._physics_pole(m, level_med), 1e-12)
        ly_all, lq_all, steady = [], [], []
        for _, y in runs:
            ly, _ = lfilter([1 - pole], [1, -pole], y[:, j], zi=[pole * y[0, j]])
            lq, _ = lfilter(
                [1 - pole], [1, -pole], y[:, m.driver], zi=[pole * y[0, m.driver]]
            )
            drift = a * lq + b * np.sqrt(np.maximum(ly, 0.0)) + c
            ly_all.append(ly)
            lq_all.append(lq)
            steady.append(np.abs(drift) * tau_lin < 2.0 * m.noise)
        ly, lq, ok = (
            np.concatenate(ly_all),
            np.concatenate(lq_all),
            np.concatenate(steady),
        )
        m.eq = np.zeros(0)
        if ok.sum() >= 100:
            X = np.column_stack([lq[ok], np.ones(int(ok.sum()))])
            coef = np.linalg.lstsq(X, np.sqrt(np.maximum(ly[ok], 0.0)), rcond=None)[0]
            m.eq = np.asarray(coef, dtype=np.float64)
        rho = (
            ly
            - np.maximum(
                (m.eq[0] * lq + m.eq[1])
                if m.eq.size == 2
                else (np.maximum(a * lq + c, 0.0) / -b),
                0.0,
            )
            ** 2
        )
        sample = rho[ok] if ok.sum() >= 100 else rho
        mad = float(np.median(np.abs(sample - np.median(sample))))
        m.rho_scale = max(mad / 0.6744897501960817, m.noise / 10)

    # calibration -----------------------------------------------------------------
    def _calibrate(self, runs) -> None:
        lengths = [u.shape[0] for u, _ in runs]
        folds = self._folds(lengths)
        # measurement noise of each output from the in-sample simulation residuals
        resid = np.vstack(
            [
                y - self._simulate(u, s)
                for (u, y), s in zip(runs, self.starts_, strict=True)
            ]
        )
        y_all = np.vstack([y for _, y in runs])
        for j, m in enumerate(self.models_):
            m.noise = _robust_noise(resid[:, j])
            if m.kind == "physics":
                driver = self.models_[m.driver]
                m.rho_tau = max(float(np.max(driver.taus, initial=1.0)), 1.0)
                self._fit_equilibrium(m, j, runs)
                pole = self._physics_pole(m, float(np.median(y_all[:, j])))
                m.q = _process_noise(
                    np.array([pole]), m.noise**2, float(self.retention)
                )
            else:
                m.q = _process_noise(m.poles, m.noise**2, float(self.retention))
        # cross-validated innovations: each fold filtered cold by a model fitted
        # without it
        segments, inside = self._oof_innovations(runs, folds)
        lam = float(self.ewma)
        commands = [
            self._z(u[a:b])[:, 0]
            for (u, _), rf in zip(runs, folds, strict=True)
            for a, b, _ in rf
        ]
        self._fit_regions(segments, inside, commands, lam)
        segments = [
            self._regional(e, c) for e, c in zip(segments, commands, strict=True)
        ]
        # per-channel clip: a channel whose normal innovations are autocorrelated
        # (slow model error) has a wider normal MEWMA spread; scale its clip so that
        # it alone can still reach far beyond the limit
        self.clip_scale_ = np.ones(len(self.models_))
        white = math.sqrt(lam / (2.0 - lam))
        pilot = np.vstack(
            [
                mewma(self._clip(e), lam)[1][k]
                for e, k in zip(segments, inside, strict=True)
                if k.any()
            ]
        )
        self.clip_scale_ = np.maximum(1.0, pilot.std(axis=0) / white)
        zs = []
        for eps, keep in zip(segments, inside, strict=True):
            _, z, _ = mewma(self._clip(eps), lam, np.eye(eps.shape[1]))
            if keep.any():
                zs.append(z[keep])
        Z = np.vstack(zs)
        cov = np.cov(Z, rowvar=False).reshape(Z.shape[1], Z.shape[1])
        cov[np.diag_indices_from(cov)] += 1e-12
        self.precision_ = np.linalg.inv(cov)
        t2s = [quadratic_form(z, self.precision_) for z in zs]
        pooled = np.concatenate(t2s)
        base = float(np.quantile(pooled, float(self.quantile)))
        self.release_ = float(np.quantile(pooled, float(self.release_quantile)))
        holds = self._fit_cusum(segments, inside)
        self.z_scale_ = np.sqrt(np.diag(cov))
        # margin: the smallest factor (>= margin) at which the full alarm logic on the
        # cross-validated training statistics alarms on <= target_alarm_rate samples
        factor = float(self.margin)
        for _ in range(200):
            rate = self._alarm_rate(t2s, base * factor, holds)
            if rate <= float(self.target_alarm_rate):
                break
            factor *= 1.05
        self.limit_ = base * factor
        self.release_ = min(self.release_, self.limit_)
        self.margin_ = factor
        self.training_alarm_rate_ = self._alarm_rate(t2s, self.limit_, holds)
        del self._physics_grams, self._cv_mse

    def _fit_cusum(
        self, segments: list[np.ndarray], inside: list[np.ndarray]
    ) -> list[np.ndarray] | None:
        """Reference, hold level and cap of the CUSUM that keeps an alarm from ending.

        A two-sided CUSUM (Page 1954; Basseville & Nikiforov 1993, §2.2) runs on
        each channel ``j`` of the clipped, regionally scaled whitened innovations
        divided by its reference ``ν_j``: ``g⁺_k = max(0, g⁺_{k-1} + ε_kj/ν_j - 1)``
        and ``g⁻`` likewise, so each sum grows while the channel's mean shift is
        above ``ν_j`` and falls while it is below. The reference is, unless
        ``cusum_drift`` sets it, the shift at which that channel alone holds the
        MEWMA at its release level (``z = ν_j`` gives ``T² = release``):
        ``ν_j = sqrt(release / W_jj)`` with ``W`` the MEWMA precision. An alarm
        may end only while the largest sum is at most ``cusum_level_``, the
        ``release_quantile`` of that statistic on the cross-validated training
        innovations (the MEWMA's release level is set the same way); each sum is
        capped at ``cusum_level_ + off_delay``, so once the shift is below the
        reference the sum falls below the hold level within the off-delay,
        however long the fault lasted.

        Returns the cross-validated "hold" masks (sum above the hold level)
        for the calibration of the limit, or None when the hold is off.
        """
        p = len(self.models_)
        self.cusum_reference_ = np.ones(p)
        self.cusum_level_ = math.inf
        if not self.cusum_hold:
            return None
        if self.cusum_drift is None:
            diagonal = np.diag(self.precision_)
            self.cusum_reference_ = np.sqrt(self.release_ / diagonal)
        else:
            self.cusum_reference_ = np.full(p, float(self.cusum_drift))
        scaled = [self._clip(e) / self.cusum_reference_ for e in segments]
        free = [cusum(e, 1.0)[0] for e in scaled]
        kept = np.concatenate([s[k] for s, k in zip(free, inside, strict=True)])
        self.cusum_level_ = float(np.quantile(kept, float(self.release_quantile)))
        return [
            cusum(e, 1.0, cap=self.cusum_cap_)[0][k] > self.cusum_level_
            for e, k in zip(scaled, inside, strict=True)
            if k.any()  # as the MEWMA statistics of the calibration
        ]

    @property
    def cusum_cap_(self) -> float:
        """Cap of each CUSUM sum: the hold level plus the off-delay."""
        return self.cusum_level_ + float(self._off_delay())

    def _fit_regions(
        self,
        segments: list[np.ndarray],
        inside: list[np.ndarray],
        commands: list[np.ndarray],
        lam: float,
    ) -> None:
        """Normal spread of each channel's innovations per operating region.

        Regions are quantile bins of the first plant input (autoscaled); in each,
        the RMS of the MEWMA of the (unscaled, clipped) cross-validated innovations
        over the samples inside the other folds' range, relative to the white-noise
        value ``sqrt(λ / (2 - λ))``, floored at 1. A region with under 1 % of those
        samples takes the channel's largest spread (the model is least known there).
        """
        p = len(self.models_)
        bins = self.region_bins
        self.region_edges_ = np.zeros(0)
        self.region_scale_ = np.ones((1, p))
        if not bins or bins < 2:
            return
        values = np.concatenate([c[k] for c, k in zip(commands, inside, strict=True)])
        if values.size == 0:
            return
        edges = np.unique(np.quantile(values, np.arange(1, bins) / bins))
        white = math.sqrt(lam / (2.0 - lam))
        sums = np.zeros((edges.size + 1, p))
        counts = np.zeros(edges.size + 1)
        for eps, k, c in zip(segments, inside, commands, strict=True):
            z = mewma(np.clip(eps, -float(self.clip), float(self.clip)), lam)[1]
            region = np.searchsorted(edges, c[k], side="right")
            np.add.at(sums, region, z[k] ** 2)
            counts += np.bincount(region, minlength=edges.size + 1)
        enough = counts >= 0.01 * counts.sum()
        rms = np.sqrt(sums / np.maximum(counts, 1.0)[:, None]) / white
        scale = np.maximum(rms, 1.0)
        if enough.any():
            worst = scale[enough].max(axis=0)
            scale[~enough] = worst[None, :]
        self.region_edges_ = edges
        self.region_scale_ = scale

    def _regional(self, eps: np.ndarray, command: np.ndarray) -> np.ndarray:
        """Whitened innovations divided by their region's normal spread."""
        region = np.searchsorted(self.region_edges_, command, side="right")
        return eps / self.region_scale_[region]

    def _alarm_rate(
        self,
        t2s: list[np.ndarray],
        limit: float,
        holds: list[np.ndarray] | None = None,
    ) -> float:
        release = min(self.release_, limit)
        alarms = total = 0
        for i, t in enumerate(t2s):
            ends = t < release
            if holds is not None:
                ends &= ~holds[i]
            a, _ = hysteresis(t > limit, ends, self._on_delay(), self._off_delay())
            alarms += int(a.sum())
            total += t.size
        return alarms / max(total, 1)

    def _oof_innovations(self, runs, folds) -> list[np.ndarray]:
        """Whitened innovations of each fold, filtered from a cold start by the model
        refitted (same structure) on the other folds."""
        n_folds = max(f for rf in folds for _, _, f in rf) + 1
        full_models = [_OutputModel.from_dict(m.to_dict()) for m in self.models_]
        M = self._phi(runs[0][0][:1]).shape[1]
        # exact Gram per fold for the chosen columns of each output
        grams: list[Any] = []
        for j, m in enumerate(full_models):
            if m.kind == "physics":
                grams.append(self._physics_grams[j])
                continue
            G = None
            for (u, y), start, run_folds in zip(runs, self.starts_, folds, strict=True):
                phi = self._phi(u)
                phi0 = self._phi(start[None, :])[0]
                sel = np.flatnonzero(m.basis)
                lagged = np.vstack([phi0[None, :], phi[:-1]])[:, sel]
                n_fir = self._n_fir(m)
                firx = self._fir_regressors(
                    self._z(u), np.repeat(self._z(start[None, :]), self._FIR_MAX, 0)
                )[:, : (n_fir - 1) * len(self.plant_index_)]
                cols = [np.ones((u.shape[0], 1)), lagged, firx]
                for p in m.poles:
                    cols.append(_lowpass_regressor(phi[:, sel], float(p), phi0[sel]))
                Xr = np.hstack(cols)
                if G is None:
                    G = np.zeros((n_folds, Xr.shape[1], Xr.shape[1]))
                    h = np.zeros((n_folds, Xr.shape[1]))
                for a, b, f in run_folds:
                    G[f] += Xr[a:b].T @ Xr[a:b]
                    h[f] += Xr[a:b].T @ y[a:b, j]
            grams.append((G, h))
        # range of the outputs in the data of every fold
        ranges = np.full((n_folds, 2, len(full_models)), np.nan)
        for (_, y), run_folds in zip(runs, folds, strict=True):
            for a, b, f in run_folds:
                lo, hi = y[a:b].min(axis=0), y[a:b].max(axis=0)
                ranges[f, 0] = np.fmin(ranges[f, 0], lo)
                ranges[f, 1] = np.fmax(ranges[f, 1], hi)
        taus = [float(t) for m in full_models for t in m.taus]
        memory = int(np.ceil(5.0 / float(self.ewma) + 5.0 * max(taus, default=0.0)))
        segments, inside = [], []
        for (u, y), run_folds in zip(runs, folds, strict=True):
            for a, b, f in run_folds:
                others = [g for g in range(n_folds) if g != f]
                lo = np.nanmin(ranges[others, 0], axis=0)
                hi = np.nanmax(ranges[others, 1], axis=0)
                outside = np.any((y[a:b] < lo) | (y[a:b] > hi), axis=1).astype(float)
                # and the MEWMA's memory of it
                spread = np.convolve(outside, np.ones(memory))[: b - a] > 0
                inside.append(~spread)
                fold_models = []
                for j, m in enumerate(full_models):
                    if m.kind == "physics":
                        G, h, B = grams[j]
                        th = self._solve(G.sum(axis=0) - G[f], h.sum(axis=0) - h[f]) / B
                        if not th[1] < 0:
                            th = m.theta
                        fold_models.append(
                            _OutputModel.from_dict(
                                {**m.to_dict(), "theta": th.tolist()}
                            )
                        )
                        continue
                    G, h = grams[j]
                    w = self._solve(G.sum(axis=0) - G[f], h.sum(axis=0) - h[f])
                    c, d, fir, bmat = self._unpack(
                        w, m.basis, M, self._n_fir(m), m.taus.size
                    )
                    fold_models.append(
                        _OutputModel(
                            taus=m.taus,
                            basis=m.basis,
                            b=bmat,
                            d=d,
                            c=c,
                            fir=fir,
                            noise=m.noise,
                            q=m.q,
                            p0=m.p0,
                        )
                    )
                self.models_ = fold_models
                try:
                    state = self._initial_state(u[a])
                    eps = self._filter(u[a:b], y[a:b], state)[0]
                finally:
                    self.models_ = full_models
                segments.append(eps)
        return segments, inside

    def _on_delay(self) -> int:
        return (
            int(self.on_delay)
            if self.on_delay is not None
            else round(1 / float(self.ewma))
        )

    def _off_delay(self) -> int:
        return (
            int(self.off_delay)
            if self.off_delay is not None
            else round(2 / float(self.ewma))
        )

    def _clip(self, eps: np.ndarray) -> np.ndarray:
        """Whitened innovations limited to +-clip: a large fault is still far
        beyond the limit, and the MEWMA forgets it within a few samples."""
        c = float(self.clip) * getattr(self, "clip_scale_", np.ones(eps.shape[1]))
        return np.clip(eps, -c[None, :], c[None, :])

    # -- scoring ----------------------------------------------------------------
    def evaluate(
        self,
        X: object,
        *,
        state: KalmanState | None = None,
        missing: str = "error",
    ) -> Result:
        """Innovations, T², limit and alarm of each sample (pure, causal, chunkable).

        Parameters
        ----------
        X : DataFrame or ndarray
            Commands and outputs; an array has the columns of
            :attr:`feature_names_in_` in that order.
        state : KalmanState, optional
            The previous chunk's ``result.state``; None starts a new record.
        missing : {"error", "score"}
            ``"score"``: NaN cells are missing values. A missing output is
            predicted only (no measurement update; its innovation is NaN and adds
            nothing to the MEWMA, which decays); a missing command holds its last
            value, as a PLC's zero-order hold does. A row with every output
            missing, or a command never seen yet, is not scored (``scored``
            False, NaN statistics).

        Returns
        -------
        Result
            ``statistics={"t2": ...}``, ``columns`` with each output's innovation
            (``innovation_<name>``), ``blame`` per output.
        """
        self.check_fitted()
        if missing not in ("error", "score"):
            raise DataError(f"missing must be 'error' or 'score'; got {missing!r}.")
        u, y, index = self._arrays(X, allow_missing=missing == "score")
        n = u.shape[0]
        skip, scored, last = None, None, None
        if missing == "score":
            u, y, skip, scored, last = self._hold(u, y, state)
        if state is None:
            if n == 0:
                raise DataError("Empty record.")
            state = self._initial_state(u[0])
        eps, innov, xs, Ps, phi_last, aux, loop, z_hist = self._filter(
            u, y, state, skip
        )
        if skip is not None:
            eps = np.where(skip, 0.0, eps)
            innov = np.where(skip, np.nan, innov)
        eps = self._regional(eps, self._z(u)[:, 0])
        envelope = self._envelope(y if skip is None else np.where(skip, np.nan, y))
        outside = envelope > 1.0
        t2, z, z_last, sums, g_last, exceed, alarm, hyst = self._decide(
            eps, outside, scored, state
        )
        if scored is not None:
            envelope = np.where(scored, envelope, np.nan)
        new_state = KalmanState(
            x=xs,
            P=Ps,
            phi_last=phi_last if n else state.phi_last,
            z=z_last.tolist(),
            alarm=hyst,
            n_seen=state.n_seen + n,
            aux=aux,
            loop=loop,
            z_hist=z_hist,
            last=list(map(float, last)) if last is not None else list(state.last),
            cusum=g_last.tolist() if g_last is not None else list(state.cusum),
        )
        blame = pd.DataFrame((z / self.z_scale_) ** 2, columns=self.outputs_)
        if index is not None:
            blame.index = index
        columns = {
            f"innovation_{name}": innov[:, j] for j, name in enumerate(self.outputs_)
        }
        if sums is not None:
            columns["cusum"] = sums
        if self.envelope_margin is None:
            statistics, limits = {"t2": t2}, {"t2": self.limit_}
            exceeds, rule = {"t2": exceed}, "t2"
        else:
            statistics = {"t2": t2, "envelope": envelope}
            limits = {"t2": self.limit_, "envelope": 1.0}
            exceeds = {"t2": t2 > self.limit_, "envelope": outside}
            rule = "either"
        return Result(
            statistics=statistics,
            limits=limits,
            exceed=exceeds,
            alarm=alarm,
            rule=rule,
            state=new_state,
            blame=blame,
            columns=columns,
            index=index,
            scored=scored,
        )

    def _decide(
        self,
        eps: np.ndarray,
        outside: np.ndarray,
        scored: np.ndarray | None,
        state: KalmanState,
    ) -> tuple:
        """From regionally scaled whitened innovations to the alarm (pure, chunkable).

        The MEWMA statistic ``T²`` starts an alarm above ``limit_`` (or an output
        outside its envelope); the alarm ends after ``off_delay + 1`` samples with
        ``T²`` below ``release_``, inside the envelope and, with ``cusum_hold``,
        the CUSUM below ``cusum_level_`` (see :meth:`_fit_cusum`).

        Returns ``t2, z, z_last, sums, g_last, exceed, alarm, hysteresis_state``
        (``sums``/``g_last`` None without the CUSUM hold; ``t2`` and ``sums`` NaN
        on rows not scored).
        """
        clipped = self._clip(eps)
        t2, z, z_last = mewma(
            clipped,
            float(self.ewma),
            self.precision_,
            np.asarray(state.z, dtype=np.float64),
        )
        exceed = (t2 > self.limit_) | outside
        release = (t2 < self.release_) & ~outside
        sums = g_last = None
        if self.cusum_hold:
            p = len(self.models_)
            g0 = np.asarray(state.cusum, dtype=np.float64).reshape(-1)
            g0 = g0.reshape(2, p) if g0.size == 2 * p else np.zeros((2, p))
            sums, _, g_last = cusum(
                clipped / self.cusum_reference_, 1.0, g0, cap=self.cusum_cap_
            )
            release &= sums <= self.cusum_level_
        if scored is not None:
            t2 = np.where(scored, t2, np.nan)
            sums = None if sums is None else np.where(scored, sums, np.nan)
            exceed &= scored
            release &= scored  # an unscored row neither starts nor ends an alarm
        alarm, hyst = hysteresis(
            exceed, release, self._on_delay(), self._off_delay(), state.alarm
        )
        return t2, z, z_last, sums, g_last, exceed, alarm, hyst

    def _hold(
        self, u: np.ndarray, y: np.ndarray, state: KalmanState | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[float]]:
        """Missing cells filled with the last value seen (from ``state.last`` for
        the first rows; a command never seen takes its training mean, and its
        rows are not scored). Returns filled commands and outputs, the mask of
        missing outputs, the rows that can be scored and the last values seen
        (NaN where none yet: the next chunk's ``state.last``)."""
        values = np.hstack([u, y])
        holes = np.isnan(values)
        previous = np.asarray(state.last if state is not None else [], dtype=float)
        if previous.size != values.shape[1]:
            previous = np.full(values.shape[1], np.nan)
        rows = np.arange(values.shape[0])[:, None]
        seen = np.where(holes, -1, rows)
        np.maximum.accumulate(seen, axis=0, out=seen)
        filled = np.where(
            seen >= 0,
            values[np.maximum(seen, 0), np.arange(values.shape[1])],
            previous[None, :],
        )
        m = u.shape[1]
        plant = np.zeros(m, dtype=bool)
        plant[self.plant_index_] = True
        unknown = np.isnan(filled[:, :m]) & plant[None, :]
        means = np.zeros(m)
        means[self.plant_index_] = self.input_mean_
        commands = np.where(np.isnan(filled[:, :m]), means[None, :], filled[:, :m])
        outputs_missing = holes[:, m:]
        centre = 0.5 * (self.output_range_[0] + self.output_range_[1])
        outputs = np.where(np.isnan(filled[:, m:]), centre[None, :], filled[:, m:])
        scored = ~outputs_missing.all(axis=1) & ~unknown.any(axis=1)
        last = filled[-1] if filled.shape[0] else previous
        return commands, outputs, outputs_missing, scored, last.tolist()

    def _envelope(self, y: np.ndarray) -> np.ndarray:
        """Largest ``|y - centre| / (half range + margin x range)`` over the outputs,
        with the training range of each output: above 1 outside the envelope."""
        if self.envelope_margin is None:
            return np.zeros(y.shape[0])
        low, high = self.output_range_
        span = np.maximum(high - low, 1e-12)
        half = 0.5 * span + float(self.envelope_margin) * span
        ratio = np.abs(y - 0.5 * (low + high)) / half
        return np.max(np.nan_to_num(ratio, nan=0.0), axis=1, initial=0.0)

    def summary(self) -> str:
        """One line describing the fitted model."""
        self.check_fitted()
        parts = [
            (
                f"{name}: {m.taus.size} pole(s) tau={np.round(m.taus, 1).tolist()}"
                if m.kind != "physics"
                else f"{name}: fed by {self.outputs_[m.driver]}, sqrt outflow"
            )
            for name, m in zip(self.outputs_, self.models_, strict=True)
        ]
        refs = f"; set-points {self.references_} not used" if self.references_ else ""
        return (
            f"KalmanMonitor on {self.plant_inputs_} -> {self.outputs_} "
            f"({'; '.join(parts)}"
            f"{refs}); limit {self.limit_:.3g}"
        )

    # -- persistence ------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Parameters and fitted arrays as JSON-able data."""
        self.check_fitted()
        params = self.get_params()
        params["inputs"] = list(params["inputs"])
        params["exclude"] = list(params["exclude"])
        return {
            "params": params,
            "inputs": list(self.inputs_),
            "outputs": list(self.outputs_),
            "plant_index": self.plant_index_.tolist(),
            "references": list(self.references_),
            "input_mean": self.input_mean_.tolist(),
            "input_scale": self.input_scale_.tolist(),
            "input_range": self.input_range_.tolist(),
            "knots": self.knots_.tolist(),
            "output_range": self.output_range_.tolist(),
            "models": [m.to_dict() for m in self.models_],
            "precision": self.precision_.tolist(),
            "z_scale": self.z_scale_.tolist(),
            "clip_scale": self.clip_scale_.tolist(),
            "region_edges": self.region_edges_.tolist(),
            "region_scale": self.region_scale_.tolist(),
            "limit": float(self.limit_),
            "release": float(self.release_),
            "training_alarm_rate": float(self.training_alarm_rate_),
            "margin": float(self.margin_),
            "cusum_reference": self.cusum_reference_.tolist(),
            "cusum_level": _finite_or_none(self.cusum_level_),
            "cv": self.cv_,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> KalmanMonitor:
        """Rebuild a fitted detector from :meth:`to_dict` output."""
        try:
            # a model saved before the EWMA gate or the step hold was calibrated
            # without them
            params = {
                "smooth_protect": None,
                "step_hold": None,
                "cusum_hold": False,
                **data["params"],
            }
            monitor = cls(**params)
            monitor.inputs_ = list(data["inputs"])
            monitor.outputs_ = list(data["outputs"])
            monitor.plant_index_ = np.asarray(data["plant_index"], dtype=int)
            monitor.plant_inputs_ = [monitor.inputs_[i] for i in monitor.plant_index_]
            monitor.references_ = list(data["references"])
            k = monitor.plant_index_.size
            monitor.input_mean_ = np.asarray(data["input_mean"], dtype=np.float64)
            monitor.input_scale_ = np.asarray(data["input_scale"], dtype=np.float64)
            monitor.input_range_ = np.asarray(
                data["input_range"], dtype=np.float64
            ).reshape(2, k)
            monitor.knots_ = np.asarray(data["knots"], dtype=np.float64).reshape(-1, k)
            monitor.output_range_ = np.asarray(data["output_range"], dtype=np.float64)
            monitor.models_ = [_OutputModel.from_dict(m) for m in data["models"]]
            monitor.precision_ = np.asarray(data["precision"], dtype=np.float64)
            monitor.z_scale_ = np.asarray(data["z_scale"], dtype=np.float64)
            monitor.clip_scale_ = np.asarray(data["clip_scale"], dtype=np.float64)
            # models saved before the regional spread: one region, scale 1
            monitor.region_edges_ = np.asarray(
                data.get("region_edges", []), dtype=np.float64
            )
            monitor.region_scale_ = np.asarray(
                data.get("region_scale", [[1.0] * len(data["outputs"])]),
                dtype=np.float64,
            ).reshape(monitor.region_edges_.size + 1, len(data["outputs"]))
            monitor.limit_ = float(data["limit"])
            monitor.release_ = float(data["release"])
            monitor.training_alarm_rate_ = float(data["training_alarm_rate"])
            monitor.margin_ = float(data["margin"])
            # models saved before the CUSUM hold: none
            hold = data.get("cusum_level")
            monitor.cusum_reference_ = np.asarray(
                data.get("cusum_reference", [1.0] * len(data["outputs"])),
                dtype=np.float64,
            )
            monitor.cusum_level_ = math.inf if hold is None else float(hold)
            monitor.cv_ = dict(data["cv"])
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"Corrupt KalmanMonitor model: {exc!r}.") from None
        if len(monitor.models_) != len(monitor.outputs_):
            raise DataError(
                "Corrupt KalmanMonitor model: one model per output expected."
            )
        return monitor
