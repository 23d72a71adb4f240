"""The PyBullet world's public knobs, which analyses and benchmarks use instead of the backend's
private handles (``research/model_damping.py``, ``bench/bench_trial.py``), and the settings'
light module."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from bertctl.core.config import GaitConfig
from bertctl.robot.pybullet_sim import PyBulletSim
from bertctl.robot.trial import TrialSettings, run_trial

_SHORT = TrialSettings(duration_s=1.0)


def _pose(sim: PyBulletSim) -> tuple[np.ndarray, np.ndarray]:
    world = sim.world
    position, orientation = world.client.getBasePositionAndOrientation(world.robot_id)
    joints = [s[0] for s in world.client.getJointStates(world.robot_id, world.joint_ids)]
    return np.array([*position, *orientation]), np.array(joints)


def test_the_world_restores_the_state_it_was_built_in(trot: GaitConfig) -> None:
    sim = PyBulletSim()
    try:
        built = _pose(sim)
        run_trial(trot, trot.hand_tuned, sim, seed=0, settings=_SHORT)
        assert not np.array_equal(_pose(sim)[0], built[0])  # the trial moved the robot
        sim.world.restore_initial_state()
        after = _pose(sim)
        np.testing.assert_array_equal(after[0], built[0])
        np.testing.assert_array_equal(after[1], built[1])
    finally:
        sim.close()


def test_dry_joint_friction_changes_the_trial_and_zero_takes_it_away(trot: GaitConfig) -> None:
    sim = PyBulletSim()
    try:
        plain = run_trial(trot, trot.hand_tuned, sim, seed=0, settings=_SHORT)
        sim.world.set_joint_dry_friction(0.2)
        rubbed = run_trial(trot, trot.hand_tuned, sim, seed=0, settings=_SHORT)  # the setting outlives resets
        sim.world.set_joint_dry_friction(0.0)
        again = run_trial(trot, trot.hand_tuned, sim, seed=0, settings=_SHORT)
    finally:
        sim.close()
    assert rubbed.speed_mps != plain.speed_mps
    assert (again.speed_mps, again.mean_ratio) == (plain.speed_mps, plain.mean_ratio)


def test_the_settings_load_without_the_simulator() -> None:
    code = "import sys, bertctl.robot.sim_settings; print('pybullet' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
