"""Time-lagged data for dynamic monitoring: the augmented matrix of thesis eq. (3.1).

Dynamic PCA (Ku et al. 1995; thesis section 3.1.2.1) monitors each sample together
with its recent past, ``[x_1(t), x_1(t-1), ..., x_2(t), x_2(t-1), ...]``. This
module builds that matrix for a whole record (:func:`lag_matrix`) or for a stream
chunk by chunk (:class:`LagExpander`, carrying the last ``L`` rows in a
:class:`LagState`), and chooses the number of lags from normal data
(:func:`select_lags_ku`). :class:`DynamicPCAMonitor` is the dynamic PCA
detector built on them.

**The first rows of a series.** Row ``t < L`` has no complete history. Two rules,
never a silent NaN:

- ``warmup="pad"`` (streams, scoring): the missing history is filled with the
  *first row of the series* (edge padding), the row is returned, and it is flagged
  in ``warming_up``; detectors do not raise alarms on such rows.
- ``warmup="drop"`` (fitting): rows without full history are left out, so a model
  is learnt only from real lagged vectors.

:class:`DynamicPCAMonitor` is also fitted from the merged moments of its lag
vectors (the partitioned-fit hook of :class:`~faultwatch._base.Detector`).

May import: NumPy, pandas, :mod:`faultwatch._base`, :mod:`faultwatch._validation`,
:mod:`faultwatch.alarms`, :mod:`faultwatch.exceptions`,
:mod:`faultwatch.monitor` (the PCA of the lag vectors).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from ._base import (
    Detector,
    Result,
    as_runs,
    check_moments_plan,
    register_detector,
)
from ._validation import as_named_array, check_array
from .alarms import combine_alarms
from .exceptions import DataError

__all__ = [
    "LAG_ORDERS",
    "DynamicPCAMonitor",
    "DynamicPCAState",
    "LagExpander",
    "LagResult",
    "LagSelection",
    "LagState",
    "LaggedState",
    "explicit_lags",
    "lag_matrix",
    "lag_names",
    "select_lags_ku",
]

#: Column orders: ``"variable"`` is eq. (3.1), ``x_1(t), x_1(t-1), ..., x_2(t), ...``;
#: ``"time"`` is ``x(t), x(t-1), ...`` with all variables of one time step together.
LAG_ORDERS = ("variable", "time")


def _check_lags(lags: object) -> int:
    if isinstance(lags, bool) or not isinstance(lags, int | np.integer):
        raise DataError(f"lags must be a non-negative integer; got {lags!r}.")
    if lags < 0:
        raise DataError(f"lags must be a non-negative integer; got {lags}.")
    return int(lags)


def _check_order(order: object) -> str:
    if order not in LAG_ORDERS:
        raise DataError(f"order must be one of {LAG_ORDERS}; got {order!r}.")
    return str(order)


def _arrange(blocks: list[np.ndarray], order: str) -> np.ndarray:
    """Stack ``blocks[j] = X(t - j)`` (each (n, m)) into the requested column order."""
    if order == "time":  # [X(t), X(t-1), ...]: the blocks side by side, one copy
        return np.concatenate(blocks, axis=1)
    stacked = np.stack(blocks, axis=2)  # (n, m, L+1): variable-major when flattened
    return stacked.reshape(stacked.shape[0], -1)


def lag_names(names: Sequence[str], lags: int, *, order: str = "variable") -> list[str]:
    """Column names of the lagged matrix: ``name`` for lag 0, ``name_lagK`` after.

    Parameters
    ----------
    names : sequence of str
        Variable names.
    lags : int
        Number of lags ``L``.
    order : {"variable", "time"}
        Column order (see :data:`LAG_ORDERS`).

    Returns
    -------
    list of str
        ``len(names) * (L + 1)`` names.

    Examples
    --------
    >>> lag_names(["a", "b"], 1)
    ['a', 'a_lag1', 'b', 'b_lag1']
    """
    lags = _check_lags(lags)
    order = _check_order(order)
    label = [[n if j == 0 else f"{n}_lag{j}" for j in range(lags + 1)] for n in names]
    if order == "time":
        return [label[i][j] for j in range(lags + 1) for i in range(len(names))]
    return [item for row in label for item in row]


def lag_matrix(
    X: object, lags: int, *, warmup: str = "drop", order: str = "variable"
) -> np.ndarray:
    """The time-lagged data matrix of thesis eq. (3.1) for a whole record.

    Parameters
    ----------
    X : array-like of shape (n_samples, n_features)
        The record, oldest row first.
    lags : int
        Number of lags ``L`` (0 returns ``X``).
    warmup : {"drop", "pad"}, default "drop"
        ``drop``: return the ``n - L`` rows that have a full history (fitting).
        ``pad``: return ``n`` rows; the history before the first row is the
        first row repeated (edge padding). Use :class:`LagExpander` to get the
        ``warming_up`` flags with it.
    order : {"variable", "time"}, default "variable"
        Column order (see :data:`LAG_ORDERS`).

    Returns
    -------
    ndarray of shape (n - L or n, n_features * (L + 1))

    Raises
    ------
    DataError
        Non-finite data, a bad ``lags``/``warmup``/``order``, or (with
        ``drop``) no more rows than lags.

    Examples
    --------
    >>> import numpy as np
    >>> lag_matrix(np.arange(6.0).reshape(3, 2), 1)
    array([[2., 0., 3., 1.],
           [4., 2., 5., 3.]])
    """
    lags = _check_lags(lags)
    order = _check_order(order)
    array = check_array(X, name="X")
    if warmup == "drop":
        n = array.shape[0]
        if n <= lags:
            raise DataError(
                f"X has {n} sample(s), so no row has the {lags} lag(s) of history "
                "that warmup='drop' needs. Use more data or fewer lags."
            )
        blocks = [array[lags - j : n - j] for j in range(lags + 1)]
        return _arrange(blocks, order)
    if warmup == "pad":
        return LagExpander(lags, order=order).transform(array).values
    raise DataError(f"warmup must be 'drop' or 'pad'; got {warmup!r}.")


@dataclass
class LagState:
    """What a lagged stream carries between chunks.

    Attributes
    ----------
    lags : int
        Number of lags ``L``.
    n_seen : int
        Rows processed so far.
    history : ndarray of shape (L, n_features) or (0, 0)
        The last ``L`` rows, oldest first (edge-padded with the first row while
        fewer than ``L`` rows have been seen); empty before the first row.
    """

    lags: int
    n_seen: int = 0
    history: np.ndarray = field(default_factory=lambda: np.empty((0, 0)))

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (floats round-trip exactly through ``json``)."""
        return {
            "lags": self.lags,
            "n_seen": self.n_seen,
            "history": self.history.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LagState:
        """Inverse of :meth:`to_dict`."""
        try:
            lags = int(data["lags"])
            n_seen = int(data["n_seen"])
            history = np.asarray(data["history"], dtype=np.float64)
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"Corrupt lag state: {exc!r}.") from None
        if n_seen == 0 or lags == 0:
            history = np.empty((0, 0))
        elif history.ndim != 2 or history.shape[0] != lags:
            raise DataError(
                f"Corrupt lag state: history has shape {history.shape}; expected "
                f"({lags}, n_features)."
            )
        return cls(lags=lags, n_seen=n_seen, history=history)


@dataclass(frozen=True, slots=True)
class LagResult:
    """Lagged rows of one chunk.

    Attributes
    ----------
    values : ndarray of shape (n, n_features * (L + 1))
        The lagged rows (eq. 3.1).
    warming_up : ndarray of bool, shape (n,)
        True for the first ``L`` rows of the stream, whose history is padded
        with the stream's first row.
    state : LagState
        State to pass with the next chunk.
    """

    values: np.ndarray
    warming_up: np.ndarray
    state: LagState


class LagExpander:
    """Chunkable lag augmentation (eq. 3.1): chunked calls equal one batch call.

    Parameters
    ----------
    lags : int
        Number of lags ``L``.
    order : {"variable", "time"}, default "variable"
        Column order (see :data:`LAG_ORDERS`).

    Notes
    -----
    The first ``L`` rows of a stream have no full history: it is filled with the
    stream's first row (edge padding) and the rows are flagged ``warming_up``.
    The state holds the last ``L`` raw rows, so the next chunk continues exactly.

    Examples
    --------
    >>> import numpy as np
    >>> X = np.arange(10.0).reshape(5, 2)
    >>> expander = LagExpander(2)
    >>> first = expander.transform(X[:2])
    >>> second = expander.transform(X[2:], state=first.state)
    >>> bool(np.array_equal(np.vstack([first.values, second.values]),
    ...                     expander.transform(X).values))
    True
    >>> first.warming_up.tolist(), second.warming_up.tolist()
    ([True, True], [False, False, False])
    """

    def __init__(self, lags: int, *, order: str = "variable") -> None:
        self.lags = lags
        self.order = order

    def __repr__(self) -> str:
        return f"LagExpander(lags={self.lags!r}, order={self.order!r})"

    def transform(self, X: object, *, state: LagState | None = None) -> LagResult:
        """Lag one chunk of a stream.

        Parameters
        ----------
        X : array-like of shape (n, n_features)
            The next rows of the series (may be empty: shape (0, n_features)).
        state : LagState, optional
            The previous chunk's ``state``; None starts a new stream.

        Returns
        -------
        LagResult

        Raises
        ------
        DataError
            Non-finite data, a feature count that differs from the state's, or a
            state of another lag count.
        """
        lags = _check_lags(self.lags)
        order = _check_order(self.order)
        array = check_array(X, name="X", min_samples=0)
        state = LagState(lags=lags) if state is None else state
        if state.lags != lags:
            raise DataError(
                f"The state carries {state.lags} lag(s) but this expander has {lags}."
            )
        n, m = array.shape
        if state.n_seen and lags and state.history.shape[1] != m:
            raise DataError(
                f"X has {m} features, but the stream so far had "
                f"{state.history.shape[1]}."
            )
        if n == 0:
            return LagResult(
                np.empty((0, m * (lags + 1))), np.zeros(0, dtype=bool), state
            )
        if state.n_seen == 0:
            history = np.repeat(array[:1], lags, axis=0)
        else:
            history = state.history if lags else np.empty((0, m))
        joined = np.vstack([history, array]) if lags else array
        blocks = [joined[lags - j : lags - j + n] for j in range(lags + 1)]
        values = _arrange(blocks, order)
        positions = state.n_seen + np.arange(n)
        warming_up = positions < lags
        new_history = (
            joined[joined.shape[0] - lags :].copy() if lags else np.empty((0, m))
        )
        new_state = LagState(lags=lags, n_seen=state.n_seen + n, history=new_history)
        return LagResult(values, warming_up, new_state)


@dataclass(frozen=True, slots=True)
class LagSelection:
    """Outcome of :func:`select_lags_ku`.

    Attributes
    ----------
    lags : int
        The chosen number of lags.
    relations : tuple of int
        ``r(l)``: small eigenvalues (linear relations) of the lag-``l`` matrix,
        for ``l = 0, 1, ...`` as far as the search went.
    new_relations : tuple of int
        ``r_new(l)``: relations not implied by those found at smaller lags.
    relation_tol : float
        Eigenvalue below which a component counts as a relation.
    converged : bool
        False when ``max_lags`` was reached with new relations still appearing.
    """

    lags: int
    relations: tuple[int, ...]
    new_relations: tuple[int, ...]
    relation_tol: float
    converged: bool

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {
            "rule": "ku1995",
            "lags": self.lags,
            "relations": list(self.relations),
            "new_relations": list(self.new_relations),
            "relation_tol": self.relation_tol,
            "converged": self.converged,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LagSelection:
        """Inverse of :meth:`to_dict`."""
        return cls(
            lags=int(data["lags"]),
            relations=tuple(int(v) for v in data["relations"]),
            new_relations=tuple(int(v) for v in data["new_relations"]),
            relation_tol=float(data["relation_tol"]),
            converged=bool(data["converged"]),
        )


def explicit_lags(lags: object, *, minimum: int, fit: str, example: int) -> int:
    """The number of lags of a fit where the runs live apart, or raise.

    ``lags="ku"`` chooses the lags from the data, which needs the data in one
    place, so a partitioned fit (from moments or by folds) needs a number.

    Parameters
    ----------
    lags : object
        The detector's ``lags`` parameter.
    minimum : int
        The fewest lags the detector accepts (0 for DPCA, 1 for CVA).
    fit : str
        What the fit is from, for the message (``"moments"``, ``"partitions"``).
    example : int
        The ``--param lags=`` value the message suggests.

    Raises
    ------
    DataError
        If ``lags`` is not an integer, or below ``minimum``.
    """
    if isinstance(lags, bool) or not isinstance(lags, int | np.integer):
        raise DataError(
            f"lags={lags!r} chooses the lags from the data in one place; give an "
            f"explicit number to fit from {fit} (e.g. --param lags={example})."
        )
    if lags < minimum:
        expected = "a non-negative integer" if minimum == 0 else f"at least {minimum}"
        detector = "" if minimum == 0 else " for CVA"
        raise DataError(f"lags must be {expected}{detector}; got {int(lags)}.")
    return int(lags)


def select_lags_ku(
    X: object, *, max_lags: int = 10, relation_tol: float = 0.01
) -> LagSelection:
    """Number of lags by Ku, Storer and Georgakis (1995): add lags until no new
    relations.

    For ``l = 0, 1, 2, ...`` the lag-``l`` matrix (eq. 3.1, rows with full
    history) is autoscaled and the eigenvalues of its correlation matrix are
    computed. Each eigenvalue below ``relation_tol`` is a (near-)linear relation
    among the lagged variables; ``r(l)`` counts them. A relation found at lag
    ``i`` reappears ``l - i + 1`` times in the lag-``l`` matrix (shifted in
    time), so the relations that are new at lag ``l`` are

    ``r_new(l) = r(l) - Σ_{i<l} (l - i + 1) r_new(i)``.

    The search stops at the first ``l >= 1`` with ``r_new(l) <= 0``: lag ``l``
    reveals nothing new, and the chosen number of lags is ``l - 1``, the
    largest lag that still added relations.

    Parameters
    ----------
    X : array-like of shape (n_samples, n_features)
        Normal operating data, oldest row first.
    max_lags : int, default 10
        Largest lag tried.
    relation_tol : float, default 0.01
        An eigenvalue of the correlation matrix below this is a relation (the
        component explains less than 1 % of one variable's variance).

    Returns
    -------
    LagSelection

    Raises
    ------
    DataError
        Non-finite data, a constant variable, or bad parameters.

    Notes
    -----
    Ku et al. decide which trailing components are relations by their own test;
    a fixed eigenvalue tolerance is our documented stand-in. When ``max_lags``
    is reached while relations keep appearing, ``max_lags`` is returned with
    ``converged=False``.

    References
    ----------
    W. Ku, R. H. Storer and C. Georgakis, "Disturbance detection and isolation
    by dynamic principal component analysis", Chemometrics and Intelligent
    Laboratory Systems 30 (1995) 179-196.
    """
    array = check_array(X, name="X", min_samples=3)
    max_lags = _check_lags(max_lags)
    relation_tol = float(relation_tol)
    if not relation_tol > 0:
        raise DataError(f"relation_tol must be positive; got {relation_tol}.")
    n = array.shape[0]
    std = array.std(axis=0, ddof=1)
    if np.any(std <= 1e-12 * np.maximum(1.0, np.abs(array.mean(axis=0)))):
        bad = np.flatnonzero(std <= 1e-12 * np.maximum(1.0, np.abs(array.mean(axis=0))))
        raise DataError(
            f"Variable(s) at column(s) {bad.tolist()} are constant; remove them "
            "before choosing lags."
        )
    relations: list[int] = []
    new: list[int] = []
    chosen = max_lags
    converged = False
    for lag in range(max_lags + 1):
        if n - lag < 3:
            raise DataError(
                f"X has {n} samples, too few to try {lag} lags; lower max_lags."
            )
        lagged = lag_matrix(array, lag, warmup="drop")
        z = (lagged - lagged.mean(axis=0)) / lagged.std(axis=0, ddof=1)
        eigenvalues = np.linalg.eigvalsh(z.T @ z / (z.shape[0] - 1))
        r = int(np.sum(eigenvalues < relation_tol))
        r_new = r - sum((lag - i + 1) * new[i] for i in range(lag))
        relations.append(r)
        new.append(r_new)
        if lag >= 1 and r_new <= 0:
            chosen = lag - 1
            converged = True
            break
    return LagSelection(chosen, tuple(relations), tuple(new), relation_tol, converged)


# ---------------------------------------------------------------------------
# the dynamic PCA detector
# ---------------------------------------------------------------------------


@dataclass
class LaggedState:
    """Stream state of a lag-based detector: its :class:`LagState` buffer."""

    lag: LagState

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {"lag": self.lag.to_dict()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LaggedState:
        """Inverse of :meth:`to_dict`."""
        try:
            return cls(lag=LagState.from_dict(data["lag"]))
        except (KeyError, TypeError) as exc:
            raise DataError(f"Corrupt {cls.__name__}: {exc!r}.") from None


class DynamicPCAState(LaggedState):
    """Stream state of a :class:`DynamicPCAMonitor`: the last ``L`` raw rows."""


@register_detector
class DynamicPCAMonitor(Detector):
    """Dynamic PCA (Ku, Storer & Georgakis 1995): PCA on the lag matrix (3.1).

    Each sample is monitored together with its last ``L`` samples: the lagged
    rows ``[x(t), x(t-1), ..., x(t-L)]`` (eq. 3.1) are scored by a
    :class:`~faultwatch.PCAMonitor` with T² (3.10) and Q (3.12) against the
    fixed limits (3.11, 3.13). Only past samples enter, so it is causal.

    Parameters
    ----------
    lags : int or "ku", default "ku"
        Number of lags ``L``; ``"ku"`` chooses it from the training data
        (:func:`select_lags_ku`).
    n_components, cpv_target, confidence, q_limit_method, alarm_rule
        As :class:`~faultwatch.PCAMonitor`, for the PCA of the lagged rows.

    Attributes
    ----------
    lags_ : int
    lag_selection_ : LagSelection or None
    pca_ : PCAMonitor
        The PCA of the lagged training rows (rows with full history only; with
        several runs, no lag spans two runs).
    feature_names_in_ : list of str

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> x = np.zeros((600, 2))
    >>> for t in range(1, 600):
    ...     x[t] = 0.8 * x[t - 1] + rng.normal(size=2) * [1.0, 0.5]
    >>> X = np.column_stack([x, x[:, 0] + 0.1 * rng.normal(size=600)])
    >>> detector = DynamicPCAMonitor(lags=1, n_components=4).fit(X[:400])
    >>> bad = X[400:] + [0.0, 0.0, 1.0]
    >>> bool(detector.evaluate(bad).alarm.mean() > 0.9)
    True
    """

    method = "dpca"
    state_type = DynamicPCAState
    fitted_attribute = "pca_"

    def __init__(
        self,
        lags: int | str = "ku",
        *,
        n_components: int | str = "cpv",
        cpv_target: float = 0.90,
        confidence: float = 0.99,
        q_limit_method: str = "jackson-mudholkar",
        alarm_rule: str = "either",
    ) -> None:
        self.lags = lags
        self.n_components = n_components
        self.cpv_target = cpv_target
        self.confidence = confidence
        self.q_limit_method = q_limit_method
        self.alarm_rule = alarm_rule

    def fit(self, X: object, y: object = None) -> DynamicPCAMonitor:
        """Choose the lags and fit PCA on the lagged normal rows.

        Parameters
        ----------
        X : array-like or DataFrame, or a list of runs
            Fault-free data, oldest row first.
        y : ignored

        Returns
        -------
        self
        """
        from .monitor import PCAMonitor

        runs = as_runs(X)
        arrays = []
        names: list[str] | None = None
        for run in runs:
            array, _, names = as_named_array(run, names)
            arrays.append(array)
        assert names is not None
        self.lag_selection_ = None
        if self.lags == "ku":
            self.lag_selection_ = select_lags_ku(np.vstack(arrays))
            lags = self.lag_selection_.lags
        else:
            lags = _check_lags(self.lags)
        lagged = [lag_matrix(a, lags) for a in arrays if a.shape[0] > lags]
        if not lagged:
            raise DataError(f"No run is longer than the {lags} lag(s).")
        pca = PCAMonitor(
            n_components=self.n_components,
            cpv_target=self.cpv_target,
            confidence=self.confidence,
            q_limit_method=self.q_limit_method,
            alarm_rule=self.alarm_rule,
        )
        pca.fit(pd.DataFrame(np.vstack(lagged), columns=lag_names(names, lags)))
        self.lags_ = int(lags)
        self.pca_ = pca
        self.feature_names_in_ = list(names)
        self.n_features_in_ = len(names)
        return self

    # -- the partitioned-fit hook (Detector.partitioned_fit) -------------------------
    partitioned_fit = "moments"

    def moments_plan(self) -> tuple[str, int, int]:
        """The moments of the lag vectors: ``("lags", lags, 0)``.

        Raises
        ------
        DataError
            ``lags="ku"`` (chosen from the data in one place) or a bad number.
        """
        return "lags", explicit_lags(self.lags, minimum=0, fit="moments", example=2), 0

    def fit_run_moments(self, moments: Any) -> DynamicPCAMonitor:
        """Fit from merged :class:`~faultwatch.moments.RunMoments` of kind
        ``"lags"``: PCA of the lag vectors from their moments; equals
        :meth:`fit` on the runs to rounding. Returns self."""
        from .monitor import PCAMonitor

        check_moments_plan(self, moments)
        names = list(moments.names)
        lags = moments.past
        windows = moments.windows
        if windows.n == 0:
            raise DataError(f"No run is longer than the {lags} lag(s).")
        pca = PCAMonitor(
            n_components=self.n_components,
            cpv_target=self.cpv_target,
            confidence=self.confidence,
            q_limit_method=self.q_limit_method,
            alarm_rule=self.alarm_rule,
        )
        pca.fit_moments(
            windows.mean,
            windows.scatter,
            windows.n,
            feature_names=lag_names(names, lags),
        )
        self.lag_selection_ = None
        self.lags_ = lags
        self.pca_ = pca
        self.feature_names_in_ = list(names)
        self.n_features_in_ = len(names)
        return self

    @property
    def n_training_rows_(self) -> int:
        """The lag vectors its PCA was fitted on."""
        self.check_fitted()
        return int(self.pca_.n_samples_)

    def evaluate(self, X: object, *, state: DynamicPCAState | None = None) -> Result:
        """T², Q, limits and alarms of each sample (no alarm while warming up).

        Parameters
        ----------
        X : array-like or DataFrame of shape (n, m)
        state : DynamicPCAState, optional
            The previous chunk's ``result.state``.

        Returns
        -------
        Result
            Statistics ``t2`` and ``q``; column ``warming_up`` (the first ``L``
            rows of a stream); blame: reconstruction-based contributions to Q
            summed over each variable's lags.
        """
        self.check_fitted()
        array, index, _ = as_named_array(X, self.feature_names_in_)
        lag_state = None if state is None else state.lag
        lagged = LagExpander(self.lags_).transform(array, state=lag_state)
        t2, q = self.pca_._raw_statistics(lagged.values)
        live = ~lagged.warming_up
        exceed = {
            "t2": (t2 > self.pca_.t2_limit_) & live,
            "q": (q > self.pca_.q_limit_) & live,
        }
        return Result(
            statistics={"t2": t2, "q": q},
            limits={"t2": self.pca_.t2_limit_, "q": self.pca_.q_limit_},
            exceed=exceed,
            alarm=combine_alarms(exceed, self.alarm_rule),
            rule=self.alarm_rule,
            state=DynamicPCAState(lagged.state),
            blame=self._blame(lagged.values),
            columns={"warming_up": lagged.warming_up},
            index=index,
        )

    def _blame(self, lagged: np.ndarray) -> pd.DataFrame:
        """Reconstruction-based contribution of a persistent bias on each variable.

        A bias ``β`` on variable ``j`` moves every lagged copy of it by ``β``, so
        the autoscaled lagged row moves along ``v_j`` (``1/scale`` at the columns
        of ``j``, 0 elsewhere). The blame of ``j`` is how much Q falls when that
        bias is reconstructed: ``(v_jᵀ M z)² / (v_jᵀ M v_j)`` with
        ``M = I - P Pᵀ`` (Alcala & Qin 2009, with the fault's signature as
        direction).
        """
        Z, P, _ = self.pca_.contribution_inputs(lagged)
        residual = Z - (Z @ P) @ P.T  # M z for every row (M is symmetric)
        m, width = self.n_features_in_, self.lags_ + 1
        directions = np.zeros((m * width, m))
        for j in range(m):
            block = slice(j * width, (j + 1) * width)
            directions[block, j] = 1.0 / self.pca_.scale_[block]
        projected = directions - P @ (P.T @ directions)  # M v_j
        norms = np.einsum("ij,ij->j", directions, projected)
        norms = np.where(norms > 1e-12 * max(norms.max(), 1e-300), norms, np.inf)
        values = (residual @ directions) ** 2 / norms
        return pd.DataFrame(values, columns=self.feature_names_in_)

    def summary(self) -> str:
        """One line describing the fitted model."""
        self.check_fitted()
        return f"dynamic PCA with {self.lags_} lag(s): {self.pca_.summary()}"

    def to_dict(self) -> dict[str, Any]:
        """Parameters and fitted model as JSON-able data."""
        self.check_fitted()
        return {
            "params": self.get_params(),
            "variables": list(self.feature_names_in_),
            "lags": self.lags_,
            "lag_selection": None
            if self.lag_selection_ is None
            else self.lag_selection_.to_dict(),
            "pca": self.pca_.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DynamicPCAMonitor:
        """Rebuild a fitted detector from :meth:`to_dict` output."""
        from .monitor import PCAMonitor

        detector = cls(**data["params"])
        detector.feature_names_in_ = [str(v) for v in data["variables"]]
        detector.n_features_in_ = len(detector.feature_names_in_)
        detector.lags_ = int(data["lags"])
        detector.lag_selection_ = None
        if data.get("lag_selection") is not None:
            detector.lag_selection_ = LagSelection.from_dict(data["lag_selection"])
        detector.pca_ = PCAMonitor.from_dict(data["pca"])
        return detector
