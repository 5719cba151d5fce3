"""The dashboard's API (Starlette TestClient) over an alarms file that a real
``watch`` run wrote: page, samples, events, acknowledgements, escaping, tokens,
the read-only rule and the ``serve`` command's refusals."""

from __future__ import annotations

import json
import sqlite3

import numpy as np
import pandas as pd
import pytest
from starlette.testclient import TestClient

from faultwatch import PCAMonitor
from faultwatch.cli import main as cli_main
from faultwatch.io import save_model
from faultwatch.live.server import create_app, is_loopback

#: A tag name that would be markup if it reached the page unescaped.
EVIL = '<img src=x onerror="alert(1)">'
NAMES = ["v0", "v1", EVIL, "v3"]


def _data(n: int, seed: int, fault: tuple[int, int] | None = None) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    latent = rng.normal(size=(n, 2))
    X = latent @ np.random.default_rng(7).normal(size=(2, 4)) + 0.3 * rng.normal(
        size=(n, 4)
    )
    if fault is not None:
        X[fault[0] : fault[1], 2] += 5.0
    frame = pd.DataFrame(X, columns=NAMES)
    frame.insert(0, "time", pd.date_range("2026-01-01", periods=n, freq="s"))
    return frame


@pytest.fixture(scope="module")
def alarms(tmp_path_factory):
    folder = tmp_path_factory.mktemp("api")
    model = PCAMonitor(n_components=2).fit(_data(600, 1).drop(columns="time"))
    save_model(folder / "model.json", model, time_column="time")
    data = folder / "live.csv"
    _data(900, 2, fault=(500, 560)).to_csv(data, index=False)
    db = folder / "alarms.sqlite"
    argv = ["watch", str(folder / "model.json"), "--input", str(data)]
    assert cli_main([*argv, "--alarms", str(db), "--on-delay", "2"]) == 0
    return db


@pytest.fixture
def client(alarms, tmp_path):
    copy = tmp_path / "alarms.sqlite"  # acknowledgements must not leak between tests
    with sqlite3.connect(alarms) as source, sqlite3.connect(copy) as target:
        source.backup(target)
    with TestClient(create_app(copy, poll=0.05)) as test_client:
        yield test_client, copy


def test_the_page_lists_events_escaped(client):
    test_client, _ = client
    page = test_client.get("/")
    assert page.status_code == 200
    assert "text/html" in page.headers["content-type"]
    assert "script-src 'self'" in page.headers["content-security-policy"]
    assert EVIL not in page.text  # escaped wherever it appears
    assert "&lt;img src=x onerror=&quot;alert(1)&quot;&gt;" in page.text
    assert 'class="kind-fault"' in page.text
    assert "PCAMonitor" in page.text  # the model card
    assert test_client.get("/static/uPlot.iife.min.js").status_code == 200
    assert "MIT License" in test_client.get("/static/uPlot.LICENSE").text


def test_samples_events_and_detail(client):
    test_client, db = client
    samples = test_client.get("/api/samples", params={"seconds": "all"}).json()
    assert samples["statistics"] == ["t2", "q"]
    with sqlite3.connect(db) as con:
        rows_scored = con.execute("SELECT rows_scored FROM watch_state").fetchone()[0]
    assert samples["row"][-1] == rows_scored - 1 == 899
    assert len(samples["row"]) == 90  # one sample per 10 rows (--sample-rows)
    assert set(samples) >= {"time", "alarm", "t2", "t2_limit", "q", "q_limit"}
    assert any(samples["alarm"][50:56]) and not any(samples["alarm"][:45])
    newer = test_client.get("/api/samples", params={"since_row": 849}).json()
    assert newer["row"] == list(range(859, 900, 10))
    window = test_client.get("/api/samples", params={"seconds": 100}).json()
    assert window["time"][-1] - window["time"][0] <= 100
    assert test_client.get("/api/samples?since_row=x").status_code == 400

    events = test_client.get("/api/events").json()
    faults = [e for e in events if e["kind"] == "fault"]
    assert len(faults) == 1
    event = faults[0]
    assert 500 <= event["start"] <= 505 and event["blame"][0][0] == EVIL
    detail = test_client.get(f"/api/events/{event['id']}").json()
    signals = detail["signals"]
    assert signals["variables"] == NAMES
    # 200 rows either side (samples are the last rows of 10-row buckets)
    assert event["start"] - 200 <= signals["row"][0] < event["start"] - 190
    assert event["end"] + 190 <= signals["row"][-1] <= event["end"] + 200
    k = signals["row"].index(529)
    assert signals[EVIL][k] > 3  # the raw signal around the event shows the step
    assert test_client.get("/api/events/999").status_code == 404
    status = test_client.get("/api/status").json()
    assert status["card"]["kind"] == "PCAMonitor"
    assert status["card"]["limits"].keys() == {"t2", "q"}
    assert status["open_event"] is None


def test_acknowledge_stores_who_when_and_is_the_only_write(client):
    test_client, db = client
    event_id = test_client.get("/api/events").json()[0]["id"]
    url = f"/api/events/{event_id}/ack"
    answer = test_client.post(url, json={"who": "ann", "comment": "<script>x</script>"})
    assert answer.status_code == 201
    stored = (
        sqlite3.connect(db)
        .execute("SELECT event_id, who, comment, at FROM acknowledgements")
        .fetchall()
    )
    assert stored == [(event_id, "ann", "<script>x</script>", answer.json()["at"])]
    listed = test_client.get("/api/events").json()[0]["acknowledgements"]
    assert listed[0]["who"] == "ann"
    assert "<script>x</script>" not in test_client.get("/").text
    # refused: a form post (not JSON), another site's page, bad fields, no event
    form = test_client.post(url, data={"who": "x"})
    assert form.status_code == 415
    other = test_client.post(
        url, json={"who": "x"}, headers={"Origin": "http://evil.example"}
    )
    assert other.status_code == 403
    assert test_client.post(url, json={"who": ""}).status_code == 400
    assert test_client.post(url, json={"who": "x" * 81}).status_code == 400
    assert (
        test_client.post(
            url, content=b"[1]", headers={"Content-Type": "application/json"}
        ).status_code
        == 400
    )
    assert test_client.post("/api/events/999/ack", json={"who": "x"}).status_code == 404
    for method in ("put", "delete", "patch"):
        assert getattr(test_client, method)(url).status_code == 405
    assert test_client.post("/api/events").status_code == 405
    count = sqlite3.connect(db).execute("SELECT COUNT(*) FROM acknowledgements")
    assert count.fetchone() == (1,)


def test_a_token_guards_everything(alarms):
    with TestClient(create_app(alarms, token="s3cret")) as test_client:
        assert test_client.get("/").status_code == 401
        assert test_client.get("/api/events").status_code == 401
        assert test_client.get("/static/app.js").status_code == 401
        bearer = {"Authorization": "Bearer s3cret"}
        assert test_client.get("/api/events", headers=bearer).status_code == 200
        wrong = {"Authorization": "Bearer nope"}
        assert test_client.get("/api/events", headers=wrong).status_code == 401
        first = test_client.get("/?token=s3cret")
        assert first.status_code == 200
        assert "HttpOnly" in first.headers["set-cookie"]
        assert test_client.get("/api/events").status_code == 200  # by the cookie


def test_kind_and_asset_columns_are_shown_when_present(client):
    test_client, db = client
    with sqlite3.connect(db) as con:
        con.execute(
            'INSERT INTO events (start, "end", statistic, n_rows, top_variables, '
            "kind, asset) VALUES (10, 20, 'frozen', 10, ?, 'data-quality', 'pump-7')",
            (json.dumps([["v1", None]]),),
        )
    events = test_client.get("/api/events").json()
    assert events[0]["kind"] == "data-quality" and events[0]["asset"] == "pump-7"
    assert events[0]["blame"] == [["v1", None]]
    page = test_client.get("/").text
    assert '<tr data-id="' in page and "<td>pump-7</td>" in page
    assert "<td>data-quality</td>" in page


def test_a_missing_file_gives_an_empty_page(tmp_path):
    with TestClient(create_app(tmp_path / "none.sqlite")) as test_client:
        assert "no events" in test_client.get("/").text
        assert test_client.get("/api/events").json() == []
        assert test_client.get("/api/samples").json()["row"] == []
        answer = test_client.post("/api/events/1/ack", json={"who": "x"})
        assert answer.status_code == 404
    assert not (tmp_path / "none.sqlite").exists()  # nothing created by reading


def test_serve_refuses_an_open_host_without_token(tmp_path, capsys):
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5")
    argv = ["serve", "--alarms", str(tmp_path / "a.sqlite"), "--host", "0.0.0.0"]
    assert cli_main(argv) == 1
    assert "give a --token" in capsys.readouterr().err


def test_samples_are_bounded_and_in_the_checkpoint_transaction(tmp_path):
    model = PCAMonitor(n_components=2).fit(_data(600, 1).drop(columns="time"))
    save_model(tmp_path / "model.json", model, time_column="time")
    data = tmp_path / "live.csv"
    _data(3000, 3).to_csv(data, index=False)
    db = tmp_path / "alarms.sqlite"
    argv = ["watch", str(tmp_path / "model.json"), "--input", str(data)]
    extra = ["--sample-rows", "5", "--keep-samples", "50", "--checkpoint-every", "700"]
    assert cli_main([*argv, "--alarms", str(db), *extra]) == 0
    with sqlite3.connect(db) as con:
        count, last = con.execute('SELECT COUNT(*), MAX("row") FROM samples').fetchone()
        rows_scored = con.execute("SELECT rows_scored FROM watch_state").fetchone()[0]
    assert count == 50 and last == rows_scored - 1 == 2999


def test_a_missing_extra_names_the_remedy():
    from faultwatch.exceptions import DataError
    from faultwatch.live import require

    require("starlette", "uvicorn", "asyncua", "paho", "yaml")  # installed here
    with pytest.raises(DataError, match=r"no_such_package.*faultwatch\[live\]"):
        require("starlette", "no_such_package")
