"""Tests for faultwatch.plotting: the drawn data, not just the types."""

from __future__ import annotations

import io
from collections.abc import Iterator
from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.colors import to_rgb, to_rgba
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle
from numpy.testing import assert_allclose

from faultwatch.exceptions import DataError
from faultwatch.plotting import (
    alarm_spans,
    contribution_bars,
    monitoring_chart,
    monitoring_grid,
    scree_plot,
    signals_plot,
)

N = 50
TIME = np.linspace(0.0, 4.9, N)
STAT = np.concatenate([np.full(20, 1.0), np.full(10, 8.0), np.full(20, 2.0)])
LIMIT = 5.0


@pytest.fixture
def figures() -> Iterator[list[Figure]]:
    """Collect figures and close them after the test."""
    made: list[Figure] = []
    yield made
    for fig in made:
        plt.close(fig)


def _render(fig: Figure) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=40)
    return buffer.getvalue()


def _line_with_label(ax: Axes, label: str) -> Line2D:
    (line,) = [line for line in ax.get_lines() if line.get_label() == label]
    return line


def _fault_spans(ax: Axes) -> list[Rectangle]:
    return [
        p
        for p in ax.patches
        if isinstance(p, Rectangle) and p.get_facecolor()[:3] == to_rgb("#f2b134")
    ]


class TestAlarmRuns:
    def test_runs(self) -> None:
        assert alarm_spans([0, 1, 2, 3, 4], [0, 1, 1, 0, 1]) == [(1, 3), (4, 4)]
        assert alarm_spans([0, 1, 2], [0, 0, 0]) == []
        assert alarm_spans([0, 1, 2], [1, 1, 1]) == [(0, 2)]


class TestMonitoringChart:
    def test_draws_statistic_threshold_and_derived_alarm(
        self, figures: list[Figure]
    ) -> None:
        fig = monitoring_chart(TIME, STAT, LIMIT, statistic_name="Q", title="demo")
        figures.append(fig)
        stat_ax, alarm_ax = fig.axes
        assert_allclose(_line_with_label(stat_ax, "Q").get_ydata(), STAT)
        assert_allclose(_line_with_label(stat_ax, "threshold").get_ydata(), LIMIT)
        (alarm_line,) = alarm_ax.get_lines()
        assert_allclose(alarm_line.get_ydata(), (STAT > LIMIT).astype(float))
        assert stat_ax.get_title() == "demo"
        assert stat_ax.get_ylabel() == "Q"
        assert _render(fig)[:8] == b"\x89PNG\r\n\x1a\n"

    def test_time_varying_threshold_and_explicit_alarm(
        self, figures: list[Figure]
    ) -> None:
        threshold = np.linspace(3.0, 9.0, N)
        alarm = np.zeros(N, dtype=bool)
        alarm[5] = True
        fig = monitoring_chart(TIME, STAT, threshold, alarm)
        figures.append(fig)
        stat_ax, alarm_ax = fig.axes
        assert_allclose(_line_with_label(stat_ax, "threshold").get_ydata(), threshold)
        assert_allclose(alarm_ax.get_lines()[0].get_ydata(), alarm.astype(float))

    def test_fault_intervals_are_shaded(self, figures: list[Figure]) -> None:
        intervals = [(2.0, 2.9), (4, 4.5)]
        fig = monitoring_chart(TIME, STAT, LIMIT, fault_intervals=intervals)
        figures.append(fig)
        stat_ax, alarm_ax = fig.axes
        spans = _fault_spans(stat_ax)
        assert len(spans) == 2
        assert_allclose(spans[0].get_x(), 2.0)
        assert_allclose(spans[0].get_width(), 0.9)
        assert len(_fault_spans(alarm_ax)) == 2

    def test_log_scale(self, figures: list[Figure]) -> None:
        fig = monitoring_chart(TIME, STAT, LIMIT, log_scale=True)
        figures.append(fig)
        assert fig.axes[0].get_yscale() == "log"
        with pytest.raises(DataError, match="log_scale"):
            monitoring_chart(TIME, STAT - 1.0, LIMIT, log_scale=True)

    def test_single_axes_marks_alarm_runs(self, figures: list[Figure]) -> None:
        fig = Figure()
        figures.append(fig)
        ax = fig.subplots()
        assert monitoring_chart(TIME, STAT, LIMIT, ax=ax) is fig
        alarm_spans = [
            p for p in ax.patches if p.get_facecolor()[:3] == to_rgb("#d62728")
        ]
        assert len(alarm_spans) == 1
        assert_allclose(alarm_spans[0].get_x(), TIME[20])
        assert_allclose(alarm_spans[0].get_width(), TIME[30] - TIME[20])

    def test_pair_of_axes(self, figures: list[Figure]) -> None:
        fig = Figure()
        figures.append(fig)
        top, bottom = fig.subplots(2, 1)
        monitoring_chart(None, STAT, LIMIT, ax=(top, bottom))
        assert bottom.get_ylabel() == "alarm"
        assert bottom.get_xlabel() == "sample"
        assert_allclose(top.get_lines()[0].get_xdata(), np.arange(N))

    def test_datetime_time(self, figures: list[Figure]) -> None:
        time = pd.date_range("2024-01-01", periods=N, freq="s")
        intervals = [(time[20], time[29])]
        fig = monitoring_chart(time, STAT, LIMIT, fault_intervals=intervals)
        figures.append(fig)
        _render(fig)
        assert len(_fault_spans(fig.axes[0])) == 1

    @pytest.mark.parametrize(
        ("kwargs", "match"),
        [
            ({"statistic": STAT[:-1]}, "49 samples"),
            ({"time": TIME[:-1]}, "time has 49"),
            ({"threshold": np.full(N, np.nan)}, "non-finite"),
            ({"alarm": np.full(N, 2.0)}, "0/1"),
            ({"threshold": None}, "alarm="),
            ({"fault_intervals": [(3.0, 2.0)]}, "ends before"),
            ({"fault_intervals": [(1.0, 2.0, 3.0)]}, "pair"),
            ({"statistic": ["a"] * N}, "numeric"),
        ],
    )
    def test_errors(self, kwargs: dict[str, object], match: str) -> None:
        arguments: dict[str, object] = {
            "time": TIME,
            "statistic": STAT,
            "threshold": np.full(N, LIMIT),
            "alarm": None,
        }
        arguments.update(kwargs)
        with pytest.raises(DataError, match=match):
            monitoring_chart(
                arguments.pop("time"),
                arguments.pop("statistic"),
                arguments.pop("threshold"),
                arguments.pop("alarm"),
                **arguments,  # type: ignore[arg-type]
            )


@dataclass
class _Panel:
    name: str
    statistic: np.ndarray
    threshold: float
    alarm: np.ndarray | None = None


class TestMonitoringGrid:
    def test_rows_and_columns(self, figures: list[Figure]) -> None:
        panels = [
            {"name": "Q (Q_alpha)", "statistic": STAT, "threshold": LIMIT},
            _Panel("T² (T_alpha)", 2 * STAT, 3.0),
            {
                "name": "T² (T_vsa)",
                "statistic": STAT,
                "threshold": np.full(N, 1.5),
                "alarm": np.zeros(N),
                "statistic_name": "T²",
            },
        ]
        fig = monitoring_grid(TIME, panels, fault_intervals=[(2.0, 2.9)], title="grid")
        figures.append(fig)
        axes = fig.axes
        assert len(axes) == 6
        assert axes[0].get_title(loc="left") == "(a) Q (Q_alpha)"
        assert axes[1].get_title(loc="left") == "(a) alarm signal"
        assert axes[4].get_ylabel() == "T²"
        # right column: alarm signals; the third uses the explicit (all-zero) alarm
        assert_allclose(axes[1].get_lines()[0].get_ydata(), STAT > LIMIT)
        assert_allclose(axes[3].get_lines()[0].get_ydata(), 2 * STAT > 3.0)
        assert_allclose(axes[5].get_lines()[0].get_ydata(), 0.0)
        assert all(len(_fault_spans(ax)) == 1 for ax in axes)
        assert fig.get_suptitle() == "grid"
        _render(fig)

    def test_errors(self) -> None:
        with pytest.raises(DataError, match="empty"):
            monitoring_grid(TIME, [])
        with pytest.raises(DataError, match="'threshold'"):
            monitoring_grid(TIME, [{"name": "a", "statistic": STAT}])
        with pytest.raises(DataError, match="same time axis"):
            monitoring_grid(
                TIME,
                [
                    {"name": "a", "statistic": STAT, "threshold": 1.0},
                    {"name": "b", "statistic": STAT[:10], "threshold": 1.0},
                ],
            )


class TestContributionBars:
    def test_bars_in_variable_order_with_limit(self, figures: list[Figure]) -> None:
        values = [0.5, 3.0, -0.2, 1.5]
        fig = contribution_bars(values, ["a", "b", "c", "d"], limit=1.0, title="T²")
        figures.append(fig)
        ax = fig.axes[0]
        assert_allclose([bar.get_height() for bar in ax.patches], values)
        assert [t.get_text() for t in ax.get_xticklabels()] == ["a", "b", "c", "d"]
        red = to_rgba("#d62728")
        over = [bar.get_facecolor() == red for bar in ax.patches]
        assert over == [False, True, False, True]
        assert ax.get_title() == "T²"

    def test_top_sorted_with_per_variable_limit(self, figures: list[Figure]) -> None:
        values = np.array([0.5, 3.0, 0.2, 1.5])
        limits = np.array([0.1, 5.0, 0.0, 0.0])
        fig = contribution_bars(values, ["a", "b", "c", "d"], top=3, limit=limits)
        figures.append(fig)
        ax = fig.axes[0]
        assert_allclose([bar.get_height() for bar in ax.patches], [3.0, 1.5, 0.5])
        assert [t.get_text() for t in ax.get_xticklabels()] == ["b", "d", "a"]
        red = to_rgba("#d62728")
        assert [bar.get_facecolor() == red for bar in ax.patches] == [False, True, True]
        (segments,) = [c for c in ax.collections if isinstance(c, LineCollection)]
        assert_allclose([s[0][1] for s in segments.get_segments()], [5.0, 0.0, 0.1])

    def test_series_names(self, figures: list[Figure]) -> None:
        fig = contribution_bars(pd.Series([1.0, 2.0], index=["speed", "current"]))
        figures.append(fig)
        labels = [t.get_text() for t in fig.axes[0].get_xticklabels()]
        assert labels == ["speed", "current"]

    def test_errors(self) -> None:
        with pytest.raises(DataError, match="limit has 1"):
            contribution_bars([1.0, 2.0], ["a", "b"], limit=[1.0])
        with pytest.raises(DataError, match="names has 1"):
            contribution_bars([1.0, 2.0], ["a"])
        with pytest.raises(DataError, match="empty"):
            contribution_bars([], [])


class TestScreePlot:
    EIGENVALUES = np.array([2.0, 1.0, 0.6, 0.4])  # sum 4: CPV 50, 75, 90, 100

    def test_cpv_line_and_target_choice(self, figures: list[Figure]) -> None:
        fig = scree_plot(self.EIGENVALUES, cpv_target=85)
        figures.append(fig)
        bar_ax, cpv_ax = fig.axes
        assert_allclose([b.get_height() for b in bar_ax.patches], self.EIGENVALUES)
        assert_allclose(_line_with_label(cpv_ax, "CPV").get_ydata(), [50, 75, 90, 100])
        # the smallest a with CPV >= 85 is 3: retained bars are dark, a marker at 3.5
        dark = to_rgba("#1f5fa8")
        assert [b.get_facecolor() == dark for b in bar_ax.patches] == [
            True,
            True,
            True,
            False,
        ]
        marker_x = [
            line.get_xdata()[0]
            for line in cpv_ax.get_lines()
            if line.get_linestyle() == ":"
        ]
        assert_allclose(marker_x, [3.5])
        assert any("a = 3" in t.get_text() for t in cpv_ax.texts)

    def test_explicit_components_and_rounding_negatives(
        self, figures: list[Figure]
    ) -> None:
        fig = scree_plot([3.0, 1.0, -1e-14], n_components=1, log_scale=True)
        figures.append(fig)
        bar_ax, cpv_ax = fig.axes
        assert bar_ax.get_yscale() == "log"
        assert len(bar_ax.patches) == 2  # the zero eigenvalue has no bar on a log axis
        assert_allclose(_line_with_label(cpv_ax, "CPV").get_ydata(), [75, 100, 100])

    @pytest.mark.parametrize(
        ("kwargs", "match"),
        [
            ({"eigenvalues": [1.0, 2.0]}, "decreasing"),
            ({"eigenvalues": [1.0, -0.5]}, "non-negative"),
            ({"eigenvalues": [0.0, 0.0]}, "positive sum"),
            ({"n_components": 5}, r"\[1, 4\]"),
            ({"cpv_target": 0.9}, "percentage"),
        ],
    )
    def test_errors(self, kwargs: dict[str, object], match: str) -> None:
        eigenvalues = kwargs.pop("eigenvalues", self.EIGENVALUES)
        with pytest.raises(DataError, match=match):
            scree_plot(eigenvalues, **kwargs)  # type: ignore[arg-type]


class TestSignalsPlot:
    def test_stacked_rows(self, figures: list[Figure]) -> None:
        signals = {"speed": STAT, "current": -STAT}
        fig = signals_plot(TIME, signals, fault_intervals=[(1.0, 2.0)], title="s")
        figures.append(fig)
        axes = fig.axes
        assert [ax.get_ylabel() for ax in axes] == ["speed", "current"]
        assert_allclose(axes[1].get_lines()[0].get_ydata(), -STAT)
        assert all(len(_fault_spans(ax)) == 1 for ax in axes)
        _render(fig)

    def test_dataframe(self, figures: list[Figure]) -> None:
        frame = pd.DataFrame({"a": STAT, "b": 2 * STAT, "c": 3 * STAT})
        fig = signals_plot(None, frame)
        figures.append(fig)
        assert [ax.get_ylabel() for ax in fig.axes] == ["a", "b", "c"]
        assert fig.axes[-1].get_xlabel() == "sample"

    def test_errors(self) -> None:
        with pytest.raises(DataError, match="empty"):
            signals_plot(TIME, {})
        with pytest.raises(DataError, match="'b' has 10"):
            signals_plot(TIME, {"a": STAT, "b": STAT[:10]})
        with pytest.raises(DataError, match="dict"):
            signals_plot(TIME, [STAT])  # type: ignore[arg-type]
