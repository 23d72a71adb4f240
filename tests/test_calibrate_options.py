"""``bertctl calibrate``'s default target file (the trace fit) and two of its options: how a
target combines its seeds (``over_seeds``) and ``--start-from`` (an earlier fit's values as the
first trial)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bertctl.core.calibration_targets import load_targets
from bertctl.core.model import load_model, write_model
from tests.conftest import run_cli
from tests.test_calibrate import TINY, _study, _write


def test_the_default_calibration_fits_the_robots_measurements_and_holds_out_the_experiments() -> None:
    from bertctl.core.paths import project_root

    targets = load_targets(project_root() / "studies" / "calibration" / "paper.toml")
    # the Tables' hand-tuned gaits and the paper's optimized trot, the gait of the robot's trace;
    # no optimized CPG, policy or sweep result: the experiments are the held-out test
    assert {(t.run.gait, t.source) for t in targets.targets} == {
        ("trot", "hand-tuned"),
        ("pronk", "hand-tuned"),
        ("trot", "paper-optimized"),
        ("trot", "trot-optimized-fr-velocity.csv"),
        ("trot", "trot-optimized-footfall.csv"),
    }
    assert {t.run.params_name for t in targets.targets} == {"hand-tuned", "paper-optimized"}
    values = {t.label: t.value for t in targets.targets}
    assert values["trot/paper-optimized speed_mps"] == 0.26  # paper, Table I (CPG optimized)
    assert values["trot/paper-optimized mean_ratio"] == 1.9
    # the trace's targets are the digitized recording's features, not typed-in numbers
    assert values["trot-optimized-fr-velocity fr_hip_cycle_period_s"] == pytest.approx(0.60, abs=0.01)
    assert values["trot-optimized-fr-velocity fr_hip_motor_stance_plateau_radps"] == pytest.approx(2.96, abs=0.05)
    assert values["trot-optimized-footfall fr_duty_factor"] == pytest.approx(0.50, abs=0.01)
    ringing = next(t for t in targets.targets if t.feature == "fr_hip_ringing_frequency_hz")
    assert ringing.over_seeds == "median"
    # three runs (hand-tuned trot and pronk, the optimized trot) serve all 16 targets
    assert len(targets.runs()) == 3
    assert {(p.gait, p.name) for p in targets.nuisance} >= {("trot", "omega_stance_radps")}
    assert targets.model_values({})["cpg_clock_scale"] == 0.9


def test_seeds_combine_by_mean_or_by_the_median_of_those_that_define_the_feature(tmp_path: Path) -> None:
    nan = float("nan")
    mean = load_targets(_write(tmp_path, TINY)).targets[0]
    median = load_targets(
        _write(tmp_path, TINY.replace("scale = 0.01", "scale = 0.01\nover_seeds = 'median'"))
    ).targets[0]
    assert (mean.over_seeds, median.over_seeds) == ("mean", "median")
    assert mean.combine([1.0, 2.0, 6.0]) == 3.0
    assert np.isnan(mean.combine([1.0, nan, 6.0]))  # the mean: one undefined seed leaves it undefined
    assert median.combine([1.0, 2.0, 6.0]) == 2.0
    assert median.combine([nan, 2.0, 6.0]) == 4.0  # the seeds that ring
    assert median.combine([nan, 9.0]) == 9.0  # half of them is enough
    assert np.isnan(median.combine([nan, nan, 6.0]))  # most seeds leave it undefined


def test_start_from_queues_a_models_values_as_the_first_sampled_trial(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    from bertctl.calibrate.calibrator import START_ATTR

    path = _write(tmp_path, TINY)
    start = tmp_path / "earlier.toml"
    earlier = {"spring_damping_nms_per_rad": 0.01, "servo_kp_nm_per_rad": 200.0}
    friction = {f"friction_{leg}": 0.7 for leg in ("fr", "fl", "hr", "hl")}
    write_model(load_model("nominal").with_parameters({**earlier, **friction}), start)
    db = tmp_path / "studies.db"
    args = ["calibrate", str(path), "--storage", str(db), "--trials", "2", "--start-from", str(start)]
    code, _, err = run_cli(capfd, *args)
    assert code == 0, err
    base, first = _study(db).get_trials()
    assert base.params == {"spring_damping_nms_per_rad": 0.0, "servo_kp_nm_per_rad": 150.0, "friction": 0.9}
    assert first.params == {**earlier, "friction": 0.7}
    assert first.user_attrs[START_ATTR] == str(start)
    assert first.state.name == "COMPLETE"
