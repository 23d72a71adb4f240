"""``studies`` and ``trials`` rank a minimising study (a calibration's error) by its lowest value."""

from __future__ import annotations

from pathlib import Path

import optuna

from bertctl.study.inspect import list_studies, list_trials


def _study(db: Path, direction: str, values: list[float]) -> str:
    name = f"s-{direction}"
    study = optuna.create_study(study_name=name, storage=f"sqlite:///{db}", direction=direction)
    study.set_user_attr("bertctl_calibration", "paper")
    for value in values:
        study.add_trial(optuna.trial.create_trial(params={}, distributions={}, value=value))
    return name


def test_a_minimising_study_lists_its_lowest_value_as_the_best(tmp_path: Path) -> None:
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    db = tmp_path / "s.db"
    low, high = _study(db, "minimize", [3.0, 1.0, 2.0]), _study(db, "maximize", [3.0, 1.0, 2.0])
    rows = {row["study"]: row for row in list_studies(str(db))}
    assert rows[low]["best_value"] == 1.0 and rows[high]["best_value"] == 3.0
    assert rows[low]["gait"] == "calibration (paper)"
    assert [t["value"] for t in list_trials(str(db), low, 2)] == [1.0, 2.0]
    assert [t["value"] for t in list_trials(str(db), high, 2)] == [3.0, 2.0]
    notes = {t["value"]: t["note"] for t in list_trials(str(db), low, None)}
    assert notes[1.0] == "best trial" and notes[3.0] is None
