"""Training rows with empty cells: left out, and the rest split into runs there.

Historian exports have sporadic empty cells and short outages in live tags.
``faultwatch fit`` leaves every row with an empty cell out by default
(``--nan-policy auto``, :func:`complete_runs`). A detector that treats each row
on its own (PCA, ``rows_independent``) is fitted on the rows that remain; a
detector with memory (autoregressions, lags, a Kalman filter) must not see the
rows either side of a left-out stretch as neighbours, so the rows that remain
are split into runs at every left-out stretch, each run contiguous in time, and
runs shorter than the detector needs are dropped. :class:`CompleteRuns` holds
the runs and says, in one note, how many rows were left out, the empty cells of
each tag and the longest outage.

May import: NumPy, pandas and the standard library.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

__all__ = ["CompleteRuns", "complete_runs"]


@dataclass(frozen=True)
class CompleteRuns:
    """The complete rows of training tables, as runs contiguous in time.

    Attributes
    ----------
    runs : list of DataFrame
        The runs to fit on, in order (index reset).
    bounds : list of tuple of (int, int, int)
        Per run ``(table, start, stop)``: it holds rows ``start:stop`` of that
        table (with ``split`` False, the table's complete rows from ``start`` to
        ``stop``, the left-out rows between them removed).
    rows : int
        The rows given, over all tables.
    left_out : int
        The rows with an empty cell, left out.
    empty_cells : dict of str to int
        Per tag with empty cells, how many (most first).
    longest : tuple of (int, str, int)
        The longest stretch of consecutive left-out rows: ``(length, source,
        first row)``; ``(0, "", 0)`` when none is left out.
    split : bool
        True if the rows were split into runs at the left-out ones.
    min_rows : int
        The shortest run kept.
    short_runs, short_rows : int
        The runs shorter than ``min_rows`` that were dropped, and their rows.
    """

    runs: list[pd.DataFrame]
    bounds: list[tuple[int, int, int]]
    rows: int
    left_out: int = 0
    empty_cells: dict[str, int] = field(default_factory=dict)
    longest: tuple[int, str, int] = (0, "", 0)
    split: bool = True
    min_rows: int = 1
    short_runs: int = 0
    short_rows: int = 0

    def __bool__(self) -> bool:
        """True if any row was left out."""
        return bool(self.left_out)

    @property
    def used_rows(self) -> int:
        """The rows of the runs kept."""
        return int(sum(len(run) for run in self.runs))

    def tags(self, most: int | None = None) -> str:
        """The tags with empty cells and their counts, most first (e.g.
        ``"'a' 40, 'b' 3"``); ``most`` caps how many are named."""
        items = list(self.empty_cells.items())[:most]
        return ", ".join(f"'{name}' {count}" for name, count in items)

    def note(self) -> str:
        """One line: the rows left out, the empty cells per tag, the longest
        outage and how the rest was split ('' when none was left out)."""
        if not self:
            return ""
        length, source, first = self.longest
        where = f"row {first}" if length == 1 else f"rows {first}-{first + length - 1}"
        text = (
            f"left out {self.left_out} of {self.rows} row(s) with an empty cell "
            f"(empty cells: {self.tags()}); the longest outage: {length} row(s) "
            f"({source} {where}); "
        )
        if not self.split:
            return text + (
                f"{self.used_rows} complete row(s) fitted, each row on its own "
                "(--nan-policy auto)"
            )
        text += f"the rest split there into {len(self.runs)} run(s)"
        if self.short_runs:
            text += (
                f", {self.short_runs} run(s) shorter than {self.min_rows} rows "
                f"dropped ({self.short_rows} rows)"
            )
        return text + " (--nan-policy auto)"

    def reading(self) -> dict[str, object]:
        """What the model file remembers of them (``reading["incomplete_rows"]``)."""
        length, source, first = self.longest
        return {
            "rows": self.rows,
            "left_out": self.left_out,
            "empty_cells": dict(self.empty_cells),
            "longest_outage": {"rows": length, "source": source, "first_row": first},
            "runs": len(self.runs),
            "split": self.split,
            "min_run_rows": self.min_rows,
            "short_runs_dropped": self.short_runs,
            "short_rows_dropped": self.short_rows,
        }


def _stretches(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Starts and stops of the stretches of True in a 1-D boolean array."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return edges[::2], edges[1::2]


def complete_runs(
    frames: Sequence[pd.DataFrame],
    *,
    sources: Sequence[str] | None = None,
    split: bool = True,
    min_rows: int = 1,
) -> CompleteRuns:
    """Leave out the rows with an empty cell; split the rest into runs there.

    Parameters
    ----------
    frames : sequence of DataFrame
        The training tables as read (numeric tags, empty cells NaN), each
        contiguous in time.
    sources : sequence of str, optional
        Their names, for the note (default ``"table 0"``, ...).
    split : bool
        True for a detector with memory: the complete rows of a table become
        runs at every left-out stretch, and runs shorter than ``min_rows`` are
        dropped. False for a detector that treats each row on its own: a
        table's complete rows stay one run.
    min_rows : int
        The shortest run kept (with ``split``).

    Returns
    -------
    CompleteRuns
        A table without empty cells is passed through as it is.
    """
    names = (
        list(sources)
        if sources is not None
        else [f"table {k}" for k in range(len(frames))]
    )
    runs: list[pd.DataFrame] = []
    bounds: list[tuple[int, int, int]] = []
    cells: dict[str, int] = {}
    rows = left_out = short_runs = short_rows = 0
    longest = (0, "", 0)
    for k, frame in enumerate(frames):
        n = len(frame)
        rows += n
        empty = frame.isna().to_numpy()
        incomplete = empty.any(axis=1)
        if not incomplete.any():
            runs.append(frame)
            bounds.append((k, 0, n))
            continue
        left_out += int(incomplete.sum())
        for name, count in zip(frame.columns, empty.sum(axis=0).tolist(), strict=True):
            if count:
                cells[str(name)] = cells.get(str(name), 0) + int(count)
        starts, stops = _stretches(incomplete)
        lengths = stops - starts
        j = int(np.argmax(lengths))
        if lengths[j] > longest[0]:
            longest = (int(lengths[j]), names[k], int(starts[j]))
        complete = ~incomplete
        if not split:
            kept = np.flatnonzero(complete)
            if kept.size:
                runs.append(frame[complete].reset_index(drop=True))
                bounds.append((k, int(kept[0]), int(kept[-1]) + 1))
            continue
        for start, stop in zip(*_stretches(complete), strict=True):
            if stop - start >= min_rows:
                runs.append(frame.iloc[start:stop].reset_index(drop=True))
                bounds.append((k, int(start), int(stop)))
            else:
                short_runs += 1
                short_rows += int(stop - start)
    order = sorted(cells, key=lambda name: -cells[name])  # stable: ties keep order
    return CompleteRuns(
        runs=runs,
        bounds=bounds,
        rows=rows,
        left_out=left_out,
        empty_cells={name: cells[name] for name in order},
        longest=longest,
        split=split,
        min_rows=min_rows if split else 1,
        short_runs=short_runs,
        short_rows=short_rows,
    )
