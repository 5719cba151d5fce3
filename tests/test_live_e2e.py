"""Live chain end to end: simulated OPC UA plant -> ``watch`` -> ``serve``.

- the issue's acceptance: a sensor-bias fault at 10 s on the simulated motor
  (real time) is recorded as an alarm event within 15 s of its start, and
  ``GET /`` lists it;
- the plant server going away and coming back: ``watch`` reconnects, records
  the outage as a data-quality event, and resumes from its checkpoint;
- the OPC UA source on its own: browse names, a map file, wrong maps;
- the page in headless Chromium (Playwright, Debian's chromium): the chart
  advances, the alarm appears within seconds of the fault, the blamed variable
  is shown, the event is acknowledged; screenshots are saved;
- a new operating state in Chromium: listed, its moved tag named, "accept as
  normal" asked from the page and the watcher's answer shown live.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import httpx2
import pytest

from faultwatch.cli import main as cli_main

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Process:
    """A ``faultwatch`` command in a subprocess, its output in a log file."""

    def __init__(self, argv: list[str], log: Path) -> None:
        self.log = log
        self.handle = open(log, "w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "faultwatch.cli", *argv],
            stdout=self.handle,
            stderr=subprocess.STDOUT,
            text=True,
        )

    def output(self) -> str:
        return self.log.read_text()

    def wait_for(self, text: str, timeout: float = 30.0) -> float:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.output():
                return time.monotonic()
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"{text!r} not seen in {self.log}:\n{self.output()}")

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 15.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.handle.close()
        return self.proc.returncode


@pytest.fixture
def processes():
    started: list[Process] = []

    def start(argv: list[str], log: Path) -> Process:
        process = Process(argv, log)
        started.append(process)
        return process

    yield start
    for process in reversed(started):
        process.stop()


@pytest.fixture(scope="module")
def motor_model(tmp_path_factory) -> Path:
    """A Kalman model of the motor, fitted on three short fault-free runs."""
    from faultwatch import plants as P

    folder = tmp_path_factory.mktemp("live-model")
    paths = []
    profiles = [
        P.constant(1112.0),
        P.breakpoints([(0, 900.0), (4, 1300.0), (8, 1000.0)]),
        P.breakpoints([(0, 1200.0), (3, 700.0), (7, 1440.0)]),
    ]
    for k, profile in enumerate(profiles):
        run = P.simulate(
            P.DCMotor(), 12.0, setpoint=profile, rng=k + 1, initial="steady"
        )
        paths.append(str(folder / f"run{k}.csv"))
        run.data.to_csv(paths[-1], index=False)
    model = folder / "motor.json"
    argv = ["fit", *paths, "--commands", "u_cmd", "--exclude", "setpoint"]
    assert cli_main([*argv, "-o", str(model)]) == 0
    return model


def query(db: Path, sql: str, params: tuple = ()) -> list[tuple]:
    if not db.exists():
        return []
    with sqlite3.connect(db, timeout=5) as con:
        try:
            return con.execute(sql, params).fetchall()
        except sqlite3.OperationalError:  # tables not created yet
            return []


def rows_scored(db: Path) -> int:
    got = query(db, "SELECT rows_scored FROM watch_state")
    return got[0][0] if got else 0


def wait_until(condition, timeout: float, step: float = 0.1):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(step)
    return condition()


def plant_argv(port: int, *extra: str) -> list[str]:
    return ["simulate", "motor", "--serve", "opcua", "--port", str(port), *extra]


@pytest.mark.slow
def test_acceptance_fault_recorded_within_15_s_and_listed(
    motor_model, processes, tmp_path
):
    plant_port, web_port = free_port(), free_port()
    db = tmp_path / "a.sqlite"
    # watch and serve first (watch waits for its server), then the plant: the
    # order does not matter, and a slow start of watch cannot miss the fault
    watch = processes(
        [
            "watch",
            str(motor_model),
            "--input",
            f"opc.tcp://127.0.0.1:{plant_port}",
            "--alarms",
            str(db),
        ],
        tmp_path / "watch.log",
    )
    serve = processes(
        ["serve", "--alarms", str(db), "--port", str(web_port)], tmp_path / "serve.log"
    )
    serve.wait_for("dashboard on")
    plant = processes(
        plant_argv(
            plant_port, "--duration", "40", "--fault", "sensor-bias:speed@10+5=50"
        ),
        tmp_path / "plant.log",
    )
    started = plant.wait_for("OPC UA server on")
    fault_sql = "SELECT id, start_time, top_variables FROM events WHERE kind = 'fault'"
    events = wait_until(
        lambda: query(db, fault_sql), timeout=started + 27 - time.monotonic()
    )
    recorded = time.monotonic()
    assert events, watch.output()
    latency = recorded - (started + 10.0)
    print(f"alarm event recorded {latency:.1f} s after the fault started")
    assert 0 < latency < 15.0
    assert json.loads(events[0][2])[0][0] == "speed"  # the biased sensor to blame
    page = httpx2.get(f"http://127.0.0.1:{web_port}/", timeout=10)
    assert page.status_code == 200
    assert f'<tr data-id="{events[0][0]}" class="kind-fault">' in page.text
    assert "speed" in page.text
    # nothing before the fault: the one fault event starts after 10 s of plant time
    assert len(events) == 1
    assert rows_scored(db) > 1500
    assert watch.proc.poll() is None


@pytest.mark.slow
def test_outage_is_a_data_quality_event_and_watch_resumes(
    motor_model, processes, tmp_path
):
    port = free_port()
    db = tmp_path / "alarms.sqlite"
    argv = ["--duration", "30"]  # real time: the restarted plant's clock goes on
    plant = processes(plant_argv(port, *argv), tmp_path / "plant1.log")
    plant.wait_for("OPC UA server on")
    watch_argv = [
        "watch",
        str(motor_model),
        "--input",
        f"opc.tcp://127.0.0.1:{port}",
        "--alarms",
        str(db),
    ]
    watch = processes(watch_argv, tmp_path / "watch1.log")
    assert wait_until(lambda: rows_scored(db) > 400, 20), watch.output()
    plant.stop()
    assert wait_until(lambda: "connection lost" in watch.output(), 10), watch.output()
    time.sleep(2.0)
    before = rows_scored(db)
    plant = processes(plant_argv(port, *argv), tmp_path / "plant2.log")
    plant.wait_for("OPC UA server on")
    outage_sql = (
        "SELECT statistic, peak, start_time, end_time FROM events "
        "WHERE kind = 'data-quality'"
    )
    outages = wait_until(lambda: query(db, outage_sql), 20)
    assert outages, watch.output()
    statistic, seconds, start_time, end_time = outages[0]
    assert statistic == "outage"
    assert seconds >= 2.0 and start_time < end_time
    assert wait_until(lambda: rows_scored(db) > before + 400, 20), watch.output()
    assert watch.stop() == 0
    assert query(db, "SELECT COUNT(*) FROM events WHERE kind = 'fault'") == [(0,)]
    # a restart resumes the detector from the checkpoint and reads on from "now"
    checkpoint = rows_scored(db)
    watch = processes(watch_argv, tmp_path / "watch2.log")
    watch.wait_for(f"resuming after {checkpoint} scored row(s)")
    assert wait_until(lambda: rows_scored(db) > checkpoint + 400, 20), watch.output()
    assert watch.stop() == 0
    samples = query(db, 'SELECT MAX("row"), COUNT(*) FROM samples')[0]
    assert samples[0] == rows_scored(db) - 1  # committed with the checkpoint


@pytest.fixture(scope="module")
def plant_server(tmp_path_factory):
    port = free_port()
    log = tmp_path_factory.mktemp("plant") / "plant.log"
    plant = Process(plant_argv(port, "--duration", "120"), log)
    try:
        plant.wait_for("OPC UA server on")
        yield f"opc.tcp://127.0.0.1:{port}"
    finally:
        plant.stop()


def _read_rows(source, n: int, timeout: float = 10.0) -> list[list[str]]:
    lines: list[bytes] = []
    deadline = time.monotonic() + timeout
    while len(lines) < n + 1 and time.monotonic() < deadline:
        lines.extend(source.read(n + 1 - len(lines)))
    return [line.decode().strip().split(",") for line in lines]


@pytest.mark.parametrize("how", ["browse", "yaml", "json"])
def test_opcua_source_rows_by_browse_name_or_map(plant_server, tmp_path, how):
    from faultwatch.live.sources import open_source

    names = ["u_cmd", "speed", "current"]
    map_path = None
    mapping = {name: f"ns=2;s=motor.{name}" for name in names}
    if how == "yaml":
        map_path = tmp_path / "map.yaml"
        map_path.write_text(
            "# model variable: OPC UA node id\n"
            + "".join(f"{k}: ns=2;s=motor.{k}\n" for k in names)
        )
    elif how == "json":
        map_path = tmp_path / "map.json"
        map_path.write_text(json.dumps({"variables": mapping}))
    source = open_source(plant_server, names, map_path=map_path, poll=0.2)
    try:
        rows = _read_rows(source, 100)
    finally:
        source.close()
    assert rows[0] == ["time", *names]
    body = rows[1:]
    assert len(body) == 100
    assert all(len(row) == 4 and all(row) for row in body)  # complete rows
    times = [row[0] for row in body]
    assert times == sorted(times) and len(set(times)) == len(times)
    speeds = [float(row[2]) for row in body]
    assert 1000 < sum(speeds) / len(speeds) < 1200  # rpm near the set-point 1112


def test_opcua_source_wrong_maps_are_one_line_errors(plant_server, tmp_path, capsys):
    from faultwatch.exceptions import DataError
    from faultwatch.live.sources import open_source

    with pytest.raises(DataError, match=r"no variable with browse name \['torque'\]"):
        open_source(plant_server, ["speed", "torque"], poll=0.2)
    bad = tmp_path / "bad.yaml"
    bad.write_text("speed: ns=2;s=motor.nothing\n")
    with pytest.raises(DataError, match=r"motor\.nothing"):
        open_source(plant_server, ["speed"], map_path=bad, poll=0.2)
    bad.write_text("speed: [1, 2\n")
    with pytest.raises(DataError, match="cannot be read as a map file"):
        open_source(plant_server, ["speed"], map_path=bad, poll=0.2)
    bad.write_text("torque: ns=2;s=motor.speed\n")
    with pytest.raises(DataError, match=r"\['torque'\] are not variables of the model"):
        open_source(plant_server, ["speed"], map_path=bad, poll=0.2)


def _chromium_or_skip() -> None:
    if not Path(CHROMIUM).exists():
        if os.environ.get("CI"):
            pytest.fail(f"{CHROMIUM} is missing; .ci/run installs Debian's chromium")
        pytest.skip(f"{CHROMIUM} is not installed (apt-get install chromium)")


@pytest.mark.slow
def test_dashboard_in_chromium(motor_model, processes, tmp_path):
    _chromium_or_skip()
    from playwright.sync_api import sync_playwright

    plant_port, web_port = free_port(), free_port()
    db = tmp_path / "alarms.sqlite"
    watch = processes(
        [
            "watch",
            str(motor_model),
            "--input",
            f"opc.tcp://127.0.0.1:{plant_port}",
            "--alarms",
            str(db),
        ],
        tmp_path / "watch.log",
    )
    serve = processes(
        ["serve", "--alarms", str(db), "--port", str(web_port)], tmp_path / "serve.log"
    )
    serve.wait_for("dashboard on")
    plant = processes(
        plant_argv(
            plant_port,
            "--duration",
            "60",
            "--speed",
            "2",
            "--fault",
            "sensor-bias:speed@16+4=50",
        ),
        tmp_path / "plant.log",
    )
    started = plant.wait_for("OPC UA server on")
    fault_at = started + 16.0 / 2  # wall clock, at speed 2
    assert wait_until(lambda: rows_scored(db) > 0, 8), watch.output()
    assert time.monotonic() < fault_at - 1, "watch connected too late"
    shots = tmp_path / "screenshots"
    shots.mkdir()
    errors: list[str] = []
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=CHROMIUM, args=CHROMIUM_ARGS
        )
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 1000})
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            page.goto(f"http://127.0.0.1:{web_port}/")
            # (the page's CSP forbids eval, so no wait_for_function: poll instead)
            page.wait_for_selector("#link.on")

            def newest() -> int:
                return int(page.locator("#last-sample").get_attribute("data-row") or -1)

            # the live chart advances
            assert wait_until(lambda: newest() > 50, 15), page.content()
            first = newest()
            assert page.locator("#chart canvas").count() == 1
            assert wait_until(lambda: newest() > first + 100, 10)
            # the alarm: the open-event banner, then the closed event in the list
            page.wait_for_selector("#banner:not([hidden])", timeout=15000)
            seen_open = time.monotonic() - fault_at
            page.screenshot(path=shots / "alarm-open.png", full_page=True)
            row = page.wait_for_selector("#events tr.kind-fault", timeout=15000)
            seen_event = time.monotonic() - fault_at
            print(f"banner {seen_open:.1f} s, event row {seen_event:.1f} s after fault")
            # bounded, not timed: a loaded machine (CI on 2 busy cores) took
            # 6.5 s for what takes 1-3 s on a quiet one; the same bound as the
            # watcher's own record of the event above
            assert seen_open < 15.0
            assert seen_event < 15.0 + 2.0  # the 4 s fault lasts 2 s of wall time
            row.click()
            page.wait_for_selector("#detail:not([hidden]) #blame .bar")
            assert page.locator("#blame .bar .name").first.text_content() == "speed"
            assert page.locator("#signals canvas").count() == 3  # u_cmd, speed, current
            page.fill("#ack-who", "operator 1")
            page.fill("#ack-comment", "speed sensor checked <b>bias</b>")
            page.click("#ack-button")
            page.wait_for_selector("#acks li:has-text('operator 1')")
            assert "<b>bias</b>" in page.locator("#acks").text_content()  # escaped
            page.screenshot(path=shots / "event-acknowledged.png", full_page=True)
        finally:
            browser.close()
    assert errors == []
    acks = query(db, "SELECT who, comment FROM acknowledgements")
    assert acks == [("operator 1", "speed sensor checked <b>bias</b>")]
    assert (shots / "alarm-open.png").stat().st_size > 10_000
    target = os.environ.get("FAULTWATCH_SCREENSHOTS")
    if target:  # docs/live.md's pictures: FAULTWATCH_SCREENSHOTS=docs/images
        for shot in shots.iterdir():
            shutil.copy(shot, Path(target) / f"live-{shot.name}")


def test_opcua_rows_are_assembled_by_source_timestamp():
    """Values sharing a timestamp make a row; a row missing a value is passed on
    with an empty cell once a later row is complete, or when too many wait."""
    from datetime import datetime, timedelta

    from faultwatch.live.sources import OpcUaSource

    source = OpcUaSource("opc.tcp://127.0.0.1:1", ["a", "b"], poll=0.01)
    t0 = datetime(2026, 1, 1)
    stamps = [t0 + timedelta(milliseconds=5 * k) for k in range(4)]
    source._receive("a", stamps[0], 1.0)
    source._receive("a", stamps[1], 2.0)  # b of row 1 never comes
    source._receive("a", stamps[2], 3.0)
    assert source.read(10) == [b"time,a,b\n"]  # the header first
    assert source.read(10) == []  # nothing complete yet
    source._receive("b", stamps[0], 10.0)
    source._receive("b", stamps[2], 30.0)
    assert source.read(10) == [
        b"2026-01-01T00:00:00.000000,1.0,10.0\n",
        b"2026-01-01T00:00:00.005000,2.0,\n",
        b"2026-01-01T00:00:00.010000,3.0,30.0\n",
    ]
    source.max_pending = 4
    for k in range(6):  # only 'a' arrives: the oldest half goes on incomplete
        source._receive("a", t0 + timedelta(seconds=1 + k), float(k))
    lines = source.read(10)
    assert [line.split(b",")[1] for line in lines] == [b"0.0", b"1.0"]
    assert all(line.endswith(b",\n") for line in lines)


def _stepped_rows(n: int, seed: int, step: bool = True):
    """Three noise tags; 'a' moves by 8 training sd at row 200 and stays."""
    import numpy as np
    import pandas as pd

    X = np.random.default_rng(seed).normal(size=(n, 3))
    if step:
        X[200:, 0] += 8.0
    frame = pd.DataFrame(X, columns=["a", "b", "c"])
    frame.insert(0, "time", pd.date_range("2026-01-01", periods=n, freq="s"))
    return frame


@pytest.mark.slow
def test_accept_a_new_operating_state_in_chromium(processes, tmp_path):
    """The page names a new operating state, "accept as normal" is asked from
    it, and the watcher's answer (applied at its next commit) appears live."""
    _chromium_or_skip()
    from playwright.sync_api import sync_playwright

    from faultwatch import PCAMonitor
    from faultwatch.io import save_model
    from faultwatch.operating import OperatingReference
    from faultwatch.watch import Watcher

    train = _stepped_rows(600, 0, step=False).drop(columns="time")
    reference = OperatingReference.from_training([train], window=40)
    model = tmp_path / "model.json"
    save_model(
        model,
        PCAMonitor(n_components=2).fit(train),
        time_column="time",
        reading={"operating": reference.to_dict()},
    )
    data, db = tmp_path / "live.csv", tmp_path / "alarms.sqlite"
    _stepped_rows(500, 1).to_csv(data, index=False)
    Watcher(model, str(data), db, off_delay=20, log=lambda _: None).run()
    web_port = free_port()
    serve = processes(
        ["serve", "--alarms", str(db), "--port", str(web_port)], tmp_path / "serve.log"
    )
    serve.wait_for("dashboard on")
    errors: list[str] = []
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=CHROMIUM, args=CHROMIUM_ARGS
        )
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 1000})
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            page.goto(f"http://127.0.0.1:{web_port}/")
            page.wait_for_selector("#link.on")
            row = page.wait_for_selector("#events tr.kind-new-operating-state")
            assert "new operating state?" in row.text_content()
            row.click()
            page.wait_for_selector("#new-state:not([hidden])")
            text = page.locator("#new-state-text").text_content()
            assert "levels of a (+" in text and "sensor bias" in text
            page.fill("#accept-who", "operator 1")
            page.fill("#accept-comment", "new load <b>normal</b>")
            page.click("#accept-button")
            page.wait_for_selector("#acceptances li:has-text('pending')")
            assert "<b>normal</b>" in page.locator("#acceptances").text_content()
            # the watcher resumes, applies it at its next commit; the page follows
            _stepped_rows(700, 1).to_csv(data, index=False)
            Watcher(model, str(data), db, off_delay=20, log=lambda _: None).run()
            page.wait_for_selector("#acceptances li:has-text('accepted at')")
            assert "reference moved: a +" in page.locator("#acceptances").text_content()
            page.wait_for_selector(
                "#events tr.kind-new-operating-state:has-text('accepted')"
            )
            page.screenshot(path=tmp_path / "state-accepted.png", full_page=True)
        finally:
            browser.close()
    assert errors == []
    assert query(db, "SELECT who, outcome FROM state_acceptances") == [
        ("operator 1", "applied")
    ]
