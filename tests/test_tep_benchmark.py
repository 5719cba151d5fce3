"""Tests of the Tennessee Eastman benchmark (faultwatch.studies.tep,
``benchmark tep``)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import faultwatch.studies.tep as tb
from faultwatch import PCAMonitor
from faultwatch.datasets import load_tep

FIXTURE = json.loads(
    (Path(__file__).parent / "reference" / "tep_pca_a9.json").read_text(
        encoding="utf-8"
    )
)


@pytest.fixture(scope="module")
def train() -> pd.DataFrame:
    return load_tep(0, "train")


def test_pca_limits_at_nine_components(train):
    monitor = PCAMonitor(n_components=9).fit(train)
    assert f"{monitor.t2_limit_:.4g}" == "22.39"
    assert f"{monitor.q_limit_:.4g}" == "46.31"
    assert monitor.t2_limit_ == pytest.approx(FIXTURE["t2_limit"], rel=1e-10)
    assert monitor.q_limit_ == pytest.approx(FIXTURE["q_limit"], rel=1e-10)


def test_classic_pca_matches_the_independent_fixture_on_every_fault(train):
    score, config = tb._pca_method(train, 9)
    alarms = {f: score(load_tep(f, "test")) for f in range(22)}
    for key in ("t2", "q"):
        figures = tb.score_alarms({f: a[key] for f, a in alarms.items()})
        for fault in range(1, 22):
            expected = FIXTURE["files"][f"d{fault:02d}_te"][f"{key}_detection_rate"]
            assert figures["fdr"][str(fault)] == pytest.approx(expected, abs=0.001)
        assert figures["far_d00_te"] == pytest.approx(
            FIXTURE[f"d00_te_{key}_false_alarm_rate"], abs=0.001
        )
        assert figures["far_first160_mean"] == pytest.approx(
            FIXTURE[f"mean_{key}_false_alarm_rate_before_onset_d01_d21"], abs=0.001
        )
    assert config["n_components"] == 9


def test_fast_benchmark_subset(tmp_path):
    result = tb.run_benchmark(faults=[1, 4, 11], tradeoff=False, progress=None)
    methods = result["methods"]
    for name in (
        "pca_t2",
        "pca_q",
        "dpca_t2",
        "dpca_q",
        "cva_t2r",
        "recommended",
        "pca_comb_q",
        "pca_vsa_t2",
        "wavelet_pca_q",
        *tb.CVA_MEWMA_DESIGNS,
    ):
        assert name in methods
    for name in tb.CVA_MEWMA_DESIGNS:
        assert methods[name]["config"]["fitted_on"] == "d00.dat only"
        assert methods[name]["config"]["role"] == tb.CVA_MEWMA_DESIGNS[name][1]
    assert result["selection"]["rule"] == tb.SELECTION_RULE
    assert result["delay_bound"] is None  # needs all 18 faults
    for fault in ("1", "4", "11"):
        for key in ("t2", "q"):
            expected = FIXTURE["files"][f"d{int(fault):02d}_te"][
                f"{key}_detection_rate"
            ]
            assert methods[f"pca_{key}"]["fdr"][fault] == pytest.approx(
                expected, abs=0.001
            )
    assert methods["dpca_q"]["config"]["lag_selection"]["lags"] == 2
    assert methods["recommended"]["config"]["fitted_on"] == "d00.dat only"
    assert result["published"]["yin_2012"]["obtained"] is False
    written = tb.write_outputs(result, tmp_path, html=False)
    names = {p.name for p in written}
    assert {"tep.json", "tep.md", "tep_fdr.png"} <= names
    loaded = json.loads((tmp_path / "tep.json").read_text(encoding="utf-8"))
    assert set(loaded) >= {"methods", "published"}
    markdown = (tmp_path / "tep.md").read_text(encoding="utf-8")
    assert "not obtained" in markdown
    assert "| **mean of 18** |" in markdown
    assert "Recommended detector: selection" in markdown


def test_recommended_is_learnt_from_d00_only(train, monkeypatch):
    """Scrambling every test file and forbidding dNN.dat leaves the fit unchanged."""
    real = tb.load_tep
    rng = np.random.default_rng(0)

    def guarded(fault: int, split: str) -> pd.DataFrame:
        if split == "train" and fault != 0:
            raise AssertionError(f"the benchmark read d{fault:02d}.dat")
        frame = real(fault, split)
        if split == "test":  # replace the test data with noise
            frame.loc[:, :] = rng.normal(size=frame.shape)
        return frame

    monkeypatch.setattr(tb, "load_tep", guarded)
    scrambled = tb.run_benchmark(faults=[2], tradeoff=False, progress=None)
    reference = tb.fit_recommended(train).config()
    assert (
        scrambled["methods"]["recommended"]["config"]["combined_limit"]
        == (reference["combined_limit"])
    )
    assert scrambled["methods"]["recommended"]["config"]["cva"] == reference["cva"]
    for design in tb.CVA_MEWMA_DESIGNS:
        fitted = tb.fit_cva_mewma(train, design).config()
        config = scrambled["methods"][design]["config"]
        assert config["combined_limit"] == fitted["combined_limit"]
        assert config["chart_limits"] == fitted["chart_limits"]


@pytest.fixture(scope="module")
def tests_data() -> dict[int, pd.DataFrame]:
    return {f: load_tep(f, "test") for f in range(22)}


def test_recommended_meets_the_targets(train, tests_data):
    detector = tb.fit_recommended(train)
    alarms = {f: detector.evaluate(x).alarm for f, x in tests_data.items()}
    figures = tb.score_alarms(alarms)
    assert figures["mean_fdr_18"] >= 0.90
    assert figures["far_d00_te"] <= 0.01
    assert figures["far_first160_mean"] <= 0.01
    # the two delay summaries: over the 18 faults, and over every detected fault
    # file (the earlier 68.5: the 18 and fault 15 at 685)
    assert figures["mean_delay_18"] == pytest.approx(34.28, abs=0.01)
    assert figures["n_missed_18"] == 0
    assert figures["delay_samples"]["15"] == 685
    assert figures["mean_delay_detected"] == pytest.approx(68.53, abs=0.01)


#: Figures of the CVA-MEWMA designs fixed before test scoring (issue 11 part 3).
DESIGN_FIGURES = {
    "cva_mewma": (0.9178, 0.0, 0.0101, 26.94),
    "cva_ma_mewma": (0.9626, 0.0, 0.0116, 26.50),
}


@pytest.mark.parametrize("design", sorted(DESIGN_FIGURES))
def test_cva_mewma_designs_reproduce_their_figures(train, tests_data, design):
    score, config = tb._cva_mewma_method(train, design)
    figures = tb.score_alarms({f: score(x)["alarm"] for f, x in tests_data.items()})
    fdr, far_d00, far_160, delay = DESIGN_FIGURES[design]
    assert figures["mean_fdr_18"] == pytest.approx(fdr, abs=1e-4)
    assert figures["far_d00_te"] == pytest.approx(far_d00, abs=1e-4)
    assert figures["far_first160_mean"] == pytest.approx(far_160, abs=1e-4)
    assert figures["mean_delay_18"] == pytest.approx(delay, abs=0.01)
    assert config["cva"]["lags"] == 2
    assert config["cva"]["n_states"] == 16


def test_selection_rule_and_delay_bound_on_made_up_figures():
    def fig(fdr, far, delays):
        return {
            "mean_fdr_18": fdr,
            "far_d00_te": far,
            "far_first160_mean": far,
            "mean_delay_18": float(np.mean(delays)),
            "delay_samples": {
                str(f): d for f, d in zip(tb.DETECTABLE_FAULTS, delays, strict=True)
            },
        }

    slow = [0] * 18
    for i, fault in enumerate(tb.DETECTABLE_FAULTS):
        if fault in (13, 18, 20, 21):
            slow[i] = 100
    methods = {
        "recommended": fig(0.94, 0.0, [30] * 18),
        "cva_mewma": fig(0.95, 0.005, slow),
        "noisy": fig(0.99, 0.2, [1] * 18),
    }
    selection = tb._selection(methods)
    assert selection["replaced"] is True
    assert selection["delay_target_met_by"] == []
    methods["cva_mewma"]["far_first160_mean"] = 0.0101
    assert tb._selection(methods)["replaced"] is False
    bound = tb._delay_bound(methods, None)
    assert bound["n_designs"] == 1  # only `recommended` has both FARs <= 1 %
    assert bound["mean_delay_18"] == 30.0
    methods["cva_mewma"]["far_first160_mean"] = 0.0
    bound = tb._delay_bound(methods, None)
    assert bound["best_delay"]["13"] == 30
    assert bound["best_delay"]["1"] == 0
    assert bound["slow_faults_share_of_mean"] == pytest.approx(4 * 30 / 18)


def test_detection_delay_needs_consecutive_alarms():
    alarm = np.zeros(200, dtype=bool)
    alarm[[170, 171, 180, 181, 182]] = True
    assert tb.detection_delay_consecutive(alarm) == 20
    alarm[150:165] = True  # a run through the onset counts from the onset
    assert tb.detection_delay_consecutive(alarm) == 0
    assert tb.detection_delay_consecutive(np.zeros(300, dtype=bool)) is None
    figures = tb.score_alarms({0: np.zeros(960, bool), 1: np.ones(960, bool)})
    assert figures["fdr"] == {"1": 1.0}
    assert figures["far_first160_mean"] == 1.0
    assert figures["delay_samples"] == {"1": 0}


def test_cli_command(tmp_path, capsys):
    parser = argparse.ArgumentParser(prog="faultwatch")
    from faultwatch.cli import benchmark

    benchmark.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(
        [
            "benchmark",
            "tep",
            "--out",
            str(tmp_path),
            "--faults",
            "6",
            "--no-tradeoff",
            "--no-html",
        ]
    )
    assert args.handler(args) == 0
    captured = capsys.readouterr()
    assert "recommended: mean detection rate" in captured.out
    assert "[1/12] pca" in captured.err
    assert (tmp_path / "tep.json").exists()
    with pytest.raises(SystemExit):
        parser.parse_args(["benchmark", "tep", "--out", "x", "--faults", "a,b"])
