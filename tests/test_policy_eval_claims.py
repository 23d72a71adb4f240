"""A policy's evaluation claims each episode's index before running it, as ``bertctl evaluate`` does.

So two evaluations of one run (one after the other, or at once in two processes) never run the
same seed, an interrupted episode gives its index back, and the index of an episode whose process
was killed is skipped. The run is 200 steps of the ``smoke`` preset (as in tests/test_rl_faults.py).
"""

from __future__ import annotations

import shutil
import sqlite3
import subprocess
from contextlib import closing
from pathlib import Path

import pytest

from bertctl.optimize.optimizer import OptimizeRequest, optimize
from bertctl.rl import TrainRequest, policy_eval, train
from bertctl.rl.policy_eval import evaluate_stored_run
from bertctl.study.episodes import EVAL_SEED_BASE, claim_episode
from bertctl.study.storage import opened_storage
from tests.conftest import bertctl_command

pytestmark = pytest.mark.sim


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A trot study with a finished 200-step run on the hand-tuned CPG, not yet evaluated."""
    db = tmp_path_factory.mktemp("claims") / "study.db"
    optimize(OptimizeRequest(gait="trot", trials=1, storage=str(db), seed=1))
    train(
        TrainRequest(
            storage=str(db), cpg="hand-tuned", steps=200, checkpoint_every=100, eval_episodes=0, preset="smoke"
        )
    )
    return db


@pytest.fixture
def db(trained: Path, tmp_path: Path) -> Path:
    """A copy of the study (the run's folder stays where the run row points)."""
    copy = tmp_path / "study.db"
    shutil.copy(trained, copy)
    return copy


def _episodes(db: Path) -> tuple[list[tuple[int, int]], int]:
    """The run's stored (index, seed) pairs, and how many claims are left."""
    with closing(sqlite3.connect(db)) as connection:
        rows = connection.execute(
            "SELECT episode_index, seed FROM bertctl_episodes WHERE candidate = 'run-1' ORDER BY episode_index"
        ).fetchall()
        claims = connection.execute("SELECT count(*) FROM bertctl_episode_claims").fetchone()[0]
    return [(int(i), int(s)) for i, s in rows], int(claims)


def test_two_evaluations_of_a_run_store_distinct_seeds(db: Path) -> None:
    first = evaluate_stored_run(str(db), 1, 2)
    second = evaluate_stored_run(str(db), 1, 2)
    assert [e["seed"] for e in first.episodes] == [EVAL_SEED_BASE, EVAL_SEED_BASE + 1]
    assert [e["seed"] for e in second.episodes] == [EVAL_SEED_BASE + 2, EVAL_SEED_BASE + 3]
    episodes, claims = _episodes(db)
    assert episodes == [(i, EVAL_SEED_BASE + i) for i in range(4)] and claims == 0


def test_two_evaluations_of_a_run_at_once_store_distinct_seeds(db: Path) -> None:
    args = ("evaluate", "--storage", str(db), "--run", "1", "--episodes", "3")
    procs = [subprocess.Popen(bertctl_command(*args), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) for _ in "ab"]
    errors = [p.communicate(timeout=120)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], errors
    episodes, claims = _episodes(db)
    assert len(episodes) == 6 and len({seed for _, seed in episodes}) == 6
    assert all(seed == EVAL_SEED_BASE + index for index, seed in episodes) and claims == 0


def test_an_interrupted_episode_gives_its_index_back(db: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def interrupted(*_: object, **__: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(policy_eval, "run_policy_episode", interrupted)
    with pytest.raises(KeyboardInterrupt):
        evaluate_stored_run(str(db), 1, 1)
    assert _episodes(db) == ([], 0)
    monkeypatch.undo()
    assert [e["seed"] for e in evaluate_stored_run(str(db), 1, 1).episodes] == [EVAL_SEED_BASE]


def test_the_index_of_a_killed_evaluation_is_skipped(db: Path) -> None:
    with opened_storage(str(db)) as storage:
        assert claim_episode(storage.engine, "trot", "run-1").index == 0  # and then the process was killed
    assert [e["seed"] for e in evaluate_stored_run(str(db), 1, 1).episodes] == [EVAL_SEED_BASE + 1]
    assert _episodes(db) == ([(1, EVAL_SEED_BASE + 1)], 1)
