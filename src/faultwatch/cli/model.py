"""``faultwatch fit``, ``faultwatch monitor`` and ``faultwatch contributions``.

Holds the argument parsers (:func:`add_parser`) and the handlers of the three
model commands: learn a model of normal operation (PCA, out of core, or the
residual detector), score data against a saved model, and rank the variables
to blame.

May import: the standard library and :mod:`faultwatch.cli._common` at module
level; the faultwatch library (``io``, ``monitor``, ``residual``, ``streaming``,
``alarms``, ``contributions``, ``plotting``, ``wavelets``, ``exceptions``),
numpy and pandas only inside the handlers, so that building the parser stays
cheap. Nothing in the library imports this module.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..exceptions import DataError
from ._common import (
    add_scoring_options,
    add_table_options,
    detector_params,
    parse_components,
    parse_param,
    parse_rows,
    read_with_options,
    save_figure,
    split_names,
)
from .scale import add_engine_options, check_engine_options

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["add_parser"]


#: The detector ``fit`` chooses when ``--method`` is not given, with and without
#: ``--commands`` (see docs/detector.md for how each default was chosen).
DEFAULT_METHOD_WITH_COMMANDS = "kalman"
DEFAULT_METHOD_WITHOUT_COMMANDS = "drift"


def _cmd_fit(args: argparse.Namespace) -> int:
    import sys

    from .._base import detector_for_method
    from ..io import save_model
    from ..operating import OperatingReference

    check_engine_options(args)
    if getattr(args, "report", None) and (args.engine == "dask" or args.out_of_core):
        raise DataError(
            "--report is not available with --engine dask or --out-of-core."
        )
    if args.nan_policy == "auto" and (args.engine == "dask" or args.out_of_core):
        # no split into runs there: PCA out of core drops the rows, dask stops
        args.nan_policy = "drop" if args.out_of_core else "error"
    if args.engine == "dask":
        from .scale import fit_with_dask

        return fit_with_dask(args)
    commands = split_names(args.commands)
    default = (
        DEFAULT_METHOD_WITH_COMMANDS if commands else DEFAULT_METHOD_WITHOUT_COMMANDS
    )
    method = args.method or default
    cls = detector_for_method(method)
    excluded = split_names(args.exclude)
    labels = [] if args.keep_labels else _label_columns(args, excluded + commands)
    excluded += labels
    params = detector_params(args, cls, commands)
    if args.out_of_core:
        if method != "pca":
            raise DataError("--out-of-core fits PCA only (from merged moments).")
        return _fit_out_of_core(args, excluded, params)
    tables, silent = _read_runs(args, excluded, commands)
    runs = [t.data for t in tables]
    dropped: list[str] = []
    if args.drop_constant:
        dropped = _constant_columns(runs)
        runs = [run.drop(columns=dropped) for run in runs]
    denoiser = None
    quality_runs = list(runs)
    complete = None
    if args.nan_policy == "auto":
        complete = _complete_runs(args, tables, runs, cls)
        runs = complete.runs
    if args.denoise:
        from ..wavelets import CausalWaveletDenoiser, WaveletDenoiser

        kind = CausalWaveletDenoiser if args.denoise == "causal" else WaveletDenoiser
        denoiser = kind(wavelet=args.wavelet, level=args.wavelet_level)
        denoiser.fit(runs[0] if len(runs) == 1 else _pooled(runs))
        runs = [denoiser.transform(run) for run in runs]
    try:
        detector = cls(**params).fit(runs if len(runs) > 1 else runs[0])
    except DataError as error:
        if not complete:
            raise
        why = f"; {method} refuses them: {error}"
        raise _too_little_left(complete, args.train, why) from None
    if silent:
        print(f"faultwatch fit: {silent.note()}", file=sys.stderr)
    if complete:
        print(f"faultwatch fit: {complete.note()}", file=sys.stderr)
    n_rows = int(sum(len(run) for run in runs))
    # dead and frozen tags are remembered as constant, mostly empty ones as excluded
    constant = [*silent.dead, *silent.frozen, *dropped]
    excluded += list(silent.sparse)
    reading = _training_reading(args, tables, quality_runs, excluded, constant)
    if silent:
        reading.update(silent.to_reading())
    if complete:
        reading["incomplete_rows"] = complete.reading()
    operating = OperatingReference.from_training(runs)
    if operating is not None:
        reading["operating"] = operating.to_dict()
    save_model(
        args.output,
        detector,
        denoiser=denoiser,
        time_column=tables[0].time_name,
        metadata={
            "method": method,
            "train_files": [str(p) for p in args.train],
            "train_rows": n_rows,
            "dropped_constant": constant,
            "excluded_columns": excluded,
            "dropped_nan_rows": complete.left_out
            if complete
            else sum(t.dropped_rows for t in tables),
        },
        reading=reading,
    )
    summary = _print_report_lines(tables, quality_runs)
    print(
        f"fitted {method} on {len(runs)} run(s), {n_rows} samples: {detector.summary()}"
    )
    suggestion = _commands_suggestion(tables) if not commands else ""
    if suggestion and args.method is None:
        print(
            f"note: no --commands given, so the detector for data without commanded "
            f"inputs ({method}); {suggestion} to get the "
            f"{DEFAULT_METHOD_WITH_COMMANDS} detector"
        )
    if labels:
        print(
            f"left out label column(s) {', '.join(labels)} (not measurements; "
            "--keep-labels keeps them)"
        )
    if dropped:
        print(f"dropped constant column(s): {', '.join(dropped)}")
    dropped_rows = sum(t.dropped_rows for t in tables)
    unfilled = [t for t in tables if t.unfilled]
    if unfilled:
        for table in unfilled:
            print(
                f"{table.source}: dropped the first {table.dropped_rows} row(s): "
                "leading empty cells cannot be carried forward (--nan-policy ffill) "
                "in "
                + ", ".join(
                    f"'{name}' (row 0)"
                    if count == 1
                    else f"'{name}' (rows 0-{count - 1})"
                    for name, count in table.unfilled.items()
                )
            )
    elif dropped_rows:
        print(f"dropped {dropped_rows} row(s) with missing values")
    print(f"model written to {args.output}")
    if getattr(args, "report", None) and summary is not None:
        from ._quality import write_fit_report

        written = write_fit_report(
            args.report,
            summary=summary,
            title=f"{Path(args.output).name}: {detector.kind}",
            model=detector.summary(),
        )
        print(f"report written to {written}")
    return 0


def _training_reading(
    args: argparse.Namespace,
    tables: list,
    runs: list,
    excluded: list[str],
    dropped: list[str],
) -> dict[str, Any]:
    """What ``fit`` read and decided, for the model file's ``reading``."""
    import numpy as np

    from ..quality import QualityReference

    reports = [t.report for t in tables if t.report is not None]
    first = reports[0] if reports else None
    steps = [r.step for r in reports if r.step is not None]
    step = float(np.median(steps)) if steps else None
    units: dict[str, str] = {}
    for report in reports:
        units.update(report.units)
    reference = QualityReference.from_training(
        runs, step=step, max_gap=getattr(args, "max_gap", None)
    )
    return {
        "time_column": tables[0].time_name or "none",
        "time_format": None if first is None else first.time_format,
        "timezone": None if first is None else first.timezone,
        "sep": None if first is None else first.sep,
        "decimal": None if first is None else first.decimal,
        "layout": "wide" if first is None else first.layout,
        "non_numeric": args.non_numeric,
        "excluded_columns": list(excluded),
        "dropped_constant": list(dropped),
        "units": {k: v for k, v in units.items() if k in reference.names},
        "step": step,
        "train_first_time": None if first is None else first.first_time,
        "train_last_time": None if not reports else reports[-1].last_time,
        "train_rows": int(sum(r.rows for r in reports)),
        "quality": reference.to_dict(),
    }


def _print_report_lines(tables: list, runs: list | None = None) -> Any:
    """Print the data-quality summary of the training data on stderr (rows,
    duplicated times, gaps; per tag missing values, status words, frozen runs):
    one summary of all runs, the format ``monitor`` prints. Returns it (None
    without tables)."""
    from ..quality import QualitySummary
    from ._quality import print_summary, table_summary

    parts = [
        table_summary(table, None if runs is None else runs[k])
        for k, table in enumerate(tables)
    ]
    if not parts:
        return None
    summary = QualitySummary.combine(parts)
    print_summary(summary)
    return summary


def _pooled(runs: list) -> pd.DataFrame:
    import pandas as pd

    return pd.concat(runs, ignore_index=True)


def _constant_columns(runs: list) -> list[str]:
    data = _pooled(runs)
    std = data.std(ddof=1)
    return [
        c for c in data.columns if not std[c] > 1e-12 * max(1.0, abs(data[c].mean()))
    ]


def _label_columns(args: argparse.Namespace, taken: list[str]) -> list[str]:
    """Label columns (``anomaly``, ``changepoint``, ...) of the training files."""
    from ..io import LABEL_COLUMN_CANDIDATES
    from ..io.batches import table_columns

    found: list[str] = []
    for path in args.train:
        _, variables = table_columns(path, time_column=args.time_column, sep=args.sep)
        found += [
            c
            for c in variables
            if c.lower() in LABEL_COLUMN_CANDIDATES
            and c not in taken
            and c not in found
        ]
    return found


#: ``--nan-policy auto``: the shortest run of complete rows kept for a detector
#: with memory (drift needs more than order + window + 1 = 11 rows with its
#: defaults; dpca and cva skip runs shorter than their lags themselves), and for
#: one driven by commanded inputs (kalman, residual: 50 rows to identify).
SHORTEST_RUN_ROWS = 20
SHORTEST_COMMANDED_RUN_ROWS = 50


def _complete_runs(
    args: argparse.Namespace, tables: list, runs: list, cls: type
) -> Any:
    """``--nan-policy auto``: the rows of ``runs`` (the tables' live tags) with an
    empty cell left out, the rest split into runs there unless the detector
    treats each row on its own and is not de-noised (the wavelets have memory
    too) (:func:`faultwatch.io.complete_runs`); with ``--denoise offline`` a run
    is at least as long as the wavelet decomposition of a run needs."""
    from ..io import complete_runs

    shortest = SHORTEST_COMMANDED_RUN_ROWS if cls.needs_commands else SHORTEST_RUN_ROWS
    if args.denoise == "offline":
        from ..wavelets import min_samples_for_level

        shortest = max(
            shortest, min_samples_for_level(args.wavelet, args.wavelet_level)
        )
    complete = complete_runs(
        runs,
        sources=[t.source for t in tables],
        split=not cls.rows_independent or bool(args.denoise),
        min_rows=shortest,
    )
    if not complete.runs:
        raise _too_little_left(complete, [t.source for t in tables])
    return complete


def _too_little_left(complete: Any, sources: list, why: str = "") -> DataError:
    """The error when the complete rows of the training are too few to fit."""
    short = (
        f", and {complete.short_runs} stretch(es) of complete rows between them "
        f"are shorter than {complete.min_rows} rows"
        if complete.short_runs
        else ""
    )
    return DataError(
        f"{', '.join(map(str, sources))}: too little complete data to fit: "
        f"{complete.left_out} of {complete.rows} row(s) have an empty cell (the "
        f"most in {complete.tags(5)}){short}; {complete.used_rows} row(s) remain"
        f"{why}. Leave the tags with the most empty cells out with --exclude, or "
        "choose --nan-policy ffill."
    )


def _read_runs(
    args: argparse.Namespace, excluded: list[str], commands: list[str]
) -> tuple[list, Any]:
    """Read every training file, leaving out the tags that carry no information.

    Each file is first read as it is (text and missing cells as NaN) to find the
    ``--exclude`` names present (they may be absent from some runs) and the dead
    and frozen tags of all runs together (:func:`faultwatch.io.find_silent_tags`;
    with ``--nan-policy auto`` the mostly empty ones too; commanded inputs are
    never left out); then it is read with the options given, without them.
    Returns the tables and the :class:`SilentTags`.
    """
    from ..io import MOSTLY_EMPTY_SHARE, SilentTags, find_silent_tags, read_table

    probes = []
    for path in args.train:
        try:
            probes.append(
                read_table(
                    path,
                    time_column=args.time_column,
                    sep=args.sep,
                    decimal=getattr(args, "decimal", None),
                    time_format=getattr(args, "time_format", None),
                    layout=getattr(args, "layout", None) or "auto",
                    sheet=_sheet(args),
                    non_numeric="missing",
                    nan_policy="score",
                )
            )
        except DataError:
            if excluded:
                raise
            # not readable as it is: read as given (its own error, or nothing left out)
            return [read_with_options(path, args) for path in args.train], SilentTags()
    present = [[c for c in excluded if c in p.data.columns] for p in probes]
    silent = find_silent_tags(
        [p.data.drop(columns=left) for p, left in zip(probes, present, strict=True)],
        skip=commands,
        mostly_empty=MOSTLY_EMPTY_SHARE if args.nan_policy == "auto" else None,
    )
    usable = {c for p in probes for c in p.data.columns if c not in excluded} - set(
        silent.names
    )
    if silent and not usable:
        raise DataError(
            f"{', '.join(map(str, args.train))}: no tag carries information "
            f"({silent.details()}); nothing is left to fit. Check the export (tag "
            "names, time range) or the --exclude list."
        )
    tables = [
        read_with_options(
            path,
            args,
            exclude=[*left, *(c for c in silent.names if c in probe.data.columns)],
        )
        for path, probe, left in zip(args.train, probes, present, strict=True)
    ]
    unknown = [c for c in excluded if not any(c in left for left in present)]
    if unknown:
        raise DataError(
            f"cannot exclude {unknown}: no such column in any training file."
        )
    return tables, silent


#: Name words of a commanded input (an actuator command, a controller output):
#: ``u_cmd``, ``pump_command``, ``FIC101.OP``, ``TIC2.MV``; ``out``/``output``
#: only beside a controller word (``pid_out``, ``FIC101.OUT``), as ``power_output``
#: is a measurement. A name starting with a lower-case ``u_`` or ``u`` and a digit
#: (``u_valve``, ``u1``) or just ``u`` too (``U_L1``, a voltage, is not).
COMMAND_WORDS = frozenset({"cmd", "command", "commanded", "op", "mv"})
#: Name words of a set-point (``setpoint``, ``FIC101.SP``, ``speed_sv``): a
#: reference, not a plant input (docs/detector.md), so suggested for --exclude.
SETPOINT_WORDS = frozenset({"setpoint", "sp", "sv"})
_CONTROLLER_WORDS = frozenset({"pid", "ctrl", "ctl", "controller"})
_OUTPUT_WORDS = frozenset({"out", "output"})


def _name_words(name: str) -> list[str]:
    """The lower-case words of a tag name: split at non-letters/digits, at
    camelCase and between letters and digits (``FIC101.OP`` -> fic, 101, op)."""
    import re

    spaced = re.sub(
        r"(?<=[a-z])(?=[A-Z])|(?<=[A-Za-z])(?=\d)|(?<=\d)(?=[A-Za-z])", " ", name
    )
    return [w.lower() for w in re.split(r"[^A-Za-z0-9]+", spaced) if w]


def _looks_commanded(name: str) -> bool:
    """A tag name that reads as a commanded input (:data:`COMMAND_WORDS`)."""
    import re

    words = _name_words(name)
    if not words:
        return False
    if COMMAND_WORDS & set(words) or re.match(r"u(?:_|\d|$)", name):
        return True
    controller = _CONTROLLER_WORDS & set(words) or any(
        len(w) in (3, 4) and w.endswith("ic") for w in words
    )  # ISA controller tags: FIC, TIC, LIC, PDIC
    return bool(_OUTPUT_WORDS & set(words) and controller)


def _commands_suggestion(tables: list) -> str:
    """``--commands`` (and ``--exclude`` set-points) for the columns of the
    training data that look like commanded inputs, or '' when none does."""
    names = list(dict.fromkeys(c for t in tables for c in t.data.columns))
    commands = [c for c in names if _looks_commanded(str(c))]
    if not commands:
        return ""
    setpoints = [
        c
        for c in names
        if c not in commands and SETPOINT_WORDS & set(_name_words(str(c)))
    ]
    text = f"the column(s) {', '.join(commands)} look like commanded inputs: "
    text += f"--commands {','.join(commands)}"
    if setpoints:
        text += f" --exclude {','.join(setpoints)}"
    return text


def _sheet(args: argparse.Namespace) -> str | int | None:
    """The ``--sheet`` option: a number is the sheet's position."""
    sheet = getattr(args, "sheet", None)
    return int(sheet) if isinstance(sheet, str) and sheet.isdigit() else sheet


def _fit_out_of_core(
    args: argparse.Namespace, excluded: list[str], params: dict
) -> int:
    from ..io import save_model
    from ..io.batches import fit_table_out_of_core, table_columns
    from ..monitor import PCAMonitor

    if len(args.train) != 1:
        raise DataError("--out-of-core reads one training file.")
    if args.denoise or args.drop_constant or params.get("n_components") == "press":
        raise DataError(
            "--out-of-core cannot be combined with --denoise, "
            "--drop-constant or --components press."
        )
    if args.nan_policy == "ffill" or args.non_numeric == "missing":
        raise DataError(
            "--out-of-core supports --nan-policy error|drop and "
            "--non-numeric error only."
        )
    path = args.train[0]
    time_name, _ = table_columns(
        path, time_column=args.time_column, exclude=excluded, sep=args.sep
    )
    monitor = fit_table_out_of_core(
        path,
        monitor=PCAMonitor(**params),
        batch_rows=args.batch_rows,
        time_column=args.time_column,
        exclude=excluded,
        nan_policy=args.nan_policy,
        sep=args.sep,
    )
    save_model(
        args.output,
        monitor,
        time_column=time_name,
        metadata={
            "method": "pca",
            "train_files": [str(path)],
            "out_of_core": True,
            "train_rows": int(monitor.n_samples_),
            "excluded_columns": excluded,
        },
    )
    print(
        f"fitted PCA out of core on {monitor.n_samples_} samples: "
        f"{monitor.n_components_} component(s); model written to {args.output}"
    )
    return 0


def _prepare_monitor_data(
    saved, table, ignore_extra: bool, notes: list[str] | None = None
) -> pd.DataFrame:
    """The model's variables of a table; columns the model left out at ``fit``
    (excluded, constant, labels) are ignored, each named in ``notes``."""
    from ..io import LABEL_COLUMN_CANDIDATES, model_columns

    expected = list(saved.monitor.feature_names_in_)
    reading = saved.reading or {}
    metadata = saved.metadata or {}
    excluded = set(metadata.get("excluded_columns", [])) | set(
        reading.get("excluded_columns", [])
    )
    constant = set(metadata.get("dropped_constant", [])) | set(
        reading.get("dropped_constant", [])
    )
    present_vars, extra = model_columns(
        list(table.data.columns),
        expected,
        left_out=excluded | constant,
        optional=set(saved.monitor.optional_variables_),
        ignore_extra=ignore_extra,
        source=table.source,
    )
    if notes is not None:
        present = list(table.data.columns)
        if table.report is not None:
            present += table.report.ignored
            extra = extra or [
                c for c in table.report.ignored if c not in excluded | constant
            ]
        left = [c for c in present if c in excluded]
        dead = set(reading.get("dead_columns") or [])
        flat = [c for c in present if c in constant and c not in dead]
        empty = [c for c in present if c in constant and c in dead]
        labels = (
            [
                c
                for c in table.report.ignored
                if c not in excluded | constant and c.lower() in LABEL_COLUMN_CANDIDATES
            ]
            if table.report is not None
            else []
        )
        if labels:
            notes.append(f"label column(s): {', '.join(labels)}")
            extra = [c for c in extra if c not in labels]
        if left:
            notes.append(f"excluded at fit: {', '.join(left)}")
        if flat:
            notes.append(f"constant at fit: {', '.join(flat)}")
        if empty:
            notes.append(f"empty at fit: {', '.join(empty)}")
        if extra:
            notes.append(f"not in the model (--ignore-extra): {', '.join(extra)}")
    data = table.data[present_vars]
    if saved.denoiser is not None:
        if data.isna().to_numpy().any():
            raise DataError(
                f"{table.source}: the model de-noises its input, which needs every "
                "value; choose --nan-policy ffill or drop for this model."
            )
        data = saved.denoiser.transform(data)
    return data


#: Remembered reading options not worth a note (the plain CSV defaults).
_PLAIN_READING = {
    "sep ','",
    "decimal '.'",
    "layout 'wide'",
    "layout 'auto'",
    "time-column 'none'",
}


def _left_out_at_fit(saved: Any) -> set[str]:
    """Columns ``fit`` left out (excluded, labels, constant): ignored when read."""
    reading = saved.reading or {}
    metadata = saved.metadata or {}
    names: set[str] = set()
    for source in (reading, metadata):
        names |= set(source.get("excluded_columns", []))
        names |= set(source.get("dropped_constant", []))
    return names


def _read_for_model(args: argparse.Namespace, saved: Any):
    """Read data to score: the model's left-out columns are not read; with
    ``--ignore-extra`` only the model's variables are. The tags left out as
    dead, frozen or mostly empty at ``fit`` are observed in the same read, and
    one note on stderr names those that have come alive (they are not scored)."""
    import sys

    from ..io import LABEL_COLUMN_CANDIDATES, SilentTags

    wanted = [*saved.monitor.feature_names_in_, *saved.monitor.optional_variables_]
    keep = wanted if args.ignore_extra else None
    # label columns (anomaly, changepoint, ...) are not measurements: fit leaves
    # them out by default, so monitoring does too unless the model uses them
    labels = {
        variant
        for name in LABEL_COLUMN_CANDIDATES
        for variant in (name, name.title(), name.upper())
    }
    ignore = (_left_out_at_fit(saved) | labels) - set(wanted)
    silent = SilentTags.from_reading(saved.reading)
    table = read_with_options(
        args.data,
        args,
        exclude=split_names(args.exclude),
        ignore=sorted(ignore),
        keep=keep,
        observe=silent.names,
    )
    revived = silent.revived(table.report.observed, rows=table.report.rows)
    if revived:
        print(
            f"faultwatch monitor: {len(revived)} tag(s) left out at fit have come "
            f"alive (not scored; fit again to use them): {', '.join(revived)}",
            file=sys.stderr,
        )
    return table


def _scoring_defaults(args: argparse.Namespace, saved: Any) -> list[str]:
    """Reading options from the model file where the command line gives none."""
    from ._common import resolve_reading

    reading = dict(saved.reading or {})
    if saved.time_column and "time_column" not in reading:
        reading["time_column"] = saved.time_column
    if getattr(args, "sep", None) is None and getattr(args, "decimal", None) is None:
        reading = _sniffed_dialect(args.data, reading)
    return resolve_reading(args, reading)


def _sniffed_dialect(path: str, reading: dict[str, Any]) -> dict[str, Any]:
    """``reading`` with the CSV dialect of ``path`` where the sniffer is sure it
    differs from the training data's (one note on stderr); else as it is, and
    an ambiguous file is read as the training data was."""
    import sys

    from ..io import sure_csv_dialect

    remembered = (reading.get("sep"), reading.get("decimal"))
    if remembered[0] is None or Path(path).suffix.lower() not in (".csv", ".txt"):
        return reading
    sniffed = sure_csv_dialect(path)
    if sniffed is None or sniffed == (remembered[0], remembered[1] or "."):
        return reading
    print(
        f"faultwatch monitor: {path} is separated by {sniffed[0]!r} with decimal "
        f"mark {sniffed[1]!r} (the training data: {remembered[0]!r} and "
        f"{remembered[1] or '.'!r}); read as sniffed (--sep and --decimal choose "
        "otherwise)",
        file=sys.stderr,
    )
    return {**reading, "sep": None, "decimal": None}


def _cmd_monitor(args: argparse.Namespace) -> int:
    import sys

    import numpy as np

    from ..alarms import alarm_events
    from ..io import load_model, write_table
    from ..scoring import gap_limit, model_operating, model_reference, score_table
    from ._quality import print_summary, table_summary, write_monitor_report

    check_engine_options(args)
    if args.engine == "dask" and getattr(args, "report", None):
        raise DataError("--report is not available with --engine dask.")
    if args.engine == "dask":
        for option, value in (
            ("time_column", "auto"),
            ("non_numeric", "error"),
            ("nan_policy", "error"),
            ("layout", "auto"),
        ):
            if getattr(args, option, None) is None:
                setattr(args, option, value)
        from .scale import monitor_with_dask

        return monitor_with_dask(args)
    saved = load_model(args.model)
    used = _scoring_defaults(args, saved)
    table = _read_for_model(args, saved)
    notes: list[str] = []
    data = _prepare_monitor_data(saved, table, args.ignore_extra, notes)
    detector = saved.monitor.with_params(
        threshold=args.threshold,
        window=args.window,
        adaptive_confidence=args.adaptive_confidence,
        alarm_rule=args.statistic,
    )
    used = [u for u in used if u not in _PLAIN_READING]
    reference = model_reference(saved, max_gap=args.max_gap)
    fallback = None if table.report is None else table.report.max_gap
    max_gap = gap_limit(reference, args.max_gap, fallback)
    status = None
    if table.status is not None:
        columns = list(table.data.columns)
        status = table.status[:, [columns.index(c) for c in data.columns]]
    scored_table = score_table(
        detector,
        data,
        time=table.time,
        time_name=table.time_name,
        status=status,
        reference=reference,
        max_gap=max_gap,
        operating=model_operating(saved),
    )
    result, check, breaks = scored_table.result, scored_table.check, scored_table.breaks
    events_dq = scored_table.quality_events()
    write_table(scored_table.frame, args.output)
    if used or notes:
        print(
            "faultwatch monitor: "
            + "; ".join(
                ([f"read as fitted: {', '.join(used)}"] if used else [])
                + ([f"ignored: {'; '.join(notes)}"] if notes else [])
            ),
            file=sys.stderr,
        )
    summary = table_summary(
        table, data, reference=None if check is None else reference, check=check
    )
    print_summary(summary)
    events = alarm_events(
        result.alarm, np.nan_to_num(result.severity, nan=0.0), name=result.rule
    )
    n = len(result)
    scored = np.ones(n, dtype=bool) if result.scored is None else result.scored
    shares = ", ".join(
        f"{name} {100 * flags.mean():.2f} %" for name, flags in result.exceed.items()
    )
    with_missing = int((np.asarray(result.columns["n_missing"]) > 0).sum())
    print(
        f"{n} samples; alarm on {100 * result.alarm.mean():.2f} % ({shares}); "
        f"{len(events)} alarm event(s); {detector.kind}, threshold {result.threshold}"
    )
    if with_missing or not scored.all():
        print(
            f"  {with_missing} row(s) with missing values; {int((~scored).sum())} "
            "not scored (alarm empty, see the status column)"
        )
    if breaks:
        print(f"  detector restarted after {len(breaks)} gap(s) in time")
    for event in events[:5]:
        print(f"  event rows {event.start}-{event.end - 1}, peak {event.peak:.4g}")
    if len(events) > 5:
        print(f"  ... {len(events) - 5} more")
    for line in new_state_lines(
        scored_table.new_state_events(), model=args.model, data=args.data
    ):
        print(line)
    if events_dq:
        kinds: dict[str, int] = {}
        for event in events_dq:
            kinds[event["kind"]] = kinds.get(event["kind"], 0) + 1
        print(
            f"  {len(events_dq)} data-quality event(s) (the quality column): "
            + ", ".join(f"{kind} {count}" for kind, count in kinds.items())
        )
        longest = sorted(events_dq, key=lambda e: -e["n_rows"])[:5]
        for event in sorted(longest, key=lambda e: e["start"]):
            tag = f" '{event['tag']}'" if event["tag"] else ""
            print(
                f"  data quality: {event['kind']}{tag} rows {event['start']}-"
                f"{event['end'] - 1}"
            )
    if args.chart:
        from ._quality import monitoring_figure

        fig = monitoring_figure(
            result,
            table.time,
            f"{Path(args.data).name}: {detector.kind}, threshold {result.threshold}",
        )
        if fig is None:
            raise DataError("No row could be scored: no chart to draw.")
        save_figure(fig, args.chart)
        print(f"chart written to {args.chart}")
    if getattr(args, "report", None):
        written = write_monitor_report(
            args.report,
            result=result,
            time=table.time,
            summary=summary,
            events_dq=events_dq,
            title=f"{Path(args.data).name}: {detector.kind}",
            subtitle=f"model {Path(args.model).name}, threshold {result.threshold}",
            detector=detector,
            data=data,
        )
        print(f"report written to {written}")
    print(f"results written to {args.output}")
    return 0


def _cmd_contributions(args: argparse.Namespace) -> int:
    import numpy as np

    from .. import contributions as contrib
    from ..io import load_model

    saved = load_model(args.model)
    _scoring_defaults(args, saved)
    table = _read_for_model(args, saved)
    data = _prepare_monitor_data(saved, table, args.ignore_extra)
    if data.isna().to_numpy().any():
        raise DataError(
            f"{table.source}: contributions need complete rows; the data miss "
            f"values in {int(data.isna().any(axis=1).sum())} row(s). Choose "
            "--nan-policy drop or ffill."
        )
    n = data.shape[0]
    rows = args.rows
    selected = range(n)[rows]
    if len(selected) == 0:
        raise DataError(
            f"--rows {args.rows_text} selects no rows of the {n} in the data."
        )
    monitor = saved.monitor
    method = args.method
    if method is not None and method not in monitor.blame_methods:
        raise DataError(
            f"--method {method} does not apply to a {monitor.kind} model"
            + (
                f"; it offers {list(monitor.blame_methods)}."
                if monitor.blame_methods
                else "; leave --method out for its own blame."
            )
        )
    reference = None
    if method == "ratio":
        if not args.train:
            raise DataError(
                "--method ratio needs the training data: pass --train FILE."
            )
        train = read_with_options(args.train, args, exclude=split_names(args.exclude))
        reference = _prepare_monitor_data(saved, train, True)
    # blame of every row (dynamic detectors need the history), then the range
    blame = monitor.blame(data, method=method, reference=reference)
    values = blame.to_numpy()
    if method != "ratio":
        values = np.abs(values[rows])
    method = method or f"{monitor.kind} default"
    values = np.asarray(values)
    summary = values.mean(axis=0) if values.ndim == 2 else values
    names = list(blame.columns)
    ranked = contrib.rank_contributions(summary, names, top=args.top)
    print(
        f"contributions ({method}) over rows {selected.start}..{selected.stop - 1} "
        f"({len(selected)} samples):"
    )
    print(ranked.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    if args.chart:
        from ..plotting import contribution_bars

        fig = contribution_bars(
            summary,
            names,
            top=args.top,
            title=f"{method} contributions, rows {selected.start}-{selected.stop - 1}",
        )
        save_figure(fig, args.chart)
        print(f"chart written to {args.chart}")
    return 0


def new_state_lines(
    events: list[dict[str, Any]], *, model: str, data: str
) -> list[str]:
    """What ``monitor`` prints for the alarm events that reached a new
    operating state: the tags that moved, and how to accept the state."""
    from ..operating import SINGLE_TAG_NOTE, describe_moved

    lines = []
    for event in events[:5]:
        why = (
            SINGLE_TAG_NOTE
            if event["single_tag"]
            else "several tags: more likely the process than one sensor"
        )
        rows = f"{event['accept_from']}:{event['last'] + 1}"
        lines.append(
            f"  {event['kind']}? alarm rows {event['start']}-{event['end'] - 1} "
            f"are steady at new levels; at row {event['last']}: "
            f"{describe_moved(event['moved'])} ({why}); if this is normal operation: "
            f"faultwatch accept {model} {data} --rows {rows} -o {model}"
        )
    if len(events) > 5:
        lines.append(f"  ... {len(events) - 5} more new operating state(s)")
    return lines


def _cmd_accept(args: argparse.Namespace) -> int:
    import datetime as dt

    from ..io import load_model, save_model
    from ..operating import describe_moved
    from ..scoring import model_operating

    saved = load_model(args.model)
    operating = model_operating(saved)
    if operating is None:
        raise DataError(
            f"{args.model} has no operating reference (fitted in Python or by an "
            "older faultwatch): fit it again with 'faultwatch fit' to accept states."
        )
    if args.reset:
        operating.reset()
        print("back to the training reference (the history is kept)")
    else:
        if args.data is None or args.rows is None:
            raise DataError("accept needs DATA and --rows START:END (or --reset).")
        _scoring_defaults(args, saved)
        table = _read_for_model(args, saved)
        data = _prepare_monitor_data(saved, table, args.ignore_extra)
        selected = range(len(data))[args.rows]
        if len(selected) == 0:
            raise DataError(
                f"--rows {args.rows_text} selects no rows of the {len(data)} in "
                f"{args.data}."
            )
        offsets = operating.accept(
            data.iloc[selected.start : selected.stop],
            rows=f"{selected.start}:{selected.stop}",
            source=str(args.data),
            note=args.note or "",
            when=dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        )
        if offsets:
            moved = {
                tag: value / operating.scale[operating.names.index(tag)]
                for tag, value in offsets.items()
            }
            print(
                f"accepted rows {selected.start}-{selected.stop - 1} of {args.data} "
                f"as normal: the reference of {describe_moved(moved, top=None)} "
                "moves there (in training sd from the training mean)"
            )
        else:
            print(
                f"rows {selected.start}-{selected.stop - 1} are at the reference "
                "already: nothing moved"
            )
    save_model(
        args.output,
        saved.monitor,
        denoiser=saved.denoiser,
        time_column=saved.time_column,
        metadata=saved.metadata,
        reading={**(saved.reading or {}), "operating": operating.to_dict()},
    )
    print(f"model written to {args.output}")
    return 0


def add_parser(commands: Any) -> None:
    """Add ``fit``, ``monitor``, ``accept`` and ``contributions`` to the
    ``faultwatch`` command.

    Parameters
    ----------
    commands : argparse._SubParsersAction
        From ``parser.add_subparsers()``.
    """
    fit = commands.add_parser(
        "fit",
        help="learn a model of normal operation",
        description="Fit a monitoring model on fault-free data: the Kalman-filter "
        "detector when --commands names the commanded inputs, else the drift-aware "
        "detector; --method chooses any registered detector.",
    )
    fit.add_argument(
        "train",
        nargs="+",
        help="fault-free training data (.csv or .parquet); several files "
        "are several runs",
    )
    fit.add_argument(
        "-o", "--output", required=True, help="model file to write (.json)"
    )
    fit.add_argument(
        "--components",
        type=parse_components,
        default=None,
        help="PCA-type detectors: number of components or rule: cpv "
        "(default), broken-stick, variance-0.7, variance-1.0, press, aic, bic",
    )
    fit.add_argument(
        "--cpv", type=float, default=None, help="CPV target (default 0.90)"
    )
    fit.add_argument(
        "--confidence",
        type=float,
        default=None,
        help="confidence of the fixed limits (default 0.99)",
    )
    fit.add_argument(
        "--q-limit",
        choices=("jackson-mudholkar", "box"),
        default=None,
        help="Q limit method (default jackson-mudholkar)",
    )
    fit.add_argument(
        "--param",
        action="append",
        type=parse_param,
        metavar="NAME=VALUE",
        help="any other parameter of the chosen detector (repeatable; the "
        "value is read as JSON, e.g. --param lags=2 --param window=10)",
    )
    fit.add_argument(
        "--denoise",
        nargs="?",
        const="causal",
        choices=("causal", "offline"),
        default=None,
        help="wavelet de-noising before the detector (db4, 4 levels, soft): "
        "'causal' (the default of --denoise: each output sample uses past "
        "samples only, so monitor and watch never look ahead) or "
        "'offline' (the thesis' 5.2.2 whole-record de-noising, which uses "
        "later samples: for studies, not for live monitoring)",
    )
    fit.add_argument(
        "--wavelet", default="db4", help="wavelet for --denoise (default db4)"
    )
    fit.add_argument(
        "--wavelet-level",
        type=int,
        default=4,
        help="decomposition level for --denoise (default 4)",
    )
    fit.add_argument(
        "--commands",
        help="comma-separated commanded inputs (controller output / "
        "open-loop input as sent, e.g. u_cmd): fits the Kalman-filter "
        "detector by default; set-points may be named too (they are recognised "
        "and not used) or left out with --exclude",
    )
    fit.add_argument(
        "--method",
        help="detector by its registered name (pca, dpca, cva, "
        "calibrated-cva, residual, ...; an unknown name lists them all); "
        f"default '{DEFAULT_METHOD_WITH_COMMANDS}' with --commands, else "
        f"'{DEFAULT_METHOD_WITHOUT_COMMANDS}' (docs/detector.md)",
    )
    fit.add_argument(
        "--out-of-core",
        action="store_true",
        help="PCA: fit in one pass over a file larger than memory",
    )
    fit.add_argument(
        "--batch-rows",
        type=int,
        default=32768,
        help="rows per batch for --out-of-core (default 32768)",
    )
    fit.add_argument(
        "--exclude",
        help="comma-separated columns to leave out "
        "(remembered by the model and left out when monitoring)",
    )
    fit.add_argument(
        "--keep-labels",
        action="store_true",
        help="use columns named anomaly, changepoint, label(s), is_anomaly or "
        "class as variables (by default they are labels and left out)",
    )
    fit.add_argument(
        "--drop-constant",
        action="store_true",
        help="also drop columns constant once the NaN policy is applied (tags "
        "empty in every row or frozen at one value are left out by default)",
    )
    fit.add_argument(
        "--report",
        help="also write an HTML report (.html): the model and the data-quality "
        "summary of the training data per tag",
    )
    add_table_options(fit, fitting=True)
    add_engine_options(fit)
    fit.set_defaults(handler=_cmd_fit)

    monitor = commands.add_parser(
        "monitor",
        help="score data against a model",
        description="Compute T2, Q, thresholds and alarms.",
    )
    monitor.add_argument("model", help="model file from 'faultwatch fit'")
    monitor.add_argument("data", help="data to monitor (.csv or .parquet)")
    monitor.add_argument(
        "-o", "--output", required=True, help="results file (.csv or .parquet)"
    )
    add_scoring_options(monitor)
    monitor.add_argument("--exclude", help="comma-separated columns to leave out")
    monitor.add_argument("--chart", help="also write a monitoring chart (.png)")
    monitor.add_argument(
        "--report",
        help="also write an HTML report (.html): the monitoring chart, the alarm "
        "events with the variables to blame, the data-quality summary and events",
    )
    add_table_options(monitor, scoring=True)
    add_engine_options(monitor)
    monitor.set_defaults(handler=_cmd_monitor)

    accept = commands.add_parser(
        "accept",
        help="accept a new operating state as normal",
        description="Move the model's reference to the operating state of the "
        "given rows (they must be steady), on the tags that moved: later data are "
        "scored against it. 'monitor' names such states and prints this command.",
    )
    accept.add_argument("model", help="model file from 'faultwatch fit'")
    accept.add_argument("data", nargs="?", help="data holding the new state")
    accept.add_argument(
        "--rows", type=parse_rows, help="rows START:END (0-based, END excluded)"
    )
    accept.add_argument(
        "-o", "--output", required=True, help="model file to write (may be MODEL)"
    )
    accept.add_argument("--note", help="why (kept in the model's history)")
    accept.add_argument(
        "--reset",
        action="store_true",
        help="go back to the training reference instead",
    )
    accept.add_argument("--exclude", help="comma-separated columns to leave out")
    accept.add_argument(
        "--ignore-extra",
        action="store_true",
        help="ignore columns that are not in the model",
    )
    add_table_options(accept, scoring=True)
    accept.set_defaults(handler=_cmd_accept)

    contributions = commands.add_parser(
        "contributions",
        help="rank the variables to blame",
        description="Rank variables by their contribution over a range of rows.",
    )
    contributions.add_argument("model", help="model file")
    contributions.add_argument("data", help="data (.csv or .parquet)")
    contributions.add_argument(
        "--rows",
        required=True,
        type=parse_rows,
        help="rows START:END (0-based, END excluded)",
    )
    contributions.add_argument(
        "--method",
        choices=("rbc-q", "rbc-t2", "q", "t2", "t2-thesis", "ratio"),
        default=None,
        help="PCA models: reconstruction-based (rbc-q, the default; Alcala & Qin "
        "2009), squared residual (q), complete T2 decomposition (t2), thesis "
        "3.2.5.1 (t2-thesis), or the residual-variance ratio (ratio, needs --train); "
        "other detectors rank by their own blame",
    )
    contributions.add_argument("--train", help="training data, for --method ratio")
    contributions.add_argument("--top", type=int, default=None, help="show the top N")
    contributions.add_argument("--chart", help="write a bar chart (.png)")
    contributions.add_argument("--exclude", help="comma-separated columns to leave out")
    contributions.add_argument(
        "--ignore-extra",
        action="store_true",
        help="ignore columns that are not in the model",
    )
    add_table_options(contributions, scoring=True)
    contributions.set_defaults(handler=_cmd_contributions)
