"""Option helpers shared by the ``faultwatch`` commands.

Holds the table options every command that reads data takes (``--time-column``,
``--time-format``, ``--sep``, ``--decimal``, ``--layout``, ``--sheet``,
``--non-numeric``, ``--nan-policy``, ``--max-gap``), :func:`resolve_reading`
(options left out are taken from the model file) and
:func:`read_with_options`, which applies them; the argument types
:func:`parse_components`, :func:`parse_rows`, :func:`parse_gap` and
:func:`parse_param` (``--param NAME=VALUE``); :func:`split_names` for
comma-separated column lists; :func:`detector_params` (the constructor
parameters the options give the chosen detector, for ``fit``, ``fit --engine
dask`` and ``fleet fit``);
:func:`add_scoring_options`, the one set of scoring options (``--threshold``,
``--window``, ``--adaptive-confidence``, ``--statistic``, ``--ignore-extra``) of
``monitor`` and ``fleet monitor``; and :func:`save_figure`.

May import: the standard library and :mod:`faultwatch.exceptions` at module level;
faultwatch library modules, numpy, pandas and matplotlib only inside functions (so
that ``faultwatch --help`` and ``--version`` stay fast), and
:mod:`faultwatch.io` for annotations (``TYPE_CHECKING``). Imported by the other
``faultwatch.cli`` modules only.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..exceptions import DataError

if TYPE_CHECKING:
    from ..io import Table

__all__ = [
    "PARAMETER_OPTIONS",
    "SCORING_DEFAULTS",
    "add_scoring_options",
    "add_sep_option",
    "add_table_options",
    "detector_params",
    "parse_components",
    "parse_param",
    "parse_rows",
    "read_with_options",
    "resolve_reading",
    "save_figure",
    "split_names",
]


def parse_components(text: str) -> int | str:
    """``--components``: a number of components, or the name of a rule in
    :data:`faultwatch.components.COMPONENT_RULES`."""
    from ..components import COMPONENT_RULES

    if text.isdigit():
        return int(text)
    if text in COMPONENT_RULES:
        return text
    raise argparse.ArgumentTypeError(
        f"expected a number or one of {', '.join(COMPONENT_RULES)}; got {text!r}"
    )


def parse_rows(text: str) -> slice:
    """``--rows START:END``: the rows as a slice (0-based, END excluded; either
    side may be left out)."""
    try:
        start_text, end_text = text.split(":")
        start = int(start_text) if start_text else None
        end = int(end_text) if end_text else None
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected rows as START:END (0-based, END excluded); got {text!r}"
        ) from None
    return slice(start, end)


def split_names(text: str | None) -> list[str]:
    """The names of a comma-separated list (``--exclude a,b``), blanks dropped;
    None or empty gives ``[]``."""
    return [name.strip() for name in text.split(",") if name.strip()] if text else []


#: ``--sep`` names for separators that are awkward to type.
_SEPARATOR_NAMES = {
    "auto": None,
    "comma": ",",
    "semicolon": ";",
    "tab": "\t",
    "\\t": "\t",
}


def _parse_sep(text: str) -> str | None:
    """``--sep``: one character, or auto/comma/semicolon/tab; None means sniff."""
    if text.lower() in _SEPARATOR_NAMES:
        return _SEPARATOR_NAMES[text.lower()]
    if len(text) != 1:
        raise argparse.ArgumentTypeError(
            f"expected one character or auto, comma, semicolon, tab; got {text!r}"
        )
    return text


def add_sep_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--sep`` (one character, or auto, comma, semicolon, tab)."""
    parser.add_argument(
        "--sep",
        type=_parse_sep,
        default=None,
        help="CSV field separator: one character, or comma, semicolon, tab; 'auto' "
        "(default) sniffs ',', ';' or tab from the header",
    )


def parse_gap(text: str) -> float:
    """``--max-gap``: a number (the time column's units; seconds for date-times)
    or a duration such as ``15min``, ``2h``, ``90s``."""
    try:
        value = float(text)
    except ValueError:
        import pandas as pd

        try:
            value = pd.Timedelta(text).total_seconds()
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected a number or a duration such as 15min or 2h; got {text!r}"
            ) from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a positive gap; got {text!r}")
    return value


def _parse_decimal(text: str) -> str | None:
    names = {"auto": None, "comma": ",", "point": ".", "dot": ".", ",": ",", ".": "."}
    if text.lower() not in names:
        raise argparse.ArgumentTypeError(
            f"expected auto, comma (,) or point (.); got {text!r}"
        )
    return names[text.lower()]


def add_table_options(
    parser: argparse.ArgumentParser, *, scoring: bool = False, fitting: bool = False
) -> None:
    """The reading options; with ``scoring`` (monitor, contributions) their
    defaults come from the model file (what ``fit`` read), then from
    :data:`SCORING_DEFAULTS`; with ``fitting`` (``fit``) ``--nan-policy`` also
    takes ``auto``, its default (rows with an empty cell left out, the rest split
    into runs there: :func:`faultwatch.io.complete_runs`)."""
    remembered = " (default: as the model was fitted)" if scoring else ""
    parser.add_argument(
        "--time-column",
        default=None if scoring else "auto",
        help="time column name; 'auto' (default) takes 'time', 'timestamp', "
        "'datetime' or 'date' (with 'date' and 'time' joined) if present; 'none' "
        "for no time column" + remembered,
    )
    parser.add_argument(
        "--time-format",
        default=None,
        help="date-time format of the time column, e.g. '%%d.%%m.%%Y %%H:%%M:%%S' or "
        "ISO8601; default: sniffed" + remembered,
    )
    add_sep_option(parser)
    parser.add_argument(
        "--decimal",
        type=_parse_decimal,
        default=None,
        help="CSV decimal mark: comma or point; 'auto' (default) sniffs '1,5' "
        "in ';'- or tab-separated files" + remembered,
    )
    parser.add_argument(
        "--layout",
        choices=("auto", "wide", "long"),
        default=None if scoring else "auto",
        help="'long': rows of (tag, time, value[, status, unit]) pivoted to one "
        "column per tag; 'auto' (default) detects it" + remembered,
    )
    parser.add_argument(
        "--sheet", default=None, help="Excel: the sheet to read (default: the first)"
    )
    parser.add_argument(
        "--non-numeric",
        choices=("error", "missing", "status"),
        default=None if scoring else "error",
        help="text in a variable column (e.g. 'I/O Timeout'): stop, treat any text "
        "as missing, or 'status': treat historian status words (Bad, I/O Timeout, "
        "Comm Fail, Shutdown, ...) as missing and stop at other text; default "
        + ("status" if scoring else "error"),
    )
    parser.add_argument(
        "--nan-policy",
        choices=("error", "drop", "ffill", "score")
        if scoring
        else ("auto", "error", "drop", "ffill")
        if fitting
        else ("error", "drop", "ffill"),
        default=None if scoring else "auto" if fitting else "error",
        help="missing values: stop, drop the rows, carry forward"
        + (
            ", or 'score' (default): score each row with the variables present "
            "(columns n_missing, status; a row that cannot be scored gets an "
            "empty alarm)"
            if scoring
            else ", or 'auto' (default): leave out tags empty in most rows and the "
            "rows with an empty cell, and split the rest into runs there for "
            "detectors with memory (one note says what was left out)"
            if fitting
            else " (default: stop)"
        ),
    )
    parser.add_argument(
        "--max-gap",
        type=parse_gap,
        default=None,
        help="a step in time longer than this (a number in the time column's "
        "units, or 15min, 2h) is a gap: reported, a data-quality event, and dynamic "
        "detectors restart after it; default 5 x the training's sampling step",
    )


#: What ``monitor`` and ``contributions`` use when neither the command line nor
#: the model file says.
SCORING_DEFAULTS = {
    "time_column": "auto",
    "non_numeric": "status",
    "nan_policy": "score",
    "layout": "auto",
}

#: Reading options the model file remembers: option attribute -> ``reading`` key.
_REMEMBERED = {
    "time_column": "time_column",
    "time_format": "time_format",
    "sep": "sep",
    "decimal": "decimal",
    "layout": "layout",
}


def resolve_reading(args: argparse.Namespace, reading: dict | None) -> list[str]:
    """Fill reading options left out from the model's ``reading``, then the
    scoring defaults; returns a note for each option taken from the model."""
    notes = []
    reading = reading or {}
    for option, key in _REMEMBERED.items():
        if getattr(args, option, None) is None and reading.get(key) is not None:
            setattr(args, option, reading[key])
            notes.append(f"{option.replace('_', '-')} {reading[key]!r}")
    for option, value in SCORING_DEFAULTS.items():
        if getattr(args, option, None) is None:
            setattr(args, option, value)
    return notes


def add_scoring_options(
    parser: argparse.ArgumentParser, *, whose: str = "the model's"
) -> None:
    """The scoring-time options of a saved model (``monitor``, ``fleet
    monitor``): ``--threshold``, ``--window``, ``--adaptive-confidence``,
    ``--statistic`` and ``--ignore-extra``; ``whose`` names the model(s) whose
    parameters are the defaults. The reading options (``--nan-policy``,
    ``--non-numeric``, ``--max-gap``, ...) are :func:`add_table_options` with
    ``scoring=True``."""
    parser.add_argument(
        "--threshold",
        choices=("fixed", "adaptive", "combined", "vsa"),
        default=None,
        help=f"PCA: threshold (default: {whose}, fixed)",
    )
    parser.add_argument(
        "--window",
        type=int,
        default=None,
        help="PCA: moving-window length in samples (default 200)",
    )
    parser.add_argument(
        "--adaptive-confidence",
        type=float,
        default=None,
        help="PCA: confidence of the adaptive part; 0.97 gives z=2.17",
    )
    parser.add_argument(
        "--statistic",
        default=None,
        help="which statistic raises 'alarm' (PCA: t2, q, either, both; "
        f"default: {whose} rule)",
    )
    parser.add_argument(
        "--ignore-extra",
        action="store_true",
        help="ignore columns that are not in the model",
    )


def read_with_options(
    path: str,
    args: argparse.Namespace,
    exclude: Sequence[str] = (),
    *,
    ignore: Sequence[str] = (),
    keep: Sequence[str] | None = None,
    observe: Sequence[str] = (),
) -> Table:
    """:func:`faultwatch.io.read_table` of ``path`` with the table options of
    ``args`` (:func:`add_table_options`); ``exclude``, ``ignore``, ``keep`` and
    ``observe`` are passed through. ``--nan-policy auto`` (``fit``) reads empty
    cells as NaN, as ``score`` does: ``fit`` leaves their rows out itself."""
    from ..io import read_table

    sheet = getattr(args, "sheet", None)
    if isinstance(sheet, str) and sheet.isdigit():
        sheet = int(sheet)
    return read_table(
        path,
        time_column=args.time_column,
        exclude=exclude,
        non_numeric=args.non_numeric,
        nan_policy="score" if args.nan_policy == "auto" else args.nan_policy,
        sep=getattr(args, "sep", None),
        decimal=getattr(args, "decimal", None),
        time_format=getattr(args, "time_format", None),
        layout=getattr(args, "layout", None) or "auto",
        sheet=sheet,
        max_gap=getattr(args, "max_gap", None),
        ignore=ignore,
        keep=keep,
        observe=observe,
    )


#: CLI options that set a detector parameter of the same meaning, where the
#: chosen detector has it: option attribute -> parameter name.
PARAMETER_OPTIONS = {
    "components": "n_components",
    "cpv": "cpv_target",
    "confidence": "confidence",
    "q_limit": "q_limit_method",
}


def parse_param(text: str) -> tuple[str, Any]:
    """``NAME=VALUE`` with VALUE read as JSON when it parses, else as text."""
    import json

    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE; got {text!r}")
    try:
        parsed = json.loads(value)
    except json.JSONDecodeError:
        parsed = value
    return name.strip().replace("-", "_"), parsed


def detector_params(args: argparse.Namespace, cls: type, commands: list[str]) -> dict:
    """The constructor parameters the command line gives the chosen detector."""
    accepted = set(cls._param_names())
    params: dict[str, Any] = {}
    if cls.needs_commands:
        if not commands:
            raise DataError(
                f"--method {cls.method} needs the commanded inputs: --commands u_cmd."
            )
        params["inputs"] = list(commands)
        if "exclude" in accepted:
            params["exclude"] = ()
    elif commands:
        raise DataError(
            f"--commands applies to detectors driven by commanded inputs; --method "
            f"{cls.method} does not use them (leave them out with --exclude)."
        )
    for option, name in PARAMETER_OPTIONS.items():
        value = getattr(args, option)
        if value is None:
            continue
        if name not in accepted:
            flag = "--" + option.replace("_", "-")
            raise DataError(f"{flag} does not apply to --method {cls.method}.")
        params[name] = value
    for name, value in args.param or []:
        if name not in accepted:
            raise DataError(
                f"--param {name}: not a parameter of --method {cls.method} "
                f"({cls.__name__}: {sorted(accepted)})."
            )
        params[name] = value
    return params


def save_figure(fig, path: str | Path) -> None:
    """Write a matplotlib figure as PNG and close it."""
    import matplotlib.pyplot as plt

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
