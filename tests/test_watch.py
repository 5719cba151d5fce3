"""``faultwatch watch``: events and results in SQLite/CSV, bad rows, clean stop,
and resuming after ``kill -9`` without losing, duplicating or re-scoring anything."""

from __future__ import annotations

import json
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from faultwatch import PCAMonitor
from faultwatch.cli import main as cli_main
from faultwatch.io import save_model
from faultwatch.streaming import OnlineMonitor


def watch_main(argv: list[str]) -> int:
    """``faultwatch watch ARGV`` in this process."""
    return cli_main(["watch", *argv])


N_VARS = 6
NAMES = [f"v{i}" for i in range(N_VARS)]


def _data(n: int, seed: int, faults=()) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    latent = rng.normal(size=(n, 2))
    mixing = np.random.default_rng(99).normal(size=(2, N_VARS))
    X = latent @ mixing + 0.3 * rng.normal(size=(n, N_VARS))
    for start, end, var in faults:
        X[start:end, var] += 4.0
    frame = pd.DataFrame(X, columns=NAMES)
    frame.insert(0, "time", np.round(np.arange(n) * 0.5, 3))
    return frame


@pytest.fixture
def model_file(tmp_path):
    train = _data(800, seed=1).drop(columns="time")
    model = PCAMonitor(n_components=2, threshold="combined", window=25).fit(train)
    path = tmp_path / "model.json"
    save_model(path, model, time_column="time")
    return path, model


def _csv_lines(frame: pd.DataFrame) -> list[str]:
    return frame.to_csv(index=False).splitlines(keepends=True)


def _events(db: Path) -> list[tuple]:
    with sqlite3.connect(db) as con:
        return con.execute(
            'SELECT start, "end", start_time, end_time, statistic, peak, peak_row, '
            "n_rows, top_variables FROM events ORDER BY start"
        ).fetchall()


def _state(db: Path) -> dict | None:
    with sqlite3.connect(db) as con:
        row = con.execute(
            "SELECT rows_scored, lines_consumed, out_offset, monitor_state "
            "FROM watch_state"
        ).fetchone()
    if row is None:
        return None
    return {"rows": row[0], "lines": row[1], "out": row[2], "state": json.loads(row[3])}


def _cmd(model: Path, data: Path, db: Path, out: Path, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "faultwatch.cli",
        "watch",
        str(model),
        "--input",
        str(data),
        "--alarms",
        str(db),
        "--out",
        str(out),
        "--batch-rows",
        "50",
        "--checkpoint-every",
        "300",
        "--checkpoint-seconds",
        "3600",
        "--poll",
        "0.02",
        "--threshold",
        "fixed",
        "--statistic",
        "q",
        "--on-delay",
        "2",
        "--off-delay",
        "2",
        *extra,
    ]


def _wait(predicate, timeout=60.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.02)
    raise AssertionError("timed out waiting for the watcher")


def _n_out_rows(path: Path) -> int:
    if not path.exists():
        return 0
    text = path.read_text()
    return max(text.count("\n") - 1, 0)


def test_watch_matches_batch_monitor(tmp_path, model_file):
    model_path, model = model_file
    frame = _data(1000, seed=2, faults=[(200, 260, 3), (700, 1000, 1)])
    data = tmp_path / "data.csv"
    frame.to_csv(data, index=False)
    db, out = tmp_path / "alarms.sqlite", tmp_path / "out.csv"
    assert (
        watch_main(
            [
                str(model_path),
                "--input",
                str(data),
                "--alarms",
                str(db),
                "--out",
                str(out),
                "--batch-rows",
                "64",
            ]
        )
        == 0
    )
    batch = model.evaluate(frame[NAMES])
    results = pd.read_csv(out)
    assert list(results.columns) == [
        "time",
        "t2",
        "t2_limit",
        "q",
        "q_limit",
        "alarm_t2",
        "alarm_q",
        "alarm",
        "n_missing",
        "status",
    ]
    np.testing.assert_allclose(results["t2"], batch.t2, rtol=1e-12)
    np.testing.assert_allclose(results["q_limit"], batch.q_limit, rtol=1e-12)
    np.testing.assert_array_equal(results["alarm"], batch.alarm.astype(int))
    # closed events in the table; the last one runs to the end and stays open
    from faultwatch.alarms import alarm_runs

    starts, ends = alarm_runs(batch.alarm)
    events = _events(db)
    assert [(e[0], e[1]) for e in events] == [
        (s, e) for s, e in zip(starts, ends, strict=True) if e < 1000
    ]
    state = _state(db)
    assert state["rows"] == 1000
    open_event = state["state"]["open_event"]
    if ends[-1] == 1000:
        assert open_event["start"] == int(starts[-1])
    else:
        assert open_event is None
    # the fault on v3 at rows 200-260 is blamed on v3
    fault_event = next(e for e in events if 200 <= e[0] < 260)
    assert json.loads(fault_event[8])[0][0] == "v3"


def test_bad_rows_are_logged_and_stored(tmp_path, model_file, capsys):
    model_path, _ = model_file
    lines = _csv_lines(_data(60, seed=3))
    lines[5] = "2.0,1,2,3\n"  # wrong field count
    lines[9] = lines[9].replace(lines[9].split(",")[2], "I/O Timeout", 1)
    lines[12] = "0.1," + lines[12].split(",", 1)[1]  # time goes backwards
    lines[15] = lines[15].replace(lines[15].split(",")[4], "nan", 1)
    data = tmp_path / "bad.csv"
    data.write_text("".join(lines))
    db = tmp_path / "alarms.sqlite"
    strict = ["--nan-policy", "error"]  # missing values as bad rows
    assert (
        watch_main(
            [str(model_path), "--input", str(data), "--alarms", str(db), *strict]
        )
        == 0
    )
    err = capsys.readouterr().err
    assert "line 6" in err and "fields" in err
    with sqlite3.connect(db) as con:
        bad = con.execute("SELECT line, reason FROM bad_rows ORDER BY line").fetchall()
    assert [b[0] for b in bad] == [6, 10, 13, 16]
    assert "non-numeric" in bad[1][1] and "backwards" in bad[2][1]
    assert "missing" in bad[3][1]
    assert _state(db)["rows"] == 60 - 4


def test_stdin_and_restart_without_rescoring(tmp_path, model_file):
    model_path, model = model_file
    frame = _data(400, seed=4, faults=[(100, 150, 2)])
    text = frame.to_csv(index=False)
    db, out = tmp_path / "alarms.sqlite", tmp_path / "out.csv"
    cmd = [
        sys.executable,
        "-m",
        "faultwatch.cli",
        "watch",
        str(model_path),
        "--input",
        "-",
        "--alarms",
        str(db),
        "--out",
        str(out),
    ]
    first = "".join(text.splitlines(keepends=True)[:201])
    subprocess.run(cmd, input=first, text=True, check=True, capture_output=True)
    assert _state(db)["rows"] == 200
    # the same stream again, now complete: the first 200 rows are skipped
    run = subprocess.run(cmd, input=text, text=True, check=True, capture_output=True)
    assert "resuming after 200" in run.stderr
    results = pd.read_csv(out)
    np.testing.assert_allclose(results["q"], model.evaluate(frame[NAMES]).q, rtol=1e-12)


def test_kill9_then_resume_equals_uninterrupted_run(tmp_path, model_file):
    model_path, _ = model_file
    # events: one closed before the first commit (row 300), one open at that
    # commit and closed before the kill, one open at the final SIGTERM
    frame = _data(1200, seed=5, faults=[(100, 140, 3), (280, 340, 1), (1150, 1200, 4)])
    lines = _csv_lines(frame)
    full = tmp_path / "full.csv"
    full.write_text("".join(lines))
    ref_db, ref_out = tmp_path / "ref.sqlite", tmp_path / "ref.csv"
    subprocess.run(
        _cmd(model_path, full, ref_db, ref_out), check=True, capture_output=True
    )

    grow = tmp_path / "grow.csv"
    db, out = tmp_path / "alarms.sqlite", tmp_path / "out.csv"
    grow.write_text("".join(lines[: 1 + 450]))
    proc = subprocess.Popen(
        _cmd(model_path, grow, db, out, "--follow"), stderr=subprocess.PIPE
    )
    try:
        _wait(lambda: _n_out_rows(out) == 450)
        # a partial line: the watcher must wait for its end
        with open(grow, "a") as handle:
            handle.write(lines[451][:10])
            handle.flush()
            time.sleep(0.2)
            handle.write(lines[451][10:] + "".join(lines[452 : 1 + 500]))
        _wait(lambda: _n_out_rows(out) == 500)
        state = _state(db)
        assert state["rows"] == 300  # rows 300..499 scored but not yet committed
        assert state["state"]["open_event"] is not None
        assert _events(db) == _events(ref_db)[:1]
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL

    # restart with the same arguments; feed the rest while it follows
    proc = subprocess.Popen(
        _cmd(model_path, grow, db, out, "--follow"), stderr=subprocess.PIPE, text=True
    )
    try:
        with open(grow, "a") as handle:
            handle.write("".join(lines[1 + 500 :]))
        _wait(lambda: _n_out_rows(out) == 1200 and _state(db)["rows"] >= 900)
        time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "resuming after 300" in err
    assert "event is open" in err

    assert _events(db) == _events(ref_db)
    assert [(e[0], e[1]) for e in _events(db)] == [(102, 142), (282, 342)]
    assert out.read_text() == ref_out.read_text()
    final, reference = _state(db), _state(ref_db)
    assert final["rows"] == reference["rows"] == 1200
    assert final["state"]["open_event"] == reference["state"]["open_event"]
    assert final["state"]["open_event"]["start"] == 1152


def test_checkpoint_json_restores_an_online_monitor(tmp_path, model_file):
    model_path, model = model_file
    frame = _data(300, seed=6)
    data = tmp_path / "data.csv"
    frame.to_csv(data, index=False)
    db, checkpoint = tmp_path / "a.sqlite", tmp_path / "state.json"
    assert (
        watch_main(
            [
                str(model_path),
                "--input",
                str(data),
                "--alarms",
                str(db),
                "--checkpoint",
                str(checkpoint),
            ]
        )
        == 0
    )
    saved = json.loads(checkpoint.read_text())
    assert saved["rows_scored"] == 300
    online = OnlineMonitor.restore(model, saved["monitor"])
    more = _data(50, seed=7)[NAMES]
    whole = model.evaluate(pd.concat([frame[NAMES], more]))
    np.testing.assert_allclose(
        online.update(more).t2_limit, whole.t2_limit[300:], rtol=1e-12
    )


def test_watch_errors_are_one_line(tmp_path, model_file, capsys):
    model_path, _ = model_file
    data = tmp_path / "other.csv"
    data.write_text("time,a,b\n0,1,2\n")
    code = watch_main(
        [str(model_path), "--input", str(data), "--alarms", str(tmp_path / "x.sqlite")]
    )
    assert code == 1
    assert "missing from the header" in capsys.readouterr().err


def test_the_cli_registers_the_command():
    import faultwatch.cli as cli
    from faultwatch.cli.watch import run_watch

    args = cli.build_parser().parse_args(
        ["watch", "m.json", "--input", "-", "--alarms", "a.sqlite", "--follow"]
    )
    assert args.follow and args.handler is run_watch


def test_sigint_stops_cleanly(tmp_path, model_file):
    model_path, _ = model_file
    data = tmp_path / "data.csv"
    data.write_text("".join(_csv_lines(_data(100, seed=8))))
    db, out = tmp_path / "a.sqlite", tmp_path / "out.csv"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "faultwatch.cli",
            "watch",
            str(model_path),
            "--input",
            str(data),
            "--alarms",
            str(db),
            "--out",
            str(out),
            "--follow",
            "--poll",
            "0.02",
            "--checkpoint-seconds",
            "3600",
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        _wait(lambda: _n_out_rows(out) == 100)
        assert _state(db)["rows"] == 0  # not committed yet
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert _state(db)["rows"] == 100  # flushed and committed on the way out


#: The alarms file as watch wrote it before its layout had a version (0):
#: ``events`` without ``kind`` and ``asset``, no data-quality or fleet tables.
_LAYOUT_0 = """
CREATE TABLE events (id INTEGER PRIMARY KEY, start INTEGER NOT NULL,
    "end" INTEGER NOT NULL, start_time TEXT, end_time TEXT, statistic TEXT NOT NULL,
    peak REAL, peak_row INTEGER, n_rows INTEGER NOT NULL, blame TEXT,
    top_variables TEXT);
CREATE TABLE bad_rows (id INTEGER PRIMARY KEY, line INTEGER NOT NULL,
    reason TEXT NOT NULL, text TEXT NOT NULL);
CREATE TABLE watch_state (id INTEGER PRIMARY KEY CHECK (id = 1),
    rows_scored INTEGER NOT NULL, lines_consumed INTEGER NOT NULL,
    input_offset INTEGER NOT NULL, out_offset INTEGER NOT NULL, last_time REAL,
    monitor_state TEXT NOT NULL, updated_at TEXT NOT NULL);
INSERT INTO events (start, "end", statistic, peak, n_rows, top_variables)
    VALUES (3, 9, 'q', 2.5, 6, '[["v1", 0.9]]');
"""


def test_an_alarms_file_of_an_earlier_layout_still_opens(tmp_path, model_file):
    from faultwatch import alarmfile
    from faultwatch.live.store import AlarmStore

    model_path, _ = model_file
    db = tmp_path / "old.sqlite"
    with sqlite3.connect(db) as con:
        con.executescript(_LAYOUT_0)
    # the dashboard reads it as it is (read-only: no migration)
    (old,) = AlarmStore(db).events()
    assert (old["kind"], old["asset"], old["blame"]) == ("fault", None, [["v1", 0.9]])
    data = tmp_path / "data.csv"
    _data(400, seed=2, faults=[(200, 260, 3)]).to_csv(data, index=False)
    argv = [str(model_path), "--input", str(data), "--alarms", str(db)]
    assert watch_main([*argv, "--threshold", "fixed", "--statistic", "q"]) == 0
    with sqlite3.connect(db) as con:
        assert con.execute("PRAGMA user_version").fetchone()[0] == (
            alarmfile.SCHEMA_VERSION
        )
        rows = con.execute(
            "SELECT start, kind, asset FROM events ORDER BY id"
        ).fetchall()
    assert rows[0] == (3, "fault", None) and len(rows) > 1
    assert _state(db)["rows"] == 400
    # a file from a newer faultwatch is refused, in one line
    with sqlite3.connect(db) as con:
        con.execute(f"PRAGMA user_version = {alarmfile.SCHEMA_VERSION + 1}")
    assert watch_main([*argv, "--reset"]) == 1


def test_the_watcher_is_built_from_keywords(tmp_path, model_file):
    from faultwatch.watch import Watcher

    model_path, _ = model_file
    data = tmp_path / "data.csv"
    _data(500, seed=3, faults=[(300, 380, 2)]).to_csv(data, index=False)
    assert (
        watch_main(
            [
                str(model_path),
                "--input",
                str(data),
                "--alarms",
                str(tmp_path / "a.sqlite"),
            ]
        )
        == 0
    )
    logs: list[str] = []
    watcher = Watcher(model_path, str(data), tmp_path / "b.sqlite", log=logs.append)
    assert watcher.run() == 0
    assert _events(tmp_path / "b.sqlite") == _events(tmp_path / "a.sqlite")
    assert _events(tmp_path / "b.sqlite")
    assert any("end of input after 500 scored row(s)" in line for line in logs)


def test_a_checkpoint_is_written_whole_or_not_at_all(tmp_path):
    from faultwatch import alarmfile

    db = alarmfile.connect(tmp_path / "a.sqlite")
    good = {"start": 1, "end": 4, "start_time": None, "end_time": None}
    good |= {"statistic": "q", "peak": 2.0, "n_rows": 3, "top": [["v1", 0.5]]}
    checkpoint = alarmfile.Checkpoint(
        rows_scored=10,
        lines_consumed=11,
        input_offset=120,
        out_offset=0,
        last_time=4.5,
        monitor_state="{}",
        events=[alarmfile.event_row(good)],
        bad_rows=[(7, "2 fields, expected 6", "1,2")],
    )
    alarmfile.write_checkpoint(db, checkpoint)
    broken = alarmfile.event_row({**good, "statistic": None})  # NOT NULL
    checkpoint.events, checkpoint.rows_scored = [broken], 20
    with pytest.raises(sqlite3.IntegrityError):
        alarmfile.write_checkpoint(db, checkpoint)
    assert alarmfile.load_checkpoint(db)["rows_scored"] == 10
    assert db.execute("SELECT COUNT(*) FROM bad_rows").fetchone()[0] == 1
    assert [tuple(r) for r in db.execute("SELECT kind, top_variables FROM events")] == [
        ("fault", '[["v1", 0.5]]')
    ]
    db.close()


def test_the_scoring_state_survives_json(model_file):
    """``ScoringState.to_dict``/``from_dict``: chunks scored with the state
    carried through JSON give the rows of one call."""
    from faultwatch.scoring import ScoringState, score_table

    _, model = model_file
    frame = _data(400, seed=4, faults=[(250, 330, 1)])
    data, time_ = frame[NAMES], frame["time"]
    whole = score_table(model, data, time=time_, max_gap=5.0).frame
    first = score_table(model, data.iloc[:170], time=time_.iloc[:170], max_gap=5.0)
    document = json.loads(json.dumps(first.state.to_dict()))
    state = ScoringState.from_dict(document, model=model)
    assert state.rows == 170 and state.last_time == float(time_.iloc[169])
    second = score_table(
        model, data.iloc[170:], time=time_.iloc[170:], max_gap=5.0, state=state
    )
    chunked = pd.concat([first.frame, second.frame], ignore_index=True)
    pd.testing.assert_frame_equal(chunked, whole)
    empty = ScoringState.from_dict(ScoringState().to_dict(), model=model)
    assert empty == ScoringState()


def test_a_tag_left_out_at_fit_that_comes_alive_is_said_once(tmp_path):
    """A tag that fit left out as frozen is named in one log line when it moves."""
    from faultwatch.watch import Watcher

    train = _data(600, seed=1)
    train["stuck"] = 5.0
    train.to_csv(tmp_path / "train.csv", index=False)
    model = tmp_path / "model.json"
    assert cli_main(["fit", str(tmp_path / "train.csv"), "-o", str(model)]) == 0
    data = _data(300, seed=2)
    data["stuck"] = 5.0
    data.loc[120:, "stuck"] = 7.5
    data.to_csv(tmp_path / "data.csv", index=False)
    logs: list[str] = []
    watcher = Watcher(
        model,
        str(tmp_path / "data.csv"),
        tmp_path / "a.sqlite",
        batch_rows=50,
        log=logs.append,
    )
    assert watcher.run() == 0
    alive = [line for line in logs if "come alive" in line]
    assert len(alive) == 1 and "'stuck'" in alive[0] and "frozen at 5" in alive[0]
    # still frozen: nothing said
    data["stuck"] = 5.0
    data.to_csv(tmp_path / "quiet.csv", index=False)
    logs.clear()
    Watcher(
        model, str(tmp_path / "quiet.csv"), tmp_path / "b.sqlite", log=logs.append
    ).run()
    assert not [line for line in logs if "come alive" in line]


@pytest.fixture(scope="module")
def motor(tmp_path_factory):
    """``faultwatch simulate motor`` data: PCA, drift and Kalman models fitted on
    a fault-free run, and a test run with a sensor fault, a missing cell (row
    300), a status word (row 500) and a 1 s gap in time before row 1000."""
    root = tmp_path_factory.mktemp("motor")
    train, test = root / "train.csv", root / "test.csv"
    steady = ["--setpoint", "1112", "--initial", "steady"]
    simulate = ["simulate", "motor", *steady, "-o"]
    assert cli_main([*simulate, str(train), "--duration", "20", "--seed", "1"]) == 0
    fault = ["--fault", "sensor-bias:speed@6+2=50"]
    assert (
        cli_main([*simulate, str(test), "--duration", "10", "--seed", "5", *fault]) == 0
    )
    frame = pd.read_csv(test, dtype=str)
    frame.to_csv(root / "clean.csv", index=False)  # as simulated
    frame.loc[300, "speed"] = ""
    frame.loc[500, "current"] = "Bad"
    time_ = frame["time"].astype(float)
    time_[1000:] += 1.0
    frame["time"] = [repr(round(v, 6)) for v in time_]
    frame.to_csv(test, index=False)
    models = {}
    for name, how in (
        ("pca", ["--method", "pca"]),
        ("drift", ["--method", "drift"]),
        ("kalman", ["--commands", "u_cmd"]),
        ("denoised", ["--method", "pca", "--denoise", "causal"]),
    ):
        models[name] = root / f"{name}.json"
        argv = ["fit", str(train), *how, "--exclude", "setpoint"]
        assert cli_main([*argv, "-o", str(models[name])]) == 0
    return models, test


def _watch_out(model: Path, data: Path, root: Path, *extra: str) -> Path:
    db, out = root / "alarms.sqlite", root / "watch.csv"
    argv = [str(model), "--input", str(data), "--alarms", str(db), "--out", str(out)]
    assert watch_main([*argv, *extra]) == 0
    return out


@pytest.mark.parametrize("kind", ["pca", "drift", "kalman"])
def test_watch_writes_the_rows_of_monitor(motor, kind, tmp_path):
    """The same file through ``watch --out`` and ``monitor -o``: the same rows,
    exactly (alarm, statistics and limits, ``n_missing``, ``status``, ``dq_*``,
    ``quality``), the missing cell, the status word and the detector's restart
    after the gap included, whatever the batches."""
    models, data = motor
    monitored = tmp_path / "monitor.csv"
    assert (
        cli_main(["monitor", str(models[kind]), str(data), "-o", str(monitored)]) == 0
    )
    expected = pd.read_csv(monitored, keep_default_na=False)
    out = _watch_out(models[kind], data, tmp_path, "--batch-rows", "97")
    watched = pd.read_csv(out, keep_default_na=False)
    assert {"n_missing", "status", "dq_gap", "quality"} <= set(watched.columns)
    common = [c for c in expected.columns if c in watched.columns]
    assert set(watched.columns) <= set(common)
    assert watched["dq_gap"].astype(str).tolist()[1000] not in ("", "0")
    assert watched["status"][300] != "ok" and watched["status"][500] != "ok"
    for column in common:  # the same text (floats as repr): tolerance 0
        mine = watched[column].astype(str).replace("nan", "")  # monitor: empty
        assert mine.tolist() == expected[column].astype(str).tolist(), column


def test_an_older_checkpoint_without_the_scoring_state_resumes(motor, tmp_path):
    """A checkpoint written before the ``scoring`` entry still resumes, to the
    rows of an uninterrupted run."""
    models, data = motor
    lines = data.read_text().splitlines(keepends=True)
    (tmp_path / "whole").mkdir()
    whole = _watch_out(models["kalman"], data, tmp_path / "whole").read_text()
    part = tmp_path / "part"
    part.mkdir()
    growing = part / "data.csv"
    growing.write_text("".join(lines[:1200]))
    _watch_out(models["kalman"], growing, part)
    db = part / "alarms.sqlite"
    with sqlite3.connect(db) as con:
        state = json.loads(
            con.execute("SELECT monitor_state FROM watch_state").fetchone()[0]
        )
        assert "scoring" in state
        del state["scoring"]  # as an earlier faultwatch wrote it
        con.execute("UPDATE watch_state SET monitor_state = ?", (json.dumps(state),))
    with open(growing, "a") as handle:
        handle.write("".join(lines[1200:]))
    assert _watch_out(models["kalman"], growing, part).read_text() == whole


def test_the_causal_denoiser_runs_before_the_detector(motor, tmp_path):
    """A model fitted with ``--denoise causal``: ``watch`` de-noises the rows
    (batch by batch) before scoring them, as ``monitor`` does (the whole file
    at once; equal to rounding)."""
    models, data = motor
    clean = data.with_name("clean.csv")
    monitored = tmp_path / "monitor.csv"
    argv = ["monitor", str(models["denoised"]), str(clean), "-o", str(monitored)]
    assert cli_main(argv) == 0
    expected = pd.read_csv(monitored)
    out = _watch_out(models["denoised"], clean, tmp_path, "--batch-rows", "97")
    watched = pd.read_csv(out)
    for column in ("t2", "q", "t2_limit", "q_limit"):
        np.testing.assert_allclose(watched[column], expected[column], rtol=1e-9)
    raw = tmp_path / "raw"
    raw.mkdir()
    undenoised = pd.read_csv(
        _watch_out(models["denoised"], clean, raw, "--ignore-denoiser")
    )
    assert not np.allclose(undenoised["q"], watched["q"])
