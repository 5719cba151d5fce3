"""Held-out families: distinct generator settings, own plants, scoring, the table."""

from __future__ import annotations

import json
from dataclasses import fields

import numpy as np
import pytest

from faultwatch import plants as P
from faultwatch.studies.families import (
    DEVELOPMENT,
    FAMILIES,
    family_plant,
    family_scenarios,
    family_training,
    run_families,
    summarise,
)


def test_families_share_no_generator_settings():
    assert FAMILIES[0].name == DEVELOPMENT
    for attr in (
        "profile",
        "seed",
        "noise",
        "speed_levels",
        "volt_levels",
        "level_levels",
        "pump_levels",
        "fault_scale",
    ):
        values = [getattr(f, attr) for f in FAMILIES]
        assert len(set(values)) == len(values), attr
    assert all(0.8 <= s <= 1.2 for f in FAMILIES for s in f.noise)


@pytest.mark.parametrize("family", FAMILIES, ids=lambda f: f.name)
def test_each_family_has_its_own_perturbed_plant(family):
    for plant, base in (("motor", P.DCMotorParams()), ("tank", P.TankParams())):
        instance = family_plant(family, plant).params
        changed = 0
        for item in fields(base):
            a, b = getattr(base, item.name), getattr(instance, item.name)
            a, b = np.atleast_1d(a), np.atleast_1d(b)
            ratio = np.abs(b / np.where(a == 0, 1, a) - 1)
            assert ratio.max() <= 0.2 + 1e-12, item.name
            if ratio.max() > 1e-12:
                assert ratio.max() >= 0.05 - 1e-12, item.name
                changed += 1
        assert changed >= 3


def test_scenarios_cover_the_classes_and_are_unique():
    names = []
    for family in FAMILIES:
        for plant in ("motor", "tank"):
            scenarios = family_scenarios(family, plant)
            names += [s.name for s in scenarios]
            kinds = {s.name.split(f"{plant}-")[1] for s in scenarios}
            assert any(k.startswith("closed-warm-") for k in kinds)
            assert "closed-coldstart" in kinds and "open-free" in kinds
            assert sum(1 for s in scenarios if s.faults) >= 15
    assert len(names) == len(set(names))


def test_training_runs_are_fault_free_and_cover_the_levels():
    family = FAMILIES[1]
    training = family_training(family, "motor", scale=0.1)
    assert all(
        not r.labels["faults"] for r in training["envelope"] + training["nominal"]
    )
    assert len(training["envelope"]) == len(family.noise) + 2
    assert training["envelope"][-1].labels["initial"] == "rest"
    assert {r.labels["mode"] for r in training["envelope"]} == {
        "closed_loop",
        "open_loop",
    }


def test_summarise_reports_development_held_out_and_the_gap():
    rows = []
    for family, fa in ((DEVELOPMENT, 1), ("a", 3), ("b", 5)):
        rows.append(
            {
                "run": f"{family}-x",
                "family": family,
                "plant": "motor",
                "loop": "open",
                "detector": "d",
                "training": "envelope",
                "n_transient": 100,
                "fa_transient": fa,
                "n_elsewhere": 1000,
                "fa_elsewhere": 0,
                "n_observable": 10,
                "detected_observable": 10,
                "observable_faults": 1,
                "faults_without_alarm": 0,
                "fragments": [1],
                "delays": [0.1],
                "isas": 1.0,
            }
        )
    table = summarise(rows)
    motor = table[table.plant == "motor"].set_index("family")
    assert motor.loc[DEVELOPMENT, "far_transient"] == pytest.approx(0.01)
    assert motor.loc["held-out", "far_transient"] == pytest.approx(0.04)
    assert motor.loc["gap", "far_transient"] == pytest.approx(0.03)


def test_run_families_writes_the_table(tmp_path):
    messages = []
    result = run_families(
        tmp_path,
        detectors=("kalman",),
        trainings=("envelope",),
        families=FAMILIES[:2],
        plants=("motor",),
        quick=True,
        progress=messages.append,
    )
    table = result["table"]
    assert {DEVELOPMENT, FAMILIES[1].name, "held-out", "gap"} <= set(table.family)
    assert (tmp_path / "families.csv").exists() and (tmp_path / "families.png").exists()
    data = json.loads((tmp_path / "families.json").read_text())
    assert data["development"] == DEVELOPMENT and data["table"]
    assert any("fitting kalman" in m for m in messages)
