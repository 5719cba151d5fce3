"""faultwatch.dask on a LocalCluster of 2 worker processes (loopback only).

Checked against the in-memory code paths, which are independent of Dask: the fit
from merged per-partition moments equals the detector's ``fit`` on the list of
partitions (1e-10 relative; loadings up to sign); scoring partitions in
parallel equals ``faultwatch.scoring.score_table`` (what ``monitor`` writes) on
the concatenated series for random
partitionings, also for statistics with memory; a worker killed mid-job does not
change the result; a failed job leaves no output directory.
"""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("distributed")

import cloudpickle

from faultwatch import PCAMonitor
from faultwatch import dask as fd
from faultwatch.cli import main
from faultwatch.cva import CalibratedCVAMonitor, CVAMonitor
from faultwatch.drift import DriftAwareMonitor
from faultwatch.dynamic import DynamicPCAMonitor
from faultwatch.exceptions import DataError, FaultwatchError

# The test detectors below must reach the workers by value (this module is not
# importable there under --import-mode=importlib).
cloudpickle.register_pickle_by_value(sys.modules[__name__])

NAMES = ["v0", "v1", "v2", "v3", "v4"]


def _series(n: int, rng: np.random.Generator) -> np.ndarray:
    """A 2-state linear process seen through 5 offset, scaled sensors."""
    A = np.array([[0.9, 0.2], [-0.1, 0.7]])
    C = np.array([[1.0, 0.3], [0.5, -0.8], [-0.4, 1.1], [0.9, 0.9], [0.2, -0.5]])
    x = np.zeros(2)
    Y = np.empty((n, 5))
    for t in range(n):
        x = A @ x + rng.normal(size=2)
        Y[t] = C @ x + 0.1 * rng.normal(size=5)
    return Y * [1.0, 2.0, 3.0, 40.0, 0.5] + [10.0, -20.0, 30.0, 400.0, 5.0]


def _write(root: Path, frames: list[pd.DataFrame], csv_at: int | None = None) -> None:
    """One Hive-style directory per partition (one CSV among the Parquet)."""
    for k, frame in enumerate(frames):
        folder = root / f"day={k:03d}"
        folder.mkdir(parents=True)
        if k == csv_at:
            frame.to_csv(folder / "part-0.csv", index=False)
        else:
            # several row groups: the readers go row group by row group
            frame.to_parquet(folder / "part-0.parquet", index=False, row_group_size=97)


def _split(frame: pd.DataFrame, rng: np.random.Generator, parts: int) -> list:
    cuts = np.sort(rng.choice(np.arange(1, len(frame)), size=parts - 1, replace=False))
    bounds = [0, *cuts.tolist(), len(frame)]
    return [
        frame.iloc[lo:hi].reset_index(drop=True)
        for lo, hi in itertools.pairwise(bounds)
    ]


@pytest.fixture(scope="module")
def train(tmp_path_factory):
    rng = np.random.default_rng(11)
    sizes = [420, 1, 610, 35, 300, 257]  # a 1-row and a short partition too
    frames = []
    start = 0.0
    for n in sizes:
        frame = pd.DataFrame(_series(n, rng), columns=NAMES)
        frame.insert(0, "time", start + np.arange(n, dtype=float))
        start += n
        frames.append(frame)
    root = tmp_path_factory.mktemp("train")
    _write(root, frames, csv_at=3)
    return root, frames


def _same_up_to_sign(a: np.ndarray, b: np.ndarray, rtol: float) -> None:
    signs = np.sign(np.sum(a * b, axis=0))
    signs[signs == 0] = 1.0
    np.testing.assert_allclose(a * signs, b, rtol=0, atol=rtol * np.abs(b).max())


@pytest.mark.parametrize("kind", ["pca", "dpca", "cva"])
def test_fit_from_partitions_equals_the_in_memory_fit(client, train, kind):
    root, frames = train
    runs = [f[NAMES] for f in frames]
    if kind == "pca":
        make = lambda: PCAMonitor(n_components=2)  # noqa: E731
        expected = make().fit(pd.concat(runs, ignore_index=True))
    elif kind == "dpca":
        make = lambda: DynamicPCAMonitor(lags=2, n_components=4)  # noqa: E731
        expected = make().fit(runs)
    else:
        make = lambda: CVAMonitor(lags=2, n_states=3)  # noqa: E731
        expected = make().fit(runs)
    fitted = fd.fit_partitions(root, make(), client=client, batch_rows=64)
    tol = 1e-10
    if kind == "cva":
        for name in ("mean_", "scale_", "canonical_correlations_"):
            np.testing.assert_allclose(
                getattr(fitted, name), getattr(expected, name), rtol=tol
            )
        for name in ("state_matrix_", "residual_matrix_"):
            _same_up_to_sign(getattr(fitted, name).T, getattr(expected, name).T, tol)
        for name in ("t2_states_limit_", "t2_residual_limit_", "q_limit_"):
            assert getattr(fitted, name) == pytest.approx(
                getattr(expected, name), rel=tol
            )
        assert (fitted.n_pairs_, fitted.n_states_) == (
            expected.n_pairs_,
            expected.n_states_,
        )
        return
    pca, ref = (fitted, expected) if kind == "pca" else (fitted.pca_, expected.pca_)
    assert list(pca.feature_names_in_) == list(ref.feature_names_in_)
    assert pca.n_samples_ == ref.n_samples_ and pca.n_components_ == ref.n_components_
    np.testing.assert_allclose(pca.eigenvalues_, ref.eigenvalues_, rtol=tol)
    np.testing.assert_allclose(pca.mean_, ref.mean_, rtol=tol)
    np.testing.assert_allclose(pca.scale_, ref.scale_, rtol=tol)
    a = pca.n_components_
    _same_up_to_sign(pca.loadings_[:, :a], ref.loadings_[:, :a], tol)
    assert pca.t2_limit_ == pytest.approx(ref.t2_limit_, rel=tol)
    assert pca.q_limit_ == pytest.approx(ref.q_limit_, rel=tol)


def test_fit_dask_takes_dask_arrays_and_dataframes(client, train):
    import dask.array as da
    import dask.dataframe as dd

    _, frames = train
    whole = pd.concat([f[NAMES] for f in frames], ignore_index=True)
    blocks = da.from_array(whole.to_numpy(), chunks=(400, 5))
    runs = [whole.iloc[lo : lo + 400] for lo in range(0, len(whole), 400)]
    got = fd.fit_dask(blocks, DynamicPCAMonitor(lags=1, n_components=3), client=client)
    ref = DynamicPCAMonitor(lags=1, n_components=3).fit(runs)
    np.testing.assert_allclose(got.pca_.eigenvalues_, ref.pca_.eigenvalues_, rtol=1e-10)
    frame = dd.from_pandas(whole, npartitions=3)
    got = fd.fit_dask(frame, PCAMonitor(n_components=2), client=client)
    ref = PCAMonitor(n_components=2).fit(whole)
    assert list(got.feature_names_in_) == NAMES
    np.testing.assert_allclose(got.eigenvalues_, ref.eigenvalues_, rtol=1e-10)
    with pytest.raises(DataError, match="cannot be fitted from merged moments"):
        fd.fit_dask(frame, DriftAwareMonitor(), client=client)


def _scored(output: Path) -> pd.DataFrame:
    parts = sorted(output.glob("part-*.parquet"))
    return pd.concat([pd.read_parquet(p) for p in parts], ignore_index=True)


def _expected(detector, whole: pd.DataFrame) -> pd.DataFrame:
    """What ``faultwatch monitor`` writes for the whole series (one process)."""
    from faultwatch.scoring import score_table

    return score_table(
        detector, whole[NAMES], time=whole["time"], time_name="time"
    ).frame


def _assert_same(got: pd.DataFrame, expected: pd.DataFrame) -> None:
    assert list(got.columns) == list(expected.columns)
    assert len(got) == len(expected)
    numeric = expected.select_dtypes("number").columns
    flags = [c for c in numeric if c.startswith("alarm") or c == "warming_up"]
    np.testing.assert_array_equal(got[flags].to_numpy(), expected[flags].to_numpy())
    values = [c for c in numeric if c not in flags]
    np.testing.assert_allclose(
        got[values].to_numpy(), expected[values].to_numpy(), rtol=1e-12, atol=1e-12
    )
    texts = [c for c in expected.columns if c not in numeric]
    assert (got[texts].to_numpy() == expected[texts].to_numpy()).all()


@pytest.fixture(scope="module")
def scoring(train):
    """Detectors fitted in memory, and a faulty test series to score."""
    _, frames = train
    whole = pd.concat([f[NAMES] for f in frames], ignore_index=True)
    rng = np.random.default_rng(5)
    test = pd.DataFrame(_series(1500, rng), columns=NAMES)
    test.loc[900:, "v2"] += 3.0
    test.insert(0, "time", np.arange(1500.0))
    detectors = {
        "pca-combined": PCAMonitor(n_components=2, threshold="combined", window=60),
        "pca-vsa": PCAMonitor(n_components=2, threshold="vsa", window=50),
        "pca-fixed": PCAMonitor(n_components=2),
        "dpca": DynamicPCAMonitor(lags=2, n_components=4),
        "cva": CVAMonitor(lags=2),
        "drift": DriftAwareMonitor(),
    }
    return {k: d.fit(whole) for k, d in detectors.items()}, test


@pytest.mark.parametrize(
    ("name", "seed"),
    [
        ("pca-combined", 0),
        ("pca-combined", 1),
        ("pca-vsa", 2),
        ("pca-fixed", 3),
        ("dpca", 4),
        ("cva", 5),
        ("drift", 6),
    ],
)
def test_parallel_scoring_equals_one_process(client, scoring, tmp_path, name, seed):
    detectors, test = scoring
    detector = detectors[name]
    rng = np.random.default_rng(seed)
    parts = _split(test, rng, int(rng.integers(2, 9)))
    _write(tmp_path / "data", parts, csv_at=1 if seed % 2 else None)
    report = fd.score_partitions(
        detector,
        tmp_path / "data",
        tmp_path / "out",
        client=client,
        batch_rows=int(rng.integers(5, 400)),  # blocks inside a partition
    )
    expected = _expected(detector, test)
    _assert_same(_scored(tmp_path / "out"), expected)
    assert report.rows == len(test)
    assert report.alarms == int(expected["alarm"].sum())
    from faultwatch.alarms import alarm_events

    events = alarm_events(expected["alarm"].to_numpy(bool))
    assert [(e.start, e.end) for e in events] == list(
        zip(report.events["start"], report.events["end"], strict=True)
    )
    manifest = json.loads((tmp_path / "out" / "_manifest.json").read_text())
    assert manifest["rows"] == len(test) and len(manifest["parts"]) == len(parts)
    assert manifest["fingerprint"] == detector.fingerprint()


def test_the_cli_fits_and_monitors_on_a_scheduler(
    client, train, scoring, tmp_path, capsys
):
    root, _ = train
    address = client.scheduler.address
    model = tmp_path / "model.json"
    argv = ["fit", str(root), "--engine", "dask", "--scheduler", address]
    assert main([*argv, "--method", "dpca", "--param", "lags=1", "-o", str(model)]) == 0
    assert "fitted dpca on 6 partition(s)" in capsys.readouterr().out
    _, test = scoring
    parts = _split(test, np.random.default_rng(9), 4)
    _write(tmp_path / "test", parts)
    single = tmp_path / "single.csv"
    test.to_csv(tmp_path / "whole.csv", index=False)
    assert (
        main(["monitor", str(model), str(tmp_path / "whole.csv"), "-o", str(single)])
        == 0
    )
    out = tmp_path / "out"
    argv = ["monitor", str(model), str(tmp_path / "test"), "-o", str(out)]
    assert main([*argv, "--engine", "dask", "--scheduler", address]) == 0
    assert "1500 samples in 4 partition(s)" in capsys.readouterr().out
    got = _scored(out)
    # the single-process command may add data-quality columns (n_missing, status)
    _assert_same(got, pd.read_csv(single)[list(got.columns)])


class _DiesOnce(PCAMonitor):
    """PCA whose first scoring call kills its worker process (test only)."""

    def evaluate(self, X, **kwargs):
        path = Path(self.marker_)
        if not path.exists():
            path.write_text("killed")
            import os

            os._exit(1)
        return super().evaluate(X, **kwargs)


def test_a_worker_killed_mid_job_does_not_change_the_result(client, scoring, tmp_path):
    detectors, test = scoring
    detector = _DiesOnce().set_params(**detectors["pca-combined"].get_params())
    for name, value in vars(detectors["pca-combined"]).items():
        if name.endswith("_"):
            setattr(detector, name, value)
    detector.marker_ = str(tmp_path / "killed")
    _write(tmp_path / "data", _split(test, np.random.default_rng(3), 5))
    fd.score_partitions(detector, tmp_path / "data", tmp_path / "out", client=client)
    assert (tmp_path / "killed").exists()  # a worker did die
    _assert_same(_scored(tmp_path / "out"), _expected(detectors["pca-combined"], test))
    client.wait_for_workers(2, timeout=30)


def test_a_failed_job_leaves_no_output(client, scoring, tmp_path):
    detectors, test = scoring
    parts = _split(test, np.random.default_rng(4), 3)
    parts[2].loc[5, "v1"] = np.nan
    _write(tmp_path / "data", parts)
    with pytest.raises(DataError, match=r"day=002.*v1"):
        fd.score_partitions(
            detectors["dpca"], tmp_path / "data", tmp_path / "out", client=client
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data"]


def test_bad_sources_and_options_are_clear_errors(client, scoring, tmp_path):
    detectors, _ = scoring
    with pytest.raises(DataError, match="no such file"):
        fd.find_partitions(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match=r"no \.parquet or \.csv partitions"):
        fd.find_partitions(tmp_path / "empty")
    with pytest.raises(DataError, match="explicit number"):
        fd.fit_partitions(tmp_path, CVAMonitor(), client=client)
    with pytest.raises(DataError, match="ffill"):
        fd.score_partitions(
            detectors["pca-fixed"], tmp_path, tmp_path / "o", nan_policy="ffill"
        )
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "keep.txt").write_text("not ours")
    with pytest.raises(DataError, match="not an earlier faultwatch output"):
        fd.score_partitions(detectors["pca-fixed"], tmp_path, tmp_path / "taken")


def test_evaluate_dask_chains_the_state(client, scoring):
    import dask.dataframe as dd

    detectors, test = scoring
    detector = detectors["dpca"]
    frame = dd.from_pandas(test[NAMES], npartitions=5)
    got = fd.evaluate_dask(detector, frame).compute(scheduler=client)
    expected = detector.evaluate(test[NAMES]).to_frame()
    np.testing.assert_allclose(
        got["q"].to_numpy(), expected["q"].to_numpy(), rtol=1e-12
    )
    np.testing.assert_array_equal(got["alarm"].to_numpy(), expected["alarm"].to_numpy())


def test_importing_faultwatch_does_not_import_dask():
    code = (
        "import sys, faultwatch\n"
        "from faultwatch import PCAMonitor\n"
        "import faultwatch.moments, faultwatch.fleet, faultwatch.cli\n"
        "print(any(m == 'dask' or m.startswith(('dask.', 'distributed'))"
        " for m in sys.modules))\n"
    )
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert run.stdout.strip() == "False"


def test_a_job_whose_tasks_always_kill_their_worker_fails_clearly(
    client, scoring, tmp_path
):
    class _AlwaysDies(PCAMonitor):
        def evaluate(self, X, **kwargs):
            import os

            os._exit(1)

    detectors, test = scoring
    detector = _AlwaysDies(n_components=2)
    for name, value in vars(detectors["pca-fixed"]).items():
        if name.endswith("_"):
            setattr(detector, name, value)
    _write(tmp_path / "data", [test])
    with pytest.raises(FaultwatchError, match="the Dask job failed: KilledWorker"):
        fd.score_partitions(
            detector, tmp_path / "data", tmp_path / "out", client=client
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data"]


# ---------------------------------------------------------------------------
# detectors with cross-validated limits, fitted by partition folds
# ---------------------------------------------------------------------------

#: Matrices whose rows are defined up to sign (CVA states and residual
#: variates; the output matrix's rows follow the states' signs).
_SIGNED_ROWS = ("state_matrix", "residual_matrix", "output_matrix")


def _assert_models_close(got: dict, expected: dict, tol: float, path: str = "") -> None:
    """Every number of two ``to_dict`` trees within ``tol`` (relative to the
    largest entry of its array); CVA state/residual rows up to sign."""
    assert got.keys() == expected.keys(), path
    for key, want in expected.items():
        have, where = got[key], f"{path}.{key}"
        if isinstance(want, dict):
            _assert_models_close(have, want, tol, where)
        elif isinstance(want, bool) or want is None or isinstance(want, str):
            assert have == want, where
        elif isinstance(want, list) and want and isinstance(want[0], str):
            assert have == want, where
        else:
            a, b = np.asarray(have, dtype=float), np.asarray(want, dtype=float)
            assert a.shape == b.shape, where
            if b.size == 0:
                continue
            if key in _SIGNED_ROWS:
                _same_up_to_sign(a.T, b.T, tol)
            else:
                scale = max(float(np.abs(b).max()), 1e-300)
                np.testing.assert_allclose(
                    a, b, rtol=0, atol=tol * scale, err_msg=where
                )


@pytest.fixture(scope="module")
def wandering():
    """The 5-sensor process with a random walk on v4 (what the drift detector
    is for), 1800 rows."""
    rng = np.random.default_rng(21)
    data = _series(1800, rng)
    data[:, 4] += np.cumsum(rng.normal(scale=0.2, size=1800))
    frame = pd.DataFrame(data, columns=NAMES)
    frame.insert(0, "time", np.arange(1800.0))
    return frame


@pytest.mark.parametrize(
    ("make", "seed"),
    [
        (lambda: CalibratedCVAMonitor(lags=2, window=5), 0),
        (lambda: CalibratedCVAMonitor(lags=1, window=3, n_folds=3, quantile=0.95), 1),
        (lambda: DriftAwareMonitor(), 2),
        (lambda: DriftAwareMonitor(), 3),
        (lambda: DriftAwareMonitor(combine="max", quantile=0.97, order=3), 4),
    ],
    ids=["calibrated-cva", "calibrated-cva-3-folds", "drift", "drift-short", "max"],
)
def test_cross_validated_fit_by_partition_folds_equals_the_in_memory_fit(
    client, wandering, tmp_path, make, seed
):
    rng = np.random.default_rng(seed)
    parts = _split(wandering, rng, int(rng.integers(1, 9)))
    if seed == 3:
        # runs of order + window rows (left out of the folds) and of one more
        # (in the folds, not in the final model); a run starting 20 rows before
        # the second fold block, whose remainder before the block (10 rows) is
        # too short to be kept
        cuts = [0, 4, 14, 25, 33, 340]
        parts = [
            wandering.iloc[lo:hi].reset_index(drop=True)
            for lo, hi in itertools.pairwise(cuts)
        ] + _split(wandering.iloc[cuts[-1] :].reset_index(drop=True), rng, 3)
    _write(tmp_path / "data", parts, csv_at=len(parts) - 1)
    runs = [p[NAMES] for p in parts]
    expected = make().fit(runs if len(runs) > 1 else runs[0])
    batch_rows = int(rng.integers(50, 400))
    got = fd.fit_partitions(
        tmp_path / "data", make(), client=client, batch_rows=batch_rows
    )
    _assert_models_close(got.to_dict(), expected.to_dict(), 1e-10)
    # the held-out values came back in the in-memory fold order
    calibrated = expected.method == "calibrated-cva"
    name = "calibration_index_" if calibrated else "calibration_level_"
    assert getattr(got, name).shape == getattr(expected, name).shape
    test = wandering[NAMES].iloc[::-1].reset_index(drop=True)
    np.testing.assert_array_equal(
        got.evaluate(test).alarm, expected.evaluate(test).alarm
    )


def test_the_cli_fits_drift_by_partition_folds(client, train, tmp_path, capsys):
    from faultwatch.io import load_model

    root, frames = train
    model = tmp_path / "drift.json"
    argv = ["fit", str(root), "--engine", "dask", "--scheduler"]
    argv += [client.scheduler.address, "--method", "drift", "-o", str(model)]
    assert main(argv) == 0
    assert "fitted drift on 6 partition(s)" in capsys.readouterr().out
    saved = load_model(model)
    expected = DriftAwareMonitor().fit([f[NAMES] for f in frames])
    _assert_models_close(saved.monitor.to_dict(), expected.to_dict(), 1e-10)
    assert saved.metadata["train_rows"] == sum(len(f) for f in frames)


def test_detectors_that_need_the_data_in_one_place_are_refused(train):
    from faultwatch.kalman import KalmanMonitor

    root, _ = train
    with pytest.raises(DataError, match="explicit number"):
        fd.check_fittable(CalibratedCVAMonitor())
    with pytest.raises(DataError, match="needs the data in one place"):
        fd.check_fittable(KalmanMonitor())
    with pytest.raises(DataError, match="window must be"):
        fd.fit_partitions(root, CalibratedCVAMonitor(lags=2, window=0))


def test_partition_readers_switch_pyarrow_to_the_system_allocator(tmp_path):
    """Workers read partition after partition; pyarrow's own pool keeps the freed
    pages (docs/scale-out.md: per-worker memory)."""
    import pyarrow as pa

    from faultwatch.dask import _read_partition, system_memory_pool
    from faultwatch.io import ReadOptions

    path = tmp_path / "part.parquet"
    pd.DataFrame({"a": [1.0, 2.0], "b": [3.0, 4.0]}).to_parquet(path)
    _read_partition(str(path), ReadOptions())
    assert pa.default_memory_pool().backend_name == "system"
    system_memory_pool()  # idempotent
    assert pa.default_memory_pool().backend_name == "system"


def test_parquet_partitions_are_read_in_blocks_equal_to_one_read(tmp_path):
    """A scoring task holds ``batch_rows`` rows at a time, and the blocks hold
    the rows, numbers and times of one read_table call (missing values dropped,
    date-times kept); CSV and text times are read whole."""
    from faultwatch.dask import _batch_columns, _partition_blocks
    from faultwatch.io import ReadOptions, read_table

    rng = np.random.default_rng(3)
    frame = pd.DataFrame(rng.normal(size=(1000, 3)), columns=["a", "b", "extra"])
    frame.loc[[5, 400, 401, 999], "b"] = np.nan
    frame.loc[17, "extra"] = np.nan  # a row dropped for a column not modelled
    frame.insert(0, "time", pd.date_range("2026-12-15", periods=1000, freq="s"))
    path = tmp_path / "part.parquet"
    frame.to_parquet(path, index=False, row_group_size=300)
    detector = PCAMonitor(n_components=1).fit(frame[["a", "b"]].dropna())
    options = ReadOptions(nan_policy="drop", batch_rows=128)
    assert _batch_columns(str(path), options)
    blocks = list(_partition_blocks(str(path), detector, {}, options, True))
    assert max(len(b.data) for b in blocks) <= 128 and len(blocks) > 1
    whole = read_table(path, nan_policy="drop")
    data = pd.concat([b.data for b in blocks], ignore_index=True)
    time = pd.concat([b.time for b in blocks], ignore_index=True)
    assert len(data) == 1000 - 5
    pd.testing.assert_frame_equal(data, whole.data[["a", "b"]])
    pd.testing.assert_series_equal(time, whole.time, check_names=False)
    assert {b.time_name for b in blocks} == {"time"}
    with pytest.raises(DataError, match="extra"):
        list(_partition_blocks(str(path), detector, {}, options, False))

    frame.to_csv(tmp_path / "part.csv", index=False)
    assert not _batch_columns(str(tmp_path / "part.csv"), options)
    text = frame.assign(time=frame["time"].astype(str))
    text.to_parquet(tmp_path / "text.parquet", index=False)
    assert not _batch_columns(str(tmp_path / "text.parquet"), options)
    assert not _batch_columns(str(path), ReadOptions(nan_policy="score"))
    (block,) = _partition_blocks(
        str(tmp_path / "text.parquet"), detector, {}, options, True
    )
    pd.testing.assert_series_equal(block.time, whole.time, check_names=False)
