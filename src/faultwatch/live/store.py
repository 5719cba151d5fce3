"""What the dashboard reads from (and the one thing it writes to) the alarms file.

``faultwatch watch`` and ``fleet watch`` write an SQLite file, described by
:mod:`faultwatch.alarmfile`: ``events``
(fault and data-quality events, with their ``kind`` and ``asset``),
``samples`` (the statistics, limits, alarm and variable means, one row per few
stream rows), ``watch_state`` (the checkpoint, with the open event) and
``watch_info`` (the model card). :class:`AlarmStore` reads them through
short-lived read-only connections, and writes only two tables, which it
creates: ``acknowledgements`` (``event_id``, ``who``, ``comment``, ``at``;
:func:`faultwatch.alarmfile.acknowledge`) and ``state_acceptances``, the
requests to accept a new operating state as normal, which ``watch`` applies
or refuses at its next commit (:func:`faultwatch.alarmfile.accept_state`). A
file of an older layout that no current watcher has opened is read as it is
(an ``events`` row without ``kind`` is a fault:
:func:`faultwatch.alarmfile.event_columns`).

Every function returns plain JSON-able values; nothing here renders HTML.

May import: the standard library, :mod:`faultwatch.exceptions` and
:mod:`faultwatch.alarmfile`.
"""

from __future__ import annotations

import json
import sqlite3
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from .. import alarmfile
from ..exceptions import DataError

__all__ = ["AlarmStore"]

#: Longest accepted acknowledgement fields (characters).
MAX_WHO = 80
MAX_COMMENT = 2000


def _epoch(text: str | None) -> float | None:
    """Seconds since 1970 (UTC) of an ISO-8601 time, or the number it holds."""
    if text is None:
        return None
    try:
        return float(text)
    except ValueError:
        pass
    try:
        moment = datetime.fromisoformat(str(text))
    except ValueError:
        return None
    if moment.tzinfo is None:
        moment = moment.replace(tzinfo=UTC)
    return moment.timestamp()


class AlarmStore:
    """Read access to a ``watch`` alarms file, plus acknowledgements.

    Parameters
    ----------
    path : str or Path
        The SQLite file of ``faultwatch watch --alarms``. It need not exist yet
        (the dashboard then shows that no watcher has written to it).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    # -- connections ------------------------------------------------------------------
    def _read(self) -> sqlite3.Connection | None:
        return alarmfile.connect_readonly(self.path)

    def _tables(self, con: sqlite3.Connection) -> set[str]:
        return alarmfile.tables(con)

    def version(self) -> tuple[int, int, int, int, int]:
        """A cheap fingerprint that changes when ``watch`` commits or an ack or
        an acceptance lands or is applied.

        Returns
        -------
        tuple of int
            (rows scored, last event id, last acknowledgement id, last sample
            row, acceptances stored plus acceptances decided).
        """
        con = self._read()
        if con is None:
            return (-1, -1, -1, -1, -1)
        try:
            tables = self._tables(con)
            rows = events = acks = sample = accepted = -1
            if "watch_state" in tables:
                got = con.execute("SELECT rows_scored FROM watch_state").fetchone()
                rows = -1 if got is None else int(got[0])
            if "events" in tables:
                events = con.execute(
                    "SELECT COALESCE(MAX(id), 0) FROM events"
                ).fetchone()[0]
            if "acknowledgements" in tables:
                acks = con.execute(
                    "SELECT COALESCE(MAX(id), 0) FROM acknowledgements"
                ).fetchone()[0]
            if "samples" in tables:
                sample = con.execute(
                    'SELECT COALESCE(MAX("row"), -1) FROM samples'
                ).fetchone()[0]
            if "state_acceptances" in tables:
                accepted = con.execute(
                    "SELECT COUNT(*) + COUNT(outcome) FROM state_acceptances"
                ).fetchone()[0]
            return (rows, int(events), int(acks), int(sample), int(accepted))
        finally:
            con.close()

    # -- reads ------------------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        """The watcher's progress, the open event and the model card."""
        con = self._read()
        if con is None:
            return {"ready": False, "rows_scored": 0, "open_event": None, "card": None}
        try:
            tables = self._tables(con)
            out: dict[str, Any] = {"ready": "watch_state" in tables}
            state = None
            if "watch_state" in tables:
                state = con.execute(
                    "SELECT rows_scored, updated_at, monitor_state FROM watch_state"
                ).fetchone()
            out["rows_scored"] = 0 if state is None else int(state["rows_scored"])
            out["updated_at"] = None if state is None else state["updated_at"]
            open_event = None
            if state is not None:
                try:
                    open_event = json.loads(state["monitor_state"]).get("open_event")
                except (ValueError, AttributeError):
                    open_event = None
            out["open_event"] = _open_event(open_event)
            card = None
            if "watch_info" in tables:
                got = con.execute(
                    "SELECT value FROM watch_info WHERE key = 'model_card'"
                ).fetchone()
                card = None if got is None else json.loads(got[0])
            if card is not None and "samples" in tables:
                last = con.execute(
                    'SELECT limits FROM samples ORDER BY "row" DESC LIMIT 1'
                ).fetchone()
                card["limits"] = None if last is None else json.loads(last[0])
            if card is not None and "events" in tables:
                card["events"] = self._counts(con)
            out["card"] = card
            return out
        finally:
            con.close()

    def _counts(self, con: sqlite3.Connection) -> dict[str, int]:
        return {
            str(k): int(n)
            for k, n in con.execute(
                f"SELECT kind, COUNT(*) FROM (SELECT {alarmfile.event_columns(con)} "
                "FROM events) GROUP BY 1"
            )
        }

    def samples(
        self,
        *,
        since_row: int | None = None,
        seconds: float | None = 3600.0,
        limit: int = 20000,
    ) -> dict[str, Any]:
        """Stored samples as columns, oldest first.

        Parameters
        ----------
        since_row : int, optional
            Only samples after this stream row (for incremental updates).
        seconds : float, optional
            Only the last ``seconds`` of data time before the newest sample
            (None: no time window).
        limit : int
            At most this many (the newest).

        Returns
        -------
        dict
            ``row``, ``time`` (epoch seconds or None), ``alarm``, and for each
            statistic ``<name>`` and ``<name>_limit`` (lists), ``statistics``
            (their names).
        """
        con = self._read()
        empty: dict[str, Any] = {"row": [], "time": [], "alarm": [], "statistics": []}
        if con is None:
            return empty
        try:
            if "samples" not in self._tables(con):
                return empty
            query = 'SELECT "row", time, statistics, limits, alarm FROM samples'
            params: list[Any] = []
            if since_row is not None:
                query += ' WHERE "row" > ?'
                params.append(int(since_row))
            query += ' ORDER BY "row" DESC LIMIT ?'
            params.append(max(1, min(int(limit), 200_000)))
            rows = con.execute(query, params).fetchall()[::-1]
        finally:
            con.close()
        times = [_epoch(r["time"]) for r in rows]
        if seconds is not None and times and times[-1] is not None:
            cut = times[-1] - float(seconds)
            keep = [k for k, t in enumerate(times) if t is None or t >= cut]
            rows = [rows[k] for k in keep]
            times = [times[k] for k in keep]
        out = dict(empty)
        out["row"] = [int(r["row"]) for r in rows]
        out["time"] = times
        out["alarm"] = [int(r["alarm"]) for r in rows]
        names: list[str] = []
        stats = [json.loads(r["statistics"]) for r in rows]
        limits = [json.loads(r["limits"]) for r in rows]
        for entry in stats:
            names.extend(n for n in entry if n not in names)
        for name in names:
            out[name] = [entry.get(name) for entry in stats]
            out[f"{name}_limit"] = [entry.get(name) for entry in limits]
        out["statistics"] = names
        return out

    def events(self, *, limit: int = 500) -> list[dict[str, Any]]:
        """The newest events first, with their acknowledgements (and, for a
        new operating state, ``new_state``: see :func:`_event`)."""
        con = self._read()
        if con is None:
            return []
        try:
            tables = self._tables(con)
            if "events" not in tables:
                return []
            rows = con.execute(
                f"SELECT {alarmfile.event_columns(con)} FROM events "
                "ORDER BY id DESC LIMIT ?",
                (max(1, min(int(limit), 10_000)),),
            ).fetchall()
            ids = [r["id"] for r in rows]
            acks = self._acks(con, tables, ids)
            accepted = self._acceptances(con, tables, ids)
        finally:
            con.close()
        return [
            _event(r, acks.get(r["id"], []), accepted.get(r["id"], [])) for r in rows
        ]

    def event(
        self, event_id: int, *, margin: int | None = None
    ) -> dict[str, Any] | None:
        """One event, its blame bars and the raw signals around it.

        Parameters
        ----------
        event_id : int
        margin : int, optional
            Stream rows shown before and after the event (default: its length,
            at least 200).

        Returns
        -------
        dict or None
            The event (as in :meth:`events`) plus ``signals``: ``row``, ``time``
            and one list per variable (means of the stored samples).
        """
        con = self._read()
        if con is None:
            return None
        try:
            tables = self._tables(con)
            if "events" not in tables:
                return None
            row = con.execute(
                f"SELECT {alarmfile.event_columns(con)} FROM events WHERE id = ?",
                (int(event_id),),
            ).fetchone()
            if row is None:
                return None
            acks = self._acks(con, tables, [row["id"]])
            accepted = self._acceptances(con, tables, [row["id"]])
            event = _event(row, acks.get(row["id"], []), accepted.get(row["id"], []))
            span = max(200, int(row["end"]) - int(row["start"]))
            span = span if margin is None else int(margin)
            signals: dict[str, Any] = {"row": [], "time": [], "variables": []}
            if "samples" in tables:
                got = con.execute(
                    'SELECT "row", time, "values" FROM samples WHERE "row" >= ? AND '
                    '"row" <= ? ORDER BY "row" LIMIT 20000',
                    (int(row["start"]) - span, int(row["end"]) + span),
                ).fetchall()
                values = [json.loads(g["values"]) for g in got]
                names: list[str] = []
                for entry in values:
                    names.extend(n for n in entry if n not in names)
                signals = {
                    "row": [int(g["row"]) for g in got],
                    "time": [_epoch(g["time"]) for g in got],
                    "variables": names,
                    **{n: [entry.get(n) for entry in values] for n in names},
                }
            event["signals"] = signals
            return event
        finally:
            con.close()

    def _acks(
        self, con: sqlite3.Connection, tables: set[str], ids: list[int]
    ) -> dict[int, list[dict[str, str]]]:
        if "acknowledgements" not in tables or not ids:
            return {}
        marks = ",".join("?" * len(ids))
        out: dict[int, list[dict[str, str]]] = {}
        for r in con.execute(
            f"SELECT event_id, who, comment, at FROM acknowledgements "
            f"WHERE event_id IN ({marks}) ORDER BY id",
            ids,
        ):
            out.setdefault(int(r["event_id"]), []).append(
                {"who": r["who"], "comment": r["comment"], "at": r["at"]}
            )
        return out

    def _acceptances(
        self, con: sqlite3.Connection, tables: set[str], ids: list[int]
    ) -> dict[int, list[dict[str, Any]]]:
        if "state_acceptances" not in tables or not ids:
            return {}
        marks = ",".join("?" * len(ids))
        out: dict[int, list[dict[str, Any]]] = {}
        for r in con.execute(
            "SELECT id, event_id, who, comment, at, applied_at, outcome, offsets, "
            f"reason FROM state_acceptances WHERE event_id IN ({marks}) ORDER BY id",
            ids,
        ):
            try:
                offsets = json.loads(r["offsets"]) if r["offsets"] else {}
            except ValueError:
                offsets = {}
            out.setdefault(int(r["event_id"]), []).append(
                {
                    "id": int(r["id"]),
                    "who": r["who"],
                    "comment": r["comment"],
                    "at": r["at"],
                    "status": r["outcome"] or "pending",
                    "applied_at": r["applied_at"],
                    "offsets": offsets if isinstance(offsets, dict) else {},
                    "reason": r["reason"],
                }
            )
        return out

    # -- the two writes ---------------------------------------------------------------
    @staticmethod
    def _fields(who: str, comment: str) -> tuple[str, str, str]:
        """``who`` and ``comment`` checked, and the time now (ISO-8601, UTC)."""
        who = str(who).strip()
        comment = str(comment).strip()
        if not who or len(who) > MAX_WHO:
            raise DataError(f"'who' must have 1 to {MAX_WHO} characters.")
        if len(comment) > MAX_COMMENT:
            raise DataError(f"'comment' may have at most {MAX_COMMENT} characters.")
        at = datetime.now(UTC).replace(tzinfo=None).isoformat(timespec="seconds")
        return who, comment, at

    def acknowledge(self, event_id: int, who: str, comment: str) -> dict[str, str]:
        """Store an acknowledgement of event ``event_id``.

        Parameters
        ----------
        event_id : int
        who : str
            The operator's name (1-80 characters).
        comment : str
            Free text (up to 2000 characters; may be empty).

        Returns
        -------
        dict
            ``who``, ``comment``, ``at`` (ISO-8601, UTC).

        Raises
        ------
        DataError
            For an unknown event or fields that are empty or too long.
        """
        who, comment, at = self._fields(who, comment)
        if not self.path.exists():
            raise DataError(f"event {event_id} does not exist.")
        alarmfile.acknowledge(self.path, event_id, who, comment, at)
        return {"who": who, "comment": comment, "at": at}

    def accept_state(self, event_id: int, who: str, comment: str) -> dict[str, Any]:
        """Ask ``watch`` to accept the new operating state of event
        ``event_id`` as normal (applied, or refused with the reason, at the
        watcher's next commit).

        Parameters
        ----------
        event_id : int
            A new-operating-state event.
        who : str
            The operator's name (1-80 characters).
        comment : str
            Free text (up to 2000 characters; may be empty).

        Returns
        -------
        dict
            ``id`` (of the request), ``who``, ``comment``, ``at`` (ISO-8601,
            UTC), ``status`` (``'pending'``).

        Raises
        ------
        DataError
            For an unknown event, an event of another kind, or fields that are
            empty or too long.
        """
        who, comment, at = self._fields(who, comment)
        if not self.path.exists():
            raise DataError(f"event {event_id} does not exist.")
        request = alarmfile.accept_state(self.path, event_id, who, comment, at)
        return {
            "id": request,
            "who": who,
            "comment": comment,
            "at": at,
            "status": "pending",
        }


def _open_event(event: dict[str, Any] | None) -> dict[str, Any] | None:
    if not event:
        return None
    return {
        "start": event.get("start"),
        "start_time": None
        if event.get("start_time") is None
        else str(event.get("start_time")),
        "statistic": event.get("statistic"),
        "peak": event.get("peak"),
    }


def _event(
    row: sqlite3.Row,
    acks: list[dict[str, str]],
    acceptances: list[dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """An ``events`` row as JSON-able data. A new operating state
    (:data:`faultwatch.alarmfile.NEW_STATE_KIND`) also has ``new_state``:
    ``moved`` (the tags that moved, with their shift in training sd, largest
    first), ``single_tag``, ``fault_start`` (the start row of the fault event
    it belongs to), ``acceptances`` (requests with their ``status``:
    ``pending``, ``applied`` with ``offsets``, or ``refused`` with the
    ``reason``) and ``status`` (the newest request's, or None); other events
    have ``new_state`` None."""
    try:
        top = json.loads(row["top_variables"]) if row["top_variables"] else []
    except ValueError:
        top = []
    top = top if isinstance(top, list) else []
    blame = [
        [str(item[0]), item[1]]
        for item in top
        if isinstance(item, list | tuple) and len(item) == 2
    ]
    new_state = None
    if row["kind"] == alarmfile.NEW_STATE_KIND:
        acceptances = acceptances or []
        new_state = {
            "moved": blame,
            "single_tag": len(blame) == 1,
            "fault_start": row["fault_start"],
            "acceptances": acceptances,
            "status": acceptances[-1]["status"] if acceptances else None,
        }
    return {
        "id": int(row["id"]),
        "kind": row["kind"] or "fault",
        "asset": row["asset"],
        "start": int(row["start"]),
        "end": int(row["end"]),
        "start_time": row["start_time"],
        "end_time": row["end_time"],
        "statistic": row["statistic"],
        "peak": row["peak"],
        "peak_row": row["peak_row"],
        "n_rows": int(row["n_rows"]),
        "blame": blame,
        "acknowledgements": acks,
        "new_state": new_state,
    }
