"""Semi-synthetic faults injected into real normal recordings.

A detector chosen on a few labelled fault types learns those types. Injecting
faults of other kinds into *real* normal running (the standard semi-synthetic
protocol) gives development data with fault types the labelled files do not
have, on the real noise, drift and correlations of the plant. This module holds
the injector and the two recordings it is used on:

- SKAB's ``anomaly-free.csv`` (pump testbed, 1 s, 8 tags): the first
  :data:`faultwatch.studies.skab.TRAIN_ROWS` rows train, faults start after them;
- the Tennessee Eastman normal runs shipped with faultwatch: ``d00.dat`` (500
  rows, the training part) followed by ``d00_te.dat`` (960 rows), faults in the
  second. The two are separate simulation runs of the same steady operation; the
  junction is not a fault and is never labelled.

Fault kinds (:data:`FAULT_KINDS`), on one tag ``j`` with training standard
deviation ``sd_j`` (``ddof=1``, training rows only), size ``k`` in units of
``sd_j``, active on the rows ``onset <= t < end`` (the labelled rows):

``bias``
    ``x + k sd``.
``drift``
    A ramp ``x + k sd (t - onset + 1) / (end - onset)``: ``k sd`` on the last
    labelled row.
``stuck``
    Frozen: ``x[t] = x[onset - 1]`` (the last value before the onset); the
    size is not used (:func:`fault_cases` injects it once per tag).
``noise``
    ``x + k sd e`` with white Gaussian ``e``.
``oscillation``
    ``x + k sd sin(2 pi (t - onset) / period)``.
``intermittent``
    ``x + k sd`` in random bursts inside the labelled window (bursts and gaps
    of :data:`BURST_ROWS` rows, the first burst at the onset); the whole window
    is labelled.
``vibration``
    Accelerometer (vibration RMS) tags only: narrow-band power added to the
    vibration signal, growing linearly over the first half of the window and
    then held. An RMS value ``r`` with added band power ``P`` reads
    ``sqrt(r² + P)``; ``P`` is chosen so that the training mean ``m`` would read
    ``m + k sd``, and it beats at :data:`VIBRATION_BEAT` of its value with the
    oscillation period (two close tones).

Held-out kinds (:data:`HELD_OUT_KINDS`, never in the development grid):

``gain``
    A miscalibrated span: ``m + (1 + k / 4) (x - m)`` with ``m`` the training
    mean (1.75 times the deviation at 3 sd, 2.5 times at 6 sd).
``quantised``
    A resolution loss: ``x`` rounded to a step of ``k / 2`` training sd.

Endings (:data:`ENDINGS`): ``return`` (after ``end`` the tag is the recording
again) and ``settle`` (the fault ends and the plant settles at a new level:
from ``end`` on the tag stays offset by :data:`SETTLE_FRACTION` ``k sd``, a new
steady state, labelled normal). :func:`fault_cases` gives ``bias`` and
``drift`` both endings, the other kinds ``return``.

Every function is pure (the input frame is copied) and deterministic given its
``seed``.

May import: NumPy, pandas, :mod:`faultwatch.exceptions`,
:mod:`faultwatch.datasets`, :mod:`faultwatch.studies.skab`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from ..datasets import load_tep
from ..exceptions import DataError
from .skab import read_skab

__all__ = [
    "ALL_KINDS",
    "BURST_ROWS",
    "ENDINGS",
    "FAULT_KINDS",
    "HELD_OUT_KINDS",
    "SETTLE_FRACTION",
    "SIZES_SD",
    "SKAB_LAYOUT",
    "TEP_LAYOUT",
    "VIBRATION_BEAT",
    "FaultCase",
    "InjectionLayout",
    "fault_cases",
    "inject_fault",
    "is_vibration_tag",
    "skab_normal_recording",
    "tep_normal_recording",
]

#: The fault kinds, in the order :func:`fault_cases` generates them.
FAULT_KINDS = (
    "bias",
    "drift",
    "stuck",
    "noise",
    "oscillation",
    "intermittent",
    "vibration",
)

#: Kinds kept for the held-out set only: :func:`fault_cases` injects them when
#: asked (``kinds=``), the development grid never does.
HELD_OUT_KINDS = ("gain", "quantised")

#: Every kind :func:`inject_fault` knows.
ALL_KINDS = FAULT_KINDS + HELD_OUT_KINDS

#: How a fault ends: back to the recording, or at a new steady level.
ENDINGS = ("return", "settle")

#: Fault sizes in units of the tag's training standard deviation.
SIZES_SD = (2.0, 4.0, 8.0)

#: The share of the fault's size that stays after a ``settle`` ending.
SETTLE_FRACTION = 0.5

#: Shortest and longest burst (and gap) of an ``intermittent`` fault, in rows.
BURST_ROWS = (5, 20)

#: Relative beat of the added vibration-band power.
VIBRATION_BEAT = 0.2

#: Kinds that have both endings in :func:`fault_cases`.
_BOTH_ENDINGS = ("bias", "drift")


class FaultCase(NamedTuple):
    """One injected case: unpacks as ``frame, labels, description``.

    Attributes
    ----------
    frame : DataFrame
        The recording with the fault injected (training rows included, same
        index and columns as the recording).
    labels : Series of int
        1 on the fault's rows (``onset <= t < end``), 0 elsewhere, same index.
    description : dict
        ``kind``, ``tag``, ``size_sd``, ``onset``, ``end``, ``ending``, ``sd``
        (the tag's training standard deviation), ``train_rows``, ``seed``,
        ``source`` and ``name`` (one line saying what was injected).
    """

    frame: pd.DataFrame
    labels: pd.Series
    description: dict[str, Any]


class InjectionLayout(NamedTuple):
    """Where faults go in a recording, in rows.

    Attributes
    ----------
    train_rows : int
        Rows that train the detector; no fault starts before ``train_rows +
        onset_after[0]``.
    onset_after : (int, int)
        The onset is drawn uniformly in ``train_rows + [lo, hi]``.
    duration : (int, int)
        The number of labelled rows is drawn uniformly in ``[lo, hi]``.
    after_end : int
        Rows kept after the end (to see the alarm clear, or not).
    period : int
        Oscillation period in rows.
    """

    train_rows: int
    onset_after: tuple[int, int]
    duration: tuple[int, int]
    after_end: int
    period: int


#: SKAB anomaly-free (1 s rows): onset 5-25 min after training, 5-10 min long,
#: 10 min kept after the end, a 20 s oscillation.
SKAB_LAYOUT = InjectionLayout(400, (300, 1500), (300, 600), 600, 20)

#: TEP (3 min rows): onset 5-15 h after the 500 training rows, 5-10 h long,
#: 10 h kept after the end, a 30 min oscillation.
TEP_LAYOUT = InjectionLayout(500, (100, 300), (100, 200), 200, 10)


def is_vibration_tag(name: str) -> bool:
    """True for a vibration (accelerometer) tag, by its name."""
    lowered = name.lower()
    return "accel" in lowered or "vibr" in lowered


def _bursts(length: int, rng: np.random.Generator) -> np.ndarray:
    """On/off pattern of an intermittent fault, starting with a burst."""
    lo, hi = BURST_ROWS
    on = np.zeros(length, dtype=bool)
    t, active = 0, True
    while t < length:
        run = int(rng.integers(lo, hi + 1))
        on[t : t + run] = active
        t += run
        active = not active
    return on


def _fault_effect(
    kind: str,
    values: np.ndarray,
    onset: int,
    end: int,
    size: float,
    sd: float,
    mean: float,
    period: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """The tag's values on the labelled rows ``onset .. end - 1`` under the fault."""
    x = values[onset:end]
    n = end - onset
    steps = np.arange(n, dtype=np.float64)
    if kind == "bias":
        return x + size * sd
    if kind == "drift":
        return x + size * sd * (steps + 1.0) / n
    if kind == "stuck":
        return np.full(n, values[onset - 1])
    if kind == "noise":
        return x + size * sd * rng.standard_normal(n)
    if kind == "oscillation":
        return x + size * sd * np.sin(2.0 * math.pi * steps / period)
    if kind == "intermittent":
        return x + size * sd * _bursts(n, rng)
    if kind == "gain":
        return mean + (1.0 + size / 4.0) * (x - mean)
    if kind == "quantised":
        step = size * sd / 2.0
        return np.round(x / step) * step
    if kind == "vibration":
        power = (mean + size * sd) ** 2 - mean**2
        growth = np.minimum(1.0, (steps + 1.0) / max(1.0, n / 2.0))
        beat = 1.0 + VIBRATION_BEAT * np.sin(2.0 * math.pi * steps / period)
        return np.sqrt(np.maximum(x, 0.0) ** 2 + power * growth * beat)
    raise DataError(f"unknown fault kind {kind!r}; expected one of {ALL_KINDS}.")


def inject_fault(
    frame: pd.DataFrame,
    *,
    kind: str,
    tag: str,
    size_sd: float,
    onset: int,
    end: int,
    train_rows: int,
    ending: str = "return",
    period: int = 20,
    seed: int = 0,
    source: str = "",
) -> FaultCase:
    """Inject one fault into one tag of a normal recording.

    Parameters
    ----------
    frame : DataFrame
        The normal recording, numeric columns only, training rows first.
    kind : str
        One of :data:`ALL_KINDS` (module docstring).
    tag : str
        The column to corrupt.
    size_sd : float
        Size in units of the tag's training standard deviation.
    onset, end : int
        Row positions: the fault is active (and labelled) on ``onset <= t < end``.
    train_rows : int
        The training rows (``onset >= train_rows`` is required); they set the
        tag's standard deviation and mean.
    ending : {"return", "settle"}, default "return"
        After ``end``: the recording again, or the recording offset by
        :data:`SETTLE_FRACTION` ``size_sd`` sd (a new steady state, labelled 0).
    period : int, default 20
        Oscillation (and vibration beat) period in rows.
    seed : int, default 0
        Seed of the random parts (noise, bursts).
    source : str, optional
        The recording's name, for the description.

    Returns
    -------
    FaultCase
        ``(frame, labels, description)``.

    Raises
    ------
    DataError
        Unknown kind, ending or tag, a window outside the frame or starting in
        the training rows, a vibration fault on a tag that is not a vibration
        tag, or a tag constant in training.
    """
    if kind not in ALL_KINDS:
        raise DataError(f"unknown fault kind {kind!r}; expected one of {ALL_KINDS}.")
    if ending not in ENDINGS:
        raise DataError(f"unknown ending {ending!r}; expected one of {ENDINGS}.")
    if tag not in frame.columns:
        raise DataError(f"no column {tag!r} in the recording.")
    if kind == "vibration" and not is_vibration_tag(tag):
        raise DataError(f"vibration faults need an accelerometer tag, not {tag!r}.")
    if not train_rows <= onset < end <= len(frame) or onset < 1:
        raise DataError(
            f"fault window {onset}..{end} must lie after the {train_rows} training "
            f"rows and inside the {len(frame)} rows."
        )
    column = frame.columns.get_loc(tag)
    values = frame[tag].to_numpy(dtype=np.float64)
    training = values[:train_rows]
    sd = float(np.std(training, ddof=1))
    mean = float(np.mean(training))
    if not sd > 0.0:
        raise DataError(f"tag {tag!r} is constant in training: no size unit.")
    rng = np.random.default_rng(seed)
    faulty = values.copy()
    faulty[onset:end] = _fault_effect(
        kind, values, onset, end, float(size_sd), sd, mean, period, rng
    )
    if ending == "settle":
        faulty[end:] = values[end:] + SETTLE_FRACTION * float(size_sd) * sd
    out = frame.copy()
    out.iloc[:, column] = faulty
    labels = pd.Series(np.zeros(len(frame), dtype=np.int64), index=frame.index)
    labels.iloc[onset:end] = 1
    description = {
        "name": f"{kind} {size_sd:g} sd on {tag} ({ending})",
        "kind": kind,
        "tag": tag,
        "size_sd": float(size_sd),
        "onset": int(onset),
        "end": int(end),
        "ending": ending,
        "sd": sd,
        "train_rows": int(train_rows),
        "seed": int(seed),
        "source": source,
    }
    return FaultCase(out, labels, description)


def _variants(tag: str, sizes: Sequence[float], kinds: Sequence[str]):
    """(kind, size, ending) of every case on one tag."""
    for kind in kinds:
        if kind == "vibration" and not is_vibration_tag(tag):
            continue
        endings = ENDINGS if kind in _BOTH_ENDINGS else ("return",)
        kind_sizes = (
            sizes[len(sizes) // 2 : len(sizes) // 2 + 1] if kind == "stuck" else sizes
        )
        for size in kind_sizes:
            for ending in endings:
                yield kind, float(size), ending


def fault_cases(
    frame: pd.DataFrame,
    layout: InjectionLayout,
    *,
    tags: Sequence[str] | None = None,
    kinds: Sequence[str] = FAULT_KINDS,
    sizes: Sequence[float] = SIZES_SD,
    seed: int = 0,
    source: str = "",
) -> list[FaultCase]:
    """Every fault kind in every tag at every size, one case each.

    ``bias`` and ``drift`` come with both endings, the other kinds end with
    ``return``; ``stuck`` is injected once per tag (its size only matters for a
    ``settle`` ending; the middle size is used); ``vibration`` only on
    accelerometer tags. Onsets and durations are drawn per case from
    ``layout``; each case is cut ``layout.after_end`` rows after its end.

    Parameters
    ----------
    frame : DataFrame
        The normal recording (numeric columns, training rows first).
    layout : InjectionLayout
        Training rows and the ranges of onset and duration.
    tags : sequence of str, optional
        Columns to corrupt (default: all).
    kinds : sequence of str, default :data:`FAULT_KINDS`
    sizes : sequence of float, default :data:`SIZES_SD`
    seed : int, default 0
        The same seed gives the same cases.
    source : str, optional
        The recording's name, for the descriptions.

    Returns
    -------
    list of FaultCase

    Raises
    ------
    DataError
        If the recording is too short for the layout.
    """
    tags = list(frame.columns if tags is None else tags)
    longest = (
        layout.train_rows
        + layout.onset_after[1]
        + layout.duration[1]
        + layout.after_end
    )
    if len(frame) < longest:
        raise DataError(
            f"the recording has {len(frame)} rows; the layout needs {longest}."
        )
    rng = np.random.default_rng(seed)
    cases = []
    for tag in tags:
        for kind, size, ending in _variants(tag, sizes, kinds):
            onset = layout.train_rows + int(
                rng.integers(*layout.onset_after, endpoint=True)
            )
            end = onset + int(rng.integers(*layout.duration, endpoint=True))
            case_seed = int(rng.integers(2**31))
            case = inject_fault(
                frame.iloc[: end + layout.after_end],
                kind=kind,
                tag=tag,
                size_sd=size,
                onset=onset,
                end=end,
                train_rows=layout.train_rows,
                ending=ending,
                period=layout.period,
                seed=case_seed,
                source=source,
            )
            cases.append(case)
    return cases


def skab_normal_recording(path: str | Path) -> pd.DataFrame:
    """SKAB's ``anomaly-free.csv``: its sensor columns, indexed by time.

    Parameters
    ----------
    path : str or Path
        The file (``.../anomaly-free/anomaly-free.csv``).

    Returns
    -------
    DataFrame
    """
    return read_skab(path).drop(columns=["anomaly", "changepoint"])


def tep_normal_recording() -> pd.DataFrame:
    """TEP normal running: ``d00.dat`` (500 rows) then ``d00_te.dat`` (960 rows).

    Returns
    -------
    DataFrame
        1 460 rows x 52 columns, a fresh ``RangeIndex``; train on the first 500
        (:data:`TEP_LAYOUT`).
    """
    frame = pd.concat([load_tep(0, "train"), load_tep(0, "test")], ignore_index=True)
    frame.index.name = "sample"
    return frame
