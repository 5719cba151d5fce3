"""Fleets (faultwatch.fleet, ``faultwatch fleet``): one model per asset.

A fleet of 50 small assets on a LocalCluster of 2 worker processes: every
model equals the in-memory fit of its own asset's rows (same fingerprint), the
Dask run equals the plain loop, every asset is scored with its own model,
events carry the asset id, the summary ranks the assets by first alarm, and
assets without data or without a model are reported, not fatal.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("distributed")


from faultwatch import PCAMonitor
from faultwatch.cli import main
from faultwatch.exceptions import DataError
from faultwatch.fleet import find_assets, fit_fleet, monitor_fleet

VARIABLES = ["a", "b", "c", "d"]
N_ASSETS = 50


def _asset(rng: np.random.Generator, n: int) -> pd.DataFrame:
    mixing = rng.normal(size=(2, 4))
    X = rng.normal(size=(n, 2)) @ mixing + 0.1 * rng.normal(size=(n, 4))
    frame = pd.DataFrame(X * [1, 2, 3, 4] + [0, 10, 20, 30], columns=VARIABLES)
    frame.insert(0, "time", np.arange(n, dtype=float))
    return frame


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    """Training data in two tables with an asset column; test data per asset
    in Hive directories, a fault (sensor bias) on some assets at known rows."""
    rng = np.random.default_rng(21)
    root = tmp_path_factory.mktemp("fleet")
    train = {f"P{i:02d}": _asset(rng, 300) for i in range(N_ASSETS)}
    long = pd.concat(
        [f.assign(asset=name) for name, f in train.items()], ignore_index=True
    )
    (root / "train").mkdir()
    long.iloc[: len(long) // 2].to_parquet(root / "train" / "t-0.parquet")
    long.iloc[len(long) // 2 :].to_csv(root / "train" / "t-1.csv", index=False)
    faults = {"P03": 50, "P17": 120, "P40": 10}
    for i, (name, frame) in enumerate(train.items()):
        if i >= N_ASSETS - 2:
            continue  # P48, P49: models but no data
        test = frame.copy()
        test[VARIABLES] = test[VARIABLES].sample(frac=1.0, random_state=i).to_numpy()
        if name in faults:
            test.loc[faults[name] :, "c"] += 40.0
        folder = root / "test" / f"asset={name}"
        folder.mkdir(parents=True)
        test.to_parquet(folder / "part-0.parquet", index=False)
    extra = root / "test" / "asset=Z99"
    extra.mkdir()
    train["P00"].to_parquet(extra / "part-0.parquet", index=False)
    return root, train, faults


def test_fifty_assets_fitted_on_the_cluster_equal_their_own_fits(
    client, fleet, tmp_path
):
    root, train, _ = fleet
    index = fit_fleet(
        root / "train",
        tmp_path / "models",
        by="asset",
        params={"n_components": 2},
        client=client,
    )
    assert len(index) == N_ASSETS and (index["status"] == "ok").all()
    assert index["training_rows"].tolist() == [300] * N_ASSETS
    for row in index.itertuples():
        own = PCAMonitor(n_components=2).fit(train[row.asset][VARIABLES])
        assert row.fingerprint == own.fingerprint(), row.asset
        assert row.limits["t2_limit"] == own.t2_limit_
    stored = json.loads((tmp_path / "models" / "index.json").read_text())
    assert [a["asset"] for a in stored["assets"]] == list(index["asset"])
    assert (tmp_path / "models" / "index.csv").exists()
    local = fit_fleet(
        root / "train",
        tmp_path / "models-local",
        by="asset",
        params={"n_components": 2},
        engine="local",
    )
    assert local["fingerprint"].tolist() == index["fingerprint"].tolist()


def test_monitoring_a_fleet_ranks_assets_and_reports_missing_ones(
    client, fleet, tmp_path
):
    root, train, faults = fleet
    fit_fleet(
        root / "train",
        tmp_path / "models",
        params={"n_components": 2},
        client=client,
    )
    report = monitor_fleet(
        tmp_path / "models", root / "test", tmp_path / "out", client=client
    )
    assert report.missing == ["P48", "P49"]
    assert report.extra == ["Z99"]
    assert report.failed == {}
    assert len(report.summary) == N_ASSETS - 2
    # every asset scored with its own model: compare one with the library
    scored = pd.read_parquet(tmp_path / "out" / "P17.parquet")
    test = pd.read_parquet(root / "test" / "asset=P17" / "part-0.parquet")
    own = PCAMonitor(n_components=2).fit(train["P17"][VARIABLES])
    expected = own.evaluate(test[VARIABLES]).to_frame()
    assert (scored["asset"] == "P17").all()
    np.testing.assert_array_equal(scored["q"].to_numpy(), expected["q"].to_numpy())
    # the faulty assets alarm from their fault on; events carry the asset
    events = pd.read_csv(tmp_path / "out" / "events.csv")
    for name, start in faults.items():
        mine = events[events["asset"] == name]
        assert ((mine["start"] <= start) & (mine["end"] > start + 100)).any(), name
    summary = pd.read_csv(tmp_path / "out" / "summary.csv")
    assert summary["rank"].tolist() == list(range(1, N_ASSETS - 1))
    first = summary.dropna(subset=["first_alarm_time"])["first_alarm_time"]
    assert first.is_monotonic_increasing
    saved = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert saved["missing"] == ["P48", "P49"] and saved["extra"] == ["Z99"]


def test_the_fleet_commands(fleet, tmp_path, capsys):
    root, _, _ = fleet
    models = tmp_path / "models"
    argv = ["fleet", "fit", str(root / "train"), "-o", str(models)]
    assert main([*argv, "--components", "2", "--engine", "local"]) == 0
    assert f"fitted {N_ASSETS} pca model(s)" in capsys.readouterr().out
    out = tmp_path / "out"
    argv = ["fleet", "monitor", str(models), str(root / "test"), "-o", str(out)]
    assert main([*argv, "--engine", "local"]) == 0
    text = capsys.readouterr().out
    assert "no data for 2 asset(s): P48, P49" in text
    assert "no model for 1 asset(s), not scored: Z99" in text
    assert (out / "summary.csv").exists()


def test_assets_by_file_and_bad_assets(tmp_path):
    rng = np.random.default_rng(2)
    for name in ("M1", "M2", "M3"):
        _asset(rng, 120).to_csv(tmp_path / f"{name}.csv", index=False)
    bad = _asset(rng, 120)
    bad["b"] = 1.0  # constant: this asset cannot be fitted
    bad.to_csv(tmp_path / "M4.csv", index=False)
    assert list(find_assets(tmp_path, by="file")) == ["M1", "M2", "M3", "M4"]
    index = fit_fleet(
        tmp_path, tmp_path / "models", by="file", engine="local", params={}
    )
    status = dict(zip(index["asset"], index["status"], strict=True))
    assert status["M1"] == "ok" and status["M4"].startswith("failed: ")
    assert "constant" in status["M4"]
    with pytest.raises(DataError, match="no column 'unit'"):
        fit_fleet(tmp_path, tmp_path / "m2", by="unit", engine="local")
    assert not (tmp_path / "m2").exists()
    with pytest.raises(DataError, match=r"no index\.json"):
        monitor_fleet(tmp_path, tmp_path, tmp_path / "o", engine="local")


def test_fleet_output_never_overwrites_foreign_directories(tmp_path):
    folder = tmp_path / "busy"
    folder.mkdir()
    (folder / "notes.txt").write_text("mine")
    with pytest.raises(DataError, match="not an earlier faultwatch output"):
        fit_fleet(tmp_path, folder, by="file", engine="local")
    assert Path(folder / "notes.txt").read_text() == "mine"
