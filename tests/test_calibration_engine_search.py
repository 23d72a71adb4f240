"""One target file for both engines: ``[search]`` holds what both engines read, parameters only
one engine reads are searched only on it, and ``[search.ENGINE]`` adds one engine's own; a
study started before a file gained another engine's table still resumes.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from bertctl.core.calibration_targets import load_targets
from bertctl.core.model_fields import ENGINE_PARAMETERS
from bertctl.core.paths import project_root
from bertctl.errors import ConfigError, UnknownNameError
from tests.conftest import run_cli
from tests.test_calibrate import TINY, _command, _study, _write  # noqa: F401 (_command: the CLI fixture)

PAPER = project_root() / "studies" / "calibration" / "paper.toml"
MUJOCO_TABLE = """
[search.mujoco]
mujoco_solref_timeconst_s = { low = 0.004, high = 0.02, log = true }
"""


def _with_search(extra: str, also: str = "") -> str:
    """TINY with ``also`` appended to its [search] table and ``extra`` (a table) after it."""
    head, tail = TINY.split("\n[[target]]", 1)
    return f"{head}{also}{extra}\n[[target]]{tail}"


def test_the_default_target_file_searches_each_engines_own_contact_parameters() -> None:
    pybullet = [p.name for p in load_targets(PAPER).searched]
    mujoco = [p.name for p in load_targets(PAPER, "mujoco").searched]
    assert {"contact_stiffness_n_per_m", "contact_damping_ns_per_m"} <= set(pybullet)
    assert not set(ENGINE_PARAMETERS["mujoco"]) & set(pybullet)
    assert {"mujoco_solref_timeconst_s", "mujoco_solref_dampratio"} <= set(mujoco)
    assert not set(ENGINE_PARAMETERS["pybullet"]) & set(mujoco)
    # what both engines read is searched on both, in the file's order
    assert [n for n in pybullet if n not in ENGINE_PARAMETERS["pybullet"]] == [
        n for n in mujoco if n not in ENGINE_PARAMETERS["mujoco"]
    ]
    assert load_targets(PAPER, "mujoco").engine == "mujoco"
    assert "engine" not in load_targets(PAPER).as_dict()  # PyBullet studies' provenance unchanged
    assert load_targets(PAPER, "mujoco").as_dict()["engine"] == "mujoco"


def test_an_engine_table_names_only_that_engines_parameters(tmp_path: Path) -> None:
    wrong = _write(tmp_path, _with_search("\n[search.mujoco]\nleg_mass_kg = { low = 0.05, high = 0.1 }\n"))
    with pytest.raises(ConfigError, match=r"\[search.mujoco\] leg_mass_kg is not a parameter only mujoco reads"):
        load_targets(wrong, "mujoco")
    with pytest.raises(ConfigError, match="only mujoco reads"):  # checked whichever engine fits
        load_targets(wrong)
    other = _write(
        tmp_path, _with_search("\n[search.mujoco]\ncontact_stiffness_n_per_m = { low = 1e3, high = 1e4 }\n"), "b.toml"
    )
    with pytest.raises(ConfigError, match="contact_stiffness_n_per_m is not a parameter only mujoco reads"):
        load_targets(other, "mujoco")
    unknown = _write(tmp_path, _with_search("\n[search.drake]\nfoo = { low = 1.0, high = 2.0 }\n"), "c.toml")
    with pytest.raises(UnknownNameError, match=r"unknown model parameter 'drake'.*\[search.ENGINE\] for pybullet"):
        load_targets(unknown)


def test_one_parameter_set_twice_on_an_engine_is_refused(tmp_path: Path) -> None:
    twice = _with_search(MUJOCO_TABLE, also="mujoco_solref_timeconst_s = { low = 0.003, high = 0.01 }\n")
    path = _write(tmp_path, twice)
    with pytest.raises(ConfigError, match="both set mujoco_solref_timeconst_s"):
        load_targets(path, "mujoco")


def test_an_engine_left_nothing_to_search_is_refused(tmp_path: Path) -> None:
    searched = TINY.split("[search]\n", 1)[1].split("command_hz", 1)[0]
    only_contacts = TINY.replace(searched, "contact_stiffness_n_per_m = { low = 2e3, high = 2e4, log = true }\n")
    path = _write(tmp_path, only_contacts)
    assert [p.name for p in load_targets(path).searched] == ["contact_stiffness_n_per_m"]
    with pytest.raises(ConfigError, match="names no parameter to search on mujoco"):
        load_targets(path, "mujoco")


def test_calibrate_rejects_a_bad_engine_table_in_one_line(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    path = _write(tmp_path, _with_search("\n[search.mujoco]\nleg_mass_kg = { low = 0.05, high = 0.1 }\n"))
    db = tmp_path / "cal.db"
    code, _, err = run_cli(capfd, "calibrate", str(path), "--engine", "mujoco", "--storage", str(db), "--trials", "1")
    assert code == 2
    assert err.strip().count("\n") == 0 and "only mujoco reads" in err and "Traceback" not in err
    assert not db.exists()


@pytest.mark.sim
def test_a_study_resumes_after_its_file_gains_another_engines_table(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    path = _write(tmp_path, TINY)
    db = tmp_path / "cal.db"
    code, _, err = run_cli(capfd, "calibrate", str(path), "--storage", str(db), "--trials", "1")
    assert code == 0, err
    path.write_text(_with_search(MUJOCO_TABLE))  # what PyBullet reads is unchanged
    code, _, err = run_cli(capfd, "calibrate", str(path), "--storage", str(db), "--trials", "2", "--resume")
    assert code == 0, err
    assert len(_study(db).get_trials()) == 2
    path.write_text(TINY.replace("high = 0.03", "high = 0.02"))  # a range PyBullet searches changed
    code, _, err = run_cli(capfd, "calibrate", str(path), "--storage", str(db), "--trials", "3", "--resume")
    assert code == 2 and "is not the target file study" in err
    assert len(_study(db).get_trials()) == 2


@pytest.mark.sim
def test_a_mujoco_fit_scores_its_models_on_mujoco(tmp_path: Path) -> None:
    """The fit's trial runs the model on the engine it names (once, every trial ran on PyBullet)."""
    from bertctl.calibrate.fit_trial import simulate_features, simulate_model
    from bertctl.core.model import load_model
    from bertctl.robot.mujoco_sim import MujocoSim

    targets = load_targets(_write(tmp_path, TINY), "mujoco")
    model = load_model("calibrated").with_engine("mujoco")
    scored = simulate_model(targets, model, study_seed=0)
    backend = MujocoSim(model=model)
    try:
        direct = simulate_features(targets, backend, 0)
    finally:
        backend.close()
    assert not isinstance(scored, str)
    assert scored.values == direct.values
    on_pybullet = simulate_model(targets, model.with_engine("pybullet"), study_seed=0)
    assert not isinstance(on_pybullet, str) and on_pybullet.values != direct.values


def test_pybullet_refuses_a_model_made_for_another_engine(tmp_path: Path) -> None:
    from bertctl.core.model import load_model, write_model
    from bertctl.robot.pybullet_sim import PyBulletSim

    on_mujoco = load_model("calibrated").with_engine("mujoco")
    with pytest.raises(ConfigError, match="runs on mujoco, not pybullet"):
        PyBulletSim(model=on_mujoco)
    write_model(on_mujoco, tmp_path / "mine.toml")
    with pytest.raises(ConfigError, match="model mine runs on mujoco"):
        PyBulletSim(model=str(tmp_path / "mine.toml"))
