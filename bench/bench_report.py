"""Benchmark: ``bertctl report`` of a study with 1,000 trials and 200 evaluation episodes.

The study is built from simulated results: 20 real trials (``optimize``) and 6 candidates x 4
real episodes (``evaluate``), then replicated, with new trial and episode numbers, up to 1,000
trials and 200 episodes, so that the report has the volume to render without an hour of
simulation. The bench times the real command (a new process, all five formats and every
figure) twice: the first run also simulates and stores the trajectory its figures need; the
second finds it stored. Importing Python, numpy, matplotlib and friends is part of both.

Run: .venv/bin/python bench/bench_report.py
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import optuna
import sqlalchemy as sa
from optuna.trial import TrialState
from sqlalchemy.orm import Session

from bertctl.optimize.evaluation import EvaluateRequest, evaluate
from bertctl.optimize.optimizer import OptimizeRequest, optimize
from bertctl.study.schema import Episode


def build_study(db: Path, trials: int, episodes: int) -> None:
    url = f"sqlite:///{db}"
    optimize(OptimizeRequest(gait="trot", trials=20, storage=url, n_jobs=2))
    evaluate(EvaluateRequest(storage=url, study="trot", top=5, episodes=4))
    study = optuna.load_study(study_name="trot", storage=url)
    real = study.get_trials(states=(TrialState.COMPLETE,))
    copies = [
        optuna.trial.create_trial(
            params=t.params,
            distributions=t.distributions,
            value=t.value,
            user_attrs={k: v for k, v in t.user_attrs.items() if k != "baseline"},
        )
        for i in range(trials - len(real))
        for t in [real[i % len(real)]]
    ]
    study.add_trials(copies)
    engine = sa.create_engine(url)
    with Session(engine) as session, session.begin():
        rows = list(session.scalars(sa.select(Episode)))
        columns = [c.name for c in Episode.__table__.columns if c.name not in ("id", "episode_index")]
        for i in range(episodes - len(rows)):
            source = rows[i % len(rows)]
            session.add(Episode(episode_index=100 + i, **{c: getattr(source, c) for c in columns}))
    engine.dispose()


def time_report(db: Path, out: Path) -> float:
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "bertctl", "report", "--storage", str(db), "--out", str(out)],
        check=True,
        capture_output=True,
    )
    return time.perf_counter() - start


def main() -> None:
    folder = Path(tempfile.mkdtemp(prefix="bertctl-report-"))
    db = folder / "bertctl.db"
    build_study(db, trials=1000, episodes=200)
    engine = sa.create_engine(f"sqlite:///{db}")
    with engine.connect() as connection:
        n_trials = connection.execute(sa.text("select count(*) from trials")).scalar()
        n_episodes = connection.execute(sa.text("select count(*) from bertctl_episodes")).scalar()
    engine.dispose()
    first = time_report(db, folder / "first")
    second = time_report(db, folder / "second")
    print(f"study: {n_trials} trials, {n_episodes} episodes")
    print(f"report, every format and figure, first run (records a trajectory): {first:.2f} s")
    print(f"report, every format and figure, trajectory stored: {second:.2f} s")


if __name__ == "__main__":
    main()
