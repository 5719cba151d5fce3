"""Raw plant exports as they come (issue 24, item 5).

Historian exports hold dead tags (empty in every row) and tags frozen at one
value; ``fit`` leaves them out with one note, the model remembers them and
``monitor`` says when one comes alive. Error messages name every offending
column; the ``ffill`` message is about forward filling; the ``--commands`` hint
appears only for a column that looks like a commanded input; ``monitor`` reads
another CSV dialect when the sniffer is sure.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from faultwatch import DataError
from faultwatch.cli import main
from faultwatch.io import SilentTags, load_model, read_table, sure_csv_dialect

GOOD = ["P_in", "P_out", "T_well", "Q_gas", "Q_oil"]
DEAD = ["DEAD_1", "DEAD_2", "DEAD_3"]
FROZEN = {"FROZEN_1": 7.5, "FROZEN_2": 0.0}

NOTE = (
    "faultwatch fit: left out 5 tag(s) that carry no information (3 empty in every "
    "row: 'DEAD_1', 'DEAD_2', 'DEAD_3'; 2 frozen at one value: 'FROZEN_1' (at 7.5), "
    "'FROZEN_2' (at 0)); the model remembers them and monitor says if one comes "
    "alive"
)


def _export(n: int, seed: int) -> pd.DataFrame:
    """A raw historian export: 5 live tags, 3 dead, 2 frozen (columns mixed)."""
    rng = np.random.default_rng(seed)
    latent = rng.normal(size=(n, 2))
    mixing = np.random.default_rng(99).normal(size=(2, len(GOOD)))
    live = latent @ mixing + 0.3 * rng.normal(size=(n, len(GOOD)))
    times = pd.date_range("2026-01-01", periods=n, freq="1s")
    frame = pd.DataFrame({"time": times.strftime("%Y-%m-%d %H:%M:%S")})
    for j, name in enumerate(GOOD):
        frame[name] = live[:, j] + 10.0 * j
        if j == 1:
            frame["DEAD_1"] = np.nan
            frame["FROZEN_1"] = FROZEN["FROZEN_1"]
    frame["DEAD_2"] = np.nan
    frame["DEAD_3"] = np.nan
    frame["FROZEN_2"] = FROZEN["FROZEN_2"]
    return frame


@pytest.fixture
def messy(tmp_path):
    """The training export and a fitted model (stdout and stderr of ``fit``)."""
    train = tmp_path / "train.csv"
    _export(300, 0).to_csv(train, index=False)
    return train, tmp_path / "model.json"


def test_fit_leaves_dead_and_frozen_tags_out_with_one_note(messy, capsys):
    train, model = messy
    assert main(["fit", str(train), "-o", str(model)]) == 0
    captured = capsys.readouterr()
    assert captured.err.strip() == NOTE  # one note, nothing else on stderr
    # no column looks like a commanded input: no --commands hint
    assert "--commands" not in captured.out
    saved = load_model(model)
    assert list(saved.monitor.feature_names_in_) == GOOD
    silent = SilentTags.from_reading(saved.reading)
    assert (silent.dead, silent.frozen) == (DEAD, FROZEN)
    document = json.loads(model.read_text())
    assert document["reading"]["dead_columns"] == DEAD
    assert document["reading"]["frozen_columns"] == FROZEN
    assert document["reading"]["dropped_constant"] == [*DEAD, *FROZEN]
    assert document["metadata"]["dropped_constant"] == [*DEAD, *FROZEN]


def test_the_same_model_as_with_the_dead_tags_excluded_by_hand(messy, tmp_path):
    train, model = messy
    assert main(["fit", str(train), "-o", str(model)]) == 0
    by_hand = tmp_path / "by_hand.json"
    exclude = ",".join([*DEAD, *FROZEN])
    assert main(["fit", str(train), "--exclude", exclude, "-o", str(by_hand)]) == 0
    assert load_model(model).monitor.to_dict() == load_model(by_hand).monitor.to_dict()


def test_monitor_reads_a_semicolon_decimal_comma_file_and_says_who_came_alive(
    messy, tmp_path, capsys
):
    train, model = messy
    assert main(["fit", str(train), "-o", str(model)]) == 0
    frame = _export(120, 1)
    frame["DEAD_2"] = np.linspace(1.0, 2.0, len(frame))  # comes alive
    frame["FROZEN_2"] = 0.25  # moves to another value
    comma = tmp_path / "comma.csv"
    frame.to_csv(comma, index=False)
    semicolon = tmp_path / "semicolon.csv"
    frame.to_csv(semicolon, index=False, sep=";", decimal=",")
    capsys.readouterr()
    out = tmp_path / "out.csv"
    assert main(["monitor", str(model), str(semicolon), "-o", str(out)]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0] == (
        f"faultwatch monitor: {semicolon} is separated by ';' with decimal mark ',' "
        "(the training data: ',' and '.'); read as sniffed (--sep and --decimal "
        "choose otherwise)"
    )
    assert err[1] == (
        "faultwatch monitor: 2 tag(s) left out at fit have come alive (not scored; "
        "fit again to use them): 'DEAD_2' (empty at fit, 120 value(s) now), "
        "'FROZEN_2' (frozen at 0 at fit, now 0.25)"
    )
    assert (
        "ignored: constant at fit: FROZEN_1, FROZEN_2; empty at fit: DEAD_1, "
        "DEAD_2, DEAD_3" in err[2]
    )
    reference = tmp_path / "reference.csv"
    assert main(["monitor", str(model), str(comma), "-o", str(reference)]) == 0
    comma_err = capsys.readouterr().err
    assert "read as sniffed" not in comma_err and "come alive" in comma_err
    pd.testing.assert_frame_equal(pd.read_csv(out), pd.read_csv(reference))


def test_no_note_when_the_left_out_tags_stay_silent(messy, tmp_path, capsys):
    train, model = messy
    assert main(["fit", str(train), "-o", str(model)]) == 0
    data = tmp_path / "data.csv"
    _export(120, 2).to_csv(data, index=False)
    capsys.readouterr()
    assert main(["monitor", str(model), str(data), "-o", str(tmp_path / "o.csv")]) == 0
    assert "come alive" not in capsys.readouterr().err


def test_an_ambiguous_dialect_is_refused_as_before(messy, tmp_path, capsys):
    train, model = messy
    assert main(["fit", str(train), "-o", str(model)]) == 0
    data = tmp_path / "mixed.csv"
    lines = _export(20, 3).to_csv(index=False, sep=";", decimal=",").splitlines()
    lines[3] = lines[3].replace(",", ".")  # one row with decimal points
    data.write_text("\n".join(lines) + "\n")
    assert sure_csv_dialect(data) is None
    capsys.readouterr()
    assert main(["monitor", str(model), str(data), "-o", str(tmp_path / "o.csv")]) == 1
    assert "pass --sep semicolon" in capsys.readouterr().err


def test_sure_csv_dialect(tmp_path):
    path = tmp_path / "a.csv"
    path.write_text("time;a;b\n0;1,5;2\n1;1,25;3\n")
    assert sure_csv_dialect(path) == (";", ",")
    path.write_text("time\ta\tb\n0\t1.5\t2\n1\t1.25\t3\n")
    assert sure_csv_dialect(path) == ("\t", ".")
    path.write_text("time,a,b\n0,1.5,2\n")
    assert sure_csv_dialect(path) == (",", ".")
    path.write_text("time;a,b\n0;1,5\n")  # fits neither one way
    assert sure_csv_dialect(path) is None
    assert sure_csv_dialect(tmp_path / "missing.csv") is None


def test_nothing_usable_is_one_clear_error(tmp_path, capsys):
    frame = _export(50, 4)[["time", *DEAD, *FROZEN]]
    path = tmp_path / "dead.csv"
    frame.to_csv(path, index=False)
    assert main(["fit", str(path), "-o", str(tmp_path / "m.json")]) == 1
    assert capsys.readouterr().err.strip() == (
        f"faultwatch: error: {path}: no tag carries information (3 empty in every "
        "row: 'DEAD_1', 'DEAD_2', 'DEAD_3'; 2 frozen at one value: 'FROZEN_1' (at "
        "7.5), 'FROZEN_2' (at 0)); nothing is left to fit. Check the export (tag "
        "names, time range) or the --exclude list."
    )


# -- every message names every offending column ------------------------------------


def _gappy(tmp_path: Path) -> Path:
    """3 empty tags, one with two holes, one with leading empty cells."""
    frame = _export(10, 5)[["time", *GOOD, *DEAD]]
    frame.loc[[2, 6], "P_out"] = np.nan
    frame.loc[[0, 1, 2], "Q_gas"] = np.nan
    path = tmp_path / "gappy.csv"
    frame.to_csv(path, index=False)
    return path


def test_the_missing_value_message_names_every_column(tmp_path):
    path = _gappy(tmp_path)
    with pytest.raises(DataError) as error:
        read_table(path)
    assert str(error.value) == (
        f"{path}: 35 missing value(s) in rows 0-9, in 5 columns: 'Q_gas' (3 cells, "
        "first at row 0), 'DEAD_1' (empty in every row), 'DEAD_2' (empty in every "
        "row), 'DEAD_3' (empty in every row), 'P_out' (2 cells, first at row 2). "
        "Choose --nan-policy auto (fit's default), drop or ffill to proceed "
        "(monitor scores such rows by default: --nan-policy score)."
    )


def test_drop_and_ffill_say_what_left_no_rows(tmp_path):
    path = _gappy(tmp_path)
    with pytest.raises(DataError) as drop:
        read_table(path, nan_policy="drop")
    assert str(drop.value) == (
        f"{path}: --nan-policy drop leaves no rows: each of the 10 rows misses a "
        "value in at least one of 5 column(s): 'P_out' (2 rows, first at row 2), "
        "'Q_gas' (3 rows, first at row 0), 'DEAD_1' (empty in every row), 'DEAD_2' "
        "(empty in every row), 'DEAD_3' (empty in every row). Leave such columns "
        "out with --exclude (fit leaves empty tags out by default), or monitor "
        "with --nan-policy score."
    )
    with pytest.raises(DataError) as ffill:
        read_table(path, nan_policy="ffill")
    assert str(ffill.value) == (
        f"{path}: --nan-policy ffill leaves no rows: 3 column(s) have no value in "
        "any row, so there is nothing to carry forward: 'DEAD_1', 'DEAD_2', "
        "'DEAD_3'. Leave such columns out with --exclude (fit leaves empty tags "
        "out by default), or monitor with --nan-policy score."
    )
    filled = read_table(path, nan_policy="ffill", exclude=DEAD)
    assert filled.unfilled == {"Q_gas": 3} and filled.dropped_rows == 3


def test_fit_ffill_names_the_leading_cells_it_cannot_fill(tmp_path, capsys):
    frame = _export(300, 6)[["time", *GOOD, "DEAD_1"]]
    frame.loc[[0, 1, 2], "Q_gas"] = np.nan
    frame.loc[[0], "P_in"] = np.nan
    frame.loc[[40, 41], "P_out"] = np.nan
    path = tmp_path / "lead.csv"
    frame.to_csv(path, index=False)
    model = tmp_path / "m.json"
    assert main(["fit", str(path), "--nan-policy", "ffill", "-o", str(model)]) == 0
    captured = capsys.readouterr()
    assert (
        f"{path}: dropped the first 3 row(s): leading empty cells cannot be carried "
        "forward (--nan-policy ffill) in 'P_in' (row 0), 'Q_gas' (rows 0-2)"
    ) in captured.out.splitlines()
    assert "1 empty in every row: 'DEAD_1'" in captured.err


def test_non_numeric_text_in_several_columns_is_named_in_one_message(tmp_path):
    frame = _export(10, 7)[["time", *GOOD]].astype({"P_in": object, "T_well": object})
    frame.loc[4, "P_in"] = "Bad"
    frame.loc[[5, 7], "T_well"] = "Scan Off"
    path = tmp_path / "text.csv"
    frame.to_csv(path, index=False)
    with pytest.raises(DataError) as error:
        read_table(path)
    assert str(error.value) == (
        f"{path}: 2 columns hold non-numeric text in rows 0-9: 'P_in' (row 4: "
        "'Bad'), 'T_well' (2 cells, first at row 5: 'Scan Off'). 'Bad' is a "
        "historian status word: pass --non-numeric status to read status words "
        "as missing values."
    )


# -- the --commands hint only for columns that look like commanded inputs ----------


@pytest.mark.parametrize(
    ("names", "hint"),
    [
        (
            ["u_cmd", "setpoint", "speed"],
            "the column(s) u_cmd look like commanded inputs: --commands u_cmd "
            "--exclude setpoint",
        ),
        (
            ["FIC101.PV", "FIC101.SP", "FIC101.OP"],
            "the column(s) FIC101.OP look like commanded inputs: --commands "
            "FIC101.OP --exclude FIC101.SP",
        ),
        (["pid_out", "level"], "the column(s) pid_out look like commanded inputs"),
        (["power_output", "U_L1", "speed_sp", "cmdline_x"], None),
        (GOOD, None),
    ],
)
def test_the_commands_hint_names_only_commanded_looking_columns(
    tmp_path, capsys, names, hint
):
    rng = np.random.default_rng(8)
    latent = rng.normal(size=(300, 2))
    frame = pd.DataFrame(
        latent @ rng.normal(size=(2, len(names))) + rng.normal(size=(300, len(names))),
        columns=names,
    )
    path = tmp_path / "plant.csv"
    frame.to_csv(path, index=False)
    assert main(["fit", str(path), "-o", str(tmp_path / "m.json")]) == 0
    out = capsys.readouterr().out
    if hint is None:
        assert "--commands" not in out
    else:
        assert hint in out and "to get the kalman detector" in out


# -- sporadic empty cells and outages: fit's default --nan-policy auto --------------

LIVE = ["P-TPT", "T-TPT", "P-MON-CKP", "T-JUS-CKP"]
SILENT = ["P-PDG", "P-JUS-CKGL", "T-JUS-CKGL", "QGL"]


def _well_export(
    n: int, seed: int, outage: tuple[int, int], fault_at: int | None = None
) -> pd.DataFrame:
    """A 1 Hz oil-well historian export, 8 tags as they come: 4 live ones driven
    by two slow processes, each with sporadic empty cells (every 211th row from
    its own offset) and a 30-row outage together; 'P-PDG' fails after 30 % of the
    rows (mostly empty), 'P-JUS-CKGL' is frozen at 0, 'T-JUS-CKGL' and 'QGL' are
    empty in every row. With ``fault_at``, 'T-TPT' ramps up by 2 degrees over a
    minute from that row."""
    rng = np.random.default_rng(seed)
    latent = np.zeros((n, 2))
    shocks = rng.normal(scale=0.2, size=(n, 2))
    for t in range(1, n):
        latent[t] = 0.98 * latent[t - 1] + shocks[t]
    mixing = np.array([[1.0, 0.5], [0.6, -0.8], [0.9, 0.2], [-0.3, 1.0]])
    live = latent @ mixing.T + 0.1 * rng.normal(size=(n, 4))
    values = np.array([150.0, 80.0, 40.0, 60.0]) + np.array([2.0, 0.5, 1.0, 0.4]) * live
    if fault_at is not None:
        values[fault_at:, 1] += 2.0 * np.minimum(np.arange(n - fault_at) / 60, 1.0)
    times = pd.date_range("2026-03-01", periods=n, freq="1s")
    frame = pd.DataFrame({"timestamp": times.strftime("%Y-%m-%d %H:%M:%S")})
    frame["P-PDG"] = 1.5 * values[:, 0]
    frame.loc[int(0.3 * n) :, "P-PDG"] = np.nan
    for j, name in enumerate(LIVE):
        frame[name] = values[:, j]
    frame["P-JUS-CKGL"] = 0.0
    frame["T-JUS-CKGL"] = np.nan
    frame["QGL"] = np.nan
    for j, name in enumerate(LIVE):
        frame.loc[np.arange(50 + 37 * j, n, 211), name] = np.nan
    frame.loc[outage[0] : outage[1] - 1, LIVE] = np.nan
    return frame


@pytest.fixture
def well(tmp_path):
    """The training export (30 min, outage at rows 900-929) and a model path."""
    train = tmp_path / "well.csv"
    _well_export(1800, 0, (900, 930)).to_csv(train, index=False)
    return train, tmp_path / "well.json"


def _fit_notes(train: Path) -> list[str]:
    return [
        "faultwatch fit: left out 4 tag(s) that carry little or no information (2 "
        "empty in every row: 'T-JUS-CKGL', 'QGL'; 1 frozen at one value: "
        "'P-JUS-CKGL' (at 0); 1 mostly empty: 'P-PDG' (empty in 70 % of the "
        "rows)); the model remembers them and monitor says if one comes alive",
        "faultwatch fit: left out 64 of 1800 row(s) with an empty cell (empty "
        "cells: 'P-TPT' 39, 'T-TPT' 39, 'P-MON-CKP' 38, 'T-JUS-CKP' 38); the "
        f"longest outage: 30 row(s) ({train} rows 900-929); the rest split there "
        "into 34 run(s), 2 run(s) shorter than 20 rows dropped (6 rows) "
        "(--nan-policy auto)",
    ]


def test_fit_with_no_options_fits_a_raw_well_export_with_two_notes(well, capsys):
    train, model = well
    assert main(["fit", str(train), "-o", str(model)]) == 0
    captured = capsys.readouterr()
    err = captured.err.splitlines()
    assert err[:2] == _fit_notes(train)
    assert all(line.startswith("data quality:") for line in err[2:])
    assert "fitted drift on 34 run(s), 1730 samples" in captured.out
    saved = load_model(model)
    assert list(saved.monitor.feature_names_in_) == LIVE
    silent = SilentTags.from_reading(saved.reading)
    assert silent.dead == ["T-JUS-CKGL", "QGL"]
    assert silent.frozen == {"P-JUS-CKGL": 0.0}
    assert silent.sparse == {"P-PDG": 0.7}
    reading = saved.reading
    assert reading["dropped_constant"] == ["T-JUS-CKGL", "QGL", "P-JUS-CKGL"]
    assert reading["excluded_columns"] == ["P-PDG"]  # left out, not constant
    assert reading["incomplete_rows"] == {
        "rows": 1800,
        "left_out": 64,
        "empty_cells": {"P-TPT": 39, "T-TPT": 39, "P-MON-CKP": 38, "T-JUS-CKP": 38},
        "longest_outage": {"rows": 30, "source": str(train), "first_row": 900},
        "runs": 34,
        "split": True,
        "min_run_rows": 20,
        "short_runs_dropped": 2,
        "short_rows_dropped": 6,
    }
    assert saved.metadata["dropped_nan_rows"] == 64


def test_the_drift_detector_is_fitted_on_runs_split_at_the_outage(well):
    from faultwatch.drift import DriftAwareMonitor
    from faultwatch.io import complete_runs

    train, model = well
    assert main(["fit", str(train), "-o", str(model)]) == 0
    data = read_table(train, nan_policy="score", exclude=SILENT).data
    incomplete = data.isna().any(axis=1).to_numpy()
    complete = complete_runs([data], min_rows=20)
    assert len(complete.runs) == 34
    # no run, so no lag or moving window, holds a left-out row or spans the outage
    for _, start, stop in complete.bounds:
        assert not incomplete[start:stop].any()
        assert stop <= 900 or start >= 930
    # a run ends at the empty cell of row 894 (rows 895-899 are too short to be
    # one); after the outage, row 930 is alone (931 has an empty cell): the next
    # run starts at row 932
    assert 894 in [stop for _, _, stop in complete.bounds]
    assert 932 in [start for _, start, _ in complete.bounds]
    fitted = load_model(model).monitor
    assert fitted.to_dict() == DriftAwareMonitor().fit(complete.runs).to_dict()
    joined = DriftAwareMonitor().fit(data[~incomplete].reset_index(drop=True))
    assert fitted.to_dict() != joined.to_dict()  # as --nan-policy drop would


def test_monitor_with_no_options_detects_the_fault_and_says_what_is_missing(
    well, tmp_path, capsys
):
    train, model = well
    assert main(["fit", str(train), "-o", str(model)]) == 0
    data = tmp_path / "later.csv"
    _well_export(1500, 1, (300, 330), fault_at=900).to_csv(data, index=False)
    out = tmp_path / "out.csv"
    capsys.readouterr()
    assert main(["monitor", str(model), str(data), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert (
        "ignored: excluded at fit: P-PDG; constant at fit: P-JUS-CKGL; empty at "
        "fit: T-JUS-CKGL, QGL" in err
    )
    assert "come alive" not in err
    assert "data quality:   P-TPT: 37 missing" in err.splitlines()
    results = pd.read_csv(out)
    assert len(results) == 1500
    scored = results["alarm"].notna()
    assert results.loc[:899, "alarm"][scored].mean() <= 0.02  # few false alarms
    assert results.loc[960:, "alarm"][scored].mean() >= 0.9  # the ramp is caught
    assert results.loc[900:960, "alarm"].max() == 1
    outage = results.loc[300:329]
    assert (outage["n_missing"] == 4).all() and outage["alarm"].isna().all()
    assert (
        outage["status"]
        .str.endswith("(missing: P-TPT, T-TPT, P-MON-CKP, T-JUS-CKP)")
        .all()
    )
    assert results.loc[50, "n_missing"] == 1
    assert results.loc[50, "status"].endswith("(missing: P-TPT)")


def test_explicit_nan_policy_error_still_refuses_naming_every_column(well, capsys):
    train, model = well
    fit = ["fit", str(train), "--nan-policy", "error", "-o", str(model)]
    assert main(fit) == 1
    assert capsys.readouterr().err.strip() == (
        f"faultwatch: error: {train}: 1414 missing value(s) in rows 0-1799, in 5 "
        "columns: 'P-TPT' (39 cells, first at row 50), 'T-TPT' (39 cells, first at "
        "row 87), 'P-MON-CKP' (38 cells, first at row 124), 'T-JUS-CKP' (38 cells, "
        "first at row 161), 'P-PDG' (1260 cells, first at row 540). Choose "
        "--nan-policy auto (fit's default), drop or ffill to proceed (monitor "
        "scores such rows by default: --nan-policy score)."
    )


def test_pca_leaves_the_incomplete_rows_out_without_splitting(well, capsys):
    from faultwatch.monitor import PCAMonitor

    train, model = well
    assert main(["fit", str(train), "--method", "pca", "-o", str(model)]) == 0
    assert capsys.readouterr().err.splitlines()[1] == (
        "faultwatch fit: left out 64 of 1800 row(s) with an empty cell (empty "
        "cells: 'P-TPT' 39, 'T-TPT' 39, 'P-MON-CKP' 38, 'T-JUS-CKP' 38); the "
        f"longest outage: 30 row(s) ({train} rows 900-929); 1736 complete row(s) "
        "fitted, each row on its own (--nan-policy auto)"
    )
    data = read_table(train, nan_policy="drop", exclude=SILENT).data
    assert load_model(model).monitor.to_dict() == PCAMonitor().fit(data).to_dict()


def test_too_little_complete_data_is_one_clear_error(tmp_path, capsys):
    frame = _well_export(600, 3, (0, 0))
    frame.loc[np.arange(0, 600, 9), "P-TPT"] = np.nan
    frame.loc[np.arange(4, 600, 9), "T-TPT"] = np.nan
    path = tmp_path / "holey.csv"
    frame.to_csv(path, index=False)
    assert main(["fit", str(path), "-o", str(tmp_path / "m.json")]) == 1
    assert capsys.readouterr().err.splitlines()[-1] == (
        f"faultwatch: error: {path}: too little complete data to fit: 144 of 600 "
        "row(s) have an empty cell (the most in 'T-TPT' 70, 'P-TPT' 69, "
        "'P-MON-CKP' 3, 'T-JUS-CKP' 3), and 139 stretch(es) of complete rows "
        "between them are shorter than 20 rows; 0 row(s) remain. Leave the tags "
        "with the most empty cells out with --exclude, or choose --nan-policy "
        "ffill."
    )


def test_a_complete_export_fits_as_before(messy, tmp_path):
    train, model = messy
    assert main(["fit", str(train), "-o", str(model)]) == 0
    before = tmp_path / "error.json"
    assert main(["fit", str(train), "--nan-policy", "error", "-o", str(before)]) == 0
    assert load_model(model).monitor.to_dict() == load_model(before).monitor.to_dict()
    assert "incomplete_rows" not in load_model(model).reading


def test_mostly_empty_is_more_than_half_the_rows():
    from faultwatch.io import find_silent_tags

    frame = pd.DataFrame({"a": np.arange(10.0), "b": np.arange(10.0)})
    frame.loc[:4, "a"] = np.nan  # half empty: kept
    frame.loc[:5, "b"] = np.nan  # 60 % empty: left out
    assert find_silent_tags([frame]).sparse == {}  # only with mostly_empty
    silent = find_silent_tags([frame], mostly_empty=0.5)
    assert silent.sparse == {"b": 0.6} and silent.names == ["b"]
    assert silent.revived({"b": (4, 6.0, 9.0)}, rows=10) == []
    assert silent.revived({"b": (9, 1.0, 9.0)}) == []  # rows unknown: not judged
    assert silent.revived({"b": (9, 1.0, 9.0)}, rows=10) == [
        "'b' (empty in 60 % of the rows at fit, in 10 % now)"
    ]


def test_out_of_core_drops_the_incomplete_rows_by_default(tmp_path):
    frame = _export(300, 9)[["time", *GOOD]]
    frame.loc[[10, 200], "P_out"] = np.nan
    path = tmp_path / "plain.csv"
    frame.to_csv(path, index=False)
    model = tmp_path / "m.json"
    assert (
        main(["fit", str(path), "--method", "pca", "--out-of-core", "-o", str(model)])
        == 0
    )
    assert load_model(model).monitor.n_samples_ == 298


def test_denoised_pca_is_split_too_and_offline_wavelets_need_long_runs(well, capsys):
    train, model = well
    assert (
        main(["fit", str(train), "--method", "pca", "--denoise", "-o", str(model)]) == 0
    )
    assert "the rest split there into 34 run(s)" in capsys.readouterr().err
    fit = ["fit", str(train), "--denoise", "offline", "-o", str(model)]
    assert main(fit) == 1
    assert (
        "36 stretch(es) of complete rows between them are shorter than 112 rows; "
        "0 row(s) remain" in capsys.readouterr().err
    )


def test_a_3w_class_column_is_a_label(tmp_path, capsys):
    frame = _well_export(600, 4, (300, 330))
    frame["class"] = 0
    path = tmp_path / "labelled.csv"
    frame.to_csv(path, index=False)
    model = tmp_path / "m.json"
    assert main(["fit", str(path), "-o", str(model)]) == 0
    assert "left out label column(s) class" in capsys.readouterr().out
    assert list(load_model(model).monitor.feature_names_in_) == LIVE


def test_monitor_says_when_a_mostly_empty_tag_fills_up_again(well, tmp_path, capsys):
    train, model = well
    assert main(["fit", str(train), "-o", str(model)]) == 0
    later = _well_export(600, 2, (100, 130))
    later["P-PDG"] = 1.5 * later["P-TPT"].fillna(150.0)  # the gauge is back
    data = tmp_path / "later.csv"
    later.to_csv(data, index=False)
    capsys.readouterr()
    assert main(["monitor", str(model), str(data), "-o", str(tmp_path / "o.csv")]) == 0
    alive = [line for line in capsys.readouterr().err.splitlines() if "alive" in line]
    assert len(alive) == 1 and "'P-PDG'" in alive[0]
    assert "T-JUS-CKGL" not in alive[0]  # still empty
