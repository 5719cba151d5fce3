"""``faultwatch fleet watch`` (faultwatch.fleet.FleetWatcher): live rows of a fleet.

Four simulated DC motors (the built-in plant, each at its own set-point, two
with a speed-sensor bias) send their rows interleaved in time into one CSV,
plus a fifth asset without a model. Each asset's events and summary equal
``fleet monitor``'s on the same rows, whatever the batching; a stop and a
restart resume every asset's state; the unknown asset is counted with one
warning line; an asset that stops sending is reported silent and its return
is a data-quality event; a directory of arriving files is followed; the
dashboard's store reads the events with their asset.
"""

from __future__ import annotations

import json
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("dask")  # fleet fit/monitor find assets through faultwatch.dask

from faultwatch import plants as P
from faultwatch.cli import main
from faultwatch.exceptions import DataError
from faultwatch.fleet import FleetWatcher, fit_fleet, monitor_fleet
from faultwatch.live.store import AlarmStore

SETPOINTS = {"M1": 1000.0, "M2": 1112.0, "M3": 1200.0, "M4": 900.0}
FAULTS = {"M2": (4.0, 30.0), "M4": (6.0, -30.0)}  # speed-sensor bias: start, size


def _run(asset: str, seed: int, faults: bool) -> pd.DataFrame:
    fault = FAULTS.get(asset) if faults else None
    run = P.simulate(
        P.DCMotor(),
        10.0,
        setpoint=SETPOINTS[asset],
        rng=seed,
        initial="steady",
        faults=[
            P.SensorBias(signal="speed", start=fault[0], duration=2.0, bias=fault[1])
        ]
        if fault
        else (),
    )
    return run.data.drop(columns="setpoint").assign(asset=asset)


@pytest.fixture(scope="module")
def plant(tmp_path_factory):
    """Models of the four motors (drift detector, a fleet fit) and the live
    rows of all five assets interleaved in time (2000 rows per motor)."""
    root = tmp_path_factory.mktemp("fleet-watch")
    train = pd.concat([_run(a, 10 + k, False) for k, a in enumerate(SETPOINTS)])
    train.to_csv(root / "train.csv", index=False)
    fit_fleet(root / "train.csv", root / "models", method="drift", engine="local")
    runs = [_run(a, 20 + k, True) for k, a in enumerate(SETPOINTS)]
    stranger = runs[0].iloc[:50].assign(asset="Z9")
    live = pd.concat([*runs, stranger]).sort_values(["time", "asset"], kind="stable")
    live.to_csv(root / "live.csv", index=False)
    report = monitor_fleet(
        root / "models", root / "live.csv", root / "out", engine="local"
    )
    return root, report


def _events(db: Path) -> pd.DataFrame:
    with sqlite3.connect(db) as con:
        return pd.read_sql_query(
            'SELECT asset, kind, start, "end", start_time, statistic, peak FROM events '
            "ORDER BY asset, start",
            con,
        )


def _assert_equal_to_monitor(expected, db: Path, summary: pd.DataFrame) -> None:
    """Closed events in the file + each asset's open event == fleet monitor's,
    and the same ranked summary."""
    with sqlite3.connect(db) as con:
        state = con.execute("SELECT monitor_state FROM watch_state").fetchone()[0]
        rows = dict(con.execute("SELECT asset, rows FROM fleet_assets").fetchall())
    assert json.loads(state)["format"] == "faultwatch-fleet-watch"
    events = _events(db)
    faults = events[events["kind"] == "fault"]
    for asset in SETPOINTS:
        mine = faults[faults["asset"] == asset]
        theirs = expected.events[expected.events["asset"] == asset]
        n = len(mine)
        assert n in (len(theirs), len(theirs) - 1), asset
        np.testing.assert_array_equal(mine["start"], theirs["start"][:n])
        np.testing.assert_array_equal(mine["end"], theirs["end"][:n])
        np.testing.assert_allclose(mine["peak"], theirs["peak"][:n], rtol=1e-9)
        np.testing.assert_allclose(
            mine["start_time"].astype(float), theirs["start_time"][:n], rtol=1e-12
        )
        if n < len(theirs):  # still open at the end of the input
            assert theirs["end"].iloc[-1] == rows[asset] == 2000
    wanted = expected.summary
    for column in ("rank", "asset", "rows", "alarm_rows", "events", "first_alarm_row"):
        assert list(summary[column]) == list(wanted[column]), column
    np.testing.assert_allclose(
        summary["first_alarm_time"].astype(float),
        wanted["first_alarm_time"].astype(float),
    )
    np.testing.assert_allclose(summary["peak"], wanted["peak"], rtol=1e-9)


def _lines_read(db: Path) -> int | None:
    """Lines the watcher has committed (None before its first commit)."""
    try:
        with sqlite3.connect(db, timeout=5) as con:
            got = con.execute("SELECT lines_consumed FROM watch_state").fetchone()
    except sqlite3.OperationalError:  # not created yet
        return None
    return None if got is None else got[0]


@pytest.mark.parametrize("batch_rows", [37, 5000])
def test_each_asset_alarms_as_fleet_monitor_whatever_the_batching(
    plant, tmp_path, batch_rows
):
    root, expected = plant
    logs: list[str] = []
    watcher = FleetWatcher(
        root / "models",
        root / "live.csv",
        tmp_path / "a.sqlite",
        batch_rows=batch_rows,
        checkpoint=tmp_path / "c.json",
        log=logs.append,
    )
    report = watcher.run()
    assert report.rows_scored == 4 * 2000 and not report.stopped
    _assert_equal_to_monitor(expected, tmp_path / "a.sqlite", report.summary)
    assert report.unknown == {"Z9": 50}
    assert [m for m in logs if "Z9" in m] == [
        f"{root / 'live.csv'}: line 6: asset 'Z9': no model in {root / 'models'}; "
        "its rows are counted, not scored"
    ]
    saved = json.loads((tmp_path / "c.json").read_text())
    assert sorted(saved["assets"]) == sorted(SETPOINTS)
    assert saved["assets"]["M1"]["monitor"]["n_rows"] == 2000
    # the dashboard's store reads the events with their asset
    store = AlarmStore(tmp_path / "a.sqlite")
    assert {e["asset"] for e in store.events(limit=1000)} == set(SETPOINTS)
    status = store.status()
    assert status["rows_scored"] == 8000 and status["card"]["kind"] == "fleet"


def test_stop_and_restart_resume_every_asset(plant, tmp_path):
    """A stop half-way (SIGINT's flag, while following) and a restart with
    the same arguments: the same events as one uninterrupted run."""
    root, expected = plant
    text = (root / "live.csv").read_text().splitlines(keepends=True)
    cut = 4321
    growing = tmp_path / "growing.csv"
    growing.write_text("".join(text[:cut]))
    db = tmp_path / "a.sqlite"
    watcher = FleetWatcher(
        root / "models",
        growing,
        db,
        follow=True,
        batch_rows=500,
        poll=0.02,
        checkpoint_seconds=0.1,
        log=print,
    )
    thread = threading.Thread(target=watcher.run)
    thread.start()
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and _lines_read(db) != cut - 1:
        time.sleep(0.05)
    watcher.stop_requested = True
    thread.join(10)
    assert not thread.is_alive()
    with sqlite3.connect(db) as con:
        assert con.execute("SELECT lines_consumed FROM watch_state").fetchone()[0] == (
            cut - 1
        )
        first_events = con.execute("SELECT COUNT(*) FROM events").fetchone()[0]
    with open(growing, "a") as handle:
        handle.write("".join(text[cut:]))
    logs: list[str] = []
    again = FleetWatcher(root / "models", growing, db, batch_rows=700, log=logs.append)
    report = again.run()
    assert any("resuming after" in m for m in logs)
    assert not any("Z9" in m for m in logs)  # reported once, in the first run
    assert report.unknown == {"Z9": 50}
    assert report.rows_scored == 8000
    assert report.events == len(_events(db)) - first_events
    _assert_equal_to_monitor(expected, db, report.summary)


@pytest.mark.parametrize("batch_rows", [200, 10000])
def test_silent_and_missing_assets_and_bad_rows(plant, tmp_path, batch_rows):
    """M3 sends nothing from 3 s to 7 s, M4 nothing at all; one M1 row holds
    text, one M2 row goes back in time. Small batches see M3's silence while
    it lasts (a warning); any batching records its end as an event."""
    root, _ = plant
    live = pd.read_csv(root / "live.csv", dtype={"speed": object})
    quiet = (live["asset"] == "M3") & (live["time"] > 3.0) & (live["time"] < 7.0)
    gone = live["asset"] == "M4"
    live.loc[live.index[live["asset"] == "M1"][100], "speed"] = "oops"
    live.loc[live.index[live["asset"] == "M2"][200], "time"] = 0.5
    live[~quiet & ~gone].to_csv(tmp_path / "live.csv", index=False)
    logs: list[str] = []
    watcher = FleetWatcher(
        root / "models",
        tmp_path / "live.csv",
        tmp_path / "a.sqlite",
        silent_after=1.0,
        batch_rows=batch_rows,
        log=logs.append,
    )
    report = watcher.run()
    went = [m for m in logs if "'M3' is silent: no row since 3.0," in m]
    assert len(went) == (1 if batch_rows == 200 else 0)
    assert (
        len([m for m in logs if "'M3': rows again after 4 (silent since 3.0)" in m])
        == 1
    )
    assert len([m for m in logs if "'M4' is silent: no row yet" in m]) == 1
    assert report.silent == ["M4"]  # M3 came back
    assert report.missing == ["M4"]
    events = _events(tmp_path / "a.sqlite")
    back = events[events["statistic"] == "silent"]
    assert back[["asset", "kind"]].values.tolist() == [["M3", "data-quality"]]
    assert back["peak"].iloc[0] == pytest.approx(4.0)
    assert back["start_time"].astype(float).iloc[0] == pytest.approx(3.0)
    assert report.bad_rows == 2
    with sqlite3.connect(tmp_path / "a.sqlite") as con:
        reasons = [r[0] for r in con.execute("SELECT reason FROM bad_rows")]
    assert len(reasons) == 2
    assert any("speed" in r for r in reasons) and any("backwards" in r for r in reasons)
    rows = report.summary.set_index("asset")["rows"]
    assert rows["M1"] == rows["M2"] == 1999


def _rows_scored(db: Path) -> int:
    try:
        with sqlite3.connect(db, timeout=5) as con:
            got = con.execute("SELECT rows_scored FROM watch_state").fetchone()
    except sqlite3.OperationalError:  # not created yet
        return 0
    return 0 if got is None else got[0]


def test_a_directory_of_arriving_files_through_the_command(plant, tmp_path, capsys):
    """Files arrive (written under a hidden name, then renamed) while the
    command follows the directory; Ctrl-C (SIGINT) stops it with the summary."""
    root, expected = plant
    live = pd.read_csv(root / "live.csv")
    folder = tmp_path / "incoming"
    folder.mkdir()
    parts = np.array_split(np.arange(len(live)), 3)
    live.iloc[parts[0]].to_csv(folder / "part-2.csv", index=False)
    db = tmp_path / "a.sqlite"
    argv = [
        "fleet",
        "watch",
        str(root / "models"),
        str(folder),
        "--alarms",
        str(db),
        "--summary",
        str(tmp_path / "summary.csv"),
        "--checkpoint-seconds",
        "0.1",
        "--follow",
        "--poll",
        "0.02",
    ]
    command = subprocess.Popen(
        [sys.executable, "-m", "faultwatch.cli", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        for k, rows in ((10, parts[1]), (11, parts[2])):
            time.sleep(0.3)
            hidden = folder / f".part-{k}.csv"
            live.iloc[rows].to_csv(hidden, index=False)
            hidden.rename(folder / f"part-{k}.csv")
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and _rows_scored(db) < 8000:
            time.sleep(0.05)
        command.send_signal(signal.SIGINT)
        out, err = command.communicate(timeout=20)
    finally:
        if command.poll() is None:
            command.kill()
    assert command.returncode == 0, err
    assert "stopped: 8000 row(s) of 4 asset(s) scored; 4 with alarms" in out
    assert "not scored (no usable model), 1 asset(s): Z9 (50 rows)" in out
    assert err.count("asset 'Z9'") == 1
    summary = pd.read_csv(tmp_path / "summary.csv")
    _assert_equal_to_monitor(expected, db, summary)
    # a later run resumes in the last file and reads nothing twice
    with sqlite3.connect(db) as con:
        state = con.execute("SELECT monitor_state FROM watch_state").fetchone()[0]
        n_events = con.execute("SELECT COUNT(*) FROM events").fetchone()[0]
    assert json.loads(state)["file"] == "part-11.csv"
    assert main(argv[:-3]) == 0
    out = capsys.readouterr().out
    assert "end of input: 8000 row(s) of 4 asset(s) scored" in out
    assert "0 event(s) and 0 bad row(s) recorded this run" in out
    with sqlite3.connect(db) as con:
        assert con.execute("SELECT COUNT(*) FROM events").fetchone()[0] == n_events


def test_refuses_an_alarms_file_of_plain_watch(plant, tmp_path):
    root, _ = plant
    db = tmp_path / "a.sqlite"
    with sqlite3.connect(db) as con:
        con.execute(
            "CREATE TABLE watch_state (id INTEGER PRIMARY KEY, rows_scored INTEGER, "
            "lines_consumed INTEGER, input_offset INTEGER, out_offset INTEGER, "
            "last_time REAL, monitor_state TEXT, updated_at TEXT)"
        )
        con.execute(
            "INSERT INTO watch_state VALUES (1, 5, 5, 100, 0, NULL, "
            "'{\"format\": \"faultwatch-online-state\"}', 'now')"
        )
    with pytest.raises(DataError, match="checkpoint of 'faultwatch watch'"):
        FleetWatcher(root / "models", root / "live.csv", db, log=print).run()
    with pytest.raises(DataError, match="no column 'unit'"):
        FleetWatcher(
            root / "models", root / "live.csv", tmp_path / "b.sqlite", by="unit"
        ).run()


def test_the_dashboard_lists_the_fleet_events_with_their_asset(plant, tmp_path):
    testclient = pytest.importorskip("starlette.testclient")
    from faultwatch.live.server import create_app

    root, expected = plant
    FleetWatcher(root / "models", root / "live.csv", tmp_path / "a.sqlite").run()
    client = testclient.TestClient(create_app(tmp_path / "a.sqlite"))
    page = client.get("/")
    assert page.status_code == 200
    assert all(f"<td>{asset}</td>" in page.text for asset in SETPOINTS)
    listed = client.get("/api/events", params={"limit": 1000}).json()
    faults = [e for e in listed if e["kind"] == "fault"]
    counts = pd.Series([e["asset"] for e in faults]).value_counts().to_dict()
    # a new operating state is an event of its own kind, with its asset
    states = [e for e in listed if e["kind"] == "new operating state"]
    # (the 2 s speed-sensor biases of M2 and M4 hold their alarm while the
    # loop sits steady at a new command: named as a new state of those assets)
    assert states and {e["asset"] for e in states} <= set(FAULTS)
    assert all(e["new_state"] for e in states)
    wanted = expected.summary.set_index("asset")["events"].to_dict()
    assert all(counts[a] in (wanted[a], wanted[a] - 1) for a in SETPOINTS)
    assert client.get("/api/status").json()["card"]["kind"] == "fleet"


def test_an_asset_restarts_after_a_gap_in_time_as_in_fleet_monitor(plant, tmp_path):
    """A 1 s gap in one asset's rows (during its fault): ``fleet watch``
    restarts that asset's detector after it, as ``fleet monitor`` does, so the
    events and the summary are still ``fleet monitor``'s."""
    root, _ = plant
    live = pd.read_csv(root / "live.csv")
    later = (live["asset"] == "M2") & (live["time"] >= 5.0)
    live.loc[later, "time"] += 1.0
    live = live.sort_values(["time", "asset"], kind="stable")
    live.to_csv(tmp_path / "gap.csv", index=False)
    expected = monitor_fleet(
        root / "models", tmp_path / "gap.csv", tmp_path / "out", engine="local"
    )
    watcher = FleetWatcher(
        root / "models", tmp_path / "gap.csv", tmp_path / "a.sqlite", log=print
    )
    report = watcher.run()
    _assert_equal_to_monitor(expected, tmp_path / "a.sqlite", report.summary)
