"""Tests of faultwatch.dynamic: lag matrix (3.1), chunked lagging, Ku lag rule."""

from __future__ import annotations

import json
from itertools import pairwise

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from faultwatch.dynamic import (
    LagExpander,
    LagState,
    lag_matrix,
    lag_names,
    select_lags_ku,
)
from faultwatch.exceptions import DataError


def test_lag_matrix_follows_eq_3_1_column_order():
    X = np.array([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0], [4.0, 40.0]])
    lagged = lag_matrix(X, 2)
    # [x1(t), x1(t-1), x1(t-2), x2(t), x2(t-1), x2(t-2)]
    np.testing.assert_array_equal(
        lagged, [[3, 2, 1, 30, 20, 10], [4, 3, 2, 40, 30, 20]]
    )
    assert lag_names(["a", "b"], 2) == [
        "a",
        "a_lag1",
        "a_lag2",
        "b",
        "b_lag1",
        "b_lag2",
    ]
    time_major = lag_matrix(X, 1, order="time")
    np.testing.assert_array_equal(time_major[0], [2, 20, 1, 10])
    assert lag_names(["a", "b"], 1, order="time") == ["a", "b", "a_lag1", "b_lag1"]


def test_zero_lags_is_identity():
    X = np.arange(6.0).reshape(3, 2)
    np.testing.assert_array_equal(lag_matrix(X, 0), X)
    np.testing.assert_array_equal(LagExpander(0).transform(X).values, X)


def test_padding_repeats_the_first_row_and_flags_warm_up():
    X = np.array([[1.0], [2.0], [3.0]])
    result = LagExpander(2).transform(X)
    np.testing.assert_array_equal(result.values, [[1, 1, 1], [2, 1, 1], [3, 2, 1]])
    assert result.warming_up.tolist() == [True, True, False]
    assert not np.isnan(result.values).any()
    np.testing.assert_array_equal(lag_matrix(X, 2, warmup="pad"), result.values)


@settings(max_examples=40, deadline=None)
@given(
    lags=st.integers(0, 4),
    cuts=st.lists(st.integers(0, 30), min_size=0, max_size=6),
    order=st.sampled_from(["variable", "time"]),
)
def test_chunked_equals_batch(lags, cuts, order):
    rng = np.random.default_rng(lags + len(cuts))
    X = rng.normal(size=(30, 3))
    expander = LagExpander(lags, order=order)
    batch = expander.transform(X)
    bounds = [0, *sorted(cuts), 30]
    state = None
    values, flags = [], []
    for start, stop in pairwise(bounds):
        part = expander.transform(X[start:stop], state=state)
        # the state survives a JSON round trip
        state = LagState.from_dict(json.loads(json.dumps(part.state.to_dict())))
        values.append(part.values)
        flags.append(part.warming_up)
    np.testing.assert_array_equal(np.vstack(values), batch.values)
    np.testing.assert_array_equal(np.concatenate(flags), batch.warming_up)
    # rows with full history equal the 'drop' matrix
    np.testing.assert_array_equal(batch.values[lags:], lag_matrix(X, lags, order=order))


def test_bad_input_is_a_clear_error():
    with pytest.raises(DataError, match="lags"):
        lag_matrix(np.zeros((5, 2)), -1)
    with pytest.raises(DataError, match="history"):
        lag_matrix(np.ones((2, 2)), 2)
    with pytest.raises(DataError, match="NaN"):
        lag_matrix(np.array([[1.0, np.nan], [2.0, 3.0]]), 1)
    with pytest.raises(DataError, match="warmup"):
        lag_matrix(np.ones((4, 2)), 1, warmup="zeros")
    first = LagExpander(1).transform(np.ones((3, 2)))
    with pytest.raises(DataError, match="features"):
        LagExpander(1).transform(np.ones((3, 3)), state=first.state)
    with pytest.raises(DataError, match="lag"):
        LagExpander(2).transform(np.ones((3, 2)), state=first.state)
    with pytest.raises(DataError, match="Corrupt"):
        LagState.from_dict({"lags": 2, "n_seen": 3, "history": [[1.0, 2.0]]})


def test_ku_rule_finds_a_one_lag_relation():
    # x2(t) follows x1(t-1) almost exactly: a relation that needs one lag.
    rng = np.random.default_rng(0)
    x1 = rng.normal(size=1001)
    X = np.column_stack(
        [x1[1:], x1[:-1] + 0.01 * rng.normal(size=1000), rng.normal(size=1000)]
    )
    selection = select_lags_ku(X, max_lags=4)
    assert selection.lags == 1
    assert selection.converged
    assert selection.new_relations[1] >= 1
    assert selection.to_dict()["rule"] == "ku1995"


def test_ku_rule_static_data_needs_no_lag():
    rng = np.random.default_rng(1)
    latent = rng.normal(size=(800, 1))
    X = np.hstack([latent, -latent]) + 0.01 * rng.normal(size=(800, 2))
    X = np.hstack([X, rng.normal(size=(800, 1))])
    selection = select_lags_ku(X, max_lags=3)
    assert selection.relations[0] == 1
    assert selection.lags == 0


def test_ku_rule_on_tennessee_eastman_normal_data():
    from faultwatch.datasets import load_tep

    selection = select_lags_ku(load_tep(0, "train"))
    assert selection.lags == 2
    assert selection.relations == (6, 14, 26, 38)
