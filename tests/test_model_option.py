"""``--model``: every command that runs trials runs on the robot model it names and records it;
the commands that continue a study run on the study's model and refuse another.

The tooling runs on the fake robot (it ignores the model, the study still records it); only the
tests that need the physics to differ simulate.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import optuna
import pytest

from bertctl.core.config import load_gait
from bertctl.core.model import RobotModel, load_model, model_names, write_model
from bertctl.optimize.optimizer import OptimizeRequest, optimize
from bertctl.study.metadata import record_invocation, study_config, study_invocations, study_model
from tests.conftest import run_cli

DAMPING = {"spring_damping_nms_per_rad": 0.03}


@pytest.fixture
def soft(tmp_path: Path) -> Path:
    """A model file ``soft.toml``: the nominal model with damped springs."""
    model = load_model("nominal").with_parameters(DAMPING, description="damped springs")
    (tmp_path / "models").mkdir()
    return write_model(model, tmp_path / "models" / "soft.toml")


@pytest.fixture
def soft_db(tmp_path: Path, soft: Path) -> Path:
    """A 3-trial trot study on the fake robot, optimized on the soft model."""
    db = tmp_path / "soft.db"
    optimize(OptimizeRequest(gait="trot", trials=3, storage=str(db), backend="fake", model=load_model(soft)))
    return db


def _study(db: Path, name: str = "trot") -> optuna.Study:
    return optuna.load_study(study_name=name, storage=f"sqlite:///{db}")


def _stored(db: Path, study: str = "trot") -> tuple[int, int, int, int]:
    """(trials, invocations, episodes, RL runs) the storage holds for the study."""
    with sqlite3.connect(db) as connection:
        tables = {row[0] for row in connection.execute("SELECT name FROM sqlite_master WHERE type='table'")}

        def count(table: str) -> int:
            if table not in tables:
                return 0
            return connection.execute(f"SELECT COUNT(*) FROM {table} WHERE study_name = ?", (study,)).fetchone()[0]

        runs = count("bertctl_rl_runs")
        return len(_study(db, study).trials), count("bertctl_invocations"), count("bertctl_episodes"), runs


def _one_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    return lines[0]


# -- which model runs, and what is recorded --------------------------------------------------
@pytest.mark.sim
def test_simulate_runs_on_the_model_file_it_names(soft: Path, capfd: pytest.CaptureFixture[str]) -> None:
    args = ("simulate", "trot", "--seconds", "1", "--deterministic", "--json")
    code, out, err = run_cli(capfd, *args, "--model", "nominal")
    assert code == 0, err
    nominal = json.loads(out)
    code, out, err = run_cli(capfd, *args, "--model", str(soft))
    assert code == 0, err
    damped = json.loads(out)
    assert (nominal["model"], damped["model"]) == ("nominal", "soft")
    assert damped["objective"] != nominal["objective"]
    assert damped["max_joint_velocity_radps"] != nominal["max_joint_velocity_radps"]


def test_optimize_records_the_model_in_the_study(tmp_path: Path, soft: Path, capfd: pytest.CaptureFixture[str]) -> None:
    db = tmp_path / "s.db"
    args = ("optimize", "trot", "--trials", "2", "--backend", "fake", "--storage", str(db), "--model", str(soft))
    code, _, err = run_cli(capfd, *args)
    assert code == 0, err
    study = _study(db)
    model, rigid = study_model(study)
    assert model == load_model(soft) and model.name == "soft" and not rigid
    robot = study_config(study)["robot"]
    assert robot["model"] == load_model(soft).as_dict()
    assert robot["actuator"]["spring_damping_nms_per_rad"] == DAMPING["spring_damping_nms_per_rad"]
    assert study_invocations(study)[-1]["model"] == "soft"


def test_evaluate_runs_on_the_study_s_model(
    soft_db: Path, soft: Path, capfd: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import bertctl.optimize.evaluation as evaluation

    built = []
    real = evaluation.make_backend

    def spy(*args: object, **kwargs: object) -> object:
        built.append(args[3])
        return real(*args, **kwargs)

    monkeypatch.setattr(evaluation, "make_backend", spy)
    code, _, err = run_cli(capfd, "evaluate", "--storage", str(soft_db), "--top", "1", "--episodes", "1")
    assert code == 0, err
    assert built == [load_model(soft)] and built[0].name == "soft"
    with sqlite3.connect(soft_db) as connection:
        configs = [json.loads(row[0]) for row in connection.execute("SELECT config_json FROM bertctl_episodes")]
    assert configs and all(c["robot"]["model"] == load_model(soft).as_dict() for c in configs)
    code, _, err = run_cli(
        capfd, "evaluate", "--storage", str(soft_db), "--top", "1", "--episodes", "1", "--model", str(soft)
    )
    assert code == 0, err  # naming the study's own model is fine


@pytest.mark.sim
def test_a_replay_runs_on_the_study_s_model_unless_told_otherwise(
    soft_db: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    args = ("simulate", "--storage", str(soft_db), "--trial", "1", "--seconds", "0.5", "--json")
    code, out, err = run_cli(capfd, *args)
    assert code == 0, err
    data = json.loads(out)
    assert data["model"] == "soft" and data["replay"]["robot_changes"] == []
    code, out, err = run_cli(capfd, *args, "--model", "nominal")
    assert code == 0, err
    changes = json.loads(out)["replay"]["robot_changes"]
    assert "model.name" in changes and "model.spring_damping_nms_per_rad" in changes
    assert "actuator.spring_damping_nms_per_rad" in changes and "robot description differs" in err


def test_a_stiffness_sweep_study_keeps_its_stiffness(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    db = tmp_path / "sweep.db"
    base = ("optimize", "trot", "--backend", "fake", "--storage", str(db))
    code, _, err = run_cli(capfd, *base, "--trials", "2", "--stiffness", "5.5", "--study", "trot-k5.5")
    assert code == 0, err
    code, _, err = run_cli(capfd, *base, "--trials", "3", "--study", "trot-k5.5")  # resumed: its own stiffness
    assert code == 0, err
    robot = study_config(_study(db, "trot-k5.5"))["robot"]
    assert robot["model"]["stiffness_nm_per_rad"] == robot["actuator"]["stiffness_nm_per_rad"] == 5.5
    assert not robot["actuator"]["rigid"]
    code, _, err = run_cli(capfd, *base, "--trials", "2", "--stiffness", "rigid", "--study", "trot-rigid")
    assert code == 0, err
    assert study_config(_study(db, "trot-rigid"))["robot"]["actuator"]["rigid"] is True
    before = _stored(db, "trot-rigid")
    code, _, err = run_cli(capfd, *base, "--trials", "4", "--stiffness", "5.5", "--study", "trot-rigid")
    assert code == 2 and "study trot-rigid was optimized with rigid joints, not springs" in _one_line(err)
    assert _stored(db, "trot-rigid") == before


# -- a study keeps its model ------------------------------------------------------------------
@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("evaluate", "--top", "1", "--model", "nominal"), "study trot was optimized on model soft, not nominal"),
        (
            ("optimize", "trot", "--trials", "5", "--backend", "fake", "--model", "nominal"),
            "on model soft, not nominal",
        ),
        (
            ("optimize", "trot", "--trials", "5", "--backend", "fake", "--stiffness", "5"),
            "on model soft with stiffness_nm_per_rad=2.75, not 5",
        ),
        (("train-residual", "--cpg", "hand-tuned", "--model", "nominal"), "on model soft, not nominal"),
        (("train-scratch", "trot", "--model", "nominal"), "on model soft, not nominal"),
    ],
    ids=["evaluate", "optimize", "optimize-stiffness", "train-residual", "train-scratch"],
)
def test_a_model_other_than_the_study_s_is_refused_and_nothing_stored(
    soft_db: Path, capfd: pytest.CaptureFixture[str], args: tuple[str, ...], message: str
) -> None:
    before = _stored(soft_db)
    code, _, err = run_cli(capfd, *args, "--storage", str(soft_db))
    assert code == 2 and message in _one_line(err)
    assert _stored(soft_db) == before


def test_a_study_stored_before_models_runs_on_nominal(
    tmp_path: Path, soft: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    db = tmp_path / "old.db"
    optimize(OptimizeRequest(gait="trot", trials=3, storage=str(db), backend="fake"))
    study = _study(db)
    config = study_config(study)
    del config["robot"]["model"]  # as bertctl stored it before it knew models
    record_invocation(study, "older bertctl", config, {})
    assert study_model(study)[0].name == "nominal"
    code, _, err = run_cli(
        capfd, "evaluate", "--storage", str(db), "--top", "1", "--episodes", "1", "--model", str(soft)
    )
    assert code == 2 and "study trot was optimized on model nominal, not soft" in _one_line(err)
    code, _, err = run_cli(
        capfd, "evaluate", "--storage", str(db), "--top", "1", "--episodes", "1", "--model", "nominal"
    )
    assert code == 0, err


@pytest.mark.parametrize("command", ["simulate", "evaluate"])
def test_run_replays_take_no_model(soft_db: Path, capfd: pytest.CaptureFixture[str], command: str) -> None:
    code, _, err = run_cli(capfd, command, "--run", "1", "--model", "nominal", "--storage", str(soft_db))
    assert code == 2 and "--model does not apply to --run" in _one_line(err)


# -- bad models ---------------------------------------------------------------------------------
def _bad_model(tmp_path: Path, kind: str) -> tuple[str, str]:
    """(--model's value, a piece of its one-line error)."""
    if kind == "unknown":
        return "nope", "unknown model 'nope'; known: " + ", ".join(model_names())  # the models/ files
    path = tmp_path / f"{kind}.toml"
    if kind == "broken":
        path.write_text("[actuator\nstiffness_nm_per_rad = 2.0\n")
        return str(path), "cannot read model file"
    path.write_text("[actuator]\nstiffness_nm_per_rad = -1.0\n")
    return str(path), "stiffness_nm_per_rad=-1 is outside"


@pytest.mark.parametrize("kind", ["unknown", "broken", "out-of-range"])
@pytest.mark.parametrize(
    "command",
    [
        ("simulate", "trot"),
        ("optimize", "trot", "--backend", "fake", "--trials", "2"),
        ("evaluate",),
        ("train-residual",),
        ("demo", "--trials", "2"),
        ("driver-stub",),
    ],
    ids=lambda c: c[0],
)
def test_a_bad_model_is_one_line_and_exit_2(
    tmp_path: Path, capfd: pytest.CaptureFixture[str], kind: str, command: tuple[str, ...]
) -> None:
    value, message = _bad_model(tmp_path, kind)
    db = tmp_path / "none.db"
    storage = () if command[0] in ("simulate", "driver-stub") else ("--storage", str(db))
    code, _, err = run_cli(capfd, *command, *storage, "--model", value)
    assert code == 2 and message in _one_line(err)
    assert not db.exists()  # nothing stored


def test_a_stiffness_out_of_range_is_refused_before_a_study_exists(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    db = tmp_path / "s.db"
    args = ("optimize", "trot", "--backend", "fake", "--storage", str(db), "--stiffness", "0")
    code, _, err = run_cli(capfd, *args)
    assert code == 2 and "stiffness_nm_per_rad=0 is outside" in _one_line(err)
    assert not db.exists()


# -- the listing, the backends, the RL run, the report's trajectory -----------------------------
def test_models_lists_the_models(capfd: pytest.CaptureFixture[str]) -> None:
    code, out, err = run_cli(capfd, "models")
    assert code == 0, err
    assert "nominal" in out and "models/nominal.toml" in out
    code, out, _ = run_cli(capfd, "models", "--json")
    rows = {row["model"]: row for row in json.loads(out)}
    assert rows["nominal"]["parameters"] == load_model("nominal").parameters()
    assert Path(rows["nominal"]["path"]).name == "nominal.toml"
    code, out, _ = run_cli(capfd, "models", "--columns", "model,stiffness_nm_per_rad")
    assert code == 0 and "2.75" in out


@pytest.mark.sim
def test_a_backend_runs_on_the_model_it_is_handed() -> None:
    from bertctl.robot.factory import make_backend

    model = load_model("nominal").with_parameters(DAMPING, description="damped")
    backend = make_backend("sim", model=model, rigid=True)
    try:
        assert backend.model is model
        assert backend.actuator.spring_damping_nms_per_rad == 0.03 and backend.actuator.rigid
    finally:
        backend.close()


def test_the_model_is_read_once_workers_never_read_its_file(tmp_path: Path, soft: Path) -> None:
    """Parse once: the model file may go once --model is parsed; two workers still optimize
    on it, and the study records it."""
    model = load_model(soft)
    soft.unlink()
    db = tmp_path / "gone.db"
    optimize(OptimizeRequest(gait="trot", trials=4, storage=str(db), backend="fake", n_jobs=2, model=model))
    stored = study_model(_study(db))
    assert stored is not None and stored[0] == model and stored[0].name == "soft"


@pytest.mark.parametrize("n_jobs", ["1", "2"])
def test_model_file_is_read_once_where_the_option_is_parsed(
    tmp_path: Path, soft: Path, capfd: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, n_jobs: str
) -> None:
    import bertctl.core.model as core_model

    reads: list[str] = []
    real = core_model.parse_model
    monkeypatch.setattr(
        core_model, "parse_model", lambda data, name, source="": reads.append(name) or real(data, name, source)
    )
    db = tmp_path / "once.db"
    args = ("optimize", "trot", "--backend", "fake", "--trials", "3", "--n-jobs", n_jobs, "--storage", str(db))
    code, _, err = run_cli(capfd, *args, "--model", str(soft), "--stiffness", "3")
    assert code == 0, err
    assert reads == ["soft"]  # spawned workers would not show here: they are handed the object
    stored = study_model(_study(db))
    assert stored is not None and stored[0].name == "soft" and stored[0].stiffness_nm_per_rad == 3.0


def test_a_seed_group_hands_its_workers_the_model_not_its_name(tmp_path: Path, soft: Path) -> None:
    from bertctl.rl.seed_runner import request_from_record, request_record
    from bertctl.rl.train_request import TrainRequest

    model = load_model(soft)
    record = json.loads(json.dumps(request_record(TrainRequest(model=model))))
    soft.unlink()  # the worker's request never reads the file
    assert record["model"] == model.as_dict()
    again = request_from_record(record)
    assert again.model == model and again.model.name == "soft"
    older = request_from_record({**record, "model": "nominal"})  # a group an older bertctl stored
    assert older.model == load_model("nominal")


def test_an_rl_run_records_its_model_and_its_env_runs_on_it() -> None:
    from bertctl.rl.env import ResidualCpgEnv
    from bertctl.rl.env_spec import env_kwargs
    from bertctl.rl.presets import get_preset
    from bertctl.rl.run_config import run_config
    from bertctl.rl.train_request import TrainRequest

    model = load_model("nominal").with_parameters(DAMPING, name="soft")
    params = load_gait("trot").hand_tuned
    config = run_config(
        TrainRequest(), get_preset("smoke"), "trot", "trot", ("hand-tuned", params, None), (model, False)
    )
    assert config["robot"]["model"] == model.as_dict()
    kwargs = env_kwargs(json.loads(json.dumps(config["env"]["kwargs"])))
    assert kwargs["model"] == model and kwargs["model"].name == "soft"
    assert ResidualCpgEnv(**kwargs).model == model
    older = {k: v for k, v in config["env"]["kwargs"].items() if k not in ("model", "rigid")}
    assert ResidualCpgEnv(**env_kwargs(older)).model == load_model("nominal")  # a run stored before models


def test_the_report_records_a_trajectory_on_the_model_it_is_given(monkeypatch: pytest.MonkeyPatch) -> None:
    import bertctl.robot.factory as factory
    from bertctl.report.trajectories import record_trajectory
    from bertctl.robot.fake_backend import FakeBackend

    asked: list[tuple[RobotModel, bool]] = []

    def fake_sim(model: RobotModel, *, rigid: bool = False, settings: object = None) -> FakeBackend:
        asked.append((model, rigid))
        return FakeBackend()

    monkeypatch.setattr(factory, "sim_backend", fake_sim)
    model = load_model("nominal").with_parameters(DAMPING, name="soft")
    trot = load_gait("trot")
    assert record_trajectory(trot, trot.hand_tuned, 0, model, rigid=True)
    assert asked == [(model, True)]
