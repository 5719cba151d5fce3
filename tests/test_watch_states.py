"""New operating states in ``watch`` and the alarms file: the event row of its
own kind, the dashboard's acceptance requests applied (or refused) at the
next commit, the accepted reference carried through restarts, and the layout
migration (``faultwatch.alarmfile`` version 2)."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from faultwatch import PCAMonitor, alarmfile
from faultwatch.exceptions import DataError
from faultwatch.io import save_model
from faultwatch.operating import NEW_STATE_KIND, OperatingReference
from faultwatch.watch import Watcher

NAMES = ["a", "b", "c"]
STEP = 200  # 'a' moves by SIZE training sd here and stays
SIZE = 8.0


def _rows(n: int, seed: int, *, step: bool = True) -> pd.DataFrame:
    X = np.random.default_rng(seed).normal(size=(n, 3))
    if step:
        X[STEP:, 0] += SIZE
    frame = pd.DataFrame(X, columns=NAMES)
    frame.insert(0, "time", np.arange(n) * 1.0)
    return frame


@pytest.fixture
def model(tmp_path) -> Path:
    train = _rows(600, 0, step=False).drop(columns="time")
    detector = PCAMonitor(n_components=2).fit(train)
    reference = OperatingReference.from_training([train], window=40)
    path = tmp_path / "model.json"
    save_model(
        path, detector, time_column="time", reading={"operating": reference.to_dict()}
    )
    return path


def _write(path: Path, frame: pd.DataFrame) -> None:
    frame.to_csv(path, index=False)


def _watch(model: Path, data: Path, db: Path, **keywords) -> list[str]:
    logs: list[str] = []
    options = {"batch_rows": 50, "checkpoint_every": 50, "log": logs.append}
    Watcher(model, str(data), db, **{**options, **keywords}).run()
    return logs


def _events(db: Path) -> list[tuple]:
    with sqlite3.connect(db) as con:
        return con.execute(
            'SELECT start, "end", start_time, statistic, peak, n_rows, '
            "top_variables, kind, fault_start FROM events ORDER BY id"
        ).fetchall()


def _new_states(db: Path) -> list[dict]:
    with sqlite3.connect(db) as con:
        con.row_factory = sqlite3.Row
        rows = con.execute(
            "SELECT * FROM events WHERE kind = ? ORDER BY id", (NEW_STATE_KIND,)
        ).fetchall()
    return [dict(r) for r in rows]


def _checkpoint(db: Path) -> dict:
    with sqlite3.connect(db) as con:
        return json.loads(
            con.execute("SELECT monitor_state FROM watch_state").fetchone()[0]
        )


def _acceptances(db: Path) -> list[dict]:
    with sqlite3.connect(db) as con:
        con.row_factory = sqlite3.Row
        return [dict(r) for r in con.execute("SELECT * FROM state_acceptances")]


def _alarm(out: Path) -> np.ndarray:
    return pd.read_csv(out)["alarm"].to_numpy()


# -- the alarms file ----------------------------------------------------------------


def test_the_kind_is_the_operating_modules():
    assert alarmfile.NEW_STATE_KIND == NEW_STATE_KIND


def _event(kind: str = "fault", **extra) -> tuple:
    event = {"start": 5, "end": 9, "start_time": None, "end_time": None}
    event |= {"statistic": "q", "peak": 2.0, "n_rows": 4, "kind": kind, **extra}
    return alarmfile.event_row(event)


def _commit(db: sqlite3.Connection, **keywords) -> None:
    checkpoint = alarmfile.Checkpoint(
        rows_scored=10,
        lines_consumed=10,
        input_offset=100,
        out_offset=0,
        last_time=None,
        monitor_state="{}",
        **keywords,
    )
    alarmfile.write_checkpoint(db, checkpoint)


def test_acceptance_requests_round_trip(tmp_path):
    path = tmp_path / "a.sqlite"
    db = alarmfile.connect(path)
    _commit(db, events=[_event(), _event(NEW_STATE_KIND, fault_start=5)])
    assert alarmfile.pending_acceptances(db) == []  # no table yet: none
    assert "state_acceptances" not in alarmfile.tables(db)  # the dashboard's
    with pytest.raises(DataError, match="is a fault event, not a new operating"):
        alarmfile.accept_state(path, 1, "ann", "", "2026-01-01T00:00:00")
    with pytest.raises(DataError, match="event 7 does not exist"):
        alarmfile.accept_state(path, 7, "ann", "", "2026-01-01T00:00:00")
    first = alarmfile.accept_state(
        path, 2, "ann", "new setpoint", "2026-01-01T00:00:00"
    )
    second = alarmfile.accept_state(path, 2, "bob", "", "2026-01-01T00:01:00")
    pending = alarmfile.pending_acceptances(db)
    assert [(p["id"], p["event_id"], p["who"], p["comment"]) for p in pending] == [
        (first, 2, "ann", "new setpoint"),
        (second, 2, "bob", ""),
    ]
    # applied in the commit's transaction; a broken commit applies nothing
    outcome = ("2026-01-01T00:02:00", "applied", '{"a": {"offset": 1.0, "sd": 1.0}}')
    broken = _event(statistic=None)
    with pytest.raises(sqlite3.IntegrityError):
        _commit(db, events=[broken], acceptances=[(*outcome, None, first)])
    assert len(alarmfile.pending_acceptances(db)) == 2
    _commit(db, acceptances=[(*outcome, None, first)])
    assert [p["id"] for p in alarmfile.pending_acceptances(db)] == [second]
    stored = _acceptances(path)[0]
    assert (stored["outcome"], stored["applied_at"]) == ("applied", outcome[0])
    assert json.loads(stored["offsets"]) == {"a": {"offset": 1.0, "sd": 1.0}}
    # a reset forgets the events: a request not applied yet is refused
    alarmfile.reset(db)
    assert alarmfile.pending_acceptances(db) == []
    refused = _acceptances(path)[1]
    assert refused["outcome"] == "refused" and "--reset" in refused["reason"]
    assert _acceptances(path)[0]["outcome"] == "applied"
    db.close()


_LAYOUT_1 = """
CREATE TABLE events (id INTEGER PRIMARY KEY, start INTEGER NOT NULL,
    "end" INTEGER NOT NULL, start_time TEXT, end_time TEXT, statistic TEXT NOT NULL,
    peak REAL, peak_row INTEGER, n_rows INTEGER NOT NULL, blame TEXT,
    top_variables TEXT, kind TEXT NOT NULL DEFAULT 'fault', asset TEXT);
INSERT INTO events (start, "end", statistic, peak, n_rows, top_variables, kind)
    VALUES (3, 9, 'q', 2.5, 6, '[["a", 0.9]]', 'fault');
PRAGMA user_version = 1;
"""


def test_a_version_1_file_is_read_as_it_is_and_migrated(tmp_path):
    from faultwatch.live.store import AlarmStore

    path = tmp_path / "old.sqlite"
    with sqlite3.connect(path) as con:
        con.executescript(_LAYOUT_1)
    (old,) = AlarmStore(path).events()  # read-only: no migration
    assert (old["kind"], old["new_state"]) == ("fault", None)
    db = alarmfile.connect(path)
    assert (
        db.execute("PRAGMA user_version").fetchone()[0]
        == 2
        == (alarmfile.SCHEMA_VERSION)
    )
    assert "fault_start" in {r[1] for r in db.execute("PRAGMA table_info(events)")}
    assert db.execute("SELECT fault_start FROM events").fetchone()[0] is None
    _commit(db, events=[_event(NEW_STATE_KIND, fault_start=3)])
    assert [tuple(r) for r in db.execute("SELECT kind, fault_start FROM events")] == [
        ("fault", None),
        (NEW_STATE_KIND, 3),
    ]
    db.close()


# -- the watcher ---------------------------------------------------------------------


def test_a_new_state_is_one_event_of_its_own_kind(tmp_path, model):
    data, db = tmp_path / "d.csv", tmp_path / "a.sqlite"
    _write(data, _rows(600, 1))
    logs = _watch(model, data, db, off_delay=20)
    (event,) = _new_states(db)
    # seen once the last 40 rows are steady (a few rows before the step
    # move the half-window means less than the training's largest difference)
    assert STEP + 30 <= event["start"] < STEP + 80
    assert event["end"] == event["start"] + 1
    assert event["start_time"] == f"{float(event['start'])}"
    moved = json.loads(event["top_variables"])
    assert [tag for tag, _ in moved] == ["a"]
    assert moved[0][1] == pytest.approx(SIZE, abs=1.0)
    assert event["peak"] == pytest.approx(moved[0][1])
    # it belongs to the alarm event open since the step
    state = _checkpoint(db)
    assert state["open_event"]["start"] == event["fault_start"]
    assert STEP <= event["fault_start"] <= STEP + 2
    said = [line for line in logs if "new operating state?" in line]
    assert len(said) == 1 and "'a' (+" in said[0] and "dashboard" in said[0]
    assert state["operating"]["in_new_state"] is True
    assert len(state["operating"]["recent"]) == 40


def test_resumed_runs_record_the_same_new_states(tmp_path, model):
    rows = _rows(700, 2)
    data, db = tmp_path / "d.csv", tmp_path / "one.sqlite"
    _write(data, rows)
    _watch(model, data, db, off_delay=20)
    split, parts = tmp_path / "parts.csv", tmp_path / "parts.sqlite"
    for end in (230, 245, 480, 700):  # stops inside the steady window too
        _write(split, rows.iloc[:end])
        _watch(model, split, parts, off_delay=20)
    assert _events(parts) == _events(db)
    assert len(_new_states(db)) == 1


def _accept_run(model: Path, root: Path, stops: tuple[int, ...]) -> Path:
    """Rows to 500, an acceptance asked on the dashboard, then the rest of
    1200 rows read in parts ending at ``stops``; the alarms file."""
    rows = _rows(1200, 3)
    data, db, out = root / "d.csv", root / "a.sqlite", root / "out.csv"
    _write(data, rows.iloc[:500])
    _watch(model, data, db, out=out)
    event = _new_states(db)[0]
    store_answer = alarmfile.accept_state(db, event["id"], "ann", "new load", "t0")
    assert store_answer == 1
    for stop in stops:
        _write(data, rows.iloc[:stop])
        _watch(model, data, db, out=out)
    return db


def test_an_acceptance_is_applied_at_the_next_commit_and_alarms_stop(tmp_path, model):
    db = _accept_run(model, tmp_path, (1200,))
    (request,) = _acceptances(db)
    assert request["outcome"] == "applied" and request["reason"] is None
    assert request["applied_at"]
    offsets = json.loads(request["offsets"])
    assert list(offsets) == ["a"]
    assert offsets["a"]["sd"] == pytest.approx(SIZE, abs=0.5)
    # applied at the first commit after the restart: after row 550
    state = _checkpoint(db)
    reference = OperatingReference.from_dict(state["operating"]["reference"])
    assert reference.offset[0] == pytest.approx(offsets["a"]["offset"])
    assert reference.accepted[-1]["rows"] == "510:550"
    assert reference.accepted[-1]["note"] == "ann: new load"
    alarm = _alarm(tmp_path / "out.csv")
    assert alarm[STEP + 10 : 550].mean() > 0.95
    # the plant's new level is normal now: alarms as rare as before the step
    assert alarm[560:].mean() < 0.05 and alarm[:STEP].mean() < 0.05
    assert state["open_event"] is None
    starts = [e[0] for e in _events(db) if e[7] == NEW_STATE_KIND]
    assert len(starts) == 1  # no new state after the acceptance


def test_the_accepted_reference_survives_restarts(tmp_path, model):
    one = tmp_path / "one"
    parts = tmp_path / "parts"
    one.mkdir()
    parts.mkdir()
    db_one = _accept_run(model, one, (1200,))
    db_parts = _accept_run(model, parts, (700, 950, 1200))  # the same batches
    assert _events(db_parts) == _events(db_one)
    assert (parts / "out.csv").read_bytes() == (one / "out.csv").read_bytes()
    assert _checkpoint(db_parts)["operating"] == _checkpoint(db_one)["operating"]
    # other batches: the detector's statistics may differ in the last digit
    odd = tmp_path / "odd"
    odd.mkdir()
    db_odd = _accept_run(model, odd, (701, 933, 1200))
    assert [e[7:] for e in _events(db_odd)] == [e[7:] for e in _events(db_one)]
    assert [e[:2] for e in _events(db_odd)] == [e[:2] for e in _events(db_one)]
    mine, theirs = pd.read_csv(odd / "out.csv"), pd.read_csv(one / "out.csv")
    assert (mine["alarm"] == theirs["alarm"]).all()
    np.testing.assert_allclose(mine["t2"], theirs["t2"], rtol=1e-12)
    reference = _checkpoint(db_odd)["operating"]["reference"]
    assert reference == _checkpoint(db_one)["operating"]["reference"]


def test_an_unsteady_state_is_refused_with_the_reason(tmp_path, model):
    rows = _rows(800, 4)
    rows.loc[500:, "a"] += np.linspace(0.0, 30.0, 300)  # moving on: a ramp
    data, db = tmp_path / "d.csv", tmp_path / "a.sqlite"
    _write(data, rows.iloc[:500])
    _watch(model, data, db)
    event_id = _new_states(db)[0]["id"]
    alarmfile.accept_state(db, event_id, "ann", "", "t0")
    _write(data, rows)
    logs = _watch(model, data, db)
    (request,) = _acceptances(db)
    assert request["outcome"] == "refused" and request["offsets"] is None
    assert "not a steady state" in request["reason"]
    assert "'a' (still moving)" in request["reason"]
    refused = [line for line in logs if "refused" in line]
    assert len(refused) == 1 and f"(event {event_id}, by ann) refused" in refused[0]
    reference = _checkpoint(db)["operating"]["reference"]
    assert not any(reference["offset"])  # nothing accepted
    assert alarmfile.pending_acceptances(alarmfile.connect(db)) == []


def test_a_checkpoint_without_the_reference_resumes_as_before(tmp_path, model):
    rows = _rows(700, 5)
    data, db = tmp_path / "d.csv", tmp_path / "a.sqlite"
    _write(data, rows.iloc[:400])
    _watch(model, data, db)
    with sqlite3.connect(db) as con:  # as written before the entry existed
        state = json.loads(
            con.execute("SELECT monitor_state FROM watch_state").fetchone()[0]
        )
        del state["operating"]
        con.execute("UPDATE watch_state SET monitor_state = ?", (json.dumps(state),))
    _write(data, rows)
    _watch(model, data, db)
    assert not any(_checkpoint(db)["operating"]["reference"]["offset"])


def test_a_model_file_accepted_since_wins_over_the_checkpoint(tmp_path, model):
    from faultwatch.io import load_model

    db = _accept_run(model, tmp_path, (900,))
    saved = load_model(model)
    reference = OperatingReference.from_dict(saved.reading["operating"])
    steady = _rows(1200, 3).iloc[1100:1200, 1:].reset_index(drop=True)
    reference.accept(steady)  # 'faultwatch accept' on the model file
    save_model(
        model,
        saved.monitor,
        time_column="time",
        reading={**saved.reading, "operating": reference.to_dict()},
    )
    rows = _rows(1200, 3)
    _write(tmp_path / "d.csv", rows)
    logs = _watch(model, tmp_path / "d.csv", db)
    assert any("model file's operating reference changed" in line for line in logs)
    stored = _checkpoint(db)["operating"]
    assert stored["reference"]["offset"] == reference.offset.tolist()
    assert stored["model_offset"] == reference.offset.tolist()
