"""The per-sample recursions of the Kalman detector (compiled kernels) and filter rules.

- :func:`kalman_loop` (:func:`kalman_kernel`): the time-varying Kalman filter of
  an identified output; :func:`ekf_loop` (:func:`ekf_kernel`): the extended
  filter of a physics-shaped output with its two driver hypotheses;
- :func:`loop_kernel`: the running closed-loop test;
- :func:`rowdot`, :func:`fir_kernel`, :func:`lowpass_regressor`: row sums and
  filters whose values do not depend on the chunking;
- :func:`simulate_physics`: the open-loop run of a physics-shaped output;
- :func:`bias_retention`, :func:`process_noise`: the process-noise rule;
  :func:`robust_noise`: the white-noise level of a residual.

May import: NumPy, SciPy, :mod:`faultwatch._kernels`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy.linalg import solve_discrete_are
from scipy.signal import lfilter

from .._kernels import kernel

__all__ = [
    "EKFRun",
    "KalmanRun",
    "bias_retention",
    "ekf_kernel",
    "ekf_loop",
    "fir_kernel",
    "kalman_kernel",
    "kalman_loop",
    "loop_kernel",
    "lowpass_regressor",
    "process_noise",
    "robust_noise",
    "rowdot",
    "rowdot_kernel",
    "simulate_physics",
]


class KalmanRun(NamedTuple):
    """What :func:`kalman_loop` returns."""

    eps: np.ndarray  #: whitened innovations
    innov: np.ndarray  #: innovations
    x: list[float]  #: the predicted state after the last sample
    P: list[list[float]]  #: its covariance
    smooth: float  #: the EWMA of the whitened innovations


class EKFRun(NamedTuple):
    """What :func:`ekf_loop` returns."""

    eps: np.ndarray  #: whitened innovations
    innov: np.ndarray  #: innovations
    x: float  #: the predicted state after the last sample
    P: float  #: its variance
    count: int  #: the re-anchoring run
    doubt: list[float]  #: the second hypothesis and the lockouts (see ekf_loop)


@kernel
def rowdot_kernel(X: np.ndarray, columns: np.ndarray, w: np.ndarray, out: np.ndarray):
    """``out[k] = Σ_i X[k, i] w[i]`` over ``columns``, summed in that order."""
    for k in range(X.shape[0]):
        acc = 0.0
        for i in columns:
            acc += X[k, i] * w[i]
        out[k] = acc


def rowdot(X: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``X @ w`` for each row, summed over the non-zero weights in a fixed order, so
    a row's value does not depend on how many rows are computed together (chunked ==
    batch; a BLAS product may block differently)."""
    out = np.empty(X.shape[0])
    rowdot_kernel(
        np.ascontiguousarray(X, dtype=np.float64),
        np.flatnonzero(w).astype(np.int64),
        np.ascontiguousarray(w, dtype=np.float64),
        out,
    )
    return out


@kernel
def fir_kernel(full: np.ndarray, fir: np.ndarray, n_lags: int, out: np.ndarray):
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
def loop_kernel(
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


def lowpass_regressor(phi: np.ndarray, pole: float, start: np.ndarray) -> np.ndarray:
    """x(k) with x(0) = start and x(k+1) = p x(k) + (1 - p) phi(k), for each column."""
    w, _ = lfilter([1.0 - pole], [1.0, -pole], phi, axis=0, zi=(pole * start)[None, :])
    return np.vstack([start[None, :], w[:-1]])


@kernel
def kalman_kernel(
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


def kalman_loop(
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
) -> KalmanRun:
    """Time-varying Kalman filter of one output's model (see :func:`kalman_kernel`).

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
    kalman_kernel(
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
    return KalmanRun(eps, innov, xa.tolist(), Pa.tolist(), float(g[0]))


@kernel
def ekf_kernel(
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
    sample, overwritten after the last (see :func:`ekf_loop`)."""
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


def ekf_loop(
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
) -> EKFRun:
    """Extended Kalman filter of a physics-shaped output (see :func:`ekf_kernel`).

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
    ekf_kernel(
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
    return EKFRun(
        eps,
        innov,
        float(state[0]),
        float(state[1]),
        int(state[2]),
        [float(t) for t in state[3:]],
    )


def simulate_physics(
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


def bias_retention(poles: np.ndarray, q: np.ndarray, r: float) -> float:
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


def process_noise(poles: np.ndarray, r: float, retention: float) -> np.ndarray:
    """Process-noise variances ``s (1 - p_i²) r`` with ``s`` set so that the
    steady-state filter keeps ``retention`` of a persistent bias (bisection)."""
    if poles.size == 0:
        return np.zeros(0)
    shape = (1.0 - poles**2) * r
    if retention >= 1.0:
        return np.zeros_like(shape)
    lo, hi = -12.0, 6.0
    if bias_retention(poles, shape * 10**lo, r) < retention:
        return shape * 10**lo
    if bias_retention(poles, shape * 10**hi, r) >= retention:
        return shape * 10**hi
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if bias_retention(poles, shape * 10**mid, r) >= retention:
            lo = mid
        else:
            hi = mid
    return shape * 10**lo


def robust_noise(r: np.ndarray) -> float:
    """White-noise std from the first differences (insensitive to slow model error)."""
    diff = np.diff(r)
    if diff.size < 2:
        return float(np.std(r)) or 1e-12
    mad = float(np.median(np.abs(diff - np.median(diff))))
    sd = mad / 0.6744897501960817 / math.sqrt(2.0)
    if sd <= 0:
        sd = float(np.std(diff)) / math.sqrt(2.0)
    return max(sd, 1e-12)
