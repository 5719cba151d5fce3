"""The SQLite alarms file: its schema, connections, migration and the checkpoint.

``faultwatch watch`` and ``faultwatch fleet watch`` write one SQLite file and
``faultwatch serve`` (:class:`faultwatch.live.store.AlarmStore`) reads it. This
module is its only description:

- ``events``: fault, data-quality and new-operating-state events (``kind``),
  with their ``asset`` for a fleet; a new operating state
  (:data:`NEW_STATE_KIND`, :mod:`faultwatch.operating`) is a row of its own:
  ``start`` the stream row where it was first seen, ``top_variables`` the tags
  that moved with their shift in training standard deviations, ``peak`` the
  largest shift and ``fault_start`` the start row of the fault event it
  belongs to; ``bad_rows``: rejected input lines with their reason;
- ``samples``: one row per few stream rows for the dashboard (statistics,
  limits, alarm, variable means);
- ``watch_info``: the model card; ``watch_state``: the checkpoint (rows
  scored, the input position, the detector state as JSON);
- ``quality_state``: the data-quality state of ``watch``;
- ``fleet_assets`` and ``fleet_unknown``: per asset of ``fleet watch``;
- ``acknowledgements`` and ``state_acceptances``: the two tables the dashboard
  writes (created by it: :func:`acknowledge`, :func:`accept_state`). An
  acceptance is a request "this new operating state is normal"; ``watch``
  applies it at its next commit, in the commit's transaction, and records the
  outcome (``applied_at``, ``outcome`` ``'applied'`` with the reference
  ``offsets``, or ``'refused'`` with the ``reason``: :func:`pending_acceptances`,
  :attr:`Checkpoint.acceptances`).

The layout carries a version (``PRAGMA user_version`` = :data:`SCHEMA_VERSION`).
:func:`migrate` brings a file written by an earlier version (version 0: no
``kind`` or ``asset`` column in ``events``, some tables missing; version 1: no
``fault_start``) up to date; a file from a newer version is refused.

Crash safety rests on :func:`write_checkpoint`: the events, bad rows, samples,
data-quality state, per-asset states, the outcomes of acceptances and the
checkpoint of one commit are
written in **one** transaction, so a restart resumes exactly where the last
commit left off (:func:`load_checkpoint`).

May import: the standard library and :mod:`faultwatch.exceptions`.
"""

from __future__ import annotations

import json
import os
import sqlite3
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

from .exceptions import DataError

__all__ = [
    "ACKNOWLEDGEMENTS_SCHEMA",
    "EVENT_COLUMNS",
    "NEW_STATE_KIND",
    "SCHEMA",
    "SCHEMA_VERSION",
    "STATE_ACCEPTANCES_SCHEMA",
    "Checkpoint",
    "accept_state",
    "acknowledge",
    "connect",
    "connect_readonly",
    "event_columns",
    "event_row",
    "load_checkpoint",
    "load_quality_state",
    "migrate",
    "pending_acceptances",
    "reset",
    "tables",
    "write_checkpoint",
    "write_checkpoint_json",
]

#: Version of the layout below (``PRAGMA user_version``); 0 is a file written
#: before the version was recorded; 1 had no ``events.fault_start``.
SCHEMA_VERSION = 2

#: The ``kind`` of a new-operating-state event (the value of
#: :data:`faultwatch.operating.NEW_STATE_KIND`).
NEW_STATE_KIND = "new operating state"

#: Every table the watchers write (``CREATE TABLE IF NOT EXISTS``).
SCHEMA = """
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
    top_variables TEXT,
    kind TEXT NOT NULL DEFAULT 'fault',
    asset TEXT,
    fault_start INTEGER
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
CREATE TABLE IF NOT EXISTS quality_state (
    id INTEGER PRIMARY KEY CHECK (id = 1),
    state TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS fleet_assets (
    asset TEXT PRIMARY KEY,
    model TEXT NOT NULL,
    detector TEXT NOT NULL,
    rows INTEGER NOT NULL,
    alarm_rows INTEGER NOT NULL,
    events INTEGER NOT NULL,
    first_alarm_row INTEGER,
    first_alarm_time TEXT,
    first_alarm_stamp REAL,
    peak REAL,
    last_time TEXT,
    last_seen REAL,
    state TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS fleet_unknown (
    asset TEXT PRIMARY KEY,
    rows INTEGER NOT NULL,
    first_line INTEGER NOT NULL,
    reason TEXT NOT NULL
);
"""

#: The dashboard's table (created by :func:`acknowledge`, not by the watchers).
ACKNOWLEDGEMENTS_SCHEMA = """
CREATE TABLE IF NOT EXISTS acknowledgements (
    id INTEGER PRIMARY KEY,
    event_id INTEGER NOT NULL,
    who TEXT NOT NULL,
    comment TEXT NOT NULL,
    at TEXT NOT NULL
);
"""

#: The dashboard's requests to accept a new operating state (created by
#: :func:`accept_state`; ``outcome`` NULL until ``watch`` applied or refused it).
STATE_ACCEPTANCES_SCHEMA = """
CREATE TABLE IF NOT EXISTS state_acceptances (
    id INTEGER PRIMARY KEY,
    event_id INTEGER NOT NULL,
    who TEXT NOT NULL,
    comment TEXT NOT NULL,
    at TEXT NOT NULL,
    applied_at TEXT,
    outcome TEXT,
    offsets TEXT,
    reason TEXT
);
"""

#: Columns of an ``events`` row as :func:`event_row` gives it.
EVENT_COLUMNS = (
    "start",
    "end",
    "start_time",
    "end_time",
    "statistic",
    "peak",
    "peak_row",
    "n_rows",
    "blame",
    "top_variables",
    "kind",
    "asset",
    "fault_start",
)

#: Columns added to ``events`` after version 0, with their definitions.
_ADDED_EVENT_COLUMNS = (
    ("kind", "TEXT NOT NULL DEFAULT 'fault'"),
    ("asset", "TEXT"),
    ("fault_start", "INTEGER"),
)

#: Tables emptied by :func:`reset` (everything but the dashboard's).
_STATE_TABLES = (
    "events",
    "bad_rows",
    "watch_state",
    "samples",
    "quality_state",
    "fleet_assets",
    "fleet_unknown",
)


def _columns(db: sqlite3.Connection, table: str) -> set[str]:
    return {row[1] for row in db.execute(f"PRAGMA table_info({table})")}


def migrate(db: sqlite3.Connection) -> None:
    """Bring an alarms file to :data:`SCHEMA_VERSION`.

    Creates the missing tables and adds the ``events`` columns that earlier
    versions did not have (``kind``: ``'fault'`` for the old rows; ``asset``;
    ``fault_start``, NULL for the old rows).

    Parameters
    ----------
    db : sqlite3.Connection
        A writable connection in autocommit mode.

    Raises
    ------
    DataError
        The file was written by a newer version of faultwatch.
    """
    version = db.execute("PRAGMA user_version").fetchone()[0]
    if version > SCHEMA_VERSION:
        raise DataError(
            f"the alarms file has layout version {version}; this faultwatch "
            f"knows up to {SCHEMA_VERSION}. Use a newer faultwatch or another file."
        )
    db.executescript(SCHEMA)
    present = _columns(db, "events")
    for name, definition in _ADDED_EVENT_COLUMNS:
        if name not in present:
            db.execute(f"ALTER TABLE events ADD COLUMN {name} {definition}")
    if version != SCHEMA_VERSION:
        db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")


def connect(path: str | Path) -> sqlite3.Connection:
    """Open (or create) an alarms file for writing, migrated to the current layout.

    Autocommit mode (transactions are explicit), write-ahead log, full sync;
    rows come back as :class:`sqlite3.Row`.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    sqlite3.Connection
    """
    db = sqlite3.connect(str(path), isolation_level=None)
    db.row_factory = sqlite3.Row
    db.execute("PRAGMA journal_mode=WAL")
    db.execute("PRAGMA synchronous=FULL")
    migrate(db)
    return db


def connect_readonly(path: str | Path) -> sqlite3.Connection | None:
    """A short-lived read-only connection (the dashboard's); None if no file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    sqlite3.Connection or None
    """
    path = Path(path)
    if not path.exists():
        return None
    con = sqlite3.connect(
        f"file:{path}?mode=ro", uri=True, timeout=5, check_same_thread=False
    )
    con.row_factory = sqlite3.Row
    return con


def tables(con: sqlite3.Connection) -> set[str]:
    """The names of the file's tables (a reader cannot migrate an old file)."""
    return {
        row[0]
        for row in con.execute("SELECT name FROM sqlite_master WHERE type='table'")
    }


def event_columns(con: sqlite3.Connection) -> str:
    """The ``SELECT`` list of an ``events`` row for a reader, any layout version.

    A file of version 0 that no current watcher has opened lacks ``kind``
    (read as ``'fault'``) and ``asset`` (NULL), one of version 1
    ``fault_start`` (NULL).
    """
    present = _columns(con, "events")
    kind = "kind" if "kind" in present else "'fault'"
    asset = "asset" if "asset" in present else "NULL"
    fault_start = "fault_start" if "fault_start" in present else "NULL"
    return (
        'id, start, "end", start_time, end_time, statistic, peak, peak_row, '
        f"n_rows, top_variables, {kind} AS kind, {asset} AS asset, "
        f"{fault_start} AS fault_start"
    )


def event_row(event: dict[str, Any], *, empty_top: list | None = None) -> tuple:
    """An event dict (as :class:`~faultwatch.streaming.OnlineMonitor` closes
    it) as an ``events`` row (:data:`EVENT_COLUMNS`).

    Parameters
    ----------
    event : dict
        ``start``, ``end``, ``start_time``, ``end_time``, ``statistic``,
        ``peak``, ``n_rows``; optionally ``peak_row``, ``blame``, ``top``,
        ``kind`` (default ``'fault'``), ``asset`` and ``fault_start``.
    empty_top : list, optional
        Stored instead of a missing or empty ``top`` (None: ``top`` as it is).

    Returns
    -------
    tuple
    """
    blamed = event.get("top")
    return (
        event["start"],
        event["end"],
        None if event["start_time"] is None else str(event["start_time"]),
        None if event["end_time"] is None else str(event["end_time"]),
        event["statistic"],
        event["peak"],
        event.get("peak_row"),
        event["n_rows"],
        event.get("blame"),
        json.dumps(blamed if blamed or empty_top is None else empty_top),
        event.get("kind", "fault"),
        event.get("asset"),
        event.get("fault_start"),
    )


@dataclass
class Checkpoint:
    """What one commit writes (:func:`write_checkpoint`).

    Attributes
    ----------
    rows_scored, lines_consumed, input_offset, out_offset : int
        The checkpoint (``watch_state``): rows scored, data lines read after
        the header, the byte offset in the input, the length of ``--out``.
    last_time : float or None
        The last good row's time (``watch``), or the stream's time (fleet).
    monitor_state : str
        JSON: the detector state (``watch``) or the fleet's position.
    events : sequence of tuple
        New ``events`` rows (:func:`event_row`), in the order of their ids.
    bad_rows : sequence of (line, reason, text)
    samples : sequence of tuple
        New ``samples`` rows; the newest ``keep_samples`` are kept.
    keep_samples : int, optional
    card : dict, optional
        The model card (``watch_info``), stamped with ``started_at``.
    quality_state : dict, optional
        The data-quality state (``quality_state``).
    assets : sequence of tuple
        ``fleet_assets`` rows to store (in the column order of the table).
    unknown : sequence of tuple
        ``fleet_unknown`` rows (asset, rows, first line, reason).
    acceptances : sequence of tuple
        Outcomes of ``state_acceptances`` requests: (applied_at, outcome,
        offsets as JSON or None, reason or None, request id).
    """

    rows_scored: int
    lines_consumed: int
    input_offset: int
    out_offset: int
    last_time: float | None
    monitor_state: str
    events: Sequence[tuple] = ()
    bad_rows: Sequence[tuple[int, str, str]] = ()
    samples: Sequence[tuple] = ()
    keep_samples: int | None = None
    card: dict[str, Any] | None = None
    quality_state: dict[str, Any] | None = None
    assets: Sequence[tuple] = ()
    unknown: Sequence[tuple] = ()
    acceptances: Sequence[tuple] = ()


def write_checkpoint(db: sqlite3.Connection, checkpoint: Checkpoint) -> None:
    """Write a commit's events, bad rows, samples, states and checkpoint in
    **one** transaction (rolled back entirely on any error).

    Parameters
    ----------
    db : sqlite3.Connection
        From :func:`connect`.
    checkpoint : Checkpoint
    """
    c = checkpoint
    db.execute("BEGIN IMMEDIATE")
    try:
        if c.card is not None:
            card = {**c.card, "started_at": datetime.now().isoformat()}
            db.execute(
                "INSERT OR REPLACE INTO watch_info (key, value) VALUES (?, ?)",
                ("model_card", json.dumps(card, default=str)),
            )
        db.executemany(
            'INSERT INTO events (start, "end", start_time, end_time, statistic, '
            "peak, peak_row, n_rows, blame, top_variables, kind, asset, "
            "fault_start) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            c.events,
        )
        db.executemany(
            "INSERT INTO bad_rows (line, reason, text) VALUES (?, ?, ?)", c.bad_rows
        )
        if c.samples:
            db.executemany(
                'INSERT OR REPLACE INTO samples ("row", time, n_rows, statistics, '
                'limits, alarm, "values") VALUES (?, ?, ?, ?, ?, ?, ?)',
                c.samples,
            )
            if c.keep_samples is not None:
                db.execute(
                    'DELETE FROM samples WHERE "row" < (SELECT "row" FROM samples '
                    'ORDER BY "row" DESC LIMIT 1 OFFSET ?)',
                    (c.keep_samples - 1,),
                )
        if c.quality_state is not None:
            db.execute(
                "INSERT OR REPLACE INTO quality_state (id, state) VALUES (1, ?)",
                (json.dumps(c.quality_state, allow_nan=False),),
            )
        db.executemany(
            "INSERT OR REPLACE INTO fleet_assets (asset, model, detector, "
            "rows, alarm_rows, events, first_alarm_row, first_alarm_time, "
            "first_alarm_stamp, peak, last_time, last_seen, state) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            c.assets,
        )
        db.executemany(
            "INSERT OR REPLACE INTO fleet_unknown (asset, rows, first_line, "
            "reason) VALUES (?, ?, ?, ?)",
            c.unknown,
        )
        if c.acceptances:  # the table exists once the dashboard wrote one
            db.executemany(
                "UPDATE state_acceptances SET applied_at = ?, outcome = ?, "
                "offsets = ?, reason = ? WHERE id = ?",
                c.acceptances,
            )
        db.execute(
            "INSERT OR REPLACE INTO watch_state (id, rows_scored, lines_consumed, "
            "input_offset, out_offset, last_time, monitor_state, updated_at) "
            "VALUES (1, ?, ?, ?, ?, ?, ?, ?)",
            (
                c.rows_scored,
                c.lines_consumed,
                c.input_offset,
                c.out_offset,
                c.last_time,
                c.monitor_state,
                datetime.now().isoformat(timespec="seconds"),
            ),
        )
        db.execute("COMMIT")
    except BaseException:
        db.execute("ROLLBACK")
        raise


def load_checkpoint(db: sqlite3.Connection) -> dict[str, Any] | None:
    """The stored checkpoint (``watch_state``); None for a fresh file.

    Returns
    -------
    dict or None
        ``rows_scored``, ``lines_consumed``, ``input_offset``, ``out_offset``,
        ``last_time``, ``monitor_state`` (JSON text).
    """
    row = db.execute(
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
    return dict(zip(keys, tuple(row), strict=True))


def load_quality_state(db: sqlite3.Connection) -> dict[str, Any] | None:
    """The stored data-quality state (``quality_state``), or None."""
    row = db.execute("SELECT state FROM quality_state WHERE id = 1").fetchone()
    return None if row is None else json.loads(row[0])


def reset(db: sqlite3.Connection) -> None:
    """Forget the checkpoint and everything the watchers stored (one
    transaction; the dashboard's acknowledgements and acceptances stay, and
    an acceptance not applied yet is refused: its event is gone)."""
    db.execute("BEGIN IMMEDIATE")
    for table in _STATE_TABLES:
        db.execute(f"DELETE FROM {table}")
    if "state_acceptances" in tables(db):
        db.execute(
            "UPDATE state_acceptances SET applied_at = ?, outcome = 'refused', "
            "reason = 'the watcher started over (--reset) before applying it' "
            "WHERE outcome IS NULL",
            (datetime.now().isoformat(timespec="seconds"),),
        )
    db.execute("COMMIT")


def pending_acceptances(db: sqlite3.Connection) -> list[dict[str, Any]]:
    """The dashboard's acceptance requests that ``watch`` has not applied or
    refused yet, oldest first.

    Parameters
    ----------
    db : sqlite3.Connection

    Returns
    -------
    list of dict
        ``id``, ``event_id``, ``who``, ``comment``, ``at`` (empty when the
        dashboard never wrote one).
    """
    if "state_acceptances" not in tables(db):
        return []
    rows = db.execute(
        "SELECT id, event_id, who, comment, at FROM state_acceptances "
        "WHERE outcome IS NULL ORDER BY id"
    ).fetchall()
    keys = ("id", "event_id", "who", "comment", "at")
    return [dict(zip(keys, tuple(row), strict=True)) for row in rows]


def write_checkpoint_json(path: str | Path, document: dict[str, Any]) -> None:
    """Also write a checkpoint as JSON, atomically (temporary file, fsync,
    ``os.replace``), for inspection.

    Parameters
    ----------
    path : str or Path
    document : dict
        JSON-able (no NaN; other objects written as text).
    """
    target = Path(path)
    temporary = target.with_name(target.name + ".tmp")
    with open(temporary, "w") as handle:
        json.dump(document, handle, allow_nan=False, default=str)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(temporary, target)


def acknowledge(
    path: str | Path, event_id: int, who: str, comment: str, at: str
) -> None:
    """Store an acknowledgement of an event (one of the dashboard's two writes).

    Parameters
    ----------
    path : str or Path
        An existing alarms file.
    event_id : int
    who, comment, at : str
        Checked by the caller.

    Raises
    ------
    DataError
        No such event, or the file cannot be written.
    """
    _dashboard_write(
        path, ACKNOWLEDGEMENTS_SCHEMA, "acknowledgements", event_id, who, comment, at
    )


def accept_state(
    path: str | Path, event_id: int, who: str, comment: str, at: str
) -> int:
    """Store a request to accept a new operating state as normal (the
    dashboard's other write); ``watch`` applies it at its next commit.

    Parameters
    ----------
    path : str or Path
        An existing alarms file.
    event_id : int
        A new-operating-state event (``kind`` :data:`NEW_STATE_KIND`).
    who, comment, at : str
        Checked by the caller.

    Returns
    -------
    int
        The request's id.

    Raises
    ------
    DataError
        No such event, an event of another kind, or the file cannot be written.
    """
    return _dashboard_write(
        path,
        STATE_ACCEPTANCES_SCHEMA,
        "state_acceptances",
        event_id,
        who,
        comment,
        at,
        kind=NEW_STATE_KIND,
    )


def _dashboard_write(
    path: str | Path,
    schema: str,
    table: str,
    event_id: int,
    who: str,
    comment: str,
    at: str,
    *,
    kind: str | None = None,
) -> int:
    """Insert (event_id, who, comment, at) into the dashboard's ``table``
    (created by ``schema``), for an existing event (of ``kind``, if given);
    the new row's id."""
    con = sqlite3.connect(str(path), timeout=10, isolation_level=None)
    try:
        con.executescript(schema)
        con.execute("BEGIN IMMEDIATE")
        try:
            found = con.execute(
                f"SELECT kind FROM (SELECT {event_columns(con)} FROM events) "
                "WHERE id = ?",
                (int(event_id),),
            ).fetchone()
            if found is None:
                raise DataError(f"event {event_id} does not exist.")
            if kind is not None and found[0] != kind:
                raise DataError(
                    f"event {event_id} is a {found[0]} event, not a {kind}."
                )
            cursor = con.execute(
                f"INSERT INTO {table} (event_id, who, comment, at) VALUES (?, ?, ?, ?)",
                (int(event_id), who, comment, at),
            )
            con.execute("COMMIT")
            return int(cursor.lastrowid)
        except BaseException:
            con.execute("ROLLBACK")
            raise
    except sqlite3.OperationalError as exc:
        what = table.replace("_", " ").rstrip("s")
        raise DataError(f"{path}: cannot store the {what} ({exc}).") from None
    finally:
        con.close()
