"""Peak memory of Dask scoring workers on the partitioned benchmark data alone.

The scoring job of ``benchmarks/scale.py`` (fresh LocalCluster, ``VmHWM`` of each
worker after warm-up) without the fit: the PCA model is fitted out of core on
the first partition, which has the same distribution as the rest, so the alarm
rate, and the number of alarm runs each partition reports, are those of the full
fit. Used to re-measure a memory change without the 45-minute full run::

    python benchmarks/score_memory.py --rows 100000000 --workers 1
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import scale  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, required=True)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--work", default=str(HERE / "_work"))
    args = parser.parse_args(argv)
    import cloudpickle

    from faultwatch import PCAMonitor
    from faultwatch.dask import find_partitions, score_partitions
    from faultwatch.io.batches import fit_table_out_of_core

    cloudpickle.register_pickle_by_value(scale)
    parts = find_partitions(scale._write_partitions(Path(args.work), args.rows))
    model = fit_table_out_of_core(
        parts[0].path, monitor=PCAMonitor(n_components=scale.A)
    ).with_params(threshold="combined")
    target = Path(args.work) / f"scores_memory_{args.rows}_{args.workers}"
    report: dict[str, Any] = {}

    def job(client: Any) -> None:
        scored = score_partitions(model, parts, target, client=client)
        report.update(rows=scored.rows, alarm_runs=len(scored.events))

    out = scale._timed_job(args.workers, job)
    shutil.rmtree(target, ignore_errors=True)
    print(json.dumps({**out, **report, "partitions": len(parts)}))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("MALLOC_ARENA_MAX", "2")
    sys.exit(main())
