"""The thesis re-run end to end (shortened), and its scoring rules."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from faultwatch.cli import main
from faultwatch.studies.thesis import (
    MethodTrace,
    fault_time_intervals,
    score_trace,
    transient_mask,
)


def test_experiment_command_writes_every_file(tmp_path, capsys):
    out = tmp_path / "thesis"
    assert main(["experiment", "thesis", "--out", str(out), "--scale", "0.3"]) == 0
    printed = capsys.readouterr().out
    assert "report:" in printed and "[22/22]" in printed
    for name in (
        "report.html",
        "table_5_1.csv",
        "table_5_2.csv",
        "metrics.csv",
        "settings.json",
    ):
        assert (out / name).stat().st_size > 0, name
    html = (out / "report.html").read_text()
    assert 'src="http' not in html and html.count("data:image/png;base64") >= 40
    table_5_1 = pd.read_csv(out / "table_5_1.csv")
    assert len(table_5_1) == 7 * 4
    assert set(table_5_1["method"]) == {"Q_alpha", "T_alpha", "T_comb", "T_vsa"}
    table_5_2 = pd.read_csv(out / "table_5_2.csv")
    assert len(table_5_2) == 9 * 3
    metrics = pd.read_csv(out / "metrics.csv")
    assert {
        "far_transient",
        "far_elsewhere",
        "detection_rate",
        "delay_s",
        "fragments",
        "isas",
    } <= set(metrics.columns)
    charts = list((out / "charts").glob("*.png"))
    assert len(charts) >= 44 and all(p.read_bytes()[:4] == b"\x89PNG" for p in charts)
    # the observer detects the abrupt sensor fault with its fixed band
    abrupt = metrics[
        (metrics.experiment == "5.1-abrupt") & (metrics.method == "observer_fixed")
    ]
    assert abrupt["detection_rate"].iloc[0] > 0.95


def test_fixed_limits_alarm_in_the_transient_test(tmp_path):
    # 5.2.1 experiment 3: steady-state training, square-wave input, no fault
    from faultwatch.studies.thesis import run_thesis

    paths = run_thesis(tmp_path, names=["5.2.1-exp3"], progress=lambda s: None)
    metrics = pd.read_csv(paths["metrics"]).set_index("method")
    assert metrics.loc["T_alpha", "far_transient"] > 0.3
    assert (
        metrics.loc["T_comb", "far_transient"] < metrics.loc["T_alpha", "far_transient"]
    )


def test_scoring_rules_by_hand():
    time = np.arange(20) * 0.5
    labels = {"faults": [{"start": 2.0, "end": 5.0}], "operating_changes": [7.0]}
    alarm = np.zeros(20, dtype=bool)
    alarm[[4, 5, 7, 8]] = True  # two fragments inside the fault (samples 4..9)
    alarm[15] = True  # inside the 1 s transient after t = 7 (samples 14, 15)
    metrics = score_trace(
        MethodTrace("x", alarm * 1.0, np.zeros(20), alarm), time, labels, 1.0
    )
    assert metrics["fragments"] == 2 and metrics["missing_data"] is True
    assert metrics["detection_rate"] == pytest.approx(4 / 6)
    assert metrics["delay_s"] == pytest.approx(0.0)
    assert metrics["far_transient"] == pytest.approx(1 / 2)
    assert metrics["far_elsewhere"] == 0.0
    assert metrics["false_alarm"] is True
    assert metrics["isas"] == 5.0


def test_overlapping_faults_are_merged_and_transients_marked():
    labels = {
        "faults": [
            {"start": 1.6, "end": 2.35},
            {"start": 1.8, "end": 2.0},
            {"start": 3.0, "end": None},
        ]
    }
    assert fault_time_intervals(labels, 5.0) == [(1.6, 2.35), (3.0, 5.0)]
    mask = transient_mask(np.arange(10.0), [2.0, 7.5], 1.0)
    np.testing.assert_array_equal(np.flatnonzero(mask), [2, 8])
