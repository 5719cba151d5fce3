"""The data-quality summary (issue 12, item 6): its numbers on a hand-made table,
the lines ``fit`` and ``monitor`` print, and ``monitor --report``.

The hand-made table has 200 rows at 5-minute steps and four tags: ``a`` frozen
at one value for 31 rows (49-79), three empty cells in ``b`` (rows 10-12), two
status words in ``c`` (``Bad`` at row 20, ``I/O Timeout`` at row 21), ``d`` at
50 (far outside the training range) in rows 180-182; row 100 repeats the time
of row 99 and a two-hour gap comes before row 150.
"""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest

from faultwatch.cli import main
from faultwatch.io import read_table, time_stamps
from faultwatch.quality import QualityReference, QualitySummary, quality_summary

NAMES = ["a", "b", "c", "d"]
MIXING = np.array([[1.0, 0.6, -0.4, 0.8], [0.1, -0.9, 0.7, 0.3]])


def _process(n: int, seed: int) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    values = rng.normal(size=(n, 2)) @ MIXING + 0.3 * rng.normal(size=(n, 4))
    frame = pd.DataFrame(values.round(5), columns=NAMES)
    frame.insert(0, "timestamp", pd.date_range("2026-03-01", periods=n, freq="5min"))
    return frame


def _messy() -> pd.DataFrame:
    frame = _process(200, 7).astype(object)
    frame.loc[50:79, "a"] = frame.loc[49, "a"]  # a run of 31 identical values
    frame.loc[10:12, "b"] = None
    frame.loc[20, "c"] = "Bad"
    frame.loc[21, "c"] = "I/O Timeout"
    frame.loc[180:182, "d"] = 50.0
    times = pd.to_datetime(frame["timestamp"])
    times[100] = times[99]  # a duplicated time
    times[150:] = times[150:] + pd.Timedelta("2h")  # a gap before row 150
    frame["timestamp"] = times.dt.strftime("%Y-%m-%dT%H:%M:%S")
    return frame


@pytest.fixture
def files(tmp_path):
    train = tmp_path / "train.csv"
    _process(600, 3).to_csv(train, index=False)
    messy = tmp_path / "messy.csv"
    _messy().to_csv(messy, index=False)
    return train, messy


def _check_common(summary: QualitySummary) -> None:
    assert summary.rows == 200 and [t.tag for t in summary.tags] == NAMES
    assert summary.duplicated == [100]
    assert [row for row, _ in summary.gaps] == [150]
    assert summary.gaps[0][1] == pytest.approx(2 * 3600 + 300)
    assert summary.max_gap == pytest.approx(1500)
    tags = {t.tag: t for t in summary.tags}
    assert (tags["a"].missing, tags["b"].missing, tags["c"].missing) == (0, 3, 2)
    assert tags["b"].values == 197 and tags["b"].status_words == {}
    assert tags["c"].status_words == {"Bad": 1, "I/O Timeout": 1}
    assert tags["c"].status == 2
    assert tags["a"].longest_run == 31 and tags["a"].frozen == 1
    assert tags["a"].frozen_rows == 31 - 10  # flagged after 10 identical values
    assert (tags["b"].frozen, tags["c"].frozen, tags["d"].frozen) == (0, 0, 0)


def test_summary_numbers_on_a_hand_made_table(files):
    _, messy = files
    table = read_table(messy, non_numeric="status", nan_policy="score")
    summary = quality_summary(
        table.data,
        status=table.status,
        status_words=table.report.status_words,
        stamps=time_stamps(table.time),
        source="messy.csv",
    )
    _check_common(summary)
    assert summary.rows_with_missing == 5
    assert all(t.out_of_range is None for t in summary.tags)  # no reference
    frame = summary.table()
    assert list(frame.index) == NAMES
    assert frame.loc["b", "missing"] == 3 and frame.loc["c", "status words"] == 2
    assert frame.loc["c", "by word"] == "Bad 1, I/O Timeout 1"
    assert frame.loc["a", "frozen episodes"] == 1
    assert frame.loc["a", "longest flat run"] == 31
    # the report's own duplicates and gaps give the same summary
    again = quality_summary(
        table.data,
        status=table.status,
        status_words=table.report.status_words,
        duplicated=table.report.duplicated,
        gaps=table.report.gaps,
        max_gap=table.report.max_gap,
    )
    assert again.to_dict() | {"source": "x"} == summary.to_dict() | {"source": "x"}


def test_summary_with_a_reference_counts_out_of_range_and_uses_its_frozen_limit(
    files,
):
    train, messy = files
    reference = QualityReference.from_training([read_table(train).data], step=300.0)
    table = read_table(messy, non_numeric="status", nan_policy="score")
    summary = quality_summary(
        table.data,
        reference=reference,
        status=table.status,
        status_words=table.report.status_words,
        stamps=time_stamps(table.time),
    )
    _check_common(summary)
    assert [t.out_of_range for t in summary.tags] == [0, 0, 0, 3]
    # without the words, the status cells are counted as one kind
    plain = quality_summary(table.data, reference=reference, status=table.status)
    assert plain.tags[2].status_words == {"status word": 2}
    assert plain.duplicated == [] and plain.gaps == []  # no times given


def test_lines_are_compact_and_combine_adds_runs():
    frame = pd.DataFrame({f"t{k:02d}": [1.0, np.nan, float(k), 3.0] for k in range(14)})
    summary = quality_summary(frame, source="wide.csv")
    lines = summary.lines(limit=10)
    assert lines[0] == (
        "wide.csv: 4 rows, 14 tags; 1 row(s) with missing values; "
        "findings in 14 of 14 tags"
    )
    assert len(lines) == 12 and lines[-1] == "  ... 4 more tag(s)"
    assert lines[1] == "  t00: 1 missing"
    clean = quality_summary(frame.fillna(0.0), source="clean.csv")
    assert clean.lines() == ["clean.csv: 4 rows, 14 tags; no findings"]
    assert summary.has_findings and not clean.has_findings
    both = QualitySummary.combine([summary, clean])
    assert both.rows == 8 and both.runs == 2 and both.tags[0].missing == 1
    assert both.source == "wide.csv + clean.csv"


def _quality_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("data quality:")]


def test_fit_and_monitor_print_the_same_summary(files, tmp_path, capsys):
    train, messy = files
    model = tmp_path / "m.json"
    # fit on the messy table: the training data's summary
    argv = ["fit", str(messy), "--method", "pca", "-o", str(tmp_path / "x.json")]
    assert main([*argv, "--non-numeric", "status", "--nan-policy", "drop"]) == 0
    fit_lines = _quality_lines(capsys.readouterr().err)
    assert fit_lines == [
        "data quality: messy.csv: 200 rows, 4 tags; 5 row(s) dropped (missing "
        "values); 1 row(s) repeat the time of the row before (row 100); 1 gap(s) "
        "in the time axis longer than 1500 (before row 150); findings in 3 of 4 "
        "tags",
        "data quality:   a: frozen 1 episode(s), longest flat run 31 rows",
        "data quality:   b: 3 missing",
        "data quality:   c: 2 missing (status words 'Bad' 1, 'I/O Timeout' 1)",
    ]
    # fit on clean data, monitor the messy table: the same format
    assert main(["fit", str(train), "--method", "pca", "-o", str(model)]) == 0
    assert _quality_lines(capsys.readouterr().err) == []  # quiet when clean
    out = tmp_path / "out.csv"
    assert main(["monitor", str(model), str(messy), "-o", str(out)]) == 0
    captured = capsys.readouterr()
    assert _quality_lines(captured.err) == [
        "data quality: messy.csv: 200 rows, 4 tags; 1 row(s) repeat the time of the "
        "row before (row 100); 1 gap(s) in the time axis longer than 1500 (before "
        "row 150); 5 row(s) with missing values; findings in 4 of 4 tags",
        "data quality:   a: frozen 1 episode(s), longest flat run 31 rows",
        "data quality:   b: 3 missing",
        "data quality:   d: 3 out of range",
        "data quality:   c: 2 missing (status words 'Bad' 1, 'I/O Timeout' 1)",
    ]
    assert "data-quality event(s)" in captured.out
    assert len(pd.read_csv(out)) == 200


def _row(html: str, tag: str) -> list[str]:
    """The cells of the data-quality table's row of a tag."""
    match = re.search(rf"<th>{tag}</th>(.*?)</tr>", html, flags=re.S)
    assert match, tag
    return re.findall(r"<td>(.*?)</td>", match.group(1))


@pytest.mark.parametrize("method", ["pca", "drift"])
def test_monitor_report_holds_the_chart_events_and_quality_table(
    files, tmp_path, capsys, method
):
    train, messy = files
    model = tmp_path / "m.json"
    assert main(["fit", str(train), "--method", method, "-o", str(model)]) == 0
    report = tmp_path / "report.html"
    argv = ["monitor", str(model), str(messy), "-o", str(tmp_path / "o.csv")]
    assert main([*argv, "--report", str(report)]) == 0
    assert f"report written to {report}" in capsys.readouterr().out
    html = report.read_text(encoding="utf-8")
    assert html.count("data:image/png;base64,") == 1  # the monitoring chart
    assert 'id="alarm-events"' in html and 'id="data-quality"' in html
    assert "1 row(s) repeat the time of the row before (row 100)" in html
    # values, missing, status words, by word, frozen, longest run, out of range
    assert _row(html, "a") == ["200", "0", "0", "", "1", "31", "0"]
    assert _row(html, "b") == ["197", "3", "0", "", "0", "1", "0"]
    assert _row(html, "c") == ["198", "2", "2", "Bad 1, I/O Timeout 1", "0", "1", "0"]
    assert _row(html, "d") == ["200", "0", "0", "", "0", "3", "3"]
    assert "Data-quality events" in html and "<td>frozen</td>" in html
    assert "<script" not in html and "http://" not in html


def test_fit_report_holds_the_training_quality_table(files, tmp_path, capsys):
    _, messy = files
    report = tmp_path / "fit.html"
    argv = ["fit", str(messy), "--method", "pca", "-o", str(tmp_path / "m.json")]
    options = ["--non-numeric", "status", "--nan-policy", "drop"]
    assert main([*argv, *options, "--report", str(report)]) == 0
    assert f"report written to {report}" in capsys.readouterr().out
    html = report.read_text(encoding="utf-8")
    assert "PCA on 4 variables" in html and 'id="data-quality"' in html
    # as read (the 5 rows with missing values dropped afterwards); no reference
    assert _row(html, "a") == ["195", "0", "0", "", "1", "31", "-"]
    assert _row(html, "b") == ["195", "3", "0", "", "0", "1", "-"]
    assert _row(html, "c") == ["195", "2", "2", "Bad 1, I/O Timeout 1", "0", "1", "-"]
    assert main([*argv, "--out-of-core", "--report", str(report)]) == 1
    assert "--report is not available" in capsys.readouterr().err


def test_monitor_report_with_engine_dask_is_refused(files, tmp_path, capsys):
    train, messy = files
    model = tmp_path / "m.json"
    assert main(["fit", str(train), "--method", "pca", "-o", str(model)]) == 0
    argv = ["monitor", str(model), str(messy), "-o", str(tmp_path / "o.csv")]
    assert main([*argv, "--engine", "dask", "--report", str(tmp_path / "r.html")]) == 1
    assert "--report is not available with --engine dask" in capsys.readouterr().err
