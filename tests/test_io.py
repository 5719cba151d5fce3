"""Reading plant tables: every bad-input case gets a clear error naming the problem."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from faultwatch import DataError
from faultwatch.examples import example_process
from faultwatch.io import read_table, write_table


@pytest.fixture
def frame():
    return example_process(50, seed=0)


def _write(tmp_path, frame, name="data.csv"):
    path = tmp_path / name
    write_table(frame, path)
    return path


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_round_trip_and_time_detection(tmp_path, frame, suffix):
    table = read_table(_write(tmp_path, frame, "d" + suffix))
    assert table.time_name == "time"
    assert list(table.data.columns) == [c for c in frame.columns if c != "time"]
    np.testing.assert_allclose(
        table.data.to_numpy(), frame.drop(columns="time").to_numpy()
    )


def test_timestamp_strings(tmp_path, frame):
    frame = frame.drop(columns="time")
    frame.insert(
        0,
        "timestamp",
        pd.date_range("2026-01-01", periods=len(frame), freq="s").astype(str),
    )
    table = read_table(_write(tmp_path, frame))
    assert table.time_name == "timestamp"
    assert pd.api.types.is_datetime64_any_dtype(table.time)


def test_empty_file(tmp_path):
    path = tmp_path / "empty.csv"
    path.write_text("")
    with pytest.raises(DataError, match="empty"):
        read_table(path)
    path.write_text("a,b\n")
    with pytest.raises(DataError, match="no rows"):
        read_table(path)


def test_missing_file_and_unknown_type(tmp_path):
    with pytest.raises(DataError, match="no such file"):
        read_table(tmp_path / "absent.csv")
    path = tmp_path / "data.ods"
    path.write_text("x")
    with pytest.raises(DataError, match="unknown file type"):
        read_table(path)


def test_time_going_backwards(tmp_path, frame):
    frame.loc[20, "time"] = 3.0
    with pytest.raises(DataError, match="time goes backwards at row 20"):
        read_table(_write(tmp_path, frame))


def test_non_numeric_text_named_and_policy(tmp_path, frame):
    frame["pump_power"] = frame["pump_power"].astype(object)
    frame.loc[7, "pump_power"] = "I/O Timeout"
    path = _write(tmp_path, frame)
    with pytest.raises(DataError, match=r"'pump_power'.*row 7: 'I/O Timeout'"):
        read_table(path)
    with pytest.raises(DataError, match="missing value"):
        read_table(path, non_numeric="missing")
    table = read_table(path, non_numeric="missing", nan_policy="drop")
    assert table.dropped_rows == 1 and len(table.data) == 49
    filled = read_table(path, non_numeric="missing", nan_policy="ffill")
    assert filled.data.loc[7, "pump_power"] == filled.data.loc[6, "pump_power"]


def test_nan_and_inf(tmp_path, frame):
    frame.loc[3, "feed_flow"] = np.nan
    with pytest.raises(DataError, match=r"'feed_flow' at row 3"):
        read_table(_write(tmp_path, frame))
    frame.loc[3, "feed_flow"] = np.inf
    with pytest.raises(DataError, match=r"inf at row 3"):
        read_table(_write(tmp_path, frame, "inf.parquet"))


def test_exclude_and_time_column_options(tmp_path, frame):
    path = _write(tmp_path, frame)
    table = read_table(path, exclude=["pump_power"], time_column="none")
    assert "time" in table.data.columns and "pump_power" not in table.data.columns
    with pytest.raises(DataError, match="cannot exclude"):
        read_table(path, exclude=["nope"])
    with pytest.raises(DataError, match="Time column 'clock' not found"):
        read_table(path, time_column="clock")


def test_duplicated_columns(tmp_path):
    path = tmp_path / "dup.csv"
    path.write_text("a,b,a\n1,2,3\n4,5,6\n")
    # pandas renames duplicates a.1; we still see them as distinct, that is fine,
    # but a file with literally equal stripped names is caught
    path.write_text("a,b,a \n1,2,3\n4,5,6\n")
    with pytest.raises(DataError, match="duplicated"):
        read_table(path)
