"""Data quality beside fault detection: every row scored, broken sensors named.

This module holds

- :func:`score_rows`: score every row of data that may hold missing values with
  any detector. A detector with ``supports_missing`` (PCA) scores rows with
  the variables present; any other detector scores the complete rows, and the
  rest get an empty alarm and a status (never a silent drop). The detector's
  state restarts at the given ``breaks`` (gaps in the time axis).
- :class:`QualityReference` (learnt from the training data: range, longest run
  of identical values, sampling step) and :func:`check_quality`, which flags,
  per row and tag, a frozen (flat-lined) sensor, a value outside the training
  range by a margin, a status word in place of a value, and a sampling gap;
  causal, with a small :class:`QualityState` carried between chunks, so chunks
  give the batch flags.
- :func:`quality_events`: the flags as events (kind, tag, first and last row),
  the ``data-quality`` events of ``faultwatch monitor`` and ``watch``.
- :func:`quality_summary`: a :class:`QualitySummary` of a table (rows, gaps,
  duplicated times; per tag missing values, status words by word, frozen
  episodes and the longest flat run, out-of-range samples): the summary
  ``faultwatch fit`` and ``monitor`` print and ``monitor --report`` shows.

May import: NumPy, pandas, :mod:`faultwatch._base`, :mod:`faultwatch.exceptions`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from ._base import Detector, Result
from .exceptions import DataError

__all__ = [
    "QUALITY_KINDS",
    "QualityCheck",
    "QualityReference",
    "QualityState",
    "QualitySummary",
    "TagQuality",
    "check_quality",
    "gap_breaks",
    "quality_events",
    "quality_summary",
    "score_rows",
    "status_texts",
]

#: The kinds of data-quality flags, in the order of the output columns.
QUALITY_KINDS = ("frozen", "range", "status", "gap")


# ---------------------------------------------------------------------------
# every row scored
# ---------------------------------------------------------------------------


def status_texts(
    scored: np.ndarray, absent: np.ndarray, names: Sequence[str], reason: str
) -> np.ndarray:
    """The ``status`` column: ``ok``, ``missing: a, b`` or ``not scored: ...``
    for each row.

    Parameters
    ----------
    scored : ndarray of bool, shape (n,)
        Rows the detector scored.
    absent : ndarray of bool, shape (n, m)
        Missing cells.
    names : sequence of str
        The m variable names.
    reason : str
        Why a row was not scored.

    Returns
    -------
    ndarray of object, shape (n,)
    """
    out = np.full(scored.size, "ok", dtype=object)
    rows = np.flatnonzero(absent.any(axis=1) | ~scored)
    for i in rows.tolist():
        gone = ", ".join(names[j] for j in np.flatnonzero(absent[i]).tolist())
        if scored[i]:
            out[i] = f"missing: {gone}"
        elif gone:
            out[i] = f"not scored: {reason} (missing: {gone})"
        else:
            out[i] = "not scored"
    return out


def _empty_like(values: np.ndarray, n: int) -> np.ndarray:
    values = np.asarray(values)
    if values.dtype == bool:
        return np.zeros(n, dtype=bool)
    if np.issubdtype(values.dtype, np.number):
        return np.full(n, np.nan)
    return np.full(n, None, dtype=object)


def _place(parts: list[tuple[np.ndarray, Result]], n: int) -> dict[str, Any]:
    """The fields of results of some rows, placed at their rows of ``n``."""
    first = parts[0][1]
    stats = {k: np.full(n, np.nan) for k in first.statistics}
    limits = {k: np.full(n, np.nan) for k in first.statistics}
    exceed = {k: np.zeros(n, dtype=bool) for k in first.statistics}
    alarm = np.zeros(n, dtype=bool)
    scored = np.zeros(n, dtype=bool)
    columns = {k: _empty_like(v, n) for k, v in first.columns.items()}
    blame = None
    if first.blame is not None:
        blame = pd.DataFrame(np.nan, index=range(n), columns=first.blame.columns)
    for rows, result in parts:
        for k in stats:
            stats[k][rows] = result.statistics[k]
            limits[k][rows] = result.limits[k]
            exceed[k][rows] = result.exceed[k]
        alarm[rows] = result.alarm
        scored[rows] = True if result.scored is None else result.scored
        for k in columns:
            if k in result.columns:
                columns[k][rows] = np.asarray(result.columns[k])
        if blame is not None and result.blame is not None:
            blame.iloc[rows] = result.blame.to_numpy()
    return {
        "statistics": stats,
        "limits": limits,
        "exceed": exceed,
        "alarm": alarm & scored,
        "rule": first.rule,
        "columns": columns,
        "blame": blame,
        "threshold": first.threshold,
        "scored": scored,
    }


def score_rows(
    detector: Detector,
    X: pd.DataFrame | np.ndarray,
    *,
    state: Any = None,
    breaks: Sequence[int] = (),
    missing: bool | None = None,
    **params: Any,
) -> Result:
    """Score every row of ``X``, which may hold missing values (NaN).

    Parameters
    ----------
    detector : Detector
        A fitted detector.
    X : DataFrame or ndarray of shape (n, m)
        The detector's variables; NaN marks a missing value (inf is refused).
    state : optional
        The detector state of the previous chunk (``result.state``).
    breaks : sequence of int
        Rows (0-based, in ``X``) at which the detector's state restarts, e.g.
        the row after a gap in the time axis longer than ``--max-gap``
        (:func:`gap_breaks`): a dynamic model's lags and filters do not span
        the gap.
    missing : bool, optional
        Give the detector rows with missing values (default: if it
        ``supports_missing``); False scores the complete rows only.
    **params
        Passed to ``detector.evaluate`` (e.g. ``threshold`` for PCA).

    Returns
    -------
    Result
        One row per row of ``X``. ``scored`` says which rows were scored;
        ``columns`` gains ``n_missing`` (int) and ``status`` (``"ok"``,
        ``"missing: a, b"`` for a row scored with the variables present, or
        ``"not scored: ..."``; such rows have NaN statistics and an empty alarm
        in :meth:`Result.to_frame`).

    Notes
    -----
    A detector with ``supports_missing`` is called as ``evaluate(X, state=...,
    missing="score")`` and decides itself which rows it can score. Any other
    detector is given the complete rows only, consecutively (the rows with a
    missing value are skipped, as ``--nan-policy drop`` does, but keep their
    place in the output).
    """
    detector.check_fitted()
    names = detector.variables_
    if isinstance(X, pd.DataFrame):
        frame = X.reset_index(drop=True)
        values = frame.to_numpy(dtype=np.float64, na_value=np.nan)
        names = [str(c) for c in frame.columns]
    else:
        values = np.asarray(X, dtype=np.float64)
        if values.ndim != 2:
            raise DataError(f"X must be 2-D; got shape {values.shape}.")
        frame = pd.DataFrame(values, columns=names[: values.shape[1]])
    n = values.shape[0]
    if np.isinf(values).any():
        rows, cols = np.nonzero(np.isinf(values))
        raise DataError(
            f"X contains inf at row {int(rows[0])}, variable "
            f"'{names[int(cols[0])]}'. Remove infinite values first."
        )
    absent = np.isnan(values)
    own = detector.supports_missing if missing is None else bool(missing)
    if own and not detector.supports_missing:
        raise DataError(f"{detector.kind} does not score rows with missing values.")
    cuts = sorted({int(b) for b in breaks if 0 < int(b) < n})
    segments = np.split(np.arange(n), cuts)
    parts: list[tuple[np.ndarray, Result]] = []
    current = state
    for number, rows in enumerate(segments):
        if number > 0:
            current = None  # restart after a gap
        take = rows if own else rows[~absent[rows].any(axis=1)]
        if not take.size:
            continue
        part = frame.iloc[take]
        result = (
            detector.evaluate(part, state=current, missing="score", **params)
            if own
            else detector.evaluate(part, state=current, **params)
        )
        current = result.state
        parts.append((take, result))
    if parts:
        fields = _place(parts, n)
    else:  # nothing could be scored
        fields = {
            "statistics": {},
            "limits": {},
            "exceed": {},
            "alarm": np.zeros(n, dtype=bool),
            "rule": "none",
            "columns": {},
            "blame": None,
            "threshold": "fixed",
            "scored": np.zeros(n, dtype=bool),
        }
    if own:
        reason = "too few variables present"
    elif detector.supports_missing:
        reason = f"{detector.kind} is not given rows with missing values here"
    else:
        reason = f"{detector.kind} does not score rows with missing values"
    fields["columns"]["n_missing"] = absent.sum(axis=1).astype(np.int64)
    fields["columns"]["status"] = status_texts(fields["scored"], absent, names, reason)
    index = X.index if isinstance(X, pd.DataFrame) else None
    return Result(state=current, index=index, **fields)


def gap_breaks(stamps: np.ndarray | None, max_gap: float | None) -> list[int]:
    """Rows after a step in time longer than ``max_gap`` (NaN times skipped).

    Parameters
    ----------
    stamps : ndarray of shape (n,) or None
        Times as numbers (seconds for date-times).
    max_gap : float or None
        None gives no breaks.

    Returns
    -------
    list of int
    """
    if stamps is None or max_gap is None:
        return []
    stamps = np.asarray(stamps, dtype=np.float64)
    finite = np.flatnonzero(np.isfinite(stamps))
    if finite.size < 2:
        return []
    steps = np.diff(stamps[finite])
    return finite[1:][steps > max_gap].tolist()


# ---------------------------------------------------------------------------
# data-quality checks
# ---------------------------------------------------------------------------


def _runs(
    values: np.ndarray, last: np.ndarray, run: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Length of the run of identical values each cell ends (per column).

    ``last``/``run``: the value and run length before the first row (NaN / 0
    for a new series). A missing value has run 0 and ends the run.
    """
    n = values.shape[0]
    previous = np.vstack([last[None, :], values[:-1]]) if n else values
    same = (values == previous) & ~np.isnan(values)
    position = np.arange(n)[:, None]
    start = np.where(~same, position, -1)
    last_start = np.maximum.accumulate(start, axis=0) if n else start
    lengths = np.where(
        last_start >= 0, position - last_start + 1, position + 1 + run[None, :]
    ).astype(np.float64)
    lengths[np.isnan(values)] = 0
    if n:
        return lengths, values[-1].copy(), lengths[-1].copy()
    return lengths, last.copy(), run.copy()


@dataclass
class QualityReference:
    """What normal data look like, per tag, for :func:`check_quality`.

    Attributes
    ----------
    names : list of str
    low, high : ndarray of shape (m,)
        Training minimum and maximum.
    longest_run : ndarray of shape (m,)
        Longest run of identical consecutive values in the training data.
    step : float or None
        Median sampling step of the training data (seconds for date-times).
    frozen_factor : float, default 2.0
        A run longer than ``max(frozen_factor × longest_run, frozen_min)`` is
        a frozen sensor.
    frozen_min : int, default 10
    range_margin : float, default 0.25
        A value below ``low - margin·(high - low)`` or above ``high +
        margin·(high - low)`` is out of range.
    max_gap : float or None
        A step in time longer than this is a gap (default 5 × ``step``).
    """

    names: list[str]
    low: np.ndarray
    high: np.ndarray
    longest_run: np.ndarray
    step: float | None = None
    frozen_factor: float = 2.0
    frozen_min: int = 10
    range_margin: float = 0.25
    max_gap: float | None = None

    @classmethod
    def from_training(
        cls,
        runs: Sequence[pd.DataFrame],
        *,
        step: float | None = None,
        max_gap: float | None = None,
    ) -> QualityReference:
        """Learn the reference from training runs (DataFrames of the variables).

        Parameters
        ----------
        runs : sequence of DataFrame
            Fault-free runs with the same columns; NaN cells are ignored.
        step : float, optional
            Median sampling step of the training data.
        max_gap : float, optional
            Gap limit (default 5 × ``step``).

        Returns
        -------
        QualityReference
        """
        if not runs:
            raise DataError("No training runs to learn the data-quality reference.")
        names = [str(c) for c in runs[0].columns]
        pooled = pd.concat([run[names] for run in runs], ignore_index=True)
        values = pooled.to_numpy(dtype=np.float64, na_value=np.nan)
        with np.errstate(invalid="ignore"):
            low = np.nanmin(values, axis=0) if values.size else np.zeros(len(names))
            high = np.nanmax(values, axis=0) if values.size else np.zeros(len(names))
        longest = np.zeros(len(names))
        for run in runs:
            array = run[names].to_numpy(dtype=np.float64, na_value=np.nan)
            if array.shape[0]:
                lengths, _, _ = _runs(
                    array, np.full(len(names), np.nan), np.zeros(len(names))
                )
                longest = np.maximum(longest, lengths.max(axis=0))
        return cls(
            names=names,
            low=np.nan_to_num(low),
            high=np.nan_to_num(high),
            longest_run=longest,
            step=step,
            max_gap=max_gap
            if max_gap is not None
            else (None if step is None else 5 * step),
        )

    @property
    def frozen_limit(self) -> np.ndarray:
        """Run length above which a tag is frozen, per tag."""
        return np.maximum(self.frozen_factor * self.longest_run, self.frozen_min)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (stored in the model file's ``reading``)."""
        return {
            "names": list(self.names),
            "low": self.low.tolist(),
            "high": self.high.tolist(),
            "longest_run": self.longest_run.tolist(),
            "step": self.step,
            "frozen_factor": self.frozen_factor,
            "frozen_min": self.frozen_min,
            "range_margin": self.range_margin,
            "max_gap": self.max_gap,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> QualityReference:
        """Inverse of :meth:`to_dict`."""
        m = len(data["names"])
        return cls(
            names=[str(v) for v in data["names"]],
            low=np.asarray(data["low"], dtype=np.float64).reshape(m),
            high=np.asarray(data["high"], dtype=np.float64).reshape(m),
            longest_run=np.asarray(data["longest_run"], dtype=np.float64).reshape(m),
            step=None if data.get("step") is None else float(data["step"]),
            frozen_factor=float(data.get("frozen_factor", 2.0)),
            frozen_min=int(data.get("frozen_min", 10)),
            range_margin=float(data.get("range_margin", 0.25)),
            max_gap=None if data.get("max_gap") is None else float(data["max_gap"]),
        )


@dataclass
class QualityState:
    """What :func:`check_quality` carries between chunks of a stream.

    Attributes
    ----------
    last : ndarray of shape (m,)
        The last value of each tag (NaN: none yet, or missing).
    run : ndarray of shape (m,)
        The length of the run of identical values it ends.
    last_time : float or None
        The last time stamp seen.
    """

    last: np.ndarray
    run: np.ndarray
    last_time: float | None = None

    @classmethod
    def new(cls, m: int) -> QualityState:
        """The state before the first row of a series of ``m`` tags."""
        return cls(np.full(m, np.nan), np.zeros(m), None)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (NaN as None)."""
        return {
            "last": [None if np.isnan(v) else float(v) for v in self.last],
            "run": self.run.tolist(),
            "last_time": self.last_time,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> QualityState:
        """Inverse of :meth:`to_dict`."""
        return cls(
            np.array([np.nan if v is None else v for v in data["last"]], dtype=float),
            np.asarray(data["run"], dtype=np.float64),
            data.get("last_time"),
        )


@dataclass(frozen=True, eq=False)
class QualityCheck:
    """Data-quality flags of each row and tag (:func:`check_quality`).

    Attributes
    ----------
    flags : dict of str to ndarray of bool, shape (n, m)
        Per kind of :data:`QUALITY_KINDS` except ``gap``: which cells.
    gap : ndarray of bool, shape (n,)
        Rows after a gap in the time axis.
    gap_length : ndarray of shape (n,)
        The step before each row (NaN without a time).
    names : list of str
    state : QualityState
        To pass with the next chunk.
    first_row : int
    """

    flags: dict[str, np.ndarray]
    gap: np.ndarray
    gap_length: np.ndarray
    names: list[str]
    state: QualityState
    first_row: int = 0

    def columns(self) -> dict[str, np.ndarray]:
        """Per-row output columns: ``dq_frozen``, ``dq_range``, ``dq_status``
        (how many tags), ``dq_gap`` (0/1) and ``quality`` (text naming the tags,
        empty when all is well)."""
        out: dict[str, np.ndarray] = {
            f"dq_{kind}": self.flags[kind].sum(axis=1).astype(np.int64)
            for kind in ("frozen", "range", "status")
        }
        out["dq_gap"] = self.gap.astype(np.int64)
        text = np.full(self.gap.size, "", dtype=object)
        any_flag = self.gap.copy()
        for kind in ("frozen", "range", "status"):
            any_flag |= self.flags[kind].any(axis=1)
        for i in np.flatnonzero(any_flag).tolist():
            parts = []
            for kind in ("frozen", "range", "status"):
                tags = np.flatnonzero(self.flags[kind][i]).tolist()
                if tags:
                    parts.append(f"{kind}: " + ", ".join(self.names[j] for j in tags))
            if self.gap[i]:
                parts.append(f"gap: {self.gap_length[i]:.6g}")
            text[i] = "; ".join(parts)
        out["quality"] = text
        return out


def check_quality(
    values: np.ndarray,
    reference: QualityReference,
    *,
    status: np.ndarray | None = None,
    stamps: np.ndarray | None = None,
    state: QualityState | None = None,
    first_row: int = 0,
) -> QualityCheck:
    """Flag frozen sensors, out-of-range values, status words and gaps.

    Causal: each row's flags depend on it and the rows before it only (through
    ``state``), so chunks of a stream give the flags of one call.

    Parameters
    ----------
    values : ndarray of shape (n, m)
        The reference's tags, in order; NaN where missing.
    reference : QualityReference
    status : ndarray of bool, shape (n, m), optional
        Cells that held a status word (``Table.status``).
    stamps : ndarray of shape (n,), optional
        Times as numbers (seconds for date-times).
    state : QualityState, optional
        From the previous chunk.
    first_row : int
        Absolute number of the first row (for events).

    Returns
    -------
    QualityCheck
    """
    values = np.asarray(values, dtype=np.float64)
    n, m = values.shape
    if m != len(reference.names):
        raise DataError(
            f"The data-quality reference has {len(reference.names)} tags; the data "
            f"have {m}."
        )
    state = QualityState.new(m) if state is None else state
    lengths, last, run = _runs(values, state.last, state.run)
    frozen = lengths > reference.frozen_limit[None, :]
    span = reference.high - reference.low
    margin = reference.range_margin * np.where(span > 0, span, np.abs(reference.high))
    with np.errstate(invalid="ignore"):
        out_of_range = (values < (reference.low - margin)[None, :]) | (
            values > (reference.high + margin)[None, :]
        )
    status_flags = (
        np.zeros((n, m), dtype=bool)
        if status is None
        else np.asarray(status, dtype=bool).reshape(n, m)
    )
    gap = np.zeros(n, dtype=bool)
    gap_length = np.full(n, np.nan)
    last_time = state.last_time
    if stamps is not None and n:
        stamps = np.asarray(stamps, dtype=np.float64)
        previous = np.empty(n)
        known = np.where(np.isfinite(stamps), stamps, np.nan)
        # the last finite time before each row (carried from the state)
        carried = pd.Series(
            np.concatenate([[np.nan if last_time is None else last_time], known])
        ).ffill()
        previous[:] = carried.to_numpy()[:-1]
        gap_length = stamps - previous
        if reference.max_gap is not None:
            with np.errstate(invalid="ignore"):
                gap = gap_length > reference.max_gap
        finite = np.flatnonzero(np.isfinite(stamps))
        if finite.size:
            last_time = float(stamps[finite[-1]])
    return QualityCheck(
        flags={"frozen": frozen, "range": out_of_range, "status": status_flags},
        gap=gap,
        gap_length=gap_length,
        names=list(reference.names),
        state=QualityState(last, run, last_time),
        first_row=first_row,
    )


def quality_events(check: QualityCheck) -> list[dict[str, Any]]:
    """The flags of a :class:`QualityCheck` as events, one per run of a tag.

    Returns
    -------
    list of dict
        ``kind`` (``frozen``, ``range``, ``status``, ``gap``), ``tag`` (None
        for a gap), ``start`` and ``end`` (absolute rows, ``end`` excluded),
        ``n_rows``; ordered by start. A run that reaches the chunk's end is
        cut there (a stream continues it with the next chunk's event).
    """
    events: list[dict[str, Any]] = []
    base = check.first_row

    def runs(mask: np.ndarray) -> list[tuple[int, int]]:
        padded = np.concatenate([[False], mask, [False]]).astype(np.int8)
        edges = np.flatnonzero(np.diff(padded))
        return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))

    for kind in ("frozen", "range", "status"):
        flags = check.flags[kind]
        for j in np.flatnonzero(flags.any(axis=0)).tolist():
            for start, end in runs(flags[:, j]):
                events.append(
                    {
                        "kind": kind,
                        "tag": check.names[j],
                        "start": base + start,
                        "end": base + end,
                        "n_rows": end - start,
                    }
                )
    for i in np.flatnonzero(check.gap).tolist():
        events.append(
            {
                "kind": "gap",
                "tag": None,
                "start": base + i,
                "end": base + i + 1,
                "n_rows": 1,
                "length": float(check.gap_length[i]),
            }
        )
    events.sort(key=lambda e: (e["start"], e["kind"], e["tag"] or ""))
    return events


# ---------------------------------------------------------------------------
# the data-quality summary of a table
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class TagQuality:
    """What :func:`quality_summary` found in one tag.

    Attributes
    ----------
    tag : str
    values : int
        Rows with a value.
    missing : int
        Missing cells (status words included).
    status_words : dict of str to int
        How often each status word stood in place of a value.
    frozen : int
        Frozen episodes: runs of identical values longer than the frozen limit.
    frozen_rows : int
        Rows flagged frozen.
    longest_run : int
        The longest run of identical consecutive values.
    out_of_range : int or None
        Samples outside the training range by the margin (None without a
        :class:`QualityReference`, e.g. for the training data itself).
    """

    tag: str
    values: int
    missing: int
    status_words: dict[str, int] = field(default_factory=dict)
    frozen: int = 0
    frozen_rows: int = 0
    longest_run: int = 0
    out_of_range: int | None = None

    @property
    def status(self) -> int:
        """Cells that held a status word."""
        return int(sum(self.status_words.values()))

    @property
    def has_findings(self) -> bool:
        """Whether anything is wrong with the tag."""
        return bool(self.missing or self.status or self.frozen or self.out_of_range)

    def text(self) -> str:
        """The findings in one phrase (empty when there are none)."""
        parts = []
        if self.missing:
            part = f"{self.missing} missing"
            if self.status_words:
                words = ", ".join(f"{w!r} {c}" for w, c in self.status_words.items())
                part += f" (status words {words})"
            parts.append(part)
        elif self.status_words:
            words = ", ".join(f"{w!r} {c}" for w, c in self.status_words.items())
            parts.append(f"status words {words}")
        if self.frozen:
            parts.append(
                f"frozen {self.frozen} episode(s), longest flat run "
                f"{self.longest_run} rows"
            )
        if self.out_of_range:
            parts.append(f"{self.out_of_range} out of range")
        return "; ".join(parts)


@dataclass(frozen=True)
class QualitySummary:
    """The data-quality summary of a table (:func:`quality_summary`).

    Attributes
    ----------
    source : str
        The file (or files) summarised.
    rows : int
        Rows read.
    tags : list of TagQuality
        One per tag, in column order.
    duplicated : list of int
        Rows whose time repeats the previous row's.
    gaps : list of tuple of (int, float)
        ``(row, length)``: the row after each step in time longer than
        ``max_gap``.
    max_gap : float or None
    rows_with_missing : int
        Rows (as scored) with at least one missing value.
    dropped_rows : int
        Rows dropped by ``--nan-policy drop`` (or ``ffill`` before the first value).
    runs : int
        How many tables were combined (:meth:`combine`); row numbers are
        per file, so with several runs the rows are not listed.
    """

    source: str
    rows: int
    tags: list[TagQuality]
    duplicated: list[int] = field(default_factory=list)
    gaps: list[tuple[int, float]] = field(default_factory=list)
    max_gap: float | None = None
    rows_with_missing: int = 0
    dropped_rows: int = 0
    runs: int = 1

    @property
    def findings(self) -> list[TagQuality]:
        """Tags with findings, the most affected cells first."""
        found = [t for t in self.tags if t.has_findings]
        return sorted(
            found,
            key=lambda t: -(t.missing + (t.out_of_range or 0) + t.frozen_rows),
        )

    @property
    def has_findings(self) -> bool:
        """Whether anything was found: a tag with findings, a duplicated time, a
        gap or dropped rows."""
        return bool(
            self.findings
            or self.duplicated
            or self.gaps
            or self.dropped_rows
            or self.rows_with_missing
        )

    def header(self) -> str:
        """The first line: rows, tags, duplicated times, gaps, tags with findings."""
        parts = [f"{self.rows} rows, {len(self.tags)} tags"]
        if self.dropped_rows:
            parts.append(f"{self.dropped_rows} row(s) dropped (missing values)")
        if self.duplicated:
            where = f" ({_rows_text(self.duplicated)})" if self.runs == 1 else ""
            parts.append(
                f"{len(self.duplicated)} row(s) repeat the time of the row before"
                + where
            )
        if self.gaps:
            where = (
                " (before " + _rows_text([r for r, _ in self.gaps]) + ")"
                if self.runs == 1
                else ""
            )
            limit = "" if self.max_gap is None else f" longer than {self.max_gap:.6g}"
            parts.append(f"{len(self.gaps)} gap(s) in the time axis{limit}{where}")
        if self.rows_with_missing:
            parts.append(f"{self.rows_with_missing} row(s) with missing values")
        found = len(self.findings)
        parts.append(
            f"findings in {found} of {len(self.tags)} tags" if found else "no findings"
        )
        return f"{self.source}: " + "; ".join(parts)

    def lines(self, limit: int = 10) -> list[str]:
        """The summary for the terminal: the header and the tags with findings.

        Parameters
        ----------
        limit : int, default 10
            At most this many tag lines, then ``... N more tag(s)``.

        Returns
        -------
        list of str
        """
        found = self.findings
        out = [self.header()]
        out += [f"  {t.tag}: {t.text()}" for t in found[:limit]]
        if len(found) > limit:
            out.append(f"  ... {len(found) - limit} more tag(s)")
        return out

    def table(self) -> pd.DataFrame:
        """One row per tag (index ``tag``): values, missing, status words (total
        and by word), frozen episodes, longest flat run, out of range."""
        return pd.DataFrame(
            {
                "values": [t.values for t in self.tags],
                "missing": [t.missing for t in self.tags],
                "status words": [t.status for t in self.tags],
                "by word": [
                    ", ".join(f"{w} {c}" for w, c in t.status_words.items())
                    for t in self.tags
                ],
                "frozen episodes": [t.frozen for t in self.tags],
                "longest flat run": [t.longest_run for t in self.tags],
                "out of range": pd.array(
                    [t.out_of_range for t in self.tags], dtype="Int64"
                ),
            },
            index=pd.Index([t.tag for t in self.tags], name="tag"),
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {
            "source": self.source,
            "rows": self.rows,
            "duplicated": list(self.duplicated),
            "gaps": [[r, g] for r, g in self.gaps],
            "max_gap": self.max_gap,
            "rows_with_missing": self.rows_with_missing,
            "dropped_rows": self.dropped_rows,
            "runs": self.runs,
            "tags": [
                {
                    "tag": t.tag,
                    "values": t.values,
                    "missing": t.missing,
                    "status_words": dict(t.status_words),
                    "frozen": t.frozen,
                    "frozen_rows": t.frozen_rows,
                    "longest_run": t.longest_run,
                    "out_of_range": t.out_of_range,
                }
                for t in self.tags
            ],
        }

    @classmethod
    def combine(
        cls, summaries: Sequence[QualitySummary], source: str | None = None
    ) -> QualitySummary:
        """One summary of several tables (training runs) with the same tags.

        Parameters
        ----------
        summaries : sequence of QualitySummary
        source : str, optional
            Default: the sources joined with ``+``.

        Returns
        -------
        QualitySummary
        """
        if not summaries:
            raise DataError("No summaries to combine.")
        if len(summaries) == 1:
            return summaries[0]
        tags: dict[str, dict[str, Any]] = {}
        for summary in summaries:
            for t in summary.tags:
                entry = tags.setdefault(
                    t.tag,
                    {
                        "values": 0,
                        "missing": 0,
                        "words": {},
                        "frozen": 0,
                        "frozen_rows": 0,
                        "longest": 0,
                        "range": None,
                    },
                )
                entry["values"] += t.values
                entry["missing"] += t.missing
                for word, count in t.status_words.items():
                    entry["words"][word] = entry["words"].get(word, 0) + count
                entry["frozen"] += t.frozen
                entry["frozen_rows"] += t.frozen_rows
                entry["longest"] = max(entry["longest"], t.longest_run)
                if t.out_of_range is not None:
                    entry["range"] = (entry["range"] or 0) + t.out_of_range
        limits = [s.max_gap for s in summaries if s.max_gap is not None]
        return cls(
            source=source or " + ".join(s.source for s in summaries),
            rows=sum(s.rows for s in summaries),
            tags=[
                TagQuality(
                    tag=name,
                    values=e["values"],
                    missing=e["missing"],
                    status_words=e["words"],
                    frozen=e["frozen"],
                    frozen_rows=e["frozen_rows"],
                    longest_run=e["longest"],
                    out_of_range=e["range"],
                )
                for name, e in tags.items()
            ],
            duplicated=[r for s in summaries for r in s.duplicated],
            gaps=[g for s in summaries for g in s.gaps],
            max_gap=max(limits) if limits else None,
            rows_with_missing=sum(s.rows_with_missing for s in summaries),
            dropped_rows=sum(s.dropped_rows for s in summaries),
            runs=sum(s.runs for s in summaries),
        )


def _rows_text(rows: Sequence[int], limit: int = 5) -> str:
    shown = ", ".join(str(r) for r in rows[:limit])
    more = f" and {len(rows) - limit} more" if len(rows) > limit else ""
    return ("row " if len(rows) == 1 else "rows ") + shown + more


def _episodes(flags: np.ndarray) -> np.ndarray:
    """Runs of True per column of a (n, m) mask."""
    if not flags.shape[0]:
        return np.zeros(flags.shape[1], dtype=np.int64)
    starts = flags & ~np.vstack([np.zeros((1, flags.shape[1]), dtype=bool), flags[:-1]])
    return starts.sum(axis=0).astype(np.int64)


def quality_summary(
    data: pd.DataFrame,
    *,
    reference: QualityReference | None = None,
    check: QualityCheck | None = None,
    status: np.ndarray | None = None,
    status_words: Mapping[str, Mapping[str, int]] | None = None,
    missing: Mapping[str, int] | None = None,
    stamps: np.ndarray | None = None,
    max_gap: float | None = None,
    duplicated: Sequence[int] | None = None,
    gaps: Sequence[tuple[int, float]] | None = None,
    rows: int | None = None,
    dropped_rows: int = 0,
    frozen_min: int = 10,
    source: str = "data",
) -> QualitySummary:
    """Summarise the data quality of a table, per tag and for the time axis.

    Parameters
    ----------
    data : DataFrame of shape (n, m)
        The tags (float, NaN where missing, status words included).
    reference : QualityReference, optional
        The training reference: frozen episodes use its limits and
        out-of-range samples are counted. Without it (the training data
        itself) a run of identical values longer than ``frozen_min`` samples
        is a frozen episode and out of range is not counted (None).
    check : QualityCheck, optional
        Flags already computed by :func:`check_quality` on ``data`` (used
        instead of computing them again).
    status : ndarray of bool, shape (n, m), optional
        Cells that held a status word (``Table.status``).
    status_words : mapping, optional
        Per tag, how often each word occurred (``ReadReport.status_words``);
        default: the ``status`` cells, counted as ``"status word"``.
    missing : mapping of str to int, optional
        Missing cells per tag as read (``ReadReport.missing``, counted before
        rows were dropped); default: the NaN cells of ``data``.
    stamps : ndarray of shape (n,), optional
        Times as numbers; give the duplicated times and the gaps when
        ``duplicated``/``gaps`` are not given.
    max_gap : float, optional
        Gap limit (default: the reference's, else 5 × the median step).
    duplicated : sequence of int, optional
        Rows whose time repeats the previous row's (``ReadReport.duplicated``).
    gaps : sequence of (int, float), optional
        ``(row, length)`` of each gap (``ReadReport.gaps``).
    rows : int, optional
        Rows read (default ``len(data)``).
    dropped_rows : int
        Rows dropped for missing values after reading.
    frozen_min : int, default 10
        Frozen limit without a reference.
    source : str
        Name of the table, for the header line.

    Returns
    -------
    QualitySummary

    Examples
    --------
    >>> frame = pd.DataFrame({"a": [1.0, 2.0, np.nan], "b": [1.0, 2.0, 3.0]})
    >>> for line in quality_summary(frame, source="x.csv").lines():
    ...     print(line)
    x.csv: 3 rows, 2 tags; 1 row(s) with missing values; findings in 1 of 2 tags
      a: 1 missing
    """
    names = [str(c) for c in data.columns]
    values = data.to_numpy(dtype=np.float64, na_value=np.nan)
    n, m = values.shape
    lengths, _, _ = _runs(values, np.full(m, np.nan), np.zeros(m))
    longest = lengths.max(axis=0) if n else np.zeros(m)
    if check is None and reference is not None:
        absent_tags = [t for t in reference.names if t not in names]
        if absent_tags:
            raise DataError(
                f"The data-quality reference's tag(s) {absent_tags} are not in the "
                f"data (its columns: {names})."
            )
        check = check_quality(
            values[:, [names.index(t) for t in reference.names]]
            if list(reference.names) != names
            else values,
            reference,
            status=status,
        )
    frozen_flags = np.zeros((n, m), dtype=bool)
    range_counts: list[int | None] = [None] * m
    if check is not None:
        for k, tag in enumerate(check.names):
            if tag in names:
                j = names.index(tag)
                frozen_flags[:, j] = check.flags["frozen"][:, k]
                range_counts[j] = int(check.flags["range"][:, k].sum())
    else:
        frozen_flags = lengths > frozen_min
    episodes = _episodes(frozen_flags)
    absent = np.isnan(values)
    counted = (
        {t: int(missing.get(t, 0)) for t in names}
        if missing is not None
        else dict(zip(names, absent.sum(axis=0).tolist(), strict=True))
    )
    words: dict[str, dict[str, int]] = {t: {} for t in names}
    if status_words is not None:
        for tag, by_word in status_words.items():
            if tag in words:
                words[tag] = {str(w): int(c) for w, c in by_word.items()}
    elif status is not None:
        cells = np.asarray(status, dtype=bool).reshape(n, m).sum(axis=0)
        for j, count in enumerate(cells.tolist()):
            if count:
                words[names[j]] = {"status word": int(count)}
    total = n if rows is None else int(rows)
    if reference is not None and max_gap is None:
        max_gap = reference.max_gap
    if stamps is not None and (duplicated is None or gaps is None):
        stamps = np.asarray(stamps, dtype=np.float64)
        finite = np.flatnonzero(np.isfinite(stamps))
        diffs = np.diff(stamps[finite])
        after = finite[1:]
        if duplicated is None:
            duplicated = after[diffs == 0].tolist()
        if gaps is None:
            positive = diffs[diffs > 0]
            if max_gap is None and positive.size:
                max_gap = 5.0 * float(np.median(positive))
            big = diffs > max_gap if max_gap is not None else np.zeros(0, bool)
            gaps = list(zip(after[big].tolist(), diffs[big].tolist(), strict=True))
    tags = [
        TagQuality(
            tag=tag,
            values=int(n - absent[:, j].sum()),
            missing=int(counted[tag]),
            status_words=words[tag],
            frozen=int(episodes[j]),
            frozen_rows=int(frozen_flags[:, j].sum()),
            longest_run=int(longest[j]),
            out_of_range=range_counts[j],
        )
        for j, tag in enumerate(names)
    ]
    return QualitySummary(
        source=source,
        rows=total,
        tags=tags,
        duplicated=[int(r) for r in (duplicated or [])],
        gaps=[(int(r), float(g)) for r, g in (gaps or [])],
        max_gap=None if max_gap is None else float(max_gap),
        rows_with_missing=int(absent.any(axis=1).sum()),
        dropped_rows=int(dropped_rows),
    )
