"""Score a table with a fitted model: the one pipeline behind every scoring command.

This module holds

- :func:`score_table`: score the rows of a table (which may hold missing values
  and gaps in time) with a fitted detector, as ``faultwatch monitor`` writes
  them: every row scored or given an empty alarm and a status (``n_missing``,
  ``status``), the detector restarted after each gap in time longer than
  ``max_gap``, and, with a :class:`~faultwatch.quality.QualityReference`, the
  data-quality columns (``dq_frozen``, ``dq_range``, ``dq_status``, ``dq_gap``,
  ``quality``), and, with an :class:`~faultwatch.operating.OperatingReference`,
  the accepted operating state subtracted before scoring and the
  ``new_state`` column (alarmed rows where the plant is steady at a new
  operating state). A :class:`ScoringState` carries everything a row depends on
  from the rows before it, so consecutive chunks (Dask partitions, a fleet's
  files, a watcher's lines) give the numbers of one call on the whole table.
- :class:`ScoredTable`: what :func:`score_table` returns (the per-row frame,
  the detector's :class:`~faultwatch._base.Result`, the data-quality check,
  the gap restarts, the state for the next chunk).
- :func:`model_reference`: the data-quality reference a saved model stores.
- :func:`gap_limit`: the gap limit of a scoring run (the command line's, else
  the model's, else a fallback) and :func:`default_max_gap`, the fallback
  ``monitor`` takes (5 x the median sampling step).

``faultwatch monitor``, ``faultwatch fleet monitor``, ``faultwatch monitor
--engine dask`` (each partition) and ``faultwatch watch`` (each batch of lines,
the state in its checkpoint) score through :func:`score_table`.

May import: NumPy, pandas, :mod:`faultwatch._base`, :mod:`faultwatch.exceptions`,
:mod:`faultwatch.io`, :mod:`faultwatch.operating`, :mod:`faultwatch.quality`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from ._base import Detector, Result
from .io import time_stamps
from .operating import (
    OperatingReference,
    OperatingState,
    StateCheck,
    new_state_events,
)
from .quality import (
    QualityCheck,
    QualityReference,
    QualityState,
    check_quality,
    gap_breaks,
    quality_events,
    score_rows,
)

__all__ = [
    "ScoredTable",
    "ScoringState",
    "default_max_gap",
    "gap_limit",
    "model_operating",
    "model_reference",
    "score_table",
]


@dataclass
class ScoringState:
    """What :func:`score_table` carries from one chunk of a table to the next.

    Attributes
    ----------
    detector : optional
        The detector's state after the last scored row (``Result.state``).
    quality : QualityState or None
        The data-quality check's state (runs of identical values, last time).
    last_time : float or None
        The last finite time stamp seen (a gap may fall before a chunk's first
        row).
    rows : int
        Rows scored before (the absolute row number of the next chunk's first
        row, for events).
    operating : OperatingState or None
        The new-operating-state test's last rows.
    """

    detector: Any = None
    quality: QualityState | None = None
    last_time: float | None = None
    rows: int = 0
    operating: OperatingState | None = None

    def to_dict(self) -> dict[str, Any]:
        """The state as JSON-able data (for a checkpoint); :meth:`from_dict`
        reads it back.

        Returns
        -------
        dict
            ``detector`` (the detector state's ``to_dict()``, or None),
            ``quality`` (:meth:`QualityState.to_dict`, or None), ``last_time``,
            ``rows`` and ``operating`` (:meth:`OperatingState.to_dict`, or None).
        """
        return {
            "detector": None if self.detector is None else self.detector.to_dict(),
            "quality": None if self.quality is None else self.quality.to_dict(),
            "last_time": self.last_time,
            "rows": int(self.rows),
            "operating": None if self.operating is None else self.operating.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, model: Detector) -> ScoringState:
        """A state from :meth:`to_dict` output.

        Parameters
        ----------
        data : dict
        model : Detector
            The fitted detector the state was carried for (its ``state_type``
            reads the detector state).

        Returns
        -------
        ScoringState
        """
        detector = data.get("detector")
        quality = data.get("quality")
        last_time = data.get("last_time")
        operating = data.get("operating")  # absent in checkpoints before it
        return cls(
            detector=None
            if detector is None
            else type(model).state_type.from_dict(detector),
            quality=None if quality is None else QualityState.from_dict(quality),
            last_time=None if last_time is None else float(last_time),
            rows=int(data.get("rows", 0)),
            operating=None
            if operating is None
            else OperatingState.from_dict(operating),
        )


@dataclass(frozen=True, eq=False)
class ScoredTable:
    """A scored table (:func:`score_table`).

    Attributes
    ----------
    frame : DataFrame or None
        One row per input row (None when :func:`score_table` was asked for
        none), the columns ``faultwatch monitor`` writes: the
        time column (if given), each statistic and its limit, ``alarm_<name>``,
        ``alarm``, the detector's further columns, ``n_missing``, ``status``,
        then (with a reference) ``dq_frozen``, ``dq_range``, ``dq_status``,
        ``dq_gap``, ``quality``.
    result : Result
        The detector's result of every row (:func:`faultwatch.quality.score_rows`).
    check : QualityCheck or None
        The data-quality flags (None without a reference).
    breaks : list of int
        Rows (in this chunk) at which the detector restarted after a gap.
    state : ScoringState
        To pass with the next chunk.
    states : StateCheck or None
        The new-operating-state test (None without an operating reference).
    first_row : int
        Absolute row number of the chunk's first row.
    """

    frame: pd.DataFrame | None
    result: Result
    check: QualityCheck | None
    breaks: list[int]
    state: ScoringState = field(default_factory=ScoringState)
    states: StateCheck | None = None
    first_row: int = 0

    def quality_events(self) -> list[dict[str, Any]]:
        """The data-quality events (absolute rows; see
        :func:`faultwatch.quality.quality_events`)."""
        return [] if self.check is None else quality_events(self.check)

    def new_state_events(self) -> list[dict[str, Any]]:
        """The alarm events of this chunk that reached a new operating state
        (absolute rows; see :func:`faultwatch.operating.new_state_events`)."""
        if self.states is None:
            return []
        return new_state_events(
            self.states.new_state,
            self.states.moved,
            self.result.alarm,
            first_row=self.first_row,
            window=self.states.window,
        )


def model_reference(
    saved: Any, *, max_gap: float | None = None
) -> QualityReference | None:
    """The data-quality reference a saved model stores (``reading["quality"]``).

    Parameters
    ----------
    saved : SavedModel
    max_gap : float, optional
        Replaces the reference's gap limit (``--max-gap``).

    Returns
    -------
    QualityReference or None
        None when the model stores none (e.g. a model fitted in Python).
    """
    stored = (getattr(saved, "reading", None) or {}).get("quality")
    if not stored:
        return None
    reference = QualityReference.from_dict(stored)
    if max_gap is not None:
        reference.max_gap = max_gap
    return reference


def model_operating(saved: Any) -> OperatingReference | None:
    """The operating reference a saved model stores (``reading["operating"]``),
    None when it stores none (a model fitted in Python or before it existed)."""
    stored = (getattr(saved, "reading", None) or {}).get("operating")
    return None if not stored else OperatingReference.from_dict(stored)


def gap_limit(
    reference: QualityReference | None,
    max_gap: float | None,
    fallback: float | None = None,
) -> float | None:
    """The gap limit of a scoring run: ``max_gap`` without a reference, else
    the reference's (which :func:`model_reference` set to ``max_gap`` when
    given); ``fallback`` when neither says."""
    limit = max_gap if reference is None else reference.max_gap
    return fallback if limit is None else limit


def default_max_gap(stamps: np.ndarray | None) -> float | None:
    """5 x the median positive step of ``stamps`` (NaN skipped), as
    :func:`faultwatch.io.read_table` reports it; None without two steps."""
    if stamps is None:
        return None
    stamps = np.asarray(stamps, dtype=np.float64)
    finite = np.flatnonzero(np.isfinite(stamps))
    if finite.size < 2:
        return None
    diffs = np.diff(stamps[finite])
    positive = diffs[diffs > 0]
    if not positive.size:
        return None
    return 5.0 * float(np.median(positive))


def _chunk_breaks(
    stamps: np.ndarray | None, max_gap: float | None, last_time: float | None
) -> list[int]:
    """Rows after a gap, the step before the first row (from ``last_time``)
    included: row 0 is a break when the chunk starts after a gap."""
    if stamps is None or last_time is None:
        return gap_breaks(stamps, max_gap)
    carried = np.concatenate([[last_time], np.asarray(stamps, dtype=np.float64)])
    return [b - 1 for b in gap_breaks(carried, max_gap)]


def score_table(
    model: Detector,
    data: pd.DataFrame,
    *,
    time: pd.Series | None = None,
    time_name: str | None = None,
    status: np.ndarray | None = None,
    reference: QualityReference | None = None,
    max_gap: float | None = None,
    state: ScoringState | None = None,
    stamps: np.ndarray | None = None,
    raw: pd.DataFrame | None = None,
    frame: bool = True,
    operating: OperatingReference | None = None,
) -> ScoredTable:
    """Score a table with a fitted detector, as ``faultwatch monitor`` does.

    Parameters
    ----------
    model : Detector
        Fitted, with its scoring-time parameters set (``with_params``).
    data : DataFrame of shape (n, m)
        The model's variables (column names as fitted); NaN marks a missing
        value. A detector with ``supports_missing`` scores a row with the
        variables present; any other detector its complete rows, and the rest
        get an empty alarm and a ``status``.
    time : Series, optional
        The time column, aligned with ``data`` (numbers or date-times); written
        first in :attr:`ScoredTable.frame` as ``time_name``, and used for the
        gap restarts and the ``dq_gap`` flag.
    time_name : str, optional
        Its column name (default ``time``).
    status : ndarray of bool, shape (n, m), optional
        Cells of ``data`` that held a status word (``Table.status`` of the same
        columns): the ``dq_status`` flag.
    reference : QualityReference, optional
        Adds the data-quality columns when every one of its tags is in
        ``data`` (:func:`model_reference`).
    max_gap : float, optional
        A step in time longer than this restarts the detector's state (a
        dynamic model's lags and filters do not span the gap). None: no
        restarts.
    state : ScoringState, optional
        From the previous chunk (:attr:`ScoredTable.state`): chunks scored one
        after the other give the rows of one call on their concatenation.
    stamps : ndarray of float, shape (n,), optional
        The time as numbers (:func:`faultwatch.io.time_stamps`), when the
        caller has them (a watcher's checked lines) and gives no ``time``.
    raw : DataFrame, optional
        The rows before a de-noiser, aligned with ``data``: the data-quality
        checks look at these (default ``data``).
    frame : bool, default True
        Build :attr:`ScoredTable.frame`; False leaves it None (a caller that
        writes the rows from ``result`` and ``check`` itself).
    operating : OperatingReference, optional
        When every one of its tags is in ``data``: its accepted offset is
        subtracted from ``data`` (and ``raw``) before anything is scored, and
        the new-operating-state test adds the ``new_state`` column
        (:func:`model_operating`).

    Returns
    -------
    ScoredTable
    """
    state = ScoringState() if state is None else state
    if operating is not None and not all(c in data.columns for c in operating.names):
        operating = None
    if operating is not None:
        data = operating.shift(data)
        raw = None if raw is None else operating.shift(raw)
    if time is not None:
        stamps = time_stamps(time)
    breaks = _chunk_breaks(stamps, max_gap, state.last_time)
    detector_state = None if 0 in breaks else state.detector
    result = score_rows(model, data, state=detector_state, breaks=breaks)
    out = result.to_frame().reset_index(drop=True) if frame else None
    check: QualityCheck | None = None
    quality_state = state.quality
    checked = data if raw is None else raw
    if reference is not None and all(c in data.columns for c in reference.names):
        flags = None
        if status is not None:
            positions = [list(data.columns).index(c) for c in reference.names]
            flags = np.asarray(status)[:, positions]
        check = check_quality(
            checked[reference.names].to_numpy(dtype=np.float64),
            reference,
            status=flags,
            stamps=stamps,
            state=quality_state,
            first_row=state.rows,
        )
        if out is not None:
            for name, values in check.columns().items():
                out[name] = values
        quality_state = check.state
    states = None
    if operating is not None:
        states = operating.evaluate(data, result.alarm, state=state.operating)
        if out is not None:
            out["new_state"] = states.new_state.astype(np.int8)
    if time is not None and out is not None:
        out.insert(0, time_name or "time", time.reset_index(drop=True))
    last_time = state.last_time
    if stamps is not None:
        finite = np.flatnonzero(np.isfinite(stamps))
        if finite.size:
            last_time = float(stamps[finite[-1]])
    carried = ScoringState(
        detector=result.state,
        quality=quality_state,
        last_time=last_time,
        rows=state.rows + len(data),
        operating=None if states is None else states.state,
    )
    return ScoredTable(
        frame=out,
        result=result,
        check=check,
        breaks=breaks,
        state=carried,
        states=states,
        first_row=state.rows,
    )
