"""The worst-source selection rule, the alarm count and the new-steady-state rule."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from faultwatch import DriftAwareMonitor
from faultwatch.studies import candidates, inject, select

TARGETS = {
    "a": {"f1": (">", 0.80), "far": ("<", 10.0)},
    "a2": {"f1": (">", 0.80), "far": ("<", 10.0)},
    "b": {"alarm_events": ("<=", 3.0)},
}


def test_worst_source_picks_the_candidate_that_meets_every_target():
    great = {"f1": 0.99, "far": 1.0}
    table = {
        # far better on the pooled average, but one alarm too many on source b
        "pooled-best": {"a": great, "a2": great, "b": {"alarm_events": 4}},
        "thin": {
            "a": {"f1": 0.805, "far": 9.9},
            "a2": {"f1": 0.805, "far": 9.9},
            "b": {"alarm_events": 3},
        },
        "meets-all": {
            "a": {"f1": 0.81, "far": 9.5},
            "a2": {"f1": 0.84, "far": 5.0},
            "b": {"alarm_events": 2},
        },
    }
    out = select.select_by_worst_source(table, TARGETS)
    rows = out["candidates"]
    assert not rows["pooled-best"]["meets_all"]
    assert rows["pooled-best"]["worst_source"] == "b"
    pooled_f1 = {n: np.mean([t["a"]["f1"], t["a2"]["f1"]]) for n, t in table.items()}
    assert max(pooled_f1, key=pooled_f1.get) == "pooled-best"
    assert rows["thin"]["meets_all"] and rows["meets-all"]["meets_all"]
    # worst margins: thin min(0.00625, 0.01, 0) ; meets-all min(0.0125, 0.05, 1/3)
    assert rows["thin"]["worst_margin"] == 0
    assert rows["meets-all"]["worst_margin"] == pytest.approx(0.0125)
    assert out["chosen"] == "meets-all"
    assert out["best_worst"] == "meets-all"


def test_no_eligible_candidate_chooses_nothing_but_names_the_best_worst():
    table = {
        "x": {
            "a": {"f1": 0.70, "far": 5.0},
            "a2": {"f1": 0.9, "far": 1.0},
            "b": {"alarm_events": 1},
        },
        "y": {
            "a": {"f1": 0.79, "far": 5.0},
            "a2": {"f1": 0.9, "far": 1.0},
            "b": {"alarm_events": 9},
        },
    }
    out = select.select_by_worst_source(table, TARGETS)
    assert out["chosen"] is None
    assert out["best_worst"] == "x"  # -0.125 against y's -2
    assert out["fallback"] is None  # no "drift" default in this table


def test_fallback_needs_every_source_the_default_meets_and_a_better_worst():
    def row(f1: float, events: int) -> dict:
        return {
            "a": {"f1": f1, "far": 5.0},
            "a2": {"f1": 0.9, "far": 1.0},
            "b": {"alarm_events": events},
        }

    table = {
        "drift": row(0.70, 1),  # meets a2 and b; worst a: -0.125
        "better-but-loses-b": row(0.79, 4),  # worst b: -1/3
        "loses-b": row(0.78, 5),
        "step": row(0.75, 3),  # meets a2 and b; worst a: -0.0625
        "bigger-step": row(0.78, 2),  # worst a: -0.025
    }
    out = select.select_by_worst_source(table, TARGETS)
    assert out["chosen"] is None
    assert out["fallback"] == "bigger-step"
    table.pop("bigger-step")
    table.pop("step")
    assert select.select_by_worst_source(table, TARGETS)["fallback"] is None
    # an eligible candidate leaves no room for the fall-back
    table["all"] = row(0.85, 1)
    out = select.select_by_worst_source(table, TARGETS)
    assert out["chosen"] == "all" and out["fallback"] is None


def test_round_three_grid_is_fixed():
    grid = candidates.round_three_grid()
    assert [c.name for c in grid] == [
        "drift",
        "drift-rq0.95",
        "drift-rq1",
        "drift-rq0.95-off10",
        "drift-rq1-off10",
        "drift-rq1-off30",
        "drift-guarded-rq1-off10",
    ]
    assert grid[4].params == {"release_quantile": 1.0, "off_delay": 10}


def test_a_missing_metric_fails_its_target():
    ok, margin = select.source_margin({"f1": math.nan, "far": 1.0}, TARGETS["a"])
    assert not ok and margin == -math.inf


def test_margins_and_strictness():
    assert select.target_margin(0.9, ">", 0.8) == pytest.approx(0.125)
    assert select.target_margin(3, "<=", 3) == 0
    assert select.source_margin({"alarm_events": 3}, TARGETS["b"])[0]
    assert not select.source_margin({"f1": 0.80, "far": 1}, TARGETS["a"])[0]


def test_alarm_events_counts_rising_edges():
    assert select.alarm_events(np.array([1, 1, 0, 1, 0, 0, 1])) == 3
    assert select.alarm_events(np.array([0, 0])) == 0


def test_targets_are_fixed_per_source():
    assert set(select.TARGETS) == set(select.SOURCES)
    assert select.TARGETS["skab-valve1"]["f1"] == (">", 0.80)
    assert select.TARGETS["skab-anomaly-free"]["alarm_events"] == ("<=", 3.0)
    assert select.TARGETS["injected-tep"]["far"] == ("<", 5.0)


def _stream(rows: int = 1400, step_at: int = 700, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((rows, 2))
    noise[step_at:, 0] += 6.0  # a new steady level on a stationary signal
    return pd.DataFrame(noise, columns=["a", "b"])


def test_new_steady_state_reanchors_after_a_settled_step_and_remembers():
    frame = _stream()
    bare = candidates.Candidate("drift", "drift").fit(frame.iloc[:400])
    assert bare.alarm(frame)[1000:].mean() > 0.9  # the static detector latches
    rule = candidates.NewSteadyState(DriftAwareMonitor(), window=60, recede=1.0)
    rule.fit(frame.iloc[:400])
    result = rule.evaluate(frame)
    assert result.alarm[700:760].any()  # the step is alarmed first
    assert result.alarm[1000:].mean() < 0.1  # then accepted as a new state
    assert result.events and result.events[0]["kind"] == candidates.NEW_STATE_EVENT
    assert result.events[0]["drifted"][0] == "a"
    assert len(result.references) == len(result.events) + 1
    assert not result.references[0].any()


def test_new_steady_state_keeps_the_alarm_of_a_frozen_sensor():
    frame = _stream(step_at=10_000)
    frame.iloc[700:, 0] = frame.iloc[699, 0] + 5.0  # stuck far away
    rule = candidates.NewSteadyState(DriftAwareMonitor(), window=60, recede=1.0)
    result = rule.fit(frame.iloc[:400]).evaluate(frame)
    assert not result.events
    assert result.alarm[760:].mean() > 0.9


def test_candidate_grid_starts_with_the_default():
    grid = candidates.candidate_grid()
    assert grid[0].name == "drift" and grid[0].method == "drift" and not grid[0].params
    assert {"pca", "drift-guarded"} <= {c.name for c in grid}
    assert any(c.new_state for c in grid)
    assert len(candidates.candidate_grid(quick=True)) < len(grid)


def test_merged_alarm_events_joins_alarms_closer_than_the_gap():
    alarm = np.array([0, 1, 1, 0, 0, 1, 0] + [0] * 100 + [1, 1])
    assert select.merged_alarm_events(alarm, gap=60) == 2
    assert select.merged_alarm_events(np.zeros(3)) == 0


def test_remembering_the_training_reference_clears_on_return():
    frame = _stream()
    frame.iloc[1100:, 0] -= 6.0  # the step ends: back at the training level
    alarms = {}
    for remember in (False, True):
        rule = candidates.NewSteadyState(
            DriftAwareMonitor(), window=60, recede=1.0, remember=remember
        ).fit(frame.iloc[:400])
        alarms[remember] = rule.evaluate(frame).alarm
    assert alarms[False][1100:1160].mean() > 0.5  # left the new reference
    assert alarms[True][1110:1160].mean() < 0.1  # but it is the old one


def test_injected_and_long_normal_evaluation_on_a_small_recording():
    rng = np.random.default_rng(3)
    index = pd.date_range("2020-01-01", periods=1600, freq="s")
    frame = pd.DataFrame(
        rng.standard_normal((1600, 2)), columns=["a", "b"], index=index
    )
    layout = inject.InjectionLayout(400, (100, 200), (100, 150), 100, 20)
    cases = inject.fault_cases(frame, layout, kinds=("bias",), sizes=(8.0,), seed=1)
    drift = candidates.Candidate("drift", "drift")
    out = select.evaluate_injected(drift, cases)
    assert out["cases"] == 4 and out["missed"] == 0
    assert 0 <= out["far"] < 100 and out["missed_by_kind"] == {"bias": 0}
    normal = select.evaluate_long_normal(drift, frame)
    assert normal["test_rows"] == 1200
    assert normal["alarm_events"] >= normal["alarm_events_merged"]


@pytest.mark.parametrize("remember", [False, True])
def test_new_steady_state_chunked_equals_batch(remember):
    frame = _stream()
    frame.iloc[1100:, 0] -= 6.0
    rule = candidates.NewSteadyState(
        DriftAwareMonitor(), window=60, recede=1.0, remember=remember
    ).fit(frame.iloc[:400])
    batch = rule.evaluate(frame)
    assert batch.events  # the rule fires in this stream
    alarms, ratios, events, state = [], [], [], None
    for start in range(0, len(frame), 137):
        part = rule.evaluate(frame.iloc[start : start + 137], state=state)
        alarms.append(part.alarm)
        ratios.append(part.ratio)
        events += part.events
        state = part.state
    np.testing.assert_array_equal(np.concatenate(alarms), batch.alarm)
    np.testing.assert_array_equal(np.concatenate(ratios), batch.ratio)
    assert [e["row"] for e in events] == [e["row"] for e in batch.events]
    assert len(part.references) == len(batch.references)


def test_frozen_tag_check_alarms_on_a_stuck_tag_and_names_it():
    frame = _stream(step_at=10_000)
    frame.iloc[700:900, 1] = frame.iloc[699, 1]  # b is stuck, at a normal value
    check = candidates.FrozenTagCheck(window=30, ratio=0.1).fit(frame.iloc[:400])
    alarm, frozen, _ = check.evaluate(frame)
    assert not alarm[:700].any()
    assert alarm[730:900].all() and not alarm[910:].any()
    assert frozen == ["b"]


def test_frozen_tag_check_chunked_equals_batch():
    frame = _stream(step_at=10_000)
    frame.iloc[700:900, 1] = 0.0
    check = candidates.FrozenTagCheck(window=30).fit(frame.iloc[:400])
    batch = check.evaluate(frame)[0]
    parts, state = [], None
    for start in range(0, len(frame), 17):
        alarm, _, state = check.evaluate(frame.iloc[start : start + 17], state=state)
        parts.append(alarm)
    np.testing.assert_array_equal(np.concatenate(parts), batch)


def test_hold_alarm_merges_re_alarms_and_is_chunkable():
    alarm = np.array([0, 1, 0, 0, 1, 0, 0, 0, 0, 1], dtype=bool)
    held, _ = candidates.hold_alarm(alarm, 2)
    assert held.tolist() == [0, 1, 1, 1, 1, 1, 1, 0, 0, 1]
    assert select.alarm_events(held) == 2
    first, since = candidates.hold_alarm(alarm[:5], 2)
    second, _ = candidates.hold_alarm(alarm[5:], 2, since)
    np.testing.assert_array_equal(np.concatenate([first, second]), held)


def test_residual_guard_needs_a_normal_residual_statistic_to_accept():
    frame = _stream()
    rule = candidates.NewSteadyState(
        DriftAwareMonitor(), window=60, recede=1.0, residual_guard=True
    ).fit(frame.iloc[:400])
    result = rule.evaluate(frame)
    ratio = candidates.residual_ratio(
        DriftAwareMonitor().fit(frame.iloc[:400]).evaluate(frame)
    )
    for event in result.events:
        row = event["row"]
        assert ratio[row - 29 : row + 1].max() <= 1.0


def test_the_held_out_set_differs_from_the_development_one():
    assert select.HELD_OUT_SEED != select.SEED
    assert not set(select.HELD_OUT_SIZES_SD) & set(inject.SIZES_SD)
    assert not set(inject.HELD_OUT_KINDS) & set(inject.FAULT_KINDS)
    for source, targets in select.HELD_OUT_TARGETS.items():
        assert source not in select.SOURCES
        assert targets == select.TARGETS["injected-" + source.split("-")[-1]]


def test_round_two_candidates_are_in_the_full_grid_with_unique_names():
    names = [c.name for c in candidates.candidate_grid()]
    assert len(names) == len(set(names))
    assert {c.name for c in candidates.round_two_grid()} <= set(names)


def test_confirm_alarm_drops_short_events_and_is_chunkable():
    alarm = np.array([1, 1, 0, 1, 1, 1, 1, 0, 1], dtype=bool)
    shown, _ = candidates.confirm_alarm(alarm, 3)
    assert shown.tolist() == [0, 0, 0, 0, 0, 1, 1, 0, 0]
    first, run = candidates.confirm_alarm(alarm[:5], 3)
    second, _ = candidates.confirm_alarm(alarm[5:], 3, run)
    np.testing.assert_array_equal(np.concatenate([first, second]), shown)


def test_residual_cusum_catches_a_small_bias_on_one_tag_and_is_chunkable():
    rng = np.random.default_rng(5)
    frame = pd.DataFrame(rng.standard_normal((1400, 6)), columns=list("abcdef"))
    frame.iloc[800:1000, 2] += 1.5  # 1.5 sd on one tag of six
    check = candidates.ResidualCusum(drift=0.5).fit(frame.iloc[:400])
    batch, _ = check.evaluate(frame)
    assert batch[800:1000].mean() > 0.5
    assert batch[:800].mean() < 0.02
    parts, state = [], None
    for start in range(0, len(frame), 101):
        alarm, state = check.evaluate(frame.iloc[start : start + 101], state=state)
        parts.append(alarm)
    np.testing.assert_array_equal(np.concatenate(parts), batch)


def test_a_candidate_ors_its_checks_then_confirms_then_holds():
    frame = _stream(step_at=10_000)
    frame.iloc[700:900, 1] = frame.iloc[699, 1]
    off = {"frozen_window": None}  # the detector without its own frozen check
    plain = candidates.Candidate("d", "drift", off).fit(frame.iloc[:400]).alarm(frame)
    checked = candidates.Candidate(
        "d", "drift", off, frozen={"window": 30, "ratio": 0.1}, confirm=5, hold=20
    ).fit(frame.iloc[:400])
    alarm = checked.alarm(frame)
    assert alarm[740:900].all() and not plain[740:900].all()
    assert checked.last_frozen == ["b"]


def test_round_four_grid_is_fixed():
    grid = candidates.round_four_grid()
    assert [c.name for c in grid] == [
        "drift",
        "drift-level1",
        "drift-level1-ns60-r0.5-mem",
        "drift-level1-ns60-r0.25-mem",
        "drift-level1-ns120-r0.5-mem",
        "drift-level2-ns60-r0.5-mem",
    ]
    assert grid[2].params == {"level_factor": 1.0}
    assert grid[2].new_state == {"window": 60, "recede": 0.5, "remember": True}
    assert set(select.ROUNDS) == {2, 3, 4}
