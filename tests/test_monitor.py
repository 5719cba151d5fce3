"""PCAMonitor: conventions, invariances, component rules, persistence, streaming."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from faultwatch import DataError, ModelFileError, NotFittedError, PCAMonitor
from faultwatch.components import (
    broken_stick_expected,
    n_components_broken_stick,
    n_components_cpv,
    n_components_size_of_variance,
    press_profile,
)
from faultwatch.io import load_model, save_model


def _data(seed=0, n=800):
    rng = np.random.default_rng(seed)
    W = np.array([[1.0, 0.8, -0.5, 0.3, 0.1], [0.0, 0.5, 0.9, -0.7, 1.0]])
    X = rng.normal(size=(n, 2)) @ W + 0.2 * rng.normal(size=(n, 5))
    return X * np.array([1.0, 10.0, 0.1, 5.0, 2.0]) + np.array([0, 100, -3, 7, 1])


def test_fit_returns_self_and_sets_trailing_underscore_attributes():
    monitor = PCAMonitor(n_components=2)
    assert not [k for k in vars(monitor) if k.endswith("_")]
    assert monitor.fit(_data()) is monitor
    assert monitor.loadings_.shape == (5, 5)
    assert monitor.components_.shape == (2, 5)
    np.testing.assert_allclose(
        monitor.loadings_.T @ monitor.loadings_, np.eye(5), atol=1e-12
    )
    assert monitor.get_params()["n_components"] == 2
    assert monitor.set_params(confidence=0.95).confidence == 0.95
    with pytest.raises(TypeError, match="not a parameter"):
        monitor.set_params(bogus=1)


def test_not_fitted():
    with pytest.raises(NotFittedError, match="not fitted"):
        PCAMonitor().evaluate(np.ones((3, 2)))


def test_autoscaling_with_ddof_1_and_correlation_eigenvalues():
    X = _data()
    monitor = PCAMonitor(n_components=2).fit(X)
    np.testing.assert_allclose(monitor.scale_, X.std(axis=0, ddof=1))
    expected = np.sort(np.linalg.eigvalsh(np.corrcoef(X.T)))[::-1]
    np.testing.assert_allclose(monitor.eigenvalues_, expected, rtol=1e-10)


def test_signs_are_deterministic():
    X = _data()
    a = PCAMonitor(n_components=2).fit(X).loadings_
    b = PCAMonitor(n_components=2).fit(X[::-1]).loadings_
    np.testing.assert_allclose(a, b, atol=1e-10)


def test_unit_scaling_and_column_permutation_leave_statistics_unchanged():
    X, X_new = _data(0), _data(1, 300)
    base_t2, base_q = PCAMonitor(n_components=2).fit(X).statistics(X_new)
    factors = np.array([1000.0, 0.001, 3.0, -2.0, 1e5])  # units and sign
    scaled = PCAMonitor(n_components=2).fit(X * factors + 5.0)
    t2, q = scaled.statistics(X_new * factors + 5.0)
    np.testing.assert_allclose(t2, base_t2, rtol=1e-8)
    np.testing.assert_allclose(q, base_q, rtol=1e-8)
    order = [3, 0, 4, 1, 2]
    permuted = PCAMonitor(n_components=2).fit(X[:, order])
    t2, q = permuted.statistics(X_new[:, order])
    np.testing.assert_allclose(t2, base_t2, rtol=1e-8)
    np.testing.assert_allclose(q, base_q, rtol=1e-8)


def test_dataframe_columns_matched_by_name():
    X = pd.DataFrame(_data(), columns=list("abcde"))
    monitor = PCAMonitor(n_components=2).fit(X)
    shuffled = X[list("ecabd")]
    np.testing.assert_allclose(
        monitor.statistics(shuffled)[0], monitor.statistics(X)[0]
    )
    with pytest.raises(DataError, match=r"missing \['e'\]"):
        monitor.evaluate(X.drop(columns="e"))
    with pytest.raises(DataError, match=r"unexpected \['f'\]"):
        monitor.evaluate(X.assign(f=1.0))
    result = monitor.evaluate(X)
    assert list(result.to_frame().columns) == [
        "t2",
        "t2_limit",
        "q",
        "q_limit",
        "alarm_t2",
        "alarm_q",
        "alarm",
    ]


def test_component_rules_on_known_spectrum():
    lam = np.array([3.0, 1.2, 0.4, 0.3, 0.1])
    assert n_components_cpv(lam, 0.90) == 3  # 60 %, 84 %, 92 %
    assert n_components_cpv(lam, 0.84) == 2
    # broken stick for p = 5: g = (0.457, 0.257, 0.157, 0.090, 0.040)
    np.testing.assert_allclose(
        broken_stick_expected(5), [137 / 300, 77 / 300, 47 / 300, 27 / 300, 12 / 300]
    )
    assert n_components_broken_stick(lam) == 1  # 0.6 > 0.457, 0.24 < 0.257
    assert n_components_size_of_variance(lam, 1.0) == 2
    assert n_components_size_of_variance(lam, 0.7) == 2  # 0.7 * 1.0 mean


@pytest.mark.parametrize(
    "rule", ["cpv", "broken-stick", "variance-0.7", "variance-1.0", "press", "bic"]
)
def test_every_rule_finds_two_latent_factors(rule):
    rng = np.random.default_rng(3)
    W = rng.normal(size=(2, 8))
    W /= np.linalg.norm(
        W, axis=0
    )  # equal variances: isotropic noise after scaling (AIC)
    X = rng.normal(size=(2000, 2)) @ W * 3 + 0.3 * rng.normal(size=(2000, 8))
    assert PCAMonitor(n_components=rule).fit(X).n_components_ == 2


def test_aic_never_underfits_and_bic_is_consistent():
    rng = np.random.default_rng(3)
    W = rng.normal(size=(2, 8))
    W /= np.linalg.norm(W, axis=0)
    X = rng.normal(size=(2000, 2)) @ W * 3 + 0.3 * rng.normal(size=(2000, 8))
    assert PCAMonitor(n_components="aic").fit(X).n_components_ >= 2
    assert PCAMonitor(n_components="bic").fit(X).n_components_ == 2


def test_press_has_its_minimum_at_the_true_rank():
    # variable-wise prediction: PRESS rises again once components model noise
    rng = np.random.default_rng(4)
    X = rng.normal(size=(1500, 2)) @ rng.normal(size=(2, 7)) + 0.2 * rng.normal(
        size=(1500, 7)
    )
    press = press_profile(X, n_groups=5)
    assert press.shape == (7,)
    assert int(np.argmin(press)) == 2


def test_bad_training_data():
    X = _data()
    with pytest.raises(DataError, match=r"constant"):
        PCAMonitor().fit(np.column_stack([X, np.full(len(X), 3.0)]))
    bad = X.copy()
    bad[5, 2] = np.nan
    with pytest.raises(DataError, match="NaN"):
        PCAMonitor().fit(bad)
    bad = X.copy()
    bad[5, 2] = np.inf
    with pytest.raises(DataError, match="inf"):
        PCAMonitor().fit(bad)
    with pytest.raises(DataError, match="at least 3"):
        PCAMonitor().fit(X[:2])
    with pytest.raises(DataError, match="more than the data allow"):
        PCAMonitor(n_components=5).fit(X)
    with pytest.raises(DataError, match="more than the data allow"):
        PCAMonitor(n_components=4).fit(X[:5])
    with pytest.raises(DataError, match="at least 2 variables"):
        PCAMonitor().fit(X[:, :1])
    with pytest.raises(DataError, match="Unknown n_components rule"):
        PCAMonitor(n_components="magic").fit(X)
    with pytest.raises(DataError, match="features"):
        PCAMonitor().fit(X).evaluate(X[:, :4])


def test_chunked_evaluation_equals_batch():
    X, X_new = _data(0), _data(1, 1000)
    monitor = PCAMonitor(n_components=2, threshold="vsa", window=50).fit(X)
    batch = monitor.evaluate(X_new)
    state, frames = None, []
    for chunk in np.array_split(X_new, [1, 2, 100, 101, 555]):
        part = monitor.evaluate(chunk, state=state)
        state = part.state
        frames.append(part.to_frame())
    pd.testing.assert_frame_equal(
        pd.concat(frames, ignore_index=True),
        batch.to_frame().reset_index(drop=True),
        check_exact=False,
        rtol=1e-12,
    )


def test_save_load_identical_statistics(tmp_path):
    X, X_new = _data(0), _data(1, 200)
    monitor = PCAMonitor(n_components="aic", confidence=0.95).fit(
        pd.DataFrame(X, columns=list("abcde"))
    )
    path = tmp_path / "model.json"
    save_model(path, monitor, time_column="time")
    loaded = load_model(path)
    assert loaded.time_column == "time"
    frame = pd.DataFrame(X_new, columns=list("abcde"))
    pd.testing.assert_frame_equal(
        loaded.monitor.evaluate(frame).to_frame(),
        monitor.evaluate(frame).to_frame(),
        check_exact=True,
    )
    text = path.read_text()
    assert "pickle" not in text
    document = json.loads(text)
    assert document["format_version"] == 2


def test_corrupt_and_wrong_version_model_files(tmp_path):
    monitor = PCAMonitor(n_components=2).fit(_data())
    path = tmp_path / "model.json"
    save_model(path, monitor)
    document = json.loads(path.read_text())
    wrong = tmp_path / "wrong.json"
    wrong.write_text(json.dumps({**document, "format_version": 99}))
    with pytest.raises(ModelFileError, match="version 99"):
        load_model(wrong)
    truncated = tmp_path / "truncated.json"
    truncated.write_text(path.read_text()[:200])
    with pytest.raises(ModelFileError, match="not a valid JSON"):
        load_model(truncated)
    broken = tmp_path / "broken.json"
    del document["monitor"]["loadings"]
    broken.write_text(json.dumps(document))
    with pytest.raises(ModelFileError, match="corrupt"):
        load_model(broken)
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"hello": 1}))
    with pytest.raises(ModelFileError, match="not a faultwatch model"):
        load_model(other)
    with pytest.raises(ModelFileError, match="no such"):
        load_model(tmp_path / "absent.json")


def test_score_samples_and_predict():
    X = _data()
    monitor = PCAMonitor(n_components=2).fit(X)
    shifted = X[:50] + np.array([0, 0, 5.0, 0, 0])
    assert (monitor.predict(shifted) == -1).mean() > 0.9
    assert (monitor.predict(X) == 1).mean() > 0.95
    np.testing.assert_array_equal(
        monitor.score_samples(X) < -1, monitor.predict(X) == -1
    )


def test_non_numeric_cell_in_a_dataframe_is_named():
    frame = pd.DataFrame(_data(), columns=list("abcde")).astype({"c": object})
    frame.loc[17, "c"] = "I/O Timeout"
    with pytest.raises(DataError, match=r"'c'.*row 17: 'I/O Timeout'"):
        PCAMonitor().fit(frame)
    monitor = PCAMonitor(n_components=2).fit(
        pd.DataFrame(_data(), columns=list("abcde"))
    )
    with pytest.raises(DataError, match=r"'c'.*row 17"):
        monitor.evaluate(frame)
