"""``train-residual`` / ``train-scratch``: runs kept in the study, resumable, evaluated like the CPG.

Budgets here are a few hundred steps with the ``smoke`` preset: they test the plumbing (rows,
artefacts, resume, interrupts, episodes), not what RL learns; that is measured in docs/results.md.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import signal
import sqlite3
import subprocess
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa
from sqlalchemy.orm import Session

from bertctl.optimize.evaluation import EvaluateRequest, evaluate
from bertctl.optimize.optimizer import OptimizeRequest, optimize
from bertctl.rl.run_table import RlRun
from bertctl.study.episodes import EVAL_SEED_BASE
from bertctl.study.schema import (
    CONDITION_PUSH,
    LABEL_CPG_RL_HAND_TUNED,
    LABEL_CPG_RL_OPTIMIZED,
    LABEL_RL_SCRATCH,
    Episode,
    create_tables,
)
from tests.conftest import bertctl_command

pytestmark = pytest.mark.sim

SMOKE = ["--preset", "smoke", "--torch-threads", "1"]


@pytest.fixture(scope="module")
def base_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A trot study with 4 finished trials and an evaluated most reliable candidate."""
    db = tmp_path_factory.mktemp("rl") / "base.db"
    optimize(OptimizeRequest(gait="trot", trials=4, storage=str(db), seed=1))
    evaluate(EvaluateRequest(storage=str(db), top=1, episodes=1))
    return db


@pytest.fixture
def db(base_db: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "study.db"
    shutil.copy(base_db, copy)
    return copy


def _bertctl(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(bertctl_command(*args), capture_output=True, text=True, timeout=timeout)


def _runs(db: Path) -> list[RlRun]:
    engine = sa.create_engine(f"sqlite:///{db}")
    with Session(engine) as session:
        rows = list(session.scalars(sa.select(RlRun).order_by(RlRun.id)))
        session.expunge_all()
    engine.dispose()
    return rows


def _episodes(db: Path, candidate: str) -> list[Episode]:
    engine = sa.create_engine(f"sqlite:///{db}")
    with Session(engine) as session:
        rows = list(session.scalars(sa.select(Episode).where(Episode.candidate == candidate).order_by(Episode.id)))
        session.expunge_all()
    engine.dispose()
    return rows


def _wait_for_checkpoint(db: Path, run_id: int, proc: subprocess.Popen, timeout_s: float = 240) -> int:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else "training ended early"
        with sqlite3.connect(db, timeout=30) as connection:
            row = connection.execute("SELECT checkpoint_step FROM bertctl_rl_runs WHERE id = ?", (run_id,)).fetchone()
        if row and row[0] > 0:
            return row[0]
        time.sleep(0.3)
    raise AssertionError("no checkpoint in time")


@pytest.mark.slow
def test_train_residual_stores_the_run_its_artefacts_and_its_evaluation(db: Path) -> None:
    proc = _bertctl(
        "train-residual", "--storage", str(db), "--steps", "300", "--checkpoint-every", "100",
        "--eval-episodes", "2", "--json", *SMOKE,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    (run,) = _runs(db)
    assert (run.status, run.steps_done, run.steps_target, run.kind) == ("finished", 300, 300, "residual")
    assert run.label == LABEL_CPG_RL_OPTIMIZED and run.cpg_candidate.startswith("trial-")
    assert run.config["preset"]["name"] == "smoke" and run.config["versions"]["sb3-contrib"]
    assert run.curve and all(0 < point[0] <= 300 for point in run.curve)
    folder = Path(run.run_dir)
    assert folder.parent == db.with_name("study.runs")
    assert Path(run.model_path) == folder / "model-300.zip" and (folder / "config.json").is_file()
    # one checkpoint is kept: the one the row points at, its replay buffer deleted once the run
    # finished (tests/test_run_folder.py keeps one); no temporary file is left behind
    assert run.replay_buffer_path is None
    assert sorted(p.name for p in folder.iterdir()) == ["config.json", "model-300.zip", "tb"]
    assert Path(run.tensorboard_dir).is_dir()
    episodes = _episodes(db, run.name)
    assert [e.seed for e in episodes] == [EVAL_SEED_BASE, EVAL_SEED_BASE + 1]
    assert all(e.label == LABEL_CPG_RL_OPTIMIZED and e.run_id == run.id for e in episodes)
    assert result["evaluation"]["episodes"] == 2
    assert result["evaluation"]["speed_mps"]["mean"] == pytest.approx(sum(e.speed_mps for e in episodes) / 2)
    # the policy's episodes carry the CPG's parameters they sat on
    assert episodes[0].params == json.loads(run.cpg_params_json)


@pytest.mark.slow
def test_train_scratch_and_hand_tuned_runs_get_their_labels(db: Path) -> None:
    scratch = _bertctl("train-scratch", "trot", "--storage", str(db), "--steps", "200", "--eval-episodes", "1", *SMOKE)
    assert scratch.returncode == 0, scratch.stderr
    hand = _bertctl(
        "train-residual", "--storage", str(db), "--cpg", "hand-tuned", "--steps", "200", "--eval-episodes", "1", *SMOKE
    )
    assert hand.returncode == 0, hand.stderr
    first, second = _runs(db)
    assert (first.kind, first.label, first.cpg_candidate, first.preset) == ("scratch", LABEL_RL_SCRATCH, None, "smoke")
    assert (second.label, second.cpg_candidate) == (LABEL_CPG_RL_HAND_TUNED, "hand-tuned")
    assert [e.label for e in _episodes(db, first.name)] == [LABEL_RL_SCRATCH]
    assert _episodes(db, first.name)[0].params == {}


@pytest.mark.slow
def test_kill_9_then_resume_continues_from_the_checkpoint_with_its_buffer(db: Path) -> None:
    args = ["train-residual", "--storage", str(db), "--steps", "600", "--checkpoint-every", "200", *SMOKE]
    proc = subprocess.Popen(bertctl_command(*args, "--eval-episodes", "1"), stderr=subprocess.PIPE, text=True)
    try:
        checkpoint = _wait_for_checkpoint(db, 1, proc)
    finally:
        proc.kill()
        proc.wait()
    listed = _bertctl("runs", "--storage", str(db), "--json")
    assert listed.returncode == 0, listed.stderr
    (shown,) = json.loads(listed.stdout)
    assert shown["status"] == "interrupted"  # the dead process's run is not left "running"
    checkpoint = shown["checkpoint_step"]
    with open(Path(shown["replay_buffer_path"]), "rb") as handle:
        assert pickle.load(handle).size() == checkpoint  # the buffer holds exactly the checkpoint's steps
    resumed = _bertctl("train-residual", "--storage", str(db), "--resume", "1", "--json", "--torch-threads", "1")
    assert resumed.returncode == 0, resumed.stderr
    (run,) = _runs(db)
    assert (run.status, run.steps_done) == ("finished", 600)
    first, second = run.segments
    assert second == {**second, "start_step": checkpoint, "buffer_size": checkpoint, "resumed": True}
    assert not first["resumed"]
    assert len(_episodes(db, run.name)) == 1


def test_ctrl_c_saves_a_checkpoint_and_exits_130(db: Path) -> None:
    args = ["train-residual", "--storage", str(db), "--steps", "5000", "--checkpoint-every", "100", *SMOKE]
    proc = subprocess.Popen(bertctl_command(*args), stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        _wait_for_checkpoint(db, 1, proc)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert "--resume 1" in err
    (run,) = _runs(db)
    assert run.status == "interrupted" and 0 < run.checkpoint_step == run.steps_done < 5000
    with open(run.replay_buffer_path, "rb") as handle:
        assert pickle.load(handle).size() == run.checkpoint_step
    # an unfinished run's checkpoint can be evaluated, but apart from any final evaluation
    checked = _bertctl("evaluate", "--storage", str(db), "--run", "1", "--episodes", "1")
    assert checked.returncode == 0, checked.stderr
    (episode,) = _episodes(db, f"run-1@step{run.checkpoint_step}")
    assert episode.label == f"{LABEL_CPG_RL_OPTIMIZED}@checkpoint" and not _episodes(db, "run-1")
    # with no finished run in its column, the report shows the checkpoint, and says so
    from bertctl.report.build import ReportRequest, build_report

    (table,) = build_report(ReportRequest(storage=str(db), out=db.parent / "report", figures=False)).tables
    assert table.cells["Speed (m/s)", "CPG+RL optimized"].estimate.mean == pytest.approx(episode.speed_mps)
    assert f"the checkpoint at step {run.checkpoint_step} of an unfinished run" in table.sources["CPG+RL optimized"]


@pytest.mark.parametrize("when", ["one signal in the last gradient steps", "two signals in a gradient step"])
def test_a_stop_inside_the_gradient_steps_leaves_a_resumable_run(
    db: Path, when: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A stop outside the callback (SB3's train()) must not save a model a step off its buffer,
    and a second signal, which may cut a gradient step, saves nothing and keeps the older pair."""
    import bertctl.rl.training as training
    from bertctl.errors import InterruptError
    from bertctl.rl.train_request import TrainRequest

    fired: list[int] = []
    make_learner = training.make_learner

    def with_signals(run: Any, env: Any, preset: Any, device: str, resume: bool) -> Any:
        model = make_learner(run, env, preset, device, resume)
        train = type(model).train

        def signalled_train(self: Any, *args: Any, **kwargs: Any) -> None:
            double = when.startswith("two")
            if double and self.num_timesteps >= 200 and not fired:
                fired.append(self.num_timesteps)
                os.kill(os.getpid(), signal.SIGINT)
                os.kill(os.getpid(), signal.SIGINT)  # raises here, as it would inside a step
            train(self, *args, **kwargs)
            if not double and self.num_timesteps >= 300 and not fired:
                fired.append(self.num_timesteps)
                os.kill(os.getpid(), signal.SIGINT)

        monkeypatch.setattr(type(model), "train", signalled_train)
        return model

    monkeypatch.setattr(training, "make_learner", with_signals)
    request = TrainRequest(storage=str(db), steps=300, preset="smoke", eval_episodes=1, checkpoint_every=100)
    with pytest.raises(InterruptError, match="resume with --resume 1"):
        training.train(request)
    (run,) = _runs(db)
    assert fired and run.status == "interrupted" and run.checkpoint_step == run.steps_done
    with open(run.replay_buffer_path, "rb") as handle:
        assert pickle.load(handle).size() == run.checkpoint_step  # the pair matches
    if when.startswith("two"):
        # the newest checkpoint before the stop (step 200's comes due at the next rollout's start)
        assert run.checkpoint_step == 100 and Path(run.model_path).name == "model-100.zip"
    else:
        assert run.checkpoint_step == 300
    monkeypatch.setattr(training, "make_learner", make_learner)
    resumed = training.train(replace(request, resume=1))
    assert resumed.status == "finished" and _runs(db)[0].steps_done == 300


@pytest.mark.slow
def test_evaluate_run_adds_episodes_and_pushes_are_kept_apart(db: Path) -> None:
    trained = _bertctl("train-residual", "--storage", str(db), "--steps", "150", "--eval-episodes", "1", *SMOKE)
    assert trained.returncode == 0, trained.stderr
    again = _bertctl("evaluate", "--storage", str(db), "--run", "1", "--episodes", "2", "--json")
    assert again.returncode == 0, again.stderr
    pushed = _bertctl("evaluate", "--storage", str(db), "--run", "1", "--episodes", "1", "--pushes", "--json")
    assert pushed.returncode == 0, pushed.stderr
    assert json.loads(pushed.stdout)["condition"] == CONDITION_PUSH
    assert [e.episode_index for e in _episodes(db, "run-1")] == [0, 1, 2]
    (push_episode,) = _episodes(db, "run-1@push")
    assert push_episode.condition == CONDITION_PUSH and push_episode.metrics["push"]["force_n"][1] != 0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["train-residual", "--resume", "999"], "no RL run 999"),
        (["train-residual", "--steps", "0"], "--steps must be in"),
        (["train-residual", "--preset", "huge"], "unknown preset 'huge'"),
        (["train-residual", "--cpg", "fast"], "--cpg must be"),
        (["train-residual", "--cpg", "77"], "no finished trial 77"),
        (["train-residual", "--device", "tpu"], "--device must be"),
        (["train-scratch", "gallop"], "gallop"),
        (["evaluate", "--run", "999"], "no RL run 999"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(db: Path, args: list[str], message: str) -> None:
    before = db.read_bytes()
    proc = _bertctl(*args, "--storage", str(db), timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and message in proc.stderr
    assert _runs_count(db, before) == 0


def _runs_count(db: Path, before: bytes) -> int:
    with sqlite3.connect(db) as connection:
        tables = {r[0] for r in connection.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if "bertctl_rl_runs" not in tables:
            return 0
        return connection.execute("SELECT count(*) FROM bertctl_rl_runs").fetchone()[0]


def test_a_study_without_evaluated_candidates_is_refused(tmp_path: Path) -> None:
    db = tmp_path / "fresh.db"
    optimize(OptimizeRequest(gait="trot", trials=2, storage=str(db), seed=2))
    proc = _bertctl("train-residual", "--storage", str(db), "--steps", "100", *SMOKE, timeout=120)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "no evaluated candidates" in proc.stderr
    assert _runs_count(db, b"") == 0


def test_a_running_row_of_a_dead_process_is_reaped(db: Path) -> None:
    import datetime as dt
    import socket

    engine = sa.create_engine(f"sqlite:///{db}")
    create_tables(engine)
    dead = subprocess.Popen(["true"])
    dead.wait()
    now = dt.datetime.now(dt.UTC)
    with Session(engine) as session, session.begin():
        session.add(
            RlRun(
                study_name="trot", kind="residual", gait="trot", label=LABEL_CPG_RL_OPTIMIZED, preset="zoo",
                config_json="{}", seed=0, status="running", steps_target=10, run_dir=str(db.parent),
                host=socket.gethostname(), pid=dead.pid, heartbeat_at=now, bertctl_version="test", created_at=now,
            )
        )  # fmt: skip
    engine.dispose()
    listed = _bertctl("runs", "--storage", str(db), "--json")
    assert listed.returncode == 0, listed.stderr
    assert [r["status"] for r in json.loads(listed.stdout)] == ["interrupted"]
    assert os.getpid() != dead.pid


def test_the_report_shows_the_newest_run_per_column_and_a_pushed_table(db: Path, tmp_path: Path) -> None:
    from bertctl.report.build import ReportRequest, build_report

    for _ in range(2):
        trained = _bertctl("train-residual", "--storage", str(db), "--steps", "160", "--eval-episodes", "2", *SMOKE)
        assert trained.returncode == 0, trained.stderr
    pushed = _bertctl("evaluate", "--storage", str(db), "--run", "2", "--episodes", "1", "--pushes")
    assert pushed.returncode == 0, pushed.stderr
    result = build_report(ReportRequest(storage=str(db), out=tmp_path / "report", figures=True))
    main, push = result.tables
    newest = _episodes(db, "run-2")
    cell = main.cells["Speed (m/s)", "CPG+RL optimized"]
    assert cell.estimate.n == 2 and cell.estimate.mean == pytest.approx(sum(e.speed_mps for e in newest) / 2)
    assert main.sources["CPG+RL optimized"].startswith("run-2 (preset smoke, learner sb3-tqc, 160 of 160 env steps")
    assert "lateral push" in push.title
    assert push.cells["Failures", "CPG+RL optimized"].episodes == 1
    assert push.cells["Speed (m/s)", "CPG hand-tuned"].episodes == 0  # only what was pushed is shown
    assert (tmp_path / "report" / "trot-learning-curves.png").is_file()


@pytest.mark.slow
def test_the_same_seed_gives_the_same_run(db: Path) -> None:
    for _ in range(2):
        proc = _bertctl("train-residual", "--storage", str(db), "--steps", "250", "--eval-episodes", "1", *SMOKE)
        assert proc.returncode == 0, proc.stderr
    first, second = _runs(db)
    assert [p[:3] for p in first.curve] == [p[:3] for p in second.curve]
    (a,), (b,) = _episodes(db, first.name), _episodes(db, second.name)
    assert (a.seed, a.speed_mps, a.reward) == (b.seed, b.speed_mps, b.reward)


def test_zoo_residual_starts_at_the_cpg_alone() -> None:
    """Its first policy adds no residual; the Zoo's default starts elsewhere."""
    from dataclasses import replace

    import numpy as np
    from sb3_contrib import TQC

    from bertctl.core.config import load_gait
    from bertctl.rl.env import ResidualCpgEnv
    from bertctl.rl.learners import build_model
    from bertctl.rl.presets import get_preset

    env = ResidualCpgEnv("trot", load_gait("trot").hand_tuned)
    obs, _ = env.reset(seed=0)
    actions = {}
    for name in ("zoo", "zoo-residual"):
        preset = replace(get_preset(name), buffer_size=1000)
        model = build_model("sb3-tqc", env, preset, seed=0, device="cpu")  # zero-init where the preset says
        assert isinstance(model, TQC)
        actions[name] = model.predict(obs, deterministic=True)[0]
    env.close()
    assert np.all(actions["zoo-residual"] == 0.0) and np.any(actions["zoo"] != 0.0)
    assert get_preset("zoo-residual").tqc_kwargs()["use_sde_at_warmup"] is True
