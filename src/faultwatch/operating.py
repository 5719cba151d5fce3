"""Operating states: a plant settled somewhere new, told from a fault; accepting it.

After a short training a plant drifts and settles at levels its training never
showed; a detector whose reference is the training level keeps alarming on the
new state, and the alarm says "fault" for what an operator would call a new
operating point. This module holds

- :class:`OperatingReference`: what steady normal running looked like in the
  training data, per tag (mean, standard deviation, the largest change of the
  mean within a window, the scale of sample-to-sample changes), and the
  reference offsets a user has accepted;
- :meth:`OperatingReference.evaluate`: the causal **new-operating-state test**
  on alarmed rows. A row is in a new operating state when the alarm is on, the
  last ``window`` rows are *steady* on every tag -- the means of the window's
  two halves differ by at most the largest such difference seen in training,
  and the mean absolute first difference is within a factor
  ``noise_ratio`` of its training value (so a frozen, noisy or oscillating tag
  is not steady, and neither is a ramp still developing; the mean absolute
  difference, not the standard deviation, because one jump inside a frozen
  stretch makes the latter look alive) -- and at least one
  tag's window mean lies more than ``moved_sd`` training standard deviations
  from its reference. The alarm itself is not changed (no fault is missed
  for it); the event is told apart, naming the tags that moved and by how
  much. A steady shift of one tag alone is also what a sensor bias looks
  like: the message says so;
- :meth:`OperatingReference.accept`: the user's answer "this is normal now":
  the reference moves to the mean of the accepted rows on the tags that moved
  (only if those rows are steady, so a fault still developing cannot be
  accepted), and :meth:`OperatingReference.shift` subtracts the accepted
  offset from every later row before the detector sees it.

The test is the stationarity check of the new-steady-state rule studied for
issue 24 (``docs/selection.md``), without its re-anchoring: as a default it
re-anchored valve closures on SKAB and cost detection, as a label it costs
nothing. Each window's statistics are computed from its own rows, so chunks
scored one after the other with the carried :class:`OperatingState` give the
rows of one call on the whole table.

May import: NumPy, pandas, :mod:`faultwatch._kernels`, :mod:`faultwatch.exceptions`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from ._kernels import kernel
from .exceptions import DataError

__all__ = [
    "NEW_STATE_KIND",
    "SINGLE_TAG_NOTE",
    "OperatingReference",
    "OperatingState",
    "StateCheck",
    "describe_moved",
    "new_state_events",
]

NEW_STATE_KIND = "new operating state"

#: What a steady shift of one tag alone may also be (said with such a state).
SINGLE_TAG_NOTE = "one tag alone: a sensor bias looks the same"

#: Windows of the training data looked at for the shift limit: at most this
#: many, evenly spaced (a long training record needs no more).
_MAX_TRAINING_WINDOWS = 20_000


@kernel
def steady_window_kernel(
    values: np.ndarray,
    ends: np.ndarray,
    window: int,
    shift: np.ndarray,
    spread: np.ndarray,
    mean: np.ndarray,
) -> None:
    """Per window ending at ``ends[k]`` (inclusive) and tag ``j`` of ``values``
    (``(n, m)``): ``shift[k, j]``, the mean of the second half minus the mean
    of the first (the first ``window // 2`` rows); ``spread[k, j]``, the mean
    absolute first difference; ``mean[k, j]``, the window mean. Each sum adds
    the window's own values in order, so a window's numbers do not depend on
    the rows around it (any chunking gives the same floats); a missing value
    makes its windows NaN.
    """
    half = window // 2
    m = values.shape[1]
    for k in range(ends.shape[0]):
        first = ends[k] - window + 1
        for j in range(m):
            low = 0.0
            for r in range(first, first + half):
                low += values[r, j]
            high = 0.0
            for r in range(first + half, first + window):
                high += values[r, j]
            steps = 0.0
            for r in range(first + 1, first + window):
                steps += abs(values[r, j] - values[r - 1, j])
            shift[k, j] = high / (window - half) - low / half
            spread[k, j] = steps / (window - 1)
            mean[k, j] = (low + high) / window


def _window_statistics(
    values: np.ndarray, ends: np.ndarray, window: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`steady_window_kernel` of the windows ending at ``ends``."""
    shape = (len(ends), values.shape[1])
    shift, spread, mean = np.empty(shape), np.empty(shape), np.empty(shape)
    if len(ends):
        steady_window_kernel(
            np.ascontiguousarray(values, dtype=np.float64),
            np.ascontiguousarray(ends, dtype=np.int64),
            int(window),
            shift,
            spread,
            mean,
        )
    return shift, spread, mean


@dataclass
class OperatingState:
    """What :meth:`OperatingReference.evaluate` carries to the next chunk.

    Attributes
    ----------
    tail : ndarray of shape (< window, m)
        The last rows seen (a window spans the chunk boundary).
    """

    tail: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        """JSON-able (NaN as None); :meth:`from_dict` reads it back."""
        return {
            "tail": [
                [None if not np.isfinite(v) else float(v) for v in row]
                for row in self.tail
            ]
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> OperatingState:
        """A state from :meth:`to_dict` output."""
        tail = np.array(
            [[np.nan if v is None else v for v in row] for row in data["tail"]],
            dtype=np.float64,
        )
        return cls(tail=tail.reshape(len(data["tail"]), -1) if tail.size else tail)


@dataclass(frozen=True, eq=False)
class StateCheck:
    """Output of :meth:`OperatingReference.evaluate`.

    Attributes
    ----------
    new_state : ndarray of bool, shape (n,)
        Alarmed rows where the plant is steady at a new operating state.
    moved : dict
        Row (in the chunk) -> {tag: window mean minus reference, in training
        standard deviations}, for every ``new_state`` row, largest first.
    state : OperatingState
    window : int
        The reference's steadiness window.
    """

    new_state: np.ndarray
    moved: dict[int, dict[str, float]]
    state: OperatingState
    window: int = 60


@dataclass
class OperatingReference:
    """Steady normal running per tag, and the accepted operating state.

    Build it with :meth:`from_training`. Attributes are per tag, in the order
    of ``names``.

    Attributes
    ----------
    names : list of str
    mean, scale : ndarray of shape (m,)
        Training mean and standard deviation (``ddof=1``; 1 where zero).
    shift_limit : ndarray of shape (m,)
        Largest absolute difference of the two half-window means over the
        training windows (within runs).
    diff_scale : ndarray of shape (m,)
        Mean absolute first difference in training (within runs); 0 for a
        tag that never changes, whose noise is then not checked.
    window : int, default 60
        Rows that must be steady.
    noise_ratio : float, default 3.0
        Allowed factor between a window's and the training's mean absolute
        first difference.
    moved_sd : float, default 3.0
        A tag has moved when its window mean is more than this many training
        standard deviations from the reference.
    offset : ndarray of shape (m,)
        Accepted reference minus training mean (zeros until :meth:`accept`).
    accepted : list of dict
        What was accepted, oldest first (rows, source, offsets, note).
    """

    names: list[str]
    mean: np.ndarray
    scale: np.ndarray
    shift_limit: np.ndarray
    diff_scale: np.ndarray
    window: int = 60
    noise_ratio: float = 3.0
    moved_sd: float = 3.0
    offset: np.ndarray = field(default=None)  # type: ignore[assignment]
    accepted: list[dict[str, Any]] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.offset is None:
            self.offset = np.zeros(len(self.names))

    # -- learning ---------------------------------------------------------------
    @classmethod
    def from_training(
        cls,
        runs: Sequence[pd.DataFrame],
        *,
        window: int = 60,
        noise_ratio: float = 3.0,
        moved_sd: float = 3.0,
    ) -> OperatingReference | None:
        """Learn the reference from fault-free training runs.

        Parameters
        ----------
        runs : sequence of DataFrame
            Runs with the same columns; windows and differences stay within a
            run; rows with a missing value are skipped for the means and
            windows holding one are not used.
        window : int, default 60
            Rows of a steadiness window; shortened to half the longest run
            when that is shorter (at least 10 rows).
        noise_ratio, moved_sd : float
            See the class attributes.

        Returns
        -------
        OperatingReference or None
            None when no run has 20 rows (too short to tell steady running).
        """
        if not runs:
            raise DataError("No training runs to learn the operating reference.")
        names = [str(c) for c in runs[0].columns]
        arrays = [
            run[names].to_numpy(dtype=np.float64, na_value=np.nan) for run in runs
        ]
        longest = max(len(a) for a in arrays)
        window = int(min(window, longest // 2))
        if window < 10:
            return None
        pooled = arrays[0] if len(arrays) == 1 else np.vstack(arrays)
        holes = bool(np.isnan(pooled).any())
        mean = (np.nanmean if holes else np.mean)(pooled, axis=0)
        scale = (np.nanstd if holes else np.std)(pooled, axis=0, ddof=1)
        steps = np.zeros(len(names))
        counted = np.zeros(len(names))
        for values in arrays:  # first differences within each run
            step = np.abs(np.diff(values, axis=0))
            present = ~np.isnan(step)
            steps += np.where(present, step, 0.0).sum(axis=0) if holes else step.sum(0)
            counted += present.sum(axis=0)
        diff_scale = np.divide(
            steps, counted, out=np.zeros(len(names)), where=counted > 0
        )
        shift_limit = np.zeros(len(names))
        count = sum(max(len(a) - window + 1, 0) for a in arrays)
        stride = max(1, -(-count // _MAX_TRAINING_WINDOWS))
        for values in arrays:
            if len(values) < window:
                continue
            ends = np.arange(window - 1, len(values), stride)
            shift, _, _ = _window_statistics(values, ends, window)
            finite = np.isfinite(shift).all(axis=1)
            if finite.any():
                shift_limit = np.maximum(shift_limit, np.abs(shift[finite]).max(axis=0))
        return cls(
            names=names,
            mean=mean,
            scale=np.where(scale > 0, scale, 1.0),
            shift_limit=shift_limit,
            diff_scale=diff_scale,
            window=window,
            noise_ratio=float(noise_ratio),
            moved_sd=float(moved_sd),
        )

    # -- scoring ----------------------------------------------------------------
    def _values(self, data: pd.DataFrame) -> np.ndarray:
        missing = [name for name in self.names if name not in data.columns]
        if missing:
            raise DataError(
                f"the operating reference's tag(s) {', '.join(map(repr, missing))} "
                "are not in the data."
            )
        return data[self.names].to_numpy(dtype=np.float64, na_value=np.nan)

    def shift(self, data: pd.DataFrame) -> pd.DataFrame:
        """``data`` with the accepted offset subtracted from its tags (the
        same frame when nothing was accepted).

        Parameters
        ----------
        data : DataFrame
            Holds every tag of ``names`` (other columns are kept as they are).

        Returns
        -------
        DataFrame
        """
        if not np.any(self.offset):
            return data
        shifted = data.copy()
        shifted[self.names] = self._values(data) - self.offset
        return shifted

    def _tag_checks(
        self, shift: np.ndarray, diff_sd: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Per window and tag: the mean is calm (half-window means within the
        training's largest difference), and the noise is as in training
        (mean absolute first difference within ``noise_ratio``; not checked
        for a tag that never changes in training)."""
        calm = np.abs(shift) <= self.shift_limit
        low = self.diff_scale / self.noise_ratio
        high = self.diff_scale * self.noise_ratio
        noise = (diff_sd >= low) & (diff_sd <= high)
        return calm, noise | ~(self.diff_scale > 0)

    def _steady(self, shift: np.ndarray, diff_sd: np.ndarray) -> np.ndarray:
        """Per window: steady on every tag."""
        calm, noise = self._tag_checks(shift, diff_sd)
        return (calm & noise).all(axis=1)

    def evaluate(
        self,
        data: pd.DataFrame,
        alarm: np.ndarray,
        *,
        state: OperatingState | None = None,
    ) -> StateCheck:
        """The new-operating-state test on the alarmed rows of a chunk.

        Parameters
        ----------
        data : DataFrame of shape (n, ...)
            The rows as scored (the accepted offset already subtracted,
            :meth:`shift`); holds every tag of ``names``.
        alarm : array of bool, shape (n,)
            The detector's alarm (an empty alarm is False).
        state : OperatingState, optional
            From the previous chunk.

        Returns
        -------
        StateCheck
        """
        values = self._values(data)
        alarm = np.asarray(alarm, dtype=bool)
        if len(alarm) != len(values):
            raise DataError(f"the alarm has {len(alarm)} rows, the data {len(values)}.")
        tail = np.empty((0, len(self.names))) if state is None else state.tail
        buffer = np.vstack([tail, values])
        offset = len(tail)
        rows = np.flatnonzero(alarm)
        ends = rows + offset
        ends = ends[ends >= self.window - 1]
        shift, diff_sd, mean = _window_statistics(buffer, ends, self.window)
        z = (mean - self.mean) / self.scale
        moved = np.abs(z) > self.moved_sd
        new = self._steady(shift, diff_sd) & moved.any(axis=1)
        new_state = np.zeros(len(values), dtype=bool)
        found: dict[int, dict[str, float]] = {}
        for k in np.flatnonzero(new):
            row = int(ends[k] - offset)
            new_state[row] = True
            order = np.argsort(-np.abs(z[k]))
            found[row] = {self.names[j]: float(z[k, j]) for j in order if moved[k, j]}
        carried = buffer[max(0, len(buffer) - (self.window - 1)) :]
        return StateCheck(
            new_state=new_state,
            moved=found,
            state=OperatingState(carried.copy()),
            window=self.window,
        )

    # -- accepting ---------------------------------------------------------------
    def accept(
        self,
        data: pd.DataFrame,
        *,
        rows: str = "",
        source: str = "",
        note: str = "",
        when: str = "",
    ) -> dict[str, float]:
        """Accept the operating state of ``data`` as normal.

        The rows must be steady (their last ``window`` rows pass the test's
        steadiness condition; at least ``window`` rows). The reference moves
        to the mean of those last ``window`` rows (where the plant is now) on
        every tag whose mean differs from the reference by more than the
        training's ``shift_limit``; the others keep theirs.

        Parameters
        ----------
        data : DataFrame
            The accepted rows, as read (before any offset).
        rows, source, note, when : str
            Recorded in :attr:`accepted`.

        Returns
        -------
        dict
            Tag -> new offset (accepted mean minus training mean), the tags
            that moved.

        Raises
        ------
        DataError
            Too few rows, missing values, or a tag that is not steady (each
            such tag named).
        """
        values = self._values(data)
        if len(values) < self.window:
            raise DataError(
                f"accept needs at least {self.window} rows (the steadiness "
                f"window); got {len(values)}."
            )
        complete = np.isfinite(values).all(axis=0)
        bad = [n for n, ok in zip(self.names, complete, strict=True) if not ok]
        if bad:
            raise DataError(
                f"the accepted rows miss values in {', '.join(map(repr, bad))}."
            )
        shift, diff_sd, means = _window_statistics(
            values, np.array([len(values) - 1]), self.window
        )
        calm, noise = self._tag_checks(shift, diff_sd)
        unsteady = [
            f"{n!r} ({'still moving' if not c else 'variation changed'})"
            for n, c, q in zip(self.names, calm[0], noise[0], strict=True)
            if not (c and q)
        ]
        if unsteady:
            raise DataError(
                "the accepted rows are not a steady state (their last "
                f"{self.window} rows): {', '.join(unsteady)}; accept rows where the "
                "plant has settled."
            )
        level = means[0]
        change = level - (self.mean + self.offset)
        moved = np.abs(change) > self.shift_limit
        new_offset = np.where(moved, level - self.mean, self.offset)
        self.offset = new_offset
        offsets = {
            n: float(o)
            for n, o, k in zip(self.names, new_offset, moved, strict=True)
            if k
        }
        self.accepted.append(
            {
                "rows": rows,
                "source": source,
                "note": note,
                "when": when,
                "offsets": offsets,
                "offsets_sd": {
                    n: float(
                        new_offset[self.names.index(n)]
                        / self.scale[self.names.index(n)]
                    )
                    for n in offsets
                },
            }
        )
        return offsets

    def reset(self) -> None:
        """Back to the training reference (the history is kept)."""
        self.offset = np.zeros(len(self.names))
        self.accepted.append({"rows": "", "source": "", "note": "reset", "offsets": {}})

    # -- files ----------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON-able; :meth:`from_dict` reads it back."""
        return {
            "names": list(self.names),
            "mean": self.mean.tolist(),
            "scale": self.scale.tolist(),
            "shift_limit": self.shift_limit.tolist(),
            "diff_scale": self.diff_scale.tolist(),
            "window": int(self.window),
            "noise_ratio": self.noise_ratio,
            "moved_sd": self.moved_sd,
            "offset": self.offset.tolist(),
            "accepted": list(self.accepted),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> OperatingReference:
        """A reference from :meth:`to_dict` output."""
        array = lambda key: np.asarray(data[key], dtype=np.float64)  # noqa: E731
        return cls(
            names=[str(n) for n in data["names"]],
            mean=array("mean"),
            scale=array("scale"),
            shift_limit=array("shift_limit"),
            diff_scale=array("diff_scale"),
            window=int(data["window"]),
            noise_ratio=float(data["noise_ratio"]),
            moved_sd=float(data["moved_sd"]),
            offset=array("offset"),
            accepted=list(data.get("accepted", [])),
        )


def new_state_events(
    new_state: np.ndarray,
    moved: dict[int, dict[str, float]],
    alarm: np.ndarray,
    *,
    first_row: int = 0,
    window: int = 60,
) -> list[dict[str, Any]]:
    """One event per alarm event that reached a new operating state.

    Parameters
    ----------
    new_state : array of bool
    moved : dict
        :attr:`StateCheck.moved`.
    alarm : array of bool
        The alarm of the same rows.
    first_row : int
        Absolute row number of the first row.
    window : int
        The reference's steadiness window.

    Returns
    -------
    list of dict
        ``kind`` (:data:`NEW_STATE_KIND`), ``start`` (first new-state row,
        absolute), ``end`` (the alarm event's end, exclusive), ``last`` (the
        event's last new-state row), ``moved`` (tag -> shift in training sd at
        ``last``: where the plant is now), ``single_tag`` (one tag moved: a
        sensor bias looks the same), ``accept_from`` (``last + 1 - window``:
        the rows ``accept_from:last + 1`` are the steady window to accept).
    """
    alarm = np.asarray(alarm, dtype=bool)
    events = []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], alarm.astype(np.int8), [0]])))
    for start, end in zip(edges[::2], edges[1::2], strict=True):
        hits = np.flatnonzero(new_state[start:end])
        if not hits.size:
            continue
        row, last = int(start + hits[0]), int(start + hits[-1])
        events.append(
            {
                "kind": NEW_STATE_KIND,
                "start": first_row + row,
                "end": first_row + int(end),
                "last": first_row + last,
                "accept_from": first_row + max(0, last + 1 - window),
                "moved": moved[last],
                "single_tag": len(moved[last]) == 1,
            }
        )
    return events


def describe_moved(moved: dict[str, float], top: int | None = 4) -> str:
    """``'a' (+12.3 sd), 'b' (-4.1 sd)``: tags and their shifts (training sd),
    in the order given (largest first from :meth:`OperatingReference.evaluate`),
    at most ``top`` of them (None: all) and how many more."""
    items = list(moved.items())
    shown = items if top is None else items[:top]
    text = ", ".join(f"'{tag}' ({z:+.1f} sd)" for tag, z in shown)
    more = len(items) - len(shown)
    return text + (f" and {more} more" if more > 0 else "")
