"""Scale-out and per-detector speed benchmarks (called by ``benchmarks/run.py``).

Sections:

- ``detectors``: every registered detector's scoring speed in rows/s on one core
  (BLAS limited to one thread with threadpoolctl), the CUSUM kernel, and a bare
  ``X @ P`` of the same rows in the same run as the baseline.
- ``scale``: fit and score of partitioned Parquet (``faultwatch.dask``) with 1
  and 2 worker processes of a fresh ``LocalCluster`` each time: wall time,
  rows/s, the peak RSS of every worker (``ru_maxrss`` read on the worker after
  the job), the speed-up of 2 workers over 1, and the same for a smaller data
  set to show that the memory per worker does not grow with the rows; plus the
  one-process out-of-core fit of the same partitions as a reference.
- ``fleet``: one PCA model per asset for many assets (``faultwatch.fleet``):
  fit + score with 2 workers against the plain loop in one process.
- ``overhead``: scheduler overhead per task (no-op tasks on 2 workers).

Run standalone for just these sections::

    python benchmarks/scale.py --rows 10000000 --assets 1000
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "src"))

M, A = 52, 9
PART_ROWS = 250_000


def _latent_data(n: int, seed: int, m: int = M, a: int = A) -> np.ndarray:
    rng = np.random.default_rng(seed)
    mixing = np.random.default_rng(0).normal(size=(a, m))
    X = rng.normal(size=(n, a)) @ mixing + 0.5 * rng.normal(size=(n, m))
    X *= np.linspace(0.5, 20.0, m)
    X += np.linspace(-100.0, 400.0, m)
    return X


# ---------------------------------------------------------------------------
# every detector, rows/s on one core
# ---------------------------------------------------------------------------


def _process(n: int, seed: int, m: int = 4) -> Any:
    import pandas as pd

    rng = np.random.default_rng(seed)
    latent = np.zeros((n, 2))
    noise = rng.normal(size=(n, 2))
    for t in range(1, n):
        latent[t] = [[0.9, 0.1], [-0.1, 0.8]] @ latent[t - 1] + noise[t]
    mixing = np.random.default_rng(1).normal(size=(2, m))
    values = latent @ mixing + 0.3 * rng.normal(size=(n, m))
    return pd.DataFrame(values, columns=[f"x{i}" for i in range(m)])


def _commanded(n: int, seed: int) -> Any:
    import pandas as pd
    from scipy.signal import lfilter

    rng = np.random.default_rng(seed)
    u = np.repeat(rng.uniform(1.0, 5.0, size=n // 200 + 1), 200)[:n]
    pole = np.exp(-1 / 20)
    y = lfilter([2 * (1 - pole)], [1, -pole], u, zi=[2 * u[0] * pole])[0]
    z = lfilter(
        [1 - np.exp(-1 / 5)], [1, -np.exp(-1 / 5)], y, zi=[y[0] * np.exp(-1 / 5)]
    )[0]
    return pd.DataFrame(
        {
            "u": u,
            "y": y + 0.02 * rng.normal(size=n),
            "z": z + 0.02 * rng.normal(size=n),
        }
    )


def bench_detectors(n_score: int, repeats: int = 3) -> dict:
    """Scoring rows/s per core of every registered detector (2 outputs for the
    command-driven ones, 4 variables for the others, 52 for PCA too)."""
    from threadpoolctl import threadpool_limits

    from faultwatch._base import detector_for_method, detector_methods
    from faultwatch.sequential import cusum

    fast = {
        "calibrated-cva": {"lags": 2, "window": 5},
        "cva": {"lags": 2},
        "cva-mewma": {"lags": 2},
        "dpca": {"lags": 2},
    }
    out: dict[str, Any] = {"n_score": n_score, "detectors": {}}
    with threadpool_limits(1):
        X = np.random.default_rng(2).normal(size=(n_score, M))
        P = np.linalg.qr(np.random.default_rng(0).normal(size=(M, A)))[0]
        out["bare_matmul_52x9_s"] = _median(lambda: X @ P, repeats)
        cases = []
        for method in sorted(detector_methods()):
            cls = detector_for_method(method)
            params = dict(fast.get(method, {}))
            if cls.needs_commands:
                params["inputs"] = ["u"]
                train, test = _commanded(6000, 1), _commanded(n_score, 2)
            else:
                train, test = _process(6000, 1), _process(n_score, 2)
            cases.append((method, cls, params, train, test))
        wide_train = _latent_data(100_000, 3)
        wide_test = _latent_data(n_score, 4)
        for method, cls, params, train, test in cases:
            try:
                detector = cls(**params).fit(train)
                detector.evaluate(test.iloc[:1000])  # compiled kernels loaded first
                seconds = _median(lambda d=detector, t=test: d.evaluate(t), repeats)
            except Exception as exc:  # a detector that cannot run here is reported
                out["detectors"][method] = {"error": f"{type(exc).__name__}: {exc}"}
                continue
            out["detectors"][method] = {
                "variables": int(test.shape[1]),
                "seconds": seconds,
                "rows_per_s": n_score / seconds,
            }
        from faultwatch import PCAMonitor

        pca = PCAMonitor(n_components=A).fit(wide_train)
        pca.evaluate(wide_test[:1000])
        seconds = _median(lambda: pca.evaluate(wide_test), repeats)
        out["detectors"]["pca (52 variables)"] = {
            "variables": M,
            "seconds": seconds,
            "rows_per_s": n_score / seconds,
            "vs_bare_matmul": seconds / out["bare_matmul_52x9_s"],
        }
        eps = np.random.default_rng(5).normal(size=(n_score, 2))
        cusum(eps[:10], 0.5)
        seconds = _median(lambda: cusum(eps, 0.5), repeats)
        out["detectors"]["cusum kernel (2 channels)"] = {
            "variables": 2,
            "seconds": seconds,
            "rows_per_s": n_score / seconds,
        }
    return out


def _median(func: Any, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        func()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


# ---------------------------------------------------------------------------
# partitioned Parquet on 1 and 2 workers
# ---------------------------------------------------------------------------


def _write_partitions(root: Path, n_rows: int) -> Path:
    """``n_rows`` x 52 as Hive-style Parquet partitions of 250,000 rows."""
    import pandas as pd

    folder = root / f"parts_{n_rows}x{M}"
    marker = folder / "_complete"
    if marker.exists():
        return folder
    shutil.rmtree(folder, ignore_errors=True)
    names = [f"x{i}" for i in range(M)]
    for k, lo in enumerate(range(0, n_rows, PART_ROWS)):
        rows = min(PART_ROWS, n_rows - lo)
        frame = pd.DataFrame(_latent_data(rows, 1000 + k), columns=names)
        frame.insert(0, "time", np.arange(lo, lo + rows, dtype=np.float64))
        part = folder / f"chunk={k:04d}"
        part.mkdir(parents=True)
        frame.to_parquet(part / "part-0.parquet", index=False, row_group_size=65536)
    marker.write_text("ok")
    return folder


def _peak_rss_mb() -> float:
    """This process's own peak resident memory (MB): ``VmHWM`` of
    ``/proc/self/status`` where there is one. ``ru_maxrss`` is no good for a Dask
    worker: the nanny forks it from the benchmark's process, and Linux keeps the
    parent's high-water mark through the fork and the exec (measured: a worker
    "peaking" at 1.8 GB before its first task)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _reset_peak() -> None:
    """Start the high-water mark again from the current resident memory (Linux:
    ``5`` to ``/proc/self/clear_refs``); nothing elsewhere."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass


def _warm() -> None:
    """Import on a worker what the jobs use (so the timings are steady state)."""
    import pyarrow.parquet  # noqa: F401
    import scipy.stats  # noqa: F401

    import faultwatch.dask
    import faultwatch.fleet
    import faultwatch.io
    import faultwatch.monitor  # noqa: F401

    _reset_peak()


def _timed_job(workers: int, job: Any) -> dict:
    """Run ``job(client)`` on a fresh local cluster; time and worker peaks."""
    from faultwatch.dask import open_client

    with open_client(workers) as client:
        client.run(_warm)
        base = client.run(_peak_rss_mb)
        start = time.perf_counter()
        job(client)
        seconds = time.perf_counter() - start
        peaks = client.run(_peak_rss_mb)
    return {
        "workers": workers,
        "seconds": seconds,
        "worker_peak_rss_mb": sorted(peaks.values()),
        "worker_start_rss_mb": sorted(base.values()),
    }


def bench_scale(rows: list[int], work: Path) -> dict:
    from faultwatch import PCAMonitor
    from faultwatch.dask import find_partitions, fit_partitions, score_partitions
    from faultwatch.io.batches import fit_table_out_of_core

    out: dict[str, Any] = {"part_rows": PART_ROWS, "runs": []}
    for n in rows:
        folder = _write_partitions(work, n)
        parts = find_partitions(folder)
        size_mb = sum(Path(p.path).stat().st_size for p in parts) / 2**20
        # one process, no Dask: the out-of-core reader over the partitions
        start = time.perf_counter()
        for p in parts:
            fit_table_out_of_core(p.path, monitor=PCAMonitor(n_components=A))
        single = time.perf_counter() - start
        entry: dict[str, Any] = {
            "rows": n,
            "partitions": len(parts),
            "data_mb": size_mb,
            "one_process_fit_s": single,
        }
        models = {}
        for workers in (1, 2):

            def fit_job(
                client: Any, parts: list = parts, models: dict = models
            ) -> None:
                models["m"] = fit_partitions(
                    parts, PCAMonitor(n_components=A), client=client
                )

            fit = _timed_job(workers, fit_job)
            model = models["m"].with_params(threshold="combined")
            target = work / f"scores_{n}_{workers}"

            def score_job(
                client: Any, parts: list = parts, model: Any = model, target=target
            ) -> None:
                score_partitions(model, parts, target, client=client)

            score = _timed_job(workers, score_job)
            shutil.rmtree(target, ignore_errors=True)
            entry[f"fit_{workers}"] = fit
            entry[f"score_{workers}"] = score
        for kind in ("fit", "score"):
            entry[f"{kind}_speedup"] = (
                entry[f"{kind}_1"]["seconds"] / entry[f"{kind}_2"]["seconds"]
            )
        out["runs"].append(entry)
        fits = [entry[f"fit_{w}"]["seconds"] for w in (1, 2)]
        scores = [entry[f"score_{w}"]["seconds"] for w in (1, 2)]
        print(
            f"scale {n:,}: fit {fits[0]:.1f}/{fits[1]:.1f} s, "
            f"score {scores[0]:.1f}/{scores[1]:.1f} s",
            file=sys.stderr,
            flush=True,
        )
    return out


# ---------------------------------------------------------------------------
# fleets and scheduler overhead
# ---------------------------------------------------------------------------


def _write_fleet(root: Path, assets: int, rows: int, m: int = 8) -> tuple[Path, Path]:
    import pandas as pd

    folder = root / f"fleet_{assets}x{rows}"
    if (folder / "_complete").exists():
        return folder / "train", folder / "test"
    shutil.rmtree(folder, ignore_errors=True)
    names = [f"s{i}" for i in range(m)]
    for i in range(assets):
        for split, seed in (("train", 2 * i), ("test", 2 * i + 1)):
            X = _latent_data(rows, 50_000 + seed, m=m, a=3)
            if split == "test" and i % 10 == 0:
                X[rows // 2 :, 1] += 15.0
            frame = pd.DataFrame(X, columns=names)
            frame.insert(0, "time", np.arange(rows, dtype=np.float64))
            part = folder / split / f"asset=A{i:04d}"
            part.mkdir(parents=True)
            frame.to_parquet(part / "part-0.parquet", index=False)
    (folder / "_complete").write_text("ok")
    return folder / "train", folder / "test"


def bench_fleet(assets: int, rows: int, work: Path) -> dict:
    from faultwatch.dask import open_client
    from faultwatch.fleet import fit_fleet, monitor_fleet

    train, test = _write_fleet(work, assets, rows)
    params = {"n_components": 3}
    out: dict[str, Any] = {"assets": assets, "rows_per_asset": rows, "variables": 8}
    start = time.perf_counter()
    fit_fleet(train, work / "fleet_models_local", params=params, engine="local")
    monitor_fleet(
        work / "fleet_models_local", test, work / "fleet_out_local", engine="local"
    )
    out["loop_s"] = time.perf_counter() - start
    with open_client(2) as client:
        client.run(_warm)
        start = time.perf_counter()
        fit_fleet(train, work / "fleet_models", params=params, client=client)
        fitted = time.perf_counter()
        report = monitor_fleet(
            work / "fleet_models", test, work / "fleet_out", client=client
        )
        out["dask_fit_s"] = fitted - start
        out["dask_score_s"] = time.perf_counter() - fitted
    out["dask_s"] = out["dask_fit_s"] + out["dask_score_s"]
    out["speedup"] = out["loop_s"] / out["dask_s"]
    out["alarmed_assets"] = int((report.summary["alarm_share"] > 0.2).sum())
    for name in ("fleet_models_local", "fleet_out_local", "fleet_models", "fleet_out"):
        shutil.rmtree(work / name, ignore_errors=True)
    return out


def _noop(x: int) -> int:
    return x


def bench_overhead(tasks: int) -> dict:
    from faultwatch.dask import open_client

    with open_client(2) as client:
        client.run(lambda: None)
        start = time.perf_counter()
        futures = client.map(_noop, range(tasks), pure=False)
        client.gather(futures)
        seconds = time.perf_counter() - start
    return {"tasks": tasks, "seconds": seconds, "ms_per_task": 1000 * seconds / tasks}


def run(
    *, rows: list[int], assets: int, asset_rows: int, score_rows: int, work: Path
) -> dict:
    """All sections (for ``benchmarks/run.py``)."""
    import cloudpickle

    # the worker-side helpers here reach the workers by value (this file is not
    # importable there)
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    results: dict[str, Any] = {
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "load_before": list(os.getloadavg()),
    }
    for name, step in (
        ("detectors", lambda: bench_detectors(score_rows)),
        ("overhead", lambda: bench_overhead(2000)),
        ("fleet", lambda: bench_fleet(assets, asset_rows, work)),
        ("scale", lambda: bench_scale(rows, work)),
    ):
        start = time.perf_counter()
        results[name] = step()
        print(f"{name}: {time.perf_counter() - start:.1f} s", file=sys.stderr)
    results["load_after"] = list(os.getloadavg())
    results["cpu_pressure_after"] = _cpu_pressure()
    return results


def _cpu_pressure() -> str | None:
    """Linux PSI: the share of time some task waited for a CPU (other jobs)."""
    try:
        return Path("/proc/pressure/cpu").read_text().splitlines()[0]
    except OSError:
        return None


def to_markdown(r: dict) -> str:
    """The scale-out sections of ``results.md``."""
    lines: list[str] = []
    det = r.get("detectors")
    if det:
        lines += [
            "",
            f"## Every detector: scoring rows/s on one core ({det['n_score']:,} rows)",
            "",
            "BLAS limited to one thread (threadpoolctl). Baseline in the same run: "
            f"a bare `X @ P` of {det['n_score']:,} x 52 by 52 x 9 took "
            f"{det['bare_matmul_52x9_s']:.4f} s.",
            "",
            "| detector | variables | M rows/s | target >= 1 M rows/s |",
            "| --- | --- | --- | --- |",
        ]
        for name, d in det["detectors"].items():
            if "error" in d:
                lines.append(f"| {name} | | not run: {d['error']} | |")
                continue
            rate = d["rows_per_s"] / 1e6
            extra = (
                f" ({d['vs_bare_matmul']:.2f}x the bare product)"
                if "vs_bare_matmul" in d
                else ""
            )
            lines.append(
                f"| {name} | {d['variables']} | {rate:.2f}{extra} | "
                f"{'met' if rate >= 1 else '**missed**'} |"
            )
    sc = r.get("scale")
    if sc:
        lines += [
            "",
            "## Scale-out: partitioned Parquet on a LocalCluster (`faultwatch.dask`)",
            "",
            f"52 variables, partitions of {sc['part_rows']:,} rows (one Parquet file "
            "each, Hive layout); PCA with 9 components; scoring with the combined "
            "threshold (window state carried across partitions). A fresh cluster "
            "per job; worker peak = `VmHWM` of each worker process after the "
            "job. The machine has 2 cores shared with other jobs.",
        ]
        if sc.get("command"):
            loads = " ".join(f"{v:.1f}" for v in sc.get("load_before") or [])
            after = " ".join(f"{v:.1f}" for v in sc.get("load_after") or [])
            lines += [
                "",
                f"This table was measured on its own: {sc.get('date', '')}, "
                f"`{sc['command']}`; load average {loads} before and {after} after.",
            ]
        if sc.get("note"):
            lines += ["", str(sc["note"])]
        lines += [
            "",
            "Targets: 2 workers >= 1.7x one on the largest fit; peak memory per "
            "worker < 1 GB, flat as the rows grow.",
        ]
        lines += [
            "",
            "| rows | data | job | workers | seconds | M rows/s | peak RSS per "
            "worker (MB) | speed-up 2 vs 1 |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        for e in sc["runs"]:
            for kind in ("fit", "score"):
                for w in (1, 2):
                    job = e[f"{kind}_{w}"]
                    speed = f"{e[f'{kind}_speedup']:.2f}x" if w == 2 else ""
                    peaks = ", ".join(f"{p:.0f}" for p in job["worker_peak_rss_mb"])
                    lines.append(
                        f"| {e['rows']:,} | {e['data_mb']:.0f} MB | {kind} | {w} | "
                        f"{job['seconds']:.1f} | {e['rows'] / job['seconds'] / 1e6:.2f}"
                        f" | {peaks} | {speed} |"
                    )
            lines.append(
                f"| {e['rows']:,} | | fit, one process (out-of-core reader, no "
                f"Dask) | - | {e['one_process_fit_s']:.1f} | "
                f"{e['rows'] / e['one_process_fit_s'] / 1e6:.2f} | | |"
            )
    fl = r.get("fleet")
    if fl:
        lines += [
            "",
            f"## Fleet: {fl['assets']:,} assets x {fl['rows_per_asset']:,} rows x "
            f"{fl['variables']} variables (`faultwatch.fleet`)",
            "",
            "| how | fit + score seconds |",
            "| --- | --- |",
            f"| plain loop in one process (`engine='local'`) | {fl['loop_s']:.1f} |",
            f"| Dask, 2 workers (fit {fl['dask_fit_s']:.1f} s + score "
            f"{fl['dask_score_s']:.1f} s) | {fl['dask_s']:.1f} |",
            "",
            f"Speed-up {fl['speedup']:.2f}x; target: 1,000 assets in < 60 s on 2 "
            f"cores: {'met' if fl['dask_s'] < 60 else '**missed**'}"
            + ("" if fl["assets"] == 1000 else " (measured at another size)")
            + f". {fl['alarmed_assets']} assets with > 20 % alarms "
            "(every tenth has a sensor bias).",
        ]
    ov = r.get("overhead")
    if ov:
        lines += [
            "",
            f"Scheduler overhead: {ov['tasks']:,} no-op tasks on 2 workers took "
            f"{ov['seconds']:.2f} s, {ov['ms_per_task']:.2f} ms per task.",
        ]
    return "\n".join(lines) + "\n"


#: Markers around the scale-out sections in results.md.
BEGIN, END = "<!-- scale-out: benchmarks/scale.py -->", "<!-- /scale-out -->"


def wrap_markdown(text: str) -> str:
    """The sections between markers, so a standalone run can replace them."""
    return f"{BEGIN}\n{text.strip()}\n{END}\n"


def update_results(path: Path, text: str, command: str, results: dict) -> None:
    """Put the sections into ``results.md`` (replacing an earlier version)."""

    def load(key: str) -> str:
        return " ".join(f"{v:.1f}" for v in results.get(key) or [])

    stamp = (
        f"\n_Scale-out sections run {results.get('date', '')}; command "
        f"`{command}`; load average (1, 5, 15 min) {load('load_before')} before "
        f"and {load('load_after')} after the run on {os.cpu_count()} CPUs; CPU "
        f"pressure after the run `{results.get('cpu_pressure_after')}` (the share "
        "of time some task waited for a CPU: other jobs on the machine). With the "
        "cores already busy, a second worker cannot run faster than one: read "
        "the speed-ups with that in mind._\n\n"
    )
    block = wrap_markdown(stamp + text)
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
    parser.add_argument(
        "--rows",
        type=int,
        nargs="+",
        default=[2_000_000, 10_000_000],
        help="partitioned data sizes (default 2 M and 10 M rows)",
    )
    parser.add_argument("--assets", type=int, default=1000)
    parser.add_argument("--asset-rows", type=int, default=10_000)
    parser.add_argument("--score-rows", type=int, default=200_000)
    parser.add_argument("--work", default=str(HERE / "_work"))
    parser.add_argument("--out", default=str(HERE / "scale.json"))
    parser.add_argument(
        "--results-md",
        default=str(HERE / "results.md"),
        help="results.md to put the sections into ('' for none)",
    )
    parser.add_argument(
        "--render-only",
        action="store_true",
        help="only rewrite the sections in results.md from the --out JSON",
    )
    args = parser.parse_args(argv)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    if args.render_only:
        results = json.loads(Path(args.out).read_text())
    else:
        results = run(
            rows=args.rows,
            assets=args.assets,
            asset_rows=args.asset_rows,
            score_rows=args.score_rows,
            work=work,
        )
        results["command"] = "python benchmarks/scale.py " + " ".join(
            argv if argv is not None else sys.argv[1:]
        )
        Path(args.out).write_text(json.dumps(results, indent=1, default=str))
    text = to_markdown(results)
    if args.results_md:
        command = results.get("command", "python benchmarks/scale.py").strip()
        update_results(Path(args.results_md), text, command, results)
    print(text)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("MALLOC_ARENA_MAX", "2")
    sys.exit(main())
