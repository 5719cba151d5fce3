"""``faultwatch benchmark``: published benchmarks run from the command line.

Holds the ``benchmark`` parser with one sub-command per benchmark:
``benchmark tep`` (the Tennessee Eastman benchmark, :mod:`faultwatch.studies.tep`)
and the place for ``benchmark skab`` (the SKAB benchmark,
:mod:`faultwatch.studies.skab`, which provides ``add_skab_parser(subparsers)``
and ``run(args)``).

May import: the standard library at module level; :mod:`faultwatch.studies`
modules only inside the handlers. Nothing in the library imports this module.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = ["add_parser"]


def _parse_faults(text: str) -> list[int]:
    try:
        return [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated fault numbers such as 1,2,6; got {text!r}"
        ) from None


def _cmd_tep(args: argparse.Namespace) -> int:
    from ..studies.tep import _pct, run_benchmark, write_outputs

    result = run_benchmark(
        faults=args.faults, tradeoff=not args.no_tradeoff, progress=sys.stderr
    )
    written = write_outputs(result, args.out, html=not args.no_html)
    recommended = result["methods"]["recommended"]
    print(
        f"recommended: mean detection rate {_pct(recommended['mean_fdr_18'])} on the "
        f"detectable faults, false alarms {_pct(recommended['far_d00_te'])} on d00_te, "
        f"{_pct(recommended['far_first160_mean'])} on samples 1-160"
    )
    for path in written:
        print(f"wrote {path}")
    return 0


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``faultwatch benchmark`` (``tep``; ``skab`` when available) to the CLI.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``faultwatch`` command's subparsers.

    Returns
    -------
    argparse.ArgumentParser
        The ``benchmark`` parser.
    """
    benchmark = subparsers.add_parser(
        "benchmark",
        help="run a published benchmark",
        description="Run a benchmark and write its tables and charts.",
    )
    which = benchmark.add_subparsers(dest="benchmark", metavar="BENCHMARK", required=True)
    tep = which.add_parser(
        "tep",
        help="Tennessee Eastman (Braatz data): PCA, DPCA, CVA, thesis thresholds, "
        "recommended detector",
        description="Fit every method on d00.dat and score d00_te..d21_te.",
    )
    tep.add_argument("--out", required=True, help="output folder")
    tep.add_argument("--faults", type=_parse_faults, default=None,
                     help="comma-separated fault files to score (default 1..21)")
    tep.add_argument("--no-tradeoff", action="store_true",
                     help="skip the detection vs false-alarm sweep")
    tep.add_argument("--no-html", action="store_true", help="skip the HTML report")
    tep.set_defaults(handler=_cmd_tep)
    # TODO(skab): ``benchmark skab`` is provided by faultwatch.studies.skab
    # (``add_skab_parser(which)``, handler ``run(args)``); register it here once
    # that module exists, keeping its module-level imports light (--help speed).
    return benchmark
