"""``bertctl models --compare A,B``: the parameters two models (one fit per engine, say) set
apart, which agree within 20%, and which only one engine reads."""

from __future__ import annotations

import json

import pytest

from bertctl.core.model import load_model
from bertctl.core.model_comparison import compare_models
from tests.conftest import run_cli


def test_the_verdicts_follow_the_relative_difference() -> None:
    base = load_model("nominal")
    other = base.with_parameters({"leg_mass_kg": base.leg_mass_kg * 1.1, "servo_kp_nm_per_rad": 300.0}, name="other")
    rows = {r.name: r for r in compare_models(base, other)}
    assert set(rows) == {"leg_mass_kg", "servo_kp_nm_per_rad"}  # the rest are the same, left out
    assert rows["leg_mass_kg"].verdict == "agree"
    assert rows["leg_mass_kg"].relative_difference == pytest.approx(0.1 / 1.1)
    assert rows["servo_kp_nm_per_rad"].verdict == "differ"
    assert len(compare_models(base, other, changed_only=False)) > 2


def test_a_parameter_only_one_engine_reads_is_not_compared_across_engines() -> None:
    base = load_model("calibrated")
    on_mujoco = base.with_engine("mujoco").with_parameters({"mujoco_solref_timeconst_s": 0.01}, name="mj")
    rows = {r.name: r.verdict for r in compare_models(base, on_mujoco)}
    assert rows["mujoco_solref_timeconst_s"] == "only mujoco reads"
    assert rows["contact_stiffness_n_per_m"] == "only pybullet reads"  # same value, yet not comparable
    assert "leg_mass_kg" not in rows
    same_engine = {
        r.name: r.verdict for r in compare_models(base, base.with_parameters({"mujoco_solref_timeconst_s": 0.01}))
    }
    assert same_engine == {"mujoco_solref_timeconst_s": "differ"}


def test_models_compare_prints_json_and_refuses_bad_input(capfd: pytest.CaptureFixture[str]) -> None:
    code, out, err = run_cli(capfd, "models", "--compare", "calibrated,calibrated-tables", "--json")
    assert code == 0, err
    rows = {r["parameter"]: r for r in json.loads(out)}
    assert rows["leg_mass_kg"]["calibrated"] == load_model("calibrated").leg_mass_kg
    assert rows["leg_mass_kg"]["calibrated-tables"] == load_model("calibrated-tables").leg_mass_kg
    for bad in ("calibrated", "calibrated,nosuch", "a,b,c"):
        code, _, err = run_cli(capfd, "models", "--compare", bad)
        assert code == 2 and err.strip().count("\n") == 0 and "Traceback" not in err, (bad, err)
