"""Lines of text as they arrive: growing files, standard input, live sources.

``faultwatch watch`` and ``faultwatch fleet watch`` read their input line by
line, never blocking long, so they can commit checkpoints and stop on a signal
while the input is quiet:

- :class:`LineSource`: complete lines from a file descriptor (a regular file,
  followed as it grows like ``tail -f``, or a pipe), with byte offsets;
- :func:`open_lines`: open a file or standard input (``-``), read its header
  (:func:`read_header`) and, on resume, :func:`position` it where a
  checkpoint stopped (a byte offset in a file, a count of lines on stdin);
- :func:`read_lines_frame`: a batch of checked lines as a table, read as
  :func:`faultwatch.io.read_table` reads a file (then checked by
  :func:`faultwatch.io.check_block`); :func:`header_columns`: the separator
  and columns of a header line;
- :class:`LineWatcher`: the machine both watchers (:class:`faultwatch.watch.
  Watcher`, :class:`faultwatch.fleet.FleetWatcher`) are configurations of:
  the read loop, when to commit, bad rows, and the read position taken back
  from a checkpoint.

OPC UA and MQTT sources (:mod:`faultwatch.live.sources`) give the same
interface (``read(n)``, ``closed``, ``poll``, ``regular``; ``live = True``:
never re-read on resume); they are opened by the caller and handed to the
watcher, since ``live`` sits above this module.

May import: the standard library, pandas, :mod:`faultwatch.exceptions`,
:mod:`faultwatch.io` and :mod:`faultwatch.alarmfile` (inside a method).
"""

from __future__ import annotations

import csv
import io
import os
import select
import sys
import time as _time
from collections.abc import Callable, Sequence
from typing import Any

import pandas as pd

from .exceptions import DataError

__all__ = [
    "LineSource",
    "LineWatcher",
    "header_columns",
    "open_lines",
    "position",
    "read_header",
    "read_lines_frame",
]


class LineSource:
    """Complete lines from a file descriptor, with byte offsets; never blocks long.

    Parameters
    ----------
    fd : int
        An open file descriptor (closed by the caller).
    regular : bool
        A regular file (read to its end, then followed or closed), not a pipe.
    follow : bool
        At the end of a regular file, wait for more (``tail -f``).
    poll : float
        Longest wait for a pipe with no data [s].
    """

    live = False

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
    source : LineSource or a live source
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
) -> tuple[LineSource, bytes, str]:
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
    source : LineSource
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
    source = LineSource(fd, regular=regular, follow=follow, poll=poll)
    try:
        header = read_header(source, name, stopped)
        if on_header is not None:
            on_header(header)
        if resume is not None:
            position(source, path, resume)
    except BaseException:
        if regular:
            os.close(fd)
        raise
    return source, header, name


def position(source: LineSource, path: str, resume: dict[str, Any]) -> None:
    """Seek a file to the checkpointed offset, or skip stdin's consumed lines.

    Parameters
    ----------
    source : LineSource
        Just after its header.
    path : str
        The input's name, for the message.
    resume : dict
        ``input_offset`` (bytes from the file's start) and ``lines_consumed``
        (data lines after the header).

    Raises
    ------
    DataError
        The file is shorter than the offset, or stdin ends before the count.
    """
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


def read_lines_frame(
    texts: Sequence[str],
    columns: Sequence[str],
    usecols: Sequence[str],
    *,
    sep: str,
    time_name: str | None,
    decimal: str,
) -> pd.DataFrame:
    """Lines of delimited text (each with the header's number of fields) as a
    table of the columns ``usecols``.

    Parameters
    ----------
    texts : sequence of str
        The lines, without their newline.
    columns : sequence of str
        The header's column names.
    usecols : sequence of str
        The columns to read.
    sep : str
        Field separator.
    time_name : str or None
        The time column, read as text (stripped).
    decimal : str
        Decimal mark (with ``,``, decimal-comma cells of text columns too:
        :func:`faultwatch.io.comma_decimals`).

    Returns
    -------
    DataFrame
    """
    from .io import comma_decimals

    frame = pd.read_csv(
        io.StringIO("\n".join(texts)),
        sep=sep,
        header=None,
        names=list(columns),
        usecols=list(usecols),
        dtype=None if time_name is None else {time_name: str},
        skip_blank_lines=False,
        decimal=decimal,
    )
    if decimal == ",":
        frame = comma_decimals(frame, skip=[time_name])
    return frame


def header_columns(
    header_line: bytes | str, sep: str | None
) -> tuple[str, list[str], str]:
    """The separator and column names of a header line.

    Parameters
    ----------
    header_line : bytes or str
        The header line (newline and byte-order mark are removed).
    sep : str, optional
        The separator; sniffed (``,``, ``;`` or tab) when None.

    Returns
    -------
    sep : str
    columns : list of str
        Stripped of surrounding blanks.
    header : str
        The header line as text.
    """
    from .io import sniff_separator

    if isinstance(header_line, bytes):
        header_line = header_line.decode("utf-8", errors="replace")
    header = header_line.strip("\r\n").lstrip("\ufeff")
    sep = sep or sniff_separator([header])
    columns = [c.strip() for c in next(csv.reader([header], delimiter=sep))]
    return sep, columns, header


class LineWatcher:
    """The machine ``watch`` and ``fleet watch`` share: read lines in batches,
    hand them over, commit on a cadence, record bad rows, and take the read
    position back from a checkpoint.

    A subclass sets ``db`` (:func:`faultwatch.alarmfile.connect`), ``reset``,
    ``batch_rows``, ``checkpoint_every``, ``checkpoint_seconds``, ``poll``,
    ``input_name``, ``source`` and ``_log``
    and gives :meth:`_take` (score a batch of lines), :meth:`_commit` (one
    transaction, :func:`faultwatch.alarmfile.write_checkpoint`; it calls
    :meth:`_committed`) and, for inputs of several files, :meth:`_input_ended`
    and :meth:`_drain`.
    """

    #: Set by a signal handler: stop after the current batch.
    stop_requested = False

    def _start_counters(self) -> None:
        """Nothing pending, nothing committed yet in this run."""
        self.pending_bad: list[tuple[int, str, str]] = []
        self.rows_since_commit = 0
        self.last_commit = _time.monotonic()
        self.n_events = 0
        self.n_bad = 0

    def _load_checkpoint(self) -> dict[str, Any] | None:
        """The stored checkpoint (:func:`faultwatch.alarmfile.load_checkpoint`)
        of ``db``, after forgetting everything with ``reset``; None for a fresh
        start."""
        from .alarmfile import load_checkpoint, reset

        if self.reset:
            reset(self.db)
        return load_checkpoint(self.db)

    def _position(self, header: bytes, resume: dict[str, Any] | None) -> None:
        """The read position: just after the header, or the checkpoint's."""
        self.input_offset = len(header)
        self.lines_consumed = 0
        if resume is not None:
            self.input_offset = resume["input_offset"]
            self.lines_consumed = resume["lines_consumed"]

    def _bad(self, line_no: int, reason: str, text: str) -> None:
        """Log a bad row and keep it for the next commit."""
        self._log(
            f"{self.input_name}: line {line_no}: bad row ({reason}): {text[:200]}"
        )
        self.pending_bad.append((line_no, reason, text))

    def _commit_due(self) -> bool:
        """Enough rows, bad rows or seconds since the last commit."""
        return bool(
            self.rows_since_commit >= self.checkpoint_every
            or (self.pending_bad and len(self.pending_bad) >= self.checkpoint_every)
            or _time.monotonic() - self.last_commit >= self.checkpoint_seconds
        )

    def _committed(self, n_events: int) -> None:
        """Bookkeeping after a commit of ``n_events`` events and the pending
        bad rows."""
        self.n_events += n_events
        self.n_bad += len(self.pending_bad)
        self.pending_bad = []
        self.rows_since_commit = 0
        self.last_commit = _time.monotonic()

    def _take(self, lines: list[bytes], first_line: int) -> None:
        """Parse and score a batch of lines (``first_line``: the 1-based line
        number of the first)."""
        raise NotImplementedError

    def _commit(self) -> None:
        raise NotImplementedError

    def _input_ended(self) -> bool:
        """The current input ended: True to go on (``source`` is the next one,
        or None), False to stop reading."""
        return False

    def _drain(self) -> bool:
        """At the end of what has arrived: True to read on at once instead of
        waiting (a file to finish before the next one)."""
        return False

    def _read_loop(self) -> None:
        """Read, hand over and commit until the input ends or a stop is asked."""
        while self.source is not None and not self.stop_requested:
            lines = self.source.read(self.batch_rows)
            if not lines:
                if self.source.closed:
                    if self._input_ended():
                        continue
                    break
                if self._drain():
                    continue
                if self.rows_since_commit and (
                    _time.monotonic() - self.last_commit >= self.checkpoint_seconds
                ):
                    self._commit()
                if self.source.regular:
                    _time.sleep(self.poll)
                continue
            first_line = self.lines_consumed + 2  # 1-based, after the header
            self._take(lines, first_line)
            self.lines_consumed += len(lines)
            self.input_offset += sum(len(line) for line in lines)
            if self._commit_due():
                self._commit()
