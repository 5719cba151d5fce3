"""The dashboard and new operating states (Starlette TestClient over an alarms
file that a real ``watch`` run wrote): the event shown as "new operating
state?" with the tags that moved, "accept as normal" with the rules of the
acknowledgement (JSON from the page only, tokens), and the watcher's answer
(applied with the offsets, or refused with the reason) shown back."""

from __future__ import annotations

import sqlite3

import numpy as np
import pandas as pd
import pytest
from starlette.testclient import TestClient

from faultwatch import PCAMonitor
from faultwatch.io import save_model
from faultwatch.live.server import create_app
from faultwatch.operating import OperatingReference
from faultwatch.watch import Watcher

NAMES = ["a", "b", "c"]


def _rows(n: int, seed: int, *, step: bool = True) -> pd.DataFrame:
    X = np.random.default_rng(seed).normal(size=(n, 3))
    if step:
        X[200:, 0] += 8.0
    frame = pd.DataFrame(X, columns=NAMES)
    frame.insert(0, "time", pd.date_range("2026-01-01", periods=n, freq="s"))
    return frame


@pytest.fixture(scope="module")
def watched(tmp_path_factory):
    folder = tmp_path_factory.mktemp("states")
    train = _rows(600, 0, step=False).drop(columns="time")
    reference = OperatingReference.from_training([train], window=40)
    model = folder / "model.json"
    save_model(
        model,
        PCAMonitor(n_components=2).fit(train),
        time_column="time",
        reading={"operating": reference.to_dict()},
    )
    data = folder / "live.csv"
    _rows(500, 1).to_csv(data, index=False)
    db = folder / "alarms.sqlite"
    Watcher(model, str(data), db, off_delay=20, log=lambda _: None).run()
    return model, db


@pytest.fixture
def client(watched, tmp_path):
    model, alarms = watched
    copy = tmp_path / "alarms.sqlite"  # requests must not leak between tests
    with sqlite3.connect(alarms) as source, sqlite3.connect(copy) as target:
        source.backup(target)
    with TestClient(create_app(copy, poll=0.05)) as test_client:
        yield test_client, copy, model


def _new_state(test_client) -> dict:
    events = test_client.get("/api/events").json()
    (event,) = [e for e in events if e["new_state"] is not None]
    return event


def test_the_event_carries_the_new_state_fields(client):
    test_client, _, _ = client
    event = _new_state(test_client)
    assert event["kind"] == "new operating state"
    state = event["new_state"]
    assert [tag for tag, _ in state["moved"]] == ["a"]
    assert state["moved"][0][1] == pytest.approx(8.0, abs=1.0)
    assert state["single_tag"] is True
    assert state["acceptances"] == [] and state["status"] is None
    status = test_client.get("/api/status").json()
    assert state["fault_start"] == status["open_event"]["start"]
    detail = test_client.get(f"/api/events/{event['id']}").json()
    assert detail["new_state"] == state and detail["signals"]["row"]
    faults = [e for e in test_client.get("/api/events").json() if e["kind"] == "fault"]
    assert faults and all(e["new_state"] is None for e in faults)
    page = test_client.get("/").text
    assert "new operating state?" in page and 'class="kind-new-operating-state"' in page
    assert 'id="accept-form"' in page


def test_accept_as_normal_is_stored_then_applied_by_the_watcher(client):
    test_client, db, model = client
    event = _new_state(test_client)
    answer = test_client.post(
        f"/api/events/{event['id']}/accept",
        json={"who": "  ann ", "comment": "new load <b>"},
    )
    assert answer.status_code == 201
    body = answer.json()
    assert (body["who"], body["comment"], body["status"]) == (
        "ann",
        "new load <b>",
        "pending",
    )
    shown = _new_state(test_client)["new_state"]
    assert shown["status"] == "pending" and shown["acceptances"][0]["who"] == "ann"
    assert "acceptance pending" in test_client.get("/").text
    assert "new load &lt;b&gt;" not in test_client.get("/").text  # not in the list
    # the watcher resumes and applies it at its next commit
    data = db.with_name("live.csv")
    _rows(700, 1).to_csv(data, index=False)
    logs: list[str] = []
    Watcher(model, str(data), db, off_delay=20, batch_rows=50, log=logs.append).run()
    assert any("accepted as normal" in line for line in logs)
    (request,) = _new_state(test_client)["new_state"]["acceptances"]
    assert request["status"] == "applied" and request["applied_at"]
    assert request["offsets"]["a"]["sd"] == pytest.approx(8.0, abs=1.0)
    assert request["reason"] is None
    assert "accepted" in test_client.get("/").text


def test_a_refused_acceptance_shows_the_reason(client):
    test_client, db, model = client
    event = _new_state(test_client)
    answer = test_client.post(
        f"/api/events/{event['id']}/accept", json={"who": "ann", "comment": ""}
    )
    assert answer.status_code == 201
    rows = _rows(700, 1)
    rows.loc[500:, "a"] += np.linspace(0.0, 20.0, 200)  # still moving
    data = db.with_name("moving.csv")
    rows.to_csv(data, index=False)
    Watcher(model, str(data), db, off_delay=20, batch_rows=50, log=lambda _: None).run()
    (request,) = _new_state(test_client)["new_state"]["acceptances"]
    assert request["status"] == "refused"
    assert "'a' (still moving)" in request["reason"]
    assert request["offsets"] == {}
    assert "acceptance refused" in test_client.get("/").text


def test_accept_follows_the_rules_of_the_acknowledgement(client):
    test_client, _, _ = client
    event = _new_state(test_client)
    url = f"/api/events/{event['id']}/accept"
    fault = next(
        e for e in test_client.get("/api/events").json() if e["kind"] == "fault"
    )
    cases = [
        (f"/api/events/{fault['id']}/accept", {"who": "ann"}, {}, 400),
        ("/api/events/9999/accept", {"who": "ann"}, {}, 404),
        (url, {"who": ""}, {}, 400),
        (url, {"who": "x" * 81}, {}, 400),
        (url, {"who": "ann", "comment": "x" * 2001}, {}, 400),
        (url, ["ann"], {}, 400),
        (url, {"who": "ann"}, {"origin": "http://evil.example"}, 403),
    ]
    for target, body, headers, status in cases:
        got = test_client.post(target, json=body, headers=headers)
        assert got.status_code == status, (target, body, got.json())
    form = test_client.post(url, data={"who": "ann"})
    assert form.status_code == 415
    assert _new_state(test_client)["new_state"]["acceptances"] == []
    assert (
        "not a new operating state"
        in test_client.post(
            f"/api/events/{fault['id']}/accept", json={"who": "ann"}
        ).json()["error"]
    )


def test_accept_needs_the_token(watched, tmp_path):
    _, alarms = watched
    copy = tmp_path / "alarms.sqlite"
    with sqlite3.connect(alarms) as source, sqlite3.connect(copy) as target:
        source.backup(target)
    with TestClient(create_app(copy, token="s3cret")) as test_client:
        events = test_client.get("/api/events?token=s3cret").json()
        test_client.cookies.clear()
        event = next(e for e in events if e["new_state"] is not None)
        url = f"/api/events/{event['id']}/accept"
        assert test_client.post(url, json={"who": "ann"}).status_code == 401
        bearer = {"Authorization": "Bearer s3cret"}
        assert (
            test_client.post(url, json={"who": "ann"}, headers=bearer).status_code
            == 201
        )


def test_the_stream_says_when_an_acceptance_lands(client):
    test_client, _, _ = client
    app = test_client.app.app  # (inside the token gate)
    broadcaster = app.state.broadcaster
    before = broadcaster.store.version()
    event = _new_state(test_client)
    test_client.post(f"/api/events/{event['id']}/accept", json={"who": "ann"})
    after = broadcaster.store.version()
    assert (before[4], after[4]) == (-1, 1)  # no table yet, then one request
    assert '"last_acceptance"' in broadcaster.message()
