"""The ``faultwatch`` command line: the single entry point and error handler.

:func:`main` (``faultwatch = "faultwatch.cli:main"`` in ``pyproject.toml``, and
``python -m faultwatch.cli``) builds the parser with :func:`build_parser`, runs
the chosen command's handler and turns any :class:`~faultwatch.FaultwatchError`
(or ``OSError``) into one line on stderr and exit code 1; ``--debug`` shows the
traceback instead. Commands are registered explicitly, one module per group:

- :mod:`faultwatch.cli.model`     ``fit``, ``monitor``, ``contributions``
- :mod:`faultwatch.cli.watch`     ``watch``
- :mod:`faultwatch.cli.lab`       ``simulate``, ``experiment``, ``demo``
- :mod:`faultwatch.cli.benchmark` ``benchmark tep`` (and ``benchmark skab``)
- :mod:`faultwatch.cli.serve`     ``serve`` (the live dashboard)
- :mod:`faultwatch.cli.fleet`     ``fleet fit``, ``fleet monitor`` (one model per asset)

Each module's ``add_parser(subparsers)`` adds its commands and sets ``handler``,
a function ``(args) -> int``.

May import: the standard library, :mod:`faultwatch.exceptions` and the
``faultwatch.cli`` modules at module level; everything heavy (numpy, pandas,
scipy, matplotlib, the detectors, the studies) only inside the handlers, so that
``faultwatch --help`` and ``--version`` start fast. Nothing in the library
imports ``faultwatch.cli``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from ..exceptions import FaultwatchError
from . import benchmark, fleet, lab, model, serve, watch

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``faultwatch`` command."""
    from .. import __version__

    parser = argparse.ArgumentParser(
        prog="faultwatch",
        description="Fault detection for electromechanical and process-control "
        "systems: learn normal operation, watch new data, find the variable to blame.",
    )
    parser.add_argument(
        "--version", action="version", version=f"faultwatch {__version__}"
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks on error")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    model.add_parser(commands)  # fit, monitor, accept, contributions
    watch.add_parser(commands)  # watch
    lab.add_parser(commands)  # simulate, experiment, demo
    benchmark.add_parser(commands)  # benchmark tep (skab)
    serve.add_parser(commands)  # serve (the live dashboard)
    fleet.add_parser(commands)  # fleet fit, fleet monitor
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0 on success; 1 with a one-line message on a faultwatch error or an
        ``OSError``; 2 without a command; 3 on an internal error; 130 on Ctrl-C.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "rows", None) is not None:
        args.rows_text = f"{args.rows.start}:{args.rows.stop}"
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return int(args.handler(args) or 0)
    except (FaultwatchError, OSError) as exc:
        if args.debug:
            raise
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"faultwatch: error: {message}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("faultwatch: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: still one line, ask for --debug
        if args.debug:
            raise
        print(
            f"faultwatch: internal error: {type(exc).__name__}: {exc} "
            "(run with --debug for the traceback, and please report it)",
            file=sys.stderr,
        )
        return 3
