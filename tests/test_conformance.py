"""The detector conformance suite: every registered detector passes every check.

Like scikit-learn's ``check_estimator``: a detector gets these checks by
registering (``faultwatch._base.register_detector``). Detectors that need
commanded inputs are fitted on a simulated first-order process driven by a
random-step command; the others on a simulated autocorrelated process with
correlated variables. ``FAST_PARAMS`` only shortens fitting; it never turns a
check off.
"""

from __future__ import annotations

import json
from itertools import pairwise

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
    detector_class,
    detector_for_method,
    detector_methods,
)
from faultwatch.exceptions import DataError, NotFittedError
from faultwatch.io import load_model, save_model
from faultwatch.streaming import OnlineMonitor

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


_FITTED: dict[str, Detector] = {}


def _fitted(method: str) -> Detector:
    if method not in _FITTED:
        cls, params, train, _, _ = _case(method)
        _FITTED[method] = cls(**params).fit(train)
    return _FITTED[method]


def _faulty(test: pd.DataFrame, column: str) -> pd.DataFrame:
    bad = test.copy()
    bad.loc[len(bad) // 2 :, column] += 6.0 * test[column].std()
    return bad


def _assert_same_result(a: Result, b: Result, *, rtol: float = 0.0) -> None:
    assert list(a.statistics) == list(b.statistics)
    for name in a.statistics:
        np.testing.assert_allclose(
            a.statistics[name], b.statistics[name], rtol=rtol, atol=0, err_msg=name
        )
        np.testing.assert_allclose(a.limits[name], b.limits[name], rtol=rtol, atol=0)
        np.testing.assert_array_equal(a.exceed[name], b.exceed[name])
    np.testing.assert_array_equal(a.alarm, b.alarm)
    if a.blame is not None:
        np.testing.assert_allclose(
            a.blame.to_numpy(), b.blame.to_numpy(), rtol=max(rtol, 1e-12), atol=1e-12
        )


def _concat(results: list[Result]) -> dict[str, np.ndarray]:
    out = {"alarm": np.concatenate([r.alarm for r in results])}
    for name in results[0].statistics:
        out[name] = np.concatenate([r.statistics[name] for r in results])
        out[name + "_limit"] = np.concatenate([r.limits[name] for r in results])
    return out


# -- the checks -----------------------------------------------------------------------


def test_every_builtin_detector_is_registered():
    assert {"pca", "dpca", "cva", "calibrated-cva", "residual"} <= set(METHODS)


@pytest.mark.parametrize("method", METHODS)
def test_registry_maps_kind_and_method_to_the_class(method):
    cls = detector_for_method(method)
    assert detector_class(cls.__name__) is cls
    assert cls.method == method
    assert issubclass(cls, Detector)


@pytest.mark.parametrize("method", METHODS)
def test_init_only_stores_parameters_and_clone_works(method):
    cls, params, _, _, _ = _case(method)
    detector = cls(**params)
    assert set(vars(detector)) == set(detector.get_params())
    cloned = clone(detector)
    assert cloned.get_params() == detector.get_params()
    assert cloned is not detector
    rebuilt = cls(**detector.get_params())
    assert rebuilt.get_params() == detector.get_params()
    assert detector.set_params(**params) is detector
    with pytest.raises(TypeError, match="not a parameter"):
        detector.set_params(no_such_parameter=1)


@pytest.mark.parametrize("method", METHODS)
def test_unfitted_detector_refuses_to_score(method):
    cls, params, _, test, _ = _case(method)
    detector = cls(**params)
    assert not detector.is_fitted()
    with pytest.raises(NotFittedError):
        detector.evaluate(test)


@pytest.mark.parametrize("method", METHODS)
def test_fit_is_deterministic_and_returns_self(method):
    cls, params, train, _, _ = _case(method)
    first = cls(**params)
    assert first.fit(train) is first
    second = cls(**params).fit(train)
    assert first.fingerprint() == second.fingerprint()


@pytest.mark.parametrize("method", METHODS)
def test_fit_accepts_a_list_of_runs(method):
    cls, params, train, _, _ = _case(method)
    half = len(train) // 2
    runs = [
        train.iloc[:half].reset_index(drop=True),
        train.iloc[half:].reset_index(drop=True),
    ]
    detector = cls(**params).fit(runs)
    assert detector.is_fitted()
    assert detector.variables_ == [
        str(c) for c in train.columns if c in detector.variables_
    ]


@pytest.mark.parametrize("method", METHODS)
def test_evaluate_is_pure(method):
    detector = _fitted(method)
    _, _, _, test, column = _case(method)
    before_keys = set(vars(detector))
    before = detector.fingerprint()
    first = detector.evaluate(_faulty(test, column))
    second = detector.evaluate(_faulty(test, column))
    assert set(vars(detector)) == before_keys
    assert detector.fingerprint() == before
    _assert_same_result(first, second)


@pytest.mark.parametrize("method", METHODS)
def test_result_has_one_row_per_sample_and_the_common_fields(method):
    detector = _fitted(method)
    _, _, _, test, _ = _case(method)
    result = detector.evaluate(test)
    n = len(test)
    assert isinstance(result, Result) and len(result) == n
    assert result.alarm.dtype == bool and result.alarm.shape == (n,)
    for name, values in result.statistics.items():
        assert values.shape == (n,) and np.isfinite(values).all()
        assert result.limits[name].shape == (n,)
        assert getattr(result, name) is values
    frame = result.to_frame()
    assert len(frame) == n and "alarm" in frame
    for name in result.statistics:
        assert {name, f"{name}_limit", f"alarm_{name}"} <= set(frame.columns)
    assert isinstance(result.state, type(detector).state_type)
    assert result.severity.shape == (n,)


@pytest.mark.parametrize("method", METHODS)
def test_state_round_trips_through_json(method):
    detector = _fitted(method)
    _, _, _, test, _ = _case(method)
    head = detector.evaluate(test.iloc[:100])
    text = json.dumps(head.state.to_dict(), allow_nan=False)
    state = type(detector).state_type.from_dict(json.loads(text))
    direct = detector.evaluate(test.iloc[100:], state=head.state)
    restored = detector.evaluate(test.iloc[100:], state=state)
    _assert_same_result(direct, restored)


@pytest.mark.parametrize("method", METHODS)
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cuts=st.lists(st.integers(1, 599), min_size=1, max_size=5, unique=True))
def test_chunked_evaluation_equals_batch(method, cuts):
    detector = _fitted(method)
    _, _, _, test, column = _case(method)
    data = _faulty(test, column).iloc[:600].reset_index(drop=True)
    batch = detector.evaluate(data)
    bounds = [0, *sorted(cuts), len(data)]
    parts, state = [], None
    for lo, hi in pairwise(bounds):
        part = detector.evaluate(data.iloc[lo:hi], state=state)
        parts.append(part)
        state = part.state
    joined = _concat(parts)
    np.testing.assert_array_equal(joined["alarm"], batch.alarm)
    for name in batch.statistics:
        np.testing.assert_allclose(
            joined[name], batch.statistics[name], rtol=1e-10, atol=1e-12
        )
        np.testing.assert_allclose(
            joined[name + "_limit"], batch.limits[name], rtol=1e-10
        )


@pytest.mark.parametrize("method", METHODS)
def test_json_model_file_gives_identical_results(method, tmp_path):
    detector = _fitted(method)
    _, _, _, test, column = _case(method)
    path = tmp_path / "model.json"
    save_model(path, detector)
    loaded = load_model(path).monitor
    assert type(loaded) is type(detector)
    assert loaded.fingerprint() == detector.fingerprint()
    _assert_same_result(
        loaded.evaluate(_faulty(test, column)), detector.evaluate(_faulty(test, column))
    )


@pytest.mark.parametrize("method", METHODS)
def test_online_monitor_streams_it_with_checkpoint_and_resume(method):
    detector = _fitted(method)
    _, _, _, test, column = _case(method)
    data = _faulty(test, column)
    X = data[detector.variables_].to_numpy()
    whole = OnlineMonitor(detector, contributions=True)
    full = whole.update(X)
    first = OnlineMonitor(detector, contributions=True)
    a = first.update(X[:300])
    b = first.update(X[300:301])
    checkpoint = json.loads(json.dumps(first.state_dict()))
    second = OnlineMonitor.restore(detector, checkpoint)
    c = second.update(X[301:])
    np.testing.assert_array_equal(
        np.concatenate([a.alarm, b.alarm, c.alarm]), full.alarm
    )
    events = [*a.closed_events, *b.closed_events, *c.closed_events]
    assert [e["start"] for e in events] == [e["start"] for e in full.closed_events]
    for event in full.closed_events:
        assert len(event["top"]) >= 1


@pytest.mark.parametrize("method", METHODS)
def test_checkpoint_of_another_detector_is_refused(method):
    detector = _fitted(method)
    other = next(m for m in METHODS if m != method)
    state = OnlineMonitor(_fitted(other)).state_dict()
    with pytest.raises(DataError, match="checkpoint"):
        OnlineMonitor(detector).load_state_dict(state)


@pytest.mark.parametrize("method", METHODS)
def test_a_gross_fault_raises_more_alarms_than_normal_data(method):
    detector = _fitted(method)
    _, _, _, test, column = _case(method)
    normal = detector.evaluate(test).alarm[len(test) // 2 :].mean()
    faulty = detector.evaluate(_faulty(test, column)).alarm[len(test) // 2 :].mean()
    assert faulty > max(0.5, normal)


@pytest.mark.parametrize("method", METHODS)
def test_blame_points_at_the_faulty_variable(method):
    detector = _fitted(method)
    _, _, _, test, column = _case(method)
    data = _faulty(test, column)
    half = len(test) // 2
    blame = detector.blame(data.iloc[half + 50 :].reset_index(drop=True))
    assert list(blame.columns) == detector.blame_names()
    assert blame.abs().mean().idxmax() == column


# -- bad input: the documented errors ------------------------------------------------


@pytest.mark.parametrize("method", METHODS)
def test_nan_in_the_data_names_row_and_column(method):
    detector = _fitted(method)
    _, _, _, test, column = _case(method)
    bad = test.copy()
    bad.loc[7, column] = np.nan
    with pytest.raises(DataError, match=rf"NaN.*row 7.*'{column}'"):
        detector.evaluate(bad)


@pytest.mark.parametrize("method", METHODS)
def test_inf_in_the_data_is_refused(method):
    detector = _fitted(method)
    _, _, _, test, column = _case(method)
    bad = test.copy()
    bad.loc[3, column] = np.inf
    with pytest.raises(DataError, match="inf"):
        detector.evaluate(bad)


@pytest.mark.parametrize("method", METHODS)
def test_text_in_a_numeric_column_is_named(method):
    detector = _fitted(method)
    _, _, _, test, column = _case(method)
    bad = test.astype(object)
    bad.loc[5, column] = "I/O Timeout"
    with pytest.raises(DataError, match=rf"'{column}'.*non-numeric"):
        detector.evaluate(bad)


@pytest.mark.parametrize("method", METHODS)
def test_missing_variable_is_named(method):
    detector = _fitted(method)
    _, _, _, test, column = _case(method)
    with pytest.raises(DataError, match=rf"{column}"):
        detector.evaluate(test.drop(columns=[column]))


@pytest.mark.parametrize("method", METHODS)
def test_too_little_training_data_is_refused(method):
    cls, params, train, _, _ = _case(method)
    with pytest.raises(DataError):
        cls(**params).fit(train.iloc[:2])


@pytest.mark.parametrize("method", METHODS)
def test_constant_training_variable_is_refused(method):
    cls, params, train, _, column = _case(method)
    bad = train.copy()
    bad[column] = 1.0
    with pytest.raises(DataError, match=rf"{column}"):
        cls(**params).fit(bad)


# -- rows with missing values: every row gets an output row (issue 12) ---------------


@pytest.mark.parametrize("method", METHODS)
def test_every_row_is_scored_or_marked(method):
    from faultwatch.quality import score_rows

    detector = _fitted(method)
    _, _, _, test, column = _case(method)
    holes = test.copy()
    holes.loc[[40, 41], column] = np.nan
    result = score_rows(detector, holes)
    frame = result.to_frame()
    assert len(frame) == len(test)
    assert frame["n_missing"].tolist() == [int(i in (40, 41)) for i in range(len(test))]
    assert frame.loc[40, "status"] != "ok" and frame.loc[39, "status"] == "ok"
    if detector.supports_missing:
        assert frame.loc[40, "status"] == f"missing: {column}"
    else:  # not scored: an empty alarm, never a silent drop
        assert frame.loc[[40, 41], "alarm"].isna().all()
        assert frame["alarm"].notna().sum() == len(test) - 2
