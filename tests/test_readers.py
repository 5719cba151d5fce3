"""One table validation for every reader: ``read_table``, the out-of-core reader
and the ``watch`` line parser give the same values and name the same bad cell
(:func:`faultwatch.io.check_block`); separators are sniffed; SKAB files work with
no options beyond ``--exclude``.

The SKAB data is GPL-3.0 and never shipped with faultwatch: the test that needs
it reads ``../shared/skab`` relative to the repository root and is skipped when it
is absent.
"""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from faultwatch import DataError, PCAMonitor
from faultwatch.cli import build_parser
from faultwatch.cli import main as cli_main
from faultwatch.cli.watch import watcher_keywords
from faultwatch.io import (
    check_block,
    read_table,
    resolve_columns,
    save_model,
    sniff_separator,
)
from faultwatch.io.batches import iter_table_batches, table_columns
from faultwatch.watch import Watcher

SKAB = Path(__file__).resolve().parents[1].parent / "shared" / "skab"
NAMES = ["a", "b", "c"]
BAD_ROW = 24  # the first row of a batch of 8: the time is checked across batches
BATCH = 8


def _frame(n: int = 40, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    latent = rng.normal(size=(n, 1))
    values = latent @ np.array([[1.0, 0.5, -0.7]]) + 0.2 * rng.normal(size=(n, 3))
    frame = pd.DataFrame(values, columns=NAMES)
    frame.insert(0, "time", np.arange(n) * 0.5)
    return frame


def _lines(frame: pd.DataFrame, sep: str = ",") -> list[str]:
    return frame.to_csv(index=False, sep=sep).splitlines()


@pytest.fixture
def model(tmp_path):
    path = tmp_path / "model.json"
    fitted = PCAMonitor(n_components=1).fit(_frame(300, seed=1).drop(columns="time"))
    save_model(path, fitted, time_column="time")
    return path


def _watch_rows(model: Path, data: Path, tmp_path: Path, *extra: str):
    """What the watcher's parser makes of a file, read in batches of BATCH lines."""
    args = build_parser().parse_args(
        [
            "watch",
            str(model),
            "--input",
            str(data),
            "--alarms",
            str(tmp_path / "alarms.sqlite"),
            *extra,
        ]
    )
    watcher = Watcher(**watcher_keywords(args))
    watcher.last_time, watcher.last_token = None, ""
    source = watcher._open_input(None)
    rows, times, first = [], [], 2
    while lines := source.read(BATCH):
        values, stamps = watcher._parse(lines, first)
        first += len(lines)
        rows.append(values)
        times.extend(stamps)
    watcher.db.close()
    return np.vstack(rows), times, watcher.pending_bad


def _batches(path: Path, **options) -> np.ndarray:
    batches = iter_table_batches(path, batch_rows=BATCH, **options)
    return np.vstack([values for _, values in batches])


def test_the_three_readers_give_the_same_values(tmp_path, model):
    frame = _frame()
    frame["time"] = pd.date_range("2020-03-09 10:14:33", periods=len(frame), freq="s")
    frame = frame.rename(columns={"time": "datetime"})
    path = tmp_path / "semicolon.csv"
    path.write_text("\n".join(_lines(frame, sep=";")) + "\n")
    table = read_table(path)
    assert table.time_name == "datetime"
    assert list(table.data.columns) == NAMES
    np.testing.assert_array_equal(_batches(path), table.data.to_numpy())
    values, times, bad = _watch_rows(model, path, tmp_path)
    assert bad == []
    np.testing.assert_array_equal(values, table.data.to_numpy())
    assert pd.to_datetime(pd.Series(times)).equals(table.time)
    assert table_columns(path) == ("datetime", NAMES)


#: bad cell -> (column, cell, what read_table and the out-of-core reader say,
#: watch's reason)
BAD_CELLS = {
    "text": (
        "b",
        "I/O Timeout",
        "'b' holds non-numeric text",
        "non-numeric value in 'b'",
    ),
    "inf": ("c", "inf", "'c' holds inf at row 24", "missing or infinite value in 'c'"),
    "nan": ("a", "nan", "missing value(s)", "missing or infinite value in 'a'"),
    "time backwards": (
        "time",
        "1.0",
        "time goes backwards at row 24 (11.5 then 1.0)",
        "time goes backwards (1.0 after 11.5)",
    ),
    "time not a time": (
        "time",
        "soon",
        "'time' has a value that is not a time at row 24",
        "time 'soon' is not a time",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_CELLS))
def test_the_three_readers_name_the_same_bad_cell(tmp_path, model, case):
    column, cell, message, reason = BAD_CELLS[case]
    lines = _lines(_frame())
    header = lines[0].split(",")
    fields = lines[1 + BAD_ROW].split(",")
    fields[header.index(column)] = cell
    lines[1 + BAD_ROW] = ",".join(fields)
    path = tmp_path / f"{case.replace(' ', '_')}.csv"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError) as in_memory:
        read_table(path)
    with pytest.raises(DataError) as out_of_core:
        _batches(path)
    for error in (in_memory, out_of_core):
        text = str(error.value)
        assert text.startswith(f"{path}: "), text
        assert message in text, text
        assert f"row {BAD_ROW}" in text, text
        assert f"'{column}'" in text or case == "time backwards", text
    values, _, bad = _watch_rows(model, path, tmp_path, "--nan-policy", "error")
    assert [(line, why) for line, why, _ in bad] == [(BAD_ROW + 2, reason)]
    assert values.shape == (39, 3)
    if case in ("text", "nan"):  # the rows watch keeps are the rows read_table keeps
        good = read_table(path, nan_policy="drop", non_numeric="missing")
        np.testing.assert_array_equal(values, good.data.to_numpy())


def test_watch_bad_row_reasons_are_unchanged(tmp_path, model):
    lines = _lines(_frame())
    lines[6] = "2.0,1,2"  # wrong field count
    lines[10] = lines[10].replace(lines[10].split(",")[2], "I/O Timeout", 1)
    lines[13] = "0.1," + lines[13].split(",", 1)[1]  # time goes backwards
    lines[16] = lines[16].replace(lines[16].split(",")[3], "nan", 1)
    lines[19] = "later," + lines[19].split(",", 1)[1]
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(lines) + "\n")
    _, _, bad = _watch_rows(model, path, tmp_path, "--nan-policy", "error")
    assert [(line, why) for line, why, _ in bad] == [
        (7, "3 fields, expected 4"),
        (11, "non-numeric value in 'b'"),
        (14, "time goes backwards (0.1 after 5.5)"),
        (17, "missing or infinite value in 'c'"),
        (20, "time 'later' is not a time"),
    ]


def test_check_block_reports_every_bad_cell_in_absolute_rows():
    frame = pd.DataFrame(
        {"t": ["1", "2", "x", "0.7", "4"], "u": ["1", "oops", "3", "4", "inf"]}
    )
    check = check_block(
        frame, ["u"], time_name="t", source="s", first_row=100, last_time=0.5
    )
    assert [(p.row, p.column, p.reason) for p in check.problems] == [
        (101, "u", "non-numeric"),
        (102, "t", "not a time"),
        (103, "t", "backwards"),
        (104, "u", "inf"),
    ]
    assert check.problems[2].previous == "1"  # row 101 is bad, so row 100 is the last
    assert check.last_time.stamp == 1.0
    assert np.isnan(check.values[1, 0])
    assert np.isinf(check.values[4, 0])
    assert check.bad.tolist() == [False, True, True, True, True]
    # carried across blocks: the next block goes back from row 100's time
    later = check_block(
        pd.DataFrame({"t": [0.9], "u": [1.0]}),
        ["u"],
        time_name="t",
        source="s",
        first_row=105,
        last_time=check.last_time,
    )
    assert later.problems[0][:3] == (105, "t", "backwards")
    assert "(1.0 then 0.9)" not in later.message(later.problems[0])  # label as read
    assert "('1' then 0.9)" in later.message(later.problems[0])


def test_columns_are_resolved_once():
    columns = resolve_columns(["DateTime", "x", "y", "label"], exclude=["label"])
    assert (columns.time_name, columns.variables) == ("DateTime", ["x", "y"])
    model = resolve_columns(["time", "y", "x", "z"], variables=["x", "y"])
    assert model.variables == ["x", "y"]
    assert model.extra == ["z"]
    with pytest.raises(DataError, match=r"variable\(s\) \['w'\] of the model"):
        resolve_columns(["time", "x"], variables=["x", "w"])
    with pytest.raises(DataError, match="cannot exclude"):
        resolve_columns(["x"], exclude=["nope"])
    with pytest.raises(DataError, match="Time column 'clock' not found"):
        resolve_columns(["x"], time_column="clock")
    with pytest.raises(DataError, match="duplicated"):
        resolve_columns(["x", "x"])


@pytest.mark.parametrize(
    ("sep", "name"), [(",", "comma"), (";", "semicolon"), ("\t", "tab")]
)
def test_separators_are_sniffed_or_given(tmp_path, sep, name):
    frame = _frame(12)
    path = tmp_path / "data.csv"
    path.write_text("\n".join(_lines(frame, sep=sep)) + "\n")
    assert sniff_separator(path.read_text().splitlines()[:2]) == sep
    np.testing.assert_array_equal(
        read_table(path).data.to_numpy(), frame[NAMES].to_numpy()
    )
    np.testing.assert_array_equal(
        read_table(path, sep=sep).data.to_numpy(), frame[NAMES].to_numpy()
    )
    np.testing.assert_array_equal(_batches(path), frame[NAMES].to_numpy())
    out = tmp_path / "model.json"
    assert (
        cli_main(["fit", str(path), "--method", "pca", "--sep", name, "-o", str(out)])
        == 0
    )
    if sep != ",":  # a wrong separator leaves one column of text
        with pytest.raises(DataError):
            read_table(path, sep=",")
    # a header name with a comma does not fool the sniffer
    assert sniff_separator(["time;Temp, C;b", "0;1,5;2"]) == ";"


def test_watch_sniffs_the_separator(tmp_path, model):
    path = tmp_path / "semicolon.csv"
    path.write_text("\n".join(_lines(_frame(), sep=";")) + "\n")
    values, times, bad = _watch_rows(model, path, tmp_path)
    assert bad == []
    assert values.shape == (40, 3)
    assert times[:2] == ["0.0", "0.5"]
    values, _, _ = _watch_rows(model, path, tmp_path, "--sep", ";")
    assert values.shape == (40, 3)


@pytest.mark.skipif(
    not (SKAB / "valve1" / "0.csv").is_file(),
    reason=f"SKAB data (GPL-3.0, not shipped) not found at {SKAB}",
)
def test_skab_file_fits_and_monitors_with_only_exclude(tmp_path, capsys):
    data = tmp_path / "skab.csv"
    shutil.copyfile(SKAB / "valve1" / "0.csv", data)
    model = tmp_path / "model.json"
    assert (
        cli_main(
            ["fit", str(data), "--exclude", "anomaly,changepoint", "-o", str(model)]
        )
        == 0
    )
    out = tmp_path / "out.csv"
    assert cli_main(["monitor", str(model), str(data), "-o", str(out)]) == 0
    results = pd.read_csv(out)
    n_rows = len(pd.read_csv(data, sep=";"))
    assert len(results) == n_rows
    assert results.columns[0] == "datetime"
    assert "alarm" in results.columns
    capsys.readouterr()
    db = tmp_path / "alarms.sqlite"
    assert (
        cli_main(
            [
                "watch",
                str(model),
                "--input",
                str(data),
                "--alarms",
                str(db),
                "--ignore-extra",
            ]
        )
        == 0
    )
    with sqlite3.connect(db) as con:
        assert con.execute("SELECT COUNT(*) FROM bad_rows").fetchone()[0] == 0
