"""The Kalman filters of the detector: simulation, initial state and one chunk's pass.

:class:`Filtering` holds the scoring half of the models of
:class:`~faultwatch.kalman.KalmanMonitor` (see :mod:`faultwatch.kalman` step 3):
the steady output of a command, the open-loop simulation, the initial filter
state of a record, the closed-loop test, the memoryless equilibrium check of a
physics-shaped output, and :meth:`Filtering._filter`, which runs every output's
filter over a chunk and returns a :class:`~faultwatch.kalman.model.FilterResult`.
It is a base class of :class:`~faultwatch.kalman.KalmanMonitor` and reads its
fitted attributes (``models_``, ``output_range_``, ``plant_index_``).

May import: NumPy, SciPy, :mod:`faultwatch.alarms`,
:mod:`faultwatch.kalman.kernels`, :mod:`faultwatch.kalman.model`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.signal import lfilter

from ..alarms import run_lengths
from .kernels import (
    ekf_loop,
    fir_kernel,
    kalman_loop,
    loop_kernel,
    lowpass_regressor,
    rowdot,
    simulate_physics,
)
from .model import (
    AUX_COUNT,
    AUX_DOUBT,
    AUX_LOCK,
    AUX_QUIET,
    AUX_SMOOTH,
    FIR_MAX,
    FilterResult,
    KalmanState,
    OutputModel,
    aux_field,
)

__all__ = ["Filtering"]


class Filtering:
    """Filter steps of :class:`~faultwatch.kalman.KalmanMonitor`."""

    def _order(self) -> list[int]:
        """Outputs in filtering order: command-driven models before those they drive."""
        first = [j for j, m in enumerate(self.models_) if m.kind != "physics"]
        return first + [j for j, m in enumerate(self.models_) if m.kind == "physics"]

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
        fir_kernel(
            np.ascontiguousarray(full, dtype=np.float64),
            np.ascontiguousarray(fir, dtype=np.float64),
            FIR_MAX,
            out,
        )
        return out

    def _simulate(self, u: np.ndarray, start: np.ndarray) -> np.ndarray:
        """Open-loop (output-error) prediction of every output from the commands."""
        phi = self._phi(u)
        phi0 = self._phi(start[None, :])[0]
        lagged = np.vstack([phi0[None, :], phi[:-1]])
        z, z0 = self._z(u), np.repeat(self._z(start[None, :]), FIR_MAX, 0)
        out = np.empty((u.shape[0], len(self.models_)))
        steady = None
        for j in self._order():
            m = self.models_[j]
            if m.kind == "physics":
                if steady is None:
                    steady = self._steady_output(start)
                span = float(self.output_range_[1, j] - self.output_range_[0, j]) or 1.0
                out[:, j] = simulate_physics(
                    out[:, m.driver],
                    m.theta,
                    steady[j],
                    float(self.output_range_[0, j]) - span,
                    float(self.output_range_[1, j]) + span,
                )
                continue
            pred = m.c + rowdot(lagged, m.d) + self._fir_term(z, z0, m.fir)
            for i, p in enumerate(m.poles):
                pred = (
                    pred
                    + lowpass_regressor(
                        phi @ m.b[i][:, None], float(p), np.array([phi0 @ m.b[i]])
                    )[:, 0]
                )
            out[:, j] = pred
        return out

    def _initial_state(
        self, u0: np.ndarray, y0: np.ndarray | None = None
    ) -> KalmanState:
        """The filter's start: the steady state of the first command ``u0`` or,
        with ``rest_start`` and the first measured outputs ``y0`` closer to the
        plant at rest (the steady state of zero commands; distances in units of
        each output's training range, NaN outputs left out), the plant at rest
        with zero commands before the record: a record that starts from rest is
        then a step from rest, which the models know, instead of a jump of the
        state to a measurement far from the first command's steady state."""
        if (
            y0 is not None
            and self.rest_start
            and self._starts_at_rest(u0, np.asarray(y0, dtype=np.float64))
        ):
            u0 = np.zeros_like(u0)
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
            z_hist=[list(z0) for _ in range(FIR_MAX)],
        )

    def _starts_at_rest(self, u0: np.ndarray, y0: np.ndarray) -> bool:
        """Whether the first measured outputs are nearer the steady state of zero
        commands than that of the first command (range-scaled squared distance
        over the outputs measured)."""
        seen = np.isfinite(y0)
        if not seen.any() or not np.any(u0 != 0):
            return False
        low, high = self.output_range_
        span = np.maximum(high - low, 1e-12)
        near_u0 = ((y0 - self._steady_output(u0)) / span)[seen]
        near_rest = ((y0 - self._steady_output(np.zeros_like(u0))) / span)[seen]
        return bool(np.sum(near_rest**2) < np.sum(near_u0**2))

    def _filter(
        self,
        u: np.ndarray,
        y: np.ndarray,
        state: KalmanState,
        skip: np.ndarray | None = None,
    ) -> FilterResult:
        """Whitened innovations of every output; the new filter part of the state.
        ``skip`` (n, outputs): measurements that are missing (predicted only; ``y``
        holds a stand-in value there, which only the innovation reported for it
        and the auxiliary low-passes see)."""
        phi = self._phi(u)
        lagged = np.vstack([np.asarray(state.phi_last)[None, :], phi[:-1]])
        z = self._z(u)
        history = np.asarray(state.z_hist, dtype=np.float64).reshape(FIR_MAX, -1)
        z_hist = np.vstack([history, z])[-FIR_MAX:].tolist()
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
                # one it agrees with (ekf_kernel), and that one continues after
                locked = np.abs(eps[:, m.driver]) > float(self.protect)
                need = int(np.ceil(3.0 * m.rho_tau))
                quiet = run_lengths(
                    ~locked, int(aux_field(state.aux[j], AUX_QUIET, 10**9))
                )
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
                carry = int(aux_field(state.aux[j], AUX_COUNT, 0))
                # consistent: within the band the filter could not protect anyway
                band = max(3.0 * m.rho_scale, float(self.protect) * m.noise)
                anchor = normal & (np.abs(rho) <= band)
                e, r, x1, P1, count, doubt = ekf_loop(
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
                    [*state.aux[j][AUX_DOUBT], *state.aux[j][AUX_LOCK]],
                    math.exp(-1.0 / m.rho_tau),
                    -1.0 if self.step_hold is None else float(self.step_hold) * band,
                )
                last_quiet = (
                    float(quiet[-1])
                    if quiet.size
                    else aux_field(state.aux[j], AUX_QUIET, 10**9)
                )
                aux[j] = [*lp, float(count), *doubt[:6], last_quiet, *doubt[6:]]
                eps[:, j] = e
                innov[:, j] = r
                xs[j] = [x1]
                Ps[j] = [[P1]]
                continue
            poles = m.poles
            base = m.c + rowdot(lagged, m.d) + self._fir_term(z, history, m.fir)
            drive = (
                np.column_stack([rowdot(phi, m.b[i]) for i in range(poles.size)])
                * (1.0 - poles)[None, :]
                if poles.size
                else np.zeros((phi.shape[0], 0))
            )
            e, r, x, P, g = kalman_loop(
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
                aux_field(state.aux[j], AUX_SMOOTH, 0.0),
                float(self.lam),
                self._smooth_gate(),
            )
            aux[j] = [g]
            eps[:, j] = e
            innov[:, j] = r
            xs[j] = x
            Ps[j] = P
        return FilterResult(eps, innov, xs, Ps, phi[-1].tolist(), aux, loop, z_hist)

    def _smooth_gate(self) -> float:
        """Largest |EWMA of the whitened innovation| at which an identified
        output's measurement update is still done (``smooth_protect`` times the
        EWMA's spread on white noise, ``sqrt(λ / (2 - λ))``)."""
        if self.smooth_protect is None:
            return math.inf
        lam = float(self.lam)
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
        loop_kernel(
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
        m: OutputModel, level: np.ndarray, feed: np.ndarray, aux: list[float]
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
