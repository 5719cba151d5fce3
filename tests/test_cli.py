"""The command line: help on every command, the fit/monitor/contributions flow,
and one-line errors with a non-zero exit for every bad-input case."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from faultwatch.cli import main
from faultwatch.examples import example_process
from faultwatch.io import write_table

COMMANDS = ["fit", "monitor", "contributions", "demo"]


@pytest.mark.parametrize("command", [None, *COMMANDS])
def test_help(command, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"] if command is None else [command, "--help"])
    assert exit_info.value.code == 0
    assert "usage: faultwatch" in capsys.readouterr().out


@pytest.fixture
def files(tmp_path):
    train, test = tmp_path / "train.csv", tmp_path / "test.parquet"
    write_table(example_process(600, seed=1), train)
    write_table(example_process(600, fault_start=300, seed=2), test)
    return tmp_path, train, test


def test_fit_monitor_contributions_flow(files, capsys):
    folder, train, test = files
    model = folder / "model.json"
    assert (
        main(
            [
                "fit",
                str(train),
                "--method",
                "pca",
                "-o",
                str(model),
                "--components",
                "2",
            ]
        )
        == 0
    )
    assert "2 component(s)" in capsys.readouterr().out
    out = folder / "out.csv"
    assert main(["monitor", str(model), str(test), "-o", str(out)]) == 0
    summary = capsys.readouterr().out
    assert "600 samples" in summary and "alarm event" in summary
    results = pd.read_csv(out)
    assert list(results.columns) == [
        "time",
        "t2",
        "t2_limit",
        "q",
        "q_limit",
        "alarm_t2",
        "alarm_q",
        "alarm",
        "n_missing",
        "status",
        "dq_frozen",
        "dq_range",
        "dq_status",
        "dq_gap",
        "quality",
        "new_state",
    ]
    assert len(results) == 600
    assert set(np.unique(results["alarm"])) <= {0, 1}
    assert results["alarm"][300:].mean() > 0.8 and results["alarm"][:300].mean() < 0.1
    # the causal combined threshold learns a persistent fault and lets it go
    combined = folder / "combined.csv"
    assert (
        main(
            [
                "monitor",
                str(model),
                str(test),
                "-o",
                str(combined),
                "--threshold",
                "combined",
                "--window",
                "100",
            ]
        )
        == 0
    )
    late = pd.read_csv(combined)["alarm"][450:]
    assert late.mean() < results["alarm"][450:].mean()
    capsys.readouterr()
    chart = folder / "bars.png"
    assert (
        main(
            [
                "contributions",
                str(model),
                str(test),
                "--rows",
                "300:600",
                "--chart",
                str(chart),
            ]
        )
        == 0
    )
    ranked = capsys.readouterr().out
    first = ranked.splitlines()[2].split()[0]
    assert first == "outlet_temperature"
    assert chart.read_bytes()[:4] == b"\x89PNG"


def test_parquet_output_and_denoise(files):
    folder, train, test = files
    model = folder / "model.json"
    assert main(["fit", str(train), "-o", str(model), "--denoise"]) == 0
    assert json.loads(model.read_text())["denoiser"]["class"] == "CausalWaveletDenoiser"
    offline = folder / "offline.json"
    assert main(["fit", str(train), "-o", str(offline), "--denoise", "offline"]) == 0
    assert json.loads(offline.read_text())["denoiser"]["class"] == "WaveletDenoiser"
    out = folder / "out.parquet"
    assert main(["monitor", str(model), str(test), "-o", str(out)]) == 0
    full = pd.read_parquet(out)
    assert len(full) == 600
    # causal: the first 300 rows score the same whatever comes after them
    head = folder / "head.csv"
    pd.read_parquet(test).iloc[:300].to_csv(head, index=False)
    assert (
        main(["monitor", str(model), str(head), "-o", str(folder / "head_out.csv")])
        == 0
    )
    early = pd.read_csv(folder / "head_out.csv")
    text = ["time", "status", "quality"]
    np.testing.assert_allclose(
        early.drop(columns=text).to_numpy(dtype=float),
        full.drop(columns=text).to_numpy(dtype=float)[:300],
        rtol=1e-10,
        atol=1e-12,
    )


def _run_error(argv, capsys):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code != 0
    assert err.startswith("faultwatch: error:")
    assert len(err.splitlines()) == 1
    return err


def test_bad_inputs_through_the_cli(files, capsys, tmp_path):
    folder, train, test = files
    model = folder / "model.json"
    assert main(["fit", str(train), "-o", str(model)]) == 0
    frame = example_process(100, seed=3)
    cases = {}
    nan = frame.copy()
    nan.loc[4, "feed_flow"] = np.nan
    cases["nan"] = (nan, "missing value")
    text = frame.copy()
    text["pump_power"] = text["pump_power"].astype(object)
    text.loc[9, "pump_power"] = "Inp OutRange"
    cases["text"] = (text, "Inp OutRange")
    cases["missing"] = (frame.drop(columns="pump_power"), "missing from the data")
    cases["extra"] = (frame.assign(spare=1.0), "not in the model")
    back = frame.copy()
    back.loc[50, "time"] = 1.0
    cases["backwards"] = (back, "time goes backwards")
    for name, (data, message) in cases.items():
        path = tmp_path / f"{name}.csv"
        write_table(data, path)
        # the earlier defaults, now explicit (monitor scores missing values and
        # reads status words as missing by default: tests/test_plant_data.py)
        strict = ["--nan-policy", "error", "--non-numeric", "error"]
        err = _run_error(
            ["monitor", str(model), str(path), "-o", str(tmp_path / "o.csv"), *strict],
            capsys,
        )
        assert message in err, name
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    assert "empty" in _run_error(
        ["fit", str(empty), "-o", str(tmp_path / "m.json")], capsys
    )
    constant = tmp_path / "constant.csv"
    write_table(frame.assign(valve=5.0), constant)
    # a frozen tag is left out by default, with a note (tests/test_raw_exports.py)
    assert main(["fit", str(constant), "-o", str(tmp_path / "m.json")]) == 0
    assert "frozen at one value: 'valve' (at 5)" in capsys.readouterr().err
    assert (
        main(["fit", str(constant), "-o", str(tmp_path / "m.json"), "--drop-constant"])
        == 0
    )
    capsys.readouterr()
    few = tmp_path / "few.csv"
    write_table(frame.head(2), few)
    assert "needs at least" in _run_error(
        ["fit", str(few), "-o", str(tmp_path / "m.json")], capsys
    )
    assert "at least 3" in _run_error(
        ["fit", str(few), "--method", "pca", "-o", str(tmp_path / "m.json")], capsys
    )
    assert "more than the data allow" in _run_error(
        [
            "fit",
            str(train),
            "--method",
            "pca",
            "-o",
            str(tmp_path / "m.json"),
            "--components",
            "9",
        ],
        capsys,
    )
    corrupt = tmp_path / "corrupt.json"
    corrupt.write_text("{not json")
    assert "not a valid JSON" in _run_error(
        ["monitor", str(corrupt), str(test), "-o", str(tmp_path / "o.csv")], capsys
    )
    # the extra column can be ignored on request
    extra = tmp_path / "extra.csv"
    write_table(frame.assign(spare=1.0), extra)
    capsys.readouterr()
    assert (
        main(
            [
                "monitor",
                str(model),
                str(extra),
                "-o",
                str(tmp_path / "o.csv"),
                "--ignore-extra",
            ]
        )
        == 0
    )


def test_subprocess_exit_code_and_one_line(tmp_path):
    completed = subprocess.run(
        [
            sys.executable,
            "-m",
            "faultwatch.cli",
            "fit",
            str(tmp_path / "absent.csv"),
            "-o",
            str(tmp_path / "m.json"),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert completed.returncode == 1
    assert completed.stderr.strip().count("\n") == 0
    assert "no such file" in completed.stderr
    assert "Traceback" not in completed.stderr


@pytest.mark.parametrize(
    ("method", "kind"), [(None, "KalmanMonitor"), ("residual", "ResidualMonitor")]
)
def test_command_driven_detectors_through_the_cli(method, kind, tmp_path, capsys):
    """With --commands the default is the Kalman detector; the residual one by name."""
    from faultwatch import plants as P
    from faultwatch.studies.suite import training_runs

    runs = training_runs(scale=0.5, plants=("motor",))["motor"]["envelope"]
    paths = []
    for k, run in enumerate(runs):
        path = tmp_path / f"train{k}.csv"
        run.data.to_csv(path, index=False)
        paths.append(str(path))
    model = tmp_path / "model.json"
    chosen = [] if method is None else ["--method", method]
    argv = ["fit", *paths, "--commands", "u_cmd", "--exclude", "setpoint", *chosen]
    assert main([*argv, "-o", str(model)]) == 0
    assert kind in capsys.readouterr().out or method == "residual"
    assert json.loads(model.read_text())["kind"] == kind
    test = P.simulate(
        P.DCMotor(),
        10.0,
        setpoint=P.constant(1112.0),
        rng=5,
        initial="steady",
        faults=[P.ActuatorGain(gain=0.7, start=5.0)],
    )
    data = tmp_path / "test.csv"
    test.data.to_csv(data, index=False)
    out = tmp_path / "out.csv"
    assert main(["monitor", str(model), str(data), "-o", str(out)]) == 0
    results = pd.read_csv(out)
    assert {"time", "alarm", "blame_speed"} <= set(results)
    assert results["alarm"][:900].mean() < 0.01
    assert results["alarm"][1000:].mean() > 0.95
    assert main(["contributions", str(model), str(data), "--rows", "1000:2000"]) == 0
    capsys.readouterr()  # monitor's stderr note (what it read as fitted)
    assert f"do not apply to a {kind}" in _run_error(
        ["monitor", str(model), str(data), "-o", str(out), "--threshold", "vsa"], capsys
    )


NO_COMMAND_METHODS = {
    "drift": [],
    "pca": [],
    "dpca": ["--param", "lags=1"],
    "cva": ["--param", "lags=2"],
    "calibrated-cva": ["--param", "lags=2", "--param", "window=5"],
}


@pytest.mark.parametrize("method", sorted(NO_COMMAND_METHODS))
def test_every_detector_fits_monitors_and_streams_through_the_cli(
    method, files, capsys, tmp_path
):
    """``fit --method M``, ``monitor`` and ``watch`` (with checkpoint and resume)."""
    from faultwatch.io import load_model

    folder, train, test = files
    model = folder / f"{method}.json"
    assert (
        main(
            [
                "fit",
                str(train),
                "--method",
                method,
                "-o",
                str(model),
                *NO_COMMAND_METHODS[method],
            ]
        )
        == 0
    )
    assert f"fitted {method}" in capsys.readouterr().out
    out = folder / f"{method}.csv"
    assert main(["monitor", str(model), str(test), "-o", str(out)]) == 0
    results = pd.read_csv(out)
    assert len(results) == 600 and "alarm" in results
    assert results["alarm"][350:].mean() > 0.8 and results["alarm"][:300].mean() < 0.1
    capsys.readouterr()
    assert main(["contributions", str(model), str(test), "--rows", "350:600"]) == 0
    assert "outlet_temperature" in capsys.readouterr().out.splitlines()[2]
    # watch: the first half, a stop, then the rest resumes from the checkpoint
    frame = pd.read_parquet(test)
    half, whole = tmp_path / "half.csv", tmp_path / "whole.csv"
    frame.iloc[:250].to_csv(half, index=False)
    frame.to_csv(whole, index=False)
    db, stream = tmp_path / "alarms.sqlite", tmp_path / "stream.csv"
    common = [
        "watch",
        str(model),
        "--alarms",
        str(db),
        "--out",
        str(stream),
        "--batch-rows",
        "40",
    ]
    assert main([*common, "--input", str(half)]) == 0
    assert main([*common, "--input", str(whole)]) == 0
    streamed = pd.read_csv(stream)
    batch = load_model(model).monitor.evaluate(frame.drop(columns="time"))
    np.testing.assert_array_equal(streamed["alarm"], batch.alarm.astype(int))
    first_statistic = next(iter(batch.statistics))
    np.testing.assert_allclose(
        streamed[first_statistic], batch.statistics[first_statistic], rtol=1e-10
    )


def test_unknown_method_lists_the_registered_ones(files, capsys):
    folder, train, _ = files
    err = _run_error(
        ["fit", str(train), "--method", "nope", "-o", str(folder / "m.json")], capsys
    )
    assert "calibrated-cva" in err and "dpca" in err


def test_options_of_other_detectors_are_refused(files, capsys):
    folder, train, _ = files
    err = _run_error(
        [
            "fit",
            str(train),
            "--method",
            "cva",
            "--components",
            "2",
            "-o",
            str(folder / "m.json"),
        ],
        capsys,
    )
    assert "--components does not apply to --method cva" in err
    err = _run_error(
        [
            "fit",
            str(train),
            "--method",
            "cva",
            "--param",
            "nope=1",
            "-o",
            str(folder / "m.json"),
        ],
        capsys,
    )
    assert "not a parameter" in err
