"""The online monitor: score a stream row by row or chunk by chunk.

:class:`OnlineMonitor` scores rows as they arrive (one at a time or in chunks of
any size) with any registered detector, and carries everything a stream needs
between calls: the detector's ``state``, the on/off-delay alarm filter, a causal
wavelet buffer and the alarm event that is still open. Feeding a series in chunks
of any sizes gives the batch result ``detector.evaluate(X)`` (to rounding,
1e-12); the state is a JSON-able checkpoint (:meth:`OnlineMonitor.state_dict`,
:meth:`OnlineMonitor.restore`) tied to the model by its fingerprint.

It works against the detector protocol of :mod:`faultwatch._base` only: a
detector may offer a single-row fast path through
:meth:`~faultwatch._base.Detector.row_scorer` (PCA does), which must give the
same numbers as :meth:`~faultwatch._base.Detector.evaluate`. A caller that
scores the rows itself (``faultwatch watch``, through
:func:`faultwatch.scoring.score_table`) hands the result to
:meth:`OnlineMonitor.track` for the alarm delays and the events.

May import: NumPy, pandas, :mod:`faultwatch._base`, :mod:`faultwatch.alarms`,
:mod:`faultwatch._validation`. Out-of-core fitting is in
:mod:`faultwatch.moments`.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from ._base import Detector, Result, check_columns
from ._validation import check_array, check_int, frame_to_array
from .alarms import alarm_run_peaks, alarm_runs, delays_kernel
from .exceptions import DataError

__all__ = [
    "CHECKPOINT_FORMAT",
    "OnlineMonitor",
    "OnlineResult",
    "model_fingerprint",
]

#: ``format`` entry of an :meth:`OnlineMonitor.state_dict` checkpoint.
CHECKPOINT_FORMAT = "faultwatch-online-state"
_CHECKPOINT_VERSION = 2


@dataclass(frozen=True, slots=True)
class OnlineResult:
    """What :meth:`OnlineMonitor.update` returns for a chunk of rows.

    Attributes
    ----------
    result : Result
        The detector's result for these rows; its attributes are also
        reachable directly (``online_result.t2``).
    alarm : ndarray of bool
        The alarm after the on/off delays (the detector's ``alarm`` when no delay
        is configured).
    first_row : int
        Stream index of the first row of the chunk (rows scored before it).
    closed_events : tuple of dict
        Alarm events that ended within this chunk (see
        :meth:`OnlineMonitor.open_event` for the fields).
    """

    result: Result
    alarm: np.ndarray
    first_row: int
    closed_events: tuple[dict[str, Any], ...] = ()

    def __getattr__(self, name: str) -> Any:
        return getattr(object.__getattribute__(self, "result"), name)

    def __len__(self) -> int:
        return int(self.alarm.size)

    def to_frame(self) -> pd.DataFrame:
        """The detector's ``to_frame()`` with ``alarm`` after delays, indexed by row."""
        frame = self.result.to_frame().reset_index(drop=True)
        frame["alarm"] = self.alarm.astype(np.int8)
        frame.index = pd.RangeIndex(self.first_row, self.first_row + len(frame))
        return frame


def model_fingerprint(model: Detector) -> str:
    """SHA-256 of a detector's kind and ``to_dict()`` (see ``Detector.fingerprint``)."""
    return model.fingerprint()


class OnlineMonitor:
    """Score a stream row by row or chunk by chunk, carrying all state.

    Parameters
    ----------
    model : Detector
        A fitted detector (any registered detector).
    on_delay, off_delay : int, default 0
        On/off alarm delays (:func:`faultwatch.alarms.apply_alarm_delays`),
        applied to the detector's ``alarm``.
    denoiser : CausalWaveletDenoiser, optional
        A fitted causal de-noiser applied to the rows before scoring; a copy is
        kept, with its buffer carried in the state. The offline
        :class:`~faultwatch.wavelets.WaveletDenoiser` is refused: it is not causal.
    contributions : bool, default False
        Accumulate each alarmed row's per-variable blame
        (:meth:`~faultwatch._base.Detector.blame`) over each event; each closed
        event then lists its ``top`` variables.
    top : int, default 3
        Number of top variables stored with each event.
    missing : {"error", "score"}, default "error"
        ``"score"``: rows with missing values (NaN) are scored with the variables
        present when the detector supports it (``supports_missing``, e.g. the
        Kalman detector's predict-only step) and no de-noiser is used; otherwise
        NaN is refused.
    **params
        Parameters of the detector to override for this stream (for PCA:
        ``threshold``, ``window``, ``adaptive_confidence``, ``alarm_rule``);
        None values are ignored. The monitor scores a copy with these set.

    Notes
    -----
    Chunked updates equal one batch call ``model.evaluate(X)`` (and
    ``apply_alarm_delays``, ``alarm_events``) to rounding; with a causal
    de-noiser they equal ``model.evaluate(denoiser.transform(X))``.

    Examples
    --------
    >>> import numpy as np
    >>> from faultwatch import PCAMonitor
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(400, 4))
    >>> model = PCAMonitor(n_components=2, threshold="combined", window=50).fit(X)
    >>> online = OnlineMonitor(model)
    >>> parts = [online.update(X[:1]), online.update(X[1:300]), online.update(X[300:])]
    >>> t2 = np.concatenate([p.t2 for p in parts])
    >>> bool(np.allclose(t2, model.evaluate(X).t2, rtol=1e-12, atol=0))
    True
    >>> online.n_rows
    400
    """

    def __init__(
        self,
        model: Detector,
        *,
        on_delay: int = 0,
        off_delay: int = 0,
        denoiser: Any = None,
        contributions: bool = False,
        top: int = 3,
        missing: str = "error",
        **params: Any,
    ) -> None:
        if missing not in ("error", "score"):
            raise DataError(f"missing must be 'error' or 'score'; got {missing!r}.")
        self.missing = missing
        if not isinstance(model, Detector):
            raise TypeError(
                "model must be a fitted faultwatch detector (a subclass of "
                f"faultwatch._base.Detector); got {type(model).__name__}."
            )
        model.check_fitted()
        self.params = {k: v for k, v in params.items() if v is not None}
        model = model.with_params(**self.params)
        self.model = model
        self._scorer = model.row_scorer()
        self._names = model.variables_
        self.on_delay = check_int(on_delay, "on_delay", 0)
        self.off_delay = check_int(off_delay, "off_delay", 0)
        if denoiser is not None:
            from .wavelets import CausalWaveletDenoiser

            if not isinstance(denoiser, CausalWaveletDenoiser):
                raise DataError(
                    f"{type(denoiser).__name__} is not causal (its output at t uses "
                    "later samples), so it cannot be used on a stream. Use a fitted "
                    "CausalWaveletDenoiser."
                )
            if not denoiser.is_fitted():
                raise DataError("The CausalWaveletDenoiser is not fitted; call fit(X).")
            denoiser = copy.deepcopy(denoiser).reset()
        self.denoiser = denoiser
        self.contributions = bool(contributions)
        self.top = check_int(top, "top", 1)
        self._blame_names = model.blame_names() if self.contributions else []
        self._blame_label = model.kind
        self._fingerprint = model.fingerprint()
        self.reset()

    # -- state --------------------------------------------------------------------

    def reset(self) -> OnlineMonitor:
        """Start a new stream: no rows, no history, no open event.

        Returns
        -------
        self
        """
        self._n_rows = 0
        self._state: Any = None  # the detector state
        self._fast = False  # True while the row scorer holds the state
        self._delay = (False, 0, 0)
        self._open: dict[str, Any] | None = None
        if self.denoiser is not None:
            self.denoiser.reset()
        return self

    @property
    def n_rows(self) -> int:
        """Rows scored so far."""
        return self._n_rows

    @property
    def open_event(self) -> dict[str, Any] | None:
        """The alarm event still running at the last row, or None.

        Keys: ``start`` (stream row), ``end`` (None while open; the row after the
        last alarmed one once closed), ``start_time`` / ``end_time`` (time of the
        first / last alarmed row when times were given), ``statistic`` (the alarm
        rule), ``peak`` and ``peak_row`` (largest ``Result.severity``),
        ``n_rows``, and with contributions ``blame`` (the detector kind) and
        ``blame_sum`` (closed events add ``top``: the variables with the largest
        mean blame).
        """
        return None if self._open is None else copy.deepcopy(self._open)

    def _detector_state(self) -> Any:
        """The detector state, taken back from the row scorer if it holds it."""
        if self._fast:
            self._state = self._scorer.state()
            self._fast = False
        return self._state

    def state_dict(self) -> dict[str, Any]:
        """JSON-able checkpoint of the whole stream state.

        Returns
        -------
        dict
            ``format``, ``version``, ``n_rows``, the model's kind and
            fingerprint, the configuration, the detector state, the alarm-delay
            state, the de-noiser buffer and the open event.
        """
        state = self._detector_state()
        active, run_e, run_n = self._delay
        return {
            "format": CHECKPOINT_FORMAT,
            "version": _CHECKPOINT_VERSION,
            "n_rows": self._n_rows,
            "model_kind": self.model.kind,
            "model_fingerprint": self._fingerprint,
            "config": self._config(),
            "detector_state": None if state is None else state.to_dict(),
            "delays": {"active": active, "run_exceed": run_e, "run_normal": run_n},
            "denoiser": None if self.denoiser is None else self.denoiser.state_dict(),
            "open_event": self.open_event,
        }

    checkpoint = state_dict

    def _config(self) -> dict[str, Any]:
        return {
            "params": {k: self.params[k] for k in sorted(self.params)},
            "on_delay": self.on_delay,
            "off_delay": self.off_delay,
            "denoiser": self.denoiser is not None,
            "contributions": self.contributions,
            "top": self.top,
        }

    def load_state_dict(self, state: dict[str, Any]) -> OnlineMonitor:
        """Continue a stream from :meth:`state_dict` output.

        Parameters
        ----------
        state : dict
            A checkpoint of an OnlineMonitor with the same model and settings.

        Returns
        -------
        self

        Raises
        ------
        DataError
            If the checkpoint is malformed, of another model or other settings.
        """
        if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
            raise DataError("Not an OnlineMonitor checkpoint (no matching 'format').")
        if state.get("version") != _CHECKPOINT_VERSION:
            raise DataError(
                f"Checkpoint version {state.get('version')!r}; this faultwatch reads "
                f"version {_CHECKPOINT_VERSION}."
            )
        if state.get("model_kind") != self.model.kind:
            raise DataError(
                f"The checkpoint was written for a {state.get('model_kind')} model; "
                f"this monitor runs a {self.model.kind}."
            )
        if state.get("model_fingerprint") != self._fingerprint:
            raise DataError(
                "The checkpoint was written for another model (fingerprints differ); "
                "use the model it was made with, or start a new stream."
            )
        if state.get("config") != self._config():
            raise DataError(
                f"The checkpoint was written with settings {state.get('config')}; this "
                f"monitor has {self._config()}."
            )
        try:
            n_rows = int(state["n_rows"])
            detector = state["detector_state"]
            delays = state["delays"]
            open_event = state["open_event"]
            self._delay = (
                bool(delays["active"]),
                int(delays["run_exceed"]),
                int(delays["run_normal"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"Corrupt checkpoint ({exc!r}).") from None
        state_type = type(self.model).state_type
        self._state = None if detector is None else state_type.from_dict(detector)
        self._fast = False
        if self.denoiser is not None:
            self.denoiser.load_state_dict(state["denoiser"])
        self._open = None if open_event is None else copy.deepcopy(open_event)
        self._n_rows = n_rows
        return self

    @classmethod
    def restore(
        cls, model: Detector, state: dict[str, Any], **kwargs: Any
    ) -> OnlineMonitor:
        """Build a monitor for ``model`` and load a checkpoint into it.

        Parameters
        ----------
        model : Detector
            The same fitted model the checkpoint was made with.
        state : dict
            :meth:`state_dict` output (e.g. read back with ``json.load``).
        **kwargs
            The same settings as when the checkpoint was made (its ``config``
            entry is used for any not given).

        Returns
        -------
        OnlineMonitor
        """
        config = dict(state.get("config") or {}) if isinstance(state, dict) else {}
        defaults: dict[str, Any] = dict(config.get("params") or {})
        for key in ("on_delay", "off_delay", "contributions", "top"):
            if config.get(key) is not None:
                defaults[key] = config[key]
        defaults.update(kwargs)
        return cls(model, **defaults).load_state_dict(state)

    # -- input --------------------------------------------------------------------

    @property
    def scores_missing(self) -> bool:
        """Whether rows with missing values (NaN) are scored: asked for
        (``missing="score"``), the detector supports them (``supports_missing``)
        and no de-noiser runs before it."""
        return (
            self.missing == "score"
            and self.model.supports_missing
            and self.denoiser is None
        )

    def _rows(self, rows: object) -> np.ndarray:
        if isinstance(rows, pd.Series):
            rows = rows.to_frame().T
        if isinstance(rows, pd.DataFrame):
            names = [str(c) for c in rows.columns]
            if names != self._names:
                check_columns(names, self._names, source="rows")
                rows = rows[self._names]
            array = frame_to_array(rows)
            if self.scores_missing:
                holes = np.isnan(array)
                check_array(
                    np.where(holes, 0.0, array), name="rows", feature_names=self._names
                )
                return array
            return check_array(array, name="rows", feature_names=self._names)
        try:
            array = np.asarray(rows, dtype=np.float64)
        except (TypeError, ValueError):
            return check_array(rows, name="rows", feature_names=self._names)
        if array.ndim == 1:
            array = array.reshape(1, -1)
        if array.ndim != 2 or array.shape[1] != len(self._names):
            # the full check names the problem
            check_array(
                array,
                name="rows",
                n_features=len(self._names),
                feature_names=self._names,
            )
        return array

    # -- scoring --------------------------------------------------------------------

    def update(
        self, rows: object, *, time: Sequence[Any] | None = None
    ) -> OnlineResult:
        """Score the next rows of the stream.

        Parameters
        ----------
        rows : array-like of shape (n, m) or (m,), or DataFrame
            One or more new rows; DataFrame columns are matched by name.
        time : sequence, optional
            One time stamp per row (JSON-able values), stored with the events.

        Returns
        -------
        OnlineResult

        Raises
        ------
        DataError
            NaN/inf or wrong variables; the state is then unchanged.
        """
        X = self._rows(rows)
        n = X.shape[0]
        if time is not None and len(time) != n:
            raise DataError(f"time has {len(time)} value(s) for {n} row(s).")
        holes = self.scores_missing and bool(np.isnan(X).any())
        if self.denoiser is not None:
            X = np.asarray(self.denoiser.update(X))
        if holes:  # the detector scores them with the variables present
            result = self.model.evaluate(
                X, state=self._detector_state(), missing="score"
            )
            self._state = result.state
        elif n == 1 and self._scorer is not None:
            if not np.isfinite(X).all():  # evaluate checks chunks; this path cannot
                check_array(X, name="rows", feature_names=self._names)
            if not self._fast:
                self._scorer.start(self._state)
                self._state = None
                self._fast = True
            result = self._scorer.score(X[0])
        else:
            result = self.model.evaluate(X, state=self._detector_state())
            self._state = result.state
        return self._follow(result, X, time)

    def track(
        self,
        result: Result,
        rows: np.ndarray,
        *,
        time: Sequence[Any] | None = None,
    ) -> OnlineResult:
        """Carry on the stream with rows scored elsewhere: their alarm delays
        and fault events, from an already computed result.

        :meth:`update` is the detector's ``evaluate`` (or its row scorer) and
        then this; a caller that scores the rows itself (e.g. with
        :func:`faultwatch.scoring.score_table`, gap restarts and missing values
        included) passes the result here. The de-noiser is not run (the caller
        de-noised the rows it scored).

        Parameters
        ----------
        result : Result
            The detector's result for these rows; its ``state`` becomes the
            monitor's detector state (:meth:`state_dict`). Rows it did not
            score (``Result.scored``) have no alarm.
        rows : ndarray of shape (n, m)
            The rows scored (for the events' blame of a static detector); NaN
            marks a missing value (left out of the blame).
        time : sequence, optional
            One time stamp per row, stored with the events.

        Returns
        -------
        OnlineResult
        """
        X = np.asarray(rows, dtype=np.float64)
        if time is not None and len(time) != X.shape[0]:
            raise DataError(f"time has {len(time)} value(s) for {X.shape[0]} row(s).")
        self._state = result.state
        self._fast = False
        return self._follow(result, X, time)

    def _follow(
        self, result: Result, X: np.ndarray, time: Sequence[Any] | None
    ) -> OnlineResult:
        """Alarm delays, row count and events after scoring ``X``."""
        n = X.shape[0]
        first = self._n_rows
        alarm = result.alarm
        if self.on_delay or self.off_delay:
            active, run_e, run_n = self._delay
            alarm, active, run_e, run_n = delays_kernel(
                alarm, self.on_delay, self.off_delay, active, run_e, run_n
            )
            self._delay = (active, run_e, run_n)
        self._n_rows = first + n
        closed: tuple[dict[str, Any], ...] = ()
        if n and (self._open is not None or alarm.any()):
            closed = self._track(alarm, result, X, first, time)
        return OnlineResult(result, alarm, first, closed)

    # -- events -----------------------------------------------------------------------

    def _blame_sum(
        self, result: Result, X: np.ndarray, start: int, stop: int
    ) -> np.ndarray:
        """Summed |blame| of rows ``start:stop`` of this chunk, per variable."""
        if result.blame is not None:
            values = result.blame.to_numpy()[start:stop]
            return np.nansum(np.abs(values), axis=0)  # rows not scored: NaN
        # a static detector computes blame from the rows alone (complete ones)
        rows = X[start:stop]
        complete = ~np.isnan(rows).any(axis=1)
        if not complete.all():
            rows = rows[complete]
            if not rows.shape[0]:
                return np.zeros(len(self._blame_names))
        values = self.model.blame(rows).to_numpy()
        return np.abs(values).sum(axis=0)

    def _close(self, event: dict[str, Any]) -> dict[str, Any]:
        names = self._blame_names
        if event.get("blame_sum") is not None and names:
            mean = np.asarray(event["blame_sum"]) / max(event["n_rows"], 1)
            order = np.argsort(-mean, kind="stable")[: self.top]
            event["top"] = [[names[i], float(mean[i])] for i in order]
        return event

    def _track(
        self,
        alarm: np.ndarray,
        result: Result,
        X: np.ndarray,
        first: int,
        time: Sequence[Any] | None,
    ) -> tuple[dict[str, Any], ...]:
        closed: list[dict[str, Any]] = []
        starts, ends = alarm_runs(alarm)
        peaks, rows = (
            alarm_run_peaks(result.severity, starts, ends)
            if starts.size
            else (np.empty(0), np.empty(0, dtype=np.int64))
        )
        if self._open is not None and (starts.size == 0 or starts[0] > 0):
            self._open["end"] = first
            closed.append(self._close(self._open))
            self._open = None
        runs = list(
            zip(
                starts.tolist(),
                ends.tolist(),
                peaks.tolist(),
                rows.tolist(),
                strict=True,
            )
        )
        statistic = str(result.rule)
        if self._open is not None and runs:  # the first run continues an open event
            self._extend(runs.pop(0), alarm.size, result, X, first, time, closed)
        if not self.contributions and len(runs) > 1:
            # every run but the last ends inside the chunk: a whole event, built
            # at once (a chunk with many short alarm runs spends its time here);
            # a NaN peak is not recorded, as in _extend (NaN > -inf is False)
            closed.extend(
                {
                    "start": first + s,
                    "end": first + e,
                    "start_time": None if time is None else _plain(time[s]),
                    "end_time": None if time is None else _plain(time[e - 1]),
                    "statistic": statistic,
                    "peak": peak if peak > -math.inf else -math.inf,
                    "peak_row": first + row if peak > -math.inf else None,
                    "n_rows": e - s,
                    "blame": None,
                    "blame_sum": None,
                }
                for s, e, peak, row in runs[:-1]
            )
            runs = runs[-1:]
        for run in runs:
            self._extend(run, alarm.size, result, X, first, time, closed)
        return tuple(closed)

    def _extend(
        self,
        run: tuple[int, int, float, int],
        n: int,
        result: Result,
        X: np.ndarray,
        first: int,
        time: Sequence[Any] | None,
        closed: list[dict[str, Any]],
    ) -> None:
        """Add the alarm run ``s:e`` of this chunk to the open event (opening one
        if none is open); close the event into ``closed`` if the run ends before
        the chunk does."""
        s, e, peak, row = run
        if self._open is None:
            self._open = {
                "start": first + s,
                "end": None,
                "start_time": None if time is None else _plain(time[s]),
                "end_time": None,
                "statistic": str(result.rule),
                "peak": -math.inf,
                "peak_row": None,
                "n_rows": 0,
                "blame": self._blame_label if self.contributions else None,
                "blame_sum": [0.0] * len(self._blame_names)
                if self.contributions
                else None,
            }
        event = self._open
        if peak > event["peak"]:
            event["peak"] = peak
            event["peak_row"] = first + row
        event["n_rows"] += e - s
        if time is not None:
            event["end_time"] = _plain(time[e - 1])
        if self.contributions:
            part = self._blame_sum(result, X, s, e)
            event["blame_sum"] = (np.asarray(event["blame_sum"]) + part).tolist()
        if e < n:
            event["end"] = first + e
            closed.append(self._close(event))
            self._open = None


def _plain(value: Any) -> Any:
    """A JSON-able scalar (NumPy scalars become Python ones)."""
    if isinstance(value, np.generic):
        return value.item()
    return value
