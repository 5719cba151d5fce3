"""PCA monitoring model, thesis section 3.2.

:class:`PCAMonitor` learns normal operation from training data (autoscaling,
covariance, eigen-decomposition, number of components, control limits) and scores
new samples with Hotelling's T² and Q, against fixed or time-varying thresholds.
It is fitted from data or from merged moments (:meth:`PCAMonitor.fit_moments`,
the partitioned-fit hook of :class:`~faultwatch._base.Detector`); rows with
missing values are scored by :mod:`faultwatch.pca_missing`.
:func:`fit_from_batches` fits one from an iterable of row batches, in one pass.

May import: NumPy, pandas, :mod:`faultwatch._kernels`, :mod:`faultwatch._base`,
:mod:`faultwatch._validation`, :mod:`faultwatch.alarms`,
:mod:`faultwatch.components`, :mod:`faultwatch.exceptions`,
:mod:`faultwatch.moments` (the batch moments of :func:`fit_from_batches`),
:mod:`faultwatch.pca_missing`, :mod:`faultwatch.stats`,
:mod:`faultwatch.thresholds`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from . import _kernels, pca_missing
from . import components as _components
from ._base import (
    Detector,
    Result,
    as_runs,
    check_columns,
    check_moments_plan,
    register_detector,
)
from ._validation import as_named_array, check_array, check_is_fitted
from .alarms import combine_alarms
from .exceptions import DataError
from .moments import Moments, batch_moments, merge_moments
from .stats import adaptive_z, hotelling_t2, spe, spe_limit, t2_limit
from .thresholds import (
    DEFAULT_MIN_PERIODS,
    DEFAULT_WINDOW,
    THRESHOLD_KINDS,
    ScalarWindow,
    WindowState,
    scalar_threshold,
    time_varying_threshold,
)

__all__ = ["MonitorState", "PCAMonitor", "PCARowScorer", "fit_from_batches"]

#: Ways to combine the T² and Q alarms (see :func:`faultwatch.alarms.combine_alarms`).
ALARM_RULES = ("t2", "q", "either", "both")


@dataclass
class MonitorState:
    """What a stream carries between chunks: the two thresholds' window states."""

    t2: WindowState | None = None
    q: WindowState | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {
            "t2": None if self.t2 is None else self.t2.to_dict(),
            "q": None if self.q is None else self.q.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MonitorState:
        """Inverse of :meth:`to_dict`."""
        return cls(
            t2=None if data.get("t2") is None else WindowState.from_dict(data["t2"]),
            q=None if data.get("q") is None else WindowState.from_dict(data["q"]),
        )


#: Earlier name of :class:`faultwatch.Result` for PCA results (kept one release).


#: Rows per block of the fit's scatter matrix (each block centred in a reused,
#: cache-sized buffer and added by one BLAS product).
_SCATTER_BLOCK_ROWS = 1024


def _mean_and_scatter(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and scatter ``Σ (x - x̄)(x - x̄)ᵀ`` of ``X`` in one pass, no copy of ``X``.

    Each block is centred on its own mean (the compiled kernel
    :func:`faultwatch._kernels.center_block`, one read of the rows) and its
    scatter added by one symmetric BLAS product; the blocks merge exactly
    (``S = Σ_b S_b + Σ_b n_b (x̄_b - x̄)(x̄_b - x̄)ᵀ``, Chan, Golub and LeVeque
    1979), as precise as centring on the overall mean first. NaN/inf are not
    checked: they make the result non-finite.
    """
    X = np.ascontiguousarray(X, dtype=np.float64)
    n, m = X.shape
    rows = _SCATTER_BLOCK_ROWS
    n_blocks = -(-n // rows)
    means = np.empty((n_blocks, m))
    counts = np.empty(n_blocks)
    buffer = np.empty((min(rows, n), m))
    part = np.empty((m, m))
    scatter = np.zeros((m, m))
    with np.errstate(invalid="ignore", over="ignore"):  # NaN/inf: the caller checks
        for b, lo in enumerate(range(0, n, rows)):
            hi = min(n, lo + rows)
            _kernels.center_block(X, lo, hi, means[b], buffer)
            counts[b] = hi - lo
            centred = buffer[: hi - lo]
            np.matmul(centred.T, centred, out=part)
            scatter += part
        mean = counts @ means / n
        shift = means - mean
        scatter += (shift.T * counts) @ shift
    return mean, scatter


def _flip_signs(vectors: np.ndarray) -> np.ndarray:
    """Make the largest-magnitude entry of each eigenvector positive (deterministic)."""
    rows = np.argmax(np.abs(vectors), axis=0)
    signs = np.sign(vectors[rows, np.arange(vectors.shape[1])])
    signs[signs == 0] = 1.0
    return vectors * signs


@register_detector
class PCAMonitor(Detector):
    """Principal component monitoring with T² and Q, thesis section 3.2.

    Parameters
    ----------
    n_components : int or str, default "cpv"
        An explicit number, or a rule: ``"cpv"`` (3.8), ``"broken-stick"`` (3.30),
        ``"variance-0.7"`` / ``"variance-1.0"`` (size of variance, 3.31),
        ``"press"`` (cross-validation, 3.27–3.29), ``"aic"`` or ``"bic"``
        (information criteria of probabilistic PCA).
    cpv_target : float, default 0.90
        Target of the CPV rule.
    confidence : float, default 0.99
        Confidence ``1 - α`` of the fixed limits T_α (3.11) and Q_α (3.13).
    q_limit_method : {"jackson-mudholkar", "box"}
        How Q_α is computed.
    press_groups : int, default 7
        Cross-validation groups of the PRESS rule.
    threshold : {"fixed", "adaptive", "combined", "vsa"}, default "fixed"
        Default threshold of :meth:`evaluate` (thesis 3.21, 3.22, 3.24).
    window : int, default 200
        Moving-window length (samples) of the time-varying thresholds.
    adaptive_confidence : float, default 0.97
        ``1 - α`` giving ``z = Φ⁻¹(1 - α/2)`` (3.20); 0.97 gives the thesis' 2.17.
    alarm_rule : {"t2", "q", "either", "both"}, default "either"
        Which statistic raises :attr:`Result.alarm`.

    Attributes
    ----------
    mean_, scale_ : ndarray of shape (m,)
        Training mean and standard deviation (``ddof=1``), the thesis' step 1.
    eigenvalues_ : ndarray of shape (m,)
        Eigenvalues of the correlation matrix (3.6)–(3.7), decreasing.
    loadings_ : ndarray of shape (m, m)
        All eigenvectors as columns, signs fixed.
    n_components_ : int
        Retained components ``a``.
    cpv_ : ndarray of shape (m,)
        Cumulative percent variance (as a fraction) for 1..m components.
    t2_limit_, q_limit_ : float
        Fixed limits.
    n_samples_, n_features_in_ : int
    feature_names_in_ : ndarray of str
        Variable names (``x0, x1, ...`` when fitted on an array).

    Examples
    --------
    >>> import numpy as np
    >>> from faultwatch import PCAMonitor
    >>> rng = np.random.default_rng(0)
    >>> latent = rng.normal(size=(500, 1))
    >>> X = np.hstack([latent, 2 * latent]) + 0.1 * rng.normal(size=(500, 2))
    >>> monitor = PCAMonitor(n_components=1).fit(X)
    >>> result = monitor.evaluate(X + [0.0, 1.0])
    >>> bool(result.alarm_q.mean() > 0.9)
    True
    """

    def __init__(
        self,
        n_components: int | str = "cpv",
        *,
        cpv_target: float = 0.90,
        confidence: float = 0.99,
        q_limit_method: str = "jackson-mudholkar",
        press_groups: int = 7,
        threshold: str = "fixed",
        window: int = DEFAULT_WINDOW,
        adaptive_confidence: float = 0.97,
        alarm_rule: str = "either",
    ) -> None:
        self.n_components = n_components
        self.cpv_target = cpv_target
        self.confidence = confidence
        self.q_limit_method = q_limit_method
        self.press_groups = press_groups
        self.threshold = threshold
        self.window = window
        self.adaptive_confidence = adaptive_confidence
        self.alarm_rule = alarm_rule

    method = "pca"
    state_type = MonitorState
    fitted_attribute = "loadings_"
    blame_methods = ("rbc-q", "rbc-t2", "q", "t2", "t2-thesis", "ratio")

    # -- input handling -------------------------------------------------------
    def _input(
        self, X: object, *, reset: bool, finite: bool = True
    ) -> tuple[np.ndarray, pd.Index | None]:
        names = None if reset else list(self.feature_names_in_)
        array, index, names = as_named_array(X, names, finite=finite)
        if reset:
            self.feature_names_in_ = np.asarray(names, dtype=object)
        return array, index  # type: ignore[return-value]

    def _check_finite(self, array: np.ndarray) -> None:
        """Raise the usual :class:`DataError` if ``array`` holds NaN or inf (after
        a kernel's result was not finite: the data checked only then)."""
        check_array(array, feature_names=list(self.feature_names_in_))

    # -- fitting ----------------------------------------------------------------
    def fit(self, X: object, y: object = None) -> PCAMonitor:
        """Learn the model of normal operation from training data.

        Parameters
        ----------
        X : array-like or DataFrame of shape (n_samples, n_features), or a list
            Fault-free training data: one run, or a list of runs with the same
            variables (PCA is static, so the runs are pooled).
        y : ignored

        Returns
        -------
        self

        Raises
        ------
        DataError
            NaN/inf, a constant variable, too few samples or variables, or more
            components than the data allow.
        """
        runs = as_runs(X)
        if len(runs) > 1:
            if all(isinstance(r, pd.DataFrame) for r in runs):
                names = [str(c) for c in runs[0].columns]
                for number, run in enumerate(runs[1:], start=1):
                    check_columns(
                        [str(c) for c in run.columns], names, source=f"run {number}"
                    )
                X = pd.concat([r[names] for r in runs], ignore_index=True)
            else:
                X = np.vstack([check_array(r, name="run") for r in runs])
        else:
            X = runs[0]
        X, _ = self._input(X, reset=True, finite=False)
        n, m = X.shape
        self._check_shape(n, m)
        mean, scatter = _mean_and_scatter(X)
        if not (np.isfinite(mean).all() and np.isfinite(scatter).all()):
            self._check_finite(X)
            raise DataError(
                "The training data are too large to square in float64 (the scatter "
                "matrix overflows); rescale the variables."
            )
        return self._fit_moments(mean, scatter, n, data=X)

    def fit_moments(
        self,
        mean: np.ndarray,
        scatter: np.ndarray,
        n_samples: int,
        *,
        feature_names: Sequence[str] | None = None,
    ) -> PCAMonitor:
        """Fit from the mean and the scatter matrix instead of the data.

        For data larger than memory: accumulate ``mean`` and
        ``scatter = Σ (x - mean)(x - mean)ᵀ`` over batches (Chan et al. merging,
        :func:`faultwatch.moments.merge_moments`) and fit here; the model
        equals the in-memory fit. The PRESS rule needs the data and is refused.

        Parameters
        ----------
        mean : ndarray of shape (m,)
        scatter : ndarray of shape (m, m)
        n_samples : int
        feature_names : sequence of str, optional

        Returns
        -------
        self
        """
        mean = np.asarray(mean, dtype=np.float64)
        scatter = np.asarray(scatter, dtype=np.float64)
        m = mean.size
        if scatter.shape != (m, m) or not np.isfinite(scatter).all():
            raise DataError(
                f"scatter must be a finite ({m}, {m}) matrix; got shape "
                f"{scatter.shape}."
            )
        names = (
            list(feature_names)
            if feature_names is not None
            else [f"x{i}" for i in range(m)]
        )
        if len(names) != m:
            raise DataError(f"{len(names)} feature names for {m} variables.")
        self.feature_names_in_ = np.asarray([str(v) for v in names], dtype=object)
        self._check_shape(int(n_samples), m)
        if self.n_components == "press":
            raise DataError(
                "The PRESS rule cross-validates on the data itself, so it cannot be "
                "used when fitting from moments; choose another n_components rule."
            )
        return self._fit_moments(mean, scatter, int(n_samples), data=None)

    # -- the partitioned-fit hook (Detector.partitioned_fit) -------------------------
    partitioned_fit = "moments"

    def moments_plan(self) -> tuple[str, int, int]:
        """PCA is fitted from the moments of the rows: ``("rows", 0, 0)``."""
        return "rows", 0, 0

    def fit_run_moments(self, moments: Any) -> PCAMonitor:
        """Fit from merged :class:`~faultwatch.moments.RunMoments` of kind
        ``"rows"`` (:meth:`fit_moments` of their rows); returns self.

        Raises
        ------
        DataError
            Moments of another kind, no rows, or the reasons of :meth:`fit_moments`.
        """
        check_moments_plan(self, moments)
        rows = moments.rows
        return self.fit_moments(
            rows.mean, rows.scatter, rows.n, feature_names=list(moments.names)
        )

    def _check_shape(self, n: int, m: int) -> None:
        names = list(self.feature_names_in_)
        if m < 2:
            raise DataError(
                f"PCA monitoring needs at least 2 variables; got {m} ({names})."
            )
        if n < 3:
            raise DataError(f"Training data has {n} sample(s); at least 3 are needed.")

    def _fit_moments(
        self, mean: np.ndarray, scatter: np.ndarray, n: int, data: np.ndarray | None
    ) -> PCAMonitor:
        names = list(self.feature_names_in_)
        m = mean.size
        scale = np.sqrt(np.maximum(np.diag(scatter), 0.0) / (n - 1))
        constant = scale <= 1e-12 * np.maximum(1.0, np.abs(mean))
        if constant.any():
            bad = [names[i] for i in np.flatnonzero(constant)]
            raise DataError(
                f"Variable(s) {bad} are constant in the training data, so they cannot "
                "be autoscaled. Remove them (the CLI's --drop-constant does this)."
            )
        # (3.6): covariance of the autoscaled data, i.e. the correlation matrix
        covariance = scatter / (n - 1) / np.outer(scale, scale)
        eigenvalues, vectors = np.linalg.eigh(covariance)  # (3.7)
        order = np.argsort(eigenvalues)[::-1]
        eigenvalues = np.maximum(eigenvalues[order], 0.0)
        vectors = _flip_signs(vectors[:, order])
        self.mean_ = mean
        self.scale_ = scale
        self.eigenvalues_ = eigenvalues
        self.loadings_ = vectors
        self.n_samples_ = n
        self.n_features_in_ = m
        self.cpv_ = _components.cumulative_percent_variance(eigenvalues)
        self.n_components_ = self._choose_components(data, eigenvalues, n, m)
        self._set_limits()
        return self

    def _choose_components(
        self, X: np.ndarray | None, eigenvalues: np.ndarray, n: int, m: int
    ) -> int:
        rule = self.n_components
        if isinstance(rule, bool):
            raise DataError(
                f"n_components must be an int or a rule name; got {rule!r}."
            )
        if isinstance(rule, int | np.integer):
            a = int(rule)
            max_a = min(m - 1, n - 2)
            if not 1 <= a <= max_a:
                raise DataError(
                    f"n_components={a} is more than the data allow: with {m} "
                    f"variables and {n} samples it must lie in [1, {max_a}] "
                    "(at least one residual direction for Q, and n > a + 1)."
                )
            return a
        if rule == "cpv":
            a = _components.n_components_cpv(eigenvalues, self.cpv_target)
        elif rule == "broken-stick":
            a = _components.n_components_broken_stick(eigenvalues)
        elif rule == "variance-0.7":
            a = _components.n_components_size_of_variance(eigenvalues, 0.7)
        elif rule == "variance-1.0":
            a = _components.n_components_size_of_variance(eigenvalues, 1.0)
        elif rule == "press":
            a = _components.n_components_press(X, self.press_groups)
        elif rule in ("aic", "bic"):
            a = _components.n_components_aic(eigenvalues, n, rule)
        else:
            raise DataError(
                f"Unknown n_components rule {rule!r}; expected an int or one of "
                f"{_components.COMPONENT_RULES}."
            )
        return int(min(a, n - 2))

    def _set_limits(self) -> None:
        a = self.n_components_
        self.t2_limit_ = t2_limit(a, self.n_samples_, self.confidence)
        self.q_limit_ = spe_limit(
            self.eigenvalues_[a:], self.confidence, self.q_limit_method
        )

    @property
    def components_(self) -> np.ndarray:
        """Retained loadings as rows, shape (a, m) (scikit-learn's layout)."""
        check_is_fitted(self, "loadings_")
        return self.loadings_[:, : self.n_components_].T

    @property
    def explained_variance_ratio_(self) -> np.ndarray:
        """Share of the total variance of each component, shape (m,)."""
        check_is_fitted(self, "eigenvalues_")
        return self.eigenvalues_ / self.eigenvalues_.sum()

    # -- scoring ----------------------------------------------------------------
    def scale(self, X: object) -> np.ndarray:
        """Autoscale ``X`` with the training mean and standard deviation."""
        check_is_fitted(self, "loadings_")
        array, _ = self._input(X, reset=False)
        return (array - self.mean_) / self.scale_

    def transform(self, X: object) -> np.ndarray:
        """Scores ``t = z P̂`` of each sample, shape (n, a)."""
        return self.scale(X) @ self.loadings_[:, : self.n_components_]

    def statistics(self, X: object) -> tuple[np.ndarray, np.ndarray]:
        """T² (3.10) and Q (3.12) of each sample."""
        check_is_fitted(self, "loadings_")
        array, _ = self._input(X, reset=False, finite=False)
        return self._raw_statistics(array)

    #: Largest rows x variables x components of one block's matrix product:
    #: OpenBLAS runs a product below 4 x 65536 multiply-adds on one thread, and
    #: the block's three buffers stay in the core's cache.
    _BLOCK_WORK = 262_144

    def _block_rows(self) -> int:
        """Rows per scoring block (512 for 52 variables and 9 components)."""
        work = self.n_features_in_ * max(int(self.n_components_), 1)
        rows = self._BLOCK_WORK // work
        return int(min(512, max(16, 1 << max(rows, 1).bit_length() - 1)))

    def _projection(self) -> tuple[np.ndarray, ...]:
        """Contiguous float64 operands of the scoring kernel."""
        a = self.n_components_
        P = np.ascontiguousarray(self.loadings_[:, :a], dtype=np.float64)
        return (
            np.ascontiguousarray(self.mean_, dtype=np.float64),
            np.ascontiguousarray(1.0 / self.scale_, dtype=np.float64),
            P,
            np.ascontiguousarray(P.T),
            np.ascontiguousarray(1.0 / self.eigenvalues_[:a], dtype=np.float64),
        )

    def _raw_statistics(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """T² (3.10) and Q (3.12) of raw (unscaled) rows in one pass over ``X``.

        The formulas of :func:`~faultwatch.stats.hotelling_t2` and
        :func:`~faultwatch.stats.spe`, computed by the compiled kernel
        :func:`faultwatch._kernels.pca_block_statistics` on cache-sized blocks:
        centring and scaling in one pass into a reused buffer, the scores and
        the reconstruction by two single-threaded BLAS products, T² and Q from
        the buffers (tests compare it with the formulas). ``X`` need not have
        been checked for NaN/inf: a non-finite result raises the usual error.
        """
        X = np.ascontiguousarray(X, dtype=np.float64)
        n = X.shape[0]
        t2 = np.empty(n)
        q = np.empty(n)
        if n == 0:
            return t2, q
        mean, inv_scale, P, PT, inv_lam = self._projection()
        finite = _kernels.pca_block_statistics(
            X, mean, inv_scale, P, PT, inv_lam, self._block_rows(), t2, q
        )
        if not finite:
            self._check_finite(X)
        return t2, q

    def _statistics(self, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = self.n_components_
        scores = Z @ self.loadings_[:, :a]
        t2 = hotelling_t2(scores, self.eigenvalues_[:a])
        residuals = Z - scores @ self.loadings_[:, :a].T
        return t2, spe(residuals)

    def score_samples(self, X: object) -> np.ndarray:
        """Normality score (higher is more normal, as scikit-learn's detectors).

        ``-max(T²/T_α, Q/Q_α)``: below -1 the sample is outside a fixed limit.
        """
        t2, q = self.statistics(X)
        return -np.maximum(t2 / self.t2_limit_, q / self.q_limit_)

    def predict(self, X: object) -> np.ndarray:
        """+1 for samples inside both fixed limits, -1 otherwise (outlier
        convention)."""
        return np.where(self.score_samples(X) < -1.0, -1, 1)

    def evaluate(
        self,
        X: object,
        *,
        threshold: str | None = None,
        window: int | None = None,
        adaptive_confidence: float | None = None,
        alarm_rule: str | None = None,
        state: MonitorState | None = None,
        missing: str = "error",
    ) -> Result:
        """Statistics, thresholds and alarms of each sample of ``X``.

        Parameters
        ----------
        X : array-like or DataFrame of shape (n, m)
        threshold, window, adaptive_confidence, alarm_rule : optional
            Override the estimator's parameters of the same names.
        state : MonitorState, optional
            The ``state`` of the previous chunk's result, to continue a stream;
            chunked evaluation equals one call on the whole series.
        missing : {"error", "score"}, default "error"
            NaN cells stop with an error naming the row and variable, or each
            row is scored with the variables present (:meth:`missing_statistics`;
            rows with fewer than ``n_components_ + 1`` get ``scored`` False).

        Returns
        -------
        Result
        """
        check_is_fitted(self, "loadings_")
        if missing == "score":
            return self._evaluate_missing(
                X,
                threshold=threshold,
                window=window,
                adaptive_confidence=adaptive_confidence,
                alarm_rule=alarm_rule,
                state=state,
            )
        if missing != "error":
            raise DataError(f"missing must be 'error' or 'score'; got {missing!r}.")
        array, index = self._input(X, reset=False, finite=False)
        t2, q = self._raw_statistics(array)
        return self.evaluate_statistics(
            t2,
            q,
            threshold=threshold,
            window=window,
            adaptive_confidence=adaptive_confidence,
            alarm_rule=alarm_rule,
            state=state,
            index=index,
        )

    def _scoring_settings(
        self,
        threshold: str | None,
        window: int | None,
        adaptive_confidence: float | None,
        alarm_rule: str | None,
    ) -> tuple[str, str, int, float]:
        """The threshold kind, alarm rule, window and z (3.20) of one scoring call:
        each argument given, else the fitted model's parameter."""
        kind = self.threshold if threshold is None else threshold
        if kind not in THRESHOLD_KINDS:
            raise DataError(
                f"Unknown threshold {kind!r}; expected one of {THRESHOLD_KINDS}."
            )
        rule = self.alarm_rule if alarm_rule is None else alarm_rule
        confidence = (
            self.adaptive_confidence
            if adaptive_confidence is None
            else adaptive_confidence
        )
        w = self.window if window is None else window
        return kind, rule, w, adaptive_z(confidence)

    def evaluate_statistics(
        self,
        t2: np.ndarray,
        q: np.ndarray,
        *,
        threshold: str | None = None,
        window: int | None = None,
        adaptive_confidence: float | None = None,
        alarm_rule: str | None = None,
        state: MonitorState | None = None,
        index: pd.Index | None = None,
    ) -> Result:
        """Thresholds and alarms for precomputed T² and Q (see :meth:`evaluate`)."""
        check_is_fitted(self, "loadings_")
        kind, rule, w, z = self._scoring_settings(
            threshold, window, adaptive_confidence, alarm_rule
        )
        state = MonitorState() if state is None else state
        t2_thr = time_varying_threshold(
            t2, self.t2_limit_, kind=kind, window=w, z=z, state=state.t2
        )
        q_thr = time_varying_threshold(
            q, self.q_limit_, kind=kind, window=w, z=z, state=state.q
        )
        alarm_t2 = t2 > t2_thr.threshold
        alarm_q = q > q_thr.threshold
        return Result(
            statistics={"t2": t2, "q": q},
            limits={"t2": t2_thr.threshold, "q": q_thr.threshold},
            exceed={"t2": alarm_t2, "q": alarm_q},
            alarm=combine_alarms({"t2": alarm_t2, "q": alarm_q}, rule),
            rule=rule,
            state=MonitorState(t2=t2_thr.state, q=q_thr.state),
            index=index,
            threshold=kind,
        )

    # -- rows with missing values (faultwatch.pca_missing) ----------------------------
    supports_missing = True
    rows_independent = True

    def missing_statistics(
        self, X: object
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """T², Q and their fixed limits for rows with missing values.

        Each row is scored from the variables present by the conditional mean
        of its scores (trimmed score regression, Arteaga & Ferrer 2002; see
        :func:`faultwatch.pca_missing.missing_statistics`); a complete row gets
        exactly (3.10), (3.12) and the model's limits.

        Parameters
        ----------
        X : array-like or DataFrame of shape (n, m)
            May hold NaN (missing values); not inf.

        Returns
        -------
        t2, q, t2_limit, q_limit : ndarray of shape (n,)
            NaN for rows not scored.
        scored : ndarray of bool, shape (n,)
        """
        check_is_fitted(self, "loadings_")
        array, _ = pca_missing.missing_input(X, self.feature_names_in_)
        return pca_missing.missing_statistics(self, array, self._raw_statistics)

    def _evaluate_missing(
        self,
        X: object,
        *,
        threshold: str | None,
        window: int | None,
        adaptive_confidence: float | None,
        alarm_rule: str | None,
        state: MonitorState | None,
    ) -> Result:
        """:meth:`evaluate` with ``missing="score"``
        (:func:`faultwatch.pca_missing.evaluate_missing`)."""
        array, index = pca_missing.missing_input(X, self.feature_names_in_)
        settings = self._scoring_settings(
            threshold, window, adaptive_confidence, alarm_rule
        )
        state = MonitorState() if state is None else state
        return pca_missing.evaluate_missing(
            self, array, index, self._raw_statistics, settings, state
        )

    # -- blame ------------------------------------------------------------------
    def blame(
        self,
        X: object,
        *,
        state: MonitorState | None = None,
        method: str | None = None,
        reference: object = None,
    ) -> pd.DataFrame:
        """Contribution of each variable to each sample's statistics.

        Parameters
        ----------
        X : array-like or DataFrame of shape (n, m)
        state : ignored
            PCA is static; accepted for the protocol.
        method : str, optional
            ``"rbc-q"`` (reconstruction-based contributions to Q, the default
            unless ``alarm_rule="t2"``), ``"rbc-t2"``, ``"q"`` (squared
            residuals), ``"t2"`` (complete decomposition), ``"t2-thesis"`` or
            ``"ratio"`` (residual-variance ratio 3.25-3.26, needs ``reference``).
        reference : array-like, optional
            Normal data for ``"ratio"`` (the training data).

        Returns
        -------
        DataFrame of shape (n, m)
            Columns are the variables. For ``"ratio"`` one row.
        """
        from . import contributions as contrib

        if method is None:
            method = "rbc-t2" if self.alarm_rule == "t2" else "rbc-q"
        Z, P, lam = self.contribution_inputs(X)
        if method == "rbc-q":
            values = contrib.reconstruction_contributions(Z, P, lam, index="spe")
        elif method == "rbc-t2":
            values = contrib.reconstruction_contributions(Z, P, lam, index="t2")
        elif method == "q":
            values = contrib.spe_contributions(Z, P)
        elif method == "t2":
            values = contrib.t2_contributions(Z, P, lam, method="complete")
        elif method == "t2-thesis":
            values = contrib.t2_contributions(Z, P, lam, method="thesis")
        elif method == "ratio":
            if reference is None:
                raise DataError("The 'ratio' contributions need normal reference data.")
            Z_ref, _, _ = self.contribution_inputs(reference)
            values = contrib.residual_variance_ratio(Z, Z_ref, P)
        else:
            raise DataError(
                f"Unknown contribution method {method!r}; expected one of "
                f"{self.blame_methods}."
            )
        values = np.atleast_2d(np.asarray(values, dtype=np.float64))
        return pd.DataFrame(values, columns=self.variables_)

    def row_scorer(self) -> PCARowScorer:
        """The single-row fast path of the online monitor (same numbers)."""
        self.check_fitted()
        return PCARowScorer(self)

    def summary(self) -> str:
        """One line describing the fitted model."""
        self.check_fitted()
        return (
            f"PCA on {self.n_features_in_} variables and {self.n_samples_} samples: "
            f"{self.n_components_} component(s), T2 limit {self.t2_limit_:.4g}, "
            f"Q limit {self.q_limit_:.4g}"
        )

    # -- persistence ------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Parameters and fitted arrays as plain JSON-able data."""
        check_is_fitted(self, "loadings_")
        return {
            "params": self.get_params(),
            "variables": [str(v) for v in self.feature_names_in_],
            "n_samples": int(self.n_samples_),
            "n_components": int(self.n_components_),
            "mean": self.mean_.tolist(),
            "scale": self.scale_.tolist(),
            "eigenvalues": self.eigenvalues_.tolist(),
            "loadings": self.loadings_.tolist(),
            "t2_limit": float(self.t2_limit_),
            "q_limit": float(self.q_limit_),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PCAMonitor:
        """Rebuild a fitted monitor from :meth:`to_dict` output."""
        monitor = cls(**data["params"])
        m = len(data["variables"])
        monitor.feature_names_in_ = np.asarray(data["variables"], dtype=object)
        monitor.n_features_in_ = m
        monitor.n_samples_ = int(data["n_samples"])
        monitor.n_components_ = int(data["n_components"])
        monitor.mean_ = np.asarray(data["mean"], dtype=np.float64).reshape(m)
        monitor.scale_ = np.asarray(data["scale"], dtype=np.float64).reshape(m)
        monitor.eigenvalues_ = np.asarray(
            data["eigenvalues"], dtype=np.float64
        ).reshape(m)
        monitor.loadings_ = np.asarray(data["loadings"], dtype=np.float64).reshape(m, m)
        monitor.cpv_ = _components.cumulative_percent_variance(monitor.eigenvalues_)
        monitor.t2_limit_ = float(data["t2_limit"])
        monitor.q_limit_ = float(data["q_limit"])
        arrays = (
            monitor.mean_,
            monitor.scale_,
            monitor.eigenvalues_,
            monitor.loadings_,
        )
        if not (
            all(np.isfinite(a).all() for a in arrays)
            and (monitor.scale_ > 0).all()
            and (monitor.eigenvalues_ >= 0).all()
            and (monitor.eigenvalues_[: max(monitor.n_components_, 0)] > 0).all()
            and 1 <= monitor.n_components_ < m
            and monitor.n_samples_ > monitor.n_components_ + 1
            and monitor.t2_limit_ > 0
            and monitor.q_limit_ > 0
        ):
            raise ValueError(
                "PCAMonitor arrays out of range (a scale or limit not positive, a "
                "non-finite number, or an impossible number of components)"
            )
        return monitor

    def contribution_inputs(
        self, X: object, rows: Sequence[int] | slice | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Autoscaled rows, retained loadings and eigenvalues for contribution
        kernels."""
        Z = self.scale(X)
        if rows is not None:
            Z = Z[rows]
        a = self.n_components_
        return Z, self.loadings_[:, :a], self.eigenvalues_[:a]


class PCARowScorer:
    """Score one row at a time with a fitted :class:`PCAMonitor`, fast.

    The projection matrices are prepared once, a row is scored with a handful of
    small NumPy calls, and the moving windows of the time-varying thresholds are
    :class:`~faultwatch.thresholds.ScalarWindow` objects updated in plain
    floats with the same block-aligned arithmetic as the batch path, so
    :meth:`score` gives the numbers of ``monitor.evaluate`` on the same stream.

    Use :meth:`start` with a :class:`MonitorState` (or None), then :meth:`score`
    row by row, and :meth:`state` to take the state back.
    """

    def __init__(self, monitor: PCAMonitor) -> None:
        a = int(monitor.n_components_)
        self.mean = np.ascontiguousarray(monitor.mean_, dtype=np.float64)
        self.scale = np.ascontiguousarray(monitor.scale_, dtype=np.float64)
        self.loadings = np.ascontiguousarray(monitor.loadings_[:, :a])
        self.loadings_t = np.ascontiguousarray(self.loadings.T)
        self.eigenvalues = np.ascontiguousarray(monitor.eigenvalues_[:a])
        self.t2_limit = float(monitor.t2_limit_)
        self.q_limit = float(monitor.q_limit_)
        self.kind = monitor.threshold
        self.rule = monitor.alarm_rule
        self.window = int(monitor.window)
        self.z = adaptive_z(monitor.adaptive_confidence)
        if self.kind not in THRESHOLD_KINDS:
            raise DataError(
                f"Unknown threshold {self.kind!r}; expected one of {THRESHOLD_KINDS}."
            )
        if self.kind != "fixed" and self.window < 2:
            raise DataError(f"window must be at least 2 samples; got {self.window}.")
        combine_alarms({"t2": np.zeros(0, bool), "q": np.zeros(0, bool)}, self.rule)
        self.n_features = self.mean.size
        self._windows: list[ScalarWindow] | None = None

    def start(self, state: MonitorState | None) -> None:
        """Continue from a detector state (None: a new stream)."""
        if self.kind == "fixed":
            self._windows = None
            return
        if state is None or state.t2 is None or state.q is None:
            fresh = WindowState(window=self.window)
            self._windows = [ScalarWindow(fresh), ScalarWindow(fresh)]
        else:
            self._windows = [ScalarWindow(state.t2), ScalarWindow(state.q)]

    def state(self) -> MonitorState:
        """The detector state after the rows scored so far."""
        if self._windows is None:
            return MonitorState()
        return MonitorState(
            t2=self._windows[0].to_state(), q=self._windows[1].to_state()
        )

    def statistics(self, x: np.ndarray) -> tuple[float, float]:
        """T² (3.10) and Q (3.12) of one raw row (1-D)."""
        z = (x - self.mean) / self.scale
        scores = z @ self.loadings
        t2 = float(np.dot(scores, scores / self.eigenvalues))
        residual = z - scores @ self.loadings_t
        return t2, float(np.dot(residual, residual))

    def score(self, x: np.ndarray) -> Result:
        """Statistics, thresholds and alarm of one row; ``state`` is left None."""
        t2, q = self.statistics(x)
        if self._windows is None:
            t2_thr, q_thr = self.t2_limit, self.q_limit
        else:
            z, periods = self.z, DEFAULT_MIN_PERIODS
            mean, std, count = self._windows[0].push(t2)
            t2_thr = scalar_threshold(
                self.kind, self.t2_limit, z, mean, std, count, periods
            )
            mean, std, count = self._windows[1].push(q)
            q_thr = scalar_threshold(
                self.kind, self.q_limit, z, mean, std, count, periods
            )
        a_t2, a_q = t2 > t2_thr, q > q_thr
        rule = self.rule
        if rule == "either":
            alarm = a_t2 or a_q
        elif rule == "both":
            alarm = a_t2 and a_q
        else:
            alarm = a_t2 if rule == "t2" else a_q
        values = np.array((t2, q, t2_thr, q_thr))
        flags = np.array((a_t2, a_q, alarm))
        return Result.trusted(
            statistics={"t2": values[0:1], "q": values[1:2]},
            limits={"t2": values[2:3], "q": values[3:4]},
            exceed={"t2": flags[0:1], "q": flags[1:2]},
            alarm=flags[2:3],
            rule=rule,
            threshold=self.kind,
        )


def fit_from_batches(
    batches: Iterable[object],
    *,
    feature_names: Sequence[str] | None = None,
    monitor: PCAMonitor | None = None,
) -> PCAMonitor:
    """Fit a :class:`PCAMonitor` from an iterable of row batches, in one pass.

    Parameters
    ----------
    batches : iterable of array-like or DataFrame, each of shape (n_i, m)
        The training rows, in any number of batches. DataFrames give the
        variable names (and must all have the same columns).
    feature_names : sequence of str, optional
        Variable names (default: the first DataFrame's columns, or ``x0..``).
    monitor : PCAMonitor, optional
        An unfitted monitor carrying the parameters (default ``PCAMonitor()``).

    Returns
    -------
    PCAMonitor
        Fitted with :meth:`PCAMonitor.fit_moments` (the moments merged by
        :func:`faultwatch.moments.merge_moments`); equal to ``fit`` on the
        concatenated rows to rounding.

    Raises
    ------
    DataError
        No rows, batches with different variables, NaN/inf.
    """
    total = Moments(0, np.zeros(0), np.zeros((0, 0)))
    names = None if feature_names is None else [str(v) for v in feature_names]
    for i, batch in enumerate(batches):
        if isinstance(batch, pd.DataFrame):
            columns = [str(c) for c in batch.columns]
            if names is None:
                names = columns
            elif columns != names:
                raise DataError(
                    f"Batch {i} has variables {columns}; the first batch had {names}."
                )
            batch = batch.to_numpy(dtype=np.float64)
        if np.shape(batch)[0] == 0:
            continue
        part = batch_moments(batch)
        if total.n and part.mean.size != total.mean.size:
            raise DataError(
                f"Batch {i} has {part.mean.size} variables; the first had "
                f"{total.mean.size}."
            )
        total = merge_moments(total, part)
    if total.n == 0:
        raise DataError("No training rows: every batch was empty.")
    monitor = PCAMonitor() if monitor is None else monitor
    return monitor.fit_moments(total.mean, total.scatter, total.n, feature_names=names)
