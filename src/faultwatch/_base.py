"""The detector protocol: the contract every detector implements, and its result.

This module holds

- :class:`ParamsMixin`: scikit-learn's ``get_params`` / ``set_params`` / ``repr``
  from the ``__init__`` signature;
- :class:`Detector`: the abstract base of every detector (``fit``, a pure
  ``evaluate(X, *, state=None) -> Result``, ``to_dict`` / ``from_dict``,
  ``blame``, ``fingerprint``) and its optional capabilities, each a class
  attribute that says whether a detector has it and the methods that use it;
- the partitioned-fit hook: a detector whose ``partitioned_fit`` is

  - ``"moments"`` is fitted from the merged moments of its runs:
    ``moments_plan()`` names the :class:`~faultwatch.moments.RunMoments` it
    needs (``(kind, past, future)``), which a pipeline accumulates where each
    run lives and merges, and ``fit_run_moments(moments)`` fits it (PCA,
    dynamic PCA, CVA);
  - ``"folds"`` has cross-validated limits and is fitted in passes over runs
    that live apart: ``fold_plan()`` checks its parameters before any work and
    ``fit_folds(runs)`` runs the passes against a
    :class:`~faultwatch.moments.RunSource` (the per-run fold moments, each
    fold's model from their merge, the held-out statistics where each run is
    read; calibrated CVA, drift-aware);
  - ``""`` (the default) needs its data in one place.

  Either way the model equals ``fit`` on the list of runs, to rounding
  (:func:`faultwatch.testing.check_detector` checks it), and the pipelines
  (:mod:`faultwatch.dask`) hold no knowledge of any detector;
- :class:`Result`: the one result type of every detector;
- the registry (:func:`register_detector`, :func:`detector_class`,
  :func:`detector_methods`), which maps a saved model's ``kind`` and a CLI
  ``--method`` name to its class. Nothing else in faultwatch dispatches on
  detector types.

The detector modules import this one, never the reverse (the registry imports
them by name on first use).

May import: NumPy, pandas, :mod:`faultwatch.exceptions`.
"""

from __future__ import annotations

import hashlib
import importlib
import inspect
import json
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, TypeVar

import numpy as np
import pandas as pd

from .exceptions import DataError, ModelFileError, NotFittedError

__all__ = [
    "Detector",
    "ParamsMixin",
    "Result",
    "as_runs",
    "detector_class",
    "detector_methods",
    "register_detector",
]


class ParamsMixin:
    """``get_params`` / ``set_params`` / ``__repr__`` from the ``__init__`` signature.

    As in scikit-learn, ``__init__`` only stores its keyword parameters under the
    same names; fitted attributes end in ``_``.
    """

    @classmethod
    def _param_names(cls) -> list[str]:
        signature = inspect.signature(cls.__init__)
        return [name for name in signature.parameters if name != "self"]

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """Return the constructor parameters as a dict.

        Parameters
        ----------
        deep : bool, default True
            Accepted for scikit-learn compatibility; there are no nested estimators.

        Returns
        -------
        dict
        """
        return {name: getattr(self, name) for name in self._param_names()}

    def set_params(self, **params: Any) -> Any:
        """Set constructor parameters; they are validated on the next ``fit``.

        Raises
        ------
        TypeError
            If a name is not a parameter of this class.
        """
        valid = self._param_names()
        for name, value in params.items():
            if name not in valid:
                raise TypeError(
                    f"{name!r} is not a parameter of {type(self).__name__}; "
                    f"valid: {valid}."
                )
            setattr(self, name, value)
        return self

    def __repr__(self) -> str:
        signature = inspect.signature(type(self).__init__)
        changed = []
        for name, value in self.get_params().items():
            default = signature.parameters[name].default
            if default is inspect.Parameter.empty or value != default:
                changed.append(f"{name}={value!r}")
        return f"{type(self).__name__}({', '.join(changed)})"


# ---------------------------------------------------------------------------
# the result
# ---------------------------------------------------------------------------


def _column(values: object, n: int, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim == 0:
        return np.full(n, float(array))
    if array.shape != (n,):
        raise ValueError(f"{name} has shape {array.shape}; expected ({n},).")
    return array


@dataclass(frozen=True, eq=False)
class Result:
    """Statistics, limits and alarms of each scored sample: every detector's output.

    Attributes
    ----------
    statistics : dict of str to ndarray of shape (n,)
        The monitoring statistics, by name (``t2``, ``q``, ...).
    limits : dict of str to ndarray of shape (n,)
        The limit in force at each sample, one per statistic (a scalar given
        here is broadcast to an array).
    exceed : dict of str to ndarray of bool
        ``statistic > limit`` per statistic (False where the detector does not
        alarm yet, e.g. while warming up).
    alarm : ndarray of bool, shape (n,)
        The detector's alarm after its own rule and alarm logic.
    rule : str
        How ``alarm`` follows from the statistics (``either``, ``t2``, ...).
    state : object
        What to pass as ``state=`` with the next chunk of the same series; it has
        ``to_dict()`` and its class ``from_dict()``.
    blame : DataFrame or None
        Per-sample, per-variable blame (columns are variable names) when the
        detector computes it while scoring; else None (see
        :meth:`Detector.blame`).
    columns : dict of str to ndarray
        Further per-sample outputs (e.g. ``activity``, ``warming_up``).
    index : pandas.Index or None
        The input's index when a DataFrame was given.
    threshold : str
        The threshold kind (``fixed`` unless a time-varying threshold was used).
    scored : ndarray of bool, shape (n,), or None
        Which rows were scored; None means every row. A row that could not be
        scored (too few variables present, see :func:`faultwatch.quality.score_rows`)
        has NaN statistics, ``exceed``/``alarm`` False, and an empty (NA)
        ``alarm`` in :meth:`to_frame`.

    Every entry is also an attribute: ``result.t2``, ``result.t2_limit``,
    ``result.alarm_t2`` and ``result.warming_up`` work as in earlier versions.
    """

    statistics: Mapping[str, np.ndarray]
    limits: Mapping[str, np.ndarray]
    exceed: Mapping[str, np.ndarray]
    alarm: np.ndarray
    rule: str
    state: Any = None
    blame: pd.DataFrame | None = None
    columns: Mapping[str, np.ndarray] = field(default_factory=dict)
    index: pd.Index | None = None
    threshold: str = "fixed"
    scored: np.ndarray | None = None

    def __post_init__(self) -> None:
        alarm = np.asarray(self.alarm, dtype=bool)
        n = alarm.size
        stats = {k: np.asarray(v, dtype=np.float64) for k, v in self.statistics.items()}
        if set(self.limits) != set(stats) or set(self.exceed) != set(stats):
            raise ValueError("statistics, limits and exceed must have the same names.")
        limits = {k: _column(self.limits[k], n, f"limit {k!r}") for k in stats}
        exceed = {k: np.asarray(self.exceed[k], dtype=bool) for k in stats}
        object.__setattr__(self, "alarm", alarm)
        object.__setattr__(self, "statistics", stats)
        object.__setattr__(self, "limits", limits)
        object.__setattr__(self, "exceed", exceed)
        if self.scored is not None:
            scored = np.asarray(self.scored, dtype=bool)
            if scored.shape != (n,):
                raise ValueError(f"scored has shape {scored.shape}; expected ({n},).")
            object.__setattr__(self, "scored", scored)

    @classmethod
    def trusted(cls, **fields: Any) -> Result:
        """Build a result from fields that are already float/bool arrays of the
        right length (the fast paths of the online monitor); no conversion."""
        result = object.__new__(cls)
        defaults = {
            "state": None,
            "blame": None,
            "columns": {},
            "index": None,
            "threshold": "fixed",
            "scored": None,
        }
        for name, value in {**defaults, **fields}.items():
            object.__setattr__(result, name, value)
        return result

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        fields = object.__getattribute__(self, "__dict__")
        stats = fields.get("statistics", {})
        if name in stats:
            return stats[name]
        if name.endswith("_limit") and name[: -len("_limit")] in stats:
            return fields["limits"][name[: -len("_limit")]]
        if name.startswith("alarm_") and name[len("alarm_") :] in stats:
            return fields["exceed"][name[len("alarm_") :]]
        if name == "alarm_rule":
            return fields["rule"]
        extra = fields.get("columns", {})
        if name in extra:
            return extra[name]
        raise AttributeError(
            f"{type(self).__name__} has no {name!r}; statistics: {list(stats)}, "
            f"columns: {list(extra)}."
        )

    def __len__(self) -> int:
        return int(self.alarm.size)

    @property
    def severity(self) -> np.ndarray:
        """How far each sample is into alarm: the statistic the rule names, or the
        largest ``statistic / limit`` when the rule combines several."""
        if self.rule in self.statistics:
            return self.statistics[self.rule]
        ratios = [self.statistics[k] / self.limits[k] for k in self.statistics]
        if not ratios:
            return self.alarm.astype(np.float64)
        return np.maximum.reduce(ratios)

    def to_frame(self) -> pd.DataFrame:
        """One row per sample: each statistic and its limit, each statistic's
        ``alarm_<name>`` (0/1), ``alarm``, further columns, then ``blame_<variable>``.

        Rows not scored (``scored`` False) have empty (NA) alarm columns.
        """
        data: dict[str, Any] = {}
        for name, values in self.statistics.items():
            data[name] = values
            data[f"{name}_limit"] = self.limits[name]

        def flags(values: np.ndarray) -> Any:
            if self.scored is None or self.scored.all():
                return values.astype(np.int8)
            return pd.arrays.IntegerArray(values.astype(np.int8), ~self.scored)

        for name in self.statistics:
            data[f"alarm_{name}"] = flags(self.exceed[name])
        data["alarm"] = flags(self.alarm)
        for name, values in self.columns.items():
            values = np.asarray(values)
            data[name] = values.astype(np.int8) if values.dtype == bool else values
        frame = pd.DataFrame(data)
        if self.blame is not None:
            blame = self.blame.add_prefix("blame_").reset_index(drop=True)
            frame = pd.concat([frame, blame], axis=1)
        if self.index is not None:
            frame.index = self.index
        return frame


# ---------------------------------------------------------------------------
# the detector
# ---------------------------------------------------------------------------


def as_runs(X: object) -> list[Any]:
    """Training data as a list of runs: one array/DataFrame, or a list of them.

    Parameters
    ----------
    X : array-like, DataFrame, or list/tuple of them
        One run, or several runs (each contiguous in time; no dynamic model
        links the end of one run to the start of the next).

    Returns
    -------
    list
        The runs, in order.
    """
    if (
        isinstance(X, list | tuple)
        and X
        and all(isinstance(x, pd.DataFrame | np.ndarray) for x in X)
    ):
        return list(X)
    if isinstance(X, list | tuple) and not X:
        raise DataError("No training runs given (an empty list).")
    return [X]


class Detector(ParamsMixin, ABC):
    """What every faultwatch detector implements.

    A detector follows scikit-learn's conventions: ``__init__`` stores
    parameters, :meth:`fit` learns normal operation and sets attributes ending in
    ``_``, and nothing else changes the fitted model. :meth:`evaluate` is pure: it
    returns a :class:`Result` whose ``state`` continues the series, so a stream
    scored chunk by chunk gives the batch numbers.

    Subclasses set the class attributes below and register with
    :func:`register_detector`; the conformance suite
    (:func:`faultwatch.testing.check_detector`) checks them, registered or not.

    Attributes
    ----------
    method : str
        Its name for ``faultwatch fit --method``.
    state_type : type
        The class of ``Result.state`` (has ``from_dict``).
    needs_commands : bool
        True if the detector must be told which columns are commanded inputs.
    fitted_attribute : str
        An attribute that exists once fitted.
    blame_methods : tuple of str
        Names :meth:`blame` accepts as ``method`` (empty: only its default).
    supports_missing : bool
        True if ``evaluate(X, state=..., missing="score")`` accepts NaN cells
        (never inf) and scores each row with the variables present, returning a
        :class:`Result` with one row per input row and ``scored`` False where a
        row cannot be scored. ``evaluate`` without ``missing`` still refuses
        NaN. Detectors without it are scored on their complete rows by
        :func:`faultwatch.quality.score_rows`, which gives the other rows an
        empty alarm and a status.
    rows_independent : bool
        True if, with its fixed limits, a row's statistics and alarm depend on
        that row alone (no state carried from row to row: PCA). Pipelines may
        then score any subset of rows (e.g. the rows with a missing value)
        apart from the stream without disturbing its state.
    partitioned_fit : {"", "moments", "folds"}
        How the detector is fitted on runs that live apart (partitions of a
        cluster): from merged moments (:meth:`moments_plan`,
        :meth:`fit_run_moments`), by cross-validation folds (:meth:`fold_plan`,
        :meth:`fit_folds`), or not at all (``""``: its fit needs the data in one
        place).
    renamed_params : dict of str to str
        Constructor parameters renamed since a model could be saved, old name
        -> today's; :meth:`current_params` applies them, so old model files load.
    """

    method: ClassVar[str] = ""
    state_type: ClassVar[type] = type(None)
    needs_commands: ClassVar[bool] = False
    fitted_attribute: ClassVar[str] = ""
    blame_methods: ClassVar[tuple[str, ...]] = ()
    supports_missing: ClassVar[bool] = False
    rows_independent: ClassVar[bool] = False
    partitioned_fit: ClassVar[str] = ""
    renamed_params: ClassVar[Mapping[str, str]] = {}

    @abstractmethod
    def fit(self, X: object, y: object = None) -> Detector:
        """Learn normal operation from one run or a list of runs."""

    @abstractmethod
    def evaluate(self, X: object, *, state: Any = None) -> Result:
        """Score ``X``; pure (the detector is not changed)."""

    @abstractmethod
    def to_dict(self) -> dict[str, Any]:
        """Parameters and fitted arrays as JSON-able data."""

    @classmethod
    @abstractmethod
    def from_dict(cls, data: dict[str, Any]) -> Detector:
        """Rebuild a fitted detector from :meth:`to_dict` output."""

    # -- shared behaviour ---------------------------------------------------------
    @classmethod
    def current_params(cls, params: Any) -> Any:
        """A saved model's parameters under today's names (``renamed_params``).

        Anything but a mapping is returned as it is (the constructor or the
        model loader refuses it).
        """
        if not isinstance(params, Mapping):
            return params
        return {cls.renamed_params.get(name, name): v for name, v in params.items()}

    @property
    def kind(self) -> str:
        """The name a saved model records (the class name)."""
        return type(self).__name__

    def is_fitted(self) -> bool:
        """True once :meth:`fit` has run."""
        return hasattr(self, self.fitted_attribute)

    def check_fitted(self) -> None:
        """Raise :class:`NotFittedError` unless fitted."""
        if not self.is_fitted():
            raise NotFittedError(
                f"This {type(self).__name__} is not fitted yet; call fit(X) first."
            )

    def fingerprint(self) -> str:
        """SHA-256 of the kind and :meth:`to_dict`: identifies a fitted model."""
        text = json.dumps(
            {"kind": self.kind, "model": self.to_dict()},
            sort_keys=True,
            allow_nan=False,
        )
        return hashlib.sha256(text.encode()).hexdigest()

    @property
    def variables_(self) -> list[str]:
        """The columns the detector reads, in order."""
        self.check_fitted()
        return [str(v) for v in self.feature_names_in_]  # type: ignore[attr-defined]

    @property
    def optional_variables_(self) -> list[str]:
        """Variables a record to score may lack (default: none)."""
        return []

    def blame_names(self) -> list[str]:
        """Names of the columns of :meth:`blame` (default: the variables)."""
        return self.variables_

    def with_params(self, **params: Any) -> Detector:
        """A copy of this fitted detector with some parameters changed.

        Only parameters that act at scoring time may be changed this way (for
        PCA: ``threshold``, ``window``, ``adaptive_confidence``,
        ``alarm_rule``); None values are ignored.

        Raises
        ------
        DataError
            If a name is not a parameter of this detector.
        """
        import copy

        given = {k: v for k, v in params.items() if v is not None}
        if not given:
            return self
        unknown = sorted(set(given) - set(self._param_names()))
        if unknown:
            raise DataError(
                f"{unknown} do not apply to a {self.kind} model (its parameters: "
                f"{self._param_names()})."
            )
        return copy.deepcopy(self).set_params(**given)

    def blame(
        self,
        X: object,
        *,
        state: Any = None,
        method: str | None = None,
        reference: object = None,
    ) -> pd.DataFrame:
        """Per-sample, per-variable blame of ``X``: which variable is to blame.

        The default takes ``evaluate(X, state=state).blame``; detectors that do
        not compute blame while scoring, or offer several kinds
        (``blame_methods``), override this.
        """
        if method is not None or reference is not None:
            raise DataError(
                f"A {self.kind} model has one kind of blame; --method and --train "
                "apply to PCA models."
            )
        result = self.evaluate(X, state=state)
        if result.blame is None:  # pragma: no cover - every detector provides one
            raise NotImplementedError(f"{self.kind} gives no per-variable blame.")
        return result.blame

    @property
    def n_training_rows_(self) -> int | None:
        """The training rows the model was fitted on (dynamic PCA: its lag
        vectors); None if the detector does not record them."""
        self.check_fitted()
        rows = getattr(self, "n_samples_", None)
        return None if rows is None else int(rows)

    # -- the partitioned-fit hook (see the module docstring) ------------------------
    def _not_partitioned(self, how: str, *kinds: str) -> DataError:
        """The refusal of a fit from ``how``, naming the detectors fitted so
        (``partitioned_fit`` in ``kinds``)."""
        capable = sorted(
            cls.method
            for cls in detector_methods().values()
            if cls.partitioned_fit in kinds
        )
        choices = ", ".join(capable[:-1]) + f" or {capable[-1]}"
        return DataError(
            f"--method {self.method} cannot be fitted from {how} (its fit needs the "
            f"data in one place); choose {choices}, or fit one model per asset with "
            "'faultwatch fleet fit'."
        )

    def moments_plan(self) -> tuple[str, int, int]:
        """The moments this unfitted detector is fitted from (``partitioned_fit
        == "moments"``): ``(kind, past, future)`` of a
        :class:`~faultwatch.moments.RunMoments`.

        Raises
        ------
        DataError
            If the detector is not fitted from moments, or its parameters need
            the data (e.g. lags chosen from the data).
        """
        raise self._not_partitioned("merged moments", "moments")

    def fit_run_moments(self, moments: Any) -> Detector:
        """Fit from the merged :class:`~faultwatch.moments.RunMoments` of the
        training runs (of the kind :meth:`moments_plan` names); equals
        :meth:`fit` on the runs, to rounding. Returns self."""
        raise self._not_partitioned("merged moments", "moments")

    def fold_plan(self) -> dict[str, Any]:
        """Check the parameters of a fit by folds (``partitioned_fit ==
        "folds"``) before any work; returns them checked.

        Raises
        ------
        DataError
            If the detector is not fitted by folds, or a parameter is bad.
        """
        raise self._not_partitioned("partitioned data", "moments", "folds")

    def fit_folds(self, runs: Any) -> Detector:
        """Fit by cross-validation folds over runs that live apart
        (a :class:`~faultwatch.moments.RunSource`); equals :meth:`fit` on the
        runs, to rounding. Returns self."""
        raise self._not_partitioned("partitioned data", "moments", "folds")

    def row_scorer(self) -> Callable[[np.ndarray, Any], tuple[Result, Any]] | None:
        """An optional fast path for one row at a time (see OnlineMonitor).

        Returns None (the default) or an object the online monitor may use to
        score single rows faster than :meth:`evaluate`; it must give the same
        numbers.
        """
        return None

    def summary(self) -> str:
        """One line describing the fitted model (printed by ``faultwatch fit``)."""
        self.check_fitted()
        return f"{self.kind} on {len(self.variables_)} variable(s)"


# ---------------------------------------------------------------------------
# the registry
# ---------------------------------------------------------------------------

D = TypeVar("D", bound=type)

_REGISTRY: dict[str, type[Detector]] = {}
_BY_METHOD: dict[str, type[Detector]] = {}

#: Modules that define the built-in detectors; imported on first registry use,
#: so that importing faultwatch (and starting the CLI) stays fast.
_BUILTIN_MODULES: tuple[str, ...] = (
    "faultwatch.monitor",
    "faultwatch.dynamic",
    "faultwatch.cva",
    "faultwatch.cva_mewma",
    "faultwatch.residual",
    "faultwatch.drift",
    "faultwatch.kalman",
)


def register_detector(cls: D) -> D:
    """Class decorator: make a detector known by its class name and ``method``.

    Raises
    ------
    TypeError
        If the class is not a :class:`Detector`, or lacks ``method``,
        ``state_type`` or ``fitted_attribute``, or its names are taken.
    """
    if not (isinstance(cls, type) and issubclass(cls, Detector)):
        raise TypeError(f"{cls!r} is not a Detector subclass.")
    if not cls.method or not cls.fitted_attribute or cls.state_type is type(None):
        raise TypeError(
            f"{cls.__name__} must set method, fitted_attribute and state_type."
        )
    name = cls.__name__
    for table, key in ((_REGISTRY, name), (_BY_METHOD, cls.method)):
        other = table.get(key)
        if other is not None and other.__qualname__ != cls.__qualname__:
            raise TypeError(f"{key!r} is already registered by {other.__name__}.")
        table[key] = cls
    return cls


def _load_builtins() -> None:
    for module in _BUILTIN_MODULES:
        importlib.import_module(module)


def detector_class(kind: str) -> type[Detector]:
    """The registered detector class of a saved model's ``kind`` (class name).

    Raises
    ------
    ModelFileError
        If no detector of that kind is registered.
    """
    _load_builtins()
    try:
        return _REGISTRY[kind]
    except KeyError:
        raise ModelFileError(
            f"unknown model kind {kind!r}; this faultwatch knows {sorted(_REGISTRY)}."
        ) from None


def detector_methods() -> dict[str, type[Detector]]:
    """``--method`` name -> detector class, for every registered detector."""
    _load_builtins()
    return dict(sorted(_BY_METHOD.items()))


def detector_for_method(method: str) -> type[Detector]:
    """The detector class of a ``--method`` name.

    Raises
    ------
    DataError
        If the name is unknown.
    """
    methods = detector_methods()
    if method not in methods:
        raise DataError(f"unknown method {method!r}; expected one of {list(methods)}.")
    return methods[method]


def check_moments_plan(detector: Detector, moments: Any) -> None:
    """Refuse moments that do not fit ``detector`` (for ``fit_run_moments``).

    Parameters
    ----------
    detector : Detector
        Unfitted, fitted from moments.
    moments : faultwatch.moments.RunMoments

    Raises
    ------
    DataError
        Moments of another ``(kind, past, future)`` than
        ``detector.moments_plan()``, or of no rows.
    """
    plan = detector.moments_plan()
    if plan != (moments.kind, moments.past, moments.future):
        raise DataError(
            f"The moments ({moments.kind}, {moments.past}, {moments.future}) do not "
            f"fit this detector, which needs {plan}."
        )
    if moments.rows.n == 0:
        raise DataError("No training rows: every partition was empty.")


def check_columns(
    names: Sequence[str], expected: Sequence[str], *, source: str = "X"
) -> None:
    """Raise :class:`DataError` naming missing and unexpected variables."""
    missing = [c for c in expected if c not in names]
    extra = [c for c in names if c not in expected]
    if missing or extra:
        parts = []
        if missing:
            parts.append(f"missing {missing}")
        if extra:
            parts.append(f"unexpected {extra}")
        raise DataError(
            f"{source}: the data's variables do not match the model's: "
            + "; ".join(parts)
            + f". The model expects {list(expected)}."
        )
