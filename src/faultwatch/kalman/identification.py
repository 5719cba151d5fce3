"""Model identification from fault-free runs (the fitting half of the Kalman detector).

:class:`Identification` holds the steps of :meth:`KalmanMonitor.fit
<faultwatch.kalman.KalmanMonitor.fit>` that choose and fit one output-error model
per output (see :mod:`faultwatch.kalman` step 1): the cross-validation folds,
the grid of time constants, the candidate hinge sets and FIR lengths, the Gram
matrices of every candidate column, the greedy choice of the poles, the
physics-shaped alternative and the start of each run. It is a base class of
:class:`~faultwatch.kalman.KalmanMonitor` and works on its fitted attributes
(``plant_index_``, ``knots_``, ``output_range_``; it sets ``models_``,
``starts_`` and ``cv_``).

May import: NumPy, :mod:`faultwatch.hinge`, :mod:`faultwatch.kalman.kernels`,
:mod:`faultwatch.kalman.model`.
"""

from __future__ import annotations

import math

import numpy as np

from .kernels import lowpass_regressor, simulate_physics
from .model import FIR_CHOICES, FIR_MAX, OutputModel

__all__ = ["Identification"]


class Identification:
    """Identification steps of :class:`~faultwatch.kalman.KalmanMonitor`."""

    def _fir_regressors(self, z: np.ndarray, history: np.ndarray) -> np.ndarray:
        """Columns ``z(k - l)`` for lags l = 2..FIR_MAX (blocks of inputs), with the
        ``FIR_MAX`` rows before the record in ``history`` (oldest first)."""
        L = FIR_MAX
        full = np.vstack([history, z])
        n, m = z.shape
        out = np.empty((n, (L - 1) * m))
        for lag in range(2, L + 1):
            out[:, (lag - 2) * m : (lag - 1) * m] = full[L - lag : L - lag + n]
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
                self._fir_regressors(self._z(u), np.repeat(z0, FIR_MAX, 0))[rows]
            )
            for tau in taus:
                cols.append(
                    lowpass_regressor(phi, float(np.exp(-1.0 / tau)), phi0)[rows]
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
                        out = simulate_physics(sim[a:b, src], th, y[a, j], low, high)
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
            self.models_[j] = OutputModel(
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

    @staticmethod
    def _physics_pole(m: OutputModel, level: float) -> float:
        return 1.0 + 0.5 * float(m.theta[1]) / math.sqrt(max(level, m.floor))

    def _columns(
        self, k_taus: list[int], basis: np.ndarray, M: int, n_fir: int = 1
    ) -> np.ndarray:
        """Design columns: constant, lag-1 basis, FIR lags 2..n_fir of each input,
        then the low-passed basis of each chosen pole."""
        m = len(self.plant_index_)
        F = (FIR_MAX - 1) * m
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
        for n_fir in FIR_CHOICES:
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
                OutputModel(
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
        fir = np.zeros((FIR_MAX - 1, m))
        k = (n_fir - 1) * m
        fir[: n_fir - 1] = w[1 + sel.size : 1 + sel.size + k].reshape(n_fir - 1, m)
        off = 1 + sel.size + k
        b = np.zeros((nf, M))
        for i in range(nf):
            b[i, sel] = w[off + sel.size * i : off + sel.size * (i + 1)]
        return float(w[0]), d, fir, b

    @staticmethod
    def _n_fir(m: OutputModel) -> int:
        nz = (
            np.flatnonzero(np.any(m.fir != 0, axis=1))
            if m.fir.size
            else np.zeros(0, int)
        )
        return int(nz[-1]) + 2 if nz.size else 1

    def _choose_start(self, u: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The run starts at steady state of its first command, or at rest (input 0),
        whichever explains the first measured sample better."""
        span = np.maximum(self.output_range_[1] - self.output_range_[0], 1e-12)
        first = u[0].copy()
        rest = np.zeros_like(first)
        e_first = np.sum(((y[0] - self._steady_output(first)) / span) ** 2)
        e_rest = np.sum(((y[0] - self._steady_output(rest)) / span) ** 2)
        return rest if e_rest < e_first else first
