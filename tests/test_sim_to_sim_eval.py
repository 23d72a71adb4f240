"""Sim-to-sim evaluation stored by ``bertctl evaluate --engine`` (issue 28, item 4).

A CPG optimized, or a policy trained, on one engine runs on the other with only the model's
engine changed; its episodes are stored apart (``<candidate>@<engine>``, condition the engine's
name) on the seeds of its nominal episodes, and the report pairs them in a "trained on / evaluated
on" table. The fake robot ignores the engine: the tests of the bookkeeping run on it; the tests
marked ``sim`` run real PyBullet and MuJoCo episodes.
"""

from __future__ import annotations

import json
import shutil
import sqlite3
from contextlib import closing
from pathlib import Path

import pytest

from bertctl.optimize.optimizer import OptimizeRequest, optimize
from bertctl.report.engines import engine_table
from bertctl.study.episodes import EVAL_SEED_BASE
from bertctl.study.schema import Episode
from tests.conftest import run_cli

# (candidate, condition, seed, speed, config) of every stored episode
_ROWS = "SELECT candidate, condition, seed, speed_mps, config_json FROM bertctl_episodes ORDER BY candidate, seed"


def _rows(db: Path) -> list[tuple[str, str, int, float, str]]:
    with closing(sqlite3.connect(db)) as connection:
        tables = {r[0] for r in connection.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        return connection.execute(_ROWS).fetchall() if "bertctl_episodes" in tables else []


def _optimized_cpg(db: Path) -> str:
    with closing(sqlite3.connect(db)) as connection:
        return str(connection.execute("SELECT * FROM bertctl_study_meta").fetchall())


@pytest.fixture
def fake_db(tmp_path: Path) -> Path:
    """A 3-trial trot study on the fake robot (a PyBullet study: the default model)."""
    db = tmp_path / "fake.db"
    optimize(OptimizeRequest(gait="trot", trials=3, storage=str(db), backend="fake"))
    return db


def test_a_mujoco_study_goes_to_pybullet_the_same_way(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    db = tmp_path / "mj.db"
    optimize(OptimizeRequest(gait="trot", trials=3, storage=str(db), backend="fake", engine="mujoco"))
    assert _evaluate(capfd, db, "--backend", "fake")[0] == 0
    assert _evaluate(capfd, db, "--backend", "fake", "--engine", "pybullet")[0] == 0
    other = [r for r in _rows(db) if r[1] == "pybullet"]
    assert {r[0] for r in other} == {f"{r[0]}@pybullet" for r in _rows(db) if r[1] == "nominal"}
    config = json.loads(other[0][4])
    assert (config["engine"], config["own_engine"]) == ("pybullet", "mujoco")
    assert "engine" not in config["robot"]["model"]  # PyBullet, the default, is not stored


def _evaluate(capfd: pytest.CaptureFixture[str], db: Path, *args: str) -> tuple[int, str, str]:
    return run_cli(capfd, "evaluate", "--storage", str(db), "--top", "1", "--episodes", "2", *args)


def test_another_engine_stores_its_own_episodes_on_the_nominal_seeds(
    fake_db: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    code, _, err = _evaluate(capfd, fake_db, "--backend", "fake")
    assert code == 0, err
    nominal, chosen = _rows(fake_db), _optimized_cpg(fake_db)
    code, out, err = _evaluate(capfd, fake_db, "--backend", "fake", "--engine", "mujoco", "--json")
    assert code == 0, err
    assert json.loads(out)["condition"] == "mujoco"
    rows = _rows(fake_db)
    assert [r for r in rows if r[1] == "nominal"] == nominal  # the study's own episodes untouched
    assert _optimized_cpg(fake_db) == chosen  # the optimized CPG is chosen on nominal episodes only
    other = [r for r in rows if r[1] != "nominal"]
    names = sorted({r[0] for r in nominal})
    assert sorted({r[0] for r in other}) == [f"{n}@mujoco" for n in names]
    for name in names:  # episode k on either engine: the same seed
        assert [r[2] for r in other if r[0] == f"{name}@mujoco"] == [r[2] for r in nominal if r[0] == name]
    config = json.loads(other[0][4])
    assert (config["engine"], config["own_engine"]) == ("mujoco", "pybullet")
    assert config["robot"]["model"]["engine"] == "mujoco"
    assert "engine" not in json.loads(nominal[0][4])
    # resumable as the nominal episodes: the next run adds the next seeds
    code, _, err = _evaluate(capfd, fake_db, "--backend", "fake", "--engine", "mujoco")
    assert code == 0, err
    seeds = [r[2] for r in _rows(fake_db) if r[0] == "hand-tuned@mujoco"]
    assert seeds == [EVAL_SEED_BASE + k for k in range(4)]


def test_the_studys_own_engine_given_is_todays_evaluate(fake_db: Path, capfd: pytest.CaptureFixture[str]) -> None:
    code, out, err = _evaluate(capfd, fake_db, "--backend", "fake", "--engine", "pybullet", "--json")
    assert code == 0, err
    assert json.loads(out)["condition"] == "nominal"
    rows = _rows(fake_db)
    assert len(rows) == 4 and {r[1] for r in rows} == {"nominal"}
    assert not any("@" in r[0] for r in rows)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ("--engine", "mujoco", "--pushes"),
            "error: --engine mujoco does not take --pushes: episodes on another engine are nominal ones, "
            "compared with the study's nominal episodes on pybullet",
        ),
        (
            ("--engine", "mujoco", "--backend", "hardware", "--robot", "127.0.0.1:9"),
            "error: --engine mujoco needs the sim backend: the real robot runs on no engine",
        ),
    ],
    ids=["pushes", "hardware"],
)
def test_another_engine_refuses_pushes_and_the_robot(
    fake_db: Path, capfd: pytest.CaptureFixture[str], args: tuple[str, ...], message: str
) -> None:
    before = _rows(fake_db)
    code, _, err = _evaluate(capfd, fake_db, *args)
    assert code == 2
    assert err.strip().splitlines() == [message]
    assert _rows(fake_db) == before


def _report(capfd: pytest.CaptureFixture[str], db: Path, out: Path) -> tuple[str, dict, list]:
    """(tables.md, the study's results JSON, tables.json) of ``bertctl report``."""
    code, _, err = run_cli(
        capfd, "report", "--storage", str(db), "--out", str(out), "--no-figures", "--results-json", str(out / "rj")
    )
    assert code == 0, err
    results = json.loads((out / "rj" / "trot-rl.json").read_text())
    return (out / "tables.md").read_text(), results, json.loads((out / "tables.json").read_text())


def test_the_report_pairs_each_candidate_across_engines_and_keeps_its_main_table(
    fake_db: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    assert _evaluate(capfd, fake_db, "--backend", "fake")[0] == 0
    text, results, main = _report(capfd, fake_db, tmp_path / "before")
    assert "Sim-to-sim" not in text and "sim_to_sim" not in results
    assert _evaluate(capfd, fake_db, "--backend", "fake", "--engine", "mujoco", "--episodes", "3")[0] == 0
    text, results, after = _report(capfd, fake_db, tmp_path / "after")
    assert after == main  # the main table: nominal episodes only
    assert "### Sim-to-sim: trained on one engine, evaluated on another" in text
    rows = {r["candidate"]: r for r in results["sim_to_sim"]["rows"]}
    assert sorted(rows) == ["hand-tuned", "trial-2"]
    hand = rows["hand-tuned"]
    assert (hand["trained_on"], hand["evaluated_on"], hand["pairs"], hand["unpaired"]) == ("pybullet", "mujoco", 2, 1)
    nominal = [r for r in _rows(fake_db) if r[0] == "hand-tuned"]
    other = [r for r in _rows(fake_db) if r[0] == "hand-tuned@mujoco"][:2]  # the third has no pair
    assert hand["own_speed_mps"]["mean"] == pytest.approx(sum(r[3] for r in nominal) / 2)
    assert hand["other_speed_mps"]["mean"] == pytest.approx(sum(r[3] for r in other) / 2)
    ratio = hand["speed_ratio"]
    assert ratio["mean"] == pytest.approx(hand["other_speed_mps"]["mean"] / hand["own_speed_mps"]["mean"])
    assert ratio["low"] <= ratio["mean"] <= ratio["high"]
    assert "2 episode(s) without a counterpart of the same seed left out" in text  # one per candidate


def _episode(candidate: str, condition: str, seed: int, speed_mps: float) -> Episode:
    config = json.dumps({"engine": condition, "own_engine": "pybullet"} if condition != "nominal" else {})
    return Episode(candidate=candidate, label="cpg+rl-optimized", condition=condition, seed=seed,
                   speed_mps=speed_mps, mean_ratio=1.5, fell=False, config_json=config)  # fmt: skip


def test_a_seed_groups_runs_are_pooled_and_other_groups_kept_apart() -> None:
    episodes = [
        _episode(f"{run}{suffix}", condition, EVAL_SEED_BASE + k, speed * (0.9 if suffix else 1.0))
        for run, speed in (("run-1", 0.30), ("run-2", 0.34), ("run-3", 0.5))
        for suffix, condition in (("", "nominal"), ("@mujoco", "mujoco"))
        for k in range(2)
    ]
    table = engine_table("trot", "pybullet", episodes, {"run-1": "g1", "run-2": "g1", "run-3": "g2"})
    assert table is not None
    rows = {r["candidate"]: r for r in table.data["rows"]}
    assert sorted(rows) == ["cpg+rl-optimized, group g1 (2 runs)", "run-1", "run-2", "run-3"]
    pooled = rows["cpg+rl-optimized, group g1 (2 runs)"]
    assert pooled["pairs"] == 4
    assert pooled["own_speed_mps"]["mean"] == pytest.approx(0.32)
    assert pooled["speed_ratio"]["mean"] == pytest.approx(0.9)
    assert engine_table("trot", "pybullet", [e for e in episodes if e.condition == "nominal"]) is None


# -- real engines -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2-trial PyBullet trot study, evaluated (one episode per candidate), with a finished
    64-step run on the hand-tuned CPG evaluated once (its final evaluation)."""
    from bertctl.optimize.evaluation import EvaluateRequest, evaluate
    from bertctl.rl import TrainRequest, train

    db = tmp_path_factory.mktemp("s2s") / "study.db"
    optimize(OptimizeRequest(gait="trot", trials=2, storage=str(db), seed=1))
    evaluate(EvaluateRequest(storage=str(db), top=1, episodes=1))
    train(TrainRequest(storage=str(db), cpg="hand-tuned", steps=64, preset="smoke", eval_episodes=1))
    return db


@pytest.fixture
def db(trained: Path, tmp_path: Path) -> Path:
    """A copy of the study (the run's folder stays where the run row points)."""
    return Path(shutil.copy(trained, tmp_path / "study.db"))


@pytest.mark.sim
def test_a_pybullet_cpg_runs_on_mujoco_as_a_mujoco_trial_would(db: Path, capfd: pytest.CaptureFixture[str]) -> None:
    from bertctl.core.config import load_gait
    from bertctl.core.model import load_model
    from bertctl.robot.factory import sim_backend
    from bertctl.robot.trial import run_trial

    args = ("--storage", str(db), "--top", "1", "--episodes", "1", "--engine", "mujoco")
    code, _, err = run_cli(capfd, "evaluate", *args)
    assert code == 0, err
    rows = {r[0]: r for r in _rows(db)}
    own, other = rows["hand-tuned"], rows["hand-tuned@mujoco"]
    assert own[2] == other[2] == EVAL_SEED_BASE
    gait = load_gait("trot")
    backend = sim_backend(load_model().with_engine("mujoco"))
    try:
        expected = run_trial(gait, gait.hand_tuned, backend, seed=EVAL_SEED_BASE)
    finally:
        backend.close()
    assert type(backend).__name__ == "MujocoSim"
    assert other[3] == expected.speed_mps  # digit for digit: the study's model on MuJoCo
    assert other[3] != own[3]


@pytest.mark.sim
def test_a_pybullet_policy_runs_on_mujoco_and_the_report_pairs_it(
    db: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    code, out, err = run_cli(
        capfd, "evaluate", "--storage", str(db), "--run", "1", "--engine", "mujoco", "--episodes", "1", "--json"
    )
    assert code == 0, err
    assert json.loads(out)["condition"] == "mujoco"
    rows = [r for r in _rows(db) if r[0].startswith("run-1")]
    assert [(r[0], r[1], r[2]) for r in rows] == [
        ("run-1", "nominal", EVAL_SEED_BASE),  # the run's final evaluation
        ("run-1@mujoco", "mujoco", EVAL_SEED_BASE),
    ]
    code, out, err = run_cli(capfd, "simulate", "--run", "1", "--storage", str(db), "--engine", "mujoco", "--json")
    assert code == 0, err
    assert rows[1][3] == json.loads(out)["speed_mps"]  # simulate --run's MuJoCo replay of the same seed
    _, results, _ = _report(capfd, db, tmp_path / "report")
    row = next(r for r in results["sim_to_sim"]["rows"] if r["candidate"] == "run-1")
    assert (row["label"], row["trained_on"], row["evaluated_on"], row["pairs"]) == (
        "cpg+rl-hand-tuned",
        "pybullet",
        "mujoco",
        1,
    )


@pytest.mark.sim
def test_a_policy_whose_spaces_differ_on_the_other_engine_is_refused(
    db: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    with closing(sqlite3.connect(db)) as connection, connection:
        (raw,) = connection.execute("SELECT config_json FROM bertctl_rl_runs WHERE id = 1").fetchone()
        config = json.loads(raw)
        config["env"]["kwargs"]["observe_rpy"] = not config["env"]["kwargs"].get("observe_rpy", True)
        connection.execute("UPDATE bertctl_rl_runs SET config_json = ? WHERE id = 1", (json.dumps(config),))
    before = _rows(db)
    code, _, err = run_cli(capfd, "evaluate", "--storage", str(db), "--run", "1", "--engine", "mujoco")
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("error: run 1's model (trained on pybullet, evaluated on mujoco) ")
    assert "is another env's model (observations" in lines[0]
    assert _rows(db) == before


def test_the_evaluation_table_marks_the_best_candidate_on_another_engine_as_such() -> None:
    from rich.console import Console

    from bertctl.cli.summaries import evaluation_table

    estimate = {"mean": 0.3, "low": 0.29, "high": 0.31, "n": 5}
    row = {"objective": estimate, "trial_value": 0.3, "falls": 0, "speed_mps": estimate}
    row |= {"mean_ratio": estimate, "steady_mean_ratio": estimate}
    summary = {"study": "trot", "objective": "forward_speed", "most_reliable": "trial-3@mujoco"}
    summary |= {
        "hand_tuned": {**row, "candidate": "hand-tuned@mujoco"},
        "candidates": [{**row, "candidate": "trial-3@mujoco"}],
    }

    def shown(condition: str) -> str:
        console = Console(record=True, width=120)
        console.print(evaluation_table({**summary, "condition": condition}))
        return console.export_text()

    assert "(best on mujoco)" in shown("mujoco") and "most reliable" not in shown("mujoco")
    assert "(most reliable)" in shown("nominal")
