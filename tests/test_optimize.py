"""``bertctl optimize``: the study as the trial database, resuming, crashes, and parallel writers."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from collections import Counter
from pathlib import Path

import optuna
import pytest
from optuna.trial import FixedTrial, TrialState

from bertctl.core.config import load_gait
from bertctl.errors import ConfigError, StorageError, UnknownNameError
from bertctl.optimize.optimizer import OptimizeRequest, optimize, trial_seed
from bertctl.study.metadata import study_config, study_invocations
from tests.conftest import bertctl_command

# The tooling (storage, resuming, interrupts, parallel writers) on the fake robot: no PyBullet.


def _study(db: Path | str, name: str = "trot") -> optuna.Study:
    url = db if isinstance(db, str) else f"sqlite:///{db}"
    return optuna.load_study(study_name=name, storage=url)


def _states(study: optuna.Study) -> Counter:
    return Counter(t.state for t in study.get_trials(deepcopy=False))


# -- search space --------------------------------------------------------------------------
def test_search_space_samples_typed_parameters() -> None:
    pronk = load_gait("pronk")
    fixed = {
        "ground_clearance_m": 0.02,
        "ground_penetration_m": 0.01,
        "omega_swing_radps": 30.0,
        "omega_stance_radps": 12.0,
    }
    params = pronk.search_space.sample(FixedTrial(fixed))
    assert params.step_length_m == 0.0  # fixed for the pronk, never searched
    assert "step_length_m" not in pronk.search_space.searched()
    assert params.omega_swing_radps == 30.0
    assert set(load_gait("trot").search_space.searched()) == set(params.names())


def test_hand_tuned_parameters_lie_in_the_search_space() -> None:
    for name in ("trot", "pronk"):
        gait = load_gait(name)
        assert gait.search_space.contains(gait.hand_tuned)


# -- a study ---------------------------------------------------------------------------------
def test_first_trial_is_the_hand_tuned_baseline_and_metrics_are_stored(tmp_path: Path) -> None:
    db = tmp_path / "s.db"
    summary = optimize(
        OptimizeRequest(gait="trot", trials=4, storage=str(db), backend="fake", command_line="bertctl optimize trot")
    )
    assert summary.complete == 4 and summary.running == 0
    study = _study(db)
    trials = study.get_trials()
    first = trials[0]
    assert first.user_attrs["baseline"] is True
    gait = load_gait("trot")
    assert first.params == pytest.approx(gait.search_space.searched_values(gait.hand_tuned))
    for key in (
        "speed_mps",
        "mean_ratio",
        "ratio_per_joint",
        "reward",
        "reward_terms",
        "max_height_gain_m",
        "termination",
        "fell",
        "sim_seed",
        "wall_s",
        "backend",
        "version",
        "worker",
    ):
        assert key in first.user_attrs, key
    assert first.value == first.user_attrs["speed_mps"]  # the trot's objective: mean forward speed
    assert [t.user_attrs["sim_seed"] for t in trials] == [trial_seed(0, t.number) for t in trials]
    assert study.user_attrs == {"bertctl_gait": "trot"}  # the rest lives in bertctl's tables
    assert study.metric_names == ["speed_mps"]
    history, config = study_invocations(study), study_config(study)
    assert history[-1]["command_line"] == "bertctl optimize trot" and history[-1]["bertctl_version"]
    assert config["robot"]["actuator"]["stiffness_nm_per_rad"] == 2.75
    assert "[search_space]" in config["study_file"]


def test_trials_counts_finished_trials_and_rerunning_resumes(tmp_path: Path) -> None:
    db = tmp_path / "s.db"
    optimize(OptimizeRequest(gait="trot", trials=3, storage=str(db), backend="fake"))
    first = [(t.number, t.value, t.params) for t in _study(db).get_trials()]
    summary = optimize(OptimizeRequest(gait="trot", trials=5, storage=str(db), backend="fake"))
    assert summary.complete == 5 and summary.run_now == 2
    trials = _study(db).get_trials()
    assert [(t.number, t.value, t.params) for t in trials[:3]] == first
    assert sum(bool(t.user_attrs.get("baseline")) for t in trials) == 1  # not enqueued again
    assert optimize(OptimizeRequest(gait="trot", trials=5, storage=str(db), backend="fake")).run_now == 0


def test_same_seed_same_study(tmp_path: Path) -> None:
    runs = []
    for name in ("a.db", "b.db"):
        optimize(OptimizeRequest(gait="pronk", trials=4, storage=str(tmp_path / name), seed=7, backend="fake"))
        runs.append([(t.params, t.value) for t in _study(tmp_path / name, "pronk").get_trials()])
    assert runs[0] == runs[1]


def test_a_study_keeps_its_gait(tmp_path: Path) -> None:
    db = tmp_path / "s.db"
    optimize(OptimizeRequest(gait="trot", trials=1, storage=str(db), study="shared", backend="fake"))
    with pytest.raises(ConfigError, match="optimizes 'trot'"):
        optimize(OptimizeRequest(gait="pronk", trials=1, storage=str(db), study="shared", backend="fake"))


def test_a_study_another_tool_made_is_refused_and_left_as_it_was(tmp_path: Path) -> None:
    """A calibration study (it minimizes its error) or any foreign study is never adopted."""
    db = tmp_path / "s.db"
    url = f"sqlite:///{db}"
    foreign = optuna.create_study(study_name="calib", storage=url, direction="minimize")
    foreign.set_user_attr("bertctl_calibration", "paper")
    foreign.add_trial(optuna.trial.create_trial(params={}, distributions={}, value=0.9))
    optuna.create_study(study_name="theirs", storage=url, direction="maximize").add_trial(
        optuna.trial.create_trial(params={}, distributions={}, value=1.0)
    )
    for name in ("calib", "theirs"):
        with pytest.raises(ConfigError, match=f"study '{name}' was not made by bertctl optimize"):
            optimize(OptimizeRequest(gait="trot", trials=1, storage=str(db), study=name, backend="fake"))
    after = optuna.load_study(study_name="calib", storage=url)
    assert after.user_attrs == {"bertctl_calibration": "paper"} and [t.value for t in after.trials] == [0.9]
    assert len(optuna.load_study(study_name="theirs", storage=url).trials) == 1
    # an empty, untagged study (a crash between creating and tagging it) is still adopted
    optuna.create_study(study_name="empty", storage=url, direction="maximize")
    optimize(OptimizeRequest(gait="trot", trials=1, storage=str(db), study="empty", backend="fake"))
    assert optuna.load_study(study_name="empty", storage=url).user_attrs["bertctl_gait"] == "trot"


def test_parallel_jobs_share_the_study(tmp_path: Path) -> None:
    db = tmp_path / "s.db"
    # spawned workers build their fake robots by name; enough trials that both get some
    summary = optimize(OptimizeRequest(gait="trot", trials=12, storage=str(db), n_jobs=2, backend="fake"))
    states = _states(_study(db))
    assert 12 <= states[TrialState.COMPLETE] <= 13  # a worker's last trial may finish after the 12th
    assert states[TrialState.RUNNING] == 0
    assert summary.complete == states[TrialState.COMPLETE]
    workers = {t.user_attrs["worker"] for t in _study(db).get_trials()}
    assert len(workers) >= 2  # the trials really ran in several processes


# -- bad input ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"trials": 0}, ConfigError, "--trials"),
        ({"sampler": "grid"}, UnknownNameError, "unknown sampler"),
        ({"n_jobs": 0}, ConfigError, "--n-jobs"),
        ({"backend": "robot"}, UnknownNameError, "unknown backend"),
    ],
)
def test_bad_requests_are_refused(kwargs: dict, error: type, message: str) -> None:
    with pytest.raises(error, match=message):
        OptimizeRequest(gait="trot", **{"trials": 3, **kwargs})


def _run(*args: str, timeout: float = 120, **kwargs: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run(bertctl_command(*args), capture_output=True, text=True, timeout=timeout, **kwargs)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["optimize", "trot", "--trials", "0"], "--trials must be at least 1"),
        (["optimize", "gallop", "--trials", "2"], "unknown gait 'gallop'"),
        (["optimize", "trot", "--trials", "2", "--sampler", "grid"], "unknown sampler 'grid'"),
        (
            ["optimize", "trot", "--trials", "2", "--storage", "postgresql+psycopg2://u@127.0.0.1:1/x"],
            "cannot open storage",
        ),
        (["optimize", "trot", "--trials", "2", "--storage", "/nonexistent/dir/s.db"], "does not exist"),
    ],
)
def test_bad_input_exits_2_with_one_line(args: list[str], message: str) -> None:
    proc = _run(*args)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr


def test_a_file_that_is_not_a_database_is_left_alone(tmp_path: Path) -> None:
    notes = tmp_path / "notes.db"
    notes.write_text("my lab notes\n")
    proc = _run("optimize", "trot", "--trials", "2", "--storage", str(notes))
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [f"error: {notes} is not an SQLite database"]
    assert notes.read_text() == "my lab notes\n"
    assert not list(tmp_path.glob("notes.db-*"))


def test_storage_errors_are_storage_errors(tmp_path: Path) -> None:
    with pytest.raises(StorageError):
        optimize(OptimizeRequest(gait="trot", trials=1, storage="sqlite:///:memory:"))


# -- crashes and interrupts --------------------------------------------------------------------
def _wait_for(predicate, timeout_s: float = 90.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError("timed out")


def _running_after(db: Path, finished: int) -> bool:
    try:
        states = _states(_study(db))
    except Exception:
        return False
    return states[TrialState.COMPLETE] >= finished and states[TrialState.RUNNING] == 1


def _episodes(db: Path) -> int:
    """How many evaluation episodes the study holds (0 before the table exists)."""
    import contextlib
    import sqlite3

    try:
        with contextlib.closing(sqlite3.connect(db, timeout=5)) as connection:
            return connection.execute("SELECT count(*) FROM bertctl_episodes").fetchone()[0]
    except sqlite3.Error:
        return 0


def _stop_mid_trial(proc: subprocess.Popen, db: Path, finished: int) -> None:
    """SIGSTOP ``proc`` while it runs a trial (after ``finished`` finished ones). A stopped
    process writes nothing, so what the study shows now is what a kill leaves behind; a fake
    trial lasts milliseconds, so a plain wait-then-kill could fall between two trials."""
    while True:
        _wait_for(lambda: proc.poll() is not None or _running_after(db, finished))
        assert proc.poll() is None, f"optimize ended (exit {proc.returncode}) before its trial {finished + 1}"
        proc.send_signal(signal.SIGSTOP)
        running = [t for t in _study(db).get_trials() if t.state == TrialState.RUNNING]
        if len(running) == 1 and "worker" in running[0].user_attrs:
            return
        proc.send_signal(signal.SIGCONT)


def test_kill_9_mid_trial_loses_nothing_and_the_rerun_completes(tmp_path: Path) -> None:
    db = tmp_path / "s.db"
    # 40 trials of milliseconds each: enough for the poll to catch one running (with 7, a clean-
    # clone CI run once saw the study finish first)
    args = ("optimize", "trot", "--trials", "40", "--storage", str(db), "--backend", "fake")
    proc = subprocess.Popen(bertctl_command(*args), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _stop_mid_trial(proc, db, 3)
    proc.kill()
    proc.wait()
    before = {t.number: (t.value, t.params) for t in _study(db).get_trials() if t.state == TrialState.COMPLETE}
    killed = [t.number for t in _study(db).get_trials() if t.state == TrialState.RUNNING]
    assert len(killed) == 1  # the zombie Optuna would leave RUNNING forever
    rerun = _run(*args, "--json")
    assert rerun.returncode == 0, rerun.stderr
    summary = json.loads(rerun.stdout)
    assert summary["reaped_trials"] == killed
    trials = _study(db).get_trials()
    states = Counter(t.state for t in trials)
    assert states[TrialState.RUNNING] == 0 and states[TrialState.COMPLETE] == 40
    assert {t.number: (t.value, t.params) for t in trials if t.number in before} == before
    assert trials[killed[0]].state == TrialState.FAIL
    retried = [t for t in trials if t.system_attrs.get("failed_trial") == killed[0]]
    assert len(retried) == 1 and retried[0].state == TrialState.COMPLETE
    assert retried[0].params == trials[killed[0]].params  # its parameters were tried again


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_exits_130_with_a_consistent_study(tmp_path: Path, sig: signal.Signals) -> None:
    db = tmp_path / "s.db"
    proc = subprocess.Popen(
        bertctl_command("optimize", "trot", "--trials", "50", "--storage", str(db), "--backend", "fake"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # A shell without job control starts background jobs with SIGINT ignored, and children
        # inherit that (Python then installs no KeyboardInterrupt handler): give the command the
        # default disposition a user's terminal gives it, however pytest itself was started.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    _wait_for(lambda: _running_after(db, 2))
    before = {t.number: t.value for t in _study(db).get_trials() if t.state == TrialState.COMPLETE}
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "finished trials are stored" in err
    trials = _study(db).get_trials()
    assert Counter(t.state for t in trials)[TrialState.RUNNING] == 0
    assert {t.number: t.value for t in trials if t.number in before} == before


# -- several processes on one study -------------------------------------------------------------
def _concurrent(url: str, processes: int, trials: int, tmp_path: Path) -> None:
    shared = ("--storage", url, "--study", "shared", "--backend", "fake")
    first = _run("optimize", "trot", "--trials", "1", *shared)  # schema + study
    assert first.returncode == 0, first.stderr
    procs = [
        subprocess.Popen(
            bertctl_command("optimize", "trot", "--trials", str(trials), *shared, "--seed", str(seed)),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for seed in range(processes)
    ]
    errors = [p.communicate(timeout=300)[1] for p in procs]
    assert [p.returncode for p in procs] == [0] * processes, errors
    assert not any("locked" in e for e in errors), errors
    trials_ = _study(url, "shared").get_trials()
    states = Counter(t.state for t in trials_)
    assert trials <= states[TrialState.COMPLETE] <= trials + processes - 1
    assert states[TrialState.RUNNING] == 0 and states[TrialState.WAITING] == 0
    assert len({t.number for t in trials_}) == len(trials_)  # every trial recorded once
    assert sum(bool(t.user_attrs.get("baseline")) for t in trials_) == 1


def test_two_processes_share_one_sqlite_study(tmp_path: Path) -> None:
    _concurrent(f"sqlite:///{tmp_path / 's.db'}", 2, 8, tmp_path)


def test_three_processes_share_one_postgresql_study(postgres_url: str, tmp_path: Path) -> None:
    _concurrent(postgres_url, 3, 9, tmp_path)


def test_a_resumed_study_does_not_repeat_its_random_draws(tmp_path: Path) -> None:
    db = tmp_path / "s.db"
    optimize(OptimizeRequest(gait="trot", trials=3, storage=str(db), sampler="random", backend="fake"))
    optimize(OptimizeRequest(gait="trot", trials=5, storage=str(db), sampler="random", backend="fake"))
    params = [tuple(sorted(t.params.items())) for t in _study(db).get_trials()]
    assert len(set(params)) == len(params) == 5


def test_study_names_are_plain_words() -> None:
    with pytest.raises(ConfigError, match="--study"):
        OptimizeRequest(gait="trot", trials=1, study="../escaped")


def test_a_database_of_something_else_is_left_alone(tmp_path: Path) -> None:
    import sqlite3

    foreign = tmp_path / "lab.db"
    with sqlite3.connect(foreign) as connection:
        connection.execute("create table notes(text)")
    before = foreign.read_bytes()
    with pytest.raises(StorageError, match="something else"):
        optimize(OptimizeRequest(gait="trot", trials=1, storage=str(foreign)))
    assert foreign.read_bytes() == before


def test_a_bare_postgresql_url_uses_the_shipped_driver() -> None:
    from bertctl.study.storage import resolve_storage_url

    assert resolve_storage_url("postgresql://u@db.example/bertctl").startswith("postgresql+psycopg2://")


def test_sigterm_stops_evaluate_with_130(tmp_path: Path) -> None:
    db = tmp_path / "s.db"
    optimize(OptimizeRequest(gait="trot", trials=3, storage=str(db), backend="fake"))
    proc = subprocess.Popen(
        bertctl_command("evaluate", "--storage", str(db), "--top", "2", "--episodes", "200", "--backend", "fake"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    _wait_for(lambda: _episodes(db) >= 1)  # inside the episode loop
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err
