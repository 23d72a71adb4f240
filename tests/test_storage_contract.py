"""The storage contract, one suite over both databases bertctl supports: SQLite (a file) and
PostgreSQL (the session's server, ``postgres_url``; skipped where PostgreSQL is not installed,
except under CI). Studies are made on the fake robot: what is checked is the database.
"""

from __future__ import annotations

import json
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
import sqlalchemy as sa
from sqlalchemy.engine import make_url

from bertctl.core.config import load_gait
from bertctl.optimize.evaluation import EvaluateRequest, evaluate
from bertctl.optimize.optimizer import OptimizeRequest, optimize
from bertctl.report.build import ReportRequest, build_report
from bertctl.robot.trial import TrialResult, run_trial
from bertctl.study.episodes import EVAL_SEED_BASE, Candidate, candidate_stats, store_episode
from bertctl.study.inspect import list_studies, list_trials
from bertctl.study.schema import episodes_of
from bertctl.study.storage import opened_storage, session_scope
from bertctl.testing import FakeBackend

OPTUNA_TABLES = {"studies", "trials", "trial_params", "trial_values", "trial_user_attributes", "version_info"}
BERTCTL_TABLES = {"bertctl_meta", "bertctl_episodes", "bertctl_trajectories", "bertctl_rl_runs"}


def _fresh_postgres_database(server_url: str) -> Iterator[str]:
    """A new, empty database on the server, dropped afterwards (or, without the right to create
    one, the server's own database: the tests use fresh study names anyway)."""
    name = f"bertctl_contract_{uuid.uuid4().hex[:12]}"
    admin = sa.create_engine(server_url, isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as connection:
            connection.execute(sa.text(f'CREATE DATABASE "{name}"'))
    except sa.exc.SQLAlchemyError:
        admin.dispose()
        yield server_url
        return
    try:
        yield make_url(server_url).set(database=name).render_as_string(hide_password=False)
    finally:
        with admin.connect() as connection:
            connection.execute(sa.text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


@pytest.fixture(params=["sqlite", "postgresql"])
def url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """An empty storage of each kind."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'bertctl.db'}"
    else:
        yield from _fresh_postgres_database(request.getfixturevalue("postgres_url"))


@pytest.fixture
def study() -> str:
    return f"trot-{uuid.uuid4().hex[:8]}"


def _fake_result(seed: int) -> TrialResult:
    gait = load_gait("trot")
    return run_trial(gait, gait.hand_tuned, FakeBackend(), seed=seed)


def _candidate() -> Candidate:
    return Candidate("trial-7", 7, load_gait("trot").hand_tuned, 0.25)


def test_opened_storage_creates_optunas_and_bertctls_tables(url: str) -> None:
    with opened_storage(url) as storage:
        tables = set(sa.inspect(storage.engine).get_table_names())
    assert tables >= OPTUNA_TABLES
    assert tables >= BERTCTL_TABLES


def test_a_study_made_by_optimize_reads_back_everywhere(url: str, study: str, tmp_path: Path) -> None:
    summary = optimize(OptimizeRequest(gait="trot", trials=3, storage=url, study=study, backend="fake"))
    assert summary.complete == 3
    trials = list_trials(url, study, None)
    assert [t["number"] for t in trials] == [0, 1, 2] and all(t["state"] == "COMPLETE" for t in trials)
    assert trials[0]["backend"] == "fake" and trials[0]["baseline"] is True
    listed = {s["study"]: s for s in list_studies(url)}
    assert listed[study]["gait"] == "trot" and listed[study]["complete"] == 3
    evaluation = evaluate(EvaluateRequest(storage=url, study=study, top=1, episodes=2, backend="fake"))
    assert evaluation.episodes_added == 4  # the best trial and the hand-tuned baseline, 2 each
    assert {s["study"]: s for s in list_studies(url)}[study]["episodes"] == 4
    report = build_report(
        ReportRequest(storage=url, studies=(study,), formats=("json",), figures=False, out=tmp_path / "r")
    )
    (table,) = report.tables
    assert table.cells["Speed (m/s)", "CPG optimized"].episodes == 2
    saved = json.loads((tmp_path / "r" / "tables.json").read_text())
    assert [t["study"] for t in saved] == [study]


def test_stored_episodes_are_what_candidate_stats_reads(url: str, study: str) -> None:
    results = [_fake_result(EVAL_SEED_BASE + i) for i in range(3)]
    with opened_storage(url) as storage:
        for index, result in enumerate(results):
            store_episode(storage.engine, study, _candidate(), index, EVAL_SEED_BASE + index, result, "{}")
        with session_scope(storage.engine) as session:
            stats = candidate_stats(session, study, "trial-7", 7, {}, 0.25)
    assert stats.objective.n == 3
    assert stats.objective.mean == pytest.approx(sum(r.objective for r in results) / 3)
    assert stats.speed_mps.mean == pytest.approx(sum(r.speed_mps for r in results) / 3)
    assert stats.falls == sum(r.fell for r in results)


def test_a_taken_episode_index_moves_the_episode_to_the_next_one(url: str, study: str) -> None:
    first, second = _fake_result(1), _fake_result(2)
    with opened_storage(url) as storage:
        store_episode(storage.engine, study, _candidate(), 0, EVAL_SEED_BASE, first, "{}")
        store_episode(storage.engine, study, _candidate(), 0, EVAL_SEED_BASE, second, "{}")  # index 0 is taken
        with session_scope(storage.engine) as session:
            rows = episodes_of(session, study, "trial-7")
            stored = sorted((r.episode_index, r.objective) for r in rows)
    assert stored == [(0, first.objective), (1, second.objective)]  # both landed, on distinct indexes
