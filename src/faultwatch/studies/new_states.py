"""How often the new-operating-state label marks false and true alarms on SKAB.

``python -m faultwatch.studies.new_states [--skab DIR]`` fits the default
detector on each file's first 400 rows (the leaderboard protocol), scores the
rest through :func:`faultwatch.scoring.score_table` with the file's
:class:`~faultwatch.operating.OperatingReference`, and counts, per folder, the
alarmed rows labelled normal and anomalous and how many of each the test marks
``new_state``. The label does not change the alarm; this measures what it tells
an operator (``docs/operating-states.md``).

May import: NumPy, pandas, :mod:`faultwatch` (public names),
:mod:`faultwatch.operating`, :mod:`faultwatch.scoring`.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from .. import DriftAwareMonitor
from ..operating import OperatingReference
from ..scoring import score_table

__all__ = ["count_folder", "main"]

#: Training rows of each SKAB file (the leaderboard protocol).
TRAIN_ROWS = 400


def count_folder(folder: Path) -> dict[str, int]:
    """Alarmed rows by label, and those marked ``new_state``, over a folder.

    Parameters
    ----------
    folder : Path
        SKAB files (``;``-separated, ``datetime`` index, optional ``anomaly``
        and ``changepoint`` columns).

    Returns
    -------
    dict
        ``rows`` (scored), ``false_alarms``, ``false_alarms_new_state``,
        ``true_alarms``, ``true_alarms_new_state``, ``files``.
    """
    counts = dict.fromkeys(
        (
            "files",
            "rows",
            "false_alarms",
            "false_alarms_new_state",
            "true_alarms",
            "true_alarms_new_state",
        ),
        0,
    )
    for path in sorted(folder.glob("*.csv")):
        frame = pd.read_csv(path, sep=";", index_col="datetime")
        labels = (
            frame.pop("anomaly").to_numpy()
            if "anomaly" in frame
            else np.zeros(len(frame))
        )
        frame = frame.drop(columns=[c for c in ("changepoint",) if c in frame])
        train = frame.iloc[:TRAIN_ROWS]
        test = frame.iloc[TRAIN_ROWS:].reset_index(drop=True)
        normal = labels[TRAIN_ROWS:] == 0
        scored = score_table(
            DriftAwareMonitor().fit(train),
            test,
            operating=OperatingReference.from_training([train]),
            frame=False,
        )
        alarm, new = scored.result.alarm, scored.states.new_state
        counts["files"] += 1
        counts["rows"] += len(alarm)
        counts["false_alarms"] += int((alarm & normal).sum())
        counts["false_alarms_new_state"] += int((new & normal).sum())
        counts["true_alarms"] += int((alarm & ~normal).sum())
        counts["true_alarms_new_state"] += int((new & ~normal).sum())
    return counts


def main(argv: Sequence[str] | None = None) -> int:
    """Print the table for ``valve1``, ``valve2`` and ``anomaly-free``."""
    parser = argparse.ArgumentParser(
        prog="python -m faultwatch.studies.new_states",
        description=__doc__.splitlines()[0],
    )
    parser.add_argument("--skab", default="../shared/skab", help="SKAB folder")
    args = parser.parse_args(argv)
    print("| files | false-alarm rows marked new state | true-alarm rows marked |")
    print("|---|---|---|")
    for name in ("valve1", "valve2", "anomaly-free"):
        c = count_folder(Path(args.skab) / name)

        def share(part: int, whole: int) -> str:
            return f"{part} of {whole} ({100 * part / whole:.0f} %)" if whole else "-"

        print(
            f"| {name} ({c['files']}) | "
            f"{share(c['false_alarms_new_state'], c['false_alarms'])} | "
            f"{share(c['true_alarms_new_state'], c['true_alarms'])} |"
        )
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
