"""``faultwatch watch``: monitor a growing CSV (or standard input) as rows arrive.

Rows are scored with :class:`faultwatch.streaming.OnlineMonitor`. Alarm events
(with the top variables by reconstruction-based contribution) and rejected rows
go to an SQLite database; per-row results optionally to a CSV file (the columns
of ``faultwatch monitor``).

Crash safety. The database is the authority: the monitor's checkpoint (rows
scored, the byte offset reached in the input, the lines consumed, the length of
the ``--out`` file, the detector state and the open event) is written in the
**same transaction** as the events and bad rows found since the previous
checkpoint. The ``--out`` file is flushed and fsynced before that transaction.
After ``kill -9`` a restart with the same arguments reads the checkpoint,
truncates ``--out`` to the recorded length, seeks the input to the recorded
offset (or skips the recorded number of lines of standard input) and goes on:
no event is lost or written twice and no row is scored twice. ``--checkpoint``
also writes the checkpoint as JSON (atomically, write-to-temp + ``os.replace``)
after each commit, for inspection or for :meth:`OnlineMonitor.restore`.

SIGINT and SIGTERM stop the watcher after the current batch: results are
flushed, a final checkpoint is committed, and an event still open stays open in
the checkpoint (the handlers are installed by the command,
:func:`faultwatch.cli.watch.run_watch`, which sets :attr:`Watcher.stop_requested`).

This module holds the library-level logic (:class:`Watcher`, the line source, the
SQLite schema); the ``watch`` command's parser and handler are in
:mod:`faultwatch.cli.watch`, and its error output is the CLI's single handler.
``add_parser``, ``run_watch`` and ``main`` are still reachable here for one
release (deprecated location).

Rows are read and checked as every table is (:func:`faultwatch.io.check_block`);
a bad row (wrong field count, non-numeric, missing or infinite value, a time that
is not a time or goes backwards) is recorded with its reason and skipped. The
field separator is sniffed from the header (``,``, ``;`` or tab) unless ``--sep``
gives it.

May import: the standard library, numpy, pandas, :mod:`faultwatch.exceptions`,
:mod:`faultwatch.io`, :mod:`faultwatch.streaming`, :mod:`faultwatch.wavelets`;
never :mod:`faultwatch.cli` (except the deprecated aliases above, on first use).
"""

from __future__ import annotations

import csv
import io
import json
import os
import select
import sqlite3
import sys
import time as _time
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from .exceptions import DataError
from .io import TimeMark, check_block, resolve_columns, sniff_separator

if TYPE_CHECKING:
    import argparse

__all__ = ["Watcher"]

_SCHEMA = """
CREATE TABLE IF NOT EXISTS events (
    id INTEGER PRIMARY KEY,
    start INTEGER NOT NULL,
    "end" INTEGER NOT NULL,
    start_time TEXT,
    end_time TEXT,
    statistic TEXT NOT NULL,
    peak REAL,
    peak_row INTEGER,
    n_rows INTEGER NOT NULL,
    blame TEXT,
    top_variables TEXT
);
CREATE TABLE IF NOT EXISTS bad_rows (
    id INTEGER PRIMARY KEY,
    line INTEGER NOT NULL,
    reason TEXT NOT NULL,
    text TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS watch_state (
    id INTEGER PRIMARY KEY CHECK (id = 1),
    rows_scored INTEGER NOT NULL,
    lines_consumed INTEGER NOT NULL,
    input_offset INTEGER NOT NULL,
    out_offset INTEGER NOT NULL,
    last_time REAL,
    monitor_state TEXT NOT NULL,
    updated_at TEXT NOT NULL
);
"""


def _log(message: str) -> None:
    print(f"faultwatch watch: {message}", file=sys.stderr, flush=True)


class _LineSource:
    """Complete lines from a file descriptor, with byte offsets; never blocks long."""

    def __init__(self, fd: int, *, regular: bool, follow: bool, poll: float) -> None:
        self.fd = fd
        self.regular = regular
        self.follow = follow
        self.poll = poll
        self.buffer = b""
        self.closed = False  # no more data will come

    def read(self, max_lines: int) -> list[bytes]:
        """Up to ``max_lines`` complete lines (with their newline); [] if none now."""
        lines: list[bytes] = []
        while len(lines) < max_lines:
            cut = self.buffer.find(b"\n")
            if cut >= 0:
                lines.append(self.buffer[: cut + 1])
                self.buffer = self.buffer[cut + 1 :]
                continue
            if self.closed:
                break
            if not self.regular:
                ready, _, _ = select.select(
                    [self.fd], [], [], 0 if lines else self.poll
                )
                if not ready:
                    break
            chunk = os.read(self.fd, 1 << 16)
            if chunk:
                self.buffer += chunk
                continue
            # end of file (for now)
            if self.regular and self.follow:
                break
            self.closed = True
            if self.buffer:  # a last line without newline
                lines.append(self.buffer)
                self.buffer = b""
        return lines


class Watcher:
    """The state machine behind ``faultwatch watch`` (see the module docstring).

    Parameters
    ----------
    args : argparse.Namespace
        Parsed arguments of the ``watch`` command.
    """

    def __init__(self, args: argparse.Namespace) -> None:
        from .io import load_model
        from .streaming import OnlineMonitor

        self.args = args
        saved = load_model(args.model)
        self.excluded = set((saved.metadata or {}).get("excluded_columns", []))
        from .wavelets import CausalWaveletDenoiser

        denoiser = None
        if (
            isinstance(saved.denoiser, CausalWaveletDenoiser)
            and not args.ignore_denoiser
        ):
            denoiser = saved.denoiser  # the model's own causal de-noiser
        elif saved.denoiser is not None and not args.ignore_denoiser:
            raise DataError(
                f"{args.model} de-noises with the offline WaveletDenoiser, which is "
                "not causal and cannot run on a stream. Fit with --denoise (causal), "
                "or pass --ignore-denoiser to monitor the raw rows."
            )
        if args.causal_denoiser:
            try:
                document = json.loads(Path(args.causal_denoiser).read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise DataError(
                    f"{args.causal_denoiser}: cannot be read ({exc})."
                ) from None
            denoiser = CausalWaveletDenoiser.from_dict(document)
        self.model = saved.monitor
        self.names = [str(v) for v in self.model.feature_names_in_]
        self.monitor = OnlineMonitor(
            self.model,
            threshold=args.threshold,
            window=args.window,
            adaptive_confidence=args.adaptive_confidence,
            alarm_rule=args.statistic,
            on_delay=args.on_delay,
            off_delay=args.off_delay,
            denoiser=denoiser,
            contributions=True,
            top=args.top,
        )
        self.stop_requested = False
        self.db = sqlite3.connect(args.alarms, isolation_level=None)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=FULL")
        self.db.executescript(_SCHEMA)
        self.pending_events: list[dict[str, Any]] = []
        self.pending_bad: list[tuple[int, str, str]] = []
        self.rows_since_commit = 0
        self.last_commit = _time.monotonic()
        self.n_events = 0
        self.n_bad = 0

    # -- checkpoint ----------------------------------------------------------------

    def _load(self) -> dict[str, Any] | None:
        row = self.db.execute(
            "SELECT rows_scored, lines_consumed, input_offset, out_offset, last_time, "
            "monitor_state FROM watch_state WHERE id = 1"
        ).fetchone()
        if row is None:
            return None
        keys = (
            "rows_scored",
            "lines_consumed",
            "input_offset",
            "out_offset",
            "last_time",
            "monitor_state",
        )
        return dict(zip(keys, row, strict=True))

    def _commit(self) -> None:
        """Flush --out, then commit events, bad rows and the checkpoint together."""
        if self.out is not None:
            self.out.flush()
            os.fsync(self.out.fileno())
            out_offset = self.out.tell()
        else:
            out_offset = 0
        state = self.monitor.state_dict()
        state_text = json.dumps(state, allow_nan=False)
        db = self.db
        db.execute("BEGIN IMMEDIATE")
        try:
            for event in self.pending_events:
                db.execute(
                    'INSERT INTO events (start, "end", start_time, end_time, '
                    "statistic, peak, peak_row, n_rows, blame, top_variables) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (
                        event["start"],
                        event["end"],
                        None
                        if event["start_time"] is None
                        else str(event["start_time"]),
                        None if event["end_time"] is None else str(event["end_time"]),
                        event["statistic"],
                        event["peak"],
                        event["peak_row"],
                        event["n_rows"],
                        event.get("blame"),
                        json.dumps(event.get("top")),
                    ),
                )
            db.executemany(
                "INSERT INTO bad_rows (line, reason, text) VALUES (?, ?, ?)",
                self.pending_bad,
            )
            db.execute(
                "INSERT OR REPLACE INTO watch_state (id, rows_scored, lines_consumed, "
                "input_offset, out_offset, last_time, monitor_state, updated_at) "
                "VALUES (1, ?, ?, ?, ?, ?, ?, ?)",
                (
                    self.monitor.n_rows,
                    self.lines_consumed,
                    self.input_offset,
                    out_offset,
                    self.last_time,
                    state_text,
                    datetime.now().isoformat(timespec="seconds"),
                ),
            )
            db.execute("COMMIT")
        except BaseException:
            db.execute("ROLLBACK")
            raise
        self.n_events += len(self.pending_events)
        self.n_bad += len(self.pending_bad)
        self.pending_events = []
        self.pending_bad = []
        self.rows_since_commit = 0
        self.last_commit = _time.monotonic()
        if self.args.checkpoint:
            target = Path(self.args.checkpoint)
            temporary = target.with_name(target.name + ".tmp")
            with open(temporary, "w") as handle:
                json.dump(
                    {
                        "rows_scored": self.monitor.n_rows,
                        "lines_consumed": self.lines_consumed,
                        "input_offset": self.input_offset,
                        "out_offset": out_offset,
                        "last_time": self.last_time,
                        "monitor": state,
                    },
                    handle,
                    allow_nan=False,
                )
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(temporary, target)

    # -- input ----------------------------------------------------------------------

    def _open_input(self, resume: dict[str, Any] | None) -> _LineSource:
        args = self.args
        if args.input == "-":
            fd = sys.stdin.fileno()
            regular = False
            self.input_name = "<stdin>"
        else:
            fd = os.open(args.input, os.O_RDONLY)
            regular = True
            self.input_name = args.input
        source = _LineSource(fd, regular=regular, follow=args.follow, poll=args.poll)
        header_line = self._read_header(source)
        self.header_bytes = len(header_line)
        self._set_columns(header_line.decode("utf-8", errors="replace"))
        self.input_offset = self.header_bytes
        self.lines_consumed = 0
        if resume is not None:
            if regular:
                size = os.fstat(fd).st_size
                if size < resume["input_offset"]:
                    raise DataError(
                        f"{args.input} is shorter ({size} bytes) than the checkpointed "
                        f"position ({resume['input_offset']}); was it truncated or "
                        "replaced? Start over with --reset."
                    )
                os.lseek(fd, resume["input_offset"], os.SEEK_SET)
                source.buffer = b""
            else:
                skip = resume["lines_consumed"]
                while skip > 0:
                    lines = source.read(min(skip, 65536))
                    if not lines:
                        if source.closed:
                            raise DataError(
                                "standard input ended before the checkpointed position "
                                f"({resume['lines_consumed']} lines); feed the "
                                "same data."
                            )
                        continue
                    skip -= len(lines)
            self.input_offset = resume["input_offset"]
            self.lines_consumed = resume["lines_consumed"]
        return source

    def _read_header(self, source: _LineSource) -> bytes:
        while True:
            lines = source.read(1)
            if lines:
                return lines[0]
            if source.closed:
                raise DataError(f"{self.input_name}: no header line (empty input).")
            if self.stop_requested:
                raise KeyboardInterrupt
            _time.sleep(source.poll)

    def _set_columns(self, header: str) -> None:
        """Resolve the header's columns (:func:`faultwatch.io.resolve_columns`)."""
        header = header.strip("\r\n").lstrip("\ufeff")
        self.sep = getattr(self.args, "sep", None) or sniff_separator([header])
        self.columns = [
            c.strip() for c in next(csv.reader([header], delimiter=self.sep))
        ]
        resolved = resolve_columns(
            self.columns,
            time_column=self.args.time_column,
            exclude=[c for c in self.columns if c in self.excluded],
            variables=self.names,
            source=self.input_name,
        )
        if resolved.extra and not self.args.ignore_extra:
            raise DataError(
                f"{self.input_name}: column(s) {resolved.extra} are not in the model. "
                "Pass --ignore-extra to leave them out."
            )
        self.n_fields = len(self.columns)
        self.time_name = resolved.time_name
        self.time_index = (
            None if self.time_name is None else self.columns.index(self.time_name)
        )

    def _parse(
        self, lines: list[bytes], first_line: int
    ) -> tuple[np.ndarray, list[str]]:
        """Good rows as an array, plus their time tokens; bad ones are recorded.

        A row with the wrong number of fields is bad here; the cells of the others
        are read as :func:`faultwatch.io.read_table` reads a file and checked by
        :func:`faultwatch.io.check_block` (the time against the last good row).
        """
        numbers: list[int] = []
        texts: list[str] = []
        for k, raw in enumerate(lines):
            text = raw.decode("utf-8", errors="replace").rstrip("\r\n")
            if not text.strip():
                continue
            n = len(next(csv.reader([text], delimiter=self.sep)))
            if n != self.n_fields:
                self._bad(first_line + k, f"{n} fields, expected {self.n_fields}", text)
                continue
            numbers.append(first_line + k)
            texts.append(text)
        if not texts:
            return np.empty((0, len(self.names))), []
        frame = pd.read_csv(
            io.StringIO("\n".join(texts)),
            sep=self.sep,
            header=None,
            names=self.columns,
            usecols=[
                *self.names,
                *([] if self.time_name is None else [self.time_name]),
            ],
            dtype=None if self.time_name is None else {self.time_name: str},
            skip_blank_lines=False,
        )
        if self.time_name is not None:
            frame[self.time_name] = frame[self.time_name].str.strip()
        last = (
            None
            if self.last_time is None
            else TimeMark(self.last_time, self.last_token)
        )
        check = check_block(
            frame,
            self.names,
            time_name=self.time_name,
            source=self.input_name,
            last_time=last,
        )
        for row, problem in check.row_problems().items():
            self._bad(numbers[row], check.reason(problem), texts[row])
        good = ~check.bad
        if check.last_time is not None:
            self.last_time, self.last_token = check.last_time
        times = [] if self.time_name is None else frame[self.time_name][good].tolist()
        return check.values[good], times

    def _bad(self, line_no: int, reason: str, text: str) -> None:
        """Log a bad row and keep it for the next commit."""
        _log(f"{self.input_name}: line {line_no}: bad row ({reason}): {text[:200]}")
        self.pending_bad.append((line_no, reason, text))

    # -- main loop --------------------------------------------------------------------

    def run(self) -> int:
        args = self.args
        if args.reset:
            self.db.execute("BEGIN IMMEDIATE")
            for table in ("events", "bad_rows", "watch_state"):
                self.db.execute(f"DELETE FROM {table}")
            self.db.execute("COMMIT")
        resume = self._load()
        self.last_time = None if resume is None else resume["last_time"]
        self.last_token = "" if self.last_time is None else repr(self.last_time)
        if resume is not None:
            self.monitor.load_state_dict(json.loads(resume["monitor_state"]))
            _log(
                f"resuming after {resume['rows_scored']} scored row(s) "
                f"({resume['lines_consumed']} line(s) read)"
            )
        source = self._open_input(resume)
        self.out = None
        self.out_header_pending = False
        if args.out:
            self._open_out(resume)
        if resume is None:
            self._commit()  # the starting point
        batch = max(1, args.batch_rows)
        while not self.stop_requested:
            lines = source.read(batch)
            if not lines:
                if source.closed:
                    break
                if self.rows_since_commit and (
                    _time.monotonic() - self.last_commit >= args.checkpoint_seconds
                ):
                    self._commit()
                if source.regular:
                    _time.sleep(args.poll)
                continue
            first_line = self.lines_consumed + 2  # 1-based, after the header
            X, times = self._parse(lines, first_line)
            self.lines_consumed += len(lines)
            self.input_offset += sum(len(line) for line in lines)
            if X.shape[0]:
                result = self.monitor.update(
                    X, time=times if self.time_index is not None else None
                )
                self.pending_events.extend(result.closed_events)
                if self.out is not None:
                    self._write_out(result, times)
                self.rows_since_commit += X.shape[0]
            if self.out is not None:
                self.out.flush()
            if (
                self.rows_since_commit >= args.checkpoint_every
                or (self.pending_bad and len(self.pending_bad) >= args.checkpoint_every)
                or _time.monotonic() - self.last_commit >= args.checkpoint_seconds
            ):
                self._commit()
        self._commit()
        still_open = self.monitor.open_event
        _log(
            f"{'stopped' if self.stop_requested else 'end of input'} after "
            f"{self.monitor.n_rows} scored row(s); {self.n_events} event(s) and "
            f"{self.n_bad} bad row(s) recorded this run"
            + (
                f"; an event is open since row {still_open['start']}"
                if still_open
                else ""
            )
        )
        self.db.close()
        if self.out is not None:
            self.out.close()
        if source.regular:
            os.close(source.fd)
        return 0

    def _open_out(self, resume: dict[str, Any] | None) -> None:
        path = Path(self.args.out)
        path.parent.mkdir(parents=True, exist_ok=True)
        if resume is None or resume["out_offset"] == 0:
            self.out = open(path, "w", newline="")
            self.out_header_pending = True  # written with the first rows
            return
        if not path.exists() or path.stat().st_size < resume["out_offset"]:
            raise DataError(
                f"{path} is shorter than the checkpoint says ({resume['out_offset']} "
                "bytes); it was changed outside the watcher. Start over with --reset."
            )
        self.out = open(path, "r+", newline="")
        self.out.truncate(resume["out_offset"])
        self.out.seek(resume["out_offset"])

    def _write_out(self, result: Any, times: list[str]) -> None:
        """Append the rows' statistics, limits and alarms (after delays) to --out."""
        columns: dict[str, list] = {}
        for name, values in result.statistics.items():
            columns[name] = values.tolist()
            columns[f"{name}_limit"] = result.limits[name].tolist()
        for name, flags in result.exceed.items():
            columns[f"alarm_{name}"] = flags.astype(np.int8).tolist()
        columns["alarm"] = np.asarray(result.alarm).astype(np.int8).tolist()
        if self.out_header_pending:
            header = ([self.time_name] if self.time_index is not None else []) + list(
                columns
            )
            self.out.write(",".join(header) + "\n")
            self.out_header_pending = False
        rows = zip(*columns.values(), strict=True)
        if self.time_index is not None:
            lines = (
                ",".join([times[i], *map(repr, row)]) for i, row in enumerate(rows)
            )
        else:
            lines = (",".join(map(repr, row)) for row in rows)
        self.out.write("".join(line + "\n" for line in lines))


# -- deprecated location of the command line, kept one release ---------------------
_MOVED_TO_CLI = {"add_parser", "run_watch", "main"}


def __getattr__(name: str) -> Any:
    """``add_parser``, ``run_watch`` and ``main`` moved to
    :mod:`faultwatch.cli.watch`."""
    if name not in _MOVED_TO_CLI:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from .cli import main as cli_main
    from .cli import watch as cli_watch

    if name == "main":

        def main(argv: Sequence[str] | None = None) -> int:
            """``faultwatch watch ARGS`` (deprecated: use
            :func:`faultwatch.cli.main`)."""
            return cli_main(["watch", *(sys.argv[1:] if argv is None else argv)])

        return main
    return getattr(cli_watch, name)
