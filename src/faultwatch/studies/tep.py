"""The Tennessee Eastman benchmark: classic detectors and faultwatch's recommended one.

Protocol (Russell, Chiang and Braatz 2000, Braatz data): every detector is fitted
on ``d00.dat`` (500 normal samples) **only**; the test files ``dNN_te.dat`` (960
samples, fault after sample 160) are used for scoring only, and the faulty
training files ``dNN.dat`` are not used at all.

Reported per method:

- ``fdr``: per fault, the share of samples 161..960 that alarm;
- ``far_d00_te``: the share of the 960 normal samples of ``d00_te`` that alarm;
- ``far_first160_mean``: the share of samples 1..160 that alarm, averaged over
  the fault files scored;
- ``delay_samples``: per fault, samples from the onset to the first of three
  consecutive alarms (0 = an alarm run starting at sample 161; ``None`` = no
  such run);
- ``mean_fdr_18``: the mean ``fdr`` over the 18 faults other than 3, 9 and 15;
- ``mean_delay_18``: the mean ``delay_samples`` over those 18 faults, a fault
  without a detection counted as 800 (the whole faulty part; ``n_missed_18``
  says how many); ``mean_delay_detected``: the earlier summary, the mean over
  every fault file scored that has a detection (3, 9 and 15 included when
  detected: for the recommended detector 18 faults and fault 15 at 685).

Besides the classic detectors and the recommended one
(:class:`faultwatch.cva.CalibratedCVAMonitor`), three
:class:`faultwatch.cva_mewma.CVAMEWMAMonitor` designs fixed before any test
file was scored (issue 11 part 3; :data:`CVA_MEWMA_DESIGNS`) are reported, with
their trade-off curves, the selection rule (:data:`SELECTION_RULE`) and the
per-fault bound on the mean delay at <= 1 % false alarms.

Run it with ``faultwatch benchmark tep --out DIR`` (the command is in
:mod:`faultwatch.cli.benchmark`) or :func:`run_benchmark`.

May import: NumPy, pandas, matplotlib, :mod:`faultwatch.cva`,
:mod:`faultwatch.cva_mewma`, :mod:`faultwatch.dynamic`, :mod:`faultwatch.monitor`,
:mod:`faultwatch.datasets`, :mod:`faultwatch.datasets.tep_published`,
:mod:`faultwatch.exceptions`; :mod:`faultwatch.wavelets` and
:mod:`faultwatch.report` inside functions; never :mod:`faultwatch.cli`. Nothing in
the library imports this module.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..cva import CalibratedCVAMonitor, CVAMonitor
from ..cva_mewma import CVAMEWMAMonitor
from ..datasets import TEP_FAULTS, TEP_ONSET, load_tep
from ..datasets.tep_published import TEP_PUBLISHED
from ..dynamic import LagExpander, lag_matrix, select_lags_ku
from ..exceptions import DataError
from ..monitor import PCAMonitor

__all__ = [
    "CONSECUTIVE_FOR_DELAY",
    "CVA_MEWMA_DESIGNS",
    "DETECTABLE_FAULTS",
    "MISSED_DELAY",
    "RECOMMENDED_QUANTILES",
    "SELECTION_RULE",
    "THRESHOLD_WINDOW",
    "detection_delay_consecutive",
    "fit_cva_mewma",
    "fit_recommended",
    "format_percent",
    "run_benchmark",
    "score_alarms",
    "write_outputs",
]

#: The 18 faults the targets are measured on (3, 9 and 15 are left out: the
#: literature finds them undetectable with these data).
DETECTABLE_FAULTS = tuple(f for f in range(1, 22) if f not in (3, 9, 15))

#: An alarm counts for the detection delay when it starts a run of this many.
CONSECUTIVE_FOR_DELAY = 3

#: Moving-window length (samples, 3 min each: 5 h) of the thesis' time-varying
#: thresholds on this data set; the thesis gives no window for a 3-min process.
THRESHOLD_WINDOW = 100

#: Calibration quantiles swept for the recommended detector's trade-off curve
#: (and the CVA-MEWMA designs').
RECOMMENDED_QUANTILES = (0.9, 0.95, 0.98, 0.99, 0.995, 0.999, 1.0)

#: Delay counted for a detectable fault without a detection in ``mean_delay_18``:
#: the whole faulty part of a test file (samples 161..960).
MISSED_DELAY = 800

#: The CVA-MEWMA designs (issue 11 part 3): name -> (parameters of
#: :class:`faultwatch.cva_mewma.CVAMEWMAMonitor`, role). All three were fixed
#: from d00.dat alone (a cross-validated delay proxy and false-alarm estimate,
#: see docs/benchmarks/tep.md) before any test file was scored.
CVA_MEWMA_DESIGNS: dict[str, tuple[dict[str, Any], str]] = {
    "cva_mewma": (
        {"lam": 0.3},
        "chosen by the pre-stated CV rule: smallest CV delay proxy among designs "
        "whose nested-CV false-alarm rate is not above the current detector's",
    ),
    "cva_ma_mewma": (
        {"lam": 0.2, "window": 10},
        "smallest CV delay proxy of all candidates (no false-alarm guard); "
        "reported, not chosen",
    ),
    "cva_mewma_states": (
        {"lam": 0.3, "chart_states": True},
        "adds a MEWMA of the CVA states; reported to show what delays below 20 "
        "samples cost in false alarms; not chosen",
    ),
}

#: How ``recommended`` is decided (stated before the designs were scored on the
#: test files; the designs themselves were fixed by d00.dat alone).
SELECTION_RULE = (
    "The recommended detector is replaced by the design the pre-stated CV rule "
    "chose (cva_mewma) only if that design meets every target of the issue that "
    "the current one meets - mean FDR (18) >= 94 %, FAR d00_te <= 1 %, FAR "
    "1-160 <= 1 % - and has a smaller mean delay over the 18 faults; otherwise "
    "the current recommended detector (CalibratedCVAMonitor) stays and the "
    "CVA-MEWMA designs are reported as the trade-off. No other design is "
    "eligible: choosing among them by their test figures would select on the "
    "test data."
)

_PCA_CONFIDENCES = (0.9, 0.95, 0.98, 0.99, 0.995, 0.999, 0.9999)

_ONSET = TEP_ONSET["test"]

_ADDITIONAL_SEARCH_NOTE = (
    "Issue 5 re-searched the stored pages and docs corpora (3 more queries: "
    "Russell Chiang Braatz 2000 CVA DPCA missed detection rate table; Yin 2012 "
    "PCA T2 SPE detection rate table; CVA T2r/Q definitions on the Tennessee "
    "Eastman process): only citing papers and unrelated pages were returned, no "
    "copy of either table. No published number is reported."
)


# ----------------------------------------------------------------------------
# metrics
# ----------------------------------------------------------------------------
def detection_delay_consecutive(
    alarm: np.ndarray, onset: int = _ONSET, consecutive: int = CONSECUTIVE_FOR_DELAY
) -> int | None:
    """Samples from ``onset`` to the first run of ``consecutive`` alarms.

    Parameters
    ----------
    alarm : ndarray of bool, shape (n,)
        Alarm signal of one test file.
    onset : int
        0-based row of the first faulty sample (160 for the test files).
    consecutive : int
        Run length that confirms a detection.

    Returns
    -------
    int or None
        ``r - onset`` with ``r`` the first row at or after ``onset`` that starts
        ``consecutive`` alarms in a row; None if there is none.

    Examples
    --------
    >>> import numpy as np
    >>> alarm = np.zeros(10, dtype=bool); alarm[[3, 5, 6, 7]] = True
    >>> detection_delay_consecutive(alarm, onset=2)
    3
    """
    values = np.asarray(alarm, dtype=bool)[onset:]
    if values.size < consecutive:
        return None
    runs = np.lib.stride_tricks.sliding_window_view(values, consecutive).all(axis=1)
    hits = np.flatnonzero(runs)
    return int(hits[0]) if hits.size else None


def score_alarms(alarms: dict[int, np.ndarray]) -> dict[str, Any]:
    """Benchmark figures of one method from its alarms on each test file.

    Parameters
    ----------
    alarms : dict of int to ndarray of bool
        Alarms on ``d00_te`` (key 0) and on the fault files scored.

    Returns
    -------
    dict
        ``fdr``, ``far_d00_te``, ``far_first160_mean``, ``delay_samples``,
        ``mean_fdr_18`` and ``mean_delay_18`` (over the detectable faults
        present, a missed one counted as :data:`MISSED_DELAY`; None if none),
        ``n_missed_18``, and ``mean_delay_detected`` (over every fault file
        with a detection; None if none).
    """
    faults = sorted(f for f in alarms if f != 0)
    fdr = {str(f): float(np.mean(alarms[f][_ONSET:])) for f in faults}
    delay = {str(f): detection_delay_consecutive(alarms[f]) for f in faults}
    first = [float(np.mean(alarms[f][:_ONSET])) for f in faults]
    detectable = [fdr[str(f)] for f in faults if f in DETECTABLE_FAULTS]
    delays_18 = [delay[str(f)] for f in faults if f in DETECTABLE_FAULTS]
    detected = [d for d in delay.values() if d is not None]
    return {
        "fdr": fdr,
        "far_d00_te": float(np.mean(alarms[0])) if 0 in alarms else None,
        "far_first160_mean": float(np.mean(first)) if first else None,
        "delay_samples": delay,
        "mean_fdr_18": float(np.mean(detectable)) if detectable else None,
        "mean_delay_18": float(
            np.mean([MISSED_DELAY if d is None else d for d in delays_18])
        )
        if delays_18
        else None,
        "n_missed_18": sum(d is None for d in delays_18),
        "mean_delay_detected": float(np.mean(detected)) if detected else None,
    }


# ----------------------------------------------------------------------------
# methods: each is fitted on d00.dat only, then scores the test files
# ----------------------------------------------------------------------------
Scorer = Callable[[pd.DataFrame], dict[str, np.ndarray]]


def _pca_method(train: pd.DataFrame, n_components: int | str, **evaluate: Any):
    monitor = PCAMonitor(n_components=n_components).fit(train)

    def score(test: pd.DataFrame) -> dict[str, np.ndarray]:
        result = monitor.evaluate(test, **evaluate)
        return {"t2": result.alarm_t2, "q": result.alarm_q}

    config = {
        "model": "autoscaled PCA (faultwatch.PCAMonitor)",
        "n_components": int(monitor.n_components_),
        "n_components_rule": n_components,
        "confidence": monitor.confidence,
        "t2_limit": monitor.t2_limit_,
        "q_limit": monitor.q_limit_,
        "q_limit_method": monitor.q_limit_method,
        **{k: v for k, v in evaluate.items()},
    }
    return score, config


def _dpca_method(train: pd.DataFrame):
    selection = select_lags_ku(train)
    lags = selection.lags
    monitor = PCAMonitor(n_components="broken-stick").fit(
        lag_matrix(train, lags, warmup="drop")
    )
    expander = LagExpander(lags)

    def score(test: pd.DataFrame) -> dict[str, np.ndarray]:
        lagged = expander.transform(test)
        result = monitor.evaluate(lagged.values)
        live = ~lagged.warming_up
        return {"t2": result.alarm_t2 & live, "q": result.alarm_q & live}

    config = {
        "model": "dynamic PCA on the lag matrix (3.1), autoscaled",
        "lag_selection": selection.to_dict(),
        "n_components": int(monitor.n_components_),
        "n_components_rule": "broken-stick (3.30)",
        "confidence": monitor.confidence,
        "t2_limit": monitor.t2_limit_,
        "q_limit": monitor.q_limit_,
        "warm_up": f"first {lags} rows edge-padded, no alarms",
    }
    return score, config


def _wavelet_method(train: pd.DataFrame):
    from ..wavelets import WaveletDenoiser

    denoiser = WaveletDenoiser().fit(train)
    monitor = PCAMonitor(n_components=9).fit(denoiser.transform(train))

    def score(test: pd.DataFrame) -> dict[str, np.ndarray]:
        result = monitor.evaluate(denoiser.transform(test))
        return {"t2": result.alarm_t2, "q": result.alarm_q}

    config = {
        "model": "WaveletDenoiser (db4, 4 levels, soft, universal; offline, "
        "non-causal: each test file is de-noised as a whole) + PCA a=9",
        "t2_limit": monitor.t2_limit_,
        "q_limit": monitor.q_limit_,
    }
    return score, config


def _cva_method(train: pd.DataFrame):
    monitor = CVAMonitor().fit(train)

    def score(test: pd.DataFrame) -> dict[str, np.ndarray]:
        result = monitor.evaluate(test)
        return {
            "t2s": result.alarm_t2_states,
            "t2r": result.alarm_t2_residual,
            "q": result.alarm_q,
        }

    return score, {"model": "CVA (Russell et al. 2000)", **monitor.config()}


def fit_recommended(
    train: pd.DataFrame, *, quantile: float = 0.99
) -> CalibratedCVAMonitor:
    """Fit faultwatch's recommended Tennessee Eastman detector on ``train`` alone.

    Parameters
    ----------
    train : DataFrame
        The normal training file ``d00.dat`` (``load_tep(0, "train")``).
    quantile : float
        Calibration quantile (0.99 for the reported figures).

    Returns
    -------
    CalibratedCVAMonitor
        CVA with lags by Ku et al., states by the 0.9 canonical-correlation
        rule, a 10-sample moving average of ``T²_r`` and ``Q``, limits from
        5-fold block cross-validation within ``train``.
    """
    return CalibratedCVAMonitor(window=10, n_folds=5, quantile=quantile).fit(train)


def _recommended_method(train: pd.DataFrame, quantile: float = 0.99):
    detector = fit_recommended(train, quantile=quantile)

    def score(test: pd.DataFrame) -> dict[str, np.ndarray]:
        return {"alarm": detector.evaluate(test).alarm}

    return score, {
        "detector": "faultwatch.cva.CalibratedCVAMonitor",
        "fitted_on": "d00.dat only",
        **detector.config(),
    }


def fit_cva_mewma(
    train: pd.DataFrame, design: str = "cva_mewma", *, quantile: float = 0.99
) -> CVAMEWMAMonitor:
    """Fit one of the :data:`CVA_MEWMA_DESIGNS` on ``train`` alone.

    Parameters
    ----------
    train : DataFrame
        The normal training file ``d00.dat``.
    design : str
        A key of :data:`CVA_MEWMA_DESIGNS`.
    quantile : float
        Calibration quantile (0.99 for the reported figures).

    Returns
    -------
    CVAMEWMAMonitor
    """
    if design not in CVA_MEWMA_DESIGNS:
        raise DataError(
            f"unknown design {design!r}; expected one of {list(CVA_MEWMA_DESIGNS)}."
        )
    params = CVA_MEWMA_DESIGNS[design][0]
    return CVAMEWMAMonitor(**params, quantile=quantile).fit(train)


def _cva_mewma_method(train: pd.DataFrame, design: str, quantile: float = 0.99):
    detector = fit_cva_mewma(train, design, quantile=quantile)
    names = list(detector.feature_names_in_)

    def score(test: pd.DataFrame) -> dict[str, np.ndarray]:
        # the array skips the per-cell text check of a DataFrame (the files are numeric)
        values = test[names].to_numpy(dtype=np.float64)
        return {"alarm": detector.evaluate(values).alarm}

    return score, {
        "detector": "faultwatch.cva_mewma.CVAMEWMAMonitor",
        "params": detector.get_params(),
        "role": CVA_MEWMA_DESIGNS[design][1],
        "fitted_on": "d00.dat only",
        **detector.config(),
    }


def _method_specs(train: pd.DataFrame) -> list[tuple[str, Callable[[], tuple]]]:
    """(label, factory) for every method family; a factory returns (score, config)."""
    window = THRESHOLD_WINDOW
    designs = [
        (name, lambda name=name: _cva_mewma_method(train, name))
        for name in CVA_MEWMA_DESIGNS
    ]
    return [
        ("pca", lambda: _pca_method(train, 9)),
        ("pca15", lambda: _pca_method(train, 15)),
        ("pca_cpv90", lambda: _pca_method(train, "cpv")),
        ("dpca", lambda: _dpca_method(train)),
        (
            "pca_comb",
            lambda: _pca_method(train, 9, threshold="combined", window=window),
        ),
        ("pca_vsa", lambda: _pca_method(train, 9, threshold="vsa", window=window)),
        ("wavelet_pca", lambda: _wavelet_method(train)),
        ("cva", lambda: _cva_method(train)),
        ("recommended", lambda: _recommended_method(train)),
        *designs,
    ]


def _names(label: str, key: str) -> str:
    if label == "recommended" or label in CVA_MEWMA_DESIGNS:
        return label
    return f"{label}_{key}"


def _tradeoff(
    train: pd.DataFrame, tests: dict[int, pd.DataFrame]
) -> dict[str, list[dict[str, Any]]]:
    """Detection vs false-alarm points: recommended and the CVA-MEWMA designs by
    calibration quantile, PCA Q by confidence."""
    points: dict[str, list[dict[str, Any]]] = {"recommended": [], "pca_q": []}
    for quantile in RECOMMENDED_QUANTILES:
        score, _ = _recommended_method(train, quantile)
        figures = score_alarms({f: score(t)["alarm"] for f, t in tests.items()})
        points["recommended"].append(
            {"quantile": quantile, **{k: figures[k] for k in _CURVE_KEYS}}
        )
    for design in CVA_MEWMA_DESIGNS:
        points[design] = []
        for quantile in RECOMMENDED_QUANTILES:
            score, _ = _cva_mewma_method(train, design, quantile)
            figures = score_alarms({f: score(t)["alarm"] for f, t in tests.items()})
            points[design].append(
                {"quantile": quantile, **{k: figures[k] for k in _CURVE_KEYS}}
            )
    for confidence in _PCA_CONFIDENCES:
        monitor = PCAMonitor(n_components=9, confidence=confidence).fit(train)
        figures = score_alarms(
            {f: monitor.evaluate(t).alarm_q for f, t in tests.items()}
        )
        points["pca_q"].append(
            {"confidence": confidence, **{k: figures[k] for k in _CURVE_KEYS}}
        )
    return points


_CURVE_KEYS = (
    "mean_fdr_18",
    "far_d00_te",
    "far_first160_mean",
    "mean_delay_18",
    "n_missed_18",
    "mean_delay_detected",
    "delay_samples",
)

#: Targets of issue 11 part 3 (fractions; delay in samples).
_TARGETS = {"mean_fdr_18": 0.94, "far": 0.01, "mean_delay_18": 20}


def _meets_far(figures: dict[str, Any]) -> bool:
    return (
        figures["far_d00_te"] is not None
        and figures["far_first160_mean"] is not None
        and figures["far_d00_te"] <= _TARGETS["far"]
        and figures["far_first160_mean"] <= _TARGETS["far"]
    )


def _selection(methods: dict[str, Any]) -> dict[str, Any]:
    """Apply :data:`SELECTION_RULE` to this run's figures."""
    current, chosen = methods["recommended"], methods["cva_mewma"]
    checks = {
        "mean_fdr_18 >= 94 %": chosen["mean_fdr_18"] is not None
        and chosen["mean_fdr_18"] >= _TARGETS["mean_fdr_18"],
        "FAR d00_te <= 1 % and FAR 1-160 <= 1 %": _meets_far(chosen),
        "mean_delay_18 below the current detector's": (
            chosen["mean_delay_18"] is not None and current["mean_delay_18"] is not None
        )
        and chosen["mean_delay_18"] < current["mean_delay_18"],
    }
    replace = all(checks.values())
    keys = ("mean_fdr_18", "far_d00_te", "far_first160_mean", "mean_delay_18")
    return {
        "rule": SELECTION_RULE,
        "cv_rule_choice": "cva_mewma",
        "figures": {
            name: {k: methods[name][k] for k in keys}
            for name in ("recommended", "cva_mewma")
        },
        "checks": checks,
        "replaced": replace,
        "recommended": "cva_mewma (CVAMEWMAMonitor)"
        if replace
        else "CalibratedCVAMonitor (unchanged)",
        "delay_target_met_by": sorted(
            name
            for name, m in methods.items()
            if m.get("mean_delay_18") is not None
            and m["mean_delay_18"] < _TARGETS["mean_delay_18"]
            and _meets_far(m)
            and m["mean_fdr_18"] >= _TARGETS["mean_fdr_18"]
        ),
    }


#: The faults whose delays bound the mean at <= 1 % false alarms.
_SLOW_FAULTS = (13, 18, 20, 21)


def _delay_bound(
    methods: dict[str, Any], curves: dict[str, list[dict[str, Any]]] | None
) -> dict[str, Any] | None:
    """Per fault, the smallest delay of any design here with both FARs <= 1 %.

    No single detector reaches this per-fault best, so its mean over the 18
    faults bounds from below what the designs of this benchmark (with any of
    their swept limits) can reach at <= 1 % false alarms.
    """
    candidates = {name: m for name, m in methods.items() if _meets_far(m)}
    for family, points in (curves or {}).items():
        for point in points:
            if _meets_far(point):
                setting = point.get("quantile", point.get("confidence"))
                candidates[f"{family}@{setting}"] = point
    faults = [
        f
        for f in DETECTABLE_FAULTS
        if all(str(f) in m["delay_samples"] for m in candidates.values())
    ]
    if len(faults) != len(DETECTABLE_FAULTS) or not candidates:
        return None
    best: dict[str, int] = {}
    by: dict[str, str] = {}
    for fault in faults:
        values = {
            name: MISSED_DELAY
            if m["delay_samples"][str(fault)] is None
            else m["delay_samples"][str(fault)]
            for name, m in candidates.items()
        }
        name = min(values, key=lambda k: (values[k], k))
        best[str(fault)], by[str(fault)] = int(values[name]), name
    slow = sum(best[str(f)] for f in _SLOW_FAULTS)
    return {
        "definition": "per fault, the smallest delay among the designs and swept "
        "limits of this benchmark with FAR d00_te <= 1 % and FAR 1-160 <= 1 %",
        "n_designs": len(candidates),
        "best_delay": best,
        "best_by": by,
        "mean_delay_18": float(np.mean(list(best.values()))),
        "slow_faults": list(_SLOW_FAULTS),
        "slow_faults_share_of_mean": slow / len(DETECTABLE_FAULTS),
    }


def _published() -> dict[str, Any]:
    published: dict[str, Any] = {}
    for source, entry in TEP_PUBLISHED.items():
        published[source] = {
            "citation": entry["citation"],
            "obtained": bool(entry["obtained"]),
            "reported_as": entry["reported_as"],
            "values": {k: dict(v) for k, v in entry["values"].items()},
            "found_at": entry["found_at"],
            "notes": entry["search_notes"] + " " + _ADDITIONAL_SEARCH_NOTE,
        }
    return published


def _echo(message: str, stream: Any) -> None:
    if stream is not None:
        print(message, file=stream, flush=True)


def run_benchmark(
    *,
    faults: Iterable[int] | None = None,
    tradeoff: bool = True,
    progress: Any = sys.stderr,
) -> dict[str, Any]:
    """Fit every method on ``d00.dat`` and score the test files.

    Parameters
    ----------
    faults : iterable of int, optional
        Fault files to score (default 1..21); ``d00_te`` is always scored.
    tradeoff : bool, default True
        Also compute the detection vs false-alarm curves.
    progress : file-like or None, default sys.stderr
        Where progress lines go; None for silence.

    Returns
    -------
    dict
        ``{"protocol": ..., "methods": {name: {...}}, "tradeoff": ...,
        "published": ...}``, JSON-able, rates as fractions.
    """
    fault_list = sorted(set(range(1, 22) if faults is None else faults))
    for fault in fault_list:
        if not 1 <= int(fault) <= 21:
            raise DataError(f"faults must lie in 1..21; got {fault}.")
    started = time.perf_counter()
    train = load_tep(0, "train")
    tests = {f: load_tep(f, "test") for f in [0, *fault_list]}
    methods: dict[str, Any] = {}
    specs = _method_specs(train)
    for number, (label, factory) in enumerate(specs, start=1):
        _echo(f"[{number}/{len(specs)}] {label}: fitting on d00.dat", progress)
        score, config = factory()
        per_key: dict[str, dict[int, np.ndarray]] = {}
        for fault, test in tests.items():
            for key, alarm in score(test).items():
                per_key.setdefault(key, {})[fault] = alarm
        for key, alarms in per_key.items():
            name = _names(label, key)
            methods[name] = {**score_alarms(alarms), "config": config}
            figures = methods[name]
            _echo(
                f"      {name:<22} mean FDR (18 faults) "
                f"{format_percent(figures['mean_fdr_18'])}, FAR d00_te "
                f"{format_percent(figures['far_d00_te'])}, FAR 1-160 "
                f"{format_percent(figures['far_first160_mean'])}",
                progress,
            )
    curves = None
    if tradeoff:
        _echo(
            "[+] trade-off curves (calibration quantile / confidence sweep)", progress
        )
        curves = _tradeoff(train, tests)
    selection = _selection(methods)
    bound = _delay_bound(methods, curves)
    _echo(
        f"      recommended: {selection['recommended']}; mean delay (18) "
        f"{_delay(methods['recommended']['mean_delay_18'])} samples, cva_mewma "
        f"{_delay(methods['cva_mewma']['mean_delay_18'])}"
        + (
            ""
            if bound is None
            else f"; per-fault best at <= 1 % FAR: {bound['mean_delay_18']:.1f}"
        ),
        progress,
    )
    _echo(f"done in {time.perf_counter() - started:.1f} s", progress)
    return {
        "protocol": {
            "train": "d00.dat (500 samples) only",
            "test": [f"d{f:02d}_te.dat" for f in tests],
            "fdr": "share of samples 161..960 alarmed",
            "far_d00_te": "share of the 960 samples of d00_te alarmed",
            "far_first160_mean": "share of samples 1..160 alarmed, mean over the "
            "fault files scored",
            "delay_samples": f"samples from the onset (sample 161) to the first of "
            f"{CONSECUTIVE_FOR_DELAY} consecutive alarms; null if none",
            "mean_fdr_18": "mean fdr over faults "
            + ", ".join(map(str, DETECTABLE_FAULTS)),
            "mean_delay_18": "mean delay_samples over the same faults, a fault "
            f"without detection counted as {MISSED_DELAY}",
            "mean_delay_detected": "mean delay_samples over every fault file "
            "scored that has a detection (the earlier summary; includes 3, 9 and "
            "15 when detected)",
        },
        "methods": methods,
        "selection": selection,
        "delay_bound": bound,
        "tradeoff": curves,
        "published": _published(),
    }


# ----------------------------------------------------------------------------
# outputs
# ----------------------------------------------------------------------------
def format_percent(value: float | None) -> str:
    """A rate as a percentage with one decimal (``0.123`` -> ``"12.3 %"``);
    None (not computed) as ``"-"``."""
    return "-" if value is None else f"{100 * value:.1f} %"


_TABLE_METHODS = (
    "pca_t2",
    "pca_q",
    "pca15_t2",
    "pca15_q",
    "dpca_t2",
    "dpca_q",
    "pca_comb_q",
    "pca_vsa_q",
    "wavelet_pca_q",
    "cva_t2s",
    "cva_t2r",
    "cva_q",
    "recommended",
    *CVA_MEWMA_DESIGNS,
)


def _pct2(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.2f} %"


def _delay(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def _curve_table(name: str, points: list[dict[str, Any]]) -> list[str]:
    setting = "confidence" if "confidence" in points[0] else "quantile"
    lines = [
        f"| {name} {setting} | mean FDR (18) | FAR d00_te | FAR 1-160 | "
        "mean delay (18) | mean delay (detected) |",
        "| ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for point in points:
        lines.append(
            f"| {point[setting]} | {format_percent(point['mean_fdr_18'])} | "
            f"{format_percent(point['far_d00_te'])} | "
            f"{format_percent(point['far_first160_mean'])} | "
            f"{_delay(point.get('mean_delay_18'))} | "
            f"{_delay(point.get('mean_delay_detected'))} |"
        )
    return lines


def _markdown(result: dict[str, Any]) -> str:
    methods = result["methods"]
    shown = [m for m in _TABLE_METHODS if m in methods]
    faults = sorted({int(f) for m in methods.values() for f in m["fdr"]})
    lines = [
        "# Tennessee Eastman benchmark (Braatz data)",
        "",
        "Every method is fitted on `d00.dat` only; detection rates (FDR) are the "
        "share of samples 161-960 alarmed, in percent."
        + (
            ""
            if any(e["obtained"] for e in result["published"].values())
            else " Published per-fault figures were not obtained (see the end), "
            "so only our numbers are shown."
        ),
        "",
        "| fault | " + " | ".join(shown) + " |",
        "| --- |" + " ---: |" * len(shown),
    ]
    for fault in faults:
        cells = [f"{100 * methods[m]['fdr'][str(fault)]:.1f}" for m in shown]
        lines.append(f"| {fault} | " + " | ".join(cells) + " |")
    for label, key in (
        ("mean of 18", "mean_fdr_18"),
        ("FAR d00_te", "far_d00_te"),
        ("FAR 1-160", "far_first160_mean"),
    ):
        cells = [
            "-" if methods[m][key] is None else f"{100 * methods[m][key]:.1f}"
            for m in shown
        ]
        lines.append(f"| **{label}** | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"Detection delay (samples of 3 min from the onset to the first of "
        f"{CONSECUTIVE_FOR_DELAY} consecutive alarms; '-' = none). **mean of 18**: "
        f"over the faults other than 3, 9 and 15, a missed fault counted as "
        f"{MISSED_DELAY}; **mean, detected**: the earlier summary, over every fault "
        "file with a detection (15 included when detected):",
        "",
        "| fault | " + " | ".join(shown) + " |",
        "| --- |" + " ---: |" * len(shown),
    ]
    for fault in faults:
        cells = []
        for m in shown:
            value = methods[m]["delay_samples"][str(fault)]
            cells.append("-" if value is None else str(value))
        lines.append(f"| {fault} | " + " | ".join(cells) + " |")
    for label, key in (
        ("mean of 18", "mean_delay_18"),
        ("mean, detected", "mean_delay_detected"),
    ):
        cells = [_delay(methods[m].get(key)) for m in shown]
        lines.append(f"| **{label}** | " + " | ".join(cells) + " |")
    selection = result.get("selection")
    if selection:
        lines += ["", "## Recommended detector: selection", "", selection["rule"], ""]
        for name, fig in selection["figures"].items():
            lines.append(
                f"- {name}: mean FDR (18) {format_percent(fig['mean_fdr_18'])}, "
                f"FAR d00_te "
                f"{_pct2(fig['far_d00_te'])}, FAR 1-160 "
                f"{_pct2(fig['far_first160_mean'])}, "
                f"mean delay (18) {_delay(fig['mean_delay_18'])}"
            )
        for check, passed in selection["checks"].items():
            lines.append(f"- cva_mewma: {check}: {'yes' if passed else 'no'}")
        lines += [
            "",
            f"**Recommended: {selection['recommended']}.** Designs meeting all "
            f"targets (FDR >= 94 %, both FAR <= 1 %, mean delay (18) < 20): "
            f"{', '.join(selection['delay_target_met_by']) or 'none'}.",
        ]
        for name, (_, role) in CVA_MEWMA_DESIGNS.items():
            if name in methods:
                lines.append(f"- `{name}`: {role}.")
    bound = result.get("delay_bound")
    if bound:
        best = bound["best_delay"]
        lines += [
            "",
            "## Why a mean delay below 20 samples is not reached at <= 1 % false "
            "alarms",
            "",
            f"Per fault, the smallest delay of any of the {bound['n_designs']} designs "
            "and swept limits here with FAR d00_te <= 1 % and FAR 1-160 <= 1 % (no "
            "single detector reaches all of them):",
            "",
            "| fault | " + " | ".join(best) + " | mean |",
            "| --- |" + " ---: |" * (len(best) + 1),
            "| best delay | "
            + " | ".join(str(v) for v in best.values())
            + f" | {bound['mean_delay_18']:.1f} |",
            "",
            "Faults " + ", ".join(map(str, bound["slow_faults"])) + " alone add "
            f"{bound['slow_faults_share_of_mean']:.1f} samples to the mean of 18.",
        ]
    lines += ["", "## Published figures", ""]
    for source, entry in result["published"].items():
        if entry["obtained"]:
            lines.append(
                f"- {source}: {entry['citation']} (read at {entry['found_at']})."
            )
        else:
            lines.append(
                f"- {source}: **not obtained**; no published number is shown "
                f"beside ours. {entry['notes']} Source: {entry['citation']}"
            )
    if result.get("tradeoff"):
        lines += ["", "## Trade-off (calibration quantile / confidence swept)", ""]
        for name, points in result["tradeoff"].items():
            lines += [*_curve_table(name, points), ""]
    lines += ["", "Faults: " + "; ".join(f"{f} {TEP_FAULTS[f]}" for f in faults), ""]
    return "\n".join(lines)


def _fdr_chart(result: dict[str, Any]):
    import matplotlib.pyplot as plt

    methods = result["methods"]
    shown = [
        m
        for m in ("pca_t2", "pca_q", "dpca_q", "cva_t2r", "recommended")
        if m in methods
    ]
    faults = sorted({int(f) for m in methods.values() for f in m["fdr"]})
    fig, ax = plt.subplots(figsize=(11, 4))
    width = 0.8 / max(len(shown), 1)
    x = np.arange(len(faults))
    for i, name in enumerate(shown):
        ax.bar(
            x + (i - (len(shown) - 1) / 2) * width,
            [100 * methods[name]["fdr"][str(f)] for f in faults],
            width,
            label=name,
        )
    ax.set_xticks(x, [str(f) for f in faults])
    ax.set_xlabel("fault")
    ax.set_ylabel("detection rate [%]")
    ax.set_ylim(0, 105)
    ax.set_title("Tennessee Eastman: detection rate per fault (fitted on d00.dat)")
    ax.legend(ncols=len(shown), fontsize=8, loc="lower right")
    return fig


def _tradeoff_chart(result: dict[str, Any]):
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.5))
    curves = result["tradeoff"]
    markers = {
        "recommended": "o",
        "pca_q": "s",
        "cva_mewma": "^",
        "cva_ma_mewma": "v",
        "cva_mewma_states": "D",
    }
    for number, (name, points) in enumerate(curves.items()):
        style = {"marker": markers.get(name, "x"), "color": f"C{number}", "label": name}
        left.plot(
            [100 * p["far_d00_te"] for p in points],
            [100 * p["mean_fdr_18"] for p in points],
            **style,
        )
        if name != "pca_q":
            right.plot(
                [100 * p["far_first160_mean"] for p in points],
                [p["mean_delay_18"] for p in points],
                **style,
            )
    left.axvline(1.0, color="grey", linestyle=":", linewidth=1)
    left.axhline(94.0, color="grey", linestyle=":", linewidth=1)
    left.set_xlabel("false alarm rate on d00_te [%]")
    left.set_ylabel("mean detection rate, 18 faults [%]")
    left.set_title("Detection vs false alarms")
    left.legend(fontsize=8)
    right.axvline(1.0, color="grey", linestyle=":", linewidth=1)
    right.axhline(20.0, color="grey", linestyle=":", linewidth=1)
    right.set_xlabel("false alarm rate, samples 1-160 [%]")
    right.set_ylabel(f"mean delay, 18 faults [samples; missed = {MISSED_DELAY}]")
    right.set_title("Delay vs false alarms (calibration quantile swept)")
    right.legend(fontsize=8)
    fig.tight_layout()
    return fig


def write_outputs(
    result: dict[str, Any], out: str | Path, *, html: bool = True
) -> list[Path]:
    """Write ``tep.json``, ``tep.md``, two PNG charts and (optionally) ``tep.html``.

    Parameters
    ----------
    result : dict
        Output of :func:`run_benchmark`.
    out : str or Path
        Output folder (created).
    html : bool
        Also write a self-contained HTML report.

    Returns
    -------
    list of Path
        The files written.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    path = folder / "tep.json"
    path.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    written.append(path)
    markdown = _markdown(result)
    path = folder / "tep.md"
    path.write_text(markdown, encoding="utf-8")
    written.append(path)
    figures = [("tep_fdr.png", _fdr_chart(result))]
    if result.get("tradeoff"):
        figures.append(("tep_tradeoff.png", _tradeoff_chart(result)))
    for name, fig in figures:
        path = folder / name
        fig.savefig(path, dpi=110, bbox_inches="tight")
        written.append(path)
    if html:
        from ..report import HtmlReport

        report = HtmlReport("Tennessee Eastman benchmark", subtitle="fitted on d00.dat")
        methods = result["methods"]
        table = pd.DataFrame(
            {
                name: {
                    **{f"fault {k}": v for k, v in m["fdr"].items()},
                    "mean of 18": m["mean_fdr_18"],
                    "FAR d00_te": m["far_d00_te"],
                    "FAR 1-160": m["far_first160_mean"],
                }
                for name, m in methods.items()
            }
        )
        report.add_heading("Detection and false-alarm rates")
        report.add_table(table, caption="Rates as fractions.", float_format=".3f")
        delays = pd.DataFrame(
            {
                name: {
                    **{
                        f"fault {k}": np.nan if v is None else v
                        for k, v in m["delay_samples"].items()
                    },
                    "mean of 18": m["mean_delay_18"],
                    "mean, detected": m["mean_delay_detected"],
                }
                for name, m in methods.items()
            }
        )
        report.add_heading("Detection delay")
        report.add_table(
            delays,
            caption=f"Samples from the onset to the first of {CONSECUTIVE_FOR_DELAY} "
            f"consecutive alarms (NaN: none). Mean of 18: a missed fault counts "
            f"{MISSED_DELAY}; mean, detected: over every fault file with a detection.",
            float_format=".1f",
        )
        if result.get("selection"):
            report.add_heading("Recommended detector: selection")
            report.add_paragraph(
                result["selection"]["rule"]
                + f" Outcome: {result['selection']['recommended']}."
            )
        if result.get("tradeoff"):
            rows = []
            for name, points in result["tradeoff"].items():
                for p in points:
                    rows.append(
                        {
                            "design": name,
                            "setting": p.get("quantile", p.get("confidence")),
                            "mean FDR (18)": p["mean_fdr_18"],
                            "FAR d00_te": p["far_d00_te"],
                            "FAR 1-160": p["far_first160_mean"],
                            "mean delay (18)": p["mean_delay_18"],
                            "mean delay (detected)": p["mean_delay_detected"],
                        }
                    )
            report.add_heading("Trade-off")
            report.add_table(
                pd.DataFrame(rows),
                caption="Calibration quantile (PCA Q: confidence) swept; rates as "
                "fractions.",
                float_format=".3f",
            )
        for name, fig in figures:
            report.add_figure(fig, caption=name, close=False)
        path = report.write(folder / "tep.html")
        written.append(Path(path))
    for _, fig in figures:
        plt.close(fig)
    return written
