"""Fuzzed loaders (issue 12): malformed tables and model files give the documented
error, a one-line message, or a correct result; never another exception.

Random bytes, truncated files, wrong types, huge numbers, unicode names, empty
columns and status words are thrown at :func:`faultwatch.io.read_table`,
:func:`faultwatch.io.load_model` and the ``faultwatch monitor`` command.
Example counts are kept small for the test-suite budget (a few seconds each).
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from faultwatch import DataError, FaultwatchError, ModelFileError, PCAMonitor
from faultwatch.cli import main
from faultwatch.io import load_model, model_checksum, read_table, save_model

FUZZ = settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
    derandomize=True,
)

CELLS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-(10**30), max_value=10**30).map(str),
    st.sampled_from(
        ["", " ", "1e400", "-1e400", "nan", "NaN", "Bad", "I/O Timeout", "1,5", "--"]
    ),
    st.text(max_size=8),
)
NAMES = st.one_of(
    st.sampled_from(["time", "timestamp", "a", "b", "Temperatur °C", "流量", ""]),
    st.text(min_size=0, max_size=6),
)


def _one_line(error: BaseException) -> None:
    text = str(error)
    assert text and "\n" not in text, repr(text)


def _read(path, **options):
    try:
        return read_table(path, **options)
    except DataError as error:
        _one_line(error)
        return None


@FUZZ
@given(
    data=st.binary(max_size=400), suffix=st.sampled_from([".csv", ".parquet", ".xlsx"])
)
def test_random_bytes_give_a_data_error(tmp_path, data, suffix):
    path = tmp_path / f"random{suffix}"
    path.write_bytes(data)
    table = _read(path)
    if table is not None:  # bytes that happen to be a table: a valid one
        assert table.data.shape[0] >= 1
        assert np.isfinite(table.data.to_numpy()).all()


@FUZZ
@given(
    names=st.lists(NAMES, min_size=1, max_size=4),
    rows=st.lists(st.lists(CELLS, min_size=1, max_size=5), min_size=0, max_size=6),
    sep=st.sampled_from([",", ";", "\t"]),
    policy=st.sampled_from(
        [
            ("error", "error"),
            ("status", "score"),
            ("missing", "drop"),
            ("missing", "ffill"),
        ]
    ),
)
def test_malformed_csv_is_refused_or_read_correctly(tmp_path, names, rows, sep, policy):
    lines = [sep.join(names)] + [sep.join(row) for row in rows]
    path = tmp_path / "fuzz.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    non_numeric, nan_policy = policy
    table = _read(path, non_numeric=non_numeric, nan_policy=nan_policy)
    if table is None:
        return
    values = table.data.to_numpy()
    assert not np.isinf(values).any()  # inf is always refused
    if nan_policy == "score":  # every row read is kept
        assert len(table.data) == table.report.rows
    else:
        assert not np.isnan(values).any()
    if table.time is not None:
        assert len(table.time) == len(table.data)


@FUZZ
@given(cut=st.floats(min_value=0.0, max_value=0.98))
def test_truncated_parquet_gives_a_data_error(tmp_path, cut):
    frame = pd.DataFrame({"time": np.arange(50.0), "a": np.arange(50.0) ** 2})
    frame["b"] = np.sin(frame["a"])
    whole = tmp_path / "whole.parquet"
    frame.to_parquet(whole)
    data = whole.read_bytes()
    path = tmp_path / "cut.parquet"
    path.write_bytes(data[: int(cut * len(data))])
    assert _read(path) is None


@pytest.fixture(scope="module")
def model_document(tmp_path_factory):
    rng = np.random.default_rng(0)
    X = pd.DataFrame(rng.normal(size=(200, 3)) @ [[1, 0.5, 0], [0, 1, 0.3], [0, 0, 1]])
    X.columns = ["a", "b", "c"]
    path = tmp_path_factory.mktemp("model") / "m.json"
    save_model(path, PCAMonitor(n_components=1).fit(X), time_column="time")
    return json.loads(path.read_text())


def _paths(value, prefix=()):
    """Every (path, value) in a JSON document."""
    yield prefix, value
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _paths(item, (*prefix, key))
    elif isinstance(value, list):
        for i, item in enumerate(value[:4]):
            yield from _paths(item, (*prefix, i))


REPLACEMENTS = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**20), max_value=10**20),
    st.floats(allow_nan=False, allow_infinity=False),
    st.text(max_size=5),
    st.lists(st.integers(min_value=-3, max_value=3), max_size=3),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)


@FUZZ
@given(data=st.data(), resign=st.booleans())
def test_tampered_model_files_are_refused(tmp_path, model_document, data, resign):
    document = copy.deepcopy(model_document)
    paths = [p for p, _ in _paths(document) if p]
    where = data.draw(st.sampled_from(paths))
    parent = document
    for key in where[:-1]:
        parent = parent[key]
    if data.draw(st.booleans()) and isinstance(parent, dict):
        del parent[where[-1]]
    else:
        parent[where[-1]] = data.draw(REPLACEMENTS)
    if resign:  # a self-consistent forgery reaches the model's own checks
        document["checksum"] = model_checksum(document)
    path = tmp_path / "m.json"
    path.write_text(json.dumps(document))
    try:
        saved = load_model(path)
    except ModelFileError as error:
        _one_line(error)
        return
    # loaded: then it must work as a model (or fail with a faultwatch error)
    try:
        saved.monitor.evaluate(np.zeros((2, len(saved.monitor.variables_))))
    except FaultwatchError as error:
        _one_line(error)


@FUZZ
@given(text=st.text(max_size=300), cut=st.integers(min_value=0, max_value=4000))
def test_broken_model_text_gives_a_model_file_error(
    tmp_path, model_document, text, cut
):
    path = tmp_path / "m.json"
    path.write_text(json.dumps(model_document)[:cut] + text)
    try:
        load_model(path)
    except ModelFileError as error:
        _one_line(error)


@settings(max_examples=15, deadline=None, derandomize=True)
@given(
    rows=st.lists(st.lists(CELLS, min_size=3, max_size=3), min_size=0, max_size=5),
    header=st.sampled_from(["time,a,b,c", "a;b;c", "time,a,b", "t,x,y,z", ""]),
)
def test_monitor_command_never_shows_a_traceback(tmp_path_factory, rows, header):
    folder = tmp_path_factory.mktemp("cli")
    rng = np.random.default_rng(1)
    train = pd.DataFrame(rng.normal(size=(100, 3)), columns=["a", "b", "c"])
    train.insert(0, "time", np.arange(100.0))
    train.to_csv(folder / "train.csv", index=False)
    model = folder / "m.json"
    assert (
        main(["fit", str(folder / "train.csv"), "--method", "pca", "-o", str(model)])
        == 0
    )
    data = folder / "data.csv"
    data.write_text("\n".join([header, *(",".join(r) for r in rows)]) + "\n")
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["monitor", str(model), str(data), "-o", str(folder / "o.csv")])
    messages = [line for line in err.getvalue().splitlines() if "error" in line]
    assert "internal error" not in err.getvalue() and "Traceback" not in err.getvalue()
    if code != 0:
        assert len(messages) == 1 and messages[0].startswith("faultwatch: error:")


@settings(max_examples=15, deadline=None, derandomize=True)
@given(
    rows=st.lists(
        st.lists(CELLS, min_size=2, max_size=5).map(",".join), min_size=1, max_size=6
    )
)
def test_watch_records_every_malformed_line_and_goes_on(tmp_path_factory, rows):
    import contextlib
    import io
    import sqlite3

    folder = tmp_path_factory.mktemp("watch")
    rng = np.random.default_rng(2)
    train = pd.DataFrame(rng.normal(size=(100, 3)), columns=["a", "b", "c"])
    train.insert(0, "time", np.arange(100.0))
    train.to_csv(folder / "train.csv", index=False)
    model = folder / "m.json"
    with contextlib.redirect_stdout(io.StringIO()):
        assert (
            main(
                ["fit", str(folder / "train.csv"), "--method", "pca", "-o", str(model)]
            )
            == 0
        )
    data = folder / "live.csv"
    data.write_text("time,a,b,c\n" + "\n".join(rows) + "\n")
    db, out = folder / "alarms.sqlite", folder / "out.csv"
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(
            [
                "watch",
                str(model),
                "--input",
                str(data),
                "--alarms",
                str(db),
                "--out",
                str(out),
            ]
        )
    assert code == 0, err.getvalue()
    assert "Traceback" not in err.getvalue()
    with sqlite3.connect(db) as con:
        bad = con.execute("SELECT COUNT(*) FROM bad_rows").fetchone()[0]
    written = len(pd.read_csv(out)) if out.exists() and out.stat().st_size else 0
    raw = data.read_bytes().split(b"\n")[1:]  # the watcher's lines after the header
    lines = [r for r in raw if r.decode("utf-8", errors="replace").strip()]
    assert written + bad == len(lines)  # every line scored, marked or recorded
