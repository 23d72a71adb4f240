"""The physics engine as part of the robot model (``RobotModel.engine``, ``[engine]`` and
``[mujoco]`` in a model file): validated at load, stored in a study's provenance only where it is
not PyBullet (so every older study's provenance stays what it was), and refused when a command
on a study asks for another one."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import optuna
import pytest

from bertctl.core.model import RobotModel, load_model, model_from_dict, write_model
from bertctl.errors import ConfigError, UnknownNameError
from bertctl.optimize.optimizer import OptimizeRequest, optimize
from bertctl.study.metadata import check_model, study_model
from tests.conftest import run_cli


def test_the_default_engine_is_pybullet_and_is_not_stored() -> None:
    model = load_model()
    assert model.engine == "pybullet"
    assert "engine" not in model.as_dict()
    assert not any(name.startswith("mujoco_") for name in model.as_dict())


def test_a_mujoco_model_stores_its_engine_and_reads_back_the_same() -> None:
    model = load_model().with_engine("mujoco")
    stored = model.as_dict()
    assert stored["engine"] == "mujoco"
    assert model_from_dict(stored) == model


def test_an_unknown_engine_is_refused() -> None:
    with pytest.raises(UnknownNameError, match="unknown engine 'bullet3'; known: pybullet, mujoco"):
        load_model().with_engine("bullet3")
    with pytest.raises(ConfigError, match="engine must be one of"):
        RobotModel(engine="physx")


def test_a_model_file_names_its_engine_and_mujocos_contacts(tmp_path: Path) -> None:
    path = tmp_path / "soft.toml"
    model = RobotModel(engine="mujoco", mujoco_solref_timeconst_s=0.01, mujoco_solref_dampratio=0.5)
    write_model(model, path)
    text = path.read_text()
    assert '[engine]\nengine = "mujoco"' in text
    assert "[mujoco]\nmujoco_solref_timeconst_s = 0.01" in text
    loaded = load_model(path)
    assert (loaded.engine, loaded.mujoco_solref_timeconst_s, loaded.mujoco_solref_dampratio) == ("mujoco", 0.01, 0.5)


def test_a_model_file_with_contacts_for_no_engine_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "physx.toml"
    path.write_text("[physx]\ncontact_offset_m = 0.01\n")
    with pytest.raises(ConfigError, match=r"unknown section \[physx\]"):
        load_model(path)
    path.write_text("[mujoco]\nsolref = [0.02, 1.0]\n")
    with pytest.raises(UnknownNameError, match="unknown model parameter 'solref' in \\[mujoco\\]"):
        load_model(path)
    path.write_text("[mujoco]\nmujoco_solref_timeconst_s = 0.0005\n")
    with pytest.raises(ConfigError, match=r"mujoco_solref_timeconst_s=0\.0005 is outside"):
        load_model(path)


@pytest.mark.parametrize(("stored", "asked"), [("pybullet", "mujoco"), ("mujoco", "pybullet")])
def test_a_study_refuses_a_second_engine_both_ways(stored: str, asked: str) -> None:
    model = load_model()
    with pytest.raises(ConfigError, match=f"with engine={stored}, not {asked}"):
        check_model("study trot was optimized", (model.with_engine(stored), False), model.with_engine(asked), None)
    check_model("study trot was optimized", (model.with_engine(stored), False), model.with_engine(stored), None)


# -- the commands: on the fake robot, which ignores the engine (the study still records it) ---------
def _stored_counts(db: Path) -> tuple[int, int]:
    """(trials, invocations) the trot study holds."""
    with sqlite3.connect(db) as connection:
        trials = connection.execute("SELECT COUNT(*) FROM trials").fetchone()[0]
        invocations = connection.execute("SELECT COUNT(*) FROM bertctl_invocations").fetchone()[0]
    return trials, invocations


@pytest.fixture
def mujoco_db(tmp_path: Path) -> Path:
    """A 2-trial trot study on the fake robot, optimized with --engine mujoco."""
    db = tmp_path / "mj.db"
    optimize(OptimizeRequest(gait="trot", trials=2, storage=str(db), backend="fake", engine="mujoco"))
    return db


def test_optimize_records_the_engine_in_the_study(mujoco_db: Path) -> None:
    study = optuna.load_study(study_name="trot", storage=f"sqlite:///{mujoco_db}")
    stored = study_model(study)
    assert stored is not None and stored[0].engine == "mujoco"
    assert stored[0].name == load_model().name  # the default model, on another engine


@pytest.mark.parametrize(
    "command",
    [
        ("optimize", "trot", "--trials", "3", "--backend", "fake", "--engine", "pybullet"),
        ("train-residual", "--study", "trot", "--steps", "1000", "--engine", "pybullet"),
    ],
    ids=["optimize", "train-residual"],
)  # evaluate --engine on another engine runs sim-to-sim episodes: tests/test_sim_to_sim_eval.py
def test_a_command_on_a_study_refuses_another_engine(
    mujoco_db: Path, capfd: pytest.CaptureFixture[str], command: tuple[str, ...]
) -> None:
    before = _stored_counts(mujoco_db)
    code, _, err = run_cli(capfd, *command, "--storage", str(mujoco_db))
    assert code == 2, err
    assert err.strip().splitlines() == [
        f"error: study trot was optimized on model {load_model().name} with engine=mujoco, not pybullet"
    ]
    assert _stored_counts(mujoco_db) == before


@pytest.mark.parametrize("command", ["optimize", "simulate", "calibrate", "evaluate", "train-residual", "demo"])
def test_an_unknown_engine_is_one_line_and_exit_2(
    tmp_path: Path, capfd: pytest.CaptureFixture[str], command: str
) -> None:
    db = tmp_path / "none.db"
    args = {
        "optimize": ("optimize", "trot", "--backend", "fake", "--storage", str(db)),
        "simulate": ("simulate", "trot"),
        "calibrate": ("calibrate", "studies/calibration/paper.toml", "--storage", str(db)),
        "evaluate": ("evaluate", "--storage", str(db)),
        "train-residual": ("train-residual", "--storage", str(db)),
        "demo": ("demo", "--storage", str(db)),
    }[command]
    code, _, err = run_cli(capfd, *args, "--engine", "bullet")
    assert code == 2
    assert err.strip().splitlines() == ["error: unknown engine 'bullet'; known: pybullet, mujoco"]
    assert not db.exists()
