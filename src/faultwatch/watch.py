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
release (deprecated location). :func:`open_lines` and :func:`read_header` (a
file or standard input, its header, the position on resume) are the input of
``faultwatch fleet watch`` too (:class:`faultwatch.fleet.FleetWatcher`).

Rows are read and checked as every table is (:func:`faultwatch.io.check_block`);
a bad row (wrong field count, non-numeric, missing or infinite value, a time that
is not a time or goes backwards) is recorded with its reason and skipped. The
field separator is sniffed from the header (``,``, ``;`` or tab) unless ``--sep``
gives it.

Live sources and the dashboard. ``--input opc.tcp://...`` or ``mqtt://...``
reads from :mod:`faultwatch.live.sources` (the same lines, never re-read on
resume; outages become ``data-quality`` events), and every commit also stores
the ``samples`` table (one row per ``sample_rows`` rows: statistics, limits,
alarm, variable means; the newest ``keep_samples`` kept) that ``faultwatch
serve`` draws (``docs/live.md``).

May import: the standard library, numpy, pandas, :mod:`faultwatch.exceptions`,
:mod:`faultwatch.io`, :mod:`faultwatch.streaming`, :mod:`faultwatch.wavelets`,
:mod:`faultwatch.live.sources` (inside the method that opens a live input),
:mod:`faultwatch.quality` and :mod:`faultwatch.monitor` (inside the methods for
rows with missing values); never :mod:`faultwatch.cli` (except the deprecated
aliases above, on first use).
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
from collections.abc import Callable, Sequence
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from .exceptions import DataError
from .io import (
    TimeMark,
    check_block,
    comma_decimals,
    resolve_columns,
    sniff_separator,
)

if TYPE_CHECKING:
    import argparse

__all__ = ["Watcher", "open_lines", "read_header"]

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
CREATE TABLE IF NOT EXISTS samples (
    "row" INTEGER PRIMARY KEY,
    time TEXT,
    n_rows INTEGER NOT NULL,
    statistics TEXT NOT NULL,
    limits TEXT NOT NULL,
    alarm INTEGER NOT NULL,
    "values" TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS watch_info (
    key TEXT PRIMARY KEY,
    value TEXT NOT NULL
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


#: Data-quality state of the watcher (frozen-run lengths, last time), committed
#: with the checkpoint (see :mod:`faultwatch.quality`).
_QUALITY_SCHEMA = """
CREATE TABLE IF NOT EXISTS quality_state (
    id INTEGER PRIMARY KEY CHECK (id = 1),
    state TEXT NOT NULL
);
"""


class _Cell(str):
    """A text cell of ``--out``; ``repr`` gives it as a CSV field (the row writer
    joins ``repr`` of each value)."""

    __slots__ = ()

    def __repr__(self) -> str:
        text = str(self)
        if any(c in text for c in ',"\n\r'):
            return '"' + text.replace('"', '""') + '"'
        return text


_EMPTY = _Cell("")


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


def read_header(
    source: Any, name: str, stopped: Callable[[], bool] | None = None
) -> bytes:
    """The header line of a line source, waiting for it to arrive.

    Parameters
    ----------
    source : _LineSource or a live source
        Anything with ``read(n)``, ``closed`` and ``poll``.
    name : str
        The input's name, for the message.
    stopped : callable, optional
        Returns True when the caller was asked to stop (raises KeyboardInterrupt).

    Returns
    -------
    bytes
        The header line, with its newline.

    Raises
    ------
    DataError
        The input ended without a line.
    """
    while True:
        lines = source.read(1)
        if lines:
            return lines[0]
        if source.closed:
            raise DataError(f"{name}: no header line (empty input).")
        if stopped is not None and stopped():
            raise KeyboardInterrupt
        _time.sleep(source.poll)


def open_lines(
    path: str,
    *,
    follow: bool,
    poll: float,
    resume: dict[str, Any] | None = None,
    stopped: Callable[[], bool] | None = None,
    on_header: Callable[[bytes], None] | None = None,
) -> tuple[_LineSource, bytes, str]:
    """Open a CSV file or standard input (``-``) as ``watch`` reads it.

    The header line is read first; with ``resume`` (a checkpoint's
    ``input_offset`` and ``lines_consumed``) a file is then positioned at the
    recorded byte offset (refused if the file is now shorter) and standard
    input skips the recorded number of lines.

    Parameters
    ----------
    path : str
        A file, or ``-`` for standard input.
    follow : bool
        Keep waiting at the end of a regular file (``tail -f``).
    poll : float
        Seconds between looks at a file or pipe with no new data.
    resume : dict, optional
        ``input_offset`` (bytes from the file's start) and ``lines_consumed``
        (data lines after the header).
    stopped : callable, optional
        See :func:`read_header`.
    on_header : callable, optional
        Called with the header line before the input is positioned (to check
        the columns first).

    Returns
    -------
    source : _LineSource
        Positioned after the header, or at the resumed position.
    header : bytes
        The header line.
    name : str
        The input's name for messages (``<stdin>`` or ``path``).

    Raises
    ------
    DataError
        An empty input, or one shorter than the checkpoint says.
    """
    if path == "-":
        fd = sys.stdin.fileno()
        regular = False
        name = "<stdin>"
    else:
        fd = os.open(path, os.O_RDONLY)
        regular = True
        name = path
    source = _LineSource(fd, regular=regular, follow=follow, poll=poll)
    try:
        header = read_header(source, name, stopped)
        if on_header is not None:
            on_header(header)
        if resume is not None:
            _position(source, path, resume)
    except BaseException:
        if regular:
            os.close(fd)
        raise
    return source, header, name


def _position(source: _LineSource, path: str, resume: dict[str, Any]) -> None:
    """Seek a file to the checkpointed offset, or skip stdin's consumed lines."""
    if source.regular:
        size = os.fstat(source.fd).st_size
        if size < resume["input_offset"]:
            raise DataError(
                f"{path} is shorter ({size} bytes) than the checkpointed "
                f"position ({resume['input_offset']}); was it truncated or "
                "replaced? Start over with --reset."
            )
        os.lseek(source.fd, resume["input_offset"], os.SEEK_SET)
        source.buffer = b""
        return
    skip = resume["lines_consumed"]
    while skip > 0:
        lines = source.read(min(skip, 65536))
        if not lines:
            if source.closed:
                raise DataError(
                    "standard input ended before the checkpointed position "
                    f"({resume['lines_consumed']} lines); feed the same data."
                )
            continue
        skip -= len(lines)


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
        # what fit read and decided (model format 2): used unless given here
        self.reading = saved.reading or {}
        self.excluded |= set(self.reading.get("excluded_columns", []))
        self.excluded |= set(self.reading.get("dropped_constant", []))
        self.excluded |= set((saved.metadata or {}).get("dropped_constant", []))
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
        self.model_card = {  # for the dashboard (table watch_info)
            "model": str(args.model),
            "kind": type(self.model).__name__,
            "summary": self.model.summary(),
            "variables": self.names,
            "metadata": saved.metadata or {},
            "input": str(args.input),
        }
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
            missing="score"
            if (getattr(args, "nan_policy", None) or "score") == "score"
            else "error",
        )
        self.stop_requested = False
        self.db = sqlite3.connect(args.alarms, isolation_level=None)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=FULL")
        self.db.executescript(_SCHEMA)
        self.pending_events: list[dict[str, Any]] = []
        self.pending_bad: list[tuple[int, str, str]] = []
        self.pending_samples: list[tuple] = []
        self.sample_rows = max(1, int(getattr(args, "sample_rows", 10)))
        self.keep_samples = max(1, int(getattr(args, "keep_samples", 200_000)))
        self.source: Any = None
        if getattr(args, "checkpoint_seconds", None) is None:  # live: 1 s, else 5 s
            args.checkpoint_seconds = 1.0 if "://" in args.input else 5.0
        self.rows_since_commit = 0
        self.rows_apart = 0  # rows with missing values scored outside the monitor
        self.last_commit = _time.monotonic()
        self.n_events = 0
        self.n_bad = 0
        self._init_quality()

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
            self._insert_samples_and_outages(db)
            self._insert_quality(db)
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
        if "://" in args.input:
            return self._open_live_input(resume)
        self.input_name = "<stdin>" if args.input == "-" else args.input
        source, header_line, _ = open_lines(
            args.input,
            follow=args.follow,
            poll=args.poll,
            resume=resume,
            stopped=lambda: self.stop_requested,
            on_header=lambda line: self._set_columns(
                line.decode("utf-8", errors="replace")
            ),
        )
        self.header_bytes = len(header_line)
        self.input_offset = self.header_bytes
        self.lines_consumed = 0
        if resume is not None:
            self.input_offset = resume["input_offset"]
            self.lines_consumed = resume["lines_consumed"]
        return source

    def _read_header(self, source: _LineSource) -> bytes:
        return read_header(source, self.input_name, lambda: self.stop_requested)

    def _set_columns(self, header: str) -> None:
        """Resolve the header's columns (:func:`faultwatch.io.resolve_columns`)."""
        header = header.strip("\r\n").lstrip("\ufeff")
        remembered = self.reading.get("sep")
        if remembered and len(next(csv.reader([header], delimiter=remembered))) < 2:
            remembered = None  # the model's separator does not split this header
        self.sep = (
            getattr(self.args, "sep", None) or remembered or sniff_separator([header])
        )
        self.columns = [
            c.strip() for c in next(csv.reader([header], delimiter=self.sep))
        ]
        time_column = self.args.time_column
        fitted_time = self.reading.get("time_column")
        if time_column == "auto" and fitted_time in self.columns:
            time_column = fitted_time
        resolved = resolve_columns(
            self.columns,
            time_column=time_column,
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
            decimal=self.decimal,
        )
        if self.decimal == ",":
            frame = comma_decimals(frame, skip=[self.time_name])
        if self.time_name is not None:
            frame[self.time_name] = frame[self.time_name].str.strip()
        last = (
            None
            if self.last_time is None
            else TimeMark(self.last_time, self.last_token)
        )
        scoring = self.nan_policy == "score"
        check = check_block(
            frame,
            self.names,
            time_name=self.time_name,
            source=self.input_name,
            last_time=last,
            non_numeric="status" if scoring else "error",
            nan_policy="score" if scoring else "error",
            time_format=self.reading.get("time_format"),
        )
        for row, problem in check.row_problems().items():
            self._bad(numbers[row], check.reason(problem), texts[row])
        good = ~check.bad
        if check.last_time is not None:
            self.last_time, self.last_token = check.last_time
        times = [] if self.time_name is None else frame[self.time_name][good].tolist()
        # for the data-quality checks of the same rows (_score_batch)
        self._parsed_lines = [n for n, ok in zip(numbers, good, strict=True) if ok]
        self._parsed_status = None if check.status is None else check.status[good]
        self._parsed_stamps = None if check.stamps is None else check.stamps[good]
        return check.values[good], times

    def _bad(self, line_no: int, reason: str, text: str) -> None:
        """Log a bad row and keep it for the next commit."""
        _log(f"{self.input_name}: line {line_no}: bad row ({reason}): {text[:200]}")
        self.pending_bad.append((line_no, reason, text))

    # -- rows with missing values and data-quality events (docs/data-quality.md) -----

    def _init_quality(self) -> None:
        """Missing-value scoring and the data-quality reference of the model."""
        from .quality import QualityReference

        self.nan_policy = getattr(self.args, "nan_policy", None) or "score"
        self.decimal = self.reading.get("decimal") or "."
        if getattr(self.args, "decimal", None):
            self.decimal = self.args.decimal
        self._parsed_lines: list[int] = []
        self._parsed_status: np.ndarray | None = None
        self._parsed_stamps: np.ndarray | None = None
        self.pending_quality: list[dict[str, Any]] = []
        self.quality_counts: dict[tuple[str, str | None], int] = {}
        self.quality_reference = None
        self.quality_positions: list[int] = []
        stored = self.reading.get("quality")
        if stored:
            reference = QualityReference.from_dict(stored)
            if getattr(self.args, "max_gap", None) is not None:
                reference.max_gap = self.args.max_gap
            if all(name in self.names for name in reference.names):
                self.quality_reference = reference
                self.quality_positions = [self.names.index(n) for n in reference.names]
        self.db.executescript(_QUALITY_SCHEMA)
        columns = {row[1] for row in self.db.execute("PRAGMA table_info(events)")}
        if "kind" not in columns:  # 'fault' | 'data-quality'
            self.db.execute(
                "ALTER TABLE events ADD COLUMN kind TEXT NOT NULL DEFAULT 'fault'"
            )
        self.quality_state = None
        row = self.db.execute("SELECT state FROM quality_state WHERE id = 1").fetchone()
        if row is not None and not getattr(self.args, "reset", False):
            from .quality import QualityState

            self.quality_state = QualityState.from_dict(json.loads(row[0]))

    def _quality_columns(self, X: np.ndarray) -> dict[str, list] | None:
        """Data-quality flags of the parsed rows; their events are kept for the
        next commit (``kind`` ``'data-quality'``, rows as input line numbers)."""
        from .quality import check_quality, quality_events

        if self.quality_reference is None:
            return None
        status = self._parsed_status
        check = check_quality(
            X[:, self.quality_positions],
            self.quality_reference,
            status=None if status is None else status[:, self.quality_positions],
            stamps=self._parsed_stamps,
            state=self.quality_state,
        )
        self.quality_state = check.state
        lines = self._parsed_lines
        for event in quality_events(check):
            start, end = lines[event["start"]], lines[event["end"] - 1] + 1
            previous = next(
                (
                    e
                    for e in reversed(self.pending_quality)
                    if e["kind"] == event["kind"] and e["tag"] == event["tag"]
                ),
                None,
            )
            if previous is not None and previous["end"] == start:
                previous["end"] = end  # the same run, continued
                previous["n_rows"] += event["n_rows"]
                continue
            self.pending_quality.append({**event, "start": start, "end": end})
            key = (event["kind"], event["tag"])
            self.quality_counts[key] = self.quality_counts.get(key, 0) + 1
            if self.quality_counts[key] == 1:  # the first of each kind and tag
                _log(
                    f"{self.input_name}: line {start}: data quality: {event['kind']}"
                    + (f" '{event['tag']}'" if event["tag"] else "")
                    + " (further ones go to the events table only)"
                )
        return {
            name: [_Cell(v) if v else _EMPTY for v in values]
            if values.dtype == object
            else values.tolist()
            for name, values in check.columns().items()
        }

    def _score_batch(self, X: np.ndarray, times: list[str]) -> None:
        """Score parsed rows: complete runs through the online monitor, rows with
        missing values with the variables present (:func:`~faultwatch.quality.
        score_rows`), in input order; every row goes to ``--out``."""
        quality = self._quality_columns(X)
        absent = np.isnan(X).any(axis=1)
        cuts = np.flatnonzero(np.diff(absent.astype(np.int8))) + 1
        for rows in np.split(np.arange(X.shape[0]), cuts):
            part_times = [times[i] for i in rows] if times else []
            part_quality = (
                None
                if quality is None
                else {k: [v[i] for i in rows] for k, v in quality.items()}
            )
            if absent[rows[0]]:
                self._score_incomplete(X[rows], part_times, part_quality)
            else:
                self._score_complete(X[rows], part_times, part_quality)

    def _score_complete(
        self, X: np.ndarray, times: list[str], quality: dict[str, list] | None
    ) -> None:
        result = self.monitor.update(
            X, time=times if self.time_index is not None else None
        )
        self.pending_events.extend(result.closed_events)
        self._keep_samples(result, X, times)
        if self.out is not None:
            n = X.shape[0]
            extra = {"n_missing": [0] * n, "status": [_Cell("ok")] * n}
            self._write_out(result, times, {**extra, **(quality or {})})
        self.rows_since_commit += X.shape[0]

    def _score_incomplete(
        self, X: np.ndarray, times: list[str], quality: dict[str, list] | None
    ) -> None:
        """Rows with a missing value: a stateful detector that supports them
        (Kalman) scores them through the online monitor, state and events
        included; a PCA model with its missing-value method and fixed limits (PCA
        is static); other detectors' scores depend on the stream's state, so
        these rows get an empty alarm and do not enter the online monitor's
        state or its fault events."""
        from .monitor import PCAMonitor
        from .quality import _status_texts, score_rows

        if self.monitor.scores_missing and not isinstance(self.model, PCAMonitor):
            # a stateful detector that scores missing values (Kalman: predict
            # only): through the online monitor, so its state and events go on
            online = self.monitor.update(
                X, time=times if self.time_index is not None else None
            )
            self.pending_events.extend(online.closed_events)
            if self.out is not None:
                absent = np.isnan(X)
                scored = online.result.scored
                scored = np.ones(X.shape[0], bool) if scored is None else scored
                status = _status_texts(
                    scored, absent, self.monitor._names, "too few variables present"
                )
                extra = {
                    "n_missing": absent.sum(axis=1).tolist(),
                    "status": [_Cell(v) for v in status],
                }
                self._write_out(
                    online, times, {**extra, **(quality or {})}, scored=scored
                )
            self.rows_since_commit += X.shape[0]
            return
        if isinstance(self.model, PCAMonitor):
            result = score_rows(self.model, X, threshold="fixed")
        else:
            result = score_rows(self.model, X, missing=False)
        if self.out is not None:
            extra = {
                "n_missing": result.columns["n_missing"].tolist(),
                "status": [_Cell(v) for v in result.columns["status"]],
            }
            self._write_out(
                result, times, {**extra, **(quality or {})}, scored=result.scored
            )
        self.rows_since_commit += X.shape[0]
        self.rows_apart += X.shape[0]

    def _insert_quality(self, db: sqlite3.Connection) -> None:
        """Inside :meth:`_commit`'s transaction: data-quality events and state."""
        for event in self.pending_quality:
            db.execute(
                'INSERT INTO events (start, "end", start_time, end_time, statistic, '
                "peak, peak_row, n_rows, blame, top_variables, kind) "
                "VALUES (?, ?, NULL, NULL, ?, ?, NULL, ?, NULL, ?, 'data-quality')",
                (
                    event["start"],
                    event["end"],
                    event["kind"],
                    event.get("length"),
                    event["n_rows"],
                    json.dumps([] if event["tag"] is None else [[event["tag"], None]]),
                ),
            )
        self.n_events += len(self.pending_quality)
        self.pending_quality = []
        if self.quality_state is not None:
            db.execute(
                "INSERT OR REPLACE INTO quality_state (id, state) VALUES (1, ?)",
                (json.dumps(self.quality_state.to_dict(), allow_nan=False),),
            )

    # -- live sources and the dashboard's samples (docs/live.md) ----------------------

    def _open_live_input(self, resume: dict[str, Any] | None) -> Any:
        """An OPC UA or MQTT source (:mod:`faultwatch.live.sources`).

        A live source is never re-read: on resume the detector goes on from its
        checkpoint with the rows that arrive from now on.
        """
        from .live.sources import is_live_input, open_source

        args = self.args
        if not is_live_input(args.input):
            raise DataError(
                f"{args.input}: unknown kind of input; give a file, - (stdin), "
                "opc.tcp://HOST:PORT or mqtt://HOST:PORT/TOPIC."
            )
        self.input_name = args.input
        columns = {row[1] for row in self.db.execute("PRAGMA table_info(events)")}
        if "kind" not in columns:  # outages are data-quality events
            self.db.execute(
                "ALTER TABLE events ADD COLUMN kind TEXT NOT NULL DEFAULT 'fault'"
            )
        source = open_source(
            args.input, self.names, map_path=getattr(args, "map", None), poll=args.poll
        )
        header_line = self._read_header(source)
        self.header_bytes = len(header_line)
        self._set_columns(header_line.decode("utf-8"))
        self.input_offset = self.header_bytes
        self.lines_consumed = 0
        if resume is not None:
            self.input_offset = resume["input_offset"]
            self.lines_consumed = resume["lines_consumed"]
        return source

    def _keep_samples(self, result: Any, X: np.ndarray, times: list[str]) -> None:
        """One stored sample per ``sample_rows`` stream rows, for the dashboard.

        Each sample keeps, per statistic, the statistic and limit of the bucket's
        row closest to (or furthest over) its limit, whether any row alarmed,
        and the mean of each variable.
        """
        n = X.shape[0]
        first = self.monitor.n_rows - n
        buckets = (first + np.arange(n)) // self.sample_rows
        cuts = np.flatnonzero(np.diff(buckets)) + 1
        statistics = {
            k: np.asarray(v, dtype=float) for k, v in result.statistics.items()
        }
        limits = {k: np.asarray(result.limits[k], dtype=float) for k in statistics}
        alarm = np.asarray(result.alarm, dtype=bool)

        def number(value: float) -> float | None:
            return float(value) if np.isfinite(value) else None

        for rows in np.split(np.arange(n), cuts):
            stats: dict[str, float | None] = {}
            lims: dict[str, float | None] = {}
            for name, values in statistics.items():
                with np.errstate(divide="ignore", invalid="ignore"):
                    ratio = values[rows] / limits[name][rows]
                ratio = np.where(np.isfinite(ratio), ratio, -np.inf)
                k = (
                    rows[int(np.argmax(ratio))]
                    if np.isfinite(ratio).any()
                    else rows[-1]
                )
                stats[name] = number(values[k])
                lims[name] = number(limits[name][k])
            with np.errstate(invalid="ignore"):
                means = np.nanmean(X[rows], axis=0) if rows.size else []
            self.pending_samples.append(
                (
                    first + int(rows[-1]),
                    times[int(rows[-1])] if times else None,
                    int(rows.size),
                    json.dumps(stats),
                    json.dumps(lims),
                    int(alarm[rows].any()),
                    json.dumps(
                        {v: number(m) for v, m in zip(self.names, means, strict=True)}
                    ),
                )
            )

    def _insert_samples_and_outages(self, db: sqlite3.Connection) -> None:
        """Inside :meth:`_commit`'s transaction: samples (bounded), outages and,
        once per run, the model card."""
        if self.model_card is not None:
            card = {**self.model_card, "started_at": datetime.now().isoformat()}
            db.execute(
                "INSERT OR REPLACE INTO watch_info (key, value) VALUES (?, ?)",
                ("model_card", json.dumps(card, default=str)),
            )
            self.model_card = None
        if self.pending_samples:
            db.executemany(
                'INSERT OR REPLACE INTO samples ("row", time, n_rows, statistics, '
                'limits, alarm, "values") VALUES (?, ?, ?, ?, ?, ?, ?)',
                self.pending_samples,
            )
            db.execute(
                'DELETE FROM samples WHERE "row" < (SELECT "row" FROM samples '
                'ORDER BY "row" DESC LIMIT 1 OFFSET ?)',
                (self.keep_samples - 1,),
            )
            self.pending_samples = []
        take = getattr(self.source, "take_outages", None)
        for outage in take() if take is not None else []:
            _log(
                f"{self.input_name}: outage from {outage['start_time']} to "
                f"{outage['end_time']} ({outage['seconds']:.1f} s): {outage['reason']}"
            )
            db.execute(
                'INSERT INTO events (start, "end", start_time, end_time, statistic, '
                "peak, peak_row, n_rows, blame, top_variables, kind) "
                "VALUES (?, ?, ?, ?, 'outage', ?, NULL, 0, NULL, ?, 'data-quality')",
                (
                    self.monitor.n_rows,
                    self.monitor.n_rows,
                    outage["start_time"],
                    outage["end_time"],
                    outage["seconds"],
                    json.dumps([[name, None] for name in self.names]),
                ),
            )
            self.n_events += 1

    # -- main loop --------------------------------------------------------------------

    def run(self) -> int:
        args = self.args
        if args.reset:
            self.db.execute("BEGIN IMMEDIATE")
            for table in ("events", "bad_rows", "watch_state", "samples"):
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
        self.source = source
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
                self._score_batch(X, times)
            if self.out is not None:
                self.out.flush()
            if (
                self.rows_since_commit >= args.checkpoint_every
                or (self.pending_bad and len(self.pending_bad) >= args.checkpoint_every)
                or _time.monotonic() - self.last_commit >= args.checkpoint_seconds
            ):
                self._commit()
        if getattr(source, "live", False):
            source.close()  # an outage still going on goes into the last commit
        self._commit()
        still_open = self.monitor.open_event
        _log(
            f"{'stopped' if self.stop_requested else 'end of input'} after "
            f"{self.monitor.n_rows} scored row(s)"
            + (
                f" (+{self.rows_apart} with missing values, scored apart)"
                if self.rows_apart
                else ""
            )
            + f"; {self.n_events} event(s) and "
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

    def _write_out(
        self,
        result: Any,
        times: list[str],
        extra: dict[str, list] | None = None,
        scored: np.ndarray | None = None,
    ) -> None:
        """Append the rows' statistics, limits and alarms (after delays) to --out,
        then ``extra`` columns (``n_missing``, ``status``, data quality); rows
        not ``scored`` get an empty alarm."""
        columns: dict[str, list] = {}
        for name, values in result.statistics.items():
            columns[name] = values.tolist()
            columns[f"{name}_limit"] = result.limits[name].tolist()
        for name, flags in result.exceed.items():
            columns[f"alarm_{name}"] = flags.astype(np.int8).tolist()
        columns["alarm"] = np.asarray(result.alarm).astype(np.int8).tolist()
        if scored is not None and not scored.all():
            for name in [c for c in columns if c.startswith("alarm")]:
                columns[name] = [
                    v if ok else _EMPTY
                    for v, ok in zip(columns[name], scored, strict=True)
                ]
        columns.update(extra or {})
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
