"""A run's broken artefacts: every missing or corrupt checkpoint file is one line, never a traceback.

``train-residual --resume``, ``evaluate --run`` and ``load_run`` read a run's model
(``model-<step>.zip``) and replay buffer (``replay_buffer-<step>.pkl``). Each fault (file
missing, zero bytes, truncated, garbage, a zip that is not an SB3 model, another env's model,
a buffer of another size) is a ``ConfigError`` naming the file once: exit 2 and one line on
stderr. A resumed run whose checkpoint cannot be loaded stays interrupted, and resumes once the
file is back. The run is 200 steps of the ``smoke`` preset (as in tests/test_training.py).
"""

from __future__ import annotations

import json
import pickle
import shutil
import sqlite3
import zipfile
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import pytest

from bertctl.cli.app import main
from bertctl.errors import ConfigError
from bertctl.optimize.optimizer import OptimizeRequest, optimize
from bertctl.rl import TrainRequest, load_run, train

pytestmark = pytest.mark.sim

MODEL, BUFFER = "model-200.zip", "replay_buffer-200.pkl"


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A trot study with a finished 200-step run on the hand-tuned CPG that kept its replay buffer."""
    db = tmp_path_factory.mktemp("faults") / "study.db"
    optimize(OptimizeRequest(gait="trot", trials=1, storage=str(db), seed=1))
    request = TrainRequest(storage=str(db), cpg="hand-tuned", steps=200, checkpoint_every=100, eval_episodes=0)
    train(replace(request, preset="smoke", keep_replay_buffer=True))
    assert sorted(p.name for p in (db.parent / "study.runs" / "run-1").glob("*-200.*")) == [MODEL, BUFFER]
    return db


@pytest.fixture
def interrupted(trained: Path, tmp_path: Path) -> Path:
    """A copy of the study whose run 1 is interrupted at its checkpoint (step 200 of 300)."""
    db = tmp_path / "study.db"
    shutil.copy(trained, db)
    folder = tmp_path / "study.runs" / "run-1"
    shutil.copytree(trained.parent / "study.runs" / "run-1", folder)
    with sqlite3.connect(db) as connection:
        connection.execute(
            "UPDATE bertctl_rl_runs SET status = 'interrupted', steps_target = 300, run_dir = ?, "
            "model_path = ?, replay_buffer_path = ?",
            (str(folder), str(folder / MODEL), str(folder / BUFFER)),
        )
    return db


def _cli(capfd: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    """``bertctl ARGS`` in-process: (exit code, stderr)."""
    capfd.readouterr()
    try:
        main(list(args))
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    return code, capfd.readouterr().err


def _row(db: Path) -> tuple[str, str | None, str]:
    with sqlite3.connect(db) as connection:
        return connection.execute("SELECT status, error, segments_json FROM bertctl_rl_runs WHERE id = 1").fetchone()


# -- the faults, each a function of the file --------------------------------------------------


def _missing(path: Path) -> None:
    path.unlink()


def _empty(path: Path) -> None:
    path.write_bytes(b"")


def _truncated(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _garbage(path: Path) -> None:
    path.write_bytes(b"not a checkpoint\n" * 64)


def _foreign_zip(path: Path) -> None:
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("notes.txt", "a zip file, but not SB3's")


def _damaged_entry(path: Path) -> None:
    data = bytearray(path.read_bytes())
    for index in range(len(data) // 3, len(data) // 3 + 256):
        data[index] ^= 0xFF
    path.write_bytes(bytes(data))


def _another_envs_model(path: Path) -> None:
    import gymnasium as gym
    from sb3_contrib import TQC

    env = gym.make("Pendulum-v1")
    TQC("MlpPolicy", env, buffer_size=100, policy_kwargs={"net_arch": [8]}, device="cpu").save(path)
    env.close()


def _another_size(path: Path) -> None:
    with open(path, "rb") as handle:
        buffer = pickle.load(handle)
    buffer.pos, buffer.full = 50, False  # 50 transitions where the model took 200 steps
    with open(path, "wb") as handle:
        pickle.dump(buffer, handle)


MODEL_FAULTS: list[Callable[[Path], None]] = [_missing, _empty, _truncated, _garbage, _foreign_zip, _damaged_entry]
BUFFER_FAULTS: list[Callable[[Path], None]] = [_missing, _empty, _truncated, _garbage, _another_size]


def _assert_one_line_naming(err: str, path: Path) -> None:
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert err.count(path.name) == 1 and ".zip.zip" not in err and ".pkl.pkl" not in err, err


@pytest.mark.parametrize(
    ("name", "fault"),
    [(MODEL, f) for f in MODEL_FAULTS] + [(BUFFER, f) for f in BUFFER_FAULTS],
    ids=lambda value: value.__name__.strip("_") if callable(value) else value.split("-")[0],
)
def test_a_broken_checkpoint_file_refuses_the_resume_in_one_line(
    interrupted: Path, capfd: pytest.CaptureFixture[str], name: str, fault: Callable[[Path], None]
) -> None:
    path = interrupted.parent / "study.runs" / "run-1" / name
    fault(path)
    code, err = _cli(capfd, "train-residual", "--storage", str(interrupted), "--resume", "1")
    assert code == 2, err
    _assert_one_line_naming(err, path)
    status, error, segments = _row(interrupted)
    assert status == "interrupted" and path.name in error
    assert len(json.loads(segments)) == 1  # the first run's segment only: nothing ran


def test_a_resume_refused_for_a_missing_buffer_goes_on_once_it_is_back(
    interrupted: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    path = interrupted.parent / "study.runs" / "run-1" / BUFFER
    path.rename(path.with_suffix(".bak"))
    code, err = _cli(capfd, "train-residual", "--storage", str(interrupted), "--resume", "1")
    assert code == 2 and "is missing" in err, err
    path.with_suffix(".bak").rename(path)
    code, err = _cli(capfd, "train-residual", "--storage", str(interrupted), "--resume", "1")
    assert code == 0, err
    assert _row(interrupted)[0] == "finished"


@pytest.mark.parametrize("fault", [*MODEL_FAULTS, _another_envs_model], ids=lambda f: f.__name__.strip("_"))
def test_evaluating_a_run_with_a_broken_model_is_one_line(
    interrupted: Path, capfd: pytest.CaptureFixture[str], fault: Callable[[Path], None]
) -> None:
    path = interrupted.parent / "study.runs" / "run-1" / MODEL
    fault(path)
    code, err = _cli(capfd, "evaluate", "--storage", str(interrupted), "--run", "1", "--episodes", "1")
    assert code == 2, err
    _assert_one_line_naming(err, path)
    with sqlite3.connect(interrupted) as connection:
        assert connection.execute("SELECT count(*) FROM bertctl_episodes WHERE run_id = 1").fetchone() == (0,)


@pytest.mark.parametrize("fault", [*MODEL_FAULTS, _another_envs_model], ids=lambda f: f.__name__.strip("_"))
def test_load_run_of_a_folder_with_a_broken_model_is_a_config_error(
    trained: Path, tmp_path: Path, fault: Callable[[Path], None]
) -> None:
    folder = tmp_path / "run-1"
    shutil.copytree(trained.parent / "study.runs" / "run-1", folder)
    fault(folder / MODEL)
    with pytest.raises(ConfigError) as caught:
        load_run(folder)
    message = str(caught.value)
    assert message.count(MODEL) == 1 and ".zip.zip" not in message and "copy the run folder" in message


@pytest.mark.parametrize("cpg", ["²", "١٢", "0x1", "1.5", " 1", "-1", "9" * 5000])
def test_a_cpg_that_is_not_best_hand_tuned_or_a_trial_number_is_one_line(
    trained: Path, capfd: pytest.CaptureFixture[str], cpg: str
) -> None:
    code, err = _cli(capfd, "train-residual", "--storage", str(trained), "--cpg", cpg, "--steps", "10")
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "--cpg must be best, hand-tuned or a trial number" in err


@pytest.mark.parametrize("args", [["train-residual", "--resume"], ["evaluate", "--run"]])
def test_a_run_id_past_64_bits_is_no_run(trained: Path, capfd: pytest.CaptureFixture[str], args: list[str]) -> None:
    code, err = _cli(capfd, *args, str(2**64), "--storage", str(trained))
    assert code == 2 and len(err.strip().splitlines()) == 1 and f"no RL run {2**64}" in err, err
