"""Selection of a default detector by its worst source (issue 24, item 4).

``python -m faultwatch.studies.select [--out DIR] [--quick] [--skab DIR]``
evaluates every setting of :func:`faultwatch.studies.candidates.candidate_grid`
on several sources **separately**:

``skab-valve1``, ``skab-valve2``
    SKAB's labelled files of each folder, the leaderboard protocol (each file:
    first 400 rows train, the rest is scored), pooled by the project's scorer
    :func:`faultwatch.studies.skab.score_predictions`: F1, FAR %, NAB standard.
``skab-anomaly-free``
    ``anomaly-free.csv``: the first 400 rows train, the 2.5 h rest is normal
    running; ``alarm_events`` counts the alarms raised (rising edges of the
    alarm), ``alarmed_share_pct`` the share of alarmed rows.
``injected-skab``, ``injected-tep``
    Faults injected into real normal running (:mod:`faultwatch.studies.inject`):
    ``anomaly-free.csv`` and the Tennessee Eastman ``d00`` runs. One fit per
    candidate on the shared training rows, then each case is one stream.
    ``missed_share``: cases with no alarm on any labelled row; ``far``: alarmed
    share (%) of the unlabelled test rows, pooled over the cases.

The per-source targets (:data:`TARGETS`) and the rule (:data:`SELECTION_RULE`)
were written before any candidate was evaluated on these sources. A
candidate meets a source if it meets every target of that source; it is
*eligible* if it meets every source. Each target's **margin** is its relative
distance to the bar (positive: met), ``(value - bar) / |bar|`` for ``>`` and
``(bar - value) / |bar|`` for ``<``/``<=``; a source's margin is its smallest
target margin, a candidate's **worst-source margin** the smallest over the
sources. The choice is the eligible candidate with the largest worst-source
margin; with no eligible candidate nothing is chosen, and the best worst-source
margin is reported as such. A pooled average plays no part.

``--held-out`` scores the given candidates once on the held-out set
(:data:`HELD_OUT_SEED`, :data:`HELD_OUT_SIZES_SD` and
:data:`faultwatch.studies.inject.HELD_OUT_KINDS` on both recordings), which
no decision saw; ``--round2`` runs only
:func:`faultwatch.studies.candidates.round_two_grid`; ``--candidates a,b``
names the settings to run.

May import: NumPy, pandas, :mod:`faultwatch.exceptions`,
:mod:`faultwatch.studies.skab`, :mod:`faultwatch.studies.inject`,
:mod:`faultwatch.studies.candidates`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..exceptions import DataError
from . import inject
from .candidates import (
    Candidate,
    candidate_grid,
    round_four_grid,
    round_three_grid,
    round_two_grid,
)
from .skab import TRAIN_ROWS, discover_skab, score_predictions

#: The later rounds' grids by number (``--round N``); each starts with the
#: default.
ROUNDS = {2: round_two_grid, 3: round_three_grid, 4: round_four_grid}

__all__ = [
    "HELD_OUT_SEED",
    "HELD_OUT_SIZES_SD",
    "HELD_OUT_TARGETS",
    "MERGE_GAP_ROWS",
    "SEED",
    "SELECTION_RULE",
    "SOURCES",
    "TARGETS",
    "alarm_events",
    "evaluate_injected",
    "evaluate_long_normal",
    "evaluate_skab_files",
    "main",
    "markdown_tables",
    "merged_alarm_events",
    "run_selection",
    "select_by_worst_source",
    "source_margin",
    "target_margin",
]

#: Per-source targets ``metric -> (sign, bar)``, fixed before looking.
TARGETS: dict[str, dict[str, tuple[str, float]]] = {
    "skab-valve1": {"f1": (">", 0.80), "far": ("<", 10.0), "nab_standard": (">", 30.0)},
    "skab-valve2": {"f1": (">", 0.80), "far": ("<", 10.0), "nab_standard": (">", 30.0)},
    "skab-anomaly-free": {"alarm_events": ("<=", 3.0)},
    "injected-skab": {"missed_share": ("<=", 0.05), "far": ("<", 5.0)},
    "injected-tep": {"missed_share": ("<=", 0.05), "far": ("<", 5.0)},
}

#: The sources, in table order.
SOURCES = tuple(TARGETS)

#: The selection rule, fixed before looking.
SELECTION_RULE = (
    "a candidate must meet every target of every source; among those, the "
    "largest worst-source margin (relative distance to the bar) wins"
)

#: Information only (not a target): alarms closer than this are merged in
#: ``alarm_events_merged``.
MERGE_GAP_ROWS = 60

#: Seed of the injected faults.
SEED = 24

#: The held-out set (docs/selection.md, fixed before round 2 ran): a fresh
#: seed, sizes not in the grid and the kinds the grid never injects.
HELD_OUT_SEED = 2407

#: Fault sizes of the held-out set (sd).
HELD_OUT_SIZES_SD = (3.0, 6.0)

#: Held-out sources and their targets (those of the injected sources).
HELD_OUT_TARGETS: dict[str, dict[str, tuple[str, float]]] = {
    "held-out-skab": dict(TARGETS["injected-skab"]),
    "held-out-tep": dict(TARGETS["injected-tep"]),
}

#: Round 3's fresh injected set (fixed before round 3 ran; the round-2
#: held-out set was reported once, so it is no longer held out): another seed
#: and sizes, every kind.
FRESH_SEED = 3103

#: Fault sizes of round 3's fresh set (sd).
FRESH_SIZES_SD = (2.5, 5.0)

#: Round 3's fall-back rule, fixed before it ran: used only when no candidate
#: meets every source.
FALLBACK_RULE = (
    "when no candidate meets every source, a candidate replaces the default "
    "only if it meets every source the default meets and has a larger "
    "worst-source margin"
)

#: The data folder used when ``--skab`` is not given (the repository's sibling).
DEFAULT_SKAB = Path(__file__).resolve().parents[4] / "shared" / "skab"


# ---------------------------------------------------------------------------
# the rule
# ---------------------------------------------------------------------------
def target_margin(value: float | None, sign: str, bar: float) -> float:
    """Relative distance of ``value`` to its bar: positive when it is met.

    Parameters
    ----------
    value : float or None
        The measured value (None or NaN: not measured, ``-inf``).
    sign : {">", "<", "<="}
    bar : float

    Returns
    -------
    float
    """
    if value is None or not math.isfinite(float(value)):
        return -math.inf
    scale = abs(bar) if bar else 1.0
    if sign == ">":
        return (float(value) - bar) / scale
    if sign in ("<", "<="):
        return (bar - float(value)) / scale
    raise DataError(f"unknown target sign {sign!r}.")


def _meets(value: float | None, sign: str, bar: float) -> bool:
    if value is None or not math.isfinite(float(value)):
        return False
    value = float(value)
    return {">": value > bar, "<": value < bar, "<=": value <= bar}[sign]


def source_margin(
    metrics: Mapping[str, Any], targets: Mapping[str, tuple[str, float]]
) -> tuple[bool, float]:
    """Does a candidate meet one source's targets, and by what margin.

    Parameters
    ----------
    metrics : mapping
        The source's measured metrics.
    targets : mapping of metric -> (sign, bar)

    Returns
    -------
    (bool, float)
        Every target met; the smallest target margin.
    """
    meets = all(_meets(metrics.get(k), s, b) for k, (s, b) in targets.items())
    margin = min(target_margin(metrics.get(k), s, b) for k, (s, b) in targets.items())
    return meets, margin


def select_by_worst_source(
    table: Mapping[str, Mapping[str, Mapping[str, Any]]],
    targets: Mapping[str, Mapping[str, tuple[str, float]]] = TARGETS,
    default: str = "drift",
) -> dict[str, Any]:
    """Apply :data:`SELECTION_RULE` (and :data:`FALLBACK_RULE`) to a
    candidate x source table of metrics.

    Parameters
    ----------
    table : mapping
        ``candidate -> source -> metrics``.
    targets : mapping, default :data:`TARGETS`
        ``source -> metric -> (sign, bar)``; every source named here is needed.
    default : str, default "drift"
        The current default's name in ``table``, for :data:`FALLBACK_RULE`.

    Returns
    -------
    dict
        ``candidates`` (per candidate: ``meets`` per source, ``margins`` per
        source, ``meets_all``, ``worst_margin``, ``worst_source``,
        ``sources_met``), ``chosen`` (a name or None), ``best_worst`` (the
        candidate with the largest worst-source margin, eligible or not),
        ``fallback`` (with no eligible candidate: the one
        :data:`FALLBACK_RULE` picks, or None; None when one is eligible),
        ``rule`` and ``fallback_rule``.
    """
    rows: dict[str, Any] = {}
    for name, by_source in table.items():
        meets, margins = {}, {}
        for source, source_targets in targets.items():
            ok, margin = source_margin(by_source.get(source, {}), source_targets)
            meets[source], margins[source] = ok, margin
        worst = min(margins, key=lambda s: margins[s])
        rows[name] = {
            "meets": meets,
            "margins": margins,
            "meets_all": all(meets.values()),
            "sources_met": sum(meets.values()),
            "worst_margin": margins[worst],
            "worst_source": worst,
        }
    eligible = [n for n, r in rows.items() if r["meets_all"]]
    chosen = max(eligible, key=lambda n: rows[n]["worst_margin"]) if eligible else None
    best_worst = max(rows, key=lambda n: rows[n]["worst_margin"]) if rows else None
    fallback = None
    if chosen is None and default in rows:
        base = rows[default]
        kept = [
            n
            for n, r in rows.items()
            if n != default
            and all(r["meets"][s] for s, ok in base["meets"].items() if ok)
            and r["worst_margin"] > base["worst_margin"]
        ]
        fallback = max(kept, key=lambda n: rows[n]["worst_margin"]) if kept else None
    return {
        "candidates": rows,
        "chosen": chosen,
        "best_worst": best_worst,
        "fallback": fallback,
        "rule": SELECTION_RULE,
        "fallback_rule": FALLBACK_RULE,
    }


# ---------------------------------------------------------------------------
# the sources
# ---------------------------------------------------------------------------
def alarm_events(alarm: np.ndarray) -> int:
    """Alarms raised: rising edges of a 0/1 alarm (a first row alarmed counts)."""
    a = np.asarray(alarm, dtype=np.int64)
    if a.size == 0:
        return 0
    return int(a[0] + np.sum(np.diff(a) == 1))


def merged_alarm_events(alarm: np.ndarray, gap: int = MERGE_GAP_ROWS) -> int:
    """Alarms raised when alarms less than ``gap`` rows apart count as one."""
    starts = np.flatnonzero(np.diff(np.asarray(alarm, dtype=np.int64), prepend=0) == 1)
    ends = np.flatnonzero(np.diff(np.asarray(alarm, dtype=np.int64), append=0) == -1)
    if starts.size == 0:
        return 0
    return int(1 + np.sum(starts[1:] - ends[:-1] > gap))


def evaluate_skab_files(candidate: Candidate, files: Sequence[Any]) -> dict[str, Any]:
    """SKAB's leaderboard protocol on some files, pooled by the project's scorer.

    Parameters
    ----------
    candidate : Candidate
    files : sequence of faultwatch.studies.skab.SkabFile

    Returns
    -------
    dict
        :func:`faultwatch.studies.skab.score_predictions` output and
        ``new_state_events``.
    """
    truths, alarms, new_states = [], [], 0
    for f in files:
        sensors = f.sensors
        fitted = candidate.fit(sensors.iloc[:TRAIN_ROWS])
        alarm = fitted.alarm(sensors)[TRAIN_ROWS:]
        truth = f.frame.iloc[TRAIN_ROWS:]
        truths.append(truth)
        alarms.append(pd.Series(alarm.astype(np.int64), index=truth.index))
        new_states += len(fitted.last_events)
    out = score_predictions(truths, alarms)
    out["new_state_events"] = new_states
    return out


def evaluate_long_normal(candidate: Candidate, frame: pd.DataFrame) -> dict[str, Any]:
    """Alarms on a long normal recording (training rows first).

    Parameters
    ----------
    candidate : Candidate
    frame : DataFrame
        Sensors; the first :data:`~faultwatch.studies.skab.TRAIN_ROWS` train.

    Returns
    -------
    dict
        ``alarm_events``, ``alarm_events_merged`` (information: alarms
        less than :data:`MERGE_GAP_ROWS` apart merged), ``alarmed_share_pct``,
        ``test_rows``, ``hours``,
        ``new_state_events`` and ``drifted`` (tags named by those events).
    """
    fitted = candidate.fit(frame.iloc[:TRAIN_ROWS])
    alarm = fitted.alarm(frame)[TRAIN_ROWS:]
    span = frame.index[-1] - frame.index[TRAIN_ROWS]
    drifted: dict[str, int] = {}
    for event in fitted.last_events:
        for tag in event["drifted"]:
            drifted[tag] = drifted.get(tag, 0) + 1
    return {
        "alarm_events": alarm_events(alarm),
        "alarm_events_merged": merged_alarm_events(alarm),
        "alarmed_share_pct": 100.0 * float(alarm.mean()),
        "test_rows": int(alarm.size),
        "hours": float(pd.Timedelta(span).total_seconds() / 3600.0),
        "new_state_events": len(fitted.last_events),
        "drifted": drifted,
    }


def evaluate_injected(
    candidate: Candidate, cases: Sequence[inject.FaultCase]
) -> dict[str, Any]:
    """Detection and false alarms on injected cases that share their training rows.

    Parameters
    ----------
    candidate : Candidate
    cases : sequence of FaultCase
        From :func:`faultwatch.studies.inject.fault_cases` on one recording.

    Returns
    -------
    dict
        ``cases``, ``missed``, ``missed_share``, ``far`` (%), ``mean_delay_rows``
        (first alarmed labelled row after the onset, detected cases),
        ``missed_by_kind``, ``far_by_kind`` and ``new_state_events``.
    """
    if not cases:
        raise DataError("no injected cases.")
    train_rows = cases[0].description["train_rows"]
    fitted = candidate.fit(cases[0].frame.iloc[:train_rows])
    missed, delays, new_states = 0, [], 0
    false_rows, normal_rows = 0, 0
    by_kind: dict[str, dict[str, float]] = {}
    for frame, labels, description in cases:
        alarm = fitted.alarm(frame)[train_rows:]
        labelled = labels.to_numpy()[train_rows:] == 1
        hits = np.flatnonzero(alarm & labelled)
        detected = hits.size > 0
        kind = by_kind.setdefault(
            description["kind"], {"cases": 0, "missed": 0, "fp": 0, "normal": 0}
        )
        kind["cases"] += 1
        if detected:
            delays.append(int(hits[0] - np.flatnonzero(labelled)[0]))
        else:
            missed += 1
            kind["missed"] += 1
        fp, normal = int(np.sum(alarm & ~labelled)), int(np.sum(~labelled))
        false_rows += fp
        normal_rows += normal
        kind["fp"] += fp
        kind["normal"] += normal
        new_states += len(fitted.last_events)
    return {
        "cases": len(cases),
        "missed": missed,
        "missed_share": missed / len(cases),
        "far": 100.0 * false_rows / normal_rows if normal_rows else math.nan,
        "mean_delay_rows": float(np.mean(delays)) if delays else math.nan,
        "missed_by_kind": {k: int(v["missed"]) for k, v in by_kind.items()},
        "far_by_kind": {
            k: 100.0 * v["fp"] / v["normal"] if v["normal"] else math.nan
            for k, v in by_kind.items()
        },
        "new_state_events": new_states,
    }


def _sources(skab_dir: Path, quick: bool) -> dict[str, Any]:
    """The data of every source (read once)."""
    files = discover_skab(skab_dir)
    normal = inject.skab_normal_recording(
        skab_dir / "anomaly-free" / "anomaly-free.csv"
    )
    tep = inject.tep_normal_recording()
    sizes = (4.0,) if quick else inject.SIZES_SD
    tep_tags = list(tep.columns[::4]) if quick else list(tep.columns)
    return {
        "skab-valve1": [f for f in files if f.group == "valve1"],
        "skab-valve2": [f for f in files if f.group == "valve2"],
        "skab-anomaly-free": normal,
        "injected-skab": inject.fault_cases(
            normal, inject.SKAB_LAYOUT, sizes=sizes, seed=SEED, source="skab"
        ),
        "injected-tep": inject.fault_cases(
            tep, inject.TEP_LAYOUT, tags=tep_tags, sizes=sizes, seed=SEED, source="tep"
        ),
    }


def _held_out_sources(
    skab_dir: Path,
    seed: int = HELD_OUT_SEED,
    sizes: Sequence[float] = HELD_OUT_SIZES_SD,
) -> dict[str, Any]:
    """The held-out injected cases (:data:`HELD_OUT_SEED` and its sizes, or
    round 3's fresh :data:`FRESH_SEED` and sizes; every kind)."""
    normal = inject.skab_normal_recording(
        skab_dir / "anomaly-free" / "anomaly-free.csv"
    )
    tep = inject.tep_normal_recording()
    kinds = inject.ALL_KINDS
    return {
        "held-out-skab": inject.fault_cases(
            normal,
            inject.SKAB_LAYOUT,
            kinds=kinds,
            sizes=sizes,
            seed=seed,
            source="skab",
        ),
        "held-out-tep": inject.fault_cases(
            tep,
            inject.TEP_LAYOUT,
            kinds=kinds,
            sizes=sizes,
            seed=seed,
            source="tep",
        ),
    }


def run_selection(
    skab_dir: str | Path = DEFAULT_SKAB,
    *,
    quick: bool = False,
    candidates: Sequence[Candidate] | None = None,
    progress: Any = None,
    held_out: bool = False,
    fresh: bool = False,
) -> dict[str, Any]:
    """Evaluate the grid on every source and apply the worst-source rule.

    Parameters
    ----------
    skab_dir : str or Path
        SKAB data folder with ``valve1/``, ``valve2/`` and ``anomaly-free/``.
    quick : bool, default False
        Smaller grid and fewer injected cases (one size; every 4th TEP tag).
    candidates : sequence of Candidate, optional
        Default :func:`candidate_grid` (``quick``).
    progress : file-like, optional
        Where to print one line per candidate and source.
    held_out : bool, default False
        Score the held-out sources (:data:`HELD_OUT_TARGETS`) instead of the
        development ones; report once, at the end.
    fresh : bool, default False
        With ``held_out``: round 3's fresh set (:data:`FRESH_SEED`,
        :data:`FRESH_SIZES_SD`) instead of round 2's.

    Returns
    -------
    dict
        ``table`` (candidate -> source -> metrics), ``selection``
        (:func:`select_by_worst_source`), ``targets``, ``candidates`` (their
        settings), ``sources`` (what each holds), ``quick``, ``seconds``.
    """
    started = time.perf_counter()
    skab_dir = Path(skab_dir)
    grid = list(candidate_grid(quick) if candidates is None else candidates)
    targets = HELD_OUT_TARGETS if held_out else TARGETS
    if held_out and fresh:
        data = _held_out_sources(skab_dir, FRESH_SEED, FRESH_SIZES_SD)
    elif held_out:
        data = _held_out_sources(skab_dir)
    else:
        data = _sources(skab_dir, quick)
    table: dict[str, dict[str, Any]] = {}
    for candidate in grid:
        table[candidate.name] = {}
        for source in targets:
            t0 = time.perf_counter()
            if source.startswith("skab-valve"):
                metrics = evaluate_skab_files(candidate, data[source])
            elif source == "skab-anomaly-free":
                metrics = evaluate_long_normal(candidate, data[source])
            else:
                metrics = evaluate_injected(candidate, data[source])
            metrics["seconds"] = time.perf_counter() - t0
            table[candidate.name][source] = metrics
            if progress is not None:
                shown = {k: metrics.get(k) for k in targets[source]}
                print(
                    f"{candidate.name:32s} {source:18s} "
                    + " ".join(f"{k}={_fmt(v)}" for k, v in shown.items())
                    + f" ({metrics['seconds']:.0f} s)",
                    file=progress,
                    flush=True,
                )
    described = {
        source: (
            f"{len(value)} files, leaderboard protocol"
            if source.startswith("skab-valve")
            else f"{len(value) - TRAIN_ROWS} test rows"
            if source == "skab-anomaly-free"
            else f"{len(value)} cases on "
            + ("anomaly-free.csv" if source.endswith("skab") else "TEP d00")
        )
        for source, value in data.items()
    }
    return _clean(
        {
            "table": table,
            "selection": select_by_worst_source(table, targets),
            "targets": {
                s: {k: {"sign": g, "bar": b} for k, (g, b) in t.items()}
                for s, t in targets.items()
            },
            "candidates": [
                {
                    "name": c.name,
                    "method": c.method,
                    "params": dict(c.params),
                    "new_state": None if c.new_state is None else dict(c.new_state),
                    "note": c.note,
                }
                for c in grid
            ],
            "sources": described,
            "seed": (FRESH_SEED if fresh else HELD_OUT_SEED) if held_out else SEED,
            "held_out": held_out,
            "quick": quick,
            "seconds": time.perf_counter() - started,
        }
    )


# ---------------------------------------------------------------------------
# tables
# ---------------------------------------------------------------------------
_COLUMNS: dict[str, tuple[str, ...]] = {
    "skab-valve1": ("f1", "far", "mar", "nab_standard", "false_cp", "new_state_events"),
    "skab-valve2": ("f1", "far", "mar", "nab_standard", "false_cp", "new_state_events"),
    "skab-anomaly-free": (
        "alarm_events",
        "alarm_events_merged",
        "alarmed_share_pct",
        "new_state_events",
    ),
    "injected-skab": ("cases", "missed", "missed_share", "far", "mean_delay_rows"),
    "injected-tep": ("cases", "missed", "missed_share", "far", "mean_delay_rows"),
    "held-out-skab": ("cases", "missed", "missed_share", "far", "mean_delay_rows"),
    "held-out-tep": ("cases", "missed", "missed_share", "far", "mean_delay_rows"),
}


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return "-"
        return f"{value:.3f}" if abs(value) < 10 else f"{value:.1f}"
    return str(value)


def _clean(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, float | np.floating):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, pd.Timestamp):
        return value.isoformat()
    return value


def _markdown(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def markdown_tables(result: Mapping[str, Any]) -> dict[str, str]:
    """One markdown table per source and the final table.

    Parameters
    ----------
    result : mapping
        :func:`run_selection` output.

    Returns
    -------
    dict of str
        ``source -> table`` and ``final``.
    """
    selection = result["selection"]["candidates"]
    sources = list(result["targets"])
    out = {}
    for source in sources:
        columns = _COLUMNS[source]
        targets = ", ".join(
            f"{k} {t['sign']} {t['bar']:g}"
            for k, t in result["targets"][source].items()
        )
        rows = [
            [
                name,
                *(metrics[source].get(c) for c in columns),
                selection[name]["meets"][source],
            ]
            for name, metrics in result["table"].items()
        ]
        out[source] = (
            f"### {source} ({result['sources'][source]}; target {targets})\n\n"
            + _markdown(["candidate", *columns, "meets"], rows)
        )
    rows = [
        [
            name,
            *(row["margins"][s] for s in sources),
            row["sources_met"],
            row["worst_source"],
            row["worst_margin"],
            row["meets_all"],
        ]
        for name, row in selection.items()
    ]
    chosen = result["selection"]["chosen"]
    fallback = result["selection"].get("fallback")
    closing = (
        f"chosen: **{chosen}**"
        if chosen
        else "chosen: none (no candidate meets every source); best worst-source "
        f"margin: {result['selection']['best_worst']}; fall-back rule "
        f"({FALLBACK_RULE}): " + (f"**{fallback}**" if fallback else "none")
    )
    out["final"] = (
        "### final: margin per source (relative distance to the bar, > 0 met)\n\n"
        + _markdown(
            [
                "candidate",
                *sources,
                "sources met",
                "worst source",
                "worst margin",
                "all",
            ],
            rows,
        )
        + f"\n\nRule: {SELECTION_RULE}. {closing}."
    )
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m faultwatch.studies.select``: run the selection, print, write."""
    parser = argparse.ArgumentParser(
        prog="python -m faultwatch.studies.select",
        description="Evaluate the candidate grid per source and select by the worst.",
    )
    parser.add_argument("--out", type=Path, default=None, help="write tables here")
    parser.add_argument("--quick", action="store_true", help="smaller grid and data")
    parser.add_argument("--skab", type=Path, default=DEFAULT_SKAB, help="SKAB folder")
    parser.add_argument(
        "--candidates",
        default=None,
        help="comma-separated candidate names (default: the whole grid)",
    )
    parser.add_argument(
        "--round2",
        action="store_true",
        help="only the default and the round-2 candidates (the same as --round 2)",
    )
    parser.add_argument(
        "--round",
        type=int,
        choices=sorted(ROUNDS),
        default=None,
        help="only the default and round N's candidates (round_two_grid, "
        "round_three_grid, round_four_grid)",
    )
    parser.add_argument(
        "--held-out",
        action="store_true",
        help="score the held-out injected sources (report once, at the end)",
    )
    parser.add_argument(
        "--fresh",
        action="store_true",
        help="with --held-out: round 3's fresh set (seed 3103, 2.5 and 5 sd)",
    )
    args = parser.parse_args(argv)
    number = 2 if args.round2 else args.round
    grid = candidate_grid(args.quick) if number is None else ROUNDS[number]()
    if args.candidates:
        names = args.candidates.split(",")
        everything = [*candidate_grid(False)] + [
            c for make in ROUNDS.values() for c in make()
        ]
        known = {c.name: c for c in everything}
        unknown = [n for n in names if n not in known]
        if unknown:
            parser.error(f"unknown candidate(s) {unknown}; known: {list(known)}")
        grid = [known[n] for n in names]
    result = run_selection(
        args.skab,
        quick=args.quick,
        candidates=grid,
        progress=sys.stderr,
        held_out=args.held_out,
        fresh=args.fresh,
    )
    tables = markdown_tables(result)
    text = "\n\n".join(tables[s] for s in (*result["targets"], "final")) + "\n"
    print(text)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "selection.md").write_text(text, encoding="utf-8")
        (args.out / "selection.json").write_text(
            json.dumps(result, indent=2, default=str) + "\n", encoding="utf-8"
        )
        print(f"wrote {args.out / 'selection.md'} and selection.json", file=sys.stderr)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
