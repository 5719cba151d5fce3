"""Monitoring charts, contribution bars, scree plots and signal plots.

Every function returns a :class:`matplotlib.figure.Figure`. Figures are built
with the object-oriented API (``matplotlib.figure.Figure``), not through
``pyplot``: nothing is shown, no GUI backend is needed, and nothing is kept in
pyplot's figure registry. Save with ``fig.savefig("chart.png")``, embed with
:meth:`faultwatch.report.HtmlReport.add_figure`, or let Jupyter display the
returned figure.

The monitoring charts follow the thesis' chapter-5 layout (Figure 5.19): the
statistic with its threshold, and the 0/1 alarm signal it produces.

May import: NumPy, pandas, matplotlib, :mod:`faultwatch._validation`,
:mod:`faultwatch.alarms`, :mod:`faultwatch.contributions`,
:mod:`faultwatch.exceptions`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.dates import AutoDateLocator, ConciseDateFormatter
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from ._validation import check_statistic
from .alarms import alarm_runs
from .contributions import rank_contributions
from .exceptions import DataError

__all__ = [
    "alarm_spans",
    "contribution_bars",
    "monitoring_chart",
    "monitoring_grid",
    "scree_plot",
    "signals_plot",
]

_STATISTIC_COLOR = "#1f5fa8"
_THRESHOLD_COLOR = "#d62728"
_ALARM_COLOR = "#d62728"
_FAULT_COLOR = "#f2b134"
_MUTED_COLOR = "#b8c4d6"
_PANEL_LETTERS = "abcdefghijklmnopqrstuvwxyz"


# --------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------
def _check_time(time: ArrayLike | pd.Index | None, n: int) -> Any:
    """Return ``time`` as something matplotlib can plot, of length ``n``."""
    if time is None:
        return np.arange(n, dtype=np.float64)
    if isinstance(time, (pd.Series, pd.Index)) and pd.api.types.is_datetime64_any_dtype(
        time.dtype
    ):
        values: Any = pd.DatetimeIndex(time)
        if values.hasnans:
            raise DataError("time contains NaT; give every sample a timestamp.")
    else:
        array = np.asarray(time)
        if array.dtype.kind == "M":
            if np.isnat(array).any():
                raise DataError("time contains NaT; give every sample a timestamp.")
            values = array
        else:
            try:
                values = check_statistic(array, name="time")
            except DataError:
                raise
            except (TypeError, ValueError) as exc:
                raise DataError(
                    "time must be numbers or datetimes (or None for sample "
                    f"numbers); could not use it ({exc})."
                ) from None
    if np.ndim(values) != 1 or len(values) != n:
        raise DataError(
            f"time has {len(values)} entries but the data have {n} samples; "
            "give one time per sample, or time=None for sample numbers."
        )
    return values


def _check_series(values: ArrayLike, n: int | None, name: str) -> np.ndarray:
    try:
        array = check_statistic(values, name=name)
    except DataError:
        raise
    except (TypeError, ValueError) as exc:
        raise DataError(
            f"{name} must be numeric; could not convert it ({exc})."
        ) from None
    if n is not None and array.shape[0] != n:
        raise DataError(
            f"{name} has {array.shape[0]} samples but the statistic has {n}; "
            "they must be aligned sample by sample."
        )
    return array


def _check_threshold(
    threshold: ArrayLike | None, n: int, name: str
) -> np.ndarray | None:
    if threshold is None:
        return None
    if np.ndim(threshold) == 0:
        value = float(threshold)  # type: ignore[arg-type]
        if not np.isfinite(value):
            raise DataError(f"{name} must be finite; got {value}.")
        return np.full(n, value)
    return _check_series(threshold, n, name)


def _check_alarm(
    alarm: ArrayLike | None,
    statistic: np.ndarray,
    threshold: np.ndarray | None,
    name: str,
) -> np.ndarray:
    if alarm is None:
        if threshold is None:
            raise DataError(
                f"{name}: give alarm=..., or a threshold to derive it from "
                "(alarm = statistic > threshold)."
            )
        return (statistic > threshold).astype(np.float64)
    array = _check_series(np.asarray(alarm, dtype=np.float64), statistic.shape[0], name)
    if not np.isin(array, (0.0, 1.0)).all():
        raise DataError(
            f"{name} must hold only 0/1 (or False/True); found "
            f"{np.setdiff1d(array, (0.0, 1.0))[:5]}. Pass statistic > threshold."
        )
    return array


def _check_intervals(fault_intervals: object) -> list[tuple[Any, Any]]:
    if fault_intervals is None:
        return []
    try:
        pairs = [tuple(pair) for pair in fault_intervals]  # type: ignore[attr-defined]
    except TypeError:
        raise DataError(
            "fault_intervals must be a sequence of (start, end) pairs, e.g. "
            "[(3.0, 4.6)]."
        ) from None
    for pair in pairs:
        if len(pair) != 2:
            raise DataError(
                f"each fault interval must be a (start, end) pair; got {pair!r}."
            )
        start, end = pair
        try:
            ordered = bool(start <= end)
        except TypeError:
            raise DataError(
                f"fault interval {pair!r} mixes types that cannot be compared; "
                "use the same kind of value as time."
            ) from None
        if not ordered:
            raise DataError(
                f"fault interval {pair!r} ends before it starts; give (start, end)."
            )
    return pairs


def _check_log(log_scale: bool, *arrays: np.ndarray | None) -> None:
    if not log_scale:
        return
    for array in arrays:
        if array is not None and (array <= 0).any():
            raise DataError(
                "log_scale=True needs strictly positive values, but the statistic "
                "or threshold has a value <= 0. Use log_scale=False."
            )


# --------------------------------------------------------------------------
# drawing helpers
# --------------------------------------------------------------------------
def alarm_spans(time: Any, alarm: ArrayLike) -> list[tuple[Any, Any]]:
    """Return the (start, end) times of each run of consecutive alarms.

    The runs are :func:`faultwatch.alarms.alarm_runs` of ``alarm > 0``; this
    gives their times, for shading a chart.

    A run starting at sample ``i`` and ending at sample ``j`` (inclusive)
    spans ``time[i]`` to ``time[j + 1]``, the alarm being held until the
    next sample (a step signal); the last run ends at ``time[-1]``.

    Parameters
    ----------
    time : array-like of shape (n_samples,)
        Sample times.
    alarm : array-like of shape (n_samples,)
        0/1 alarm signal.

    Returns
    -------
    list of (start, end)

    Examples
    --------
    >>> alarm_spans([0, 1, 2, 3, 4], [0, 1, 1, 0, 1])
    [(1, 3), (4, 4)]
    """
    flags = np.asarray(alarm) > 0
    starts, stops = alarm_runs(flags)  # stops: one past the last alarmed sample
    last = len(flags) - 1
    return [
        (time[start], time[min(stop, last)])
        for start, stop in zip(starts, stops, strict=True)
    ]


def _shade_faults(ax: Axes, intervals: list[tuple[Any, Any]], *, label: bool) -> None:
    for k, (start, end) in enumerate(intervals):
        ax.axvspan(
            start,
            end,
            color=_FAULT_COLOR,
            alpha=0.25,
            linewidth=0,
            zorder=0,
            label="fault" if (label and k == 0) else None,
        )


def _draw_statistic(
    ax: Axes,
    time: Any,
    statistic: np.ndarray,
    threshold: np.ndarray | None,
    *,
    statistic_name: str,
    threshold_name: str,
    log_scale: bool,
) -> None:
    ax.plot(
        time, statistic, color=_STATISTIC_COLOR, linewidth=0.9, label=statistic_name
    )
    if threshold is not None:
        ax.plot(
            time,
            threshold,
            color=_THRESHOLD_COLOR,
            linewidth=1.2,
            linestyle="--",
            label=threshold_name,
        )
    if log_scale:
        ax.set_yscale("log")
    ax.set_ylabel(statistic_name)
    _light_grid(ax)


def _light_grid(ax: Axes, axis: str = "both") -> None:
    """The light grid of every chart, drawn below the data."""
    ax.grid(True, axis=axis, color="0.9", linewidth=0.6)
    ax.set_axisbelow(True)


def _draw_alarm(ax: Axes, time: Any, alarm: np.ndarray) -> None:
    ax.fill_between(
        time, 0, alarm, step="post", color=_ALARM_COLOR, alpha=0.35, linewidth=0
    )
    ax.step(time, alarm, where="post", color=_ALARM_COLOR, linewidth=1.0)
    ax.set_ylim(-0.15, 1.15)
    ax.set_yticks([0, 1])
    ax.set_ylabel("alarm")
    _light_grid(ax, "x")


def _legend(ax: Axes) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", fontsize="small", frameon=False, ncols=3)


def _figure_of(ax: Axes) -> Figure:
    fig = ax.get_figure(root=True)
    if not isinstance(fig, Figure):
        raise DataError(
            "ax does not belong to a figure; create it with fig.subplots()."
        )
    return fig


def _single_axes(ax: Axes | None, figsize: tuple[float, float]) -> tuple[Figure, Axes]:
    """``ax`` and its figure, or a new figure of ``figsize`` with one Axes."""
    if ax is not None:
        return _figure_of(ax), ax
    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.subplots()


def _time_label(given: object) -> str:
    return "sample" if given is None else "time"


def _format_time_axis(ax: Axes, times: Any, given: object) -> None:
    """Label the x-axis; compact date ticks when ``times`` are datetimes."""
    ax.set_xlabel(_time_label(given))
    if isinstance(times, pd.DatetimeIndex) or np.asarray(times).dtype.kind == "M":
        locator = AutoDateLocator(minticks=3)
        ax.xaxis.set_major_locator(locator)
        ax.xaxis.set_major_formatter(ConciseDateFormatter(locator))


# --------------------------------------------------------------------------
# public plots
# --------------------------------------------------------------------------
def monitoring_chart(
    time: ArrayLike | pd.Index | None,
    statistic: ArrayLike,
    threshold: ArrayLike | None = None,
    alarm: ArrayLike | None = None,
    *,
    title: str | None = None,
    statistic_name: str = "T²",
    threshold_name: str = "threshold",
    fault_intervals: Sequence[tuple[Any, Any]] | None = None,
    log_scale: bool = False,
    ax: Axes | Sequence[Axes] | None = None,
) -> Figure:
    """Plot a monitoring statistic with its threshold and alarm signal.

    Parameters
    ----------
    time : array-like of shape (n_samples,) or None
        Sample times (numbers or datetimes); ``None`` plots against the
        sample number.
    statistic : array-like of shape (n_samples,)
        The monitoring statistic (T², Q, ...), finite.
    threshold : float or array-like of shape (n_samples,), optional
        Fixed or time-varying threshold (e.g. eq. 3.11, 3.13, 3.22, 3.24).
    alarm : array-like of shape (n_samples,), optional
        The 0/1 alarm signal. If omitted it is ``statistic > threshold``.
    title : str, optional
        Axes title.
    statistic_name : str
        Label of the statistic (y-axis and legend).
    threshold_name : str
        Legend label of the threshold.
    fault_intervals : sequence of (start, end), optional
        Times of known faults, shaded.
    log_scale : bool
        Logarithmic y-axis for the statistic (all values must be > 0).
    ax : Axes or pair of Axes, optional
        Where to draw. A pair ``(statistic_ax, alarm_ax)`` gets the statistic
        and the alarm signal; a single Axes gets the statistic, with alarm
        periods marked as a red strip along its bottom edge. If omitted, a new
        figure with the alarm signal as a band below the statistic is made.

    Returns
    -------
    Figure
        The figure drawn on.

    Raises
    ------
    DataError
        On misaligned lengths, non-finite values, a non-0/1 alarm, malformed
        fault intervals, or ``log_scale`` with values <= 0.
    """
    stat = _check_series(statistic, None, "statistic")
    n = stat.shape[0]
    times = _check_time(time, n)
    limit = _check_threshold(threshold, n, "threshold")
    alarms = _check_alarm(alarm, stat, limit, "alarm")
    intervals = _check_intervals(fault_intervals)
    _check_log(log_scale, stat, limit)

    if ax is None:
        fig = Figure(figsize=(8.0, 4.0), layout="constrained")
        stat_ax, alarm_ax = fig.subplots(
            2, 1, sharex=True, gridspec_kw={"height_ratios": [4, 1]}
        )
    elif isinstance(ax, Axes):
        fig, stat_ax, alarm_ax = _figure_of(ax), ax, None
    else:
        axes = list(ax)
        if len(axes) != 2 or not all(isinstance(a, Axes) for a in axes):
            raise DataError(
                "ax must be one Axes or a pair (statistic_ax, alarm_ax); got "
                f"{len(axes)} object(s)."
            )
        stat_ax, alarm_ax = axes
        fig = _figure_of(stat_ax)

    _shade_faults(stat_ax, intervals, label=True)
    _draw_statistic(
        stat_ax,
        times,
        stat,
        limit,
        statistic_name=statistic_name,
        threshold_name=threshold_name,
        log_scale=log_scale,
    )
    if alarm_ax is None:
        for k, (start, end) in enumerate(alarm_spans(times, alarms)):
            stat_ax.axvspan(
                start,
                end,
                ymin=0.0,
                ymax=0.04,
                color=_ALARM_COLOR,
                linewidth=0,
                label="alarm" if k == 0 else None,
            )
        _format_time_axis(stat_ax, times, time)
    else:
        _shade_faults(alarm_ax, intervals, label=False)
        _draw_alarm(alarm_ax, times, alarms)
        _format_time_axis(alarm_ax, times, time)
    _legend(stat_ax)
    if title is not None:
        stat_ax.set_title(title)
    return fig


def _panel_field(panel: object, key: str, index: int, *, required: bool) -> Any:
    if isinstance(panel, Mapping):
        if key in panel:
            return panel[key]
    elif hasattr(panel, key):
        return getattr(panel, key)
    if required:
        raise DataError(
            f"panel {index} has no '{key}'; each panel needs name, statistic and "
            "threshold (alarm optional), as a dict or an object with attributes."
        )
    return None


def monitoring_grid(
    time: ArrayLike | pd.Index | None,
    panels: Sequence[Mapping[str, Any] | object],
    *,
    fault_intervals: Sequence[tuple[Any, Any]] | None = None,
    title: str | None = None,
    log_scale: bool = False,
) -> Figure:
    """Compare several monitoring methods, one per row (thesis Figure 5.19).

    Each row shows the statistic with its threshold on the left and the alarm
    signal it produces on the right; rows are lettered (a), (b), ... as in the
    thesis' chapter 5.

    Parameters
    ----------
    time : array-like of shape (n_samples,) or None
        Sample times shared by all panels; ``None`` for sample numbers.
    panels : sequence of dict or object
        One per method, with ``name`` (row label, e.g. ``"T² (T_vsa)"``),
        ``statistic`` (n_samples,), ``threshold`` (float or (n_samples,),
        may be None when ``alarm`` is given) and optionally ``alarm``
        (0/1, default ``statistic > threshold``) and ``statistic_name``
        (y label, default ``name``). Dict keys or attributes both work, so
        a result dataclass can be passed directly.
    fault_intervals : sequence of (start, end), optional
        Times of known faults, shaded in every panel.
    title : str, optional
        Figure title.
    log_scale : bool
        Logarithmic y-axes for the statistics.

    Returns
    -------
    Figure

    Raises
    ------
    DataError
        If ``panels`` is empty, a panel lacks a field, or any series is
        invalid (see :func:`monitoring_chart`).
    """
    panel_list = list(panels)
    if not panel_list:
        raise DataError("panels is empty; give at least one method to plot.")
    intervals = _check_intervals(fault_intervals)
    rows = []
    n: int | None = None
    for k, panel in enumerate(panel_list):
        name = str(_panel_field(panel, "name", k, required=True))
        stat = _check_series(
            _panel_field(panel, "statistic", k, required=True),
            None,
            f"statistic of panel '{name}'",
        )
        if n is None:
            n = stat.shape[0]
        elif stat.shape[0] != n:
            raise DataError(
                f"panel '{name}' has {stat.shape[0]} samples but the first panel "
                f"has {n}; all panels must share the same time axis."
            )
        limit = _check_threshold(
            _panel_field(panel, "threshold", k, required=True),
            n,
            f"threshold of panel '{name}'",
        )
        alarms = _check_alarm(
            _panel_field(panel, "alarm", k, required=False),
            stat,
            limit,
            f"alarm of panel '{name}'",
        )
        _check_log(log_scale, stat, limit)
        label = _panel_field(panel, "statistic_name", k, required=False) or name
        rows.append((name, str(label), stat, limit, alarms))
    assert n is not None
    times = _check_time(time, n)

    fig = Figure(figsize=(10.0, 1.9 * len(rows) + 0.6), layout="constrained")
    axes = fig.subplots(
        len(rows),
        2,
        sharex=True,
        squeeze=False,
        gridspec_kw={"width_ratios": [1.4, 1.0]},
    )
    for k, (name, label, stat, limit, alarms) in enumerate(rows):
        stat_ax, alarm_ax = axes[k]
        letter = f"({_PANEL_LETTERS[k]}) " if k < len(_PANEL_LETTERS) else ""
        _shade_faults(stat_ax, intervals, label=k == 0)
        _shade_faults(alarm_ax, intervals, label=False)
        _draw_statistic(
            stat_ax,
            times,
            stat,
            limit,
            statistic_name=label,
            threshold_name="threshold",
            log_scale=log_scale,
        )
        _draw_alarm(alarm_ax, times, alarms)
        stat_ax.set_title(f"{letter}{name}", loc="left", fontsize="medium")
        alarm_ax.set_title(f"{letter}alarm signal", loc="left", fontsize="medium")
        if k == 0:
            stat_ax.legend(
                loc="lower right",
                bbox_to_anchor=(1.0, 1.0),
                fontsize="small",
                frameon=False,
                ncols=3,
                borderaxespad=0.1,
            )
    for ax in axes[-1]:
        _format_time_axis(ax, times, time)
    if title is not None:
        fig.suptitle(title)
    return fig


def contribution_bars(
    values: ArrayLike | pd.Series,
    names: Sequence[str] | None = None,
    *,
    title: str | None = None,
    top: int | None = None,
    limit: ArrayLike | None = None,
    ylabel: str = "contribution",
    ax: Axes | None = None,
) -> Figure:
    """Bar chart of per-variable contributions (thesis section 3.2.5).

    Parameters
    ----------
    values : array-like or Series of shape (n_variables,)
        One contribution per variable (summarise a window first with
        :func:`faultwatch.contributions.mean_contributions`).
    names : sequence of str, optional
        Variable names; default the Series index, else ``x1, x2, ...``.
    title : str, optional
        Axes title.
    top : int, optional
        Show only the ``top`` largest contributions, sorted. Without it the
        bars keep the variables' order.
    limit : float or array-like of shape (n_variables,), optional
        Control limit, one for all variables (e.g. the square root of the T²
        limit for the thesis' form) or one per variable (e.g. the same
        contribution under normal operation). Bars above it are drawn red.
    ylabel : str
        y-axis label.
    ax : Axes, optional
        Where to draw; a new figure if omitted.

    Returns
    -------
    Figure

    Raises
    ------
    DataError
        For invalid values or names (see
        :func:`faultwatch.contributions.rank_contributions`) or a limit of the
        wrong length.
    """
    # rank_contributions validates values, names and top, and sorts stably.
    table = rank_contributions(values, names, top=top)
    array = np.asarray(values, dtype=np.float64)
    m = array.shape[0]
    if m == 0:
        raise DataError("values is empty; give one contribution per variable.")
    scalar_limit = limit is not None and np.ndim(limit) == 0
    if limit is None:
        limits = None
    elif scalar_limit:
        limits = np.full(m, float(limit))  # type: ignore[arg-type]
        if not np.isfinite(limits).all():
            raise DataError(f"limit must be finite; got {limit}.")
    else:
        limits = _check_series(limit, m, "limit")
    if top is None:
        # Back to the variables' own order.
        order = np.argsort(-array, kind="stable")
        labels = table["variable"].to_numpy()[np.argsort(order)].tolist()
        shown_positions = np.arange(m)
    else:
        labels = table["variable"].tolist()
        shown_positions = np.argsort(-array, kind="stable")[:top]
    heights = array[shown_positions]
    shown_limits = None if limits is None else limits[shown_positions]

    fig, ax = _single_axes(ax, (min(max(4.0, 0.45 * len(labels) + 1.5), 16.0), 3.6))
    x = np.arange(len(labels))
    over = (
        np.zeros(len(labels), dtype=bool)
        if shown_limits is None
        else heights > shown_limits
    )
    colors = np.where(over, _ALARM_COLOR, _STATISTIC_COLOR).tolist()
    ax.bar(x, heights, color=colors, width=0.7)
    if shown_limits is not None:
        if scalar_limit:
            ax.axhline(
                float(shown_limits[0]),
                color="0.2",
                linestyle="--",
                linewidth=1.0,
                label="limit",
            )
        else:
            ax.hlines(
                shown_limits,
                x - 0.4,
                x + 0.4,
                color="0.2",
                linestyle="--",
                linewidth=1.0,
                label="limit",
            )
        ax.legend(loc="upper right", fontsize="small", frameon=False)
    ax.axhline(0.0, color="0.3", linewidth=0.6)
    long_names = max((len(s) for s in labels), default=0) > 4 or len(labels) > 12
    ax.set_xticks(
        x,
        labels,
        rotation=45 if long_names else 0,
        ha="right" if long_names else "center",
    )
    ax.set_xlim(-0.6, len(labels) - 0.4)
    ax.set_ylabel(ylabel)
    _light_grid(ax, "y")
    if title is not None:
        ax.set_title(title)
    return fig


def scree_plot(
    eigenvalues: ArrayLike,
    *,
    n_components: int | None = None,
    cpv_target: float | None = None,
    log_scale: bool = False,
    ax: Axes | None = None,
) -> Figure:
    r"""Scree plot: eigenvalue bars and the cumulative percent variance line.

    The bars are the eigenvalues :math:`\lambda_a` against the component
    index (thesis section 3.2.6.4); the line, on the right axis, is
    :math:`CPV(a) = 100 \sum_{i \le a} \lambda_i / \sum_i \lambda_i`
    (eq. 3.8, the trace of the correlation matrix being the sum of all its
    eigenvalues). The retained components are drawn in a darker colour, with
    a dotted line after the last one.

    Parameters
    ----------
    eigenvalues : array-like of shape (n_variables,)
        *All* eigenvalues of the correlation matrix, in decreasing order.
        Round-off negatives down to ``-1e-10`` times the largest are set to 0.
    n_components : int, optional
        The chosen number of components ``a`` to mark.
    cpv_target : float, optional
        CPV target in percent (e.g. ``90``), drawn as a horizontal line. If
        ``n_components`` is omitted, the smallest ``a`` reaching the target
        is marked.
    log_scale : bool
        Logarithmic eigenvalue axis (the thesis' log-eigenvalue variant);
        zero eigenvalues are then left out of the bars.
    ax : Axes, optional
        Where to draw; a new figure if omitted.

    Returns
    -------
    Figure

    Raises
    ------
    DataError
        If the eigenvalues are not 1-D, finite, non-negative and decreasing,
        sum to zero, or ``n_components``/``cpv_target`` are out of range
        (``cpv_target`` must be a percentage in (1, 100]).
    """
    values = _check_series(eigenvalues, None, "eigenvalues")
    m = values.shape[0]
    if m == 0:
        raise DataError("eigenvalues is empty; pass all eigenvalues of the model.")
    largest = values.max()
    if (values < -1e-10 * max(largest, 0.0)).any() or largest <= 0:
        raise DataError(
            "eigenvalues must be non-negative with a positive sum (a correlation "
            f"matrix is positive semi-definite); got min {values.min():.3g}."
        )
    values = np.clip(values, 0.0, None)
    if (np.diff(values) > 1e-12 * largest).any():
        raise DataError(
            "eigenvalues must be sorted in decreasing order; pass "
            "np.sort(eigenvalues)[::-1]."
        )
    cpv = 100.0 * np.cumsum(values) / values.sum()
    if cpv_target is not None and not 1.0 < float(cpv_target) <= 100.0:
        raise DataError(
            f"cpv_target is a percentage in (1, 100], e.g. 90 for 90 %; got "
            f"{cpv_target}."
        )
    if n_components is None and cpv_target is not None:
        n_components = int(np.argmax(cpv >= float(cpv_target) - 1e-9)) + 1
    if n_components is not None and (
        isinstance(n_components, bool)
        or not isinstance(n_components, (int, np.integer))
        or not 1 <= n_components <= m
    ):
        raise DataError(
            f"n_components must be an integer in [1, {m}]; got {n_components!r}."
        )

    fig, ax = _single_axes(ax, (min(max(5.0, 0.4 * m + 2.0), 14.0), 3.6))
    index = np.arange(1, m + 1)
    retained = index <= (n_components if n_components is not None else m)
    colors = np.where(retained, _STATISTIC_COLOR, _MUTED_COLOR).tolist()
    shown = values > 0 if log_scale else np.ones(m, dtype=bool)
    ax.bar(
        index[shown],
        values[shown],
        color=np.array(colors)[shown].tolist(),
        width=0.7,
        label="eigenvalue",
    )
    if log_scale:
        ax.set_yscale("log")
    ax.set_xlabel("component")
    ax.set_ylabel("eigenvalue λ")
    ax.set_xticks(index if m <= 25 else index[:: int(np.ceil(m / 25))])
    ax.set_xlim(0.4, m + 0.6)
    _light_grid(ax, "y")

    cpv_ax = ax.twinx()
    cpv_ax.plot(
        index, cpv, color="0.15", marker="o", markersize=3.5, linewidth=1.2, label="CPV"
    )
    cpv_ax.set_ylim(0.0, 105.0)
    cpv_ax.set_ylabel("cumulative variance (%)")
    if cpv_target is not None:
        cpv_ax.axhline(
            float(cpv_target),
            color=_THRESHOLD_COLOR,
            linestyle="--",
            linewidth=1.0,
            label=f"target {float(cpv_target):g} %",
        )
    if n_components is not None:
        cpv_ax.axvline(n_components + 0.5, color="0.3", linestyle=":", linewidth=1.2)
        cpv_ax.annotate(
            f"a = {n_components}\nCPV = {cpv[n_components - 1]:.1f} %",
            xy=(n_components + 0.5, 50.0),
            xytext=(6, 0),
            textcoords="offset points",
            fontsize="small",
            va="center",
        )
    handles = ax.get_legend_handles_labels()[0] + cpv_ax.get_legend_handles_labels()[0]
    labels = ax.get_legend_handles_labels()[1] + cpv_ax.get_legend_handles_labels()[1]
    cpv_ax.legend(handles, labels, loc="center right", fontsize="small", frameon=False)
    return fig


def signals_plot(
    time: ArrayLike | pd.Index | None,
    signals: Mapping[str, ArrayLike] | pd.DataFrame,
    *,
    fault_intervals: Sequence[tuple[Any, Any]] | None = None,
    title: str | None = None,
) -> Figure:
    """Plot measured signals stacked vertically on a shared time axis.

    Parameters
    ----------
    time : array-like of shape (n_samples,) or None
        Sample times; ``None`` for sample numbers.
    signals : dict of str to array-like of shape (n_samples,), or DataFrame
        The signals, one row each, labelled by their keys (or columns).
    fault_intervals : sequence of (start, end), optional
        Times of known faults, shaded in every row.
    title : str, optional
        Figure title.

    Returns
    -------
    Figure

    Raises
    ------
    DataError
        If ``signals`` is empty, the signals differ in length, or a value is
        not finite.
    """
    if isinstance(signals, pd.DataFrame):
        items = [(str(c), signals[c].to_numpy()) for c in signals.columns]
    elif isinstance(signals, Mapping):
        items = [(str(k), v) for k, v in signals.items()]
    else:
        raise DataError(
            "signals must be a dict {name: values} or a DataFrame; got "
            f"{type(signals).__name__}."
        )
    if not items:
        raise DataError("signals is empty; give at least one signal to plot.")
    first = _check_series(items[0][1], None, f"signal '{items[0][0]}'")
    n = first.shape[0]
    series = [(name, _check_series(v, n, f"signal '{name}'")) for name, v in items]
    times = _check_time(time, n)
    intervals = _check_intervals(fault_intervals)

    fig = Figure(figsize=(8.0, 1.6 * len(series) + 0.7), layout="constrained")
    axes = fig.subplots(len(series), 1, sharex=True, squeeze=False)[:, 0]
    for k, (ax, (name, values)) in enumerate(zip(axes, series, strict=True)):
        _shade_faults(ax, intervals, label=k == 0)
        ax.plot(times, values, color=_STATISTIC_COLOR, linewidth=0.9)
        ax.set_ylabel(name)
        _light_grid(ax)
    if intervals:
        axes[0].legend(loc="upper right", fontsize="small", frameon=False)
    _format_time_axis(axes[-1], times, time)
    if title is not None:
        fig.suptitle(title)
    return fig
