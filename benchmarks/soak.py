"""Soak benchmark of ``faultwatch watch``: memory over a long CSV input.

Fits a small PCA model (``faultwatch fit --method pca``) on a generated
fault-free table (8 correlated variables and a ``time`` column), writes a long
CSV of the same process (numpy + chunked writes; a few lines have an empty cell
or a historian status word, so the missing-value and data-quality paths run),
then runs ``faultwatch watch MODEL --input FILE --alarms A.sqlite`` as a
subprocess twice, with and without ``--out``, sampling its RSS every second
with psutil. The rows reached at each sample are read from the watcher's
position in the input file (``/proc`` via psutil: bytes read / file size).

Reported per run: rows/s, peak RSS, RSS at 10 %, 50 % and 90 % of the rows, the
slope of RSS over the second half (least squares, MiB per million rows; "flat"
= below :data:`FLAT_MIB_PER_M_ROWS`), the SQLite file size and its events.

Called by ``benchmarks/run.py`` (section ``soak``) and runnable alone::

    python benchmarks/soak.py --rows 10000000

A standalone run writes ``benchmarks/soak.json`` and replaces the "watch soak"
section of ``benchmarks/results.md`` (between markers).
"""

from __future__ import annotations

import argparse
import json
import os
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "src"))

M, A = 8, 3
CHUNK = 500_000
#: RSS slope over the second half below this (MiB per million rows) = flat.
FLAT_MIB_PER_M_ROWS = 2.0
#: Lines with an empty cell or a status word, one per this many rows.
SPECIAL_EVERY = 1_000_000
START = np.datetime64("2026-01-01T00:00:00", "s")


def _block(n: int, seed: int) -> np.ndarray:
    """Correlated process-like data: 3 latent factors plus noise, offset and scaled."""
    rng = np.random.default_rng(seed)
    mixing = np.random.default_rng(0).normal(size=(A, M))
    X = rng.normal(size=(n, A)) @ mixing + 0.3 * rng.normal(size=(n, M))
    X *= np.linspace(0.5, 5.0, M)
    X += np.linspace(10.0, 80.0, M)
    return X


def _names() -> list[str]:
    return [f"x{j}" for j in range(M)]


def _times(lo: int, n: int) -> np.ndarray:
    return np.datetime_as_string(START + np.arange(lo, lo + n), unit="s")


def write_csv(path: Path, n_rows: int, seed: int) -> dict:
    """``n_rows`` lines (+ header) in chunks; every SPECIAL_EVERY rows one line
    has an empty cell and the next one a status word. Returns what was written."""
    import pandas as pd

    temporary = path.with_suffix(".tmp")
    special = {"empty": 0, "status": 0}
    with open(temporary, "w", newline="") as handle:
        handle.write(",".join(["time", *_names()]) + "\n")
        for lo in range(0, n_rows, CHUNK):
            n = min(CHUNK, n_rows - lo)
            frame = pd.DataFrame(_block(n, seed + lo // CHUNK), columns=_names())
            frame.insert(0, "time", _times(lo, n))
            text = frame.to_csv(index=False, header=False, float_format="%.4f")
            lines = text.splitlines(keepends=True)
            for k in range(0, n, SPECIAL_EVERY):
                if k + 1 >= n:
                    break
                i = k + n // 2 if n > 2 else k
                i = min(i, n - 2)
                cells = lines[i].rstrip("\n").split(",")
                cells[2] = ""  # an empty cell: scored with the variables present
                lines[i] = ",".join(cells) + "\n"
                cells = lines[i + 1].rstrip("\n").split(",")
                cells[4] = "I/O Timeout"  # a status word: a data-quality event
                lines[i + 1] = ",".join(cells) + "\n"
                special["empty"] += 1
                special["status"] += 1
            handle.writelines(lines)
    os.replace(temporary, path)
    return {"rows": n_rows, "bytes": path.stat().st_size, **special}


def _faultwatch() -> list[str]:
    script = Path(sys.executable).with_name("faultwatch")
    if script.exists():
        return [str(script)]
    return [sys.executable, "-m", "faultwatch.cli"]


def _env() -> dict[str, str]:
    return dict(
        os.environ,
        PYTHONPATH=os.pathsep.join(
            [str(HERE.parent / "src"), *filter(None, [os.environ.get("PYTHONPATH")])]
        ),
    )


def fit_model(work: Path) -> Path:
    import pandas as pd

    train = work / "soak_train.csv"
    frame = pd.DataFrame(_block(20_000, 1), columns=_names())
    frame.insert(0, "time", _times(0, len(frame)))
    frame.to_csv(train, index=False, float_format="%.4f")
    model = work / "soak_pca.json"
    subprocess.run(
        [*_faultwatch(), "fit", str(train), "--method", "pca", "-o", str(model)],
        check=True,
        capture_output=True,
        env=_env(),
    )
    return model


def _position(proc: Any, path: str) -> int | None:
    try:
        for f in proc.open_files():
            if f.path == path:
                return f.position
    except Exception:  # process gone or /proc not readable
        return None
    return None


def _sqlite_summary(path: Path) -> dict:
    out: dict[str, Any] = {"bytes": path.stat().st_size if path.exists() else None}
    with sqlite3.connect(path) as db:
        cols = [r[1] for r in db.execute("PRAGMA table_info(events)")]
        out["events"] = db.execute("SELECT count(*) FROM events").fetchone()[0]
        if "kind" in cols:
            out["events_by_kind"] = dict(
                db.execute("SELECT kind, count(*) FROM events GROUP BY kind")
            )
        for table in ("bad_rows", "samples"):
            try:
                out[table] = db.execute(f"SELECT count(*) FROM {table}").fetchone()[0]
            except sqlite3.Error:
                out[table] = None
    return out


def _rss_at(samples: list[dict], fraction: float, n_rows: int) -> float | None:
    target = fraction * n_rows
    best = min(samples, key=lambda s: abs(s["rows"] - target), default=None)
    return None if best is None else best["rss_mib"]


def _slope(samples: list[dict], n_rows: int) -> float | None:
    """Least-squares slope of RSS (MiB) over rows (millions), second half."""
    half = [s for s in samples if n_rows / 2 <= s["rows"] < n_rows]
    if len(half) < 3:
        return None
    x = np.array([s["rows"] for s in half]) / 1e6
    y = np.array([s["rss_mib"] for s in half])
    if np.ptp(x) == 0:
        return None
    return float(np.polyfit(x, y, 1)[0])


def run_watch(
    model: Path, data: Path, n_rows: int, work: Path, *, out: bool, interval: float
) -> dict:
    import psutil

    tag = "out" if out else "no_out"
    alarms = work / f"soak_alarms_{tag}.sqlite"
    results = work / "soak_results.csv"
    for p in (alarms, results, Path(f"{alarms}-wal"), Path(f"{alarms}-shm")):
        p.unlink(missing_ok=True)
    argv = [*_faultwatch(), "watch", str(model), "--input", str(data)]
    argv += ["--alarms", str(alarms)]
    if out:
        argv += ["--out", str(results)]
    size = data.stat().st_size
    samples: list[dict] = []
    start = time.perf_counter()
    with open(work / f"soak_watch_{tag}.stderr", "w") as stderr:
        child = subprocess.Popen(
            argv, stdout=subprocess.DEVNULL, stderr=stderr, env=_env()
        )
        proc = psutil.Process(child.pid)
        while child.poll() is None:
            try:
                rss = proc.memory_info().rss
            except psutil.NoSuchProcess:
                break
            pos = _position(proc, str(data))
            if pos is not None:
                samples.append(
                    {
                        "t": time.perf_counter() - start,
                        "rows": int(n_rows * pos / size),
                        "rss_mib": rss / 2**20,
                    }
                )
            try:
                child.wait(timeout=interval)
            except subprocess.TimeoutExpired:
                pass
    seconds = time.perf_counter() - start
    if child.returncode != 0:
        tail = (work / f"soak_watch_{tag}.stderr").read_text()[-2000:]
        raise RuntimeError(f"watch exited {child.returncode}: {tail}")
    rss = [s["rss_mib"] for s in samples]
    slope = _slope(samples, n_rows)
    return {
        "argv": " ".join(["faultwatch", *argv[len(_faultwatch()) :]]).replace(
            str(work) + "/", ""
        ),
        "out": out,
        "seconds": seconds,
        "rows_per_s": n_rows / seconds,
        "peak_rss_mib": max(rss) if rss else None,
        "rss_mib_at": {
            f"{int(f * 100)}%": _rss_at(samples, f, n_rows) for f in (0.1, 0.5, 0.9)
        },
        "slope_mib_per_m_rows": slope,
        "flat": None if slope is None else abs(slope) < FLAT_MIB_PER_M_ROWS,
        "n_samples": len(samples),
        "sqlite": _sqlite_summary(alarms),
        "out_bytes": results.stat().st_size if out and results.exists() else None,
        "samples": samples,
    }


def _cpu_pressure() -> str | None:
    try:
        return Path("/proc/pressure/cpu").read_text().splitlines()[0]
    except OSError:
        return None


def run(*, rows: int, work: Path, interval: float = 1.0, keep: bool = False) -> dict:
    """The section (for ``benchmarks/run.py``)."""
    work.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "rows": rows,
        "variables": M,
        "load_before": list(os.getloadavg()),
        "cpu_count": os.cpu_count(),
    }
    model = fit_model(work)
    data = work / f"soak_{rows}.csv"
    start = time.perf_counter()
    results["input"] = write_csv(data, rows, seed=100)
    results["input"]["write_seconds"] = time.perf_counter() - start
    results["runs"] = []
    for out in (True, False):
        step = time.perf_counter()
        results["runs"].append(
            run_watch(model, data, rows, work, out=out, interval=interval)
        )
        print(
            f"soak watch (out={out}): {time.perf_counter() - step:.1f} s",
            file=sys.stderr,
            flush=True,
        )
    results["load_after"] = list(os.getloadavg())
    results["cpu_pressure_after"] = _cpu_pressure()
    if not keep:
        data.unlink(missing_ok=True)
        (work / "soak_results.csv").unlink(missing_ok=True)
    return results


def _mib(v: float | None) -> str:
    return "" if v is None else f"{v:.0f}"


def to_markdown(r: dict) -> str:
    """The "watch soak" section of ``results.md``."""

    def load(key: str) -> str:
        return " ".join(f"{v:.1f}" for v in r.get(key) or [])

    inp = r["input"]
    lines = [
        "",
        f"## `watch` soak: {r['rows']:,} rows x {r['variables']} variables",
        "",
        f"Run {r['date']}; command `{r.get('command', 'python benchmarks/soak.py')}`;"
        f" load average (1, 5, 15 min) {load('load_before')} at the start and "
        f"{load('load_after')} at the end on {r['cpu_count']} CPUs (shared with "
        f"other jobs); CPU pressure at the end `{r.get('cpu_pressure_after')}`.",
        "",
        f"PCA model (`faultwatch fit --method pca`, 20,000 fault-free rows). Input: "
        f"a {inp['bytes'] / 2**20:.0f} MB CSV (ISO `time` column + 8 correlated "
        f"variables, written in {inp['write_seconds']:.0f} s), with {inp['empty']} "
        f"lines with an empty cell and {inp['status']} with the status word "
        "`I/O Timeout`. `watch` runs as a subprocess with its defaults (batches of "
        "1000 rows, a checkpoint every 10,000 rows or 5 s); RSS sampled every "
        "second with psutil, the rows reached read from its input file offset. "
        f"Slope = least squares of RSS over the rows of the second half; flat = "
        f"below {FLAT_MIB_PER_M_ROWS:g} MiB per million rows.",
        "",
        "| run | seconds | rows/s | peak RSS (MiB) | RSS at 10 % / 50 % / 90 % "
        "(MiB) | slope, 2nd half (MiB per M rows) | flat | SQLite (MB) | events "
        "| `--out` (MB) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for run in r["runs"]:
        at = run["rss_mib_at"]
        slope = run["slope_mib_per_m_rows"]
        sq = run["sqlite"]
        kinds = sq.get("events_by_kind")
        events = f"{sq['events']:,}" + (
            " (" + ", ".join(f"{k}: {v:,}" for k, v in kinds.items()) + ")"
            if kinds
            else ""
        )
        flat = "" if run["flat"] is None else ("yes" if run["flat"] else "**no**")
        lines.append(
            f"| {'with' if run['out'] else 'without'} `--out` | "
            f"{run['seconds']:.0f} | {run['rows_per_s']:,.0f} | "
            f"{_mib(run['peak_rss_mib'])} | {_mib(at['10%'])} / {_mib(at['50%'])} / "
            f"{_mib(at['90%'])} | {'' if slope is None else f'{slope:+.2f}'} | "
            f"{flat} | {sq['bytes'] / 1e6:.1f} | {events} | "
            + ("" if run["out_bytes"] is None else f"{run['out_bytes'] / 1e6:.0f}")
            + " |"
        )
    last = r["runs"][-1]["sqlite"]
    faults = (last.get("events_by_kind") or {}).get("fault", last["events"])
    lines += [
        "",
        f"The SQLite file holds {last.get('samples') or 0:,} dashboard samples (the "
        f"newest, `--keep-samples` 200,000 by default) and "
        f"{last.get('bad_rows') or 0:,} bad rows. The {faults:,} fault events "
        f"({100 * faults / r['rows']:.1f} per 100 rows) are the false alarms of "
        "fault-free data at the model's 99 % limits on T² and Q with no alarm "
        "delays: kept, so the events table grows during the soak; the RSS does not.",
    ]
    if r.get("note"):
        lines += ["", r["note"]]
    return "\n".join(lines) + "\n"


#: Markers around the soak section in results.md.
BEGIN, END = "<!-- watch soak: benchmarks/soak.py -->", "<!-- /watch soak -->"


def wrap_markdown(text: str) -> str:
    """The section between markers, so a standalone run can replace it."""
    return f"{BEGIN}\n{text.strip()}\n{END}\n"


def update_results(path: Path, text: str) -> None:
    """Put the section into ``results.md`` (replacing an earlier version)."""
    block = wrap_markdown(text)
    old = path.read_text() if path.exists() else ""
    if BEGIN in old and END in old:
        head, rest = old.split(BEGIN, 1)
        tail = rest.split(END, 1)[1].lstrip("\n")
        new = head + block + tail
    else:
        new = old.rstrip("\n") + "\n\n" + block
    path.write_text(new)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=10_000_000)
    parser.add_argument("--interval", type=float, default=1.0, help="RSS sampling s")
    parser.add_argument("--work", default=str(HERE / "_work"))
    parser.add_argument("--out", default=str(HERE / "soak.json"))
    parser.add_argument(
        "--results-md",
        default=str(HERE / "results.md"),
        help="results.md to put the section into ('' for none)",
    )
    parser.add_argument("--note", default="", help="a sentence for the section")
    parser.add_argument(
        "--keep", action="store_true", help="keep the generated CSV and --out file"
    )
    parser.add_argument(
        "--render-only",
        action="store_true",
        help="only rewrite the section in results.md from the --out JSON",
    )
    args = parser.parse_args(argv)
    if args.render_only:
        results = json.loads(Path(args.out).read_text())
    else:
        results = run(
            rows=args.rows, work=Path(args.work), interval=args.interval, keep=args.keep
        )
        results["command"] = "python benchmarks/soak.py " + " ".join(
            argv if argv is not None else sys.argv[1:]
        )
        results["command"] = results["command"].strip()
    if args.note:
        results["note"] = args.note
    Path(args.out).write_text(json.dumps(results, indent=1, default=str))
    text = to_markdown(results)
    if args.results_md:
        update_results(Path(args.results_md), text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
