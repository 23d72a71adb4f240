"""Eq. ratio after the gait's first cycle (the steady-state R) beside the whole trial's: its
definition on a scripted trajectory with a known answer, the whole-trial R unchanged by it, and
both in simulate's output, the stored episodes, the report and the results JSON, also for a study
stored before the steady R existed."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import sqlalchemy as sa
from rich.console import Console
from sqlalchemy.orm import Session

from bertctl.cli.summaries import evaluation_table
from bertctl.core.config import GaitConfig
from bertctl.core.metrics import first_cycle_s
from bertctl.core.noise import NoiseSettings
from bertctl.core.sensors import TrackingSample
from bertctl.optimize.evaluation import EvaluateRequest, evaluate
from bertctl.optimize.optimizer import OptimizeRequest, optimize
from bertctl.report.build import ReportRequest, build_report
from bertctl.robot.fake_backend import FakeBackend
from bertctl.robot.rollout import TrialSettings
from bertctl.robot.trial import run_trial
from bertctl.study.schema import Episode
from tests.conftest import run_cli

STEADY_KEYS = ("steady_mean_ratio", "steady_ratio_per_joint", "steady_from_s")


class ScriptedPeaks(FakeBackend):
    """The fake robot, its velocities replaced by a script: ``joint_radps`` and ``motor_radps``
    (the same on every joint) up to ``change_s`` on the trial clock, ``after`` from then on."""

    def __init__(self, first: tuple[float, float], after: tuple[float, float], change_s: float) -> None:
        super().__init__()
        self.first, self.after, self.change_s = first, after, change_s

    def reset(self, noise, standing_targets_rad, start_x_m=None):  # type: ignore[no-untyped-def]
        self.clock_s, self.peaks = 0.0, (np.zeros(8), np.zeros(8))
        return super().reset(noise, standing_targets_rad, start_x_m)

    def advance(self, duration_s: float) -> tuple[TrackingSample, ...]:
        samples = super().advance(duration_s)
        self.clock_s += duration_s
        joint, motor = self.first if self.clock_s <= self.change_s + 1e-9 else self.after
        self.peaks = (np.maximum(self.peaks[0], joint), np.maximum(self.peaks[1], motor))
        return samples

    def peak_velocities(self) -> tuple[np.ndarray, np.ndarray]:
        return self.peaks[0].copy(), self.peaks[1].copy()

    def restart_peaks(self) -> None:
        self.peaks = (np.zeros(8), np.zeros(8))


class NoRestart(FakeBackend):
    """The fake robot as protocol v1's driver is: peaks since the reset only."""

    supports_peak_restart = False


SYMMETRIC = "hand-tuned-guessed"  # the trot's 0.14 s swing and 0.14 s stance: a 0.28 s first cycle


def _run(trot: GaitConfig, backend: FakeBackend, seconds: float = 1.0, seed: int = 0):  # type: ignore[no-untyped-def]
    settings = TrialSettings(duration_s=seconds)
    params = trot.named_params(SYMMETRIC)
    return run_trial(trot, params, backend, seed=seed, noise=NoiseSettings.off(), settings=settings)


def test_the_first_cycle_is_a_swing_and_a_stance_on_the_robots_clock() -> None:
    assert first_cycle_s(0.261, 0.261, 0.9) == pytest.approx(0.58)  # the footfall figure's cycle
    assert first_cycle_s(0.14, 0.14, 1.0) == pytest.approx(0.28)


def test_the_steady_ratio_leaves_out_a_first_cycle_that_differs(trot: GaitConfig) -> None:
    params = trot.named_params(SYMMETRIC)
    cycle_s = first_cycle_s(params.swing_duration_s, params.stance_duration_s, 1.0)
    backend = ScriptedPeaks(first=(20.0, 4.0), after=(6.0, 3.0), change_s=cycle_s)
    result = _run(trot, backend)
    assert result.duration_s == pytest.approx(1.0)
    assert result.mean_ratio == pytest.approx(5.0)  # the first step's peaks: 20 / 4
    assert result.steady_mean_ratio == pytest.approx(2.0)  # steady: 6 / 3
    assert list(result.steady_ratio_per_joint.values()) == [pytest.approx(2.0)] * 8
    assert cycle_s <= result.steady_from_s == pytest.approx(0.28)  # the first 5 ms period ending past it


def test_a_stationary_trial_has_the_same_steady_and_whole_trial_ratio(trot: GaitConfig) -> None:
    result = _run(trot, ScriptedPeaks(first=(6.0, 3.0), after=(6.0, 3.0), change_s=0.0))
    assert result.steady_mean_ratio == result.mean_ratio == pytest.approx(2.0)
    assert result.steady_ratio_per_joint == result.ratio_per_joint


def test_the_whole_trial_ratio_is_what_it_was_without_the_steady_window(trot: GaitConfig) -> None:
    windowed, whole_only = _run(trot, FakeBackend(), seed=4), _run(trot, NoRestart(), seed=4)
    assert windowed.steady_from_s is not None and math.isfinite(windowed.steady_mean_ratio)
    assert whole_only.steady_from_s is None and math.isnan(whole_only.steady_mean_ratio)
    same = {k: v for k, v in windowed.as_dict().items() if k not in (*STEADY_KEYS, "wall_s")}
    assert same == {k: v for k, v in whole_only.as_dict().items() if k not in (*STEADY_KEYS, "wall_s")}
    assert windowed.steady_mean_ratio != windowed.mean_ratio  # the fake's first step is not its gait


def test_a_trial_that_ends_within_its_first_cycle_has_no_steady_ratio(trot: GaitConfig) -> None:
    result = _run(trot, FakeBackend(), seconds=0.2)
    assert math.isfinite(result.mean_ratio) and math.isnan(result.steady_mean_ratio)
    assert result.steady_from_s is None


@pytest.mark.sim
def test_simulate_shows_both_ratios(capfd: pytest.CaptureFixture[str]) -> None:
    code, out, err = run_cli(capfd, "simulate", "trot", "--seconds", "1", "--params", SYMMETRIC, "--json")
    assert code == 0, err
    data = json.loads(out)
    assert math.isfinite(data["mean_ratio"]) and math.isfinite(data["steady_mean_ratio"])
    assert data["steady_from_s"] == pytest.approx(0.315)  # (0.14 + 0.14) s / 0.9, in 5 ms periods
    code, out, err = run_cli(capfd, "simulate", "trot", "--seconds", "1")
    assert code == 0, err
    assert "mean ratio R" in out and "steady ratio R (after cycle 1)" in out


@pytest.fixture(scope="module")
def study_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An evaluated trot study on the fake robot."""
    db = tmp_path_factory.mktemp("steady") / "bertctl.db"
    optimize(OptimizeRequest(gait="trot", trials=3, storage=str(db), seed=1, backend="fake"))
    evaluate(EvaluateRequest(storage=str(db), study="trot", top=1, episodes=2, backend="fake"))
    return db


def _arms(out: Path) -> dict:
    return json.loads((out / "trot-rl.json").read_text())["arms"]


def test_the_report_and_results_json_show_the_steady_ratio(study_db: Path, tmp_path: Path) -> None:
    out = tmp_path / "r"
    result = build_report(
        ReportRequest(storage=str(study_db), out=out, formats=("json",), figures=False, results_json=out)
    )
    table = next(t for t in result.tables if t.study == "trot")
    assert table.rows == ["Speed (m/s)", "Mean R", "Steady R"]
    cell = table.cells["Steady R", "CPG hand-tuned"]
    assert cell.estimate is not None and cell.estimate.n == 2 and math.isfinite(cell.estimate.mean)
    paper = table.paper.get(("Steady R", "CPG hand-tuned"))
    assert paper is not None and paper["value"] == table.paper["Mean R", "CPG hand-tuned"]["value"]
    arm = _arms(out)["cpg-hand-tuned"]
    assert arm["steady_mean_ratio"]["n"] == 2 and arm["mean_ratio"]["n"] == 2
    assert arm["steady_mean_ratio"]["mean"] == pytest.approx(cell.estimate.mean)


def test_a_study_stored_before_the_steady_ratio_still_reports(study_db: Path, tmp_path: Path) -> None:
    db = tmp_path / "old.db"
    shutil.copy(study_db, db)
    engine = sa.create_engine(f"sqlite:///{db}")
    with Session(engine) as session, session.begin():  # an episode as the first versions stored it
        for episode in session.scalars(sa.select(Episode)):
            metrics = episode.metrics
            for key in STEADY_KEYS:
                metrics.pop(key)
            episode.metrics_json = json.dumps(metrics)
    engine.dispose()
    out = tmp_path / "r"
    result = build_report(ReportRequest(storage=str(db), out=out, formats=("md",), figures=False, results_json=out))
    table = next(t for t in result.tables if t.study == "trot")
    assert table.cells["Steady R", "CPG hand-tuned"].text() == "—"
    assert table.cells["Mean R", "CPG hand-tuned"].estimate.n == 2  # the whole trial's, as stored
    assert _arms(out)["cpg-hand-tuned"]["steady_mean_ratio"] == {
        "iqm": None, "ci_low": None, "ci_high": None, "mean": None, "mean_ci_low": None, "mean_ci_high": None, "n": 0
    }  # fmt: skip
    request = EvaluateRequest(storage=str(db), study="trot", top=1, episodes=2, top_up=True, backend="fake")
    summary = evaluate(request).as_dict()  # nothing to top up: the stored episodes, summarized
    hand = summary["hand_tuned"]
    assert hand["steady_mean_ratio"]["n"] == 0 and hand["mean_ratio"]["n"] == 2
    console = Console(width=200, record=True)
    console.print(evaluation_table(summary))
    row = next(line for line in console.export_text().splitlines() if "hand-tuned" in line)
    assert row.split("│")[-3].strip() == "—"  # the steady R column, left of the falls


def test_the_trials_listing_shows_both_ratios(study_db: Path, capfd: pytest.CaptureFixture[str]) -> None:
    code, out, err = run_cli(capfd, "trials", "--storage", str(study_db), "--study", "trot", "--json")
    assert code == 0, err
    rows = json.loads(out)
    assert rows and all(math.isfinite(r["mean_ratio"]) and math.isfinite(r["steady_mean_ratio"]) for r in rows)
    code, out, err = run_cli(
        capfd,
        "trials",
        "--storage",
        str(study_db),
        "--study",
        "trot",
        "--columns",
        "number,mean_ratio,steady_mean_ratio",
    )
    assert code == 0 and "steady R" in out, err
