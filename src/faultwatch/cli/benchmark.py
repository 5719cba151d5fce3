"""``faultwatch benchmark``: published benchmarks run from the command line.

Holds the ``benchmark`` parser with one sub-command per benchmark:
``benchmark tep`` (the Tennessee Eastman benchmark, :mod:`faultwatch.studies.tep`)
and ``benchmark skab`` (the SKAB leaderboard protocol on any SKAB data folder,
:mod:`faultwatch.studies.skab`).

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
    from ..studies.tep import format_percent, run_benchmark, write_outputs

    result = run_benchmark(
        faults=args.faults, tradeoff=not args.no_tradeoff, progress=sys.stderr
    )
    written = write_outputs(result, args.out, html=not args.no_html)
    recommended = result["methods"]["recommended"]
    detection = format_percent(recommended["mean_fdr_18"])
    false_alarms = format_percent(recommended["far_d00_te"])
    first_160 = format_percent(recommended["far_first160_mean"])
    print(
        f"recommended: mean detection rate {detection} on the "
        f"detectable faults, false alarms {false_alarms} on d00_te, "
        f"{first_160} on samples 1-160"
    )
    for path in written:
        print(f"wrote {path}")
    return 0


def _cmd_skab(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..exceptions import DataError
    from ..studies.skab import DEFAULT_DETECTORS, markdown_table, run_skab_benchmark

    specs = list(DEFAULT_DETECTORS)
    if args.detectors:
        wanted = [k.strip() for k in args.detectors.split(",") if k.strip()]
        known = {d[0]: d for d in DEFAULT_DETECTORS}
        unknown = [k for k in wanted if k not in known]
        if unknown:
            raise DataError(
                f"unknown detector(s) {unknown}; expected some of {list(known)}."
            )
        specs = [known[k] for k in wanted]
    result = run_skab_benchmark(
        args.data,
        args.out,
        detectors=specs,
        published_dir=args.published,
        progress=None if args.quiet else sys.stderr,
        html=not args.no_html,
    )
    groups = ("leaderboard", "valve1", "valve2", "other", "anomaly-free")
    print(markdown_table(result, groups=groups))
    default = result["detectors"][result["default"]]
    if "error" not in default:
        board = default["groups"]["leaderboard"]
        verdict = "beats" if all(default["meets_targets"].values()) else "does not beat"
        print(
            f"\ndefault detector on the labelled files: F1 {board['f1']:.2f}, FAR "
            f"{board['far']:.2f} %, NAB {board['nab_standard']:.2f}: {verdict} every "
            "published entry at once (F1 > 0.78, FAR < 13.55 %, NAB > 25.35)"
        )
    print(f"wrote {Path(args.out) / 'skab.json'}")
    return 0


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``faultwatch benchmark`` (``tep`` and ``skab``) to the CLI.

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
    which = benchmark.add_subparsers(
        dest="benchmark", metavar="BENCHMARK", required=True
    )
    tep = which.add_parser(
        "tep",
        help="Tennessee Eastman (Braatz data): PCA, DPCA, CVA, thesis thresholds, "
        "recommended detector",
        description="Fit every method on d00.dat and score d00_te..d21_te.",
    )
    tep.add_argument("--out", required=True, help="output folder")
    tep.add_argument(
        "--faults",
        type=_parse_faults,
        default=None,
        help="comma-separated fault files to score (default 1..21)",
    )
    tep.add_argument(
        "--no-tradeoff",
        action="store_true",
        help="skip the detection vs false-alarm sweep",
    )
    tep.add_argument("--no-html", action="store_true", help="skip the HTML report")
    tep.set_defaults(handler=_cmd_tep)
    skab = which.add_parser(
        "skab",
        help="SKAB (Skoltech Anomaly Benchmark) leaderboard protocol on a data folder",
        description=(
            "Fit each detector on the first 400 rows of every SKAB file, score the "
            "rest with SKAB's leaderboard metrics (F1/FAR/MAR pooled, NAB "
            "standard/LowFP/LowFN with a 60 s window), and write predictions, "
            "skab.json, charts and skab.html."
        ),
    )
    skab.add_argument(
        "--data",
        required=True,
        metavar="DIR",
        help="a SKAB data folder (valve1/, valve2/, other/, anomaly-free/)",
    )
    skab.add_argument("--out", required=True, metavar="OUT", help="output folder")
    skab.add_argument(
        "--published",
        default=None,
        metavar="DIR",
        help="SKAB's published prediction files to rescore "
        "(default DATA/published if present)",
    )
    skab.add_argument(
        "--detectors",
        default=None,
        metavar="KEYS",
        help="comma-separated subset of the benchmark's detectors "
        "(default: all; the first is the one whose predictions are "
        "written; an unknown key lists them)",
    )
    skab.add_argument("--no-html", action="store_true", help="skip skab.html")
    skab.add_argument("--quiet", action="store_true", help="no progress lines")
    skab.set_defaults(handler=_cmd_skab)
    return benchmark
