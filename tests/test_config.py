"""Tests of the study files (studies/*.toml) and their validation."""

import copy
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bertctl.core.config import OBJECTIVES, gait_names, load_gait, parse_gait
from bertctl.core.cpg import CpgState, foot_offsets_m
from bertctl.core.gaits import pattern_names
from bertctl.core.kinematics import LegGeometry
from bertctl.core.paths import studies_dir
from bertctl.errors import ConfigError, UnknownNameError

SOURCE = Path("test.toml")


def trot_data() -> dict[str, Any]:
    """The parsed TOML of studies/trot.toml (a fresh copy each time)."""
    return tomllib.loads((studies_dir() / "trot.toml").read_text(encoding="utf-8"))


def test_trot_hand_tuned_values_are_the_papers() -> None:
    """Trot: swing 0.14 s (omega = pi / 0.14) and step 2.5 cm, the paper's; the stance the paper
    does not give is the calibration's (0.264 s); the guessed set keeps the symmetric 0.14 s."""
    gait = load_gait("trot")
    assert gait.name == "trot"
    assert gait.pattern == "trot"
    assert gait.objective == "forward_speed"
    guessed = gait.named_params("hand-tuned-guessed")
    for params in (gait.hand_tuned, guessed):
        assert params.omega_swing_radps == pytest.approx(math.pi / 0.14, abs=1e-4)
        assert params.swing_duration_s == pytest.approx(0.14, abs=1e-6)
        assert params.step_length_m == pytest.approx(0.025)
    assert gait.hand_tuned.stance_duration_s == pytest.approx(0.264, abs=1e-3)  # identified
    assert guessed.stance_duration_s == pytest.approx(0.14, abs=1e-6)


def test_pronk_hand_tuned_values_are_the_papers() -> None:
    """Pronk: swing 0.18 s, stance 0.15 s, jumping in place (step length 0)."""
    gait = load_gait("pronk")
    assert gait.pattern == "pronk"
    assert gait.objective == "pronk_reward"
    assert gait.hand_tuned.omega_swing_radps == pytest.approx(math.pi / 0.18, abs=1e-4)
    assert gait.hand_tuned.omega_stance_radps == pytest.approx(math.pi / 0.15, abs=1e-4)
    assert gait.hand_tuned.swing_duration_s == pytest.approx(0.18, abs=1e-6)
    assert gait.hand_tuned.stance_duration_s == pytest.approx(0.15, abs=1e-6)
    assert gait.hand_tuned.step_length_m == 0.0


@pytest.mark.parametrize("name", ["trot", "pronk"])
def test_hand_tuned_foot_path_stays_in_reach(name: str) -> None:
    """The hand-tuned foot ellipse around the standing point never leaves the leg's workspace."""
    params = load_gait(name).hand_tuned
    geometry = LegGeometry()
    phases = np.linspace(0.0, 2 * math.pi, 400)
    dx, dz = foot_offsets_m(CpgState(rho=np.ones_like(phases), phi_rad=phases), params)
    distance = np.hypot(geometry.nominal_foot_x_m + dx, geometry.nominal_foot_z_m + dz)
    assert np.all(distance <= geometry.max_reach_m)
    assert np.all(distance >= geometry.min_reach_m)


def test_gait_names_lists_the_study_files() -> None:
    """gait_names() holds every studies/*.toml, trot and pronk included, each a known pattern."""
    names = gait_names()
    assert {"trot", "pronk"} <= set(names)
    for name in names:
        gait = load_gait(name)
        assert gait.pattern in pattern_names()
        assert gait.objective in OBJECTIVES


def test_parse_gait_accepts_the_trot_file() -> None:
    """The unmodified data parses, keeping name and source."""
    gait = parse_gait("mine", trot_data(), SOURCE)
    assert gait.name == "mine"
    assert gait.source == SOURCE
    assert gait.pronk_weights.z_velocity == 10.0


def mutated(path: tuple[str, ...], value: Any = None, delete: bool = False) -> dict[str, Any]:
    """trot data with the entry at ``path`` replaced (or deleted)."""
    data = copy.deepcopy(trot_data())
    table = data
    for key in path[:-1]:
        table = table[key]
    if delete:
        del table[path[-1]]
    else:
        table[path[-1]] = value
    return data


@pytest.mark.parametrize(
    ("path", "value"),
    [
        (("extra",), {"a": 1}),
        (("gait", "speed"), 1.0),
        (("hand_tuned", "stride_m"), 0.02),
        (("objective", "horizon"), 5),
        (("objective", "weights", "pitch"), 1.0),
    ],
)
def test_unknown_tables_and_keys_are_rejected(path: tuple[str, ...], value: Any) -> None:
    """A key bertctl does not know, at any level, is a ConfigError."""
    with pytest.raises(ConfigError):
        parse_gait("trot", mutated(path, value), SOURCE)


@pytest.mark.parametrize(("path", "value"), [(("gait", "pattern"), "gallop"), (("objective", "kind"), "distance")])
def test_unknown_pattern_or_objective_is_unknown_name(path: tuple[str, ...], value: str) -> None:
    """An unknown pattern or objective kind is an UnknownNameError."""
    with pytest.raises(UnknownNameError):
        parse_gait("trot", mutated(path, value), SOURCE)


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("ground_clearance_m", 0.09),
        ("ground_penetration_m", -0.001),
        ("step_length_m", 0.061),
        ("omega_swing_radps", math.pi / 0.04),
        ("omega_stance_radps", math.pi / 1.5),
        ("omega_stance_radps", math.nan),
    ],
)
def test_out_of_range_hand_tuned_values_are_rejected(key: str, value: float) -> None:
    """A hand-tuned value outside its physical range is a ConfigError."""
    with pytest.raises(ConfigError):
        parse_gait("trot", mutated(("hand_tuned", key), value), SOURCE)


@pytest.mark.parametrize(
    "path",
    [
        ("gait",),
        ("gait", "pattern"),
        ("hand_tuned",),
        ("hand_tuned", "step_length_m"),
        ("objective",),
        ("objective", "kind"),
        ("objective", "weights"),
        ("objective", "weights", "drift"),
    ],
)
def test_missing_entries_are_rejected(path: tuple[str, ...]) -> None:
    """A missing table, parameter, objective kind or weight is a ConfigError."""
    with pytest.raises(ConfigError):
        parse_gait("trot", mutated(path, delete=True), SOURCE)


def test_negative_weight_is_rejected() -> None:
    """Reward weights must be >= 0."""
    with pytest.raises(ConfigError):
        parse_gait("trot", mutated(("objective", "weights", "drift"), -5.0), SOURCE)


def test_non_numeric_hand_tuned_value_is_config_error() -> None:
    """step_length_m = "fast" is a ConfigError, not a crash."""
    with pytest.raises(ConfigError):
        parse_gait("trot", mutated(("hand_tuned", "step_length_m"), "fast"), SOURCE)


def test_boolean_hand_tuned_value_is_config_error() -> None:
    """A TOML boolean is not a parameter value."""
    with pytest.raises(ConfigError):
        parse_gait("trot", mutated(("hand_tuned", "ground_penetration_m"), False), SOURCE)


def test_load_gait_from_directory(tmp_path: Path) -> None:
    """load_gait reads <directory>/<name>.toml and records it as the source."""
    (tmp_path / "hop.toml").write_text((studies_dir() / "pronk.toml").read_text(encoding="utf-8"), encoding="utf-8")
    gait = load_gait("hop", directory=tmp_path)
    assert gait.name == "hop"
    assert gait.source == tmp_path / "hop.toml"
    assert gait.hand_tuned == load_gait("pronk").hand_tuned
    assert gait_names(tmp_path) == ["hop"]


def test_broken_toml_is_config_error(tmp_path: Path) -> None:
    """A file that is not valid TOML is a ConfigError (not an UnknownNameError)."""
    (tmp_path / "broken.toml").write_text("[gait\npattern = trot\n", encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_gait("broken", directory=tmp_path)
    assert not isinstance(info.value, UnknownNameError)


def test_non_utf8_file_is_config_error(tmp_path: Path) -> None:
    """A file that is not UTF-8 is a ConfigError."""
    (tmp_path / "latin.toml").write_bytes('[gait]\ndescription = "caf\xe9"\n'.encode("latin-1"))
    with pytest.raises(ConfigError):
        load_gait("latin", directory=tmp_path)


def test_invalid_value_in_file_is_config_error(tmp_path: Path) -> None:
    """An out-of-range value in a file on disk is a ConfigError from load_gait."""
    text = (studies_dir() / "trot.toml").read_text(encoding="utf-8")
    (tmp_path / "fast.toml").write_text(text.replace("step_length_m = 0.025", "step_length_m = 0.5"), encoding="utf-8")
    with pytest.raises(ConfigError):
        load_gait("fast", directory=tmp_path)


@pytest.mark.parametrize("name", ["gallop", "", "../studies/trot", "trot/"])
def test_unknown_gait_name_is_unknown_name_error(name: str, tmp_path: Path) -> None:
    """A name without a study file (or with a path separator) is an UnknownNameError."""
    with pytest.raises(UnknownNameError):
        load_gait(name)
    with pytest.raises(UnknownNameError):
        load_gait(name, directory=tmp_path)


def test_a_gait_starts_where_its_study_file_says() -> None:
    """The pronk jumps in place from the treadmill's centre (studies/pronk.toml); the trot, with no
    start_x_m, from the backend's default near the rear end. Checked on the fake robot."""
    from bertctl.robot.fake_backend import FakeBackend
    from bertctl.robot.trial import run_trial

    pronk, trot = load_gait("pronk"), load_gait("trot")
    assert pronk.start_x_m == 0.0 and trot.start_x_m is None
    backend = FakeBackend()
    starts = {}
    for gait in (pronk, trot):
        result = run_trial(gait, gait.hand_tuned, backend, seed=0, record=True)
        starts[gait.name] = float(np.asarray(result.trajectory["tracking_position_m"])[0, 0])
    assert abs(starts["pronk"]) < 0.02  # the placement noise is +-1 cm
    assert starts["trot"] == pytest.approx(backend.settings.start_x_m, abs=0.02)


@pytest.mark.parametrize("value", ["'0'", "true", "2.0", "-1.5", "nan"])
def test_a_start_off_the_treadmill_is_refused(tmp_path, value: str) -> None:
    text = (studies_dir() / "pronk.toml").read_text().replace("start_x_m = 0.0", f"start_x_m = {value}")
    path = tmp_path / "pronk.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match="start_x_m"):
        parse_gait("pronk", tomllib.loads(text), path)
