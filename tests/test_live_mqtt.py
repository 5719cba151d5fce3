"""``watch --input mqtt://HOST:PORT/TOPIC`` against a real broker (Debian's
mosquitto on loopback, started here): JSON rows scored, a fault found and
blamed, a bad payload recorded, the broker restarted (an outage event)."""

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

import numpy as np
import pandas as pd
import pytest

from faultwatch import PCAMonitor
from faultwatch.io import save_model

NAMES = ["a", "b", "c", "d"]


def _mosquitto() -> str:
    found = shutil.which("mosquitto") or (
        "/usr/sbin/mosquitto" if Path("/usr/sbin/mosquitto").exists() else None
    )
    if found is None:
        if os.environ.get("CI"):
            pytest.fail("mosquitto is missing; .ci/run installs Debian's mosquitto")
        pytest.skip("mosquitto is not installed (apt-get install mosquitto)")
    return found


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Broker:
    def __init__(self, folder: Path, port: int) -> None:
        self.config = folder / "mosquitto.conf"
        self.config.write_text(
            f"listener {port} 127.0.0.1\nallow_anonymous true\npersistence false\n"
        )
        self.port = port
        self.log = open(folder / "mosquitto.log", "a")
        self.proc: subprocess.Popen | None = None

    def start(self) -> None:
        self.proc = subprocess.Popen(
            [_mosquitto(), "-c", str(self.config)],
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", self.port)) == 0:
                    return
            time.sleep(0.05)
        raise AssertionError("mosquitto did not start")

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(10)


def _publish(port: int, topic: str, payloads: list[bytes]) -> None:
    import paho.mqtt.client as mqtt

    client = mqtt.Client(callback_api_version=mqtt.CallbackAPIVersion.VERSION2)
    client.connect("127.0.0.1", port)
    client.loop_start()
    try:
        for payload in payloads:
            client.publish(topic, payload, qos=1).wait_for_publish(5)
    finally:
        client.disconnect()
        client.loop_stop()


def _rows(n: int, seed: int, start: float, fault=None) -> list[dict]:
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, 2)) @ np.random.default_rng(3).normal(size=(2, 4))
    X += 0.3 * rng.normal(size=(n, 4))
    if fault is not None:
        X[fault[0] : fault[1], 2] += 12.0
    times = pd.Timestamp(start, unit="s") + pd.to_timedelta(np.arange(n) * 100, "ms")
    return [
        {
            "time": t.isoformat(timespec="milliseconds"),
            **dict(zip(NAMES, map(float, x), strict=True)),
        }
        for t, x in zip(times, X, strict=True)
    ]


def _query(db: Path, sql: str) -> list[tuple]:
    try:
        with sqlite3.connect(db, timeout=5) as con:
            return con.execute(sql).fetchall()
    except sqlite3.OperationalError:
        return []


def _wait(condition, timeout: float):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not condition():
        time.sleep(0.1)
    return condition()


@pytest.mark.slow
def test_watch_reads_mqtt_json_and_survives_a_broker_restart(tmp_path):
    _mosquitto()
    rng = np.random.default_rng(1)
    train = pd.DataFrame(
        rng.normal(size=(800, 2)) @ np.random.default_rng(3).normal(size=(2, 4))
        + 0.3 * rng.normal(size=(800, 4)),
        columns=NAMES,
    )
    save_model(tmp_path / "model.json", PCAMonitor(n_components=2).fit(train))
    port = _free_port()
    broker = Broker(tmp_path, port)
    broker.start()
    db = tmp_path / "alarms.sqlite"
    log = open(tmp_path / "watch.log", "w")
    watch = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "faultwatch.cli",
            "watch",
            str(tmp_path / "model.json"),
            "--input",
            f"mqtt://127.0.0.1:{port}/plant/line1",
            "--alarms",
            str(db),
            "--on-delay",
            "2",
            "--off-delay",
            "10",
        ],
        stdout=log,
        stderr=subprocess.STDOUT,
    )

    def output() -> str:
        return (tmp_path / "watch.log").read_text()

    try:
        assert _wait(lambda: _query(db, "SELECT 1 FROM watch_state"), 15), output()
        rows = _rows(600, 2, start=1.8e9, fault=(400, 460))
        batches = [rows[k : min(k + 50, 590)] for k in range(0, 590, 50)]
        payloads = [json.dumps(batch).encode() for batch in batches]
        payloads += [json.dumps(row).encode() for row in rows[590:]]  # single rows
        payloads.append(b"not json")
        _publish(port, "plant/line1", payloads)
        scored = "SELECT rows_scored FROM watch_state"
        assert _wait(lambda: _query(db, scored) == [(600,)], 15), output()
        events = _query(
            db, "SELECT start, top_variables FROM events WHERE kind = 'fault'"
        )
        assert len(events) == 1 and 400 <= events[0][0] <= 403, events
        assert json.loads(events[0][1])[0][0] == "c"
        assert len(_query(db, "SELECT reason FROM bad_rows")) == 1

        broker.stop()
        assert _wait(lambda: "connection lost" in output(), 15), output()
        time.sleep(1.0)
        broker.start()
        time.sleep(2.5)  # paho's back-off (1 s, then 2 s) brings it back
        more = _rows(100, 4, start=1.8e9 + 100)
        _publish(port, "plant/line1", [json.dumps(more).encode()])
        assert _wait(lambda: _query(db, scored) == [(700,)], 15), output()
        outage = "SELECT statistic, peak FROM events WHERE kind = 'data-quality'"
        outages = _wait(lambda: _query(db, outage), 5)
        assert outages and outages[0][0] == "outage" and outages[0][1] >= 1.0, output()
    finally:
        if watch.poll() is None:
            watch.send_signal(signal.SIGTERM)
        assert watch.wait(15) == 0, output()
        log.close()
        broker.stop()
        broker.log.close()
