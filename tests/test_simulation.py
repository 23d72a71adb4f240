"""Simulation tests: what issue 'Elastic bert in simulation' asks the model to show.

Every figure here comes from running the PyBullet model; nothing is a stored constant.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import replace

import numpy as np
import pytest

from bertctl.core.actuator import ActuatorParams, urdf_torques_from_paper
from bertctl.core.config import GaitConfig
from bertctl.core.noise import NoiseSettings
from bertctl.errors import ConfigError, ModelError
from bertctl.robot.pybullet_model import TO_PAPER as _TO_PAPER
from bertctl.robot.pybullet_sim import PyBulletSim, SimSettings
from bertctl.robot.trial import TrialResult, TrialSettings, run_trial, save_trajectory

pytestmark = pytest.mark.sim
SEEDS = range(5)


def _trial(gait: GaitConfig, backend: PyBulletSim, seed: int = 0, **kwargs: object) -> TrialResult:
    params = kwargs.pop("params", gait.hand_tuned)
    return run_trial(gait, params, backend, seed=seed, **kwargs)  # type: ignore[arg-type]


# -- the hand-tuned gaits ------------------------------------------------------------------
@pytest.mark.parametrize("seed", SEEDS)
def test_hand_tuned_trot_moves_forward_without_falling(sim: PyBulletSim, trot: GaitConfig, seed: int) -> None:
    result = _trial(trot, sim, seed)
    assert result.termination == "timeout"
    assert not result.fell
    assert result.duration_s == pytest.approx(5.0)
    assert result.speed_mps >= 0.08


def _phase_at(signal: np.ndarray, time_s: np.ndarray, frequency_hz: float) -> complex:
    centred = signal - signal.mean()
    return complex(np.sum(centred * np.exp(-2j * math.pi * frequency_hz * time_s)))


# The default model (the trace fit) trots with its diagonals alternating, and so does the first
# calibration (calibrated-tables) on the hand-tuned trot the trace fit identified; on the guessed
# one (hand-tuned-guessed) the first calibration's trot shuffled (three feet off the ground 1-2% of
# the time; docs/model.md, "The first calibration").
_TROT_MODELS = ["nominal", "calibrated", "calibrated-tables"]


@pytest.fixture(scope="module", params=["nominal", "calibrated"])
def footfall_sim(request: pytest.FixtureRequest) -> Iterator[PyBulletSim]:
    backend = PyBulletSim(model=request.param)
    yield backend
    backend.close()


@pytest.mark.parametrize("model", _TROT_MODELS)
def test_hand_tuned_trot_alternates_diagonal_pairs(model: str, trot: GaitConfig) -> None:
    """From foot contacts: FR with HL and FL with HR in phase, the two diagonals half a cycle apart."""
    sim = PyBulletSim(model=model)
    try:
        result = _trial(trot, sim, seed=0, record=True)
    finally:
        sim.close()
    traj = result.trajectory
    assert traj is not None
    keep = traj["time_s"] > 1.0  # after the oscillators have converged
    contacts = traj["foot_contacts"][keep].astype(float)
    time_s = traj["time_s"][keep]
    # on the robot's clock: the loop runs the CPG at cpg_clock_scale
    cycle_s = (trot.hand_tuned.swing_duration_s + trot.hand_tuned.stance_duration_s) / sim.cpg_clock_scale
    fr, fl, hr, hl = (_phase_at(contacts[:, i], time_s, 1.0 / cycle_s) for i in range(4))
    assert min(abs(fr), abs(fl), abs(hr), abs(hl)) > 0.05 * len(time_s)  # every foot really lifts
    assert abs(np.angle(fr / hl)) < math.pi / 4
    assert abs(np.angle(fl / hr)) < math.pi / 4
    assert abs(abs(np.angle(fr / fl)) - math.pi) < math.pi / 4


def test_hand_tuned_pronk_jumps_with_all_feet_together(footfall_sim: PyBulletSim, pronk: GaitConfig) -> None:
    sim = footfall_sim
    falls = 0
    for seed in SEEDS:
        result = _trial(pronk, sim, seed, record=True)
        falls += result.fell
        traj = result.trajectory
        assert traj is not None
        assert result.max_height_gain_m >= 0.03
        airborne = ~traj["foot_contacts"].any(axis=1)
        flights = np.count_nonzero(np.diff(airborne.astype(int)) == 1)
        assert flights >= 5, f"seed {seed}: {flights} flight phases with all four feet off the ground"
        assert airborne.mean() >= 0.1
    assert falls <= 1


# -- the actuators -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def clamp_sim() -> Iterator[PyBulletSim]:
    """A model whose motor velocity is clamped at the cap (``velocity_limit = "clamp"``, the model
    file's default; the default model's torque-speed motor caps the commanded motion instead)."""
    backend = PyBulletSim(model="calibrated-tables")
    assert backend.actuator.velocity_limit == "clamp"
    yield backend
    backend.close()


def test_motor_velocity_never_exceeds_the_cap(clamp_sim: PyBulletSim, trot: GaitConfig, pronk: GaitConfig) -> None:
    sim = clamp_sim
    cap = sim.actuator.max_motor_velocity_radps
    fast = replace(pronk.hand_tuned, omega_swing_radps=60.0, omega_stance_radps=60.0, ground_clearance_m=0.08)
    for gait, params in ((trot, trot.hand_tuned), (pronk, pronk.hand_tuned), (pronk, fast)):
        result = _trial(gait, sim, params=params, record=True)
        assert result.max_motor_velocity_radps <= cap + 1e-12
        assert np.abs(result.trajectory["motor_velocity_radps"]).max() <= cap + 1e-12
        # the cap binds: the gaits ask for more than the motors may give
        assert result.max_motor_velocity_radps == pytest.approx(cap)


def test_spring_torque_is_applied_every_physics_step(sim: PyBulletSim, trot: GaitConfig) -> None:
    """Every physics step writes k (theta - q), mapped to the URDF joints (minus the joint
    friction), computed from that step's joint reading, to numerical precision."""
    _trial(trot, sim, params=trot.hand_tuned, settings=TrialSettings(duration_s=0.5))
    client = sim._client
    reads: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    theta_dot_before: list[np.ndarray] = []
    writes: list[np.ndarray] = []
    real_read, real_write = client.getJointStates, client.setJointMotorControlArray

    def read(*args: object, **kwargs: object) -> list:
        states = real_read(*args, **kwargs)
        reads.append((np.array([s[0] for s in states]), np.array([s[1] for s in states]), theta_before))
        return states

    def write(*args: object, **kwargs: object) -> None:
        writes.append(np.array(kwargs["forces"]))
        real_write(*args, **kwargs)

    client.getJointStates, client.setJointMotorControlArray = read, write
    try:
        for _ in range(50):  # one step at a time: the motor state is written back after each call
            theta_before = sim._theta.copy()
            theta_dot_before.append(sim._theta_dot.copy())
            sim._run_physics(1, track=False)
    finally:
        del client.getJointStates, client.setJointMotorControlArray
    assert len(reads) == len(writes) == 50
    # each joint's own spring: the trial's per-leg variation scales the model's k; plus its damper
    k, friction = np.asarray(sim._stiffness), sim.actuator.joint_damping_nms_per_rad
    c = sim.actuator.spring_damping_nms_per_rad
    for (q_urdf, qd_urdf, theta), theta_dot, forces in zip(reads, theta_dot_before, writes, strict=True):
        spring = k * (theta - _TO_PAPER @ q_urdf) + c * (theta_dot - _TO_PAPER @ qd_urdf)
        expected = urdf_torques_from_paper(spring) - friction * qd_urdf
        np.testing.assert_allclose(forces, expected, rtol=0, atol=1e-12)
    sim.advance(0.005)
    sensors = sim.sensors()
    states = client.getJointStates(sim._robot, sim._joint_ids)
    q_now, qd_now = (_TO_PAPER @ np.array([s[i] for s in states]) for i in (0, 1))
    spring_now = k * (sensors.motor_position_rad - q_now) + c * (sensors.motor_velocity_radps - qd_now)
    np.testing.assert_allclose(sensors.spring_torque_nm, spring_now, atol=1e-12)


def test_rigid_actuators_give_a_ratio_near_one(pronk: GaitConfig) -> None:
    """Issue 11: the rigid ablation scores R <= 1.1 under eq. ratio's signed peaks."""
    rigid = PyBulletSim(actuator=ActuatorParams(rigid=True))
    try:
        ratios = [_trial(pronk, rigid, seed).mean_ratio for seed in range(3)]
    finally:
        rigid.close()
    assert all(0.9 <= r <= 1.1 for r in ratios), ratios


def test_rigid_trot_ratio_near_one(trot: GaitConfig) -> None:
    """Issue 11: the same for the trot, whose foot impacts made the joints slip past their motors
    while the solver ran PyBullet's default 50 iterations (R 1.10-1.16; RIGID_SOLVER_ITERATIONS)."""
    rigid = PyBulletSim(actuator=ActuatorParams(rigid=True))
    try:
        ratios = [_trial(trot, rigid, seed).mean_ratio for seed in range(3)]
    finally:
        rigid.close()
    assert all(0.9 <= r <= 1.1 for r in ratios), ratios


def test_soft_springs_let_the_pronk_joints_outrun_the_motors(sim: PyBulletSim, pronk: GaitConfig) -> None:
    assert sim.actuator.stiffness_nm_per_rad == 2.75
    assert _trial(pronk, sim).mean_ratio > 1.5


def test_springs_hold_the_robot_standing(sim: PyBulletSim, trot: GaitConfig) -> None:
    still = replace(trot.hand_tuned, step_length_m=0.0, ground_clearance_m=0.0, ground_penetration_m=0.0)
    for seed in range(3):
        result = _trial(trot, sim, seed, params=still, record=True)
        height = result.trajectory["tracking_position_m"][:, 2]
        assert result.termination == "timeout"
        assert np.abs(height - height[0]).max() <= 0.01


def test_physics_step_is_checked_against_the_springs() -> None:
    sim = PyBulletSim()
    try:
        assert sim.dt_s * sim.spring_frequency_radps < 0.5
    finally:
        sim.close()
    with pytest.raises(ConfigError, match="too coarse"):
        PyBulletSim(SimSettings(physics_hz=200.0))
    with pytest.raises(ConfigError, match="too coarse"):
        PyBulletSim(actuator=ActuatorParams(stiffness_nm_per_rad=300.0))


# -- noise and reproducibility -------------------------------------------------------------
def _metrics(result: TrialResult) -> dict[str, object]:
    data = result.as_dict()
    data.pop("wall_s")
    return data


def test_same_seed_same_metrics_in_one_process(sim: PyBulletSim, trot: GaitConfig) -> None:
    first = _metrics(_trial(trot, sim, seed=11))
    _trial(trot, sim, seed=12)
    assert _metrics(_trial(trot, sim, seed=11)) == first


def test_different_seeds_differ_while_noise_is_on(sim: PyBulletSim, trot: GaitConfig) -> None:
    a, b = _trial(trot, sim, seed=1), _trial(trot, sim, seed=2)
    assert a.speed_mps != b.speed_mps
    assert a.mean_ratio != b.mean_ratio


def test_deterministic_trials_ignore_the_seed(sim: PyBulletSim, trot: GaitConfig) -> None:
    off = NoiseSettings.off()
    a, b = _trial(trot, sim, seed=1, noise=off), _trial(trot, sim, seed=2, noise=off)
    assert a.deterministic
    assert {**_metrics(a), "seed": 0} == {**_metrics(b), "seed": 0}


def _simulate_json(*args: str) -> dict[str, object]:
    out = subprocess.run(
        [sys.executable, "-m", "bertctl", "simulate", *args, "--json"],
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    return json.loads(out.stdout)


def test_same_seed_same_metrics_across_processes() -> None:
    first, second = _simulate_json("trot", "--seed", "5"), _simulate_json("trot", "--seed", "5")
    first.pop("wall_s")
    second.pop("wall_s")
    assert first == second


# -- trial rules ---------------------------------------------------------------------------
def test_trial_ends_when_the_robot_leaves_the_treadmill(trot: GaitConfig) -> None:
    near_edge = PyBulletSim(SimSettings(start_x_m=1.45))
    try:
        result = _trial(trot, near_edge)
    finally:
        near_edge.close()
    assert result.termination == "left_area"
    assert result.duration_s < 5.0


def test_trial_ends_on_a_fall(sim: PyBulletSim, pronk: GaitConfig) -> None:
    result = _trial(pronk, sim, settings=TrialSettings(max_tilt_rad=0.02))
    assert result.termination == "fell"
    assert result.fell
    assert result.duration_s < 5.0


def test_trial_duration_follows_the_setting(sim: PyBulletSim, trot: GaitConfig) -> None:
    assert _trial(trot, sim, settings=TrialSettings(duration_s=1.0)).duration_s == pytest.approx(1.0)


def test_saved_trajectory_holds_the_time_series(sim: PyBulletSim, pronk: GaitConfig, tmp_path) -> None:
    result = _trial(pronk, sim, record=True, settings=TrialSettings(duration_s=1.0))
    path = save_trajectory(result, tmp_path / "pronk.npz")
    with np.load(path) as data:
        for key in (
            "time_s",
            "joint_position_rad",
            "joint_velocity_radps",
            "motor_position_rad",
            "motor_velocity_radps",
            "spring_torque_nm",
            "base_position_m",
            "base_rpy_rad",
            "foot_contacts",
            "cpg_phi_rad",
            "cpg_rho",
            "spring_potential_j",
            "gravitational_j",
            "kinetic_j",
        ):
            assert key in data.files, key
        assert data["joint_position_rad"].shape == (len(data["time_s"]), 8)
        assert json.loads(str(data["metrics_json"]))["gait"] == "pronk"
    assert not list(tmp_path.glob("*.tmp*"))


def test_a_missing_or_broken_urdf_is_a_model_error(tmp_path) -> None:
    with pytest.raises(ModelError, match="not found"):
        PyBulletSim(SimSettings(urdf_path=tmp_path / "nope.urdf"))
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot><link name='x'>")
    with pytest.raises(ModelError):
        PyBulletSim(SimSettings(urdf_path=broken))


def test_the_model_places_the_hips_and_narrow_hips_tip_the_pronk_over(pronk: GaitConfig) -> None:
    """``hip_half_width_m`` moves the simulated hips; the open-loop pronk's roll stability hangs
    on it (docs/model.md): legs 5 cm off the centre line let it roll over, 9 cm keep it up."""
    from bertctl.core.model import load_model

    for width_m, termination in ((0.09, "timeout"), (0.05, "fell")):
        sim = PyBulletSim(model=replace(load_model(), hip_half_width_m=width_m))
        try:
            hips_y = [sim._client.getJointInfo(sim._robot, j)[14][1] for j in sim._joint_ids[0::2]]
            assert sorted(hips_y) == pytest.approx([-width_m, -width_m, width_m, width_m])
            assert _trial(pronk, sim, seed=0).termination == termination
        finally:
            sim.close()


def test_pushes_are_a_capability_a_backend_declares(trot: GaitConfig) -> None:
    """The PyBullet model declares pushes; a backend that does not is refused one up front."""
    from bertctl.core.kinematics import LegGeometry
    from bertctl.core.push import PushSettings
    from bertctl.robot.backend import supports_push

    class NoPushes:
        name, geometry = "stub", LegGeometry()

        def push(self, force_n: object, duration_s: float) -> None:  # a method alone declares nothing
            raise AssertionError("never called")

    assert PyBulletSim.supports_push is True and not supports_push(NoPushes())
    with pytest.raises(ConfigError, match="the stub backend cannot apply pushes"):
        run_trial(trot, trot.hand_tuned, NoPushes(), seed=0, push=PushSettings())  # type: ignore[arg-type]


def test_a_rough_floor_changes_the_trial_and_a_flat_one_comes_back(sim: PyBulletSim, trot: GaitConfig) -> None:
    """Bumps (NoiseSettings.floor_roughness_m) are redrawn per trial from its seed: the same seed
    gives the same rough trial, and a flat trial after rough ones is the flat trial of before."""
    from bertctl.core.noise import NoiseSettings

    short = TrialSettings(duration_s=1.0)
    flat = _metrics(_trial(trot, sim, 2, settings=short))
    rough = NoiseSettings(floor_roughness_m=0.003)
    first = _metrics(_trial(trot, sim, 2, settings=short, noise=rough))
    again = _metrics(_trial(trot, sim, 2, settings=short, noise=rough))
    assert first == again and first != flat
    assert _metrics(_trial(trot, sim, 2, settings=short)) == flat
