"""The residual-RL environment: the Gymnasium contract, and a residual that really acts."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from bertctl.core.config import load_gait
from bertctl.rl.env import OBSERVATION_SIZE, ResidualCpgEnv, register_envs
from bertctl.robot.trial import TrialSettings

pytestmark = pytest.mark.sim


@pytest.fixture(params=["trot", "pronk"])
def env(request: pytest.FixtureRequest):
    gait = load_gait(request.param)
    environment = ResidualCpgEnv(gait, params=gait.hand_tuned, settings=TrialSettings(duration_s=1.0))
    yield environment
    environment.close()


def test_both_env_checkers_pass(env: ResidualCpgEnv) -> None:
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    gym_check(env, skip_render_check=True)
    sb3_check(env, warn=True)


def test_spaces_and_an_episode_end_as_a_trial_does(env: ResidualCpgEnv) -> None:
    obs, _ = env.reset(seed=0)
    # the authors' setting: the trot's diagonals share their offsets (4 actions), the pronk's not
    actions = 4 if env.gait.pattern == "trot" else 8
    assert obs.shape == (OBSERVATION_SIZE,) and env.action_space.shape == (actions,)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(np.zeros(actions, dtype=np.float32))
        steps += 1
        assert np.isfinite(reward) and np.all(np.isfinite(obs))
        assert set(info["reward_terms"])
    assert truncated and info["termination"] == "timeout"
    assert steps == 30  # 1 s at 30 Hz: control at 60 Hz, the policy every 2 control periods


def test_the_residual_changes_what_the_robot_does() -> None:
    """A public PMTG implementation shipped with its residual unused: here it must act."""
    runs = []
    for action in (np.zeros(4), np.full(4, 1.0)):
        env = ResidualCpgEnv("trot", load_gait("trot").hand_tuned, settings=TrialSettings(duration_s=0.5), noise=None)
        env.reset(seed=3)
        for _ in range(10):
            obs, *_ = env.step(action.astype(np.float32))
        runs.append(obs)
        env.close()
    assert not np.allclose(runs[0][:8], runs[1][:8], atol=1e-3)  # the joints went elsewhere


def test_the_same_seed_gives_the_same_episode() -> None:
    rewards = []
    for _ in range(2):
        env = ResidualCpgEnv("pronk", load_gait("pronk").hand_tuned, settings=TrialSettings(duration_s=0.3))
        env.reset(seed=5)
        rewards.append([env.step(np.full(8, 0.3, dtype=np.float32))[1] for _ in range(5)])
        env.close()
    assert rewards[0] == rewards[1]


def test_the_envs_are_registered() -> None:
    register_envs()
    env = gym.make("bertctl/ResidualTrot-v0", params=load_gait("trot").hand_tuned)
    try:
        assert env.reset(seed=0)[0].shape == (OBSERVATION_SIZE,)
    finally:
        env.close()


def test_tqc_with_gsde_trains_on_the_env_for_64_steps() -> None:
    """The paper's learner runs on the env (tiny nets, 64 steps: a smoke test, not a result)."""
    from sb3_contrib import TQC

    env = ResidualCpgEnv("trot", load_gait("trot").hand_tuned, settings=TrialSettings(duration_s=0.5))
    try:
        model = TQC(
            "MlpPolicy",
            env,
            use_sde=True,
            learning_starts=32,
            batch_size=16,
            buffer_size=1000,
            policy_kwargs={"net_arch": [16, 16], "log_std_init": -3},
            seed=0,
            device="cpu",
        )
        model.learn(total_timesteps=64)
        action, _ = model.predict(env.reset(seed=1)[0], deterministic=True)
    finally:
        env.close()
    assert action.shape == (4,) and np.all(np.abs(action) <= 1.0)  # the trot's front feet (x, z)
    assert model.num_timesteps == 64


def test_the_action_offsets_the_cpg_foot_targets_by_its_documented_scale() -> None:
    """Eq. cpg_rl: the commanded motor targets put each foot at CPG target + action x scale."""
    from bertctl.core.kinematics import forward_kinematics

    trot = load_gait("trot")
    env = ResidualCpgEnv(
        trot, trot.hand_tuned, settings=TrialSettings(duration_s=0.5), residual_scale_m=(0.02, 0.015), symmetry="none"
    )
    env.reset(seed=2)
    commanded, cpg_feet = [], []
    send = env.backend.command

    def spy(targets: np.ndarray) -> None:
        commanded.append(np.array(targets))
        cpg_feet.append(env.rollout.generator.foot_targets())
        send(targets)

    env.backend.command = spy
    action = np.array([0.5, -1.0, 0.25, 0.0, -0.5, 1.0, 0.0, 0.75], dtype=np.float32)
    try:
        env.step(action)
    finally:
        env.close()
    assert len(commanded) == 7  # 1/30 s of a 200 Hz CPG: 6 or 7 commands
    for targets, feet in zip(commanded, cpg_feet, strict=True):
        x, z = forward_kinematics(targets[0::2], targets[1::2], env.backend.geometry if env.backend else _geometry())
        np.testing.assert_allclose(x - feet.x_m, action[:4] * 0.02, atol=1e-9)
        np.testing.assert_allclose(z - feet.z_m, action[4:] * 0.015, atol=1e-9)


def _geometry():
    from bertctl.core.kinematics import LegGeometry

    return LegGeometry()


def test_scratch_actions_span_the_cpg_workspace() -> None:
    from bertctl.core.gait_generator import ScratchGenerator
    from bertctl.rl.env import SCRATCH_SCALE_M, SCRATCH_Z_RANGE_M

    env = ResidualCpgEnv("trot", cpg=False, settings=TrialSettings(duration_s=0.5))
    env.reset(seed=0)
    g = env.backend.geometry
    generator = env.rollout.generator
    env.close()
    assert isinstance(generator, ScratchGenerator)
    low, high = generator.step(-np.ones(8)), generator.step(np.ones(8))
    np.testing.assert_allclose(low.x_m - g.nominal_foot_x_m, -SCRATCH_SCALE_M)
    np.testing.assert_allclose(high.z_m - g.nominal_foot_z_m, SCRATCH_Z_RANGE_M[1])
    np.testing.assert_allclose(low.z_m - g.nominal_foot_z_m, SCRATCH_Z_RANGE_M[0])


def test_a_push_moves_the_robot_sideways_and_is_the_same_in_env_and_trial(trot) -> None:
    """The same seed draws the same push for a CPG trial and for an env episode."""
    from bertctl.core.push import PushSettings
    from bertctl.robot.pybullet_sim import PyBulletSim
    from bertctl.robot.trial import run_trial

    backend = PyBulletSim()
    try:
        plain = run_trial(trot, trot.hand_tuned, backend, seed=11, record=True)
        pushed = run_trial(trot, trot.hand_tuned, backend, seed=11, record=True, push=PushSettings())
    finally:
        backend.close()
    y_plain = plain.trajectory["base_position_m"][:, 1]
    y_pushed = pushed.trajectory["base_position_m"][:, 1]
    push = pushed.push
    before = plain.trajectory["time_s"] < push["start_s"]
    np.testing.assert_allclose(y_plain[before], y_pushed[before])  # nothing changes before the push
    # 1.5 N s on 3.1 kg: up to 0.48 m/s sideways, less what the feet's friction takes; by the
    # end of the 0.1 s push the trunk has moved in the push's direction
    end = np.searchsorted(plain.trajectory["time_s"], push["start_s"] + push["duration_s"])
    shift = y_pushed[end] - y_plain[end]
    assert np.sign(shift) == np.sign(push["force_n"][1]) and abs(shift) > 0.005
    env = ResidualCpgEnv(trot, trot.hand_tuned, push=PushSettings())
    env.reset(seed=11)
    drawn = env.rollout.drawn_push
    env.close()
    assert drawn.start_s == push["start_s"] and drawn.force_n == tuple(push["force_n"])


def test_a_zero_residual_episode_is_the_trial_it_sits_on(trot) -> None:
    """One episode loop: without noise, the env with zero actions runs exactly ``run_trial``."""
    from bertctl.core.noise import NoiseSettings
    from bertctl.robot.pybullet_sim import PyBulletSim
    from bertctl.robot.trial import run_trial

    settings, noise = TrialSettings(duration_s=1.0), NoiseSettings.off()
    env = ResidualCpgEnv(trot, trot.hand_tuned, settings=settings, noise=noise)
    env.reset(seed=4)
    done = False
    while not done:
        *_, terminated, truncated, _ = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        done = terminated or truncated
    episode = env.episode_result(4)
    env.close()
    backend = PyBulletSim()
    try:
        trial = run_trial(trot, trot.hand_tuned, backend, seed=4, settings=settings, noise=noise)
    finally:
        backend.close()
    assert episode.speed_mps == trial.speed_mps and episode.duration_s == trial.duration_s == 1.0
    assert episode.termination == trial.termination == "timeout" and episode.params == trial.params


def test_the_cpg_generator_adds_the_scaled_action_to_the_cpg() -> None:
    """Eq. cpg_rl in the generator: foot target = CPG step + residual_scale_m * action."""
    from bertctl.core.controller import CpgController
    from bertctl.core.gait_generator import CpgGenerator, ScratchGenerator

    geometry, params = _geometry(), _trot_params()
    plain = CpgController("trot", params, geometry)
    generator = CpgGenerator(CpgController("trot", params, geometry), residual_scale_m=(0.02, 0.01))
    action = np.linspace(-1.0, 1.0, 8)
    for _ in range(3):
        feet, cpg = generator.step(action), plain.step()
    np.testing.assert_allclose(feet.x_m - cpg.x_m, 0.02 * action[:4], atol=1e-12)
    np.testing.assert_allclose(feet.z_m - cpg.z_m, 0.01 * action[4:], atol=1e-12)
    np.testing.assert_array_equal(generator.foot_targets().x_m, cpg.x_m)  # the observation shows the CPG's own
    assert generator.params is params and generator.dt_s == plain.dt_s
    assert set(generator.signals()) == {"cpg_rho", "cpg_phi_rad"}
    generator.reset()
    np.testing.assert_array_equal(generator.step().x_m, CpgController("trot", params, geometry).step().x_m)
    scratch = ScratchGenerator(geometry)
    assert scratch.params is None and scratch.signals() == {} and scratch.dt_s == plain.dt_s
    np.testing.assert_allclose(np.sin(scratch.phase_rad()), -1.0)
    held = scratch.step(action)
    assert scratch.step() is held  # without an action the feet hold still


def _trot_params():
    from bertctl.core.config import load_gait

    return load_gait("trot").hand_tuned


def test_the_trot_step_reward_is_the_forward_velocity_over_the_step() -> None:
    from bertctl.core.rewards import trot_step_reward

    time_s = np.array([0.0, 1 / 60, 2 / 60])
    position_m = np.array([[0.0, 0.0, 0.2], [0.004, 0.1, 0.2], [0.01, -0.1, 0.2]])
    total, terms = trot_step_reward(time_s, position_m)
    assert total == pytest.approx(0.3) and terms == {"forward_velocity": total}
    assert trot_step_reward(time_s[:1], position_m[:1]) == (0.0, {"forward_velocity": 0.0})
