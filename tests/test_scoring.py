"""One scoring pipeline: ``monitor``, ``fleet monitor`` and ``monitor --engine
dask`` write the same rows.

One asset's table holds a missing cell, a status word and a gap in time; it is
scored by ``faultwatch monitor`` (one process), by ``faultwatch fleet monitor``
(the asset's own model) and by ``faultwatch monitor --engine dask`` on three
partitions cut at the missing cell's neighbourhood and right at the gap (so
the gap restart and the data-quality state cross a partition boundary). The
per-row columns must be equal: ``alarm``, ``n_missing``, ``status``, ``dq_*``,
``quality`` and the statistics. :func:`faultwatch.scoring.score_table` on
chunks with the state carried gives the numbers of one call.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pandas as pd
import pytest

from faultwatch.cli import main
from faultwatch.io import load_model, read_table
from faultwatch.scoring import ScoringState, model_reference, score_table

ROWS = 400
GAP_ROW = 201  # the first row after the gap in time
MISSING = (50, "v1")
STATUS = (60, "v0")
COMPARED = [
    "alarm",
    "n_missing",
    "status",
    "dq_frozen",
    "dq_range",
    "dq_status",
    "dq_gap",
    "quality",
]


def _process(n: int, rng: np.random.Generator) -> np.ndarray:
    """Three correlated sensors of a first-order process."""
    x = np.zeros(n)
    for t in range(1, n):
        x[t] = 0.8 * x[t - 1] + rng.normal()
    noise = 0.2 * rng.normal(size=(n, 3))
    return np.column_stack([x, 2.0 * x, -x]) + noise + [10.0, 20.0, 30.0]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("scoring")
    rng = np.random.default_rng(5)
    train = pd.DataFrame(_process(1000, rng), columns=["v0", "v1", "v2"])
    train.insert(0, "time", np.arange(1000, dtype=float))
    train.to_csv(root / "train.csv", index=False)
    values = _process(ROWS, rng)
    values[300:320, 2] += 8.0  # a fault
    table = pd.DataFrame(values, columns=["v0", "v1", "v2"]).astype(object)
    time = np.arange(ROWS, dtype=float)
    time[GAP_ROW:] += 40.0
    table.insert(0, "time", time)
    table.loc[MISSING[0], MISSING[1]] = ""
    table.loc[STATUS[0], STATUS[1]] = "Bad"
    table.to_csv(root / "asset.csv", index=False)
    return root


def _frame(frame: pd.DataFrame) -> pd.DataFrame:
    """The compared columns, in comparable types (CSV and Parquet differ)."""
    out = frame.reset_index(drop=True).copy()
    for name in ("n_missing", "dq_frozen", "dq_range", "dq_status", "dq_gap"):
        out[name] = out[name].astype(np.int64)
    out["alarm"] = out["alarm"].astype("Float64").fillna(-1).astype(np.int64)
    out["quality"] = out["quality"].fillna("").astype(str)
    out["status"] = out["status"].astype(str)
    return out


@pytest.mark.parametrize("method", ["drift", "pca"])
def test_monitor_fleet_and_dask_write_the_same_rows(files, tmp_path, method):
    from distributed import Client, LocalCluster

    model = tmp_path / "model.json"
    argv = ["fit", str(files / "train.csv"), "--method", method, "-o", str(model)]
    assert main(argv) == 0
    scoring = ["--nan-policy", "score", "--non-numeric", "status"]

    single = tmp_path / "single.csv"
    assert (
        main(["monitor", str(model), str(files / "asset.csv"), "-o", str(single)]) == 0
    )
    expected = _frame(pd.read_csv(single))
    assert len(expected) == ROWS
    assert expected["n_missing"][MISSING[0]] == 1
    assert expected["dq_status"][STATUS[0]] == 1
    assert expected["dq_gap"][GAP_ROW] == 1
    assert expected["dq_gap"].sum() == 1

    models = tmp_path / "models"
    models.mkdir()
    shutil.copy(model, models / "A.json")
    (models / "index.json").write_text(
        json.dumps({"assets": [{"asset": "A", "model": "A.json", "status": "ok"}]})
    )
    data = tmp_path / "fleet" / "asset=A"
    data.mkdir(parents=True)
    shutil.copy(files / "asset.csv", data / "part-0.csv")
    fleet_out = tmp_path / "fleet_out"
    argv = ["fleet", "monitor", str(models), str(tmp_path / "fleet")]
    assert main([*argv, "-o", str(fleet_out), "--engine", "local", *scoring]) == 0
    fleet = _frame(pd.read_parquet(fleet_out / "A.parquet"))
    assert (fleet["asset"] == "A").all()

    parts = tmp_path / "parts"
    table = pd.read_csv(files / "asset.csv", dtype=str, keep_default_na=False)
    for k, (lo, hi) in enumerate([(0, 55), (55, GAP_ROW), (GAP_ROW, ROWS)]):
        folder = parts / f"day={k:03d}"
        folder.mkdir(parents=True)
        table.iloc[lo:hi].to_csv(folder / "part-0.csv", index=False)
    dask_out = tmp_path / "dask_out"
    with (
        LocalCluster(n_workers=1, processes=False, threads_per_worker=2) as cluster,
        Client(cluster) as client,
    ):
        argv = ["monitor", str(model), str(parts), "-o", str(dask_out)]
        argv += ["--engine", "dask", "--scheduler", client.scheduler.address]
        assert main([*argv, *scoring]) == 0
    files_out = sorted(dask_out.glob("part-*.parquet"))
    assert len(files_out) == 3
    dask = _frame(pd.concat([pd.read_parquet(f) for f in files_out]))

    for got in (fleet, dask):
        pd.testing.assert_frame_equal(
            got[COMPARED], expected[COMPARED], check_dtype=False
        )
        statistics = [c for c in expected.columns if c.endswith("_limit")]
        statistics += [c[: -len("_limit")] for c in statistics]
        np.testing.assert_allclose(
            got[statistics].to_numpy(dtype=float),
            expected[statistics].to_numpy(dtype=float),
            rtol=0,
            atol=0,
            equal_nan=True,
        )


def test_chunks_with_the_state_carried_equal_one_call(files, tmp_path):
    model = tmp_path / "model.json"
    argv = ["fit", str(files / "train.csv"), "--method", "drift", "-o", str(model)]
    assert main(argv) == 0
    saved = load_model(model)
    table = read_table(files / "asset.csv", non_numeric="status", nan_policy="score")
    reference = model_reference(saved)
    whole = score_table(
        saved.monitor,
        table.data,
        time=table.time,
        time_name=table.time_name,
        status=table.status,
        reference=reference,
        max_gap=reference.max_gap,
    )
    assert whole.breaks == [GAP_ROW]
    state = ScoringState()
    frames = []
    events = []
    for lo, hi in [(0, 51), (51, 52), (52, GAP_ROW), (GAP_ROW, 330), (330, ROWS)]:
        part = score_table(
            saved.monitor,
            table.data.iloc[lo:hi],
            time=table.time.iloc[lo:hi],
            time_name=table.time_name,
            status=table.status[lo:hi],
            reference=reference,
            max_gap=reference.max_gap,
            state=state,
        )
        state = part.state
        frames.append(part.frame)
        events += part.quality_events()
    assert state.rows == ROWS
    pd.testing.assert_frame_equal(
        pd.concat(frames, ignore_index=True), whole.frame, check_dtype=False
    )
    assert events == whole.quality_events()


def test_fleet_fit_stores_the_reference_fleet_monitor_flags_with(files, tmp_path):
    from faultwatch.fleet import fit_fleet, monitor_fleet

    for name, source in (("train", "train.csv"), ("new", "asset.csv")):
        folder = tmp_path / name / "asset=A"
        folder.mkdir(parents=True)
        shutil.copy(files / source, folder / "part-0.csv")
    fit_fleet(tmp_path / "train", tmp_path / "models", method="drift", engine="local")
    assert model_reference(load_model(tmp_path / "models" / "A.json")) is not None
    monitor_fleet(
        tmp_path / "models",
        tmp_path / "new",
        tmp_path / "out",
        engine="local",
        nan_policy="score",
        non_numeric="status",
    )
    rows = _frame(pd.read_parquet(tmp_path / "out" / "A.parquet"))
    assert rows["dq_status"][STATUS[0]] == 1
    assert rows["dq_gap"][GAP_ROW] == 1
    assert rows["n_missing"][MISSING[0]] == 1
    assert rows["status"][MISSING[0]].startswith("not scored")
