"""The new-operating-state test and accepted states (faultwatch.operating).

Numbers are checked against windows worked by hand, chunked scoring against
one call, and the command line end to end (fit, monitor, accept, monitor).
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from faultwatch import DriftAwareMonitor
from faultwatch.cli import main
from faultwatch.exceptions import DataError
from faultwatch.operating import (
    NEW_STATE_KIND,
    OperatingReference,
    OperatingState,
    new_state_events,
)
from faultwatch.scoring import ScoringState, score_table


def _training(n: int = 600, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    return pd.DataFrame(rng.normal(size=(n, 3)), columns=["a", "b", "c"])


def test_reference_by_hand() -> None:
    # 0, 1, 2, ..., 9 then 10 rows of 100: window 10 -> half means
    values = np.concatenate([np.arange(10.0), np.full(10, 5.0)])
    frame = pd.DataFrame({"x": values})
    ref = OperatingReference.from_training([frame], window=10)
    assert ref.window == 10
    # windows: the first (0..9) has half means 2 and 7: shift 5, the largest
    assert ref.shift_limit[0] == pytest.approx(5.0)
    assert ref.mean[0] == pytest.approx(values.mean())
    assert ref.scale[0] == pytest.approx(values.std(ddof=1))
    # first differences: nine 1s, one -4, nine 0s: mean of |d| is 13/19
    assert ref.diff_scale[0] == pytest.approx(13 / 19)


def test_short_training_shortens_the_window_or_gives_none() -> None:
    assert OperatingReference.from_training([_training(50)]).window == 25
    assert OperatingReference.from_training([_training(19)]) is None


def test_windows_stay_within_runs() -> None:
    # two flat runs at different levels: no window spans the jump
    runs = [
        pd.DataFrame({"x": 0.1 * np.sin(np.arange(100.0))}),
        pd.DataFrame({"x": 10 + 0.1 * np.sin(np.arange(100.0))}),
    ]
    ref = OperatingReference.from_training(runs, window=20)
    assert ref.shift_limit[0] < 0.2
    pooled = OperatingReference.from_training([pd.concat(runs)], window=20)
    assert pooled.shift_limit[0] > 5


def test_new_state_needs_alarm_steadiness_and_a_move() -> None:
    train = _training()
    ref = OperatingReference.from_training([train], window=40)
    rng = np.random.default_rng(1)
    noise = rng.normal(size=(300, 3))
    data = pd.DataFrame(noise, columns=["a", "b", "c"])
    data.loc[100:, "a"] += 6.0  # a step to a new level, steady after
    alarm = np.zeros(300, dtype=bool)
    alarm[100:] = True
    check = ref.evaluate(data, alarm)
    new = check.new_state
    assert not new[:100].any()  # no alarm, no new state
    # a window ending at 129 has 10 of its first half's 20 rows after the step:
    # its half means differ by 3, beyond any training window's difference
    assert ref.shift_limit.max() < 2.0
    assert not new[100:130].any()
    # white noise: now and then a window's half means differ by more than in
    # any training window
    assert new[160:].mean() > 0.9
    assert list(check.moved[200]) == ["a"]
    assert check.moved[200]["a"] == pytest.approx(
        (data["a"][161:201].mean() - ref.mean[0]) / ref.scale[0]
    )
    # the same rows without alarm: nothing
    assert not ref.evaluate(data, np.zeros(300, dtype=bool)).new_state.any()
    # a ramp still rising is not steady
    ramp = pd.DataFrame(noise.copy(), columns=["a", "b", "c"])
    ramp.loc[100:, "a"] += np.linspace(0, 40, 200)
    assert not ref.evaluate(ramp, alarm).new_state.any()
    # a frozen tag at a new level is not steady either
    frozen = data.copy()
    frozen.loc[100:, "a"] = 6.0
    assert not ref.evaluate(frozen, alarm).new_state.any()
    # a missing value keeps its windows out
    holey = data.copy()
    holey.loc[250, "b"] = np.nan
    new_holey = ref.evaluate(holey, alarm).new_state
    assert not new_holey[250:290].any()
    np.testing.assert_array_equal(new_holey[290:], new[290:])


@pytest.mark.parametrize("sizes", [(1,), (7, 13), (39, 40, 41), (150,)])
def test_chunked_equals_batch(sizes: tuple[int, ...]) -> None:
    ref = OperatingReference.from_training([_training()], window=40)
    rng = np.random.default_rng(2)
    data = pd.DataFrame(rng.normal(size=(300, 3)), columns=["a", "b", "c"])
    data.loc[80:, "b"] -= 5.0
    alarm = np.zeros(300, dtype=bool)
    alarm[70:260] = True
    batch = ref.evaluate(data, alarm)
    state, got, start = None, [], 0
    cuts = list(np.cumsum(sizes * (300 // sum(sizes) + 1)))
    for stop in [c for c in cuts if c < 300] + [300]:
        if stop <= start:
            continue
        part = ref.evaluate(data.iloc[start:stop], alarm[start:stop], state=state)
        state = OperatingState.from_dict(json.loads(json.dumps(part.state.to_dict())))
        got.append(part.new_state)
        start = stop
    np.testing.assert_array_equal(np.concatenate(got), batch.new_state)


def test_events_name_the_last_state_and_the_rows_to_accept() -> None:
    new = np.zeros(20, dtype=bool)
    alarm = np.zeros(20, dtype=bool)
    alarm[5:15] = True
    new[8:12] = True
    moved = {r: {"x": float(r)} for r in range(8, 12)}
    (event,) = new_state_events(new, moved, alarm, first_row=100, window=3)
    assert event == {
        "kind": NEW_STATE_KIND,
        "start": 108,
        "end": 115,
        "last": 111,
        "accept_from": 109,
        "moved": {"x": 11.0},
        "single_tag": True,
    }


def test_accept_moves_the_reference_and_refuses_unsteady_rows() -> None:
    ref = OperatingReference.from_training([_training()], window=40)
    rng = np.random.default_rng(3)
    rows = pd.DataFrame(rng.normal(size=(100, 3)), columns=["a", "b", "c"])
    rows["a"] += 8.0
    offsets = ref.accept(rows, rows="0:100", note="new set-point")
    assert list(offsets) == ["a"]
    assert offsets["a"] == pytest.approx(rows["a"][-40:].mean() - ref.mean[0])
    assert ref.offset[1] == 0 and ref.offset[2] == 0
    shifted = ref.shift(rows)
    np.testing.assert_allclose(shifted["a"], rows["a"] - offsets["a"])
    assert ref.accepted[-1]["note"] == "new set-point"
    again = OperatingReference.from_dict(json.loads(json.dumps(ref.to_dict())))
    np.testing.assert_array_equal(again.offset, ref.offset)
    ramp = rows.copy()
    ramp["c"] += np.linspace(0, 30, 100)
    with pytest.raises(DataError, match=r"'c' \(still moving\)"):
        ref.accept(ramp)
    with pytest.raises(DataError, match="at least 40 rows"):
        ref.accept(rows.iloc[:10])
    ref.reset()
    assert not ref.offset.any()


def test_score_table_chunks_carry_the_operating_state() -> None:
    train = _training(800)
    model = DriftAwareMonitor().fit(train)
    ref = OperatingReference.from_training([train])
    rng = np.random.default_rng(4)
    data = pd.DataFrame(rng.normal(size=(600, 3)), columns=["a", "b", "c"])
    data.loc[200:, "a"] += 7.0
    whole = score_table(model, data, operating=ref)
    assert whole.frame["new_state"].sum() > 100
    state, frames = ScoringState(), []
    for start in range(0, 600, 170):
        part = score_table(
            model, data.iloc[start : start + 170], operating=ref, state=state
        )
        state = ScoringState.from_dict(
            json.loads(json.dumps(part.state.to_dict())), model=model
        )
        frames.append(part.frame)
    pd.testing.assert_frame_equal(
        pd.concat(frames, ignore_index=True), whole.frame, check_dtype=False
    )
    (event,) = whole.new_state_events()
    assert list(event["moved"]) == ["a"]
    # with the state accepted, the shifted rows raise far fewer alarms
    ref.accept(data.iloc[500:600])
    after = score_table(model, data.iloc[300:], operating=ref)
    assert after.result.alarm.mean() < 0.2 < whole.result.alarm[300:].mean()


def _write(frame: pd.DataFrame, path) -> None:
    frame.insert(0, "time", np.arange(len(frame)) * 0.1)
    frame.to_csv(path, index=False)


def test_cli_fit_monitor_accept_monitor(tmp_path, capsys) -> None:
    rng = np.random.default_rng(5)
    train = pd.DataFrame(rng.normal(size=(800, 3)), columns=["a", "b", "c"])
    _write(train, tmp_path / "train.csv")
    data = pd.DataFrame(rng.normal(size=(900, 3)), columns=["a", "b", "c"])
    data.loc[300:, ["a", "b"]] += [6.0, -5.0]  # the plant moved, two tags
    _write(data, tmp_path / "new.csv")
    model, out = tmp_path / "m.json", tmp_path / "out.csv"
    assert main(["fit", str(tmp_path / "train.csv"), "-o", str(model)]) == 0
    assert json.loads(model.read_text())["reading"]["operating"]
    capsys.readouterr()
    assert main(["monitor", str(model), str(tmp_path / "new.csv"), "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "new operating state? alarm rows 3" in printed
    assert "several tags: more likely the process" in printed
    scored = pd.read_csv(out)
    assert scored["new_state"].sum() > 300
    assert (scored["new_state"] <= scored["alarm"]).all()
    command = next(
        line.split("if this is normal operation: ")[1]
        for line in printed.splitlines()
        if "faultwatch accept" in line
    ).split()
    assert command[:3] == ["faultwatch", "accept", str(model)]
    rows = command[command.index("--rows") + 1]
    accepted = tmp_path / "m2.json"
    argv = ["accept", str(model), str(tmp_path / "new.csv"), "--rows", rows]
    assert main([*argv, "-o", str(accepted), "--note", "new set-point"]) == 0
    assert "'a' (+" in capsys.readouterr().out
    later = pd.DataFrame(rng.normal(size=(400, 3)), columns=["a", "b", "c"])
    later[["a", "b"]] += [6.0, -5.0]
    _write(later, tmp_path / "later.csv")
    for name, expected in ((model, "> 0.9"), (accepted, "< 0.1")):
        main(["monitor", str(name), str(tmp_path / "later.csv"), "-o", str(out)])
        share = pd.read_csv(out)["alarm"].mean()
        assert eval(f"{share} {expected}"), (name, share)
    history = json.loads(accepted.read_text())["reading"]["operating"]
    assert history["accepted"][-1]["note"] == "new set-point"


def test_cli_accept_errors_in_one_line(tmp_path, capsys) -> None:
    rng = np.random.default_rng(6)
    train = pd.DataFrame(rng.normal(size=(500, 2)), columns=["a", "b"])
    _write(train, tmp_path / "train.csv")
    model = tmp_path / "m.json"
    main(["fit", str(tmp_path / "train.csv"), "-o", str(model)])
    ramp = pd.DataFrame(rng.normal(size=(200, 2)), columns=["a", "b"])
    ramp["b"] += np.linspace(0, 50, 200)
    _write(ramp, tmp_path / "ramp.csv")
    capsys.readouterr()
    argv = ["accept", str(model), str(tmp_path / "ramp.csv"), "--rows", "100:200"]
    assert main([*argv, "-o", str(tmp_path / "x.json")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "'b' (still moving)" in err
    assert not (tmp_path / "x.json").exists()


def test_a_model_without_the_reference_scores_as_before(tmp_path) -> None:
    rng = np.random.default_rng(7)
    train = pd.DataFrame(rng.normal(size=(500, 2)), columns=["a", "b"])
    _write(train, tmp_path / "train.csv")
    model = tmp_path / "m.json"
    main(["fit", str(tmp_path / "train.csv"), "-o", str(model)])
    document = json.loads(model.read_text())
    del document["reading"]["operating"]
    from faultwatch.io.models import model_checksum

    document["checksum"] = model_checksum(document)
    old = tmp_path / "old.json"
    old.write_text(json.dumps(document))
    data = pd.DataFrame(rng.normal(size=(300, 2)), columns=["a", "b"])
    data.loc[100:, "a"] += 5
    _write(data, tmp_path / "d.csv")
    main(
        ["monitor", str(model), str(tmp_path / "d.csv"), "-o", str(tmp_path / "n.csv")]
    )
    main(["monitor", str(old), str(tmp_path / "d.csv"), "-o", str(tmp_path / "o.csv")])
    new, before = pd.read_csv(tmp_path / "n.csv"), pd.read_csv(tmp_path / "o.csv")
    assert "new_state" not in before
    pd.testing.assert_frame_equal(new.drop(columns="new_state"), before)


def test_new_states_study_counts_by_label(tmp_path) -> None:
    from faultwatch.studies.new_states import count_folder

    rng = np.random.default_rng(8)
    n = 900
    frame = pd.DataFrame(rng.normal(size=(n, 2)), columns=["a", "b"])
    frame.loc[600:, "a"] += 8.0  # a labelled anomaly that settles
    frame["anomaly"] = (np.arange(n) >= 600).astype(float)
    frame["changepoint"] = 0.0
    frame.index = pd.date_range("2020-01-01", periods=n, freq="s").astype(str)
    frame.index.name = "datetime"
    frame.to_csv(tmp_path / "0.csv", sep=";")
    counts = count_folder(tmp_path)
    assert counts["files"] == 1 and counts["rows"] == n - 400
    assert counts["true_alarms"] > 250 and counts["false_alarms"] < 20
    # windows holding the step (up to ~35 of the 300 rows) are not steady; the
    # rest are, but for the odd white-noise window beyond the training's
    assert 0.7 * 300 < counts["true_alarms_new_state"] <= 300 - 30
    assert counts["false_alarms_new_state"] <= counts["false_alarms"]
