"""A run interrupted before its first checkpoint (step 0: a Ctrl-C while its learner is built)
is resumable: ``--resume`` starts it again from step 0, and the run it trains is the one a new
run of its seed trains. It used to say "resume with --resume 1", then refuse that resume ("no
checkpoint") and stay ``interrupted`` forever. The run is 200 steps of the ``smoke`` preset (as
in tests/test_training.py).
"""

from __future__ import annotations

import json
import sqlite3
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from bertctl.errors import InterruptError
from bertctl.optimize.optimizer import OptimizeRequest, optimize
from bertctl.rl import TrainRequest, train
from tests.conftest import run_cli

pytestmark = pytest.mark.sim

REQUEST = TrainRequest(cpg="hand-tuned", steps=200, checkpoint_every=100, eval_episodes=0, preset="smoke")


@pytest.fixture
def study(tmp_path: Path) -> Path:
    db = tmp_path / "study.db"
    optimize(OptimizeRequest(gait="trot", trials=1, storage=str(db), seed=1))
    return db


def _row(db: Path, run_id: int) -> dict[str, Any]:
    with sqlite3.connect(db) as connection:
        connection.row_factory = sqlite3.Row
        row = connection.execute("SELECT * FROM bertctl_rl_runs WHERE id = ?", (run_id,)).fetchone()
    return dict(row)


def _interrupted_at_step_0(db: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    """Train run 1 with a Ctrl-C while its learner is built; the interrupt's message."""
    from bertctl.rl import training

    def ctrl_c(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    with monkeypatch.context() as patch:
        patch.setattr(training, "make_learner", ctrl_c)
        with pytest.raises(InterruptError) as raised:
            train(replace(REQUEST, storage=str(db)))
    return str(raised.value)


def test_a_run_interrupted_at_step_0_resumes_from_step_0(
    study: Path, monkeypatch: pytest.MonkeyPatch, capfd: pytest.CaptureFixture[str]
) -> None:
    message = _interrupted_at_step_0(study, monkeypatch)
    assert "step 0" in message and "--resume 1" in message and "again from step 0" in message
    row = _row(study, 1)
    assert (row["status"], row["checkpoint_step"], row["model_path"]) == ("interrupted", 0, None)
    code, _, err = run_cli(capfd, "train-residual", "--storage", str(study), "--resume", "1", "--json")
    assert code == 0, err
    row = _row(study, 1)
    assert (row["status"], row["steps_done"], row["checkpoint_step"]) == ("finished", 200, 200)
    segments = json.loads(row["segments_json"])
    assert [(s["start_step"], s["resumed"]) for s in segments] == [(0, True)]
    # the run it trained is a new run of its seed, number for number
    train(replace(REQUEST, storage=str(study)))
    fresh = _row(study, 2)
    assert [p[:3] for p in json.loads(row["curve_json"])] == [p[:3] for p in json.loads(fresh["curve_json"])]
