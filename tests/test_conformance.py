"""The detector conformance suite: every registered detector passes every check.

The checks are :mod:`faultwatch.testing` (as scikit-learn ships
``check_estimator``), run here over every registered detector
(``faultwatch._base.register_detector``), the partitioned fit included for each
detector with a partitioned-fit hook; and on a detector written here, outside
the package, which passes, and a broken one, which fails with a clear message.
Detectors that need commanded inputs are fitted on a simulated first-order
process driven by a random-step command; the others on a simulated
autocorrelated process with correlated variables. ``FAST_PARAMS`` only shortens
fitting; it never turns a check off.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.signal import lfilter
from sklearn.base import clone

from faultwatch._base import (
    Detector,
    Result,
    as_runs,
    detector_class,
    detector_for_method,
    detector_methods,
)
from faultwatch._validation import as_named_array
from faultwatch.exceptions import DataError
from faultwatch.testing import (
    CHECKS,
    ConformanceError,
    DetectorCase,
    check_chunked,
    check_detector,
    run_check,
)

#: Parameters that make fitting quick on the small data here (by ``method``).
FAST_PARAMS: dict[str, dict] = {
    "calibrated-cva": {"lags": 2, "window": 5},
    "cva": {"lags": 2},
    "dpca": {"lags": 1},
}

METHODS = sorted(detector_methods())


# -- data -------------------------------------------------------------------------


def _process(n: int, seed: int) -> pd.DataFrame:
    """Four correlated, autocorrelated variables (a two-state latent AR process)."""
    rng = np.random.default_rng(seed)
    latent = np.zeros((n, 2))
    noise = rng.normal(size=(n, 2))
    for t in range(1, n):
        latent[t] = [[0.9, 0.1], [-0.1, 0.8]] @ latent[t - 1] + noise[t]
    mixing = np.array([[1.0, 0.5, -0.3, 0.8], [0.2, -0.9, 0.7, 0.1]])
    values = latent @ mixing + 0.3 * rng.normal(size=(n, 4))
    return pd.DataFrame(values, columns=["a", "b", "c", "d"])


def _commanded(n: int, seed: int) -> pd.DataFrame:
    """A first-order plant ``y = 2 u / (1 + 20 s)``-like, sampled, random steps."""
    rng = np.random.default_rng(seed)
    steps = rng.uniform(1.0, 5.0, size=n // 200 + 1)
    u = np.repeat(steps, 200)[:n]
    pole = np.exp(-1 / 20)
    y = lfilter([2 * (1 - pole)], [1, -pole], u, zi=[2 * u[0] * pole])[0]
    z = lfilter(
        [1 - np.exp(-1 / 5)], [1, -np.exp(-1 / 5)], y, zi=[y[0] * np.exp(-1 / 5)]
    )[0]
    return pd.DataFrame(
        {
            "u": u,
            "y": y + 0.02 * rng.normal(size=n),
            "z": z + 0.02 * rng.normal(size=n),
        }
    )


def _case(method: str) -> tuple[type[Detector], dict, pd.DataFrame, pd.DataFrame, str]:
    """Class, parameters, training and test data, and the column a fault hits."""
    cls = detector_for_method(method)
    params = dict(FAST_PARAMS.get(method, {}))
    if cls.needs_commands:
        params.setdefault("inputs", ["u"])
        return cls, params, _commanded(3000, 1), _commanded(1200, 2), "y"
    return cls, params, _process(1500, 1), _process(600, 2), "c"


_CASES: dict[str, DetectorCase] = {}


def _detector_case(method: str) -> DetectorCase:
    """The conformance case of a registered detector (fitted once, shared)."""
    if method not in _CASES:
        cls, params, train, test, column = _case(method)
        _CASES[method] = DetectorCase(lambda: cls(**params), train, test, column)
    return _CASES[method]


# -- the registry ---------------------------------------------------------------------


def test_every_builtin_detector_is_registered():
    assert {"pca", "dpca", "cva", "calibrated-cva", "residual"} <= set(METHODS)


@pytest.mark.parametrize("method", METHODS)
def test_registry_maps_kind_and_method_to_the_class(method):
    cls = detector_for_method(method)
    assert detector_class(cls.__name__) is cls
    assert cls.method == method
    assert issubclass(cls, Detector)
    assert cls.partitioned_fit in ("", "moments", "folds")


@pytest.mark.parametrize("method", METHODS)
def test_scikit_learn_clone_works(method):
    cls, params, _, _, _ = _case(method)
    detector = cls(**params)
    cloned = clone(detector)
    assert cloned.get_params() == detector.get_params()
    assert cloned is not detector


def test_the_detectors_with_a_partitioned_fit():
    capable = {m: detector_for_method(m).partitioned_fit for m in METHODS}
    assert {m: h for m, h in capable.items() if h} == {
        "pca": "moments",
        "dpca": "moments",
        "cva": "moments",
        "calibrated-cva": "folds",
        "drift": "folds",
    }


# -- faultwatch.testing over every registered detector ------------------------------


@pytest.mark.parametrize("check", list(CHECKS))
@pytest.mark.parametrize("method", METHODS)
def test_conformance(method, check):
    run_check(check, _detector_case(method))


@pytest.mark.parametrize("method", METHODS)
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cuts=st.lists(st.integers(1, 599), min_size=1, max_size=5, unique=True))
def test_chunked_evaluation_equals_batch_for_any_cuts(method, cuts):
    case = _detector_case(method)
    check_chunked(case, [cuts])


# -- a detector written outside the package ---------------------------------------


@dataclass
class CountState:
    """Rows seen so far (the state of :class:`ZScoreDetector`)."""

    n: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {"n": self.n}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CountState:
        return cls(int(data["n"]))


class ZScoreDetector(Detector):
    """The sum of squared z-scores against its training quantile; blame z²."""

    method = "zscore-example"
    state_type = CountState
    fitted_attribute = "limit_"

    def __init__(self, *, quantile: float = 0.99) -> None:
        self.quantile = quantile

    def fit(self, X: object, y: object = None) -> ZScoreDetector:
        arrays, names = [], None
        for run in as_runs(X):
            array, _, names = as_named_array(run, names)
            arrays.append(array)
        data = np.vstack(arrays)
        if data.shape[0] < 3:
            raise DataError(f"{data.shape[0]} training rows; at least 3 are needed.")
        scale = data.std(axis=0, ddof=1)
        if (scale <= 1e-12).any():
            raise DataError(
                f"constant: {[names[i] for i in np.flatnonzero(scale <= 1e-12)]}"
            )
        self.feature_names_in_ = list(names)
        self.mean_, self.scale_ = data.mean(axis=0), scale
        self.limit_ = float(np.quantile(self._squares(data).sum(axis=1), self.quantile))
        return self

    def _squares(self, array: np.ndarray) -> np.ndarray:
        return ((array - self.mean_) / self.scale_) ** 2

    def _statistic(self, squares: np.ndarray, state: CountState | None) -> np.ndarray:
        return squares.sum(axis=1)

    def evaluate(self, X: object, *, state: CountState | None = None) -> Result:
        self.check_fitted()
        array, index, _ = as_named_array(X, self.feature_names_in_)
        squares = self._squares(array)
        d = self._statistic(squares, state)
        exceed = d > self.limit_
        seen = 0 if state is None else state.n
        return Result(
            statistics={"d": d},
            limits={"d": self.limit_},
            exceed={"d": exceed},
            alarm=exceed,
            rule="d",
            state=CountState(seen + len(d)),
            blame=pd.DataFrame(squares, columns=self.feature_names_in_),
            index=index,
        )

    def to_dict(self) -> dict[str, Any]:
        self.check_fitted()
        return {
            "params": self.get_params(),
            "variables": self.feature_names_in_,
            "mean": self.mean_.tolist(),
            "scale": self.scale_.tolist(),
            "limit": self.limit_,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ZScoreDetector:
        detector = cls(**data["params"])
        detector.feature_names_in_ = list(data["variables"])
        detector.mean_ = np.asarray(data["mean"], dtype=np.float64)
        detector.scale_ = np.asarray(data["scale"], dtype=np.float64)
        detector.limit_ = float(data["limit"])
        return detector


class ForgetfulDetector(ZScoreDetector):
    """Broken: a moving average of the statistic that ignores the state, so
    a stream scored in chunks differs from one call."""

    method = "forgetful-example"

    def _statistic(self, squares: np.ndarray, state: CountState | None) -> np.ndarray:
        total = np.cumsum(squares.sum(axis=1))
        return total / np.arange(1, total.size + 1)


def test_a_detector_written_outside_the_package_passes():
    check_detector(
        ZScoreDetector(quantile=0.995),
        _process(1500, 1),
        _process(600, 2),
        fault_column="c",
    )
    assert detector_methods().get("zscore-example") is None  # never registered


def test_a_broken_detector_fails_with_a_clear_message():
    with pytest.raises(ConformanceError, match=r"ForgetfulDetector fails 'chunked'"):
        check_detector(ForgetfulDetector(), _process(1500, 1), _process(600, 2))


def test_a_detector_that_keeps_state_in_init_fails():
    class Eager(ZScoreDetector):
        def __init__(self, *, quantile: float = 0.99) -> None:
            super().__init__(quantile=quantile)
            self.history_ = []

    with pytest.raises(ConformanceError, match=r"fails 'parameters'.*__init__ sets"):
        check_detector(Eager, _process(600, 1), _process(300, 2))


def test_a_detector_without_the_hook_refuses_a_partitioned_fit():
    detector = ZScoreDetector()
    assert detector.partitioned_fit == ""
    with pytest.raises(DataError, match=r"merged moments.*choose cva, dpca or pca"):
        detector.moments_plan()
    with pytest.raises(DataError, match="cannot be fitted from partitioned data"):
        detector.fold_plan()
