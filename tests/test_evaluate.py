"""``bertctl evaluate``: re-evaluated candidates, stored episode by episode, with honest intervals."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import pytest
import sqlalchemy as sa
from optuna.trial import TrialState
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from bertctl.core.stats import bootstrap_mean
from bertctl.errors import StorageError, StudyError
from bertctl.optimize.evaluation import EvaluateRequest, evaluate
from bertctl.optimize.optimizer import OptimizeRequest, optimize
from bertctl.study.episodes import EVAL_SEED_BASE, OPTIMIZED_ATTR
from bertctl.study.metadata import optimized_cpg
from bertctl.study.schema import Episode, episodes_of
from tests.conftest import bertctl_command

# Storing, resuming and summarizing episodes on the fake robot: no PyBullet.


@pytest.fixture(scope="module")
def optimized_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A trot study with 6 finished trials (read-only: tests copy it)."""
    db = tmp_path_factory.mktemp("study") / "base.db"
    optimize(OptimizeRequest(gait="trot", trials=6, storage=str(db), seed=3, backend="fake"))
    return db


@pytest.fixture
def db(optimized_db: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "study.db"
    shutil.copy(optimized_db, copy)
    return copy


def _rows(db: Path) -> list[Episode]:
    engine = sa.create_engine(f"sqlite:///{db}")
    with Session(engine) as session:
        rows = episodes_of(session, "trot")
        session.expunge_all()
    engine.dispose()
    return rows


def test_evaluate_runs_the_top_candidates_and_the_baseline(db: Path) -> None:
    summary = evaluate(EvaluateRequest(storage=str(db), top=2, episodes=2, backend="fake"))
    study = optuna.load_study(study_name="trot", storage=f"sqlite:///{db}")
    ranked = sorted(
        (t for t in study.get_trials(states=(TrialState.COMPLETE,)) if not t.user_attrs.get("baseline")),
        key=lambda t: t.value,
        reverse=True,
    )
    assert [c.trial_number for c in summary.candidates] == [t.number for t in ranked[:2]]
    rows = _rows(db)
    assert len(rows) == 3 * 2 == summary.episodes_added
    assert {r.candidate for r in rows} == {"hand-tuned", *(f"trial-{t.number}" for t in ranked[:2])}
    trial_seeds = {t.user_attrs["sim_seed"] for t in study.trials}
    assert all(r.seed >= EVAL_SEED_BASE and r.seed not in trial_seeds for r in rows)  # new seeds
    best = max(summary.candidates, key=lambda c: c.objective.mean)
    assert summary.most_reliable == best.candidate
    assert optimized_cpg(study)["candidate"] == best.candidate
    assert optimized_cpg(study)["params"] == best.params
    assert OPTIMIZED_ATTR not in study.user_attrs  # kept in bertctl's tables


def test_the_reported_mean_is_the_mean_of_the_stored_rows(db: Path) -> None:
    summary = evaluate(EvaluateRequest(storage=str(db), top=2, episodes=3, backend="fake"))
    rows = _rows(db)
    for candidate in (summary.hand_tuned, *summary.candidates):
        mine = [r for r in rows if r.candidate == candidate.candidate]
        assert candidate.objective.mean == pytest.approx(np.mean([r.objective for r in mine]))
        assert candidate.speed_mps.mean == pytest.approx(np.mean([r.speed_mps for r in mine]))
        assert candidate.objective.low <= candidate.objective.mean <= candidate.objective.high
        assert candidate.objective.n == 3


def test_evaluating_again_adds_episodes_without_duplicates(db: Path) -> None:
    evaluate(EvaluateRequest(storage=str(db), top=2, episodes=2, backend="fake"))
    first = {(r.candidate, r.episode_index): (r.seed, r.objective) for r in _rows(db)}
    summary = evaluate(EvaluateRequest(storage=str(db), top=2, episodes=1, backend="fake"))
    rows = _rows(db)
    assert len(rows) == 9
    assert {(r.candidate, r.episode_index): (r.seed, r.objective) for r in rows if r.episode_index < 2} == first
    assert sorted(r.episode_index for r in rows if r.candidate == "hand-tuned") == [0, 1, 2]
    assert summary.hand_tuned.objective.n == 3  # statistics over every stored episode


def test_the_database_refuses_a_duplicate_episode(db: Path) -> None:
    evaluate(EvaluateRequest(storage=str(db), top=1, episodes=1, backend="fake"))
    engine = sa.create_engine(f"sqlite:///{db}")
    with Session(engine) as session:
        row = session.scalars(sa.select(Episode)).first()
        clone = Episode(**{c.name: getattr(row, c.name) for c in Episode.__table__.columns if c.name != "id"})
        session.add(clone)
        with pytest.raises(IntegrityError):
            session.commit()
    engine.dispose()


def test_a_ctrl_c_after_an_episode_ends_stores_it_first(db: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import os
    import signal

    import bertctl.optimize.evaluation as evaluation

    run_episode = evaluation._run_episode

    def ends_with_a_ctrl_c(*args: Any) -> Any:
        result = run_episode(*args)
        os.kill(os.getpid(), signal.SIGINT)  # the episode is over, not yet stored
        return result

    monkeypatch.setattr(evaluation, "_run_episode", ends_with_a_ctrl_c)
    with pytest.raises(KeyboardInterrupt):
        evaluate(EvaluateRequest(storage=str(db), top=1, episodes=3, backend="fake"))
    assert len(_rows(db)) == 1  # the finished episode, and nothing after it
    monkeypatch.setattr(evaluation, "_run_episode", run_episode)
    evaluate(EvaluateRequest(storage=str(db), top=1, episodes=3, backend="fake"))
    rows = _rows(db)  # 3 more for each of the two candidates (the top trial, the hand-tuned gait)
    indices = sorted((r.candidate, r.episode_index) for r in rows)
    first = rows[0].candidate
    assert len(rows) == 7 and [i for c, i in indices if c == first] == [0, 1, 2, 3]  # no index left claimed


def test_top_larger_than_the_finished_trials_writes_nothing(db: Path) -> None:
    before = db.read_bytes()
    with pytest.raises(StudyError, match="--top 9"):
        evaluate(EvaluateRequest(storage=str(db), top=9, episodes=1))
    assert _rows(db) == []
    assert optimized_cpg(optuna.load_study(study_name="trot", storage=f"sqlite:///{db}")) is None
    assert len(db.read_bytes()) == len(before)


def test_unknown_study_and_missing_storage(db: Path, tmp_path: Path) -> None:
    with pytest.raises(StudyError, match="no study 'pronk'"):
        evaluate(EvaluateRequest(storage=str(db), study="pronk"))
    missing = tmp_path / "missing.db"
    with pytest.raises(StorageError, match="no study database"):
        evaluate(EvaluateRequest(storage=str(missing)))
    assert not missing.exists()


def test_bootstrap_interval_is_seeded_and_brackets_the_mean() -> None:
    values = [0.1, 0.2, 0.15, 0.3, 0.25]
    first, second = bootstrap_mean(values), bootstrap_mean(values)
    assert first == second
    assert first.low < first.mean < first.high
    assert first.mean == pytest.approx(0.2)
    assert bootstrap_mean([0.4]).low == bootstrap_mean([0.4]).high == 0.4
    assert bootstrap_mean([]).n == 0


def test_cli_evaluate_json_and_bad_input(db: Path, tmp_path: Path) -> None:
    proc = subprocess.run(
        bertctl_command(
            "evaluate", "--storage", str(db), "--top", "1", "--episodes", "1", "--json", "--backend", "fake"
        ),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["most_reliable"] == data["candidates"][0]["candidate"]
    for args, message in [
        (["--top", "40"], "--top 40"),
        (["--study", "nope"], "no study 'nope'"),
        (["--episodes", "0"], "--episodes must be at least 1"),
    ]:
        bad = subprocess.run(
            bertctl_command("evaluate", "--storage", str(db), *args), capture_output=True, text=True, timeout=120
        )
        assert bad.returncode == 2, bad.stderr
        assert len(bad.stderr.strip().splitlines()) == 1 and message in bad.stderr
    notes = tmp_path / "notes.txt"
    notes.write_text("not a database")
    bad = subprocess.run(
        bertctl_command("evaluate", "--storage", str(notes)), capture_output=True, text=True, timeout=60
    )
    assert bad.returncode == 2 and "not an SQLite database" in bad.stderr
    assert notes.read_text() == "not a database"
