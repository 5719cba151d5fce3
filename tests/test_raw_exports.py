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
        "Choose --nan-policy drop or ffill to proceed (monitor scores such rows by "
        "default: --nan-policy score)."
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
