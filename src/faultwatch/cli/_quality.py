"""The data-quality summary of ``fit`` and ``monitor`` and ``monitor --report``.

Holds :func:`table_summary` (a :class:`faultwatch.quality.QualitySummary` of a
read table), :func:`print_summary` (its compact lines on stderr, the same
format for both commands), :func:`write_monitor_report` (the HTML report of
``faultwatch monitor --report``: the monitoring chart, the alarm events with
the variables to blame, the data-quality summary and events) and
:func:`write_fit_report` (``faultwatch fit --report``: the model and the
training data's summary).

May import: the standard library and :mod:`faultwatch.exceptions` at module
level; numpy, pandas, matplotlib and the library (``quality``, ``alarms``,
``plotting``, ``report``) only inside the functions, so that building the
parser stays cheap.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

__all__ = [
    "print_summary",
    "table_summary",
    "write_fit_report",
    "write_monitor_report",
]


def table_summary(
    table: Any,
    data: Any = None,
    *,
    reference: Any = None,
    check: Any = None,
) -> Any:
    """The data-quality summary of a :class:`faultwatch.io.Table`.

    Parameters
    ----------
    table : Table
        As read (its ``report`` gives the rows read, the missing values and
        status words per tag, the duplicated times and the gaps).
    data : DataFrame, optional
        The tags to summarise (default ``table.data``), e.g. the model's
        variables.
    reference : QualityReference, optional
        The model's data-quality reference (``monitor``); None for training
        data.
    check : QualityCheck, optional
        Flags already computed on ``data``.

    Returns
    -------
    QualitySummary
    """
    from ..io import time_stamps
    from ..quality import quality_summary

    data = table.data if data is None else data
    names = [str(c) for c in data.columns]
    status = None
    if table.status is not None:
        columns = list(table.data.columns)
        status = table.status[:, [columns.index(c) for c in names]]
    report = table.report
    stamps = None if table.time is None else time_stamps(table.time)
    if report is None:
        return quality_summary(
            data,
            reference=reference,
            check=check,
            status=status,
            stamps=stamps,
            dropped_rows=table.dropped_rows,
            source=Path(table.source).name,
        )
    return quality_summary(
        data,
        reference=reference,
        check=check,
        status=status,
        status_words={k: v for k, v in report.status_words.items() if k in names},
        missing={k: v for k, v in report.missing.items() if k in names},
        max_gap=report.max_gap,
        duplicated=report.duplicated,
        gaps=report.gaps,
        rows=report.rows,
        dropped_rows=table.dropped_rows,
        source=Path(table.source).name,
    )


def print_summary(summary: Any, limit: int = 10) -> None:
    """Print a summary's lines on stderr, each prefixed ``data quality:``;
    nothing when nothing was found (stderr stays quiet for clean data).

    Parameters
    ----------
    summary : QualitySummary
    limit : int
        At most this many tag lines.
    """
    if not summary.has_findings:
        return
    for line in summary.lines(limit=limit):
        print(f"data quality: {line}", file=sys.stderr)


def _filled(values: Any) -> Any:
    """A series with NaN (rows not scored) filled for drawing: limits carried
    to the nearest scored row, statistics drawn at 0."""
    import numpy as np
    import pandas as pd

    return np.nan_to_num(
        pd.Series(np.asarray(values, dtype=np.float64)).ffill().bfill().to_numpy(),
        nan=0.0,
        posinf=0.0,
        neginf=0.0,
    )


def monitoring_figure(result: Any, time: Any, title: str) -> Any:
    """The monitoring chart of a result (statistics, limits, alarms), or None
    when no row was scored. Rows not scored are drawn at 0."""
    import numpy as np
    import pandas as pd

    from ..plotting import monitoring_grid

    if not result.statistics:
        return None
    n = len(result)
    axis: Any = None
    if time is not None:
        if pd.api.types.is_datetime64_any_dtype(time.dtype) and not time.isna().any():
            axis = time.reset_index(drop=True)
        elif np.issubdtype(np.asarray(time).dtype, np.number):
            values = np.asarray(time, dtype=np.float64)
            axis = values if np.isfinite(values).all() else None
    panels = [
        {
            "name": name,
            "statistic": np.nan_to_num(
                np.asarray(values, dtype=np.float64), nan=0.0, posinf=0.0
            ),
            "threshold": _filled(result.limits[name]),
            "alarm": np.asarray(result.exceed[name], dtype=bool)[:n],
        }
        for name, values in result.statistics.items()
    ]
    return monitoring_grid(axis, panels, title=title)


def _blame(result: Any, detector: Any, data: Any) -> Any:
    """Per-row blame: the result's, else the detector's own on complete data
    (None when it cannot be had)."""
    from ..exceptions import FaultwatchError

    if result.blame is not None or detector is None or data is None:
        return result.blame
    if data.isna().to_numpy().any():
        return None  # blame needs complete rows (and the history before them)
    try:
        return detector.blame(data)
    except (FaultwatchError, NotImplementedError, ValueError):
        return None


def _event_table(result: Any, time: Any, blame: Any = None) -> Any:
    """The alarm events: rows, times, peak and the top blamed variables."""
    import numpy as np
    import pandas as pd

    from ..alarms import alarm_events

    events = alarm_events(
        result.alarm, np.nan_to_num(result.severity, nan=0.0), name=result.rule
    )
    rows = []
    for event in events:
        entry: dict[str, Any] = {
            "first row": event.start,
            "last row": event.end - 1,
            "rows": event.end - event.start,
        }
        if time is not None:
            entry["start"] = str(time.iloc[event.start])
            entry["end"] = str(time.iloc[event.end - 1])
        entry["peak"] = event.peak
        entry["peak row"] = event.peak_index
        if blame is not None and blame.shape[1]:
            part = np.abs(blame.iloc[event.start : event.end].to_numpy(dtype=float))
            with np.errstate(invalid="ignore"):
                mean = np.nanmean(np.where(np.isfinite(part), part, np.nan), axis=0)
            order = [j for j in np.argsort(-np.nan_to_num(mean, nan=-1.0))[:3]]
            entry["top variables"] = ", ".join(
                str(blame.columns[j]) for j in order if np.isfinite(mean[j])
            )
        rows.append(entry)
    return pd.DataFrame(rows)


def write_monitor_report(
    path: str | Path,
    *,
    result: Any,
    time: Any,
    summary: Any,
    events_dq: list[dict[str, Any]],
    title: str,
    subtitle: str,
    detector: Any = None,
    data: Any = None,
) -> Path:
    """Write the HTML report of ``faultwatch monitor --report``.

    Parameters
    ----------
    path : str or Path
        The ``.html`` file.
    result : Result
        From :func:`faultwatch.quality.score_rows`.
    time : Series or None
        The time column, aligned with the result.
    summary : QualitySummary
        Of the scored data.
    events_dq : list of dict
        From :func:`faultwatch.quality.quality_events`.
    title, subtitle : str
    detector : Detector, optional
        Gives the per-row blame when the result has none (complete data only).
    data : DataFrame, optional
        The scored data, for ``detector.blame``.

    Returns
    -------
    Path
    """
    import numpy as np
    import pandas as pd

    from ..report import HtmlReport

    report = HtmlReport(title, subtitle=subtitle)
    n = len(result)
    scored = np.ones(n, dtype=bool) if result.scored is None else result.scored
    events = _event_table(result, time, _blame(result, detector, data))
    report.add_heading("Monitoring")
    report.add_paragraph(
        f"{n} samples, {int(scored.sum())} scored; alarm on "
        f"{100 * result.alarm.mean():.2f} % of the samples; {len(events)} alarm "
        f"event(s); alarm rule {result.rule}, threshold {result.threshold}."
    )
    figure = monitoring_figure(result, time, title)
    if figure is None:
        report.add_paragraph("No row could be scored: no chart.")
    else:
        report.add_figure(
            figure,
            caption="Statistics with their limits (left) and the alarms they raise "
            "(right); rows that could not be scored are drawn at 0.",
        )
    report.add_heading("Alarm events")
    if len(events):
        report.add_table(
            events.head(200),
            caption="Alarm events (rows 0-based); peak of the alarm statistic"
            + ("; top variables by mean blame." if "top variables" in events else "."),
            index=False,
        )
        if len(events) > 200:
            report.add_paragraph(f"... {len(events) - 200} more events.")
    else:
        report.add_paragraph("No alarm event.")
    report.add_heading("Data quality")
    _add_quality(report, summary)
    if events_dq:
        frame = pd.DataFrame(events_dq)
        frame["last row"] = frame["end"] - 1
        frame = frame.rename(columns={"start": "first row", "n_rows": "rows"})
        columns = [c for c in ("kind", "tag", "first row", "last row", "rows")]
        if "length" in frame:
            columns.append("length")
        report.add_table(
            frame[columns].head(200),
            caption=f"Data-quality events ({len(events_dq)}; rows 0-based).",
            index=False,
        )
    else:
        report.add_paragraph("No data-quality event.")
    return report.write(path)


def _add_quality(report: Any, summary: Any) -> None:
    """The summary's header and its per-tag table."""
    report.add_paragraph(summary.header())
    table = summary.table()
    known = table["out of range"].notna()
    table["out of range"] = table["out of range"].astype(object).where(known, "-")
    report.add_table(
        table,
        caption="Data quality per tag: values present, missing values (status "
        "words included), status words by word, frozen episodes, the longest run "
        "of identical values, samples out of the training range (- for the "
        "training data itself).",
    )


def write_fit_report(path: str | Path, *, summary: Any, title: str, model: str) -> Path:
    """Write the HTML report of ``faultwatch fit --report``.

    Parameters
    ----------
    path : str or Path
        The ``.html`` file.
    summary : QualitySummary
        Of the training data (all runs).
    title : str
    model : str
        The detector's one-line summary.

    Returns
    -------
    Path
    """
    from ..report import HtmlReport

    report = HtmlReport(title, subtitle=f"training data: {summary.source}")
    report.add_heading("Model").add_paragraph(model)
    report.add_heading("Data quality")
    _add_quality(report, summary)
    return report.write(path)
