"""Load on the dashboard: 20 concurrent clients on loopback (each polling the
API and holding a server-sent-event stream) while ``watch`` writes, for a
bounded time: no error, every stream gets updates, the server's memory stays
flat (after the first half, which fills the thread pool and caches).
``FAULTWATCH_LOAD_SECONDS`` sets the duration (12 s here; ``make
test-live`` runs the issue's 60 s)."""

from __future__ import annotations

import os
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx2
import numpy as np
import pandas as pd
import pytest

from faultwatch import PCAMonitor
from faultwatch.io import save_model

CLIENTS = 20
SECONDS = float(os.environ.get("FAULTWATCH_LOAD_SECONDS", "12"))
NAMES = ["a", "b", "c", "d", "e"]


def _rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError("no VmRSS")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _block(rng: np.random.Generator, n: int, start: int) -> pd.DataFrame:
    X = rng.normal(size=(n, 2)) @ np.random.default_rng(5).normal(size=(2, 5))
    frame = pd.DataFrame(X + 0.3 * rng.normal(size=(n, 5)), columns=NAMES)
    frame.insert(0, "time", (start + np.arange(n)) * 0.01)
    if start % 4000 == 2000:  # an occasional fault: events appear during the load
        frame.loc[100:160, "c"] += 8.0
    return frame


@pytest.mark.slow
def test_twenty_clients_no_errors_and_flat_memory(tmp_path):
    rng = np.random.default_rng(0)
    train = _block(rng, 1000, 0).drop(columns="time")
    save_model(tmp_path / "model.json", PCAMonitor(n_components=2).fit(train))
    data = tmp_path / "live.csv"
    _block(rng, 500, 0).to_csv(data, index=False)
    db = tmp_path / "alarms.sqlite"
    port = _free_port()
    cli = [sys.executable, "-m", "faultwatch.cli"]
    watch = subprocess.Popen(
        [
            *cli,
            "watch",
            str(tmp_path / "model.json"),
            *("--input", str(data), "--alarms", str(db), "--follow"),
            *("--checkpoint-seconds", "0.5"),
        ],
        stderr=subprocess.DEVNULL,
    )
    serve_log = open(tmp_path / "serve.log", "w")
    serve = subprocess.Popen(
        [*cli, "serve", "--alarms", str(db), "--port", str(port)],
        stdout=serve_log,
        stderr=subprocess.STDOUT,
    )
    stop = threading.Event()
    errors: list[str] = []
    requests = [0] * CLIENTS
    updates = [0] * CLIENTS
    base = f"http://127.0.0.1:{port}"

    def writer() -> None:
        start = 500
        while not stop.is_set():
            with open(data, "a") as handle:
                _block(rng, 200, start).to_csv(handle, index=False, header=False)
            start += 200
            time.sleep(0.1)  # 2000 rows/s

    def poller(k: int) -> None:
        last = -1
        with httpx2.Client(base_url=base, timeout=10) as client:
            while not stop.is_set():
                try:
                    for url in (
                        f"/api/samples?since_row={last}",
                        "/api/events?limit=50",
                        "/api/status",
                        "/",
                    ):
                        response = client.get(url)
                        requests[k] += 1
                        if response.status_code != 200:
                            errors.append(f"{url}: {response.status_code}")
                        elif url.startswith("/api/samples"):
                            rows = response.json()["row"]
                            last = rows[-1] if rows else last
                except httpx2.HTTPError as exc:
                    errors.append(f"client {k}: {exc!r}")
                time.sleep(0.05)

    def listener(k: int) -> None:
        try:
            with (
                httpx2.Client(base_url=base, timeout=30) as client,
                client.stream("GET", "/api/stream") as stream,
            ):
                for line in stream.iter_lines():
                    if line.startswith("event: update"):
                        updates[k] += 1
                    if stop.is_set():
                        return
        except httpx2.HTTPError as exc:
            if not stop.is_set():
                errors.append(f"stream {k}: {exc!r}")

    threads: list[threading.Thread] = []
    try:
        deadline = time.monotonic() + 20
        while "dashboard on" not in (tmp_path / "serve.log").read_text():
            assert time.monotonic() < deadline and serve.poll() is None
            time.sleep(0.05)
        threads = [threading.Thread(target=writer)]
        threads += [threading.Thread(target=poller, args=(k,)) for k in range(CLIENTS)]
        threads += [
            threading.Thread(target=listener, args=(k,), daemon=True)
            for k in range(CLIENTS)
        ]
        for thread in threads:
            thread.start()
        # warm-up is a condition, not a time: every client served and every stream
        # updated a few times (the thread pool and caches have filled), however
        # busy the machine is; only then is memory sampled
        deadline = time.monotonic() + 120
        while min(requests) < 8 or min(updates) < 2:
            assert time.monotonic() < deadline, (requests, updates, errors)
            assert serve.poll() is None and not errors, errors
            time.sleep(0.1)
        # ... and the server's memory has settled: within 1 MiB over 3 s (a leak
        # never settles: then the window below starts at the deadline and fails)
        settled: list[int] = []
        while time.monotonic() < deadline and (
            len(settled) < 6 or max(settled[-6:]) - min(settled[-6:]) > 1024
        ):
            time.sleep(0.5)
            settled.append(_rss_kib(serve.pid))
        served = sum(requests)
        rss = []
        for _ in range(12):
            time.sleep(SECONDS / 12)
            rss.append(_rss_kib(serve.pid))
    finally:
        stop.set()
        for thread in threads:
            if not thread.daemon:
                thread.join(15)
        for process in (watch, serve):
            process.send_signal(signal.SIGTERM)
        watch.wait(15)
        serve.wait(15)
        serve_log.close()
    total = sum(requests) - served
    print(
        f"{CLIENTS} clients for {SECONDS:g} s after warm-up: {total} requests "
        f"({total / SECONDS:.0f}/s), {sum(updates)} stream updates in all, "
        f"server RSS {rss[0] / 1024:.1f} -> {rss[-1] / 1024:.1f} MiB "
        f"(every {SECONDS / 12:g} s: {[round(r / 1024, 1) for r in rss]})"
    )
    assert errors == []
    assert total >= CLIENTS  # the clients were served throughout the window
    # flat: after the warm-up, the median of the last four samples within 4 MiB
    # of the first four while the file grows by 2000 rows/s (a leak grows with it)
    assert statistics.median(rss[-4:]) - statistics.median(rss[:4]) < 4 * 1024
    assert max(rss) < 100 * 1024
    assert serve.returncode == 0
