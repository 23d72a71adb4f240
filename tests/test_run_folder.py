"""A run folder stands alone: ``load_run`` rebuilds a run's policy and env from it, the example
of docs/rl.md reproduces a stored evaluation episode exactly; bertctl's TensorBoard scalars; a
finished run's replay buffer goes, unless it was asked to stay.

The run is a few hundred steps of the ``smoke`` preset (as in tests/test_training.py): it tests
the plumbing, not what RL learns.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import warnings
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import pytest
import sqlalchemy as sa
from sqlalchemy.orm import Session

from bertctl.core.config import load_gait
from bertctl.errors import ConfigError
from bertctl.optimize.evaluation import EvaluateRequest, evaluate
from bertctl.optimize.optimizer import OptimizeRequest, optimize
from bertctl.rl import load_run
from bertctl.rl.env import register_envs
from bertctl.rl.env_spec import env_kwargs, env_spec
from bertctl.rl.run_table import RlRun
from bertctl.study.episodes import EVAL_SEED_BASE
from bertctl.study.schema import Episode
from tests.conftest import bertctl_command

DOCS = Path(__file__).parents[1] / "docs" / "rl.md"
SMOKE = ["--preset", "smoke", "--torch-threads", "1"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A study with a finished 300-step residual run (2 evaluation episodes) on its optimized CPG."""
    db = tmp_path_factory.mktemp("folder") / "study.db"
    optimize(OptimizeRequest(gait="trot", trials=4, storage=str(db), seed=1))
    evaluate(EvaluateRequest(storage=str(db), top=1, episodes=1))
    args = ["train-residual", "--storage", str(db), "--steps", "300", "--checkpoint-every", "100"]
    proc = subprocess.run(
        bertctl_command(*args, "--eval-episodes", "2", *SMOKE), capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    return db


def _rows(db: Path, table: type, *where: object) -> list:
    engine = sa.create_engine(f"sqlite:///{db}")
    with Session(engine) as session:
        rows = list(session.scalars(sa.select(table).where(*where).order_by(table.id)))
        session.expunge_all()
    engine.dispose()
    return rows


def _docs_example() -> str:
    """The python block of docs/rl.md's section on load_run."""
    section = DOCS.read_text().split("## A run folder stands alone", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.DOTALL).group(1)


@pytest.mark.sim
def test_the_docs_example_reproduces_a_stored_evaluation_return_exactly(
    trained: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (run,) = _rows(trained, RlRun)
    folder = tmp_path / "elsewhere" / "run-1"
    shutil.copytree(run.run_dir, folder)  # the folder alone, away from its database
    code = _docs_example()
    assert len(code.strip().splitlines()) <= 11 and '"studies/bertctl.runs/run-1"' in code
    namespace: dict = {}
    exec(compile(code.replace("studies/bertctl.runs/run-1", str(folder)), str(DOCS), "exec"), namespace)
    first = _rows(trained, Episode, Episode.candidate == run.name, Episode.episode_index == 0)[0]
    assert first.seed == EVAL_SEED_BASE
    assert namespace["episode_return"] == first.metrics["episode_return"]  # exactly, not approximately
    assert capsys.readouterr().out == f"bertctl/ResidualTrot-v0: return {first.metrics['episode_return']:.3f}\n"
    assert namespace["run"].version_changes == {}


@pytest.mark.sim
def test_config_json_holds_what_rebuilds_the_env_and_the_buffer_is_gone(trained: Path) -> None:
    (run,) = _rows(trained, RlRun)
    folder = Path(run.run_dir)
    config = json.loads((folder / "config.json").read_text())
    assert config["cpg_params"] == json.loads(run.cpg_params_json) == config["env"]["kwargs"]["params"]
    assert config["env"]["id"] == "bertctl/ResidualTrot-v0"
    assert config["env"]["kwargs"]["control_hz"] == 60.0 and config["env"]["kwargs"]["push"] is None
    assert (config["preset"]["name"], config["seed"], config["model"]) == ("smoke", 0, "model-300.zip")
    assert config["versions"]["sb3-contrib"] and config["versions"]["python"]
    assert (config["run_id"], config["checkpoint_step"], config["cpg_candidate"]) == (1, 300, run.cpg_candidate)
    # finished, its evaluation stored: the 300-step buffer is deleted and the row says so
    assert run.status == "finished" and run.replay_buffer_path is None and config["replay_buffer"] is None
    assert sorted(p.name for p in folder.iterdir()) == ["config.json", "model-300.zip", "tb"]
    # the row keeps the configuration the folder has (less the checkpoint's files)
    pointers = ("run_id", "checkpoint_step", "model", "replay_buffer")
    assert run.config == {k: v for k, v in config.items() if k not in pointers}


@pytest.mark.sim
def test_a_finished_run_cannot_be_resumed(trained: Path) -> None:
    proc = subprocess.run(
        bertctl_command("train-residual", "--storage", str(trained), "--resume", "1"),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and "has finished" in proc.stderr


@pytest.mark.sim
def test_bertctl_scalars_are_in_sb3s_event_file(trained: Path) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    (run,) = _rows(trained, RlRun)
    (events,) = Path(run.tensorboard_dir).rglob("events.out.tfevents.*")  # one file, SB3's
    accumulator = EventAccumulator(str(events))
    accumulator.Reload()
    tags = set(accumulator.Tags()["scalars"])
    expected = {"bertctl/speed_mps", "bertctl/mean_ratio", "bertctl/fell", "bertctl/falls"}
    assert expected | {"bertctl/reward/distance"} <= tags
    assert any(tag.startswith("train/") for tag in tags)  # SB3's own, in the same file
    speeds = accumulator.Scalars("bertctl/speed_mps")
    assert len(speeds) == len(accumulator.Scalars("bertctl/fell")) >= 1  # one point per finished episode
    assert all(0 < point.step <= 300 for point in speeds)


@pytest.mark.sim
def test_keep_replay_buffer_keeps_it(trained: Path, tmp_path: Path) -> None:
    from bertctl.rl import TrainRequest, train

    db = tmp_path / "study.db"
    shutil.copy(trained, db)
    request = TrainRequest(storage=str(db), steps=120, preset="smoke", eval_episodes=1, torch_threads=1)
    result = train(replace(request, keep_replay_buffer=True))
    run = _rows(db, RlRun, RlRun.id == result.run_id)[0]
    assert run.status == "finished" and Path(run.replay_buffer_path).is_file()
    assert json.loads((Path(run.run_dir) / "config.json").read_text())["replay_buffer"] == "replay_buffer-120.pkl"


def test_an_old_run_folder_is_refused_with_what_it_lacks(tmp_path: Path) -> None:
    folder = tmp_path / "run-7"
    folder.mkdir()
    (folder / "config.json").write_text(json.dumps({"kind": "residual", "seed": 0, "versions": {"bertctl": "0.3"}}))
    with pytest.raises(ConfigError, match=r"lacks env, model, cpg_params, preset.*evaluate --storage DB --run 7"):
        load_run(folder)
    with pytest.raises(ConfigError, match="not a run folder"):
        load_run(tmp_path)


def test_a_residual_env_without_cpg_parameters_warns() -> None:
    register_envs()
    with pytest.warns(UserWarning, match=r"hand-tuned CPG.*params="):
        gym.make("bertctl/ResidualTrot-v0").close()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym.make("bertctl/ResidualTrot-v0", params=load_gait("trot").hand_tuned).close()
        gym.make("bertctl/ScratchTrot-v0").close()  # no CPG, nothing to fall back to


def test_an_env_spec_round_trips_through_json() -> None:
    params = load_gait("pronk").hand_tuned
    spec = env_spec(gait="pronk", cpg=True, params=params, control_hz=20.0, residual_scale_m=0.01, pushes=True)
    kwargs = env_kwargs(json.loads(json.dumps(spec))["kwargs"])
    assert spec["id"] == "bertctl/ResidualPronk-v0"
    assert (kwargs["params"], kwargs["residual_scale_m"], kwargs["control_hz"]) == (params, (0.01, 0.01), 20.0)
    assert kwargs["push"] is not None and env_kwargs(spec["kwargs"], push=False)["push"] is None
    with pytest.raises(ConfigError, match="unknown"):
        env_kwargs({**spec["kwargs"], "gravity": 9.81})
