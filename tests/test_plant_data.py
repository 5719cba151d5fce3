"""Real plant data as it comes (issue 12): messy exports read, every row scored,
the fit remembered, data-quality events beside fault alarms.

The PCA missing-data statistics are checked against an independent calculation:
the conditional Gaussian of the scores given the observed variables, written
out by hand from the model's covariance, and SciPy's chi-square and Monte
Carlo quantiles for the limits.
"""

from __future__ import annotations

import json
import sqlite3

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from faultwatch import DataError, ModelFileError, PCAMonitor
from faultwatch.cli import main
from faultwatch.dynamic import DynamicPCAMonitor
from faultwatch.io import (
    load_model,
    read_table,
    save_model,
    sniff_decimal,
    sniff_time_format,
)
from faultwatch.quality import (
    QualityReference,
    QualityState,
    check_quality,
    gap_breaks,
    quality_events,
    score_rows,
)

NAMES = ["a", "b", "c", "d"]
MIXING = np.array([[1.0, 0.6, -0.4, 0.8], [0.1, -0.9, 0.7, 0.3]])


def _process(n: int, seed: int) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    values = rng.normal(size=(n, 2)) @ MIXING + 0.3 * rng.normal(size=(n, 4))
    return pd.DataFrame(values.round(5), columns=NAMES)


def _stamped(frame: pd.DataFrame, start="2026-03-01", tz=None) -> pd.DataFrame:
    out = frame.copy()
    out.insert(
        0, "timestamp", pd.date_range(start, periods=len(out), freq="5min", tz=tz)
    )
    return out


# -- readers ------------------------------------------------------------------------


def test_semicolon_and_decimal_comma_are_sniffed(tmp_path):
    frame = _stamped(_process(50, 0))
    path = tmp_path / "eu.csv"
    frame.to_csv(path, sep=";", decimal=",", index=False)
    assert ";" in path.read_text().splitlines()[1]
    assert "," in path.read_text().splitlines()[1].split(";")[1]
    table = read_table(path)
    np.testing.assert_array_equal(table.data.to_numpy(), frame[NAMES].to_numpy())
    assert (table.report.sep, table.report.decimal) == (";", ",")
    assert table.time_name == "timestamp"
    # a status word leaves a column as text: its decimal commas are still numbers
    text = path.read_text().splitlines()
    text[5] = ";".join([*text[5].split(";")[:2], "Bad", *text[5].split(";")[3:]])
    path.write_text("\n".join(text) + "\n")
    table = read_table(path, non_numeric="status", nan_policy="score")
    expected = frame[NAMES].to_numpy().copy()
    expected[4, 1] = np.nan
    np.testing.assert_array_equal(table.data.to_numpy(), expected)
    assert table.report.status_words == {"b": {"Bad": 1}}
    assert table.status[4, 1] and table.status.sum() == 1


def test_sniff_decimal_and_override():
    assert sniff_decimal(["1,5;2,5", "3,25;4"], ";") == ","
    assert sniff_decimal(["1.5;2.5"], ";") == "."
    assert sniff_decimal(["1,5,2"], ",") == "."


def test_separator_given_wrong_names_the_fix(tmp_path):
    path = tmp_path / "semi.csv"
    _process(5, 1).to_csv(path, sep=";", index=False)
    with pytest.raises(DataError, match="--sep semicolon"):
        read_table(path, sep=",")


@pytest.mark.parametrize(
    ("text", "fmt"),
    [
        (["2026-12-15 06:30:00", "2026-12-15 06:35:00"], "ISO8601"),
        (["15.12.2026 06:30:00", "15.12.2026 06:35:00"], "%d.%m.%Y %H:%M:%S"),
        (["12/15/2026 06:30:00", "12/15/2026 06:35:00"], "%m/%d/%Y %H:%M:%S"),
        (["15-Dec-26 06:30:00", "15-Dec-26 06:35:00"], "%d-%b-%y %H:%M:%S"),
        (["1.5", "2.5"], None),
    ],
)
def test_time_formats_are_sniffed(text, fmt):
    assert sniff_time_format(pd.Series(text)) == fmt


def test_date_and_time_columns_are_joined(tmp_path):
    path = tmp_path / "dt.csv"
    path.write_text(
        "Date,Time,a,b\n15.12.2026,06:30:00,1,2\n15.12.2026,06:35:00,2,1\n"
        "16.12.2026,00:00:00,3,4\n"
    )
    table = read_table(path)
    assert table.time_name == "Date Time"
    assert table.time.tolist() == [
        pd.Timestamp("2026-12-15 06:30"),
        pd.Timestamp("2026-12-15 06:35"),
        pd.Timestamp("2026-12-16 00:00"),
    ]
    assert list(table.data.columns) == ["a", "b"]


def test_datetime_column_and_timezone_kept(tmp_path):
    frame = _stamped(_process(30, 2), tz="Europe/Berlin").rename(
        columns={"timestamp": "datetime"}
    )
    frame["datetime"] = frame["datetime"].map(lambda t: t.isoformat())
    path = tmp_path / "tz.csv"
    frame.to_csv(path, index=False)
    table = read_table(path)  # pytest turns any warning into an error
    assert table.time_name == "datetime"
    assert str(table.time.dt.tz) == "UTC+01:00"
    assert table.time.iloc[0].isoformat() == "2026-03-01T00:00:00+01:00"
    assert table.report.step == 300.0 and not table.report.gaps


def test_mixed_offsets_of_a_dst_change_are_read_as_utc(tmp_path):
    times = pd.date_range(
        "2026-03-29 00:00", periods=6, freq="30min", tz="Europe/Berlin"
    )
    frame = pd.DataFrame({"time": [t.isoformat() for t in times], "a": range(6)})
    frame["b"] = frame["a"] ** 2
    path = tmp_path / "dst.csv"
    frame.to_csv(path, index=False)
    table = read_table(path)
    assert str(table.time.dt.tz) == "UTC"
    assert table.report.step == 1800.0 and not table.report.duplicated


def test_excel_and_parquet_read_as_csv(tmp_path):
    frame = _stamped(_process(40, 3))
    frame.to_excel(tmp_path / "x.xlsx", index=False)
    frame.to_parquet(tmp_path / "x.parquet", index=False)
    frame.to_csv(tmp_path / "x.csv", index=False)
    reference = read_table(tmp_path / "x.csv")
    for name in ("x.xlsx", "x.parquet"):
        table = read_table(tmp_path / name)
        np.testing.assert_allclose(table.data.to_numpy(), reference.data.to_numpy())
        assert table.time_name == "timestamp"
        assert (table.time == reference.time).all()


def test_long_layout_is_pivoted(tmp_path):
    wide = _stamped(_process(20, 4))
    long = wide.melt(id_vars="timestamp", var_name="tag", value_name="value")
    long = long.sample(frac=1.0, random_state=0)  # historians export in any order
    long["unit"] = long["tag"].map({"a": "bar", "b": "degC", "c": "m3/h", "d": "%"})
    path = tmp_path / "long.csv"
    long.to_csv(path, index=False)
    table = read_table(path)
    assert table.report.layout == "long"
    assert sorted(table.data.columns) == NAMES
    np.testing.assert_allclose(
        table.data[NAMES].to_numpy(), wide[NAMES].to_numpy(), rtol=0, atol=0
    )
    assert (table.time.to_numpy() == wide["timestamp"].to_numpy()).all()
    assert table.report.units == {"a": "bar", "b": "degC", "c": "m3/h", "d": "%"}
    twice = pd.concat([long, long.iloc[[3]]])
    twice.to_csv(path, index=False)
    tag, time = long.iloc[3]["tag"], long.iloc[3]["timestamp"]
    with pytest.raises(DataError, match=rf"tag '{tag}' has two values at time"):
        read_table(path)
    with pytest.raises(DataError) as error:
        read_table(path)
    assert str(time)[:10] in str(error.value)


def test_status_words_counted_and_other_text_refused(tmp_path):
    frame = _process(30, 5).astype(object)
    frame.loc[3, "a"] = "I/O Timeout"
    frame.loc[4, "a"] = "i/o timeout "
    frame.loc[8, "c"] = "Comm Fail"
    path = tmp_path / "words.csv"
    frame.to_csv(path, index=False)
    with pytest.raises(DataError, match=r"'a'.*row 3.*--non-numeric status"):
        read_table(path)
    table = read_table(path, non_numeric="status", nan_policy="score")
    assert table.report.status_words == {
        "a": {"I/O Timeout": 1, "i/o timeout": 1},
        "c": {"Comm Fail": 1},
    }
    assert table.report.missing == {"a": 2, "c": 1}
    frame.loc[9, "b"] = "oops"
    frame.to_csv(path, index=False)
    with pytest.raises(DataError, match=r"'b'.*row 9.*'oops'"):
        read_table(path, non_numeric="status", nan_policy="score")


def test_duplicated_times_and_gaps_are_reported(tmp_path):
    frame = _stamped(_process(100, 6))
    frame = pd.concat([frame.iloc[:40], frame.iloc[[39]], frame.iloc[52:]])
    path = tmp_path / "gappy.csv"
    frame.to_csv(path, index=False)
    report = read_table(path).report
    assert report.duplicated == [40]
    assert report.gaps == [(41, 13 * 300.0)]
    lines = " ".join(report.lines())
    assert "rows 40" in lines and "before row 41" in lines
    assert read_table(path, max_gap=4000.0).report.gaps == []


# -- PCA with missing values: the independent calculation ---------------------------


@pytest.fixture(scope="module")
def pca():
    return PCAMonitor(n_components=2, confidence=0.99).fit(_process(20000, 7))


def _by_hand(model: PCAMonitor, z_obs: np.ndarray, observed: np.ndarray):
    """T², Q and limits of one row from the conditional Gaussian, written out."""
    a = model.n_components_
    R = model.loadings_ @ np.diag(model.eigenvalues_) @ model.loadings_.T
    S_oo = R[np.ix_(observed, observed)]
    # the scores t = P_a' z; their covariance with the observed part, directly
    cross = model.loadings_[:, :a].T @ R[:, observed]  # Cov(t, z_o)
    gain = cross @ np.linalg.inv(S_oo)  # E[t | z_o] = gain z_o
    t_hat = gain @ z_obs
    cov_hat = gain @ cross.T  # Cov(E[t | z_o])
    t2 = float(t_hat @ np.linalg.solve(cov_hat, t_hat))
    residual = z_obs - model.loadings_[observed, :a] @ t_hat
    mapping = np.eye(observed.size) - model.loadings_[observed, :a] @ gain
    residual_cov = mapping @ S_oo @ mapping.T
    return t2, float(residual @ residual), residual_cov


def test_missing_statistics_equal_the_conditional_gaussian(pca):
    rng = np.random.default_rng(8)
    X = _process(50, 9).to_numpy(copy=True)
    X[rng.random(X.shape) < 0.25] = np.nan
    X[0] = [np.nan, 0.1, np.nan, np.nan]  # one variable only: not scored
    t2, q, t2_lim, _, scored = pca.missing_statistics(X)
    assert not scored[0] and np.isnan(t2[0])
    for i in np.flatnonzero(scored):
        observed = np.flatnonzero(~np.isnan(X[i]))
        z = (X[i, observed] - pca.mean_[observed]) / pca.scale_[observed]
        hand_t2, hand_q, _ = _by_hand(pca, z, observed)
        assert t2[i] == pytest.approx(hand_t2, rel=1e-9, abs=1e-12)
        assert q[i] == pytest.approx(hand_q, rel=1e-9, abs=1e-12)
    complete = ~np.isnan(X).any(axis=1)
    full = pca.evaluate(X[complete])
    np.testing.assert_array_equal(t2[complete], full.t2)  # the very same numbers
    np.testing.assert_array_equal(q[complete], full.q)
    assert (t2_lim[complete] == pca.t2_limit_).all()


def test_missing_limits_hold_their_false_alarm_rate():
    """Gaussian rows from the model's own covariance, b and d missing, one
    component: T² is chi-square with 1 degree of freedom (SciPy), and Q's limit
    matches the Monte Carlo 99 % quantile of its conditional distribution."""
    model = PCAMonitor(n_components=1, confidence=0.99).fit(_process(20000, 7))
    rng = np.random.default_rng(10)
    R = model.loadings_ @ np.diag(model.eigenvalues_) @ model.loadings_.T
    Z = rng.multivariate_normal(np.zeros(4), R, size=40000)
    X = Z * model.scale_ + model.mean_
    X[:, [1, 3]] = np.nan
    t2, q, t2_lim, q_lim, scored = model.missing_statistics(X)
    assert scored.all() and np.unique(q_lim).size == 1
    rate = (t2 > stats.chi2.ppf(0.99, 1)).mean()
    assert abs(rate - 0.01) < 4 * np.sqrt(0.01 * 0.99 / Z.shape[0])
    assert (t2 > t2_lim).mean() == pytest.approx(0.01, abs=0.003)
    # Q of one residual direction: its limit is the 99 % point of the scaled
    # chi-square(1) of the conditional residual variance (checked both ways)
    _, _, residual_cov = _by_hand(model, np.zeros(2), np.array([0, 2]))
    variance = np.linalg.eigvalsh(residual_cov).max()
    assert np.quantile(q, 0.99) == pytest.approx(q_lim[0], rel=0.05)
    assert variance * stats.chi2.ppf(0.99, 1) == pytest.approx(q_lim[0], rel=0.05)
    assert (q > q_lim).mean() == pytest.approx(0.01, abs=0.003)
    # two observed variables cannot be scored with two components (no residual)
    assert not pca_two().missing_statistics(X[:5])[4].any()


def pca_two() -> PCAMonitor:
    return PCAMonitor(n_components=2).fit(_process(500, 7))


def test_three_of_four_observed_has_a_residual_and_its_limit(pca):
    rng = np.random.default_rng(11)
    R = pca.loadings_ @ np.diag(pca.eigenvalues_) @ pca.loadings_.T
    Z = rng.multivariate_normal(np.zeros(4), R, size=40000)
    X = Z * pca.scale_ + pca.mean_
    X[:, 2] = np.nan
    t2, q, _, q_lim, scored = pca.missing_statistics(X)
    assert scored.all() and np.unique(q_lim).size == 1
    assert (t2 > stats.chi2.ppf(0.99, 2)).mean() == pytest.approx(0.01, abs=0.003)
    assert np.quantile(q, 0.99) == pytest.approx(q_lim[0], rel=0.05)


def test_missing_evaluate_is_chunk_consistent(pca):
    X = _process(700, 12).to_numpy(copy=True)
    rng = np.random.default_rng(13)
    X[rng.random(X.shape) < 0.1] = np.nan
    whole = pca.evaluate(X, threshold="adaptive", window=50, missing="score")
    state, parts = None, []
    for chunk in np.array_split(X, [1, 50, 333, 334, 600]):
        part = pca.evaluate(
            chunk, threshold="adaptive", window=50, missing="score", state=state
        )
        state = part.state
        parts.append(part)
    for name in ("t2", "q"):
        np.testing.assert_allclose(
            np.concatenate([p.limits[name] for p in parts]), whole.limits[name]
        )
    np.testing.assert_array_equal(np.concatenate([p.alarm for p in parts]), whole.alarm)
    with pytest.raises(DataError, match="NaN"):
        pca.evaluate(X)  # the default still refuses NaN


# -- every row scored, any detector ------------------------------------------------


def test_score_rows_gives_every_row_an_output_row():
    from faultwatch.drift import DriftAwareMonitor

    train, test = _process(1500, 14), _process(300, 15)
    detector = DriftAwareMonitor().fit(train)
    test.loc[[10, 11, 200], "b"] = np.nan
    result = score_rows(detector, test)
    frame = result.to_frame()
    assert len(frame) == 300
    assert frame["alarm"].isna().tolist() == [i in (10, 11, 200) for i in range(300)]
    assert (
        frame.loc[10, "status"].startswith("not scored")
        and "b" in frame.loc[10, "status"]
    )
    assert frame["n_missing"].sum() == 3
    # the complete rows are scored as --nan-policy drop scores them
    dropped = detector.evaluate(test.dropna())
    keep = test.notna().all(axis=1).to_numpy()
    np.testing.assert_array_equal(result.alarm[keep], dropped.alarm)
    for name in dropped.statistics:
        np.testing.assert_allclose(
            result.statistics[name][keep], dropped.statistics[name]
        )


def test_dynamic_models_restart_after_a_gap():
    train, test = _process(800, 16), _process(200, 17)
    detector = DynamicPCAMonitor(lags=2, n_components=2).fit(train)
    result = score_rows(detector, test, breaks=[120])
    first = detector.evaluate(test.iloc[:120])
    second = detector.evaluate(test.iloc[120:])
    for name in first.statistics:
        np.testing.assert_allclose(
            result.statistics[name],
            np.concatenate([first.statistics[name], second.statistics[name]]),
        )
    stamps = np.array([0.0, 60, 120, 3600, 3660, np.nan, 9000])
    assert gap_breaks(stamps, 600.0) == [3, 6]
    assert gap_breaks(stamps, None) == []


# -- data-quality checks ------------------------------------------------------------


def test_frozen_range_status_and_gap_are_flagged_and_named():
    train = _process(1000, 18)
    reference = QualityReference.from_training([train], step=60.0)
    assert reference.max_gap == 300.0 and (reference.longest_run == 1).all()
    test = _process(400, 19).to_numpy(copy=True)
    test[100:250, 1] = test[99, 1]  # 'b' frozen at its last value
    test[300, 2] = reference.high[2] + 10.0  # 'c' far out of range
    status = np.zeros_like(test, dtype=bool)
    status[50:60, 3] = True  # 'd' switched to a status word
    test[50:60, 3] = np.nan
    stamps = np.arange(400) * 60.0
    stamps[350:] += 3600.0  # an hour missing before row 350
    check = check_quality(test, reference, status=status, stamps=stamps)
    limit = int(reference.frozen_limit[1])
    assert np.flatnonzero(check.flags["frozen"][:, 1]).tolist() == list(
        range(99 + limit, 250)
    )
    events = {
        (e["kind"], e["tag"], e["start"], e["end"]) for e in quality_events(check)
    }
    assert events == {
        ("frozen", "b", 99 + limit, 250),
        ("range", "c", 300, 301),
        ("status", "d", 50, 60),
        ("gap", None, 350, 351),
    }
    columns = check.columns()
    assert columns["quality"][120] == "frozen: b"
    assert columns["dq_gap"].sum() == 1 and columns["dq_status"][55] == 1
    # causal: chunks with the carried state give the same flags
    state, flags = None, []
    for rows in np.array_split(np.arange(400), [1, 140, 141, 300]):
        part = check_quality(
            test[rows], reference, status=status[rows], stamps=stamps[rows], state=state
        )
        state = QualityState.from_dict(json.loads(json.dumps(part.state.to_dict())))
        flags.append(part.flags["frozen"])
    np.testing.assert_array_equal(np.vstack(flags), check.flags["frozen"])
    back = QualityReference.from_dict(json.loads(json.dumps(reference.to_dict())))
    np.testing.assert_array_equal(back.frozen_limit, reference.frozen_limit)


# -- the command line: the fit remembered, the historian export -----------------------


def _historian_export(n: int, seed: int, start: str) -> pd.DataFrame:
    """A historian-like export: 12 tags (3 constant), 5-min samples, aware times."""
    rng = np.random.default_rng(seed)
    latent = rng.normal(size=(n, 3))
    weights = np.random.default_rng(99).normal(size=(3, 9))
    values = latent @ weights + 0.3 * rng.normal(size=(n, 9))
    frame = pd.DataFrame(values.round(4), columns=[f"TI{100 + i}.PV" for i in range(9)])
    for i in range(3):
        frame[f"SP{i}"] = 50.0
    times = pd.date_range(start, periods=n, freq="5min", tz="Europe/Berlin")
    frame.insert(0, "timestamp", [t.isoformat() for t in times])
    return frame


def _decimal_comma(frame: pd.DataFrame) -> pd.DataFrame:
    """Numbers written with a decimal comma (pandas does not for text columns)."""
    return frame.map(lambda v: str(v).replace(".", ",") if isinstance(v, float) else v)


def test_historian_export_every_row_out_and_the_fit_remembered(tmp_path, capsys):
    words = ["I/O Timeout", "Bad", "Inp OutRange", "Comm Fail", "Shutdown", "No Data"]
    rng = np.random.default_rng(20)
    train = _historian_export(800, 21, "2026-03-01").astype(object)
    for k in range(30):
        train.iat[int(rng.integers(0, 800)), int(rng.integers(1, 10))] = words[k % 6]
    train["note"] = "x"
    train_path = tmp_path / "train.csv"
    _decimal_comma(train).to_csv(train_path, sep=";", index=False)
    test = _historian_export(600, 22, "2026-04-01").astype(object)
    for k in range(60):
        test.iat[int(rng.integers(0, 600)), int(rng.integers(1, 10))] = words[k % 6]
    test.iloc[200:400, 2] = test.iloc[199, 2]  # TI101.PV frozen
    test.iloc[100, 1:10] = np.nan  # a row with nothing in it
    test = test.drop(index=range(300, 312))  # an hour missing
    test = pd.concat([test.iloc[:50], test.iloc[[49]], test.iloc[50:]])  # duplicated
    test["note"] = "y"
    test_path = tmp_path / "test.csv"
    _decimal_comma(test).to_csv(test_path, sep=";", index=False)
    model = tmp_path / "model.json"
    fit = [
        *("fit", str(train_path), "--method", "pca", "-o", str(model)),
        *("--exclude", "note"),
    ]
    assert main(fit) == 1
    err = capsys.readouterr().err
    assert "status word" in err and "--non-numeric status" in err
    # the empty cells: fit leaves their rows out by default (--nan-policy auto)
    assert main([*fit, "--non-numeric", "status"]) == 0
    assert "row(s) with an empty cell" in capsys.readouterr().err
    assert main([*fit, "--non-numeric", "status", "--nan-policy", "error"]) == 1
    assert "--nan-policy" in capsys.readouterr().err
    assert (
        main(
            [
                *fit,
                "--non-numeric",
                "status",
                "--nan-policy",
                "drop",
                "--drop-constant",
            ]
        )
        == 0
    )
    capsys.readouterr()
    document = json.loads(model.read_text())
    assert document["format_version"] == 2 and document["checksum"].startswith(
        "sha256:"
    )
    reading = document["reading"]
    assert (reading["sep"], reading["decimal"]) == (";", ",")
    assert reading["time_column"] == "timestamp" and reading["time_format"] == "ISO8601"
    assert reading["dropped_constant"] == ["SP0", "SP1", "SP2"]
    assert reading["excluded_columns"] == ["note"]
    assert reading["train_rows"] == 800 and reading["step"] == 300.0
    assert reading["train_first_time"] == "2026-03-01T00:00:00+01:00"
    out = tmp_path / "out.csv"
    assert main(["monitor", str(model), str(test_path), "-o", str(out)]) == 0
    captured = capsys.readouterr()
    assert "ignored: excluded at fit: note; constant at fit: SP0, SP1, SP2" in (
        captured.err
    )
    assert "1 row(s) repeat the time" in captured.err and "1 gap(s)" in captured.err
    results = pd.read_csv(out)
    assert len(results) == len(test)  # every row in gives a row out
    assert (results["timestamp"] == test["timestamp"].to_numpy()).all()
    assert pd.isna(results.loc[101, "alarm"])  # the empty row (after the duplicate)
    assert results.loc[101, "status"].startswith("not scored")
    with_missing = results["n_missing"] > 0
    assert (
        with_missing.sum() > 40
        and results.loc[with_missing, "alarm"].notna().sum() > 40
    )
    frozen = results["quality"].fillna("").str.contains("frozen: TI101.PV")
    assert (
        frozen.any()
        and not results["quality"].fillna("").str.contains(r"frozen: TI10[02]\.").any()
    )
    assert results["dq_gap"].sum() == 1
    assert "data-quality event(s)" in captured.out


def test_tampered_model_is_refused_and_version_1_loads(tmp_path):
    model = PCAMonitor(n_components=2).fit(_process(200, 23))
    path = tmp_path / "m.json"
    save_model(path, model, time_column="time")
    document = json.loads(path.read_text())
    document["monitor"]["mean"][0] += 1e-9
    path.write_text(json.dumps(document))
    with pytest.raises(ModelFileError, match="checksum"):
        load_model(path)
    del document["checksum"], document["reading"]
    document["format_version"] = 1
    path.write_text(json.dumps(document))
    loaded = load_model(path)
    assert loaded.reading == {} and loaded.time_column == "time"


def test_watch_scores_lines_with_missing_values_and_records_quality(tmp_path):
    train = _stamped(_process(1000, 24))
    train_path = tmp_path / "train.csv"
    train.to_csv(train_path, index=False)
    model = tmp_path / "m.json"
    assert main(["fit", str(train_path), "--method", "pca", "-o", str(model)]) == 0
    test = _stamped(_process(300, 25), start="2026-04-01").astype(object)
    test.loc[20, "b"] = None
    test.loc[30:33, "c"] = "Comm Fail"
    test.loc[100:220, "a"] = test.loc[99, "a"]  # frozen
    data = tmp_path / "live.csv"
    test.to_csv(data, index=False)
    db, out = tmp_path / "alarms.sqlite", tmp_path / "out.csv"
    argv = ["watch", str(model), "--input", str(data), "--alarms", str(db)]
    assert main([*argv, "--out", str(out), "--batch-rows", "32"]) == 0
    results = pd.read_csv(out)
    assert len(results) == 300
    assert results.loc[20, "status"] == "missing: b" and results["n_missing"].sum() == 5
    assert results.loc[20:33, "alarm"].notna().all()  # PCA scores them
    batch = PCAMonitor.from_dict(json.loads(model.read_text())["monitor"])
    frame = test[NAMES].apply(pd.to_numeric, errors="coerce")
    expected = batch.evaluate(frame, missing="score")
    np.testing.assert_allclose(results["t2"], expected.t2, rtol=1e-10)
    with sqlite3.connect(db) as con:
        rows = con.execute(
            'SELECT kind, statistic, start, "end", top_variables FROM events '
            "WHERE kind = 'data-quality' ORDER BY start"
        ).fetchall()
    kinds = [
        (kind, statistic, json.loads(top)[0][0]) for kind, statistic, _, _, top in rows
    ]
    assert ("data-quality", "status", "c") in kinds
    assert ("data-quality", "frozen", "a") in kinds
    status = next(r for r in rows if r[1] == "status")
    assert (status[2], status[3]) == (32, 36)  # input lines 32-35 (1-based)


def test_label_columns_of_the_data_are_ignored_and_named(tmp_path, capsys):
    train = _stamped(_process(400, 26)).rename(columns={"timestamp": "datetime"})
    train.to_csv(tmp_path / "train.csv", sep=";", index=False)
    test = _stamped(_process(100, 27)).rename(columns={"timestamp": "datetime"})
    test["anomaly"], test["changepoint"] = 0.0, 0.0
    test.to_csv(tmp_path / "test.csv", sep=";", index=False)
    model, out = tmp_path / "m.json", tmp_path / "out.csv"
    assert (
        main(["fit", str(tmp_path / "train.csv"), "--method", "pca", "-o", str(model)])
        == 0
    )
    capsys.readouterr()
    assert (
        main(["monitor", str(model), str(tmp_path / "test.csv"), "-o", str(out)]) == 0
    )
    assert "ignored: label column(s): anomaly, changepoint" in capsys.readouterr().err
    assert len(pd.read_csv(out)) == 100


def test_monitor_reads_the_time_column_and_format_the_model_remembers(tmp_path, capsys):
    def export(frame):
        out = frame.copy()
        stamps = pd.date_range("2026-12-01", periods=len(out), freq="min")
        out.insert(0, "Zeit", stamps.strftime("%d.%m.%Y %H:%M"))
        return out

    export(_process(300, 28)).to_csv(tmp_path / "train.csv", sep=";", index=False)
    export(_process(50, 29)).to_csv(tmp_path / "test.csv", sep=";", index=False)
    model, out = tmp_path / "m.json", tmp_path / "out.csv"
    fit = ["fit", str(tmp_path / "train.csv"), "--method", "pca", "-o", str(model)]
    assert main([*fit, "--time-column", "Zeit"]) == 0
    assert json.loads(model.read_text())["reading"]["time_format"] == "%d.%m.%Y %H:%M"
    capsys.readouterr()
    assert (
        main(["monitor", str(model), str(tmp_path / "test.csv"), "-o", str(out)]) == 0
    )
    assert "time-column 'Zeit'" in capsys.readouterr().err
    results = pd.read_csv(out)
    assert (
        results.columns[0] == "Zeit"
        and results["Zeit"].iloc[1] == "2026-12-01 00:01:00"
    )
