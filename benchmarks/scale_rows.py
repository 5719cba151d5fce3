"""Re-measure only the partitioned fit/score section of ``benchmarks/scale.py``.

The 100 M-row run takes about 45 minutes and 50 GB of disk (400 Parquet
partitions in ``benchmarks/_work``), so it is run on its own and merged into
``benchmarks/scale.json`` (the other sections are kept as they were measured),
then ``results.md`` is rewritten from it::

    python benchmarks/scale_rows.py --rows 10000000 100000000
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import scale  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, nargs="+", required=True)
    parser.add_argument("--work", default=str(HERE / "_work"))
    parser.add_argument("--out", default=str(HERE / "scale.json"))
    args = parser.parse_args(argv)
    import cloudpickle

    cloudpickle.register_pickle_by_value(scale)
    path = Path(args.out)
    results = json.loads(path.read_text()) if path.exists() else {}
    load_before = list(os.getloadavg())
    start = time.strftime("%Y-%m-%d %H:%M:%S")
    results["scale"] = scale.bench_scale(args.rows, Path(args.work))
    results["scale"]["date"] = start
    results["scale"]["load_before"] = load_before
    results["scale"]["load_after"] = list(os.getloadavg())
    results["scale"]["cpu_pressure_after"] = scale._cpu_pressure()
    results["scale"]["command"] = "python benchmarks/scale_rows.py " + " ".join(
        argv if argv is not None else sys.argv[1:]
    )
    path.write_text(json.dumps(results, indent=1, default=str))
    return scale.main(["--render-only", "--out", str(path)])


if __name__ == "__main__":
    os.environ.setdefault("MALLOC_ARENA_MAX", "2")
    sys.exit(main())
