"""Option helpers shared by the ``faultwatch`` commands.

Holds the table options every command that reads data takes (``--time-column``,
``--sep``, ``--non-numeric``, ``--nan-policy``) and :func:`_read`, which applies
them; the argument types ``_parse_components`` and ``_parse_rows``; ``_split_names`` for
comma-separated column lists; and :func:`save_figure`.

May import: the standard library at module level; faultwatch library modules,
numpy, pandas and matplotlib only inside functions (so that ``faultwatch --help``
and ``--version`` stay fast). Imported by the other ``faultwatch.cli`` modules only.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

__all__ = [
    "_add_sep_option",
    "_add_table_options",
    "_parse_components",
    "_parse_rows",
    "_read",
    "_split_names",
    "save_figure",
]


def _parse_components(text: str) -> int | str:
    from ..components import COMPONENT_RULES

    if text.isdigit():
        return int(text)
    if text in COMPONENT_RULES:
        return text
    raise argparse.ArgumentTypeError(
        f"expected a number or one of {', '.join(COMPONENT_RULES)}; got {text!r}"
    )


def _parse_rows(text: str) -> slice:
    try:
        start_text, end_text = text.split(":")
        start = int(start_text) if start_text else None
        end = int(end_text) if end_text else None
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected rows as START:END (0-based, END excluded); got {text!r}"
        ) from None
    return slice(start, end)


def _split_names(text: str | None) -> list[str]:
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


def _add_sep_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--sep",
        type=_parse_sep,
        default=None,
        help="CSV field separator: one character, or comma, semicolon, tab; 'auto' "
        "(default) sniffs ',', ';' or tab from the header",
    )


def _add_table_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--time-column",
        default="auto",
        help="time column name; 'auto' (default) takes 'time', 'timestamp' or "
        "'datetime' if present; 'none' for no time column",
    )
    _add_sep_option(parser)
    parser.add_argument(
        "--non-numeric",
        choices=("error", "missing"),
        default="error",
        help="text in a variable column (e.g. 'I/O Timeout'): stop (default) or "
        "treat as missing",
    )
    parser.add_argument(
        "--nan-policy",
        choices=("error", "drop", "ffill"),
        default="error",
        help="missing values: stop (default), drop the rows, or carry forward",
    )


def _read(path: str, args: argparse.Namespace, exclude: Sequence[str] = ()):
    from ..io import read_table

    return read_table(
        path,
        time_column=args.time_column,
        exclude=exclude,
        non_numeric=args.non_numeric,
        nan_policy=args.nan_policy,
        sep=getattr(args, "sep", None),
    )


def save_figure(fig, path: str | Path) -> None:
    """Write a matplotlib figure as PNG and close it."""
    import matplotlib.pyplot as plt

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
