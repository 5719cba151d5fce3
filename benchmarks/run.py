"""faultwatch speed and memory benchmarks; writes results.md and results.json.

Run from the repository root (``make bench`` does it in ``benchmarks/.venv``, which
has the pinned requirements plus the peers process-improve and bibmon)::

    python benchmarks/run.py            # the full run (several minutes)
    python benchmarks/run.py --quick    # a small smoke run

Everything is measured in one process, one run, so the ratios hold on a noisy
machine; each time is the median of several repeats. Peers that are not
installed are reported as such. This script installs nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import textwrap
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "src"))

from faultwatch import PCAMonitor  # noqa: E402
from faultwatch.streaming import OnlineMonitor  # noqa: E402
from faultwatch.thresholds import time_varying_threshold  # noqa: E402
from faultwatch.wavelets import CausalWaveletDenoiser, WaveletDenoiser  # noqa: E402

M, A = 52, 9


def _median_times(funcs: dict[str, Callable[[], Any]], repeats: int) -> dict:
    """Median time of each function, the functions run in turn in every repeat
    (so that a change of the machine's speed during the run, as other jobs start
    or stop, falls on all of them alike and their ratios stay fair)."""
    times: dict[str, list[float]] = {name: [] for name in funcs}
    for _ in range(repeats):
        for name, func in funcs.items():
            start = time.perf_counter()
            func()
            times[name].append(time.perf_counter() - start)
    return {name: statistics.median(t) for name, t in times.items()}


def _median_time(func: Callable[[], Any], repeats: int) -> float:
    """Median time of one function over ``repeats`` calls."""
    return _median_times({"": func}, repeats)[""]


def _data(n: int, seed: int) -> np.ndarray:
    """Correlated process-like data: 9 latent factors plus noise, offset and scaled."""
    rng = np.random.default_rng(seed)
    mixing = np.random.default_rng(0).normal(size=(A, M))
    X = np.empty((n, M))
    step = 250_000
    for lo in range(0, n, step):
        k = min(step, n - lo)
        X[lo : lo + k] = rng.normal(size=(k, A)) @ mixing + 0.5 * rng.normal(
            size=(k, M)
        )
    X *= np.linspace(0.5, 20.0, M)
    X += np.linspace(-100.0, 400.0, M)
    return X


def _version(name: str) -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return None


def _blas_info() -> dict[str, Any]:
    info: dict[str, Any] = {
        "numpy": np.__version__,
        "numba": _version("numba"),
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "env": {
            k: os.environ.get(k)
            for k in (
                "OPENBLAS_NUM_THREADS",
                "OPENBLAS_CORETYPE",
                "OMP_NUM_THREADS",
                "MKL_NUM_THREADS",
            )
        },
    }
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            config = np.show_config(mode="dicts")
        blas = config.get("Build Dependencies", {}).get("blas", {})
        info["blas"] = {
            k: blas.get(k) for k in ("name", "version", "openblas configuration")
        }
    except Exception as exc:  # informational only
        info["blas"] = f"unavailable ({exc})"
    return info


def _peer(name: str):
    try:
        if name == "process-improve":
            from process_improve.multivariate.methods import PCA, MCUVScaler

            return PCA, MCUVScaler
        import bibmon

        return bibmon
    except Exception as exc:
        return f"not installed ({type(exc).__name__})"


# ---------------------------------------------------------------------------
# sections
# ---------------------------------------------------------------------------


def _one_blas_thread():
    """BLAS limited to one thread (threadpoolctl) for faultwatch and its baseline,
    so both run with the same BLAS threads ("per core")."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(1)


#: Suffix of a peer's row measured with the machine's default BLAS threads; the
#: row without it is the same call with one BLAS thread, as faultwatch runs.
DEFAULT_THREADS = " [default BLAS threads]"


def _peer_times(name: str, func: Callable[[], Any], repeats: int) -> dict:
    """A peer's median time with one BLAS thread (the same as faultwatch and the
    baseline: the targets' row) and with the machine's default threads."""
    with _one_blas_thread():
        one = _median_time(func, repeats)
    return {name: one, name + DEFAULT_THREADS: _median_time(func, repeats)}


def bench_scoring(n_fit: int, n_score: int, repeats: int, peer_repeats: int) -> dict:
    train, X = _data(n_fit, 1), _data(n_score, 2)
    model = PCAMonitor(n_components=A).fit(train)
    P = model.loadings_[:, :A].copy()
    online = OnlineMonitor(model)

    def online_score():
        online.reset()
        online.update(X)

    model.evaluate(X[:10])  # compiled kernels loaded before timing
    with _one_blas_thread():
        rows = _median_times(
            {
                "bare X @ P": lambda: X @ P,
                "faultwatch PCAMonitor.evaluate": lambda: model.evaluate(X),
                "faultwatch OnlineMonitor.update (one chunk)": online_score,
            },
            repeats,
        )
    # sanity: the same numbers
    online.reset()
    np.testing.assert_allclose(online.update(X).q, model.evaluate(X).q, rtol=1e-10)
    notes = {}
    pi = _peer("process-improve")
    if isinstance(pi, tuple):
        PCA, MCUVScaler = pi
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            scaler = MCUVScaler().fit(train)
            pca = PCA(n_components=A).fit(scaler.transform(train))

            def pi_score():
                out = pca.diagnose(scaler.transform(X))
                return out.hotellings_t2.iloc[:, -1], out.spe

            rows.update(
                _peer_times(
                    "process-improve PCA.diagnose (T2 + SPE)", pi_score, peer_repeats
                )
            )
    else:
        notes["process-improve"] = pi
    bm = _peer("bibmon")
    if not isinstance(bm, str):
        import pandas as pd

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            peer = bm.PCA(ncomp=A)
            peer.pre_train(pd.DataFrame(train))
            peer.train()

            def bm_score():
                peer.pre_test(pd.DataFrame(X))
                peer.test()
                return peer.SPE_test

            rows.update(
                _peer_times("bibmon PCA.test (SPE only)", bm_score, peer_repeats)
            )
    else:
        notes["bibmon"] = bm
    return {"seconds": rows, "notes": notes, "n_fit": n_fit, "n_score": n_score}


def bench_fitting(n_fit: int, repeats: int, peer_repeats: int) -> dict:
    X = _data(n_fit, 3)

    def bare():
        return np.linalg.eigh(X.T @ X)

    PCAMonitor(n_components=A).fit(X[:100])  # compiled kernels loaded before timing
    with _one_blas_thread():
        rows = _median_times(
            {
                "bare X.T @ X + eigh": bare,
                "faultwatch PCAMonitor.fit": lambda: PCAMonitor(n_components=A).fit(X),
            },
            3 * repeats,  # a fit of 100 000 rows takes 20 ms: more repeats
        )
    notes = {}
    pi = _peer("process-improve")
    if isinstance(pi, tuple):
        PCA, MCUVScaler = pi
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rows.update(
                _peer_times(
                    "process-improve MCUVScaler + PCA.fit",
                    lambda: PCA(n_components=A).fit(MCUVScaler().fit_transform(X)),
                    peer_repeats,
                )
            )
    else:
        notes["process-improve"] = pi
    bm = _peer("bibmon")
    if not isinstance(bm, str):
        import pandas as pd

        def bm_fit():
            peer = bm.PCA(ncomp=A)
            peer.pre_train(pd.DataFrame(X))
            peer.train()

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rows.update(_peer_times("bibmon pre_train + train", bm_fit, peer_repeats))
    else:
        notes["bibmon"] = bm
    return {"seconds": rows, "notes": notes, "n_fit": n_fit}


def bench_thresholds(n: int, repeats: int) -> dict:
    rng = np.random.default_rng(4)
    stat = rng.chisquare(5, size=n)
    rates = {}
    for kind in ("adaptive", "combined", "vsa"):
        seconds = _median_time(
            lambda kind=kind: time_varying_threshold(stat, 15.0, kind=kind, window=200),
            repeats,
        )
        rates[kind] = n / seconds
    return {"samples_per_second": rates, "n": n, "window": 200}


def bench_wavelets(n: int, n_causal: int, repeats: int) -> dict:
    X = _data(n, 5)
    offline = WaveletDenoiser().fit(X[:100_000])
    offline_s = _median_time(lambda: offline.transform(X), repeats)
    causal = CausalWaveletDenoiser().fit(X[:20_000])
    part = X[:n_causal]
    causal_s = _median_time(lambda: causal.transform(part), max(1, repeats // 2))
    return {
        "n": n,
        "offline_seconds": offline_s,
        "causal_rows_measured": n_causal,
        "causal_seconds_measured": causal_s,
        "causal_seconds_extrapolated": causal_s * n / n_causal,
    }


def bench_online(n_rows: int) -> dict:
    train = _data(20_000, 6)
    X = _data(n_rows, 7)
    out = {}
    for kind in ("fixed", "combined"):
        model = PCAMonitor(n_components=A, threshold=kind).fit(train)
        for chunk in (1, 10, 100, 1000):
            online = OnlineMonitor(model)
            rows = min(n_rows, 20_000 if chunk == 1 else n_rows)
            parts = [X[i : i + chunk] for i in range(0, rows, chunk)]
            if chunk == 1:
                parts = [p[0] for p in parts]
            latencies = np.empty(len(parts))
            update = online.update
            clock = time.perf_counter
            for i, part in enumerate(parts):
                start = clock()
                update(part)
                latencies[i] = clock() - start
            out[f"{kind}/{chunk}"] = {
                "threshold": kind,
                "chunk": chunk,
                "rows_per_second": chunk * len(parts) / latencies.sum(),
                "median_us": float(np.median(latencies) * 1e6),
                "p99_us": float(np.percentile(latencies, 99) * 1e6),
                "updates": len(parts),
            }
    return out


_MEMORY_SNIPPET = textwrap.dedent(
    """
    import json, resource, sys, time
    sys.path.insert(0, {src!r})
    from faultwatch import PCAMonitor
    from faultwatch.io.batches import fit_table_out_of_core
    start = time.perf_counter()
    model = fit_table_out_of_core({path!r}, monitor=PCAMonitor(n_components=9))
    hwm = None
    try:  # peak RSS of this process image (ru_maxrss may keep the parent's)
        with open("/proc/self/status") as handle:
            for line in handle:
                if line.startswith("VmHWM:"):
                    hwm = int(line.split()[1]) / 1024
    except OSError:
        pass
    print(json.dumps({{"seconds": time.perf_counter() - start,
                       "max_rss_mb": """
    """resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                       "vm_hwm_mb": hwm, "n_samples": model.n_samples_}}))
    """
)


def bench_memory(n_rows: int, work: Path) -> dict:
    import pyarrow as pa
    import pyarrow.parquet as pq

    work.mkdir(parents=True, exist_ok=True)
    path = work / f"fit_{n_rows}x{M}.parquet"
    if not path.exists() or pq.ParquetFile(path).metadata.num_rows != n_rows:
        names = [f"x{i}" for i in range(M)]
        temporary = path.with_suffix(".tmp")
        step = 250_000
        schema = pa.schema([(name, pa.float64()) for name in names])
        with pq.ParquetWriter(temporary, schema, compression="snappy") as writer:
            for lo in range(0, n_rows, step):
                block = _data(min(step, n_rows - lo), 100 + lo // step)
                writer.write_table(
                    pa.Table.from_arrays(
                        [pa.array(block[:, j]) for j in range(M)], schema=schema
                    )
                )
        os.replace(temporary, path)
    snippet = _MEMORY_SNIPPET.format(src=str(HERE.parent / "src"), path=str(path))
    run = subprocess.run(
        [sys.executable, "-c", snippet], capture_output=True, text=True, check=True
    )
    result = json.loads(run.stdout.strip().splitlines()[-1])
    result.update({"n_rows": n_rows, "file_mb": path.stat().st_size / 2**20})
    return result


def bench_cli_start(repeats: int) -> dict:
    """Wall time of ``faultwatch --version`` / ``--help`` in fresh processes (median).

    Uses the installed ``faultwatch`` script next to this interpreter when there is
    one (what a user runs), else ``python -m faultwatch.cli`` on ``src``. A bare
    ``python -c pass`` is timed too, for the interpreter's own start-up.
    """
    script = Path(sys.executable).with_name("faultwatch")
    if script.exists():
        command, how = [str(script)], str(script.name)
    else:
        command, how = (
            [sys.executable, "-m", "faultwatch.cli"],
            "python -m faultwatch.cli",
        )
    env = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join(
            [str(HERE.parent / "src"), *filter(None, [os.environ.get("PYTHONPATH")])]
        ),
    )

    def median_run(argv: list[str]) -> float:
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            subprocess.run(argv, capture_output=True, check=True, env=env)
            times.append(time.perf_counter() - start)
        return statistics.median(times)

    seconds = {
        "python -c pass": median_run([sys.executable, "-c", "pass"]),
        "faultwatch --version": median_run([*command, "--version"]),
        "faultwatch --help": median_run([*command, "--help"]),
    }
    return {"seconds": seconds, "repeats": repeats, "how": how}


_KERNELS_SNIPPET = textwrap.dedent(
    """
    import json, sys, time
    sys.path.insert(0, {src!r})
    start = time.perf_counter()
    import numpy as np
    from faultwatch import _kernels as K
    out = {{"import faultwatch._kernels": time.perf_counter() - start}}
    e = np.random.default_rng(0).normal(size=(10, 3))
    P = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 2)))[0].copy()
    calls = {{
        "cusum_kernel": lambda: K.cusum_kernel(
            e, 0.5, np.inf, np.zeros(3), np.zeros(3), np.empty((10, 2, 3)), np.empty(10)
        ),
        "quadratic_form_kernel": lambda: K.quadratic_form_kernel(
            e, np.eye(3), np.empty(10)
        ),
        "mewma_norm_kernel": lambda: K.mewma_norm_kernel(
            e, 0.3, np.zeros(3), np.ones(10), np.empty(10)
        ),
        "low_pass_bank": lambda: K.low_pass_bank(
            e, np.array([0.5, 0.9]), np.zeros(6), np.empty((10, 6)), 0
        ),
        "pca_block_statistics": lambda: K.pca_block_statistics(
            e, np.zeros(3), np.ones(3), P, P.T.copy(), np.ones(2), 4,
            np.empty(10), np.empty(10)
        ),
        "center_block": lambda: K.center_block(
            e, 0, 10, np.empty(3), np.empty((10, 3))
        ),
    }}
    for name, call in calls.items():
        start = time.perf_counter()
        call()
        out[name] = time.perf_counter() - start
    print(json.dumps(out))
    """
)


def bench_kernels() -> dict:
    """First-call cost of the compiled kernels in fresh processes: compiling
    (empty numba cache) and loading the cached code (the same cache again)."""
    import tempfile

    snippet = _KERNELS_SNIPPET.format(src=str(HERE.parent / "src"))
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("compile", "cached"):
            run = subprocess.run(
                [sys.executable, "-c", snippet],
                capture_output=True,
                text=True,
                check=True,
                env=env,
            )
            out[label] = json.loads(run.stdout.strip().splitlines()[-1])
    return out


def bench_single_thread_matmul(n_score: int) -> float | None:
    """The bare matmul again with one BLAS thread (context for the ratio)."""
    snippet = textwrap.dedent(
        f"""
        import statistics, time, numpy as np
        X = np.random.default_rng(2).normal(size=({n_score}, {M}))
        P = np.linalg.qr(np.random.default_rng(0).normal(size=({M}, {A})))[0]
        t = []
        for _ in range(3):
            s = time.perf_counter(); X @ P; t.append(time.perf_counter() - s)
        print(statistics.median(t))
        """
    )
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    try:
        run = subprocess.run(
            [sys.executable, "-c", snippet],
            capture_output=True,
            text=True,
            check=True,
            env=env,
        )
        return float(run.stdout.strip())
    except (subprocess.CalledProcessError, ValueError):
        return None


# ---------------------------------------------------------------------------
# report
# ---------------------------------------------------------------------------


def _target(ok: bool, text: str) -> str:
    return ("met" if ok else "MISSED") + f" ({text})"


def evaluate_targets(r: dict) -> list[dict]:
    targets = []
    s = r["scoring"]["seconds"]
    bare = s["bare X @ P"]
    for name in (
        "faultwatch PCAMonitor.evaluate",
        "faultwatch OnlineMonitor.update (one chunk)",
    ):
        ratio = s[name] / bare
        targets.append(
            {
                "target": f"scoring ({name}) within 2x of bare X @ P",
                "value": f"{ratio:.2f}x",
                "ok": ratio <= 2.0,
                "by": None if ratio <= 2.0 else f"{ratio / 2.0:.2f}x over",
            }
        )
    # the peers compute the statistics only: PCAMonitor.evaluate is the like-for-
    # like call (the targets); the online monitor also builds the alarm events
    # (19 551 of them in this chunk), so its ratios are context
    for ours, target in (
        ("faultwatch PCAMonitor.evaluate", True),
        ("faultwatch OnlineMonitor.update (one chunk)", False),
    ):
        for peer, need in (
            ("process-improve PCA.diagnose (T2 + SPE)", 20.0),
            ("bibmon PCA.test (SPE only)", 40.0),
        ):
            for suffix in ("", DEFAULT_THREADS):
                if peer + suffix not in s:
                    continue
                speedup = s[peer + suffix] / s[ours]
                if target and not suffix:
                    targets.append(
                        {
                            "target": f"scoring ({ours}) at least {need:g}x faster "
                            f"than {peer}",
                            "value": f"{speedup:.1f}x",
                            "ok": speedup >= need,
                            "by": None
                            if speedup >= need
                            else f"{need / speedup:.2f}x short",
                        }
                    )
                else:
                    why = (
                        "the peer on every core"
                        if suffix
                        else "events built besides the statistics"
                    )
                    targets.append(
                        {
                            "target": f"(context: {why}) {ours} vs {peer}{suffix}",
                            "value": f"{speedup:.1f}x",
                            "ok": None,
                            "by": None,
                        }
                    )
    f = r["fitting"]["seconds"]
    ratio = f["faultwatch PCAMonitor.fit"] / f["bare X.T @ X + eigh"]
    targets.append(
        {
            "target": "fitting within 1.5x of X.T @ X + eigh",
            "value": f"{ratio:.2f}x",
            "ok": ratio <= 1.5,
            "by": None if ratio <= 1.5 else f"{ratio / 1.5:.2f}x over",
        }
    )
    worst = min(r["thresholds"]["samples_per_second"].values())
    targets.append(
        {
            "target": "thresholds >= 20 M samples/s (slowest kind)",
            "value": f"{worst / 1e6:.1f} M/s",
            "ok": worst >= 20e6,
            "by": None if worst >= 20e6 else f"{20e6 / worst:.2f}x short",
        }
    )
    for kind in ("fixed", "combined"):
        one = r["online"][f"{kind}/1"]["median_us"]
        targets.append(
            {
                "target": f"single-row update median <= 30 us ({kind})",
                "value": f"{one:.1f} us",
                "ok": one <= 30,
                "by": None if one <= 30 else f"{one / 30:.2f}x over",
            }
        )
        rate = r["online"][f"{kind}/1000"]["rows_per_second"]
        targets.append(
            {
                "target": f"chunks of 1000 >= 2 M rows/s ({kind})",
                "value": f"{rate / 1e6:.2f} M rows/s",
                "ok": rate >= 2e6,
                "by": None if rate >= 2e6 else f"{2e6 / rate:.2f}x short",
            }
        )
    for name, sec in r.get("cli_start", {}).get("seconds", {}).items():
        if name.startswith("faultwatch"):
            targets.append(
                {
                    "target": f"`{name}` starts in under 0.3 s",
                    "value": f"{sec:.3f} s",
                    "ok": sec < 0.3,
                    "by": None if sec < 0.3 else f"{sec / 0.3:.2f}x over",
                }
            )
    # VmHWM is this process image's own peak; ru_maxrss also counts the parent's
    # pages at fork (inflated when this run has just written the Parquet file)
    mem = r["memory"].get("vm_hwm_mb") or r["memory"]["max_rss_mb"]
    targets.append(
        {
            "target": f"out-of-core fit of {r['memory']['n_rows']:,} x 52 "
            "Parquet under 500 MB peak",
            "value": f"{mem:.0f} MB",
            "ok": mem < 500,
            "by": None if mem < 500 else f"{mem - 500:.0f} MB over",
        }
    )
    return targets


def _loads(values: list[float] | None) -> str:
    return " ".join(f"{v:.1f}" for v in values or []) or "?"


def _cpu_pressure() -> str | None:
    """Linux PSI: the share of time some task waited for a CPU (other jobs)."""
    try:
        return Path("/proc/pressure/cpu").read_text().splitlines()[0]
    except OSError:
        return None


def _rows_measured_alone(r: dict) -> dict | None:
    """The partitioned fit/score rows of ``scale.json`` (``scale_rows.py``) if they
    go beyond this run's own scale-out rows, else None."""
    path = HERE / "scale.json"
    if r.get("quick") or not path.exists():
        return None
    alone = json.loads(path.read_text()).get("scale") or {}
    ours = (r.get("scale_out") or {}).get("scale") or {}
    largest = max((run["rows"] for run in ours.get("runs", [])), default=0)
    if not alone.get("command") or not any(
        run["rows"] > largest for run in alone.get("runs", [])
    ):
        return None
    return alone


def to_markdown(r: dict) -> str:
    lines = ["# faultwatch benchmarks", ""]
    if r["quick"]:
        lines += [
            "**Quick smoke run (`--quick`): small sizes, the numbers mean little.**",
            "",
        ]
    lines += [
        f"Run {r['date']}; command `{r['command']}`.",
        "",
        f"Load average (1, 5, 15 min) {_loads(r.get('load_before'))} at the start "
        f"and {_loads(r.get('load_after'))} at the end, on "
        f"{r['machine']['cpu_count']} CPUs shared with other jobs; CPU pressure at "
        f"the end `{r.get('cpu_pressure_after')}`.",
        "",
        f"Machine: {r['machine']['cpu_count']} CPUs, Python {r['machine']['python']}, "
        f"NumPy {r['machine']['numpy']}, numba {r['machine'].get('numba')}, "
        f"BLAS {r['machine']['blas']}, "
        f"environment {r['machine']['env']}.",
        "",
        "## Targets",
        "",
        "| target | value | result |",
        "| --- | --- | --- |",
    ]
    for t in r["targets"]:
        result = (
            "context"
            if t["ok"] is None
            else "met"
            if t["ok"]
            else f"**missed** by {t['by']}"
        )
        lines.append(f"| {t['target']} | {t['value']} | {result} |")
    sc = r["scoring"]
    lines += [
        "",
        f"## Batch scoring: T² and Q of {sc['n_score']:,} x 52 rows "
        f"(a = 9, fitted on {sc['n_fit']:,})",
        "",
        "| method | seconds (median) | vs bare matmul |",
        "| --- | --- | --- |",
    ]
    bare = sc["seconds"]["bare X @ P"]
    for name, sec in sc["seconds"].items():
        lines.append(f"| {name} | {sec:.4f} | {sec / bare:.2f}x |")
    for name, note in sc["notes"].items():
        lines.append(f"| {name} | {note} | |")
    lines += [
        "",
        "faultwatch, the bare product and the peers ran with BLAS limited to one "
        'thread (threadpoolctl), the same for all ("per core": the rows the '
        "targets use); the peers once more with the machine's default BLAS "
        f"threads (rows marked{DEFAULT_THREADS}), where they may use every core "
        "while faultwatch uses one. faultwatch scores in blocks "
        "of 512 rows, below OpenBLAS' threading size, so one thread is also what "
        "it uses without a limit.",
    ]
    if r.get("bare_matmul_one_thread") is not None:
        lines += [
            "",
            f"The same bare `X @ P` with `OPENBLAS_NUM_THREADS=1` (separate "
            f"process): {r['bare_matmul_one_thread']:.4f} s.",
        ]
    fi = r["fitting"]
    lines += [
        "",
        f"## Fitting on {fi['n_fit']:,} x 52",
        "",
        "faultwatch, the bare `X.T @ X + eigh` and the peers with one BLAS thread "
        "each; the peers again with the default threads (rows marked"
        f"{DEFAULT_THREADS}).",
        "",
        "| method | seconds (median) | vs X.T @ X + eigh |",
        "| --- | --- | --- |",
    ]
    base = fi["seconds"]["bare X.T @ X + eigh"]
    for name, sec in fi["seconds"].items():
        lines.append(f"| {name} | {sec:.4f} | {sec / base:.2f}x |")
    for name, note in fi["notes"].items():
        lines.append(f"| {name} | {note} | |")
    th = r["thresholds"]
    lines += [
        "",
        f"## Time-varying thresholds over {th['n']:,} samples (window 200)",
        "",
        "| kind | M samples/s |",
        "| --- | --- |",
    ]
    for kind, rate in th["samples_per_second"].items():
        lines.append(f"| {kind} | {rate / 1e6:.1f} |")
    wv = r["wavelets"]
    lines += [
        "",
        f"## Wavelet de-noising of {wv['n']:,} x 52 (db4, level 4)",
        "",
        f"- offline (`WaveletDenoiser.transform`): {wv['offline_seconds']:.2f} s",
        f"- causal (`CausalWaveletDenoiser.transform`): measured on "
        f"{wv['causal_rows_measured']:,} rows in "
        f"{wv['causal_seconds_measured']:.2f} s, "
        f"**extrapolated** linearly to {wv['n']:,} rows: "
        f"{wv['causal_seconds_extrapolated']:.1f} s",
    ]
    lines += [
        "",
        "## Online monitor (`OnlineMonitor.update`)",
        "",
        "| threshold | rows per update | rows/s | median latency (µs) | p99 (µs) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for v in r["online"].values():
        lines.append(
            f"| {v['threshold']} | {v['chunk']} | {v['rows_per_second']:,.0f} | "
            f"{v['median_us']:.1f} | {v['p99_us']:.1f} |"
        )
    kn = r.get("kernels")
    if kn:
        lines += [
            "",
            "## Compiled kernels (numba): first call in a fresh process",
            "",
            "Seconds of the first call of each kernel: with an empty numba cache "
            "(compiling; once per machine and version, the code is then cached "
            "in `__pycache__`) and with the cache filled (every later process). "
            "The first kernel's time includes numba's own start (importing numba "
            "and its NumPy support).",
            "",
            "| step | compile (s) | cached (s) |",
            "| --- | --- | --- |",
        ]
        for name in kn["compile"]:
            lines.append(
                f"| `{name}` | {kn['compile'][name]:.3f} | {kn['cached'][name]:.3f} |"
            )
        lines.append(
            f"| total | {sum(kn['compile'].values()):.2f} | "
            f"{sum(kn['cached'].values()):.2f} |"
        )
    cs = r.get("cli_start")
    if cs:
        lines += [
            "",
            "## Command-line start-up (fresh process, median of "
            f"{cs['repeats']}; run as `{cs['how']}`)",
            "",
            "| command | seconds (median) |",
            "| --- | --- |",
        ]
        for name, sec in cs["seconds"].items():
            lines.append(f"| `{name}` | {sec:.3f} |")
    mem = r["memory"]
    lines += [
        "",
        "## Out-of-core fit from Parquet",
        "",
        f"{mem['n_rows']:,} x 52 rows ({mem['file_mb']:.0f} MB file), "
        f"`fit_table_out_of_core` in a fresh process: peak RSS "
        f"{mem['max_rss_mb']:.0f} MB (`ru_maxrss`; `VmHWM` {mem['vm_hwm_mb']} MB), "
        f"{mem['seconds']:.1f} s.",
        "",
        "All sections ran in one process on a shared 2-core machine; other jobs "
        "may have run at the same time, so repeat runs can differ by 2x or more "
        "(see the two bare-matmul figures).",
        "",
    ]
    # the 100 M-row partitioned run (benchmarks/scale_rows.py, 45 min, 50 GB) is
    # measured on its own into scale.json: shown here when it is larger than this
    # run's own scale-out rows
    measured_alone = _rows_measured_alone(r)
    for name, module in (("scale_out", "scale"), ("soak", "soak")):
        if not r.get(name):
            continue
        section = __import__(module)
        if r[name].get("carried_from"):
            lines += [
                "",
                f"*The next section was not re-run: its figures are those of the "
                f"run of {r[name]['carried_from']}.*",
            ]
        lines.append(section.wrap_markdown(section.to_markdown(r[name])))
        if name == "scale_out" and measured_alone:
            lines.append(
                section.to_markdown({"scale": measured_alone}).replace(
                    "## Scale-out:",
                    "## Scale-out to the largest rows (`benchmarks/scale_rows.py`):",
                    1,
                )
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small smoke run")
    parser.add_argument("--out-dir", default=str(HERE), help="where results go")
    parser.add_argument(
        "--scale-rows",
        default=None,
        help="comma-separated row counts of the scale-out section (default "
        "2000000,10000000; benchmarks/scale.py runs that section alone)",
    )
    parser.add_argument(
        "--skip-scale",
        action="store_true",
        help="leave the scale-out section out (the previous run's figures "
        "are kept, marked)",
    )
    parser.add_argument(
        "--soak-rows",
        type=int,
        default=None,
        help="rows of the watch soak section (default 10000000; "
        "benchmarks/soak.py runs that section alone)",
    )
    parser.add_argument(
        "--skip-soak",
        action="store_true",
        help="leave the watch soak section out (the previous run's figures "
        "are kept, marked)",
    )
    args = parser.parse_args(argv)
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    quick = args.quick
    sizes = {
        "fit": 5_000 if quick else 100_000,
        "score": 20_000 if quick else 1_000_000,
        "threshold": 100_000 if quick else 1_000_000,
        "wavelet": 20_000 if quick else 1_000_000,
        "causal": 2_000 if quick else 20_000,
        "online": 5_000 if quick else 200_000,
        "memory": 50_000 if quick else 10_000_000,
    }
    repeats, peer_repeats = (2, 1) if quick else (5, 3)
    work = (out_dir / "_work") if quick else HERE / "_work"
    results: dict[str, Any] = {
        "quick": quick,
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "command": "python benchmarks/run.py" + (" --quick" if quick else ""),
        "machine": _blas_info(),
        "sizes": sizes,
        "load_before": list(os.getloadavg()),
    }
    # the memory step runs first, while this process is small: Linux keeps a
    # process' ru_maxrss across fork + exec, so a big parent would inflate it
    steps = [
        ("memory", lambda: bench_memory(sizes["memory"], work)),
        ("cli_start", lambda: bench_cli_start(3 if quick else 7)),
        ("kernels", bench_kernels),
        (
            "scoring",
            lambda: bench_scoring(sizes["fit"], sizes["score"], repeats, peer_repeats),
        ),
        ("fitting", lambda: bench_fitting(sizes["fit"], repeats, peer_repeats)),
        ("thresholds", lambda: bench_thresholds(sizes["threshold"], repeats)),
        (
            "wavelets",
            lambda: bench_wavelets(sizes["wavelet"], sizes["causal"], repeats),
        ),
        ("online", lambda: bench_online(sizes["online"])),
    ]
    if not args.skip_scale:
        import scale

        scale_rows = [
            int(v)
            for v in (
                args.scale_rows or ("100000,200000" if quick else "2000000,10000000")
            ).split(",")
        ]
        steps.append(
            (
                "scale_out",
                lambda: scale.run(
                    rows=scale_rows,
                    assets=20 if quick else 1000,
                    asset_rows=1000 if quick else 10_000,
                    score_rows=20_000 if quick else 200_000,
                    work=work,
                ),
            )
        )
    if not args.skip_soak:
        import soak

        soak_rows = args.soak_rows or (100_000 if quick else 10_000_000)
        steps.append(("soak", lambda: soak.run(rows=soak_rows, work=work)))
    for name, step in steps:
        start = time.perf_counter()
        results[name] = step()
        print(
            f"{name}: {time.perf_counter() - start:.1f} s", file=sys.stderr, flush=True
        )
    # a section left out keeps the figures of the previous full run, marked so
    previous_file = out_dir / "results.json"
    if not quick and previous_file.exists():
        previous = json.loads(previous_file.read_text())
        for name in ("scale_out", "soak"):
            if name not in results and previous.get(name):
                results[name] = previous[name]
                results[name]["carried_from"] = previous[name].get(
                    "carried_from", previous.get("date")
                )
    results["bare_matmul_one_thread"] = bench_single_thread_matmul(sizes["score"])
    results["load_after"] = list(os.getloadavg())
    results["cpu_pressure_after"] = _cpu_pressure()
    results["targets"] = evaluate_targets(results)
    if "soak" in results:
        results["soak"]["command"] = results["command"]
    results["sections"] = [name for name, _ in steps]
    (out_dir / "results.json").write_text(json.dumps(results, indent=1, default=str))
    (out_dir / "results.md").write_text(to_markdown(results))
    print(
        f"wrote {out_dir / 'results.md'} and {out_dir / 'results.json'}",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
