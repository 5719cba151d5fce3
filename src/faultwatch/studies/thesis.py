"""Re-running the thesis' chapter 5 on the simulated plants.

:func:`run_thesis` fits the methods of each experiment exactly as the thesis
describes them (fault-free steady-state training data, speed and current or level
and flow as the PCA variables, one component by CPV, 95 % fixed limits, z = 2.17),
scores them with :mod:`faultwatch.metrics`, and writes the report, the rebuilt
Tables 5.1 and 5.2, the metrics and the charts. ``faultwatch experiment thesis``
and ``faultwatch demo`` (:mod:`faultwatch.cli.lab`) run it.

May import: NumPy, pandas, matplotlib, :mod:`faultwatch.metrics`,
:mod:`faultwatch.monitor`, :mod:`faultwatch.stats`, :mod:`faultwatch.wavelets`;
:mod:`faultwatch.contributions`, :mod:`faultwatch.observers`,
:mod:`faultwatch.plants.thesis`, :mod:`faultwatch.plotting`,
:mod:`faultwatch.report` inside functions; never :mod:`faultwatch.cli`. Nothing in
the library imports this module.
"""

from __future__ import annotations

import json
import time as _time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..metrics import evaluate_alarms, merge_intervals, time_intervals_to_samples
from ..monitor import PCAMonitor
from ..stats import adaptive_z
from ..wavelets import WaveletDenoiser

__all__ = [
    "MethodTrace",
    "ThesisSettings",
    "comparison_notes",
    "fault_time_intervals",
    "run_thesis",
    "score_trace",
    "transient_mask",
]

#: Thesis Table 5.1 as printed: experiment -> method -> (false alarm, missing data).
#: ``None`` where the table has no "missing data" row (no fault).
THESIS_TABLE_5_1: dict[str, dict[str, tuple[bool, bool | None]]] = {
    "5.2.1-exp1": {
        "Q_alpha": (True, False),
        "T_alpha": (True, False),
        "T_comb": (False, True),
        "T_vsa": (False, False),
    },
    "5.2.1-exp2": {
        "Q_alpha": (True, False),
        "T_alpha": (True, False),
        "T_comb": (False, True),
        "T_vsa": (False, False),
    },
    "5.2.1-exp3": {
        "Q_alpha": (True, None),
        "T_alpha": (True, None),
        "T_comb": (False, None),
        "T_vsa": (False, None),
    },
    "5.2.1-exp4": {
        "Q_alpha": (False, False),
        "T_alpha": (False, False),
        "T_comb": (False, True),
        "T_vsa": (False, False),
    },
    "5.2.1-exp5": {
        "Q_alpha": (False, False),
        "T_alpha": (False, False),
        "T_comb": (False, True),
        "T_vsa": (False, False),
    },
    "5.2.1-exp6": {
        "Q_alpha": (True, False),
        "T_alpha": (True, False),
        "T_comb": (False, True),
        "T_vsa": (False, False),
    },
    "5.2.1-exp7": {
        "Q_alpha": (True, False),
        "T_alpha": (True, False),
        "T_comb": (False, True),
        "T_vsa": (False, False),
    },
}

#: Thesis Table 5.2 (ISAS, "regulated by 10^3"), columns EXP1..EXP6 as printed.
#: The thesis does not say which of its nine 5.2.2 experiments these six columns
#: are; we read them as the closed-loop tests (motor 4-6, tank 7-9), see the report.
THESIS_TABLE_5_2: dict[str, list[float | None]] = {
    "T_alpha": [169.95, 419.59, None, None, None, None],
    "T_comb": [147.89, 411.12, 1.7423, 60.705, 75.132, 20.142],
    "T_comb_wavelet": [171.96, 574.63, 2.5077, 213.332, 92.865, 46.736],
}
TABLE_5_2_EXPERIMENTS = [f"5.2.2-exp{i}" for i in (4, 5, 6, 7, 8, 9)]

METHODS_521 = ("Q_alpha", "T_alpha", "T_comb", "T_vsa", "Q_comb", "Q_vsa")
METHODS_522 = ("T_alpha", "T_comb", "T_comb_wavelet")
METHOD_LABELS = {
    "Q_alpha": "Q, fixed Q_α (3.13)",
    "T_alpha": "T², fixed T_α (3.11)",
    "T_comb": "T², combined T_comb (3.22)",
    "T_vsa": "T², variance-sensitive T_vsa (3.24)",
    "Q_comb": "Q, combined (thesis future work)",
    "Q_vsa": "Q, variance-sensitive (thesis future work)",
    "T_comb_wavelet": "T², T_comb after wavelet de-noising (db4, level 4, soft)",
    "observer_fixed": "observer residual, fixed band (5.1.1)",
    "observer_adaptive": "observer residual, adaptive band",
}


@dataclass(frozen=True)
class ThesisSettings:
    """The settings of the re-run, all shown in the report.

    Attributes
    ----------
    confidence : float
        Of the fixed limits T_α and Q_α (thesis 5.2.1: 95 %).
    adaptive_confidence : float
        0.97, giving the thesis' z = 2.17 (3.20).
    window_seconds : float
        Moving window of the adaptive thresholds (the thesis gives none).
    cpv_target : float
        CPV rule (3.8); with two variables it keeps one component, as the thesis.
    transient_seconds : dict
        Samples within this time after an operating change count as "transient".
    observer_margin : float
        Band of the observer residual: fault-free extremes times this margin.
    observer_window_seconds, observer_z : float
        Adaptive observer band.
    """

    confidence: float = 0.95
    adaptive_confidence: float = 0.97
    window_seconds: float = 1.0
    cpv_target: float = 0.90
    transient_seconds: dict[str, float] = field(
        default_factory=lambda: {"motor": 1.0, "tank": 25.0}
    )
    observer_margin: float = 1.2
    observer_window_seconds: float = 1.0
    observer_z: float = 3.0


@dataclass
class MethodTrace:
    """A method's statistic, threshold and alarm over one run."""

    name: str
    statistic: np.ndarray
    threshold: np.ndarray
    alarm: np.ndarray
    lower: np.ndarray | None = None  # observer bands are two-sided

    def panel(self) -> dict[str, Any]:
        """The dict :func:`faultwatch.plotting.monitoring_grid` takes."""
        return {
            "name": METHOD_LABELS.get(self.name, self.name),
            "statistic_name": "Q" if self.name.startswith("Q") else "T²",
            "statistic": self.statistic,
            "threshold": self.threshold,
            "alarm": self.alarm,
        }


def fault_time_intervals(
    labels: dict[str, Any], duration: float
) -> list[tuple[float, float]]:
    """Union of the fault intervals of a run's labels, in seconds."""
    intervals = []
    for fault in labels.get("faults", []):
        spans = fault.get("intervals") or [(fault["start"], fault.get("end"))]
        for start, end in spans:
            intervals.append((float(start), float(duration if end is None else end)))
    return merge_intervals(intervals)


def transient_mask(
    time: np.ndarray, changes: Sequence[float], seconds: float
) -> np.ndarray:
    """True within ``seconds`` after each operating-condition change."""
    mask = np.zeros(time.size, dtype=bool)
    for change in changes:
        mask |= (time >= change) & (time < change + seconds)
    return mask


def _sample_intervals(
    time: np.ndarray, spans: list[tuple[float, float]]
) -> list[tuple[int, int]]:
    end_time = time[-1] + (time[1] - time[0])
    clipped = [(s, min(e, end_time)) for s, e in spans if s < end_time]
    return time_intervals_to_samples(time, clipped) if clipped else []


def score_trace(
    trace: MethodTrace,
    time: np.ndarray,
    labels: dict[str, Any],
    transient_seconds: float,
) -> dict[str, Any]:
    """Metrics of one method on one run (see
    :func:`faultwatch.metrics.evaluate_alarms`).

    Returns
    -------
    dict
        ``far_transient``, ``far_elsewhere``, ``detection_rate``, ``delay_s``
        (mean over faults), ``fragments`` (max over faults), ``isas``,
        ``false_alarm`` (any alarm outside the fault intervals, Table 5.1) and
        ``missing_data`` (more than one alarm fragment inside a fault).
    """
    duration = float(time[-1] + (time[1] - time[0]))
    faults = _sample_intervals(time, fault_time_intervals(labels, duration))
    transient = transient_mask(
        time, labels.get("operating_changes", []), transient_seconds
    )
    score = evaluate_alarms(trace.alarm, faults, time=time, transient=transient)
    fragments = np.asarray(score.fragments, dtype=int)
    delays = np.asarray(score.detection_delays, dtype=float)
    finite = delays[np.isfinite(delays)]
    return {
        "far_transient": score.transient_false_alarm_rate,
        "far_elsewhere": score.steady_false_alarm_rate,
        "detection_rate": score.detection_rate,
        "delay_s": float(finite.mean()) if finite.size else None,
        "faults_missed": int(score.faults_missed),
        "fragments": int(fragments.max()) if fragments.size else None,
        "isas": float(score.isas),
        "false_alarm": bool(
            score.n_false_alarm_events > 0
            or (score.false_alarm_rate is not None and score.false_alarm_rate > 0)
        ),
        "missing_data": bool(fragments.max() > 1) if fragments.size else None,
    }


def _pca_columns(plant: str) -> list[str]:
    return ["speed", "current"] if plant == "motor" else ["level", "flow"]


def _window(seconds: float, ts: float) -> int:
    return max(2, round(seconds / ts))


def pca_traces(
    train: pd.DataFrame,
    run: pd.DataFrame,
    methods: Sequence[str],
    settings: ThesisSettings,
    ts: float,
) -> tuple[dict[str, MethodTrace], PCAMonitor]:
    """Fit the thesis' PCA on ``train`` and evaluate ``methods`` on ``run``."""
    monitor = PCAMonitor(
        n_components="cpv",
        cpv_target=settings.cpv_target,
        confidence=settings.confidence,
    ).fit(train)
    window = _window(settings.window_seconds, ts)
    t2, q = monitor.statistics(run)
    traces: dict[str, MethodTrace] = {}

    def add(
        name: str, statistic: str, kind: str, values_t2=t2, values_q=q, model=monitor
    ):
        result = model.evaluate_statistics(
            values_t2,
            values_q,
            threshold=kind,
            window=window,
            adaptive_confidence=settings.adaptive_confidence,
        )
        if statistic == "t2":
            traces[name] = MethodTrace(
                name, result.t2, result.t2_limit, result.alarm_t2
            )
        else:
            traces[name] = MethodTrace(name, result.q, result.q_limit, result.alarm_q)

    spec = {
        "Q_alpha": ("q", "fixed"),
        "T_alpha": ("t2", "fixed"),
        "T_comb": ("t2", "combined"),
        "T_vsa": ("t2", "vsa"),
        "Q_comb": ("q", "combined"),
        "Q_vsa": ("q", "vsa"),
    }
    for name in methods:
        if name in spec:
            add(name, *spec[name])
    if "T_comb_wavelet" in methods:
        # thesis 5.2.2: both records de-noised (db4, level 4, soft), noise per record
        denoiser = WaveletDenoiser(sigma_source="record")
        clean_train = denoiser.fit_transform(train)
        clean_run = denoiser.transform(run)
        wavelet_monitor = PCAMonitor(
            n_components="cpv",
            cpv_target=settings.cpv_target,
            confidence=settings.confidence,
        ).fit(clean_train)
        t2w, qw = wavelet_monitor.statistics(clean_run)
        add("T_comb_wavelet", "t2", "combined", t2w, qw, wavelet_monitor)
    return traces, monitor


def observer_traces(
    experiment: Any, settings: ThesisSettings, ts: float
) -> dict[str, MethodTrace]:
    """The thesis' 5.1 observer: residual of the speed against fixed and adaptive
    bands."""
    from ..observers import (
        adaptive_band,
        dc_motor_observer,
        fixed_band,
        residual_alarms,
    )

    def residual(run: pd.DataFrame) -> np.ndarray:
        observer = dc_motor_observer(6.0, ts=ts, x0="steady")
        return np.asarray(
            observer.residuals(run["u_cmd"].to_numpy(), run["speed"].to_numpy())
        ).ravel()

    band = fixed_band(
        residual(experiment.training.data), margin=settings.observer_margin
    )
    r = residual(experiment.run.data)
    fixed_alarm = residual_alarms(r, band)
    adaptive = adaptive_band(
        r,
        window=_window(settings.observer_window_seconds, ts),
        z=settings.observer_z,
        fallback=band,
    )
    adaptive_alarm = residual_alarms(r, adaptive)
    n = r.size
    return {
        "observer_fixed": MethodTrace(
            "observer_fixed",
            r,
            np.full(n, band[1]),
            fixed_alarm,
            lower=np.full(n, band[0]),
        ),
        "observer_adaptive": MethodTrace(
            "observer_adaptive", r, adaptive.upper, adaptive_alarm, lower=adaptive.lower
        ),
    }


def _observer_figure(time, run, traces, spans, title):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 7.5))
    axes = fig.subplots(3, 1, sharex=True, gridspec_kw={"height_ratios": [2, 2, 1]})
    r = traces["observer_fixed"].statistic
    axes[0].plot(time, run["speed"], lw=0.6, label="measured speed")
    axes[0].plot(time, run["speed"] - r, lw=0.8, label="observer estimate")
    axes[0].set_ylabel("speed [rpm]")
    axes[0].legend(loc="lower right", fontsize=8)
    axes[1].plot(time, r, lw=0.6, color="black", label="residual r = y - ŷ")
    for name, style in (("observer_fixed", "--"), ("observer_adaptive", ":")):
        trace = traces[name]
        axes[1].plot(
            time,
            trace.threshold,
            style,
            color="tab:red",
            lw=0.9,
            label=METHOD_LABELS[name],
        )
        axes[1].plot(time, trace.lower, style, color="tab:red", lw=0.9)
    axes[1].set_ylabel("residual [rpm]")
    axes[1].legend(loc="upper left", fontsize=7)
    axes[2].step(
        time,
        traces["observer_fixed"].alarm.astype(int),
        where="post",
        lw=0.8,
        label="alarm, fixed band",
    )
    axes[2].step(
        time,
        traces["observer_adaptive"].alarm.astype(int) * 0.5,
        where="post",
        lw=0.8,
        label="alarm, adaptive band (×0.5)",
    )
    axes[2].set_ylabel("alarm")
    axes[2].set_xlabel("time [s]")
    axes[2].legend(loc="upper left", fontsize=7)
    for ax in axes:
        for start, end in spans:
            ax.axvspan(start, end, color="tab:orange", alpha=0.12)
    fig.suptitle(title)
    return fig


def _table_5_1(scores: dict[str, dict[str, dict[str, Any]]]) -> pd.DataFrame:
    rows = []
    for name, thesis in THESIS_TABLE_5_1.items():
        if name not in scores:
            continue
        for method, (t_false, t_missing) in thesis.items():
            ours = scores[name][method]
            fa = ours["false_alarm"]
            md = ours["missing_data"]
            rows.append(
                {
                    "experiment": name,
                    "method": method,
                    "false_alarm": "False Alarm" if fa else "No False Alarm",
                    "missing_data": ""
                    if md is None
                    else ("Missing Data" if md else "No Missing Data"),
                    "thesis_false_alarm": "False Alarm"
                    if t_false
                    else "No False Alarm",
                    "thesis_missing_data": ""
                    if t_missing is None
                    else ("Missing Data" if t_missing else "No Missing Data"),
                    "agrees": (fa == t_false)
                    and (t_missing is None or md == t_missing),
                }
            )
    return pd.DataFrame(rows)


def _table_5_2(scores: dict[str, dict[str, dict[str, Any]]]) -> pd.DataFrame:
    rows = []
    for name in [n for n in scores if n.startswith("5.2.2-")]:
        for method in METHODS_522:
            isas = scores[name][method]["isas"]
            row = {
                "experiment": name,
                "method": method,
                "isas_samples": isas,
                "isas_e3": isas / 1e3,
            }
            if name in TABLE_5_2_EXPERIMENTS:
                row["thesis_column"] = f"EXP{TABLE_5_2_EXPERIMENTS.index(name) + 1}"
                row["thesis_isas_e3"] = THESIS_TABLE_5_2[method][
                    TABLE_5_2_EXPERIMENTS.index(name)
                ]
            rows.append(row)
    return pd.DataFrame(rows)


def run_thesis(
    out: str | Path,
    *,
    scale: float = 1.0,
    seed: int = 0,
    names: Sequence[str] | None = None,
    settings: ThesisSettings | None = None,
    progress: Callable[[str], None] = print,
) -> dict[str, Path]:
    """Re-run the thesis' chapter 5 experiments and write the report.

    Parameters
    ----------
    out : str or Path
        Output folder: ``report.html``, ``table_5_1.csv``, ``table_5_2.csv``,
        ``metrics.csv``, ``settings.json`` and ``charts/*.png``.
    scale : float
        Multiplies every time of the experiments (shorter runs for tests).
    seed : int
        Noise seed.
    names : sequence of str, optional
        A subset of :data:`faultwatch.plants.thesis.EXPERIMENT_NAMES`.
    settings : ThesisSettings, optional
    progress : callable
        Receives one line per step.

    Returns
    -------
    dict
        Name -> path of each file written.
    """
    from ..plants.thesis import EXPERIMENT_NAMES, thesis_experiment
    from ..plotting import contribution_bars, monitoring_grid, scree_plot, signals_plot
    from ..report import HtmlReport

    settings = settings or ThesisSettings()
    out = Path(out)
    charts = out / "charts"
    charts.mkdir(parents=True, exist_ok=True)
    chosen = list(EXPERIMENT_NAMES if names is None else names)
    report = HtmlReport(
        "faultwatch: the thesis' experiments re-run on simulated plants",
        subtitle="Chapter 5: observer-based detection (5.1), variance-sensitive "
        "adaptive threshold PCA (5.2.1), wavelet-based combined PCA (5.2.2)",
    )
    report.add_heading("Settings", 2)
    report.add_paragraph(
        "Every method is implemented as the thesis describes it and run with the "
        "settings below; nothing was tuned to make the thesis' claims come out. "
        "The plants are simulated from the thesis' equations (docs/plants.md). "
        "Training data: a fault-free steady-state run at each experiment's nominal "
        "operating point. PCA variables: speed and current (motor) or level and flow "
        "(tank); one component by CPV as in the thesis. Thresholds are causal: the "
        "adaptive ones use a moving window ending at the current sample."
    )
    report.add_table(
        pd.DataFrame(
            {
                "setting": [
                    "fixed-limit confidence",
                    "adaptive confidence (z)",
                    "window",
                    "CPV target",
                    "transient = within",
                    "observer band margin",
                    "observer adaptive band",
                    "seed",
                    "time scale",
                ],
                "value": [
                    f"{settings.confidence:g}",
                    f"{settings.adaptive_confidence:g} (z = "
                    f"{adaptive_z(settings.adaptive_confidence):.3f})",
                    f"{settings.window_seconds:g} s",
                    f"{settings.cpv_target:g}",
                    "1 s (motor), 25 s (tank) after an operating change",
                    f"{settings.observer_margin:g} × fault-free extremes",
                    f"{settings.observer_window_seconds:g} s window, ± "
                    f"{settings.observer_z:g} σ",
                    str(seed),
                    f"{scale:g}",
                ],
            }
        ),
        caption="Settings",
        index=False,
    )

    scores: dict[str, dict[str, dict[str, Any]]] = {}
    metric_rows = []
    started = _time.perf_counter()
    contribution_done = False
    scree_done = False
    for i, name in enumerate(chosen, 1):
        progress(f"[{i}/{len(chosen)}] {name}")
        experiment = thesis_experiment(name, scale=scale, rng=seed)
        run, train = experiment.run.data, experiment.training.data
        time = run["time"].to_numpy()
        ts = float(time[1] - time[0])
        plant = "tank" if "level" in run.columns else "motor"
        labels = experiment.labels
        spans = fault_time_intervals(labels, float(time[-1] + ts))
        if name.startswith("5.1"):
            traces = observer_traces(experiment, settings, ts)
            methods = ("observer_fixed", "observer_adaptive")
        else:
            methods = METHODS_521 if name.startswith("5.2.1") else METHODS_522
            columns = _pca_columns(plant)
            traces, monitor = pca_traces(
                train[columns], run[columns], methods, settings, ts
            )
        scores[name] = {}
        for method in methods:
            metrics = score_trace(
                traces[method], time, labels, settings.transient_seconds[plant]
            )
            scores[name][method] = metrics
            metric_rows.append(
                {
                    "experiment": name,
                    "section": experiment.section,
                    "title": experiment.title,
                    "method": method,
                    **metrics,
                }
            )
        # report section
        report.add_heading(f"{name}: {experiment.title}", 2)
        report.add_paragraph(experiment.description)
        signal_columns = [c for c in run.columns if c != "time"]
        fig = signals_plot(
            time,
            {c: run[c].to_numpy() for c in signal_columns},
            fault_intervals=spans,
            title=f"{name}: measured signals and commands",
        )
        report.add_figure(
            fig,
            caption=f"{name}: signals (fault intervals shaded)",
            png_path=charts / f"{name}_signals.png",
        )
        if name.startswith("5.1"):
            fig = _observer_figure(
                time, run, traces, spans, f"{name}: observer residual"
            )
        else:
            fig = monitoring_grid(
                time,
                [traces[m].panel() for m in methods],
                fault_intervals=spans,
                log_scale=True,
                title=f"{name}: statistic and threshold (left), alarm (right)",
            )
        report.add_figure(
            fig,
            caption=f"{name}: monitoring charts",
            png_path=charts / f"{name}_monitoring.png",
        )
        table = pd.DataFrame(
            [
                {"method": m, **{k: v for k, v in scores[name][m].items()}}
                for m in methods
            ]
        )
        report.add_table(table, caption=f"{name}: measured metrics", index=False)
        if not name.startswith("5.1") and not scree_done:
            fig = scree_plot(
                monitor.eigenvalues_,
                n_components=monitor.n_components_,
                cpv_target=100 * settings.cpv_target,
            )
            report.add_figure(
                fig,
                caption=f"Scree plot of the PCA model of {name}: "
                f"{monitor.n_components_} component(s), CPV "
                f"{100 * monitor.cpv_[monitor.n_components_ - 1]:.1f} %",
                png_path=charts / "scree.png",
            )
            scree_done = True
        if (
            not contribution_done
            and labels.get("faults")
            and not name.startswith("5.1")
        ):
            from ..contributions import mean_contributions, reconstruction_contributions

            start, end = spans[0]
            rows = (time >= start) & (time < end)
            Z, P, lam = monitor.contribution_inputs(run[columns], rows)
            values = mean_contributions(
                reconstruction_contributions(Z, P, lam, index="spe")
            )
            fig = contribution_bars(
                np.asarray(values),
                columns,
                title=f"{name}: reconstruction-based Q contributions "
                f"over the fault ({start:g}–{end:g} s)",
            )
            report.add_figure(
                fig,
                caption=f"{name}: which variable is to blame",
                png_path=charts / "contributions.png",
            )
            contribution_done = True

    metrics_frame = pd.DataFrame(metric_rows)
    table_5_1 = _table_5_1(scores)
    table_5_2 = _table_5_2(scores)
    paths = {
        "metrics": out / "metrics.csv",
        "table_5_1": out / "table_5_1.csv",
        "table_5_2": out / "table_5_2.csv",
        "settings": out / "settings.json",
        "report": out / "report.html",
    }
    metrics_frame.to_csv(paths["metrics"], index=False)
    table_5_1.to_csv(paths["table_5_1"], index=False)
    table_5_2.to_csv(paths["table_5_2"], index=False)
    paths["settings"].write_text(
        json.dumps(
            {
                "scale": scale,
                "seed": seed,
                "experiments": chosen,
                **{k: v for k, v in vars(settings).items()},
            },
            indent=2,
        )
    )
    _add_comparison(report, table_5_1, table_5_2, metrics_frame)
    report.write(paths["report"])
    progress(f"done in {_time.perf_counter() - started:.1f} s")
    return paths


def _add_comparison(
    report, table_5_1: pd.DataFrame, table_5_2: pd.DataFrame, metrics: pd.DataFrame
) -> None:
    report.add_heading("Comparison with the thesis", 2)
    if len(table_5_1):
        agree = int(table_5_1["agrees"].sum())
        report.add_paragraph(
            f"Table 5.1 rebuilt from measured alarms: {agree} of {len(table_5_1)} "
            "cells agree with the thesis. 'False alarm' = any alarm outside the fault "
            "intervals; 'missing data' = more than one alarm fragment inside a fault."
        )
        report.add_table(
            table_5_1, caption="Table 5.1, ours beside the thesis'", index=False
        )
    if len(table_5_2):
        report.add_paragraph(
            "Table 5.2: ISAS (5.1) = Σ z(n)² of the 0/1 alarm signal, i.e. the number "
            "of alarmed samples; divided by 10³ to compare with the thesis' units. The "
            "thesis' values cannot be counts of a 0/1 alarm (1.7423 × 10³ is not "
            "whole, and a 0.25 s fault at 5 ms holds 50 samples), and it does not say "
            "which of its experiments the six columns are: we read them as the "
            "closed-loop tests 4–9. Compare orders and rankings, not values."
        )
        report.add_table(
            table_5_2, caption="Table 5.2, ours beside the thesis'", index=False
        )
    for heading, text in comparison_notes(table_5_1, metrics):
        report.add_heading(heading, 3)
        report.add_paragraph(text)


def comparison_notes(
    table_5_1: pd.DataFrame, metrics: pd.DataFrame
) -> list[tuple[str, str]]:
    """Experiment-by-experiment agreement with Table 5.1, and the reasons, from data."""
    notes: list[tuple[str, str]] = []
    for name, group in table_5_1.groupby("experiment", sort=False):
        differing = group[~group["agrees"]]
        if differing.empty:
            text = "All four methods behave as the thesis' Table 5.1 says."
        else:
            parts = []
            for _, row in differing.iterrows():
                ours = ", ".join(
                    x for x in (row["false_alarm"], row["missing_data"]) if x
                )
                theirs = ", ".join(
                    x
                    for x in (row["thesis_false_alarm"], row["thesis_missing_data"])
                    if x
                )
                parts.append(f"{row['method']}: ours {ours}; thesis {theirs}")
            text = "Differs from Table 5.1 — " + "; ".join(parts) + "."
        notes.append((f"{name}", text))
    faulty = metrics.dropna(subset=["detection_rate"])
    if len(faulty):
        rates = faulty.groupby("method")["detection_rate"].mean()
        summary = ", ".join(f"{m} {100 * r:.0f} %" for m, r in rates.items())
        notes.append(
            (
                "Detection rates over all faulty runs",
                f"Mean share of fault samples alarmed: {summary}.",
            )
        )
    notes.append(
        (
            "Why the fixed limits raise false alarms in transients",
            "The model is trained on steady-state data, as in the thesis. A set-point "
            "or input change moves speed and current (or level and flow) far outside "
            "the training cloud, so T² and Q exceed T_α and Q_α for as long as the "
            "transient lasts. This agrees with the thesis: fixed limits do not suit "
            "variable set-points.",
        )
    )
    notes.append(
        (
            "What a causal moving window does when a fault persists",
            "T_adp = μ + zσ over the last window includes the faulty samples. When a "
            "fault raises T² and stays, the window fills with faulty values within "
            "one window length, μ rises to the faulty level and the threshold follows "
            "the statistic: the alarm drops out while the fault goes on (the thesis' "
            "'missing data', for T_comb). T_comb = max(T_α, T_adp) cannot prevent it, "
            "since T_adp is then far above T_α. The variance-sensitive rule only "
            "changes the branch σ ≥ μ, where it uses μ(1+z) ≤ μ + zσ: right after an "
            "abrupt onset σ is large and the lower threshold keeps the alarm a little "
            "longer, but once the window holds only faulty samples σ < μ and T_vsa "
            "equals T_comb. Faults shorter than about one window are therefore "
            "reported without gaps by both, longer ones are not — see the detection "
            "rates above. The same holds for Q.",
        )
    )
    notes.append(
        (
            "Wavelet de-noising",
            "Offline de-noising (the whole record, as in the thesis) lowers the noise "
            "in T², which narrows the adaptive threshold; it cannot stop the window "
            "from learning a persistent fault, and it is non-causal, so it cannot run "
            "online as is (faultwatch.wavelets.CausalWaveletDenoiser is the online "
            "form).",
        )
    )
    return notes
