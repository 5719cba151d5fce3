"""Tags that carry no information in the training data: dead, frozen, mostly empty.

Raw historian exports hold tags that are empty in every row (dead: a tag that
was not archived, a broken link) and tags frozen at one value (a sensor out of
service, a status held). Neither can be scaled or learnt from, so ``faultwatch
fit`` leaves them out by default (:func:`find_silent_tags`), names each in one
note (:meth:`SilentTags.note`), and the model file remembers them
(:meth:`SilentTags.to_reading`). When data scored later gives such a tag values
or variation (:meth:`SilentTags.revived`), ``monitor`` says so: the model
cannot use the tag until it is fitted again.

A tag is *dead* when none of its cells holds a number over all training runs
together, *frozen* when the numbers it holds do not vary: their standard
deviation is at most ``1e-12 * max(1, |mean|)`` (the test ``--drop-constant``
and the detectors apply). With ``mostly_empty`` (``fit --nan-policy auto``, the
default) a tag empty in more than that share of the training rows
(:data:`MOSTLY_EMPTY_SHARE`, half) is *mostly empty*: kept, it would cost the
training more than half its rows, so it is left out too.

May import: NumPy, pandas and the standard library.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["MOSTLY_EMPTY_SHARE", "SilentTags", "find_silent_tags"]

#: A live tag empty in more than this share of the training rows is left out by
#: ``fit --nan-policy auto`` (the default) like a dead one.
MOSTLY_EMPTY_SHARE = 0.5


@dataclass(frozen=True)
class SilentTags:
    """The dead, frozen and mostly empty tags of a training set.

    Attributes
    ----------
    dead : list of str
        Tags with no number in any training row.
    frozen : dict of str to float
        Tags with one value throughout the training, and that value.
    sparse : dict of str to float
        Tags empty in more than :data:`MOSTLY_EMPTY_SHARE` of the training rows
        (but not in all), and that share.
    """

    dead: list[str] = field(default_factory=list)
    frozen: dict[str, float] = field(default_factory=dict)
    sparse: dict[str, float] = field(default_factory=dict)

    @property
    def names(self) -> list[str]:
        """Every silent tag: the dead ones, the frozen ones, the mostly empty."""
        return [*self.dead, *self.frozen, *self.sparse]

    def __bool__(self) -> bool:
        return bool(self.dead or self.frozen or self.sparse)

    def details(self) -> str:
        """Every silent tag, grouped by why (e.g. ``"2 empty in every row: 'a',
        'b'; 1 frozen at one value: 'c' (at 0)"``; '' if none)."""
        parts = []
        if self.dead:
            parts.append(
                f"{len(self.dead)} empty in every row: "
                + ", ".join(f"'{name}'" for name in self.dead)
            )
        if self.frozen:
            parts.append(
                f"{len(self.frozen)} frozen at one value: "
                + ", ".join(
                    f"'{name}' (at {_number(value)})"
                    for name, value in self.frozen.items()
                )
            )
        if self.sparse:
            parts.append(
                f"{len(self.sparse)} mostly empty: "
                + ", ".join(
                    f"'{name}' (empty in {_percent(share)} of the rows)"
                    for name, share in self.sparse.items()
                )
            )
        return "; ".join(parts)

    def note(self) -> str:
        """One line naming every silent tag and why it was left out ('' if none)."""
        if not self:
            return ""
        little = "little or no" if self.sparse else "no"
        return (
            f"left out {len(self.names)} tag(s) that carry {little} information "
            f"({self.details()}); the model remembers them and monitor says if one "
            "comes alive"
        )

    def to_reading(self) -> dict[str, Any]:
        """The model file's ``reading`` entries for them (``dead_columns``,
        ``frozen_columns``, and ``sparse_columns`` when a tag is mostly empty)."""
        reading: dict[str, Any] = {
            "dead_columns": list(self.dead),
            "frozen_columns": dict(self.frozen),
        }
        if self.sparse:
            reading["sparse_columns"] = dict(self.sparse)
        return reading

    @classmethod
    def from_reading(cls, reading: Mapping[str, Any] | None) -> SilentTags:
        """The silent tags a model file remembers (none for older files)."""
        reading = reading or {}
        dead = [str(name) for name in reading.get("dead_columns") or []]
        frozen = {
            str(name): float(value)
            for name, value in (reading.get("frozen_columns") or {}).items()
        }
        sparse = {
            str(name): float(share)
            for name, share in (reading.get("sparse_columns") or {}).items()
        }
        return cls(dead=dead, frozen=frozen, sparse=sparse)

    def revived(
        self,
        observed: Mapping[str, tuple[int, float, float]],
        rows: int | None = None,
    ) -> list[str]:
        """The silent tags that come alive in scored data, each with what it shows.

        Parameters
        ----------
        observed : mapping of str to (count, least, greatest)
            Per tag, its numeric cells in the data scored
            (``ReadReport.observed``).
        rows : int, optional
            The rows of the data scored (``ReadReport.rows``): a mostly empty
            tag comes alive when it is no longer mostly empty there; without
            ``rows`` mostly empty tags are not judged.

        Returns
        -------
        list of str
            E.g. ``"'a' (empty at fit, 40 values now)"``; tags not observed, still
            empty, or still at their frozen value are left out.
        """
        found = []
        for name in self.dead:
            count = observed.get(name, (0, math.nan, math.nan))[0]
            if count:
                found.append(f"'{name}' (empty at fit, {count} value(s) now)")
        for name, value in self.frozen.items():
            count, low, high = observed.get(name, (0, math.nan, math.nan))
            if not count:
                continue
            tolerance = 1e-12 * max(1.0, abs(value))
            if max(abs(low - value), abs(high - value)) <= tolerance:
                continue
            now = (
                f"now {_number(low)}"
                if high - low <= tolerance
                else f"now {_number(low)} to {_number(high)}"
            )
            found.append(f"'{name}' (frozen at {_number(value)} at fit, {now})")
        for name, share in self.sparse.items():
            count = observed.get(name, (0, math.nan, math.nan))[0]
            if rows and 1.0 - count / rows <= MOSTLY_EMPTY_SHARE:
                found.append(
                    f"'{name}' (empty in {_percent(share)} of the rows at fit, "
                    f"in {_percent(1.0 - count / rows)} now)"
                )
        return found


def find_silent_tags(
    runs: Sequence[pd.DataFrame],
    skip: Sequence[str] = (),
    *,
    mostly_empty: float | None = None,
) -> SilentTags:
    """The dead, frozen and (with ``mostly_empty``) mostly empty tags of the
    training runs, pooled.

    Parameters
    ----------
    runs : sequence of DataFrame
        The training runs as read, missing cells NaN (a tag absent from a run
        counts as empty there).
    skip : sequence of str
        Tags never left out (the commanded inputs: their detector judges them).
    mostly_empty : float, optional
        A tag neither dead nor frozen but empty in more than this share of the
        rows is mostly empty (:data:`MOSTLY_EMPTY_SHARE` for ``fit``); None
        finds none.

    Returns
    -------
    SilentTags
        In the column order of the runs.
    """
    if not runs:
        return SilentTags()
    data = pd.concat(list(runs), ignore_index=True) if len(runs) > 1 else runs[0]
    dead: list[str] = []
    frozen: dict[str, float] = {}
    sparse: dict[str, float] = {}
    for name in data.columns:
        if name in skip:
            continue
        column = data[name]
        present = column.dropna()
        if present.empty:
            dead.append(str(name))
            continue
        std = column.std(ddof=1)
        if not std > 1e-12 * max(1.0, abs(column.mean())):
            frozen[str(name)] = float(present.iloc[0])
            continue
        share = 1.0 - len(present) / len(column)
        if mostly_empty is not None and share > mostly_empty:
            sparse[str(name)] = round(share, 4)
    return SilentTags(dead=dead, frozen=frozen, sparse=sparse)


def _percent(share: float) -> str:
    """A share for a note: ``"83 %"`` (one decimal under 10 %)."""
    percent = round(100.0 * share, 1)
    return f"{percent:.1f} %" if percent < 10 else f"{percent:.0f} %"


def _number(value: float) -> str:
    """A value for a note: up to 6 significant digits, integers without a point."""
    if isinstance(value, np.generic):
        value = value.item()
    return f"{value:.6g}"
