"""Limits of the Kalman detector by run-level cross-validation.

:class:`Calibration` holds the steps of :meth:`KalmanMonitor.fit
<faultwatch.kalman.KalmanMonitor.fit>` after the identification (see
:mod:`faultwatch.kalman` steps 4 and 5): the measurement and process noise of
each output, the equilibrium check of a physics-shaped output, the
cross-validated innovations (each fold filtered cold by the model refitted
without it), the regional spreads, the MEWMA covariance, the limit and its
margin, the release level and the CUSUM hold level. It is a base class of
:class:`~faultwatch.kalman.KalmanMonitor` and sets its fitted limits
(``precision_``, ``limit_``, ``release_``, ``margin_``, ``cusum_level_``, ...).

May import: NumPy, SciPy, :mod:`faultwatch.alarms`, :mod:`faultwatch.sequential`,
:mod:`faultwatch.kalman.kernels`, :mod:`faultwatch.kalman.model`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.signal import lfilter

from ..alarms import hysteresis
from ..sequential import cusum, mewma, quadratic_form
from .kernels import lowpass_regressor, process_noise, robust_noise
from .model import FIR_MAX, OutputModel

__all__ = ["Calibration"]


class Calibration:
    """Calibration steps of :class:`~faultwatch.kalman.KalmanMonitor`."""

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
            m.noise = robust_noise(resid[:, j])
            if m.kind == "physics":
                driver = self.models_[m.driver]
                m.rho_tau = max(float(np.max(driver.taus, initial=1.0)), 1.0)
                self._fit_equilibrium(m, j, runs)
                pole = self._physics_pole(m, float(np.median(y_all[:, j])))
                m.q = process_noise(np.array([pole]), m.noise**2, float(self.retention))
            else:
                m.q = process_noise(m.poles, m.noise**2, float(self.retention))
        # cross-validated innovations: each fold filtered cold by a model fitted
        # without it
        segments, inside = self._oof_innovations(runs, folds)
        lam = float(self.lam)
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

    def _fit_equilibrium(self, m: OutputModel, j: int, runs) -> None:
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
            a = hysteresis(
                t > limit, ends, on_delay=self._on_delay(), off_delay=self._off_delay()
            )[0]
            alarms += int(a.sum())
            total += t.size
        return alarms / max(total, 1)

    def _oof_innovations(self, runs, folds) -> list[np.ndarray]:
        """Whitened innovations of each fold, filtered from a cold start by the model
        refitted (same structure) on the other folds."""
        n_folds = max(f for rf in folds for _, _, f in rf) + 1
        full_models = [OutputModel.from_dict(m.to_dict()) for m in self.models_]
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
                    self._z(u), np.repeat(self._z(start[None, :]), FIR_MAX, 0)
                )[:, : (n_fir - 1) * len(self.plant_index_)]
                cols = [np.ones((u.shape[0], 1)), lagged, firx]
                for p in m.poles:
                    cols.append(lowpass_regressor(phi[:, sel], float(p), phi0[sel]))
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
        memory = int(np.ceil(5.0 / float(self.lam) + 5.0 * max(taus, default=0.0)))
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
                            OutputModel.from_dict({**m.to_dict(), "theta": th.tolist()})
                        )
                        continue
                    G, h = grams[j]
                    w = self._solve(G.sum(axis=0) - G[f], h.sum(axis=0) - h[f])
                    c, d, fir, bmat = self._unpack(
                        w, m.basis, M, self._n_fir(m), m.taus.size
                    )
                    fold_models.append(
                        OutputModel(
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
                    state = self._initial_state(u[a], y[a])
                    eps = self._filter(u[a:b], y[a:b], state).eps
                finally:
                    self.models_ = full_models
                segments.append(eps)
        return segments, inside
