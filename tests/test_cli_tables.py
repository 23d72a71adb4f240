"""Tables that fit: at 80 columns every listing is whole (no cell cut with "…", no line past 80
characters), numbers follow one rule and paths are shortened (issue 13)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from bertctl.cli import output
from bertctl.cli.render import fmt, label, short_path
from tests.conftest import bertctl_command, run_cli

WIDTH = 80


@pytest.fixture
def narrow(monkeypatch: pytest.MonkeyPatch) -> None:
    """Both consoles 80 characters wide, as a terminal with COLUMNS=80."""
    for console in (output.stdout, output.stderr):
        monkeypatch.setattr(console, "_width", WIDTH)


@pytest.fixture(scope="module")
def study_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 10-trial study on the fake robot, and one RL run row (no training) with a long folder."""
    from bertctl.optimize import OptimizeRequest, optimize
    from bertctl.rl import RlRun
    from bertctl.rl.run_table import create_run
    from bertctl.study.storage import opened_storage, resolve_storage_url

    folder = tmp_path_factory.mktemp("a_folder_with_a_rather_long_name_to_make_paths_long")
    db = folder / "tables.db"
    optimize(OptimizeRequest(gait="trot", trials=10, storage=str(db), backend="fake", n_jobs=1, study="trot"))
    url = resolve_storage_url(str(db))
    with opened_storage(url) as storage:
        run = RlRun(
            study_name="trot", kind="residual", gait="trot", label="CPG+RL optimized", cpg_candidate="trial-4",
            preset="cpu-light", seed=0, steps_target=8000,
        )  # fmt: skip
        create_run(storage.engine, url, run, {"cpg_choice": "best"})
    return db


def assert_fits(text: str) -> None:
    assert text.strip()
    assert "…" not in text, text
    too_long = [line for line in text.splitlines() if len(line) > WIDTH]
    assert not too_long, "\n".join(too_long)


@pytest.mark.parametrize(
    "args",
    [
        ("trials", "--study", "trot"),
        ("trials", "--study", "trot", "--wide"),
        ("trials", "--study", "trot", "--top", "3", "--columns", "number,value,step_length_m,reward"),
        ("runs",),
        ("runs", "--wide"),
        ("studies",),
        ("studies", "--wide"),
        ("gaits",),
        ("presets",),
        ("presets", "--wide"),
    ],
)
def test_listings_fit_80_columns(capfd: pytest.CaptureFixture[str], narrow: None, study_db: Path, args: tuple) -> None:
    storage = () if args[0] in ("gaits", "presets") else ("--storage", str(study_db))
    code, out, err = run_cli(capfd, *args, *storage)
    assert code == 0, err
    assert_fits(out)


def test_the_optimize_summary_fits_80_columns(capfd: pytest.CaptureFixture[str], narrow: None, study_db: Path) -> None:
    code, out, err = run_cli(
        capfd, "optimize", "trot", "--trials", "11", "--storage", str(study_db), "--backend", "fake"
    )
    assert code == 0, err
    assert_fits(out)
    assert "tables.db" in out  # the storage path whole, however long (folded, never cut)


def test_trials_show_the_parameters_with_wide(capfd: pytest.CaptureFixture[str], narrow: None, study_db: Path) -> None:
    code, out, _ = run_cli(capfd, "trials", "--storage", str(study_db), "--top", "1")
    assert code == 0
    assert "speed (m/s)" in out and "step length" not in out
    assert out.splitlines()[1].count("┳") + 1 == 7  # number, state, value, speed, R, termination, note
    assert "best trial (one" in out and "best trial: Optuna's best" in out  # the note, and the caption under it
    code, out, _ = run_cli(capfd, "trials", "--storage", str(study_db), "--top", "1", "--wide")
    assert out.splitlines()[1].count("┳") + 1 == 7 + 3 + 5  # and 3 more metrics (steady R one), the 5 parameters


def test_an_unknown_column_is_one_line_and_exit_2(capfd: pytest.CaptureFixture[str], study_db: Path) -> None:
    code, out, err = run_cli(capfd, "trials", "--storage", str(study_db), "--columns", "number,nope")
    assert code == 2 and out == ""
    assert err.strip().splitlines() == [err.strip()] and "unknown column 'nope'" in err


def test_trials_fit_a_real_80_column_terminal(study_db: Path) -> None:
    env = {**os.environ, "COLUMNS": str(WIDTH)}
    proc = subprocess.run(
        bertctl_command("trials", "--storage", str(study_db)), capture_output=True, text=True, env=env, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    assert_fits(proc.stdout)


@pytest.mark.parametrize(
    ("value", "text"),
    [
        (0.24328652, "0.243"),
        (0.2, "0.200"),
        (29.153, "29.2"),
        (0.0081323, "0.00813"),
        (0.99961, "1.00"),
        (1234.56, "1235"),
        (-0.5, "-0.500"),
        (1.2e-5, "1.20e-05"),
        (0.0, "0"),
        (float("nan"), "—"),
        (None, "—"),
        (8000, "8000"),
        ("fell", "fell"),
    ],
)
def test_one_rule_for_numbers(value: object, text: str) -> None:
    assert fmt(value) == text


def test_paths_are_shortened_relative_to_the_working_directory(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.chdir(tmp_path)
    assert short_path(tmp_path / "studies" / "a.db") == "studies/a.db"
    assert short_path(f"sqlite:///{tmp_path / 'b.db'}") == "b.db"
    assert short_path("postgresql+psycopg2://me:secret@db/bertctl") == "postgresql+psycopg2://me:***@db/bertctl"
    assert short_path("/elsewhere/c.db") == "/elsewhere/c.db"


def test_headers_show_units() -> None:
    assert label("step_length_m") == "step length (m)"
    assert label("omega_swing_radps") == "omega swing (rad/s)"
    assert label("speed_mps") == "speed (m/s)"
    assert label("termination") == "termination"
