"""The residual-RL environment: the Gymnasium contract, and a residual that really acts."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from bertctl.env import OBSERVATION_SIZE, ResidualCpgEnv, register_envs
from bertctl.trial import TrialSettings

pytestmark = pytest.mark.sim


@pytest.fixture(params=["trot", "pronk"])
def env(request: pytest.FixtureRequest):
    environment = ResidualCpgEnv(request.param, settings=TrialSettings(duration_s=1.0))
    yield environment
    environment.close()


def test_both_env_checkers_pass(env: ResidualCpgEnv) -> None:
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    gym_check(env, skip_render_check=True)
    sb3_check(env, warn=True)


def test_spaces_and_an_episode_end_as_a_trial_does(env: ResidualCpgEnv) -> None:
    obs, _ = env.reset(seed=0)
    assert obs.shape == (OBSERVATION_SIZE,) and env.action_space.shape == (8,)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(np.zeros(8, dtype=np.float32))
        steps += 1
        assert np.isfinite(reward) and np.all(np.isfinite(obs))
        assert set(info["reward_terms"])
    assert truncated and info["termination"] == "timeout"
    assert steps == 30  # 1 s at 30 Hz


def test_the_residual_changes_what_the_robot_does() -> None:
    """A public PMTG implementation shipped with its residual unused: here it must act."""
    runs = []
    for action in (np.zeros(8), np.full(8, 1.0)):
        env = ResidualCpgEnv("trot", settings=TrialSettings(duration_s=0.5), noise=None)
        env.reset(seed=3)
        for _ in range(10):
            obs, *_ = env.step(action.astype(np.float32))
        runs.append(obs)
        env.close()
    assert not np.allclose(runs[0][:8], runs[1][:8], atol=1e-3)  # the joints went elsewhere


def test_the_same_seed_gives_the_same_episode() -> None:
    rewards = []
    for _ in range(2):
        env = ResidualCpgEnv("pronk", settings=TrialSettings(duration_s=0.3))
        env.reset(seed=5)
        rewards.append([env.step(np.full(8, 0.3, dtype=np.float32))[1] for _ in range(5)])
        env.close()
    assert rewards[0] == rewards[1]


def test_the_envs_are_registered() -> None:
    register_envs()
    env = gym.make("bertctl/ResidualTrot-v0")
    try:
        assert env.reset(seed=0)[0].shape == (OBSERVATION_SIZE,)
    finally:
        env.close()


def test_tqc_with_gsde_trains_on_the_env_for_64_steps() -> None:
    """The paper's learner runs on the env (tiny nets, 64 steps: a smoke test, not a result)."""
    from sb3_contrib import TQC

    env = ResidualCpgEnv("trot", settings=TrialSettings(duration_s=0.5))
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
    assert action.shape == (8,) and np.all(np.abs(action) <= 1.0)
    assert model.num_timesteps == 64
