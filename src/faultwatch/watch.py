"""``faultwatch watch``: monitor a growing CSV (or standard input) as rows arrive.

Each batch of rows is scored by :func:`faultwatch.scoring.score_table` (the
rows ``faultwatch monitor`` writes: missing values, status words, the detector
restarted after a gap in time, the data-quality flags; its
:class:`~faultwatch.scoring.ScoringState` carried in the checkpoint), after
the causal de-noiser, and :class:`faultwatch.streaming.OnlineMonitor` applies
the alarm delays and tracks the events (:meth:`OnlineMonitor.track`). Alarm events
(with the top variables by reconstruction-based contribution) and rejected rows
go to the SQLite alarms file (:mod:`faultwatch.alarmfile`); per-row results
optionally to a CSV file (the columns of ``faultwatch monitor``).

Crash safety. The alarms file is the authority: the monitor's checkpoint (rows
scored, the byte offset reached in the input, the lines consumed, the length of
the ``out`` file, the scoring state and the open event) is written in the
**same transaction** as the events and bad rows found since the previous
checkpoint (:func:`faultwatch.alarmfile.write_checkpoint`). The ``out`` file is
flushed and fsynced before that transaction. After ``kill -9`` a restart with
the same arguments reads the checkpoint, truncates ``out`` to the recorded
length, seeks the input to the recorded offset (or skips the recorded number of
lines of standard input; :func:`faultwatch.lines.open_lines`) and goes on: no
event is lost or written twice and no row is scored twice. ``checkpoint`` also
writes the checkpoint as JSON (atomically, write-to-temp + ``os.replace``)
after each commit, for inspection or for :meth:`OnlineMonitor.restore`.

:class:`Watcher` is built from keywords, with an injected ``log``;
``faultwatch watch`` (:mod:`faultwatch.cli.watch`) turns its arguments into
them, installs the SIGINT/SIGTERM handlers (which set
:attr:`Watcher.stop_requested`: the watcher stops after the current batch,
flushes its results and commits a final checkpoint, an event still open stays
open in the checkpoint) and prints errors through the CLI's single handler.

Rows are read and checked as every table is (:func:`faultwatch.io.check_block`);
a bad row (wrong field count, non-numeric, missing or infinite value, a time that
is not a time or goes backwards) is recorded with its reason and skipped. The
field separator is sniffed from the header (``,``, ``;`` or tab) unless ``sep``
gives it.

One machine, two configurations: :class:`Watcher` and
:class:`faultwatch.fleet.FleetWatcher` are :class:`faultwatch.lines.LineWatcher`
(the read loop, when to commit, bad rows, the read position from a
checkpoint); each asset's rows go through an :class:`AssetStream` (its model
and :class:`~faultwatch.streaming.OnlineMonitor`, the last good row's time,
the scoring state, the data-quality events, ``out``, the
dashboard's samples, the tags fit left out). :class:`Watcher` runs one;
``fleet watch`` one per asset.

Live sources and the dashboard. An input ``opc.tcp://...`` or ``mqtt://...`` is
opened by the injected ``open_live`` (the command passes
:func:`faultwatch.live.sources.open_source`: the same lines, never re-read on
resume; outages become ``data-quality`` events), and every commit also stores
the ``samples`` table (one row per ``sample_rows`` rows: statistics, limits,
alarm, variable means; the newest ``keep_samples`` kept) that ``faultwatch
serve`` draws (``docs/live.md``).

New operating states (:mod:`faultwatch.operating`). An alarm event that
reaches a new operating state is logged once and stored as an ``events`` row
of its own kind (``'new operating state'``: the tags that moved, the start of
the fault event it belongs to). The dashboard may ask to accept it as normal
(``state_acceptances``, :func:`faultwatch.alarmfile.accept_state`); the
watcher applies each pending request at its next commit, in that commit's
transaction: :meth:`faultwatch.operating.OperatingReference.accept` on the
last ``window`` rows scored (refused, with the reason, when they are not
steady), and scores against the moved reference from then on. The reference
is part of the stream's checkpoint state (:meth:`AssetStream.state_dict`), so
a restart continues with it; ``faultwatch accept`` on the model file carries
a state into the model itself.

A tag that ``fit`` left out as dead (all empty) or frozen is named in one log
line when it comes alive (:meth:`faultwatch.io.SilentTags.revived`); it is
still not scored.

May import: the standard library, NumPy, pandas (inside a method),
:mod:`faultwatch.exceptions`, :mod:`faultwatch.alarmfile`,
:mod:`faultwatch.lines`, :mod:`faultwatch.io` (and :mod:`faultwatch.io.checks`),
:mod:`faultwatch.streaming`, :mod:`faultwatch.scoring`, :mod:`faultwatch.wavelets`,
:mod:`faultwatch.operating` and :mod:`faultwatch.quality` (the last five inside
methods).
"""

from __future__ import annotations

import csv
import json
import os
import sys
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from .alarmfile import (
    Checkpoint,
    connect,
    event_row,
    load_quality_state,
    pending_acceptances,
    write_checkpoint,
    write_checkpoint_json,
)
from .exceptions import DataError
from .io import (
    SilentTags,
    TimeMark,
    check_block,
    resolve_columns,
)
from .io.checks import cell_numbers
from .lines import (
    LineSource,
    LineWatcher,
    header_columns,
    open_lines,
    read_header,
    read_lines_frame,
)

__all__ = ["Watcher"]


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


def _default_log(message: str) -> None:
    print(f"faultwatch watch: {message}", file=sys.stderr, flush=True)


class AssetStream:
    """One asset's model and everything that goes with its rows: the online
    monitor (alarm delays, open event, de-noiser), the scoring state of
    :func:`faultwatch.scoring.score_table` (detector, data-quality checks,
    last time; :attr:`scoring`), the last good row's time, the data-quality
    events, the ``--out`` rows, the dashboard's samples and the tags fit left
    out (:class:`Watcher` runs one; ``fleet watch`` one per asset).

    Parameters
    ----------
    saved : SavedModel
        From :func:`faultwatch.io.load_model`.
    model_path : str
        Its file, for messages.
    settings : dict
        Scoring-time parameters of the online monitor (``threshold``,
        ``window``, ``adaptive_confidence``, ``alarm_rule``, ``on_delay``,
        ``off_delay``, ``top``).
    nan_policy : {"score", "error"}, default "score"
    decimal : str, optional
    max_gap : float, optional
    ignore_denoiser : bool, default False
    causal_denoiser : str or Path, optional
    out : str or Path, optional
        Per-row results (CSV).
    sample_rows : int, default 10
    log : callable, optional
    """

    def __init__(
        self,
        saved: Any,
        model_path: str,
        settings: dict[str, Any],
        *,
        nan_policy: str | None = "score",
        decimal: str | None = None,
        max_gap: float | None = None,
        ignore_denoiser: bool = False,
        causal_denoiser: str | Path | None = None,
        out: str | Path | None = None,
        sample_rows: int = 10,
        log: Callable[[str], None] | None = None,
    ) -> None:
        from .streaming import OnlineMonitor
        from .wavelets import CausalWaveletDenoiser

        self.reading = saved.reading or {}
        self._log = log or _default_log
        self.input_name = ""
        # the dead and frozen tags fit left out: said once when one comes alive
        self.silent_tags = SilentTags.from_reading(self.reading)
        self.revived: set[str] = set()
        self.silent_positions: dict[str, int] = {}
        denoiser = None
        if isinstance(saved.denoiser, CausalWaveletDenoiser) and not ignore_denoiser:
            denoiser = saved.denoiser  # the model's own causal de-noiser
        elif saved.denoiser is not None and not ignore_denoiser:
            raise DataError(
                f"{model_path} de-noises with the offline WaveletDenoiser, which is "
                "not causal and cannot run on a stream. Fit with --denoise (causal), "
                "or pass --ignore-denoiser to monitor the raw rows."
            )
        if causal_denoiser:
            try:
                document = json.loads(Path(causal_denoiser).read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise DataError(f"{causal_denoiser}: cannot be read ({exc}).") from None
            denoiser = CausalWaveletDenoiser.from_dict(document)
        self.model = saved.monitor
        self.names = [str(v) for v in self.model.feature_names_in_]
        self.monitor = OnlineMonitor(
            self.model,
            denoiser=denoiser,
            contributions=True,
            missing="score" if (nan_policy or "score") == "score" else "error",
            **settings,
        )
        self.last_time: float | None = None  # the last good row's time ...
        self.last_token = ""  # ... as read
        self.time_name: str | None = None
        self.time_index: int | None = None
        self.pending_events: list[dict[str, Any]] = []
        self.pending_samples: list[tuple] = []
        self.sample_rows = max(1, int(sample_rows))
        self.out_path = None if out is None else Path(out)
        self.out: Any = None
        self.out_header_pending = False
        self._init_quality(saved, nan_policy, decimal, max_gap)

    def _init_quality(
        self,
        saved: Any,
        nan_policy: str | None,
        decimal: str | None,
        max_gap: float | None,
    ) -> None:
        """Missing-value scoring, the data-quality reference of the model and
        the gap limit (:func:`faultwatch.scoring.gap_limit`)."""
        from .scoring import ScoringState, gap_limit, model_operating, model_reference

        self.nan_policy = nan_policy or "score"
        self.decimal = self.reading.get("decimal") or "."
        if decimal:
            self.decimal = decimal
        self._parsed_lines: list[int] = []
        self._parsed_status: np.ndarray | None = None
        self._parsed_stamps: np.ndarray | None = None
        self.pending_quality: list[dict[str, Any]] = []
        self.quality_counts: dict[tuple[str, str | None], int] = {}
        reference = model_reference(saved, max_gap=max_gap)
        if reference is not None and not all(n in self.names for n in reference.names):
            reference = None
        self.quality_reference = reference
        self.max_gap = gap_limit(reference, max_gap)
        self.scoring = ScoringState()
        operating = model_operating(saved)
        if operating is not None and not all(n in self.names for n in operating.names):
            operating = None
        self.operating = operating
        # the model file's accepted offsets: a checkpoint's reference is used
        # on resume only while the model file still has these
        self.model_offset = None if operating is None else operating.offset.tolist()
        self.in_new_state = False  # the open alarm event was said to be one
        self.state_fault_start: int | None = None  # the fault event said last
        self.pending_states: list[dict[str, Any]] = []  # new-state events
        # the last rows scored (before the accepted offset), for an acceptance
        self.recent = np.empty((0, len(self.names)))

    @property
    def quality_state(self) -> Any:
        """The data-quality checks' state (:class:`faultwatch.quality.QualityState`)."""
        return self.scoring.quality

    @property
    def time_mark(self) -> TimeMark | None:
        """The last good row's time (:class:`faultwatch.io.TimeMark`), or None."""
        if self.last_time is None:
            return None
        return TimeMark(self.last_time, self.last_token)

    @time_mark.setter
    def time_mark(self, mark: TimeMark | None) -> None:
        self.last_time, self.last_token = (None, "") if mark is None else mark

    def load_quality(self, state: dict[str, Any] | None) -> None:
        """Continue the data-quality checks from a stored state."""
        from .quality import QualityState

        if state is not None:
            self.scoring.quality = QualityState.from_dict(state)

    def state_dict(self) -> dict[str, Any]:
        """The JSON-able stream state of a checkpoint: the online monitor's
        (:meth:`~faultwatch.streaming.OnlineMonitor.state_dict`) plus
        ``scoring``, the :class:`~faultwatch.scoring.ScoringState` (detector
        state, data-quality state, last time, rows), and, with an operating
        reference, ``operating``: the reference with the states accepted on
        the dashboard (:meth:`faultwatch.operating.OperatingReference.to_dict`),
        the model file's offsets it started from, whether the open alarm
        event was said to be a new operating state, and the last ``window``
        rows scored (what an acceptance takes)."""
        state = {**self.monitor.state_dict(), "scoring": self.scoring.to_dict()}
        if self.operating is not None:
            state["operating"] = {
                "reference": self.operating.to_dict(),
                "model_offset": self.model_offset,
                "in_new_state": self.in_new_state,
                "fault_start": self.state_fault_start,
                "recent": [
                    [float(v) if np.isfinite(v) else None for v in row]
                    for row in self.recent
                ],
            }
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`state_dict` output. A checkpoint written before
        the ``scoring`` entry resumes from the monitor's detector state, the
        stored data-quality state and the last good row's time."""
        from .scoring import ScoringState

        self.monitor.load_state_dict(state)
        model = self.monitor.model
        stored = state.get("scoring")
        if stored is None:  # an older checkpoint
            stored = {
                "detector": state.get("detector_state"),
                "quality": None
                if self.scoring.quality is None
                else self.scoring.quality.to_dict(),
                "last_time": self.last_time,
                "rows": self.monitor.n_rows,
            }
        try:
            self.scoring = ScoringState.from_dict(stored, model=model)
            self._load_operating(state.get("operating"))
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"Corrupt checkpoint ({exc!r}).") from None

    def _load_operating(self, stored: dict[str, Any] | None) -> None:
        """Continue with the operating reference of a checkpoint (the states
        accepted on the dashboard) while the model file's reference is the
        one it started from; after ``faultwatch accept`` changed the model
        file, the file's reference is used (said in one line). A checkpoint
        without one (written before it, or by a model without a reference)
        keeps the model's."""
        from .operating import OperatingReference

        if stored is None or self.operating is None:
            return
        self.in_new_state = bool(stored["in_new_state"])
        self.state_fault_start = stored.get("fault_start")
        recent = np.array(
            [[np.nan if v is None else v for v in row] for row in stored["recent"]],
            dtype=np.float64,
        )
        self.recent = recent.reshape(len(stored["recent"]), len(self.names))
        if stored["model_offset"] != self.model_offset:
            self._log(
                "the model file's operating reference changed since the checkpoint "
                "('faultwatch accept'): scoring against the model file's; states "
                "accepted on the dashboard before are not carried over"
            )
            return
        self.operating = OperatingReference.from_dict(stored["reference"])

    def watch_columns(self, columns: list[str], time_name: str | None) -> None:
        """The input's columns are known: where its time and the tags fit left
        out are."""
        self.time_name = time_name
        self.time_index = None if time_name is None else columns.index(time_name)
        self.silent_positions = {
            name: columns.index(name)
            for name in self.silent_tags.names
            if name in columns
        }

    def score(
        self,
        X: np.ndarray,
        times: list[str],
        lines: list[int],
        status: np.ndarray | None,
        stamps: np.ndarray | None,
    ) -> None:
        """Score good rows (input lines ``lines``; status cells and time stamps
        as :func:`faultwatch.io.check_block` found them)."""
        self._parsed_lines = lines
        self._parsed_status = status
        self._parsed_stamps = stamps
        self._score_batch(X, times)

    def _quality_columns(self, scored: Any, first: int) -> dict[str, list] | None:
        """The data-quality flags of a scored batch (``first``: its first
        stream row) as ``--out`` cells (None without ``--out``); their events
        are kept for the next commit (``kind`` ``'data-quality'``, rows as
        input line numbers)."""
        check = scored.check
        if check is None:
            return None
        lines = self._parsed_lines
        for event in scored.quality_events():
            start = lines[event["start"] - first]
            end = lines[event["end"] - 1 - first] + 1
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
                self._log(
                    f"{self.input_name}: line {start}: data quality: {event['kind']}"
                    + (f" '{event['tag']}'" if event["tag"] else "")
                    + " (further ones go to the events table only)"
                )
        if self.out is None:
            return None
        return {
            name: [_Cell(v) if v else _EMPTY for v in values]
            if values.dtype == object
            else values.tolist()
            for name, values in check.columns().items()
        }

    def score_chunk(
        self,
        X: np.ndarray,
        times: list[str] | None,
        *,
        stamps: np.ndarray | None,
        status: np.ndarray | None = None,
        quality: bool = True,
    ) -> tuple[Any, Any, np.ndarray]:
        """Score rows as ``faultwatch monitor`` does
        (:func:`faultwatch.scoring.score_table`: rows with missing values, gap
        restarts, with ``quality`` the data-quality flags; the state carried
        from the last chunk), after the causal de-noiser (complete rows only: a
        missing value would spoil its memory), then the online monitor's alarm
        delays and events.

        Parameters
        ----------
        X : ndarray of shape (n, m)
            The model's variables as read (NaN: missing).
        times : list of str, optional
            The rows' time tokens (stored with the events).
        stamps : ndarray of float, optional
            The rows' times as numbers (gap restarts, ``dq_gap``).
        status : ndarray of bool, shape (n, m), optional
            Cells that held a status word.
        quality : bool, default True
            Run the data-quality checks of the model's reference.

        Returns
        -------
        online : OnlineResult
        scored : ScoredTable
        values : ndarray
            The rows the detector scored (after the de-noiser).
        """
        import pandas as pd

        from .scoring import score_table

        values = X
        denoiser = self.monitor.denoiser
        if denoiser is not None:
            complete = ~np.isnan(X).any(axis=1)
            values = X.copy()
            if complete.any():
                values[complete] = np.asarray(denoiser.update(X[complete]))
        names = self.monitor.model.variables_
        scored = score_table(
            self.monitor.model,
            pd.DataFrame(values, columns=names, copy=False),
            stamps=stamps,
            status=status,
            reference=self.quality_reference if quality else None,
            max_gap=self.max_gap,
            state=self.scoring,
            raw=None
            if denoiser is None
            else pd.DataFrame(X, columns=names, copy=False),
            frame=False,
            operating=self.operating,
        )
        self.scoring = scored.state
        online = self.monitor.track(scored.result, values, time=times)
        return online, scored, values

    def _score_batch(self, X: np.ndarray, times: list[str]) -> None:
        """Score parsed rows (:meth:`score_chunk`); every row goes to
        ``--out``, the data-quality events to the next commit."""
        first = self.scoring.rows
        online, scored, values = self.score_chunk(
            X,
            times if self.time_index is not None else None,
            stamps=self._parsed_stamps,
            status=self._parsed_status,
        )
        self.pending_events.extend(online.closed_events)
        self._keep_samples(online, values, times)
        self.record_new_states(
            scored, first, online, times if self.time_index is not None else None
        )
        if self.operating is not None:
            keep = self.operating.window
            self.recent = np.vstack([self.recent, values])[-keep:]
        quality = self._quality_columns(scored, first)
        if self.out is not None:
            columns = scored.result.columns
            extra = {
                "n_missing": np.asarray(columns["n_missing"]).tolist(),
                "status": [_Cell(v) for v in columns["status"]],
            }
            self._write_out(
                online, times, {**extra, **(quality or {})}, scored=scored.result.scored
            )

    def record_new_states(
        self,
        scored: Any,
        first: int,
        online: Any,
        times: list[str] | None,
        lines: list[int] | None = None,
    ) -> None:
        """One log line and one ``events`` row (kept for the next commit) per
        alarm event that reaches a new operating state
        (:mod:`faultwatch.operating`): the tags that moved, at the input line
        and stream row where it was first seen, with their shifts there (so
        the row does not depend on where batches end); an event said in an
        earlier batch is not said again, nor a second one within the same
        fault event (the online monitor's, after the alarm delays: the
        detector's alarm may drop for a row while the plant sits there).
        ``lines``: the input line of each scored row (default the lines of
        :meth:`score`)."""
        from .operating import SINGLE_TAG_NOTE, describe_moved

        lines = self._parsed_lines if lines is None else lines
        alarm = scored.result.alarm
        events = scored.new_state_events()
        for event in events:
            row = event["start"] - first
            if self.in_new_state and alarm[: row + 1].all():
                continue  # the event said already, continued in this batch
            record = self._new_state_event(
                event["start"], scored.states.moved[row], online, times, row
            )
            fault_start = record["fault_start"]
            if fault_start is not None and fault_start == self.state_fault_start:
                continue  # this fault event has its new state already
            self.state_fault_start = fault_start
            moved = scored.states.moved[row]
            bias = f" ({SINGLE_TAG_NOTE})" if len(moved) == 1 else ""
            self._log(
                f"{self.input_name}: line {lines[row]}: {event['kind']}? "
                f"the alarm persists while the plant is steady at new levels of "
                f"{describe_moved(moved, top=4)}{bias}; if that is "
                "normal, accept it on the dashboard or with 'faultwatch accept'"
            )
            self.pending_states.append(record)
        if not len(alarm):
            return
        continued = self.in_new_state and bool(alarm.all())
        reached = bool(events) and events[-1]["end"] == first + len(alarm)
        self.in_new_state = bool(alarm[-1]) and (continued or reached)

    def _new_state_event(
        self,
        start: int,
        moved: dict[str, float],
        online: Any,
        times: list[str],
        row: int,
    ) -> dict[str, Any]:
        """A new operating state first seen at stream row ``start`` (``row``
        of the batch) as an ``events`` row's fields: the tags that moved and
        their shifts (training sd) as the blamed variables, the largest as
        the peak, and the start of the fault event it belongs to (open, or
        closed in this batch; None while the alarm delay holds it back)."""
        from .operating import NEW_STATE_KIND

        candidates = [*online.closed_events, self.monitor.open_event]
        fault = next(
            (
                e
                for e in candidates
                if e is not None
                and e["start"] <= start
                and (e["end"] is None or start < e["end"])
            ),
            None,
        )
        when = times[row] if times else None
        return {
            "start": start,
            "end": start + 1,
            "start_time": when,
            "end_time": when,
            "statistic": "steady shift (sd)",
            "peak": max(abs(z) for z in moved.values()),
            "peak_row": start,
            "n_rows": 1,
            "top": [[tag, z] for tag, z in moved.items()],
            "kind": NEW_STATE_KIND,
            "fault_start": None if fault is None else int(fault["start"]),
        }

    def accept_state(self, request: dict[str, Any]) -> tuple[str, dict, str]:
        """Apply a dashboard request to accept the current operating state
        (:func:`faultwatch.alarmfile.pending_acceptances`): the reference moves
        to the mean of the last ``window`` rows scored
        (:meth:`faultwatch.operating.OperatingReference.accept`), and later
        rows are scored against it.

        Parameters
        ----------
        request : dict
            ``id``, ``event_id``, ``who``, ``comment``, ``at``.

        Returns
        -------
        outcome : {"applied", "refused"}
        offsets : dict
            Tag -> {"offset": accepted mean minus training mean, "sd": the
            same in training standard deviations}, the tags that moved
            (empty when refused).
        reason : str
            Why it was refused (empty when applied).
        """
        import pandas as pd

        operating = self.operating
        if operating is None:
            return "refused", {}, "the model has no operating reference"
        if len(self.recent) < operating.window:
            return (
                "refused",
                {},
                f"fewer than {operating.window} rows scored (the steadiness window)",
            )
        names = self.monitor.model.variables_
        last = self.scoring.rows
        before = operating.offset.copy()
        try:
            offsets = operating.accept(
                pd.DataFrame(self.recent, columns=names),
                rows=f"{last - len(self.recent)}:{last}",
                source=f"dashboard, event {request['event_id']}",
                note=f"{request['who']}: {request['comment']}".rstrip(": "),
                when=str(request["at"]),
            )
        except DataError as exc:
            return "refused", {}, str(exc)
        if self.scoring.operating is not None:  # the test's window, moved too
            self.scoring.operating.tail = self.scoring.operating.tail - (
                operating.offset - before
            )
        scale = dict(zip(operating.names, operating.scale, strict=True))
        return (
            "applied",
            {t: {"offset": o, "sd": o / float(scale[t])} for t, o in offsets.items()},
            "",
        )

    def quality_rows(self) -> list[tuple]:
        """The pending data-quality events as ``events`` rows."""
        return [
            (
                event["start"],
                event["end"],
                None,
                None,
                event["kind"],
                event.get("length"),
                None,
                event["n_rows"],
                None,
                json.dumps([] if event["tag"] is None else [[event["tag"], None]]),
                "data-quality",
                None,
                None,
            )
            for event in self.pending_quality
        ]

    def check_revived(self, rows: list[list[str]], numbers: list[int]) -> None:
        """One log line for each tag that fit left out as dead or frozen and
        that holds other values in these rows (fields of lines ``numbers``)."""
        import pandas as pd

        for name, k in self.silent_positions.items():
            if name in self.revived:
                continue
            cells = [row[k].strip() for row in rows]
            if self.decimal != ".":
                cells = [cell.replace(self.decimal, ".") for cell in cells]
            values, _ = cell_numbers(pd.Series(cells, dtype=object))
            finite = values[np.isfinite(values)]
            if not finite.size:
                continue
            observed = {
                name: (int(finite.size), float(finite.min()), float(finite.max()))
            }
            found = self.silent_tags.revived(observed)
            if found:
                self.revived.add(name)
                self._log(
                    f"{self.input_name}: lines {numbers[0]}-{numbers[-1]}: tag "
                    f"{found[0]}, left out at fit, has come alive (not scored; fit "
                    "again to use it)"
                )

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
            block = X[rows]
            present = np.isfinite(block)
            counts = present.sum(axis=0)
            with np.errstate(invalid="ignore", divide="ignore"):
                # the mean of each variable's values present (NaN: none present)
                means = np.where(present, block, 0.0).sum(axis=0) / counts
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

    def open_out(self, resume: dict[str, Any] | None) -> None:
        path = self.out_path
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


class Watcher(LineWatcher):
    """The state machine behind ``faultwatch watch`` (see the module docstring).

    Parameters
    ----------
    model : str or Path
        Model file from ``faultwatch fit``.
    source : str
        A CSV file with a header line, ``-`` for standard input, or a live
        source (``opc.tcp://HOST:PORT``, ``mqtt://HOST:PORT/TOPIC``; needs
        ``open_live``).
    alarms : str or Path
        The SQLite alarms file (:mod:`faultwatch.alarmfile`; created if needed).
    out : str or Path, optional
        Per-row results (CSV), the columns of ``faultwatch monitor``.
    checkpoint : str or Path, optional
        Also write the checkpoint as JSON here after each commit.
    follow : bool, default False
        Keep reading as the file grows (``tail -f``).
    map_path : str, optional
        Live sources: map of model variable -> node id or payload key.
    threshold, window, adaptive_confidence, alarm_rule : optional
        Scoring-time parameters of the detector (default: the model's).
    on_delay, off_delay : int, default 0
        Alarm delays (:class:`~faultwatch.streaming.OnlineMonitor`).
    top : int, default 3
        Variables to blame stored with each event.
    time_column : str or None, default "auto"
        The time column (``"auto"``: as fitted, else ``time``, ``timestamp``,
        ``datetime`` or ``date``; ``"none"``: none).
    sep : str, optional
        Field separator (default: as fitted if it splits the header, else
        sniffed).
    nan_policy : {"score", "error"}, default "score"
        Rows with an empty cell or a status word: scored with the variables
        present (or an empty alarm), or recorded as bad rows.
    decimal : str, optional
        Decimal mark (default: as fitted, else ``.``).
    max_gap : float, optional
        A longer step in time is a data-quality gap event and restarts the
        detector, as in ``faultwatch monitor`` (default: the model's
        data-quality reference; without one, no restarts).
    ignore_extra : bool, default False
        Ignore columns that are not in the model.
    ignore_denoiser : bool, default False
        Monitor raw rows with a model fitted with a de-noiser.
    causal_denoiser : str or Path, optional
        JSON of a fitted :class:`~faultwatch.wavelets.CausalWaveletDenoiser`.
    batch_rows : int, default 1000
        Most rows scored per batch.
    checkpoint_every : int, default 10000
        Commit after this many rows ...
    checkpoint_seconds : float, optional
        ... or this many seconds (default 1 for a live source, else 5).
    sample_rows : int, default 10
        Rows per stored dashboard sample.
    keep_samples : int, default 200000
        Newest dashboard samples kept.
    poll : float, default 0.2
        Seconds between looks at an input that has not grown.
    reset : bool, default False
        Forget the checkpoint and everything stored; start over.
    open_live : callable, optional
        ``open_live(url, variables, map_path=..., poll=...)`` opens a live
        source (:func:`faultwatch.live.sources.open_source`).
    log : callable, optional
        Where the progress and warning lines go (default: standard error).
    """

    def __init__(
        self,
        model: str | Path,
        source: str,
        alarms: str | Path,
        *,
        out: str | Path | None = None,
        checkpoint: str | Path | None = None,
        follow: bool = False,
        map_path: str | None = None,
        threshold: str | None = None,
        window: int | None = None,
        adaptive_confidence: float | None = None,
        alarm_rule: str | None = None,
        on_delay: int = 0,
        off_delay: int = 0,
        top: int = 3,
        time_column: str | None = "auto",
        sep: str | None = None,
        nan_policy: str | None = "score",
        decimal: str | None = None,
        max_gap: float | None = None,
        ignore_extra: bool = False,
        ignore_denoiser: bool = False,
        causal_denoiser: str | Path | None = None,
        batch_rows: int = 1000,
        checkpoint_every: int = 10000,
        checkpoint_seconds: float | None = None,
        sample_rows: int = 10,
        keep_samples: int = 200_000,
        poll: float = 0.2,
        reset: bool = False,
        open_live: Callable[..., Any] | None = None,
        log: Callable[[str], None] | None = None,
    ) -> None:
        from .io import load_model

        self.input = str(source)
        self.checkpoint_path = None if checkpoint is None else Path(checkpoint)
        self.follow = bool(follow)
        self.map_path = map_path
        self.time_column = time_column
        self.sep_option = sep
        self.ignore_extra = bool(ignore_extra)
        self.batch_rows = max(1, int(batch_rows))
        self.checkpoint_every = checkpoint_every
        if checkpoint_seconds is None:  # live: 1 s, else 5 s
            checkpoint_seconds = 1.0 if "://" in self.input else 5.0
        self.checkpoint_seconds = checkpoint_seconds
        self.poll = poll
        self.reset = bool(reset)
        self.open_live = open_live
        self._log = log or _default_log
        saved = load_model(model)
        self.excluded = set((saved.metadata or {}).get("excluded_columns", []))
        # what fit read and decided (model format 2): used unless given here
        self.reading = saved.reading or {}
        self.excluded |= set(self.reading.get("excluded_columns", []))
        self.excluded |= set(self.reading.get("dropped_constant", []))
        self.excluded |= set((saved.metadata or {}).get("dropped_constant", []))
        self.stream = AssetStream(
            saved,
            str(model),
            {
                "threshold": threshold,
                "window": window,
                "adaptive_confidence": adaptive_confidence,
                "alarm_rule": alarm_rule,
                "on_delay": on_delay,
                "off_delay": off_delay,
                "top": top,
            },
            nan_policy=nan_policy,
            decimal=decimal,
            max_gap=max_gap,
            ignore_denoiser=ignore_denoiser,
            causal_denoiser=causal_denoiser,
            out=out,
            sample_rows=sample_rows,
            log=self._log,
        )
        self.names = self.stream.names
        self.model_card = {  # for the dashboard (table watch_info)
            "model": str(model),
            "kind": type(self.stream.model).__name__,
            "summary": self.stream.model.summary(),
            "variables": self.names,
            "metadata": saved.metadata or {},
            "input": self.input,
        }
        self.stop_requested = False
        self.db = connect(alarms)
        self._start_counters()
        self.keep_samples = max(1, int(keep_samples))
        self.source: Any = None
        if not self.reset:  # the stored data-quality state
            self.stream.load_quality(load_quality_state(self.db))

    # -- checkpoint ----------------------------------------------------------------

    def _commit(self) -> None:
        """Flush ``out``, then commit events, bad rows, samples, data-quality
        events and state and the checkpoint in one transaction."""
        stream = self.stream
        if stream.out is not None:
            stream.out.flush()
            os.fsync(stream.out.fileno())
            out_offset = stream.out.tell()
        else:
            out_offset = 0
        acceptances = self._apply_acceptances()
        state = stream.state_dict()
        events = [event_row(event) for event in stream.pending_events]
        events += self._outage_rows()
        events += stream.quality_rows()
        events += [event_row(event) for event in stream.pending_states]
        write_checkpoint(
            self.db,
            Checkpoint(
                rows_scored=stream.monitor.n_rows,
                lines_consumed=self.lines_consumed,
                input_offset=self.input_offset,
                out_offset=out_offset,
                last_time=stream.last_time,
                monitor_state=json.dumps(state, allow_nan=False),
                events=events,
                bad_rows=self.pending_bad,
                samples=stream.pending_samples,
                keep_samples=self.keep_samples,
                card=self.model_card,
                quality_state=None
                if stream.quality_state is None
                else stream.quality_state.to_dict(),
                acceptances=acceptances,
            ),
        )
        self.model_card = None
        stream.pending_samples = []
        stream.pending_quality = []
        stream.pending_events = []
        stream.pending_states = []
        self._committed(len(events))
        if self.checkpoint_path is not None:
            write_checkpoint_json(
                self.checkpoint_path,
                {
                    "rows_scored": stream.monitor.n_rows,
                    "lines_consumed": self.lines_consumed,
                    "input_offset": self.input_offset,
                    "out_offset": out_offset,
                    "last_time": stream.last_time,
                    "monitor": state,
                },
            )

    def _apply_acceptances(self) -> list[tuple]:
        """Apply the dashboard's pending acceptances of a new operating state
        (:meth:`AssetStream.accept_state`), each logged in one line; their
        outcomes for this commit's transaction
        (:attr:`faultwatch.alarmfile.Checkpoint.acceptances`)."""
        outcomes = []
        for request in pending_acceptances(self.db):
            outcome, offsets, reason = self.stream.accept_state(request)
            who = f"event {request['event_id']}, by {request['who']}"
            if outcome == "applied":
                moved = ", ".join(
                    f"'{tag}' ({o['sd']:+.1f} sd)" for tag, o in offsets.items()
                )
                self._log(
                    f"{self.input_name}: new operating state accepted as normal "
                    f"({who}) after {self.stream.scoring.rows} scored row(s): the "
                    f"reference moved on {moved or 'no tag (already there)'}"
                )
            else:
                self._log(
                    f"{self.input_name}: acceptance of a new operating state "
                    f"({who}) refused: {reason}"
                )
            outcomes.append(
                (
                    datetime.now().isoformat(timespec="seconds"),
                    outcome,
                    json.dumps(offsets) if outcome == "applied" else None,
                    reason or None,
                    request["id"],
                )
            )
        return outcomes

    def _outage_rows(self) -> list[tuple]:
        """The live source's outages that ended, logged, as ``events`` rows."""
        take = getattr(self.source, "take_outages", None)
        rows = []
        for outage in take() if take is not None else []:
            self._log(
                f"{self.input_name}: outage from {outage['start_time']} to "
                f"{outage['end_time']} ({outage['seconds']:.1f} s): {outage['reason']}"
            )
            rows.append(
                (
                    self.stream.monitor.n_rows,
                    self.stream.monitor.n_rows,
                    outage["start_time"],
                    outage["end_time"],
                    "outage",
                    outage["seconds"],
                    None,
                    0,
                    None,
                    json.dumps([[name, None] for name in self.names]),
                    "data-quality",
                    None,
                    None,
                )
            )
        return rows

    # -- input ----------------------------------------------------------------------

    def _open_input(self, resume: dict[str, Any] | None) -> LineSource:
        if "://" in self.input:
            return self._open_live_input(resume)
        self.input_name = "<stdin>" if self.input == "-" else self.input
        source, header_line, _ = open_lines(
            self.input,
            follow=self.follow,
            poll=self.poll,
            resume=resume,
            stopped=lambda: self.stop_requested,
            on_header=lambda line: self._set_columns(
                line.decode("utf-8", errors="replace")
            ),
        )
        self._position(header_line, resume)
        return source

    def _read_header(self, source: Any) -> bytes:
        return read_header(source, self.input_name, lambda: self.stop_requested)

    def _set_columns(self, header: str) -> None:
        """Resolve the header's columns (:func:`faultwatch.io.resolve_columns`)."""
        header = header.strip("\r\n").lstrip("\ufeff")
        remembered = self.reading.get("sep")
        if remembered and len(next(csv.reader([header], delimiter=remembered))) < 2:
            remembered = None  # the model's separator does not split this header
        self.sep, self.columns, _ = header_columns(
            header, self.sep_option or remembered
        )
        time_column = self.time_column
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
        if resolved.extra and not self.ignore_extra:
            raise DataError(
                f"{self.input_name}: column(s) {resolved.extra} are not in the model. "
                "Pass --ignore-extra to leave them out."
            )
        self.n_fields = len(self.columns)
        self.time_name = resolved.time_name
        self.stream.input_name = self.input_name
        self.stream.watch_columns(self.columns, self.time_name)

    def _parse(
        self, lines: list[bytes], first_line: int
    ) -> tuple[np.ndarray, list[str]]:
        """Good rows as an array, plus their time tokens; bad ones are recorded.

        A row with the wrong number of fields is bad here; the cells of the others
        are read as :func:`faultwatch.io.read_table` reads a file and checked by
        :func:`faultwatch.io.check_block` (the time against the last good row).
        """
        stream = self.stream
        numbers: list[int] = []
        texts: list[str] = []
        silent: list[list[str]] = []
        watching = bool(set(stream.silent_positions) - stream.revived)
        for k, raw in enumerate(lines):
            text = raw.decode("utf-8", errors="replace").rstrip("\r\n")
            if not text.strip():
                continue
            fields = next(csv.reader([text], delimiter=self.sep))
            n = len(fields)
            if n != self.n_fields:
                self._bad(first_line + k, f"{n} fields, expected {self.n_fields}", text)
                continue
            numbers.append(first_line + k)
            texts.append(text)
            if watching:
                silent.append(fields)
        if silent:
            stream.check_revived(silent, numbers)
        if not texts:
            return np.empty((0, len(self.names))), []
        frame = read_lines_frame(
            texts,
            self.columns,
            [*self.names, *([] if self.time_name is None else [self.time_name])],
            sep=self.sep,
            time_name=self.time_name,
            decimal=stream.decimal,
        )
        if self.time_name is not None:
            frame[self.time_name] = frame[self.time_name].str.strip()
        last = stream.time_mark
        scoring = stream.nan_policy == "score"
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
            stream.time_mark = check.last_time
        times = [] if self.time_name is None else frame[self.time_name][good].tolist()
        # for the data-quality checks of the same rows (AssetStream.score)
        self.parsed = (
            [n for n, ok in zip(numbers, good, strict=True) if ok],
            None if check.status is None else check.status[good],
            None if check.stamps is None else check.stamps[good],
        )
        return check.values[good], times

    # -- live sources and the dashboard's samples (docs/live.md) ----------------------

    def _open_live_input(self, resume: dict[str, Any] | None) -> Any:
        """An OPC UA or MQTT source (:mod:`faultwatch.live.sources`).

        A live source is never re-read: on resume the detector goes on from its
        checkpoint with the rows that arrive from now on.
        """
        if self.open_live is None:
            raise DataError(
                f"{self.input}: unknown kind of input; give a file or - (stdin) "
                "(a live source needs open_live)."
            )
        self.input_name = self.input
        source = self.open_live(
            self.input, self.names, map_path=self.map_path, poll=self.poll
        )
        header_line = self._read_header(source)
        self._set_columns(header_line.decode("utf-8"))
        self._position(header_line, resume)
        return source

    # -- main loop --------------------------------------------------------------------

    def run(self) -> int:
        """Read, score and commit until the input ends or a stop is asked.

        Returns
        -------
        int
            0 (the exit code of the command).
        """
        resume = self._load_checkpoint()
        stream = self.stream
        stream.last_time = None if resume is None else resume["last_time"]
        stream.last_token = "" if stream.last_time is None else repr(stream.last_time)
        if resume is not None:
            stream.load_state_dict(json.loads(resume["monitor_state"]))
            self._log(
                f"resuming after {resume['rows_scored']} scored row(s) "
                f"({resume['lines_consumed']} line(s) read)"
            )
        source = self._open_input(resume)
        self.source = source
        stream.out = None
        stream.out_header_pending = False
        if stream.out_path is not None:
            stream.open_out(resume)
        if resume is None:
            self._commit()  # the starting point
        self._read_loop()
        if getattr(source, "live", False):
            source.close()  # an outage still going on goes into the last commit
        self._commit()
        still_open = stream.monitor.open_event
        self._log(
            f"{'stopped' if self.stop_requested else 'end of input'} after "
            f"{stream.monitor.n_rows} scored row(s)"
            + f"; {self.n_events} event(s) and "
            f"{self.n_bad} bad row(s) recorded this run"
            + (
                f"; an event is open since row {still_open['start']}"
                if still_open
                else ""
            )
        )
        self.db.close()
        if stream.out is not None:
            stream.out.close()
        if source.regular:
            os.close(source.fd)
        return 0

    def _take(self, lines: list[bytes], first_line: int) -> None:
        """Parse a batch of lines and score its good rows."""
        X, times = self._parse(lines, first_line)
        if X.shape[0]:
            self.stream.score(X, times, *self.parsed)
            self.rows_since_commit += X.shape[0]
        if self.stream.out is not None:
            self.stream.out.flush()
