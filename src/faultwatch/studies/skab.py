"""The SKAB benchmark: reader, leaderboard protocol, scorer and runner.

SKAB (Skoltech Anomaly Benchmark, Katser & Kozitsin 2020, DOI
10.34740/KAGGLE/DSV/1693952) is real data from a water-circulation testbed: a
centrifugal pump, valves and a tank, eight sensors sampled once a second. Each
file is one experiment; faults (valve closing, leaks, rotor imbalance,
cavitation, ...) are labelled per row (``anomaly``) and by change points
(``changepoint``). The data is GPL-3.0: faultwatch never ships it; point
:func:`run_skab_benchmark` (``faultwatch benchmark skab --data DIR --out OUT``) at
your own copy.

The leaderboard protocol (SKAB's ``core/utils.py`` and ``core/metrics.py``, as
described in its README), implemented here from that description:

- **split**: every file separately; its first :data:`TRAIN_ROWS` rows train the
  detector, the prediction is a 0/1 alarm on each remaining (test) row;
- **outlier metrics**, pooled over files: the confusion matrix of the test rows
  (on the timestamps both the labels and the prediction have) is summed over
  files, then ``F1 = TP / (TP + (FP + FN) / 2)``, ``FAR = FP / (FP + TN)`` and
  ``MAR = FN / (FN + TP)`` (in %);
- **change-point metrics**: a predicted change point is every switch of the
  alarm, ``|alarm[t] - alarm[t-1]|`` with ``alarm[-1] = 0``. Each true change
  point ``c`` opens a detection window ``[c, c + 60 s]`` (both ends included; a
  window that overlaps the previous one starts where that one ends). In each
  window the *first* predicted change point is a true positive, scored by the
  scaled tanh of :func:`nab_window_score`; a window without one is a miss
  (``A_fn``); a predicted change point outside every window is a false positive
  (``A_fp``); further predictions inside a window are not counted. The NAB score
  of a profile (Lavin & Ahmad 2015) is ``100 (S - S_null) / (S_perfect - S_null)``
  with the raw scores ``S`` summed over files, ``S_perfect = A_tp · windows`` and
  ``S_null = A_fn · windows``. Profiles (:data:`NAB_PROFILES`): standard
  ``A_tp = 1, A_fp = -0.11, A_fn = -1``; LowFP ``A_fp = -0.22``; LowFN
  ``A_fn = -2``.

``tests/test_skab.py`` checks that this scorer reproduces, to the printed
digits, the numbers of SKAB's published predictions on the development subset.

May import: NumPy, pandas, matplotlib, :mod:`faultwatch.exceptions`;
:mod:`faultwatch._base` and :mod:`faultwatch.report` inside functions; never
:mod:`faultwatch.cli`. Nothing in the library imports this module.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..exceptions import DataError

__all__ = [
    "DEFAULT_DETECTORS",
    "GROUP_ROLES",
    "NAB_PROFILES",
    "NAB_WINDOW_SECONDS",
    "PUBLISHED_LEADERBOARD",
    "SENSORS",
    "TARGETS",
    "TRAIN_ROWS",
    "BinaryCounts",
    "ChangePointCounts",
    "SkabFile",
    "binary_counts",
    "change_point_counts",
    "discover_skab",
    "markdown_table",
    "nab_window_score",
    "predicted_change_points",
    "read_skab",
    "run_skab_benchmark",
    "score_predictions",
    "summary_rows",
    "write_skab_outputs",
]

#: Rows of each file that train the detector (SKAB: ``train_size=400``).
TRAIN_ROWS = 400

#: Right-side detection window of each true change point.
NAB_WINDOW_SECONDS = 60.0

#: NAB application profiles ``(A_tp, A_fp, A_fn)`` (Lavin & Ahmad 2015, Table 1;
#: the values SKAB's scorer uses).
NAB_PROFILES: dict[str, tuple[float, float, float]] = {
    "standard": (1.0, -0.11, -1.0),
    "low_fp": (1.0, -0.22, -1.0),
    "low_fn": (1.0, -0.11, -2.0),
}

#: The eight sensors of the SKAB testbed, in file order.
SENSORS = (
    "Accelerometer1RMS",
    "Accelerometer2RMS",
    "Current",
    "Pressure",
    "Temperature",
    "Thermocouple",
    "Voltage",
    "Volume Flow RateRMS",
)

#: SKAB's published leaderboard on all 34 labelled files (its README, outlier
#: and change-point tables of v0.9): F1, FAR %, MAR %, NAB standard/LowFP/LowFN.
PUBLISHED_LEADERBOARD: dict[str, dict[str, float]] = {
    "Conv-AE": dict(
        f1=0.78,
        far=13.55,
        mar=28.02,
        nab_standard=23.61,
        nab_low_fp=21.54,
        nab_low_fn=27.55,
    ),
    "MSET": dict(
        f1=0.78,
        far=39.73,
        mar=14.13,
        nab_standard=13.84,
        nab_low_fp=10.22,
        nab_low_fn=17.37,
    ),
    "T-squared + Q (PCA)": dict(
        f1=0.76,
        far=26.62,
        mar=24.92,
        nab_standard=25.35,
        nab_low_fp=14.51,
        nab_low_fn=31.33,
    ),
    "LSTM-AE": dict(
        f1=0.74,
        far=29.96,
        mar=25.92,
        nab_standard=23.51,
        nab_low_fp=20.11,
        nab_low_fn=25.91,
    ),
    "T-squared": dict(
        f1=0.66,
        far=19.21,
        mar=42.60,
        nab_standard=19.54,
        nab_low_fp=10.20,
        nab_low_fn=24.31,
    ),
    "MSCRED": dict(
        f1=0.36,
        far=49.94,
        mar=69.88,
        nab_standard=32.42,
        nab_low_fp=16.53,
        nab_low_fn=40.28,
    ),
    "Isolation forest": dict(
        f1=0.29,
        far=2.56,
        mar=82.89,
        nab_standard=26.16,
        nab_low_fp=19.50,
        nab_low_fn=30.82,
    ),
}

#: Folder names of SKAB's published prediction files -> leaderboard names.
PUBLISHED_FOLDERS: dict[str, str] = {
    "Conv_AE": "Conv-AE",
    "MSET": "MSET",
    "T2-q": "T-squared + Q (PCA)",
    "LSTM_AE": "LSTM-AE",
    "T2": "T-squared",
    "MSCRED": "MSCRED",
    "Isolation_Forest": "Isolation forest",
}

#: Folder order of a SKAB data set; other folders with CSV files follow.
_GROUP_ORDER = ("valve1", "valve2", "other", "anomaly-free")


# ---------------------------------------------------------------------------
# reading
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class SkabFile:
    """One SKAB experiment.

    Attributes
    ----------
    group : str
        Its folder (``valve1``, ``valve2``, ``other``, ``anomaly-free``).
    name : str
        File name without ``.csv``.
    path : pathlib.Path
    frame : DataFrame
        Sensor columns and ``anomaly``/``changepoint`` (0/1 integers; zeros when
        the file has no labels), indexed by ``datetime``.
    """

    group: str
    name: str
    path: Path
    frame: pd.DataFrame = field(repr=False)

    @property
    def key(self) -> str:
        """``group/name``."""
        return f"{self.group}/{self.name}"

    @property
    def sensors(self) -> pd.DataFrame:
        """The sensor columns."""
        return self.frame.drop(columns=["anomaly", "changepoint"])

    @property
    def labelled(self) -> bool:
        """True if the file came with ``anomaly`` labels."""
        return bool(self.frame.attrs.get("labelled", True))

    def split(self, train_rows: int = TRAIN_ROWS) -> tuple[pd.DataFrame, pd.DataFrame]:
        """The leaderboard split: the first ``train_rows`` rows, and the rest."""
        return self.frame.iloc[:train_rows], self.frame.iloc[train_rows:]


def read_skab(path: str | Path) -> pd.DataFrame:
    """Read one SKAB file (``;``-separated, ``datetime`` column).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    DataFrame
        Float sensor columns and integer ``anomaly``/``changepoint`` columns
        (zeros, and ``frame.attrs["labelled"] = False``, when absent), indexed by
        a ``DatetimeIndex`` named ``datetime``.

    Raises
    ------
    DataError
        No ``datetime`` column, non-numeric or non-finite sensor values, or time
        going backwards.
    """
    path = Path(path)
    try:
        frame = pd.read_csv(path, sep=";")
    except (OSError, pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot read as a SKAB file: {exc}") from None
    if "datetime" not in frame.columns:
        raise DataError(
            f"{path}: no 'datetime' column; SKAB files are ';'-separated with a "
            f"datetime column (found {list(frame.columns)[:4]}...)."
        )
    try:
        index = pd.DatetimeIndex(pd.to_datetime(frame.pop("datetime")), name="datetime")
    except (ValueError, TypeError) as exc:
        raise DataError(f"{path}: bad datetime values: {exc}") from None
    if not index.is_monotonic_increasing:
        bad = int(np.flatnonzero(np.diff(index.asi8) < 0)[0]) + 2
        raise DataError(f"{path}: time goes backwards at data row {bad}.")
    labelled = "anomaly" in frame.columns
    labels = {}
    for column in ("anomaly", "changepoint"):
        values = (
            frame.pop(column)
            if column in frame.columns
            else pd.Series(0, index=frame.index)
        )
        labels[column] = values.fillna(0).astype(np.int64).to_numpy()
    for column in frame.columns:
        values = pd.to_numeric(frame[column], errors="coerce")
        bad = ~np.isfinite(values.to_numpy(dtype=np.float64))
        if bad.any():
            row = int(np.flatnonzero(bad)[0]) + 2
            raise DataError(
                f"{path}: column {column!r} is not a finite number at line {row}."
            )
        frame[column] = values.astype(np.float64)
    frame.index = index
    frame["anomaly"] = labels["anomaly"]
    frame["changepoint"] = labels["changepoint"]
    frame.attrs["labelled"] = labelled
    return frame


def _name_key(path: Path) -> tuple[int, float | str]:
    stem = path.stem
    try:
        return (0, float(stem))
    except ValueError:
        return (1, stem)


def discover_skab(data_dir: str | Path) -> list[SkabFile]:
    """Every SKAB file under ``data_dir``, in a fixed order.

    Files are taken from each sub-folder that holds ``*.csv`` files directly
    (``valve1``, ``valve2``, ``other``, ``anomaly-free`` first, in that order;
    any other folder after them, alphabetically; ``published`` and hidden
    folders are skipped), numerically by name within a folder.

    Parameters
    ----------
    data_dir : str or Path
        A SKAB ``data`` folder (the public set or a subset of it).

    Returns
    -------
    list of SkabFile

    Raises
    ------
    DataError
        If the folder does not exist or holds no SKAB files.
    """
    root = Path(data_dir)
    if not root.is_dir():
        raise DataError(f"{root}: no such folder (expected a SKAB data folder).")
    folders = [
        p
        for p in root.iterdir()
        if p.is_dir()
        and not p.name.startswith(".")
        and p.name != "published"
        and any(p.glob("*.csv"))
    ]
    rank = {name: i for i, name in enumerate(_GROUP_ORDER)}
    folders.sort(key=lambda p: (rank.get(p.name, len(rank)), p.name))
    files = []
    for folder in folders:
        for path in sorted(folder.glob("*.csv"), key=_name_key):
            files.append(SkabFile(folder.name, path.stem, path, read_skab(path)))
    if not files:
        raise DataError(
            f"{root}: no SKAB files found (expected sub-folders such as valve1/ "
            "with ';'-separated CSV files)."
        )
    return files


# ---------------------------------------------------------------------------
# scoring
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class BinaryCounts:
    """Row-wise confusion matrix of one or more files."""

    tp: int = 0
    tn: int = 0
    fp: int = 0
    fn: int = 0

    def __add__(self, other: BinaryCounts) -> BinaryCounts:
        return BinaryCounts(
            self.tp + other.tp,
            self.tn + other.tn,
            self.fp + other.fp,
            self.fn + other.fn,
        )

    def metrics(self) -> dict[str, float]:
        """F1, FAR % and MAR % (SKAB's definitions; NaN where undefined)."""
        tp, tn, fp, fn = self.tp, self.tn, self.fp, self.fn
        f1 = tp / (tp + (fp + fn) / 2) if tp + fp + fn else math.nan
        far = 100.0 * fp / (fp + tn) if fp + tn else math.nan
        mar = 100.0 * fn / (fn + tp) if fn + tp else math.nan
        return {"f1": f1, "far": far, "mar": mar}


def _as_series(values: object, index: pd.Index | None, name: str) -> pd.Series:
    if isinstance(values, pd.Series):
        series = values
    else:
        if index is None:
            raise DataError(f"{name}: give a Series with a DatetimeIndex, or an index.")
        series = pd.Series(np.asarray(values), index=index)
    if not isinstance(series.index, pd.DatetimeIndex):
        raise DataError(f"{name}: the index must be a DatetimeIndex.")
    return series


def binary_counts(true: pd.Series, alarm: pd.Series) -> BinaryCounts:
    """Confusion matrix of one file on the timestamps both series have.

    Parameters
    ----------
    true : Series of 0/1
        Row labels (``anomaly``) of the test rows, indexed by time.
    alarm : Series of 0/1
        The detector's alarm, indexed by time (may cover fewer rows).

    Returns
    -------
    BinaryCounts
    """
    true = _as_series(true, None, "true")
    alarm = _as_series(alarm, None, "alarm")
    if true.index.equals(alarm.index):
        t, p = true.to_numpy() == 1, alarm.to_numpy() == 1
    else:
        common = true.index.intersection(alarm.index)
        t = true[~true.index.duplicated()].reindex(common).to_numpy() == 1
        p = alarm[~alarm.index.duplicated()].reindex(common).to_numpy() == 1
    return BinaryCounts(
        int(np.sum(t & p)),
        int(np.sum(~t & ~p)),
        int(np.sum(~t & p)),
        int(np.sum(t & ~p)),
    )


def predicted_change_points(alarm: pd.Series) -> pd.Series:
    """Every switch of the alarm: ``|alarm[t] - alarm[t-1]|``, first value ``alarm[0]``.

    Parameters
    ----------
    alarm : Series of 0/1, indexed by time

    Returns
    -------
    Series of 0/1 with the same index
    """
    values = (np.asarray(alarm, dtype=np.int64) != 0).astype(np.int64)
    out = np.abs(np.diff(values, prepend=0))
    return pd.Series(out, index=alarm.index)


def nab_window_score(
    position: float, a_tp: float, a_fp: float, *, resolution: int = 1000
) -> float:
    """Score of the first detection in a window at relative ``position``.

    SKAB's variant of NAB's scaled sigmoid (Lavin & Ahmad 2015, eq. 1, with
    ``2/(1 + e^{5y}) - 1`` over a window): the window ``[left, right]`` is
    sampled at ``resolution`` points ``x_k = -π/2 + k π/(resolution - 1)``; a
    detection at relative position ``position = (t - left)/(right - left)`` takes
    point ``k = min(int(position · resolution), resolution - 1)`` and scores

    ``A_fp + (A_tp - A_fp)/2 · (1 - tanh(x_k) / tanh(π/2))``,

    which is ``A_tp`` at the left edge (an immediate detection) and ``A_fp`` at
    the right edge.

    Parameters
    ----------
    position : float
        ``(t - left)/(right - left)`` in [0, 1].
    a_tp, a_fp : float
        The profile's weights of a true and a false positive.
    resolution : int, default 1000
        Points of the sampled curve (SKAB uses 1000).

    Returns
    -------
    float

    Examples
    --------
    >>> round(nab_window_score(0.0, 1.0, -0.11), 6)
    1.0
    >>> round(nab_window_score(1.0, 1.0, -0.11), 6)
    -0.11
    >>> round(nab_window_score(0.5, 1.0, -0.11), 4)  # the middle: point k = 500
    0.444
    """
    k = min(int(position * resolution), resolution - 1)
    x = np.linspace(-np.pi / 2, np.pi / 2, resolution)[k]
    half = (a_tp - a_fp) / 2
    return float(half * -np.tanh(x) / np.tanh(np.pi / 2) + half + a_fp)


@dataclass(frozen=True)
class ChangePointCounts:
    """Change-point outcome of one or more files.

    Attributes
    ----------
    windows : int
        True change points (detection windows).
    detected : int
        Windows with a predicted change point.
    missed : int
        Windows without one.
    false : int
        Predicted change points outside every window.
    positions : tuple of float
        Relative position of the first detection in each detected window.
    delays : tuple of float
        Seconds from the true change point to that detection.
    """

    windows: int = 0
    detected: int = 0
    missed: int = 0
    false: int = 0
    positions: tuple[float, ...] = ()
    delays: tuple[float, ...] = ()

    def __add__(self, other: ChangePointCounts) -> ChangePointCounts:
        return ChangePointCounts(
            self.windows + other.windows,
            self.detected + other.detected,
            self.missed + other.missed,
            self.false + other.false,
            self.positions + other.positions,
            self.delays + other.delays,
        )

    def raw_score(self, profile: str) -> float:
        """``S = Σ TP scores + A_fp · false + A_fn · missed`` of a profile."""
        a_tp, a_fp, a_fn = NAB_PROFILES[profile]
        tp = sum(nab_window_score(p, a_tp, a_fp) for p in self.positions)
        return tp + a_fp * self.false + a_fn * self.missed

    def nab(self, profile: str) -> float:
        """Normalised NAB score in % (100 perfect, 0 = no detection at all)."""
        a_tp, _, a_fn = NAB_PROFILES[profile]
        if self.windows == 0:
            return math.nan
        null, perfect = a_fn * self.windows, a_tp * self.windows
        return 100.0 * (self.raw_score(profile) - null) / (perfect - null)

    def metrics(self) -> dict[str, float]:
        """NAB of each profile, missed and false change points, mean delay (s)."""
        out: dict[str, float] = {f"nab_{p}": self.nab(p) for p in NAB_PROFILES}
        out["missed_cp"] = float(self.missed)
        out["false_cp"] = float(self.false)
        out["true_cp"] = float(self.windows)
        out["mean_delay_s"] = float(np.mean(self.delays)) if self.delays else math.nan
        return out


def _windows(change_times: np.ndarray, width: int) -> list[list[int]]:
    """Right-side windows ``[c, c + width]`` (ns); an overlapping window starts
    where the previous one ends."""
    windows = [[int(c), int(c) + width] for c in change_times]
    for i in range(len(windows) - 1):
        if windows[i][1] >= windows[i + 1][0]:
            windows[i + 1][0] = windows[i][1]
    return windows


def _ns(index: pd.DatetimeIndex) -> np.ndarray:
    return index.as_unit("ns").asi8


def change_point_counts(
    true_cp: pd.Series, alarm: pd.Series, *, window: float = NAB_WINDOW_SECONDS
) -> ChangePointCounts:
    """Change-point outcome of one file (see the module docstring).

    Parameters
    ----------
    true_cp : Series of 0/1
        True change points of the test rows (``changepoint``), indexed by time.
    alarm : Series of 0/1
        The detector's alarm on the test rows, indexed by time.
    window : float, default 60.0
        Width in seconds of the detection window to the right of each true
        change point.

    Returns
    -------
    ChangePointCounts
    """
    true_cp = _as_series(true_cp, None, "true_cp")
    alarm = _as_series(alarm, None, "alarm")
    width = round(float(window) * 1e9)
    truth = _ns(true_cp.index)[np.asarray(true_cp) == 1]
    predicted_cp = predicted_change_points(alarm)
    times = np.sort(_ns(alarm.index)[predicted_cp.to_numpy() == 1])
    windows = _windows(truth, width)
    if not windows:
        return ChangePointCounts(0, 0, 0, int(times.size))
    outside = times < windows[0][0]
    for i, (_, right) in enumerate(windows):
        nxt = windows[i + 1][0] if i + 1 < len(windows) else None
        outside |= (times > right) & ((times < nxt) if nxt is not None else True)
    positions, delays, missed = [], [], 0
    for (left, right), cp in zip(windows, truth, strict=True):
        inside = times[(times >= left) & (times <= right)]
        if inside.size == 0:
            missed += 1
            continue
        first = int(inside[0])
        positions.append((first - left) / (right - left))
        delays.append((first - int(cp)) / 1e9)
    return ChangePointCounts(
        len(windows),
        len(positions),
        missed,
        int(outside.sum()),
        tuple(positions),
        tuple(delays),
    )


def score_predictions(
    truths: Sequence[pd.DataFrame], alarms: Sequence[pd.Series]
) -> dict[str, Any]:
    """Pooled leaderboard metrics of several files.

    Parameters
    ----------
    truths : sequence of DataFrame
        Per file, the test rows with ``anomaly`` and ``changepoint`` columns.
    alarms : sequence of Series of 0/1
        Per file, the detector's alarm on (some of) those rows, indexed by time.

    Returns
    -------
    dict
        ``f1``, ``far``, ``mar`` (pooled confusion matrix), ``nab_standard``,
        ``nab_low_fp``, ``nab_low_fn`` (raw scores summed over files), ``missed_cp``,
        ``false_cp``, ``true_cp``, ``mean_delay_s``, ``n_files`` and the counts
        ``tp``, ``tn``, ``fp``, ``fn``. Unrounded.
    """
    if len(truths) != len(alarms):
        raise DataError(f"{len(truths)} label sets but {len(alarms)} predictions.")
    binary, cps = BinaryCounts(), ChangePointCounts()
    for truth, alarm in zip(truths, alarms, strict=True):
        binary = binary + binary_counts(truth["anomaly"], alarm)
        cps = cps + change_point_counts(truth["changepoint"], alarm)
    out: dict[str, Any] = {**binary.metrics(), **cps.metrics()}
    out.update(
        n_files=len(truths), tp=binary.tp, tn=binary.tn, fp=binary.fp, fn=binary.fn
    )
    return out


# ---------------------------------------------------------------------------
# the benchmark
# ---------------------------------------------------------------------------
#: Role of each folder in faultwatch's design: the default detector and its
#: parameters were chosen on ``valve1`` only; everything else is held out.
GROUP_ROLES: dict[str, str] = {
    "valve1": "development",
    "valve2": "held out",
    "other": "held out",
    "anomaly-free": "held out",
}

#: Detectors run by default: (key, label, ``--method`` name, parameters). The
#: first is faultwatch's default for data without commands.
DEFAULT_DETECTORS: tuple[tuple[str, str, str, dict[str, Any]], ...] = (
    ("drift", "faultwatch default: DriftAwareMonitor()", "drift", {}),
    ("pca", "faultwatch PCA, fixed limits (PCAMonitor())", "pca", {}),
    ("dpca", "faultwatch dynamic PCA (DynamicPCAMonitor())", "dpca", {}),
    (
        "calibrated-cva",
        "faultwatch calibrated CVA (CalibratedCVAMonitor())",
        "calibrated-cva",
        {},
    ),
)

#: The acceptance bars: better than every published entry at once.
TARGETS: dict[str, tuple[str, float]] = {
    "f1": (">", 0.78),
    "far": ("<", 13.55),
    "nab_standard": (">", 25.35),
}

_METRIC_KEYS = (
    "f1",
    "far",
    "mar",
    "nab_standard",
    "nab_low_fp",
    "nab_low_fn",
    "missed_cp",
    "false_cp",
    "true_cp",
    "mean_delay_s",
)


def _echo(stream: Any, message: str) -> None:
    if stream is not None:
        print(message, file=stream, flush=True)


def _clean(value: Any) -> Any:
    """JSON-able: NaN -> None, NumPy scalars -> Python."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        value = float(value)
        return None if not math.isfinite(value) else value
    return value


def _pool(truths: list[pd.DataFrame], alarms: list[pd.Series]) -> dict[str, Any]:
    if not truths:
        return {}
    return score_predictions(truths, alarms)


def _meets(metrics: Mapping[str, Any]) -> dict[str, bool]:
    out = {}
    for key, (sign, bar) in TARGETS.items():
        value = metrics.get(key)
        ok = value is not None and not (isinstance(value, float) and math.isnan(value))
        out[key] = bool(ok and (value > bar if sign == ">" else value < bar))
    return out


def _read_prediction(path: Path) -> pd.Series:
    frame = pd.read_csv(path, index_col="datetime", parse_dates=True)
    if "alarm" not in frame.columns:
        raise DataError(f"{path}: a prediction file needs columns datetime,alarm.")
    return frame["alarm"]


def _group_tables(
    files: list[SkabFile], truths: list[pd.DataFrame], alarms: list[pd.Series]
) -> dict[str, Any]:
    """Pooled metrics per folder, over the labelled files, and over all files."""
    out: dict[str, Any] = {}
    groups = list(dict.fromkeys(f.group for f in files))
    for group in groups:
        idx = [i for i, f in enumerate(files) if f.group == group]
        out[group] = _pool([truths[i] for i in idx], [alarms[i] for i in idx])
    labelled = [i for i, f in enumerate(files) if f.labelled]
    out["leaderboard"] = _pool(
        [truths[i] for i in labelled], [alarms[i] for i in labelled]
    )
    held = [
        i
        for i, f in enumerate(files)
        if f.labelled and GROUP_ROLES.get(f.group, "held out") == "held out"
    ]
    out["held_out_labelled"] = _pool(
        [truths[i] for i in held], [alarms[i] for i in held]
    )
    out["all_files"] = _pool(truths, alarms)
    return out


def _score_published(
    files: list[SkabFile], truths: list[pd.DataFrame], folder: Path
) -> dict[str, Any]:
    """SKAB's published prediction files, scored by this scorer on these files."""
    out: dict[str, Any] = {}
    for algo_dir in sorted(p for p in folder.iterdir() if p.is_dir()):
        found = [(i, algo_dir / f.group / f"{f.name}.csv") for i, f in enumerate(files)]
        found = [(i, p) for i, p in found if p.exists()]
        if not found:
            continue
        sub_files = [files[i] for i, _ in found]
        sub_truths = [truths[i] for i, _ in found]
        preds = [_read_prediction(p) for _, p in found]
        label = PUBLISHED_FOLDERS.get(algo_dir.name, algo_dir.name)
        tables = _group_tables(sub_files, sub_truths, preds)
        out[label] = {"folder": algo_dir.name, "n_files": len(found), "groups": tables}
    return out


def run_skab_benchmark(
    data_dir: str | Path,
    out_dir: str | Path | None = None,
    *,
    detectors: Sequence[tuple[str, str, str, dict[str, Any]]] | None = None,
    published_dir: str | Path | None = None,
    progress: Any = None,
    html: bool = True,
    chart: bool = True,
) -> dict[str, Any]:
    """Run the SKAB leaderboard protocol on a SKAB data folder.

    Every file is split into its first :data:`TRAIN_ROWS` rows (fit) and the
    rest (test). Each detector is fitted on the training rows of the file and
    streams the whole file causally; its alarm on the test rows is the
    prediction (the training rows serve only as history for the moving
    windows). Metrics are pooled as SKAB pools them (module docstring).

    Parameters
    ----------
    data_dir : str or Path
        A SKAB data folder (``valve1/``, ``valve2/``, ``other/``,
        ``anomaly-free/``, or any subset).
    out_dir : str or Path, optional
        Where to write ``predictions/<folder>/<file>.csv`` (the default
        detector's ``datetime,alarm``), ``skab.json``, ``skab.png``,
        ``skab_alarms.png`` and ``skab.html``; None writes nothing.
    detectors : sequence of (key, label, method, params), optional
        Detectors to run (default :data:`DEFAULT_DETECTORS`; the first is the
        one whose predictions are written). A detector that fails is reported
        with its error, not fatal.
    published_dir : str or Path, optional
        SKAB's published prediction files (``ALGORITHM/<folder>/<file>.csv``);
        default ``data_dir/published`` when it exists. They are rescored on
        the same files.
    progress : file-like, optional
        Where to print one line per file (e.g. ``sys.stderr``).
    html, chart : bool
        Write the HTML page / the PNG charts.

    Returns
    -------
    dict
        ``files``, ``detectors`` (per detector: ``groups`` of pooled metrics
        -- each folder, ``leaderboard`` = all labelled files,
        ``held_out_labelled``, ``all_files`` --, ``per_file``, ``meets_targets``,
        ``seconds``), ``published_leaderboard`` (SKAB's README, 34 files),
        ``published_rescored``, ``targets``, ``protocol``, ``roles``.
    """
    from .._base import detector_for_method

    started = time.perf_counter()
    files = discover_skab(data_dir)
    specs = list(DEFAULT_DETECTORS if detectors is None else detectors)
    if not specs:
        raise DataError("No detectors to run.")
    _echo(
        progress,
        f"SKAB: {len(files)} file(s) in {data_dir}; detectors: "
        + ", ".join(s[0] for s in specs),
    )
    truths = [f.frame.iloc[TRAIN_ROWS:] for f in files]
    for f in files:
        if len(f.frame) <= TRAIN_ROWS:
            raise DataError(
                f"{f.path}: {len(f.frame)} rows; the protocol needs more "
                f"than {TRAIN_ROWS}."
            )
    results: dict[str, Any] = {}
    predictions: dict[str, list[pd.Series]] = {}
    for key, label, method, params in specs:
        cls = detector_for_method(method)
        alarms: list[pd.Series] = []
        per_file: list[dict[str, Any]] = []
        t0 = time.perf_counter()
        error = None
        for i, f in enumerate(files):
            sensors = f.sensors
            try:
                detector = cls(**params).fit(sensors.iloc[:TRAIN_ROWS])
                alarm = np.asarray(detector.evaluate(sensors).alarm)[TRAIN_ROWS:]
            except Exception as exc:
                error = f"{f.key}: {type(exc).__name__}: {exc}"
                break
            series = pd.Series(alarm.astype(np.int64), index=truths[i].index)
            alarms.append(series)
            one = score_predictions([truths[i]], [series])
            per_file.append({"file": f.key, **{k: one[k] for k in _METRIC_KEYS}})
            _echo(
                progress,
                f"  [{key}] {i + 1}/{len(files)} {f.key}: alarm on "
                f"{100 * alarm.mean():.1f} % of {alarm.size} test rows, "
                f"F1 {one['f1']:.2f}, false CPs {int(one['false_cp'])}",
            )
        seconds = time.perf_counter() - t0
        if error is not None:
            _echo(progress, f"  [{key}] failed: {error}")
            results[key] = {
                "label": label,
                "method": method,
                "params": params,
                "error": error,
            }
            continue
        groups = _group_tables(files, truths, alarms)
        results[key] = {
            "label": label,
            "method": method,
            "params": params,
            "groups": groups,
            "per_file": per_file,
            "seconds": seconds,
            "meets_targets": _meets(groups["leaderboard"]),
        }
        predictions[key] = alarms
    published_dir = (
        Path(data_dir) / "published" if published_dir is None else Path(published_dir)
    )
    rescored = (
        _score_published(files, truths, published_dir) if published_dir.is_dir() else {}
    )
    result: dict[str, Any] = {
        "data_dir": str(data_dir),
        "files": [
            {
                "file": f.key,
                "rows": len(f.frame),
                "test_rows": len(f.frame) - TRAIN_ROWS,
                "labelled": f.labelled,
                "role": GROUP_ROLES.get(f.group, "held out"),
            }
            for f in files
        ],
        "roles": {
            g: GROUP_ROLES.get(g, "held out")
            for g in dict.fromkeys(f.group for f in files)
        },
        "protocol": {
            "train_rows": TRAIN_ROWS,
            "nab_window_s": NAB_WINDOW_SECONDS,
            "nab_profiles": {
                k: dict(zip(("a_tp", "a_fp", "a_fn"), v, strict=True))
                for k, v in NAB_PROFILES.items()
            },
            "pooling": "confusion matrix and NAB raw scores summed over files",
            "leaderboard": "all labelled files (SKAB's 34 with the full data set); "
            "anomaly-free has no labels and is reported on its own",
        },
        "targets": {k: {"sign": s, "bar": b} for k, (s, b) in TARGETS.items()},
        "detectors": results,
        "default": specs[0][0],
        "published_leaderboard": PUBLISHED_LEADERBOARD,
        "published_rescored": rescored,
        "seconds": time.perf_counter() - started,
    }
    result = _clean(result)
    if out_dir is not None:
        written = write_skab_outputs(
            result, files, predictions.get(specs[0][0]), out_dir, html=html, chart=chart
        )
        result["written"] = [str(p) for p in written]
        _echo(progress, "wrote " + ", ".join(str(p) for p in written[-4:]))
    return result


# ---------------------------------------------------------------------------
# outputs
# ---------------------------------------------------------------------------
def _fmt(value: Any, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    if isinstance(value, float) and value.is_integer() and digits == 0:
        return str(int(value))
    return f"{value:.{digits}f}"


def summary_rows(result: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One row per (detector or published entry, file group): the measured table."""
    rows: list[dict[str, Any]] = []
    for entry in result["detectors"].values():
        if "error" in entry:
            rows.append(
                {"detector": entry["label"], "files": "-", "error": entry["error"]}
            )
            continue
        for group, metrics in entry["groups"].items():
            if not metrics:
                continue
            rows.append(
                {
                    "detector": entry["label"],
                    "files": group,
                    "role": result["roles"].get(group, ""),
                    **{k: metrics.get(k) for k in _METRIC_KEYS},
                    "n_files": metrics.get("n_files"),
                }
            )
    for label, entry in result.get("published_rescored", {}).items():
        for group in ("leaderboard", "valve1", "valve2"):
            metrics = entry["groups"].get(group)
            if metrics:
                rows.append(
                    {
                        "detector": f"published {label} (rescored)",
                        "files": group,
                        "role": result["roles"].get(group, ""),
                        **{k: metrics.get(k) for k in _METRIC_KEYS},
                        "n_files": metrics.get("n_files"),
                    }
                )
    for label, metrics in result["published_leaderboard"].items():
        rows.append(
            {
                "detector": f"published {label} (SKAB README)",
                "files": "SKAB 34 files",
                "role": "",
                **{k: metrics.get(k) for k in _METRIC_KEYS},
            }
        )
    return rows


def markdown_table(
    result: Mapping[str, Any], groups: Sequence[str] | None = None
) -> str:
    """The measured table as Markdown (F1, FAR, MAR, NAB x3, missed/false CPs)."""
    head = (
        "| detector | files | F1 | FAR % | MAR % | NAB std | NAB LowFP | NAB LowFN "
        "| missed CP | false CP |\n|---|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for row in summary_rows(result):
        if "error" in row:
            lines.append(f"| {row['detector']} | failed: {row['error']} |||||||||")
            continue
        if (
            groups is not None
            and row["files"] not in groups
            and not row["files"].startswith("SKAB")
        ):
            continue
        lines.append(
            f"| {row['detector']} | {row['files']} | {_fmt(row['f1'])} "
            f"| {_fmt(row['far'])} | {_fmt(row['mar'])} | {_fmt(row['nab_standard'])} "
            f"| {_fmt(row['nab_low_fp'])} "
            f"| {_fmt(row['nab_low_fn'])} | {_fmt(row.get('missed_cp'), 0)} "
            f"| {_fmt(row.get('false_cp'), 0)} |"
        )
    return "\n".join(lines)


def _bar_chart(result: Mapping[str, Any]):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels, values = [], []
    for key, entry in result["detectors"].items():
        if "error" in entry or not entry["groups"].get("leaderboard"):
            continue
        label = entry["label"].split(": ", 1)[-1]
        labels.append(
            label + (" [faultwatch default]" if key == result["default"] else "")
        )
        values.append(entry["groups"]["leaderboard"])
    ours = len(labels)
    for label, metrics in result["published_leaderboard"].items():
        labels.append(f"{label} (published, 34 files)")
        values.append(metrics)
    fig, axes = plt.subplots(1, 3, figsize=(13, 0.45 * len(labels) + 1.6), sharey=True)
    y = np.arange(len(labels))
    colors = ["#1f5fa8"] * ours + ["#9aa5b1"] * (len(labels) - ours)
    for ax, (key, title) in zip(
        axes,
        (
            ("f1", "F1 (higher is better)"),
            ("far", "FAR % (lower is better)"),
            ("nab_standard", "NAB standard (higher is better)"),
        ),
        strict=True,
    ):
        data = [np.nan if v.get(key) is None else v[key] for v in values]
        ax.barh(y, data, color=colors)
        bar = TARGETS[key][1]
        ax.axvline(bar, color="#c0392b", lw=1, ls="--")
        ax.set_title(title, fontsize=10)
        for yi, d in zip(y, data, strict=True):
            if np.isfinite(d):
                ax.text(d, yi, f" {d:.2f}", va="center", fontsize=7)
    axes[0].set_yticks(y, labels, fontsize=8)
    axes[0].invert_yaxis()
    fig.suptitle(
        f"SKAB leaderboard protocol on {result['data_dir']} (labelled files); "
        "dashed: the bar to beat",
        fontsize=10,
    )
    fig.tight_layout()
    return fig


def _alarm_raster(files: list[SkabFile], alarms: list[pd.Series]):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    width = max(len(a) for a in alarms)
    width = min(width, 1200)
    grid = np.full((len(files), width), np.nan)
    for i, (f, alarm) in enumerate(zip(files, alarms, strict=True)):
        truth = f.frame["anomaly"].iloc[TRAIN_ROWS:].to_numpy()[:width]
        a = alarm.to_numpy()[:width]
        grid[i, : a.size] = np.select(
            [(truth == 0) & (a == 0), (truth == 1) & (a == 1), (truth == 0) & (a == 1)],
            [0, 1, 2],
            3,
        )
    cmap = ListedColormap(["#ffffff", "#2e8b57", "#c0392b", "#c9ced6"])
    fig, ax = plt.subplots(figsize=(11, 0.22 * len(files) + 1.4))
    ax.imshow(grid, aspect="auto", interpolation="nearest", cmap=cmap, vmin=0, vmax=3)
    ax.set_yticks(np.arange(len(files)), [f.key for f in files], fontsize=6)
    ax.set_xlabel("test row (first 1200 shown)")
    ax.set_title(
        "default detector per test row: green = fault alarmed, red = false alarm, "
        "grey = fault missed",
        fontsize=9,
    )
    fig.tight_layout()
    return fig


def write_skab_outputs(
    result: dict[str, Any],
    files: list[SkabFile],
    alarms: list[pd.Series] | None,
    out_dir: str | Path,
    *,
    html: bool = True,
    chart: bool = True,
) -> list[Path]:
    """Write predictions, ``skab.json``, the charts and the HTML page.

    Returns
    -------
    list of Path
        The files written (predictions first).
    """
    import json

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    if alarms is not None:
        for f, alarm in zip(files, alarms, strict=True):
            path = out / "predictions" / f.group / f"{f.name}.csv"
            path.parent.mkdir(parents=True, exist_ok=True)
            frame = pd.DataFrame(
                {"alarm": alarm.to_numpy().astype(np.int64)}, index=alarm.index
            )
            frame.index = frame.index.strftime("%Y-%m-%d %H:%M:%S")
            frame.index.name = "datetime"
            frame.to_csv(path)
            written.append(path)
    path = out / "skab.json"
    path.write_text(json.dumps(_clean(result), indent=1, allow_nan=False))
    written.append(path)
    figures = []
    if chart:
        import matplotlib.pyplot as plt

        bars = _bar_chart(result)
        bars.savefig(out / "skab.png", dpi=110)
        written.append(out / "skab.png")
        figures.append(("Leaderboard metrics (pooled over the labelled files)", bars))
        if alarms is not None:
            raster = _alarm_raster(files, alarms)
            raster.savefig(out / "skab_alarms.png", dpi=110)
            written.append(out / "skab_alarms.png")
            figures.append(("Alarms of the default detector, file by file", raster))
    if html:
        from ..report import HtmlReport

        report = HtmlReport("SKAB benchmark", subtitle=f"data: {result['data_dir']}")
        report.add_paragraph(
            "Leaderboard protocol: per file, the first 400 rows train the detector, "
            "the rest is scored; F1/FAR/MAR from the confusion matrix summed over "
            "files; NAB (standard, LowFP, LowFN) with a 60 s window to the right of "
            "each true change point. The default detector was chosen on valve1 "
            "only; valve2, other and anomaly-free are held out."
        )
        rows = [r for r in summary_rows(result) if "error" not in r]
        table = pd.DataFrame(rows)
        cols = [
            "detector",
            "files",
            "role",
            "f1",
            "far",
            "mar",
            "nab_standard",
            "nab_low_fp",
            "nab_low_fn",
            "missed_cp",
            "false_cp",
        ]
        report.add_heading("Measured table")
        report.add_table(
            table[[c for c in cols if c in table.columns]],
            index=False,
            float_format=".2f",
            caption="Ours on these files next to SKAB's published numbers.",
        )
        for caption, fig in figures:
            report.add_figure(fig, caption=caption, close=False)
        written.append(Path(report.write(out / "skab.html")))
    if figures:
        import matplotlib.pyplot as plt

        for _, fig in figures:
            plt.close(fig)
    return written


# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------
