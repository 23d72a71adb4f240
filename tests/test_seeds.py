"""Seeds as an axis: ``--seeds`` parsing, seed groups run as processes (stopped, failed, resumed),
and the report's aggregation of a group over its seeds (IQM, stratified bootstrap, partial arms,
the results JSON).

The process tests run a fake worker (a few lines of Python below) in place of training; one
smoke test trains two real seeds with ``--n-jobs 2``.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import os
import signal
import subprocess
import sys
from dataclasses import astuple
from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa
from sqlalchemy.orm import Session

from bertctl.core.stats import iqm, significant, stratified_bootstrap, stratified_bootstrap_ratio
from bertctl.errors import ConfigError, StudyError
from bertctl.optimize.evaluation import EvaluateRequest, evaluate
from bertctl.optimize.optimizer import OptimizeRequest, optimize
from bertctl.report.paper_tables import build_table
from bertctl.report.results_json import study_results
from bertctl.rl.run_table import SEED_GROUP_KEY, RlRun, run_group
from bertctl.rl.seed_runner import SeedJob, run_seed_jobs
from bertctl.rl.seeds import group_jobs, is_group_name, new_group_name, parse_seeds, resume_jobs
from bertctl.rl.train_request import TrainRequest
from bertctl.study.schema import LABEL_CPG_RL_OPTIMIZED, LABEL_HAND_TUNED, Episode
from tests.conftest import bertctl_command

# -- --seeds ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "seeds"),
    [("0-4", (0, 1, 2, 3, 4)), ("0,2,5", (0, 2, 5)), ("0-2,7", (0, 1, 2, 7)), (" 3 ", (3,)), ("4-4", (4,))],
)
def test_seeds_are_ranges_and_lists(text: str, seeds: tuple[int, ...]) -> None:
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("3-1", "runs backwards"),
        ("x", "expects seeds such as 0-4"),
        ("", "expects seeds"),
        ("0,,1", "expects seeds"),
        ("1-", "expects seeds"),
        ("-1", "expects seeds"),
        ("٣", "expects seeds"),  # a digit str.isdigit takes, int too, but not a seed
        ("0,0", "given twice"),
        ("0-2,1", "given twice"),
        ("2147483648", r"2\^31 - 1"),
        ("0-1000", "at most 1000 seeds"),
    ],
)
def test_bad_seeds_are_refused(text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_seeds(text)


def test_group_names_are_not_run_ids() -> None:
    name = new_group_name(dt.datetime(2025, 1, 2, 3, 4, 5, tzinfo=dt.UTC))
    assert name.startswith("seeds-20250102-030405-") and is_group_name(name)
    assert not is_group_name("12") and not is_group_name("seeds-x")
    jobs = group_jobs(TrainRequest(steps=10), (3, 5), name)
    assert [(j.seed, j.request.seed) for j in jobs] == [(3, 3), (5, 5)]
    assert jobs[0].group == jobs[1].group and jobs[0].group["seeds"] == [3, 5]
    assert jobs[0].group["request"]["steps"] == 10


@pytest.fixture(scope="module")
def fake_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A trot study on the fake robot, evaluated: a storage train-residual accepts."""
    db = tmp_path_factory.mktemp("seeds") / "study.db"
    optimize(OptimizeRequest(gait="trot", trials=3, storage=str(db), seed=1, backend="fake"))
    evaluate(EvaluateRequest(storage=str(db), top=1, episodes=1, backend="fake"))
    return db


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--seeds", "3-1"], "runs backwards"),
        (["--seeds", "x"], "expects seeds"),
        (["--seed", "1", "--seeds", "0-2"], "--seed or --seeds, not both"),
        (["--seeds", "0-1", "--n-jobs", "0"], "--n-jobs must be at least 1"),
        (["--seeds", "0-1", "--resume", "1"], "leave out --seeds"),
        (["--resume", "latest"], "a run id or a seed group's name"),
        (["--resume", "seeds-20250102-030405-abcd"], "no seed group"),
        (["--resume", "seeds-20250102-030405-abcd", "--seeds", "2"], "no seed group"),
    ],
)
def test_bad_seed_options_are_one_line_exit_2_and_store_nothing(fake_db: Path, args: list[str], message: str) -> None:
    before = fake_db.read_bytes()
    proc = subprocess.run(
        bertctl_command("train-residual", "--storage", str(fake_db), *args), capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and message in proc.stderr
    assert proc.stdout == ""
    with sa.create_engine(f"sqlite:///{fake_db}").connect() as connection:
        assert connection.execute(sa.text("SELECT count(*) FROM bertctl_rl_runs")).scalar() == 0
    assert fake_db.read_bytes() == before or "no seed group" in message  # reading creates missing tables


# -- the processes of a group, with a fake worker -------------------------------------------

FAKE_WORKER = """
import json, os, signal, sys, time
events = os.fdopen(int(sys.argv[1]), "w", buffering=1)
job = json.loads(sys.stdin.read())
seed, mode = job["request"]["seed"], os.environ["FAKE_SEED_MODE"]
def emit(**e): events.write(json.dumps(e) + "\\n")
stops = []
signal.signal(signal.SIGTERM, lambda *a: stops.append(1))
if mode == "bad":
    emit(event="error", error="no finished trial 77", exit_code=2); sys.exit(2)
if mode == "crash" and seed == 1:
    os._exit(9)
emit(event="progress", steps=1, target=10, recent_return=None)
if mode == "fail" and seed == 1:
    print("Traceback: boom", flush=True)
    emit(event="error", error="RuntimeError: boom", exit_code=1); sys.exit(1)
if mode == "sleep":
    while not stops:
        time.sleep(0.02)
    time.sleep(0.3)  # a second stop would arrive here
    emit(event="error", error=f"interrupted after {len(stops)} stop(s)", exit_code=130); sys.exit(130)
emit(event="result", result={"run_id": 100 + seed, "status": "finished", "steps_done": 10, "steps_target": 10})
"""


def _jobs(seeds: tuple[int, ...]) -> list[SeedJob]:
    return group_jobs(TrainRequest(steps=10), seeds, "seeds-20250102-030405-abcd")


def _run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, mode: str, seeds: tuple[int, ...], n_jobs: int, **kw: Any):
    script = tmp_path / "worker.py"
    script.write_text(FAKE_WORKER)
    monkeypatch.setenv("FAKE_SEED_MODE", mode)
    return run_seed_jobs(_jobs(seeds), n_jobs, worker=[sys.executable, str(script)], **kw)


def test_a_failing_seed_leaves_the_others_and_the_exit_status_says_so(tmp_path, monkeypatch) -> None:
    events: list[tuple[int, str]] = []
    result = _run(tmp_path, monkeypatch, "fail", (0, 1, 2), 2, on_event=lambda s, e: events.append((s, e["event"])))
    assert [o.status for o in result.outcomes] == ["finished", "failed", "finished"]
    assert result.seeds_with("failed") == [1] and result.exit_code == 1
    failed = result.outcomes[1]
    assert failed.error == "RuntimeError: boom" and "Traceback: boom" in failed.log_tail
    assert [o.run_id for o in result.outcomes] == [100, None, 102]
    assert {(s, "progress") for s in (0, 1, 2)} <= set(events) and (0, "result") in events
    assert result.as_dict()["failed_seeds"] == [1]


def test_a_worker_that_dies_silently_is_a_failed_seed(tmp_path, monkeypatch) -> None:
    result = _run(tmp_path, monkeypatch, "crash", (0, 1), 2)
    assert [o.status for o in result.outcomes] == ["finished", "failed"]
    assert result.outcomes[1].exit_code == 9 and "no word on why" in result.outcomes[1].error


def test_one_stop_reaches_every_running_seed_once_and_no_more_start(tmp_path, monkeypatch) -> None:
    started: set[int] = set()

    def on_event(seed: int, event: dict[str, Any]) -> None:
        started.add(seed)
        if started == {0, 1} and event["event"] == "progress":
            os.kill(os.getpid(), signal.SIGINT)  # as a Ctrl-C at the terminal

    before = signal.getsignal(signal.SIGINT)
    result = _run(tmp_path, monkeypatch, "sleep", (0, 1, 2), 2, on_event=on_event)
    assert signal.getsignal(signal.SIGINT) is before  # the handler is put back
    assert [o.status for o in result.outcomes] == ["interrupted", "interrupted", "not started"]
    assert all(o.error == "interrupted after 1 stop(s)" for o in result.outcomes[:2])
    assert result.stopped and result.exit_code == 130


def test_the_same_bad_input_in_every_seed_is_one_error_and_the_rest_never_start(tmp_path, monkeypatch) -> None:
    with pytest.raises(ConfigError, match="no finished trial 77"):
        _run(tmp_path, monkeypatch, "bad", (0, 1, 2), 1)


def test_n_jobs_below_one_is_refused() -> None:
    with pytest.raises(ConfigError, match="--n-jobs"):
        run_seed_jobs(_jobs((0,)), 0)


def test_the_command_names_the_failed_seeds_last_and_exits_1(monkeypatch, capfd) -> None:
    from bertctl.cli.app import main
    from bertctl.rl import seeds
    from bertctl.rl.seed_runner import SeedGroupResult, SeedOutcome

    def trained(request: TrainRequest, chosen: tuple[int, ...], n_jobs: int, on_event: Any) -> SeedGroupResult:
        assert (chosen, n_jobs) == ((0, 1, 2), 2)
        on_event(0, {"event": "progress", "steps": 5, "target": 10, "recent_return": 1.0})
        finished = {"run_id": 7, "status": "finished", "steps_done": 10, "steps_target": 10, "evaluation": None}
        outcomes = [
            SeedOutcome(0, "finished", run_id=7, result=finished),
            SeedOutcome(1, "failed", 1, 8, "RuntimeError: boom"),
            SeedOutcome(2, "failed", 2, None, "no finished trial 77"),
        ]
        return SeedGroupResult("seeds-20250102-030405-abcd", outcomes)

    monkeypatch.setattr(seeds, "train_seeds", trained)
    with pytest.raises(SystemExit) as stopped:
        main(["train-residual", "--seeds", "0-2", "--n-jobs", "2"])
    out, err = capfd.readouterr()
    assert stopped.value.code == 1
    assert "RL seed group seeds-20250102-030405-abcd" in out and "run-7" in out
    assert err.splitlines()[0].startswith("seed 0: train residual: 5/10 steps")
    assert err.splitlines()[-3:] == [
        "seed 1 failed: RuntimeError: boom",
        "seed 2 failed: no finished trial 77",
        "failed seeds: 1, 2 of 3",
    ]


# -- resuming a group ---------------------------------------------------------------------


def _run_row(run_id: int, seed: int, status: str, group: dict[str, Any], **values: Any) -> RlRun:
    now = dt.datetime.now(dt.UTC)
    config = {"steps": 10, SEED_GROUP_KEY: group}
    fields = dict(
        study_name="trot", kind="residual", gait="trot", label=LABEL_CPG_RL_OPTIMIZED, preset="smoke", seed=seed,
        status=status, steps_target=10, steps_done=10 if status == "finished" else 4, run_dir="/tmp", host="h",
        pid=1, heartbeat_at=now, bertctl_version="t", created_at=now, config_json=json.dumps(config),
        checkpoint_step=0, wall_s=1.0,
    )  # fmt: skip
    return RlRun(id=run_id, **{**fields, **values})


def test_a_group_resumes_its_interrupted_runs_and_starts_the_seeds_it_lacks() -> None:
    group = _jobs((0, 1, 2, 3, 4))[0].group
    runs = [
        _run_row(1, 0, "finished", group),
        _run_row(2, 1, "interrupted", group, checkpoint_step=4, model_path="m.zip", replay_buffer_path="b.pkl"),
        _run_row(3, 2, "interrupted", group),  # stopped before its first checkpoint
        _run_row(4, 3, "failed", group, error="boom"),
    ]
    request = TrainRequest(storage="sqlite:///x.db", torch_threads=1)
    jobs, notes = resume_jobs(request, group["name"], runs)
    assert [(j.seed, j.request.resume, j.run_id) for j in jobs] == [(1, 2, 2), (2, None, None), (4, None, None)]
    fresh = jobs[1].request
    assert (fresh.seed, fresh.steps, fresh.storage, fresh.torch_threads) == (2, 10, "sqlite:///x.db", 1)
    assert all(j.group == group for j in jobs)
    assert any("seed 2: run-3 stopped before its first checkpoint" in n for n in notes)
    assert any("seed 3: run-4 failed (boom)" in n for n in notes)
    assert run_group(runs[0]) == group["name"]
    with pytest.raises(StudyError, match="nothing to resume"):
        resume_jobs(request, group["name"], [_run_row(1, s, "finished", group) for s in range(5)])
    with pytest.raises(StudyError, match="no seed group"):
        resume_jobs(request, "seeds-20250102-030405-ffff", [])


def test_a_group_takes_more_seeds_that_train_what_its_others_trained() -> None:
    group = _jobs((0, 1))[0].group
    runs = [_run_row(1, 0, "finished", group), _run_row(2, 1, "finished", group)]
    request = TrainRequest(storage="sqlite:///x.db", torch_threads=1, steps=999, preset="zoo")
    jobs, notes = resume_jobs(request, group["name"], runs, add_seeds=(2, 3))
    assert [(j.seed, j.request.resume, j.run_id) for j in jobs] == [(2, None, None), (3, None, None)] and not notes
    # the group's own request, not the command's: the added seeds are the same arm
    assert [(j.request.steps, j.request.preset, j.request.torch_threads) for j in jobs] == [(10, None, 1)] * 2
    assert all(j.group == {**group, "seeds": [0, 1, 2, 3]} for j in jobs)
    # a finished group with nothing added still has nothing to resume; a seed it has is refused
    with pytest.raises(StudyError, match="nothing to resume"):
        resume_jobs(request, group["name"], runs)
    with pytest.raises(ConfigError, match="seed 1 is already in seed group"):
        resume_jobs(request, group["name"], runs, add_seeds=(1, 2))


def test_the_report_counts_the_seeds_a_group_was_widened_to() -> None:
    two = _jobs((0, 1))[0].group
    widened = {**two, "seeds": [0, 1, 2]}
    runs = [_run_row(1, 0, "finished", two), _run_row(2, 1, "finished", two), _run_row(3, 2, "interrupted", widened)]
    episodes = _group_episodes(1, [[0.1], [0.2]])
    cell = build_table("trot", "trot", episodes, None, runs=runs).cells["Speed (m/s)", "CPG+RL optimized"]
    assert cell.text().endswith("(IQM, 2 of 3 seeds: partial)")
    runs[-1] = _run_row(3, 2, "finished", widened)
    cell = build_table("trot", "trot", [*episodes, *_group_episodes(3, [[0.3]])], None, runs=runs).cells[
        "Speed (m/s)", "CPG+RL optimized"
    ]
    assert cell.text().endswith("(IQM, 3 seeds)") and cell.estimate.mean == pytest.approx(0.2)


def test_a_cell_says_when_a_finished_seed_has_no_value_for_its_row() -> None:
    group = _jobs((0, 1, 2))[0].group
    runs = [_run_row(1 + s, s, "finished", group) for s in range(3)]
    episodes = _group_episodes(1, [[0.1], [0.2], [0.3]])
    episodes[2].mean_ratio = None  # seed 2: R not measured
    table = build_table("trot", "trot", episodes, None, runs=runs)
    assert table.cells["Speed (m/s)", "CPG+RL optimized"].text().endswith("(IQM, 3 seeds)")
    ratio = table.cells["Mean R", "CPG+RL optimized"]
    assert ratio.estimate.n == 2 and ratio.text().endswith("(IQM, 3 seeds; 1 without a value)")


# -- the statistics -----------------------------------------------------------------------


def test_the_iqm_cuts_a_quarter_each_side_as_rliable_does() -> None:
    import numpy as np
    from scipy.stats import trim_mean

    assert iqm([1, 2, 3, 4, 5, 6, 7, 100]) == pytest.approx(4.5)  # the mean of 3, 4, 5, 6
    assert iqm([0.1, 0.2, 0.3, 0.4, 0.9]) == pytest.approx(0.3)  # one cut each side
    assert iqm([1.0, 2.0, 6.0]) == pytest.approx(3.0)  # fewer than 4: the mean
    assert math.isnan(iqm([]))
    values = np.random.default_rng(3).normal(size=(37,))
    assert iqm(values) == pytest.approx(trim_mean(values, 0.25))


def test_the_stratified_bootstrap_interval_holds_the_iqm_and_resamples_within_tasks() -> None:
    scores = [0.1, 0.2, 0.3, 0.4, 0.9]
    estimate = stratified_bootstrap(scores, "iqm")
    assert estimate.mean == pytest.approx(0.3) and estimate.n == 5
    assert estimate.low < estimate.mean < estimate.high and estimate.low >= 0.1 and estimate.high <= 0.9
    assert stratified_bootstrap(scores, "iqm") == estimate  # seeded
    mean = stratified_bootstrap(scores, "mean")
    assert mean.mean == pytest.approx(0.38) and mean.low < 0.38 < mean.high
    # two tasks, each the same for every run: resampled within each task, nothing varies
    assert astuple(stratified_bootstrap([[0.0, 10.0]] * 3, "mean")) == pytest.approx((5.0, 5.0, 5.0, 3))
    assert astuple(stratified_bootstrap([2.0])) == (2.0, 2.0, 2.0, 1)
    assert stratified_bootstrap([]).n == 0 and math.isnan(stratified_bootstrap([]).mean)
    with pytest.raises(ValueError, match="unknown statistic"):
        stratified_bootstrap(scores, "median")


# -- the report's arms --------------------------------------------------------------------


def _episode(candidate: str, label: str, speed: float, run_id: int | None = None, fell: bool = False) -> Episode:
    terms = {"reward_terms": {"angular_velocity_cost": 2 * speed, "drift_cost": 0.1}}
    return Episode(
        study_name="trot", candidate=candidate, label=label, trial_number=None, episode_index=0, seed=0,
        params_json="{}", objective=speed, speed_mps=speed, mean_ratio=1.5, reward=speed, max_height_gain_m=0.01,
        termination="time_limit", fell=fell, duration_s=10.0, metrics_json=json.dumps(terms), config_json="{}",
        backend="fake", bertctl_version="t", created_at=dt.datetime.now(dt.UTC), condition="nominal", run_id=run_id,
    )  # fmt: skip


def _group_episodes(first_id: int, seed_speeds: list[list[float]]) -> list[Episode]:
    return [
        _episode(f"run-{first_id + i}", LABEL_CPG_RL_OPTIMIZED, v, first_id + i)
        for i, speeds in enumerate(seed_speeds)
        for v in speeds
    ]


def test_an_arm_of_five_seeds_is_their_iqm_and_a_partial_arm_says_so() -> None:
    old = _jobs((0,))[0].group | {"name": "seeds-20250101-000000-0000"}
    five = _jobs((0, 1, 2, 3, 4))[0].group
    runs = [_run_row(1, 0, "finished", old)] + [_run_row(10 + s, s, "finished", five) for s in range(5)]
    # each seed's two episodes average to 0.1, 0.2, 0.3, 0.4, 0.9
    episodes = _group_episodes(10, [[0.05, 0.15], [0.2, 0.2], [0.25, 0.35], [0.4, 0.4], [0.8, 1.0]])
    episodes += [_episode("run-1", LABEL_CPG_RL_OPTIMIZED, 5.0, 1), _episode("hand-tuned", LABEL_HAND_TUNED, 0.2)]
    table = build_table("trot", "trot", episodes, None, runs=runs)
    cell = table.cells["Speed (m/s)", "CPG+RL optimized"]
    assert cell.estimate.mean == pytest.approx(0.3) and cell.mean.mean == pytest.approx(0.38)
    assert cell.estimate.low < 0.3 < cell.estimate.high and cell.episodes == 10
    assert cell.text().endswith("(IQM, 5 seeds)")
    assert table.sources["CPG+RL optimized"].startswith(f"seed group {five['name']} (5 of 5 seeds finished")
    assert table.cells["Speed (m/s)", "CPG hand-tuned"].text() == "0.200 [0.200, 0.200] (n=1)"
    # seed 4 never finished: 4 of 5 seeds, and never shown as a finished arm
    runs[-1] = _run_row(14, 4, "interrupted", five)
    partial = build_table("trot", "trot", [e for e in episodes if e.run_id != 14], None, runs=runs)
    cell = partial.cells["Speed (m/s)", "CPG+RL optimized"]
    assert cell.text().endswith("(IQM, 4 of 5 seeds: partial)") and cell.seeds == 4 and cell.seeds_started == 5
    assert cell.estimate.mean == pytest.approx(0.25)  # the IQM of 0.1, 0.2, 0.3, 0.4
    assert "partial: 4 of 5 seeds finished" in partial.sources["CPG+RL optimized"]
    arm = study_results([partial])["arms"]["cpg+rl-optimized"]
    assert (arm["over"], arm["n_seeds"], arm["n_seeds_started"], arm["partial"]) == ("seeds", 4, 5, True)
    assert [s["status"] for s in arm["seeds"]] == ["finished"] * 4 + ["interrupted"]
    # seeds 3 and 4 never began (a stopped group): still 3 of the 5 asked, not "3 of 3"
    begun = build_table("trot", "trot", [e for e in episodes if e.run_id not in (13, 14)], None, runs=runs[:4])
    cell = begun.cells["Speed (m/s)", "CPG+RL optimized"]
    assert cell.text().endswith("(IQM, 3 of 5 seeds: partial)")
    assert "partial: 3 of 5 seeds finished" in begun.sources["CPG+RL optimized"]
    arm = study_results([begun])["arms"]["cpg+rl-optimized"]
    assert (arm["n_seeds"], arm["n_seeds_started"], arm["n_seeds_asked"], arm["partial"]) == (3, 3, 5, True)


def test_an_arm_names_the_learner_its_runs_trained_with() -> None:
    """A learner other than the default is a deviation from the authors' setting: the table's
    note and the results JSON say which one, and a run stored before learners were recorded
    counts as sb3-contrib's TQC."""
    group = _jobs((0, 1))[0].group
    runs = [_run_row(10 + s, s, "finished", group) for s in range(2)]
    for run in runs:
        run.config_json = json.dumps(run.config | {"learner": "sbx-tqc"})
    episodes = _group_episodes(10, [[0.1], [0.2]])
    table = build_table("trot", "trot", episodes, None, runs=runs)
    assert "; preset smoke, learner sbx-tqc, 10 env steps each" in table.sources["CPG+RL optimized"]
    assert study_results([table])["arms"]["cpg+rl-optimized"]["learner"] == "sbx-tqc"
    unrecorded = [_run_row(10 + s, s, "finished", group) for s in range(2)]
    legacy = build_table("trot", "trot", episodes, None, runs=unrecorded)
    assert "learner sb3-tqc" in legacy.sources["CPG+RL optimized"]
    for run in unrecorded:  # a learner of a newer bertctl: shown as stored, the report still builds
        run.config_json = json.dumps(run.config | {"learner": "future-learner"})
    newer = build_table("trot", "trot", episodes, None, runs=unrecorded)
    assert "learner future-learner" in newer.sources["CPG+RL optimized"]


def test_the_results_json_has_the_shape_the_docs_commit() -> None:
    five = _jobs((0, 1, 2))[0].group
    runs = [_run_row(10 + s, s, "finished", five) for s in range(3)]
    episodes = _group_episodes(10, [[0.3, 0.3], [0.4, 0.4], [0.5, 0.5]])
    episodes += [_episode("hand-tuned", LABEL_HAND_TUNED, v, fell=v > 0.25) for v in (0.1, 0.2, 0.3)]
    data = study_results([build_table("pronk", "pronk", episodes, None, runs=runs)])
    arms = data["arms"]
    assert list(arms) == ["cpg-hand-tuned", "cpg-optimized", "cpg+rl-hand-tuned", "cpg+rl-optimized"]
    rl, cpg = arms["cpg+rl-optimized"], arms["cpg-hand-tuned"]
    for arm in (rl, cpg):
        assert {"speed_mps", "mean_ratio", "angular_cost", "falls", "episodes", "n_seeds", "env_steps", "seeds"} <= set(
            arm
        )
        assert {"iqm", "ci_low", "ci_high"} <= set(arm["speed_mps"])
    assert rl["over"] == "seeds" and rl["n_seeds"] == 3 and rl["env_steps"] == 10 and rl["episodes"] == 6
    assert rl["speed_mps"]["iqm"] == pytest.approx(0.4) and rl["angular_cost"]["iqm"] == pytest.approx(0.8)
    assert rl["speed_mps"]["ci_low"] <= 0.4 <= rl["speed_mps"]["ci_high"]
    assert [s["seed"] for s in rl["seeds"]] == [0, 1, 2] and rl["seeds"][1]["speed_mps"] == pytest.approx(0.4)
    assert cpg["over"] == "episodes" and cpg["n_seeds"] is None and (cpg["falls"], cpg["episodes"]) == (1, 3)
    assert cpg["speed_mps"]["iqm"] == pytest.approx(0.2) and cpg["seeds"] == []
    assert arms["cpg-optimized"]["episodes"] == 0 and arms["cpg-optimized"]["missing"]
    assert "speed_vs_cpg" not in rl  # a pronk's speed is its drift: no "x the CPG's speed"
    json.dumps(data, allow_nan=False)  # no NaN anywhere: an empty arm's numbers are null


def test_a_cpg_rl_arm_says_how_many_times_its_cpgs_speed_it_runs_with_an_interval() -> None:
    group = _jobs((0, 1, 2, 3, 4))[0].group
    runs = [_run_row(10 + s, s, "finished", group) for s in range(5)]
    # the seeds average 0.36, 0.40, 0.44, 0.48, 0.90: IQM 0.44 (0.36 and 0.90 cut)
    episodes = _group_episodes(10, [[0.36, 0.36], [0.4, 0.4], [0.44, 0.44], [0.48, 0.48], [0.9, 0.9]])

    def arms_with_cpg(speeds: tuple[float, ...]) -> dict[str, dict]:
        cpg = [_episode("trial-7", "trial-7", v) for v in speeds]  # the optimized CPG's episodes
        return study_results([build_table("trot", "trot", episodes + cpg, "trial-7", runs=runs)])["arms"]

    steady, noisy = arms_with_cpg((0.40, 0.40, 0.40)), arms_with_cpg((0.30, 0.40, 0.50))
    ratio = noisy["cpg+rl-optimized"]["speed_vs_cpg"]
    assert ratio["of"] == "cpg-optimized" and ratio["n"] == 5
    assert ratio["ratio"] == pytest.approx(0.44 / 0.40) and ratio["ci_low"] < ratio["ratio"] < ratio["ci_high"]
    # a CPG without spread: the seeds' own interval over 0.40; a CPG with spread widens it
    seeds_only, fixed = steady["cpg+rl-optimized"]["speed_mps"], steady["cpg+rl-optimized"]["speed_vs_cpg"]
    expected = (seeds_only["ci_low"] / 0.4, seeds_only["ci_high"] / 0.4)
    assert (fixed["ci_low"], fixed["ci_high"]) == pytest.approx(expected)
    assert ratio["ci_low"] < fixed["ci_low"] and ratio["ci_high"] > fixed["ci_high"]
    table = build_table("trot", "trot", [*episodes, _episode("trial-7", "trial-7", 0.4)], "trial-7", runs=runs)
    low, high = (significant(v) for v in (fixed["ci_low"], fixed["ci_high"]))
    assert table.sources["CPG+RL optimized"].endswith(f"; speed 1.10x CPG optimized's [{low}, {high}]")
    # no hand-tuned CPG+RL arm, and no ratio for a CPG arm
    assert noisy["cpg+rl-hand-tuned"]["speed_vs_cpg"] is None and "speed_vs_cpg" not in noisy["cpg-optimized"]


def test_the_ratio_over_a_baseline_is_nan_without_data_and_refuses_an_unknown_statistic() -> None:
    assert math.isnan(stratified_bootstrap_ratio([], [1.0]).mean)
    assert math.isnan(stratified_bootstrap_ratio([1.0], [0.0, 0.0]).mean)
    assert math.isnan(stratified_bootstrap_ratio([1.0, math.nan], [1.0]).mean)
    one = stratified_bootstrap_ratio([1.2], [1.0, 1.0])
    assert astuple(one) == pytest.approx((1.2, 1.2, 1.2, 1))
    with pytest.raises(ValueError, match="unknown statistic"):
        stratified_bootstrap_ratio([1.0], [1.0], "median")


# -- two real seeds -----------------------------------------------------------------------


@pytest.mark.sim
@pytest.mark.slow
def test_two_seeds_train_at_once_as_two_runs_of_one_group(fake_db: Path, tmp_path: Path) -> None:
    db = tmp_path / "study.db"
    db.write_bytes(fake_db.read_bytes())
    args = ["--steps", "150", "--eval-episodes", "1", "--preset", "smoke", "--seeds", "0-1", "--n-jobs", "2"]
    proc = subprocess.run(
        bertctl_command("train-residual", "--storage", str(db), *args, "--json"), capture_output=True, text=True,
        timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert [s["status"] for s in result["seeds"]] == ["finished", "finished"]
    assert any(line.startswith("seed 0: train residual:") for line in proc.stderr.splitlines())
    engine = sa.create_engine(f"sqlite:///{db}")
    with Session(engine) as session:
        runs = list(session.scalars(sa.select(RlRun).order_by(RlRun.seed)))
        session.expunge_all()
    engine.dispose()
    assert [r.seed for r in runs] == [0, 1] and all(r.status == "finished" for r in runs)
    assert {run_group(r) for r in runs} == {result["group"]}
    assert runs[0].config[SEED_GROUP_KEY]["seeds"] == [0, 1]
    from bertctl.report.build import ReportRequest, build_report

    out = tmp_path / "report"
    report = build_report(ReportRequest(storage=str(db), out=out, formats=("csv",), figures=False, results_json=out))
    cell = report.tables[0].cells["Speed (m/s)", "CPG+RL optimized"]
    assert cell.over == "seeds" and cell.seeds == 2 and cell.episodes == 2
    assert (out / "seeds.csv").read_text().count(result["group"]) == 2
    arm = json.loads((out / "trot-rl.json").read_text())["arms"]["cpg+rl-optimized"]
    assert arm["n_seeds"] == 2 and not arm["partial"] and arm["env_steps"] == 150
    # a third seed joins the group later, and the arm is then three seeds of one group
    wider = ["--resume", result["group"], "--seeds", "2", "--steps", "9999", "--json"]
    proc = subprocess.run(
        bertctl_command("train-residual", "--storage", str(db), *wider), capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr
    assert [(s["seed"], s["status"]) for s in json.loads(proc.stdout)["seeds"]] == [(2, "finished")]
    build_report(ReportRequest(storage=str(db), out=out, formats=("csv",), figures=False, results_json=out))
    arm = json.loads((out / "trot-rl.json").read_text())["arms"]["cpg+rl-optimized"]
    assert (arm["n_seeds"], arm["partial"], arm["env_steps"]) == (3, False, 150)


def test_a_learning_curve_of_the_authors_speed_task_is_drawn_as_the_speed_it_stands_for() -> None:
    from types import SimpleNamespace

    from bertctl.core.rewards import speed_from_step_reward
    from bertctl.report.media import _per_step_curve

    # 20 dx per policy step at 30 Hz: a trot at 0.41 m/s earns 0.41 * 20 / 30 per step, 41 in 150 steps
    assert speed_from_step_reward(0.41 * 20 / 30, 1 / 30) == pytest.approx(0.41)
    kwargs = {"reward": "authors", "control_hz": 60.0, "action_repeat": 2}
    authors = SimpleNamespace(curve=[[1000, 41.0, 150.0, 3.0]], config={"env": {"kwargs": kwargs}})
    step, value, length, wall = _per_step_curve(authors)[0]
    assert (step, length, wall) == (1000, 150.0, 3.0) and value / length == pytest.approx(0.41)
    # the optimization's reward is already a velocity per step; a run stored before the env spec too
    objective = SimpleNamespace(
        curve=[[1000, 41.0, 150.0, 3.0]], config={"env": {"kwargs": {**kwargs, "reward": "objective"}}}
    )
    assert _per_step_curve(objective) == objective.curve
    assert _per_step_curve(SimpleNamespace(curve=[[1, 2.0, 3.0, 4.0]], config={})) == [[1, 2.0, 3.0, 4.0]]
