"""The RL stage as the authors ran it: trot symmetry, 60 Hz control with action repeat 2, rpy in
the observation, the authors' preset as the default, DroQ's critics for RL from scratch, and old
runs' env specs still loading as the env they trained on."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bertctl.core.config import load_gait
from bertctl.core.kinematics import forward_kinematics
from bertctl.errors import ConfigError
from bertctl.rl.env import ResidualCpgEnv, expand_action, observation_size
from bertctl.rl.env_spec import env_kwargs, env_spec, env_spec_of
from bertctl.rl.presets import PRESETS, RlPreset, get_preset
from bertctl.rl.train_request import TrainRequest
from bertctl.robot.trial import TrialSettings
from bertctl.study.schema import RlRun

pytestmark = pytest.mark.sim

SHORT = TrialSettings(duration_s=0.5)
GENERATOR_DT_S = 0.005  # the CPG's 200 Hz


def _trot_env(**kwargs: object) -> ResidualCpgEnv:
    trot = load_gait("trot")
    return ResidualCpgEnv(trot, trot.hand_tuned, settings=SHORT, **kwargs)  # type: ignore[arg-type]


def test_the_trot_policy_moves_the_front_feet_and_the_hind_diagonal_follows() -> None:
    """4 actions (x of FR, FL, then z): the commanded targets put HR at FL's offset and HL at
    FR's, checked through forward kinematics of what the backend was commanded."""
    env = _trot_env(residual_scale_m=(0.004, 0.003))
    assert env.action_space.shape == (4,) and env.symmetry == "trot"
    env.reset(seed=2)
    commanded, cpg_feet = [], []
    send = env.backend.command

    def spy(targets: np.ndarray) -> None:
        commanded.append(np.array(targets))
        cpg_feet.append(env.rollout.generator.foot_targets())
        send(targets)

    env.backend.command = spy
    action = np.array([0.5, -1.0, 0.25, 0.75], dtype=np.float32)  # x_FR, x_FL, z_FR, z_FL
    try:
        env.step(action)
        geometry = env.backend.geometry
    finally:
        env.close()
    assert commanded
    for targets, feet in zip(commanded, cpg_feet, strict=True):
        x, z = forward_kinematics(targets[0::2], targets[1::2], geometry)
        #                                   FR    FL    HR    HL
        np.testing.assert_allclose(x - feet.x_m, 0.004 * np.array([0.5, -1.0, -1.0, 0.5]), atol=1e-9)
        np.testing.assert_allclose(z - feet.z_m, 0.003 * np.array([0.25, 0.75, 0.75, 0.25]), atol=1e-9)


def test_expand_action_mirrors_only_under_trot_symmetry() -> None:
    action = np.arange(4.0)
    np.testing.assert_array_equal(expand_action(action, "trot"), [0, 1, 1, 0, 2, 3, 3, 2])
    eight = np.arange(8.0)
    assert expand_action(eight, "none") is eight
    pronk = ResidualCpgEnv("pronk", load_gait("pronk").hand_tuned, settings=SHORT)
    assert pronk.symmetry == "none" and pronk.action_space.shape == (8,)  # BertPronk-v1: no symmetry
    pronk.close()


@pytest.mark.parametrize(("repeat", "steps"), [(2, 15), (1, 30)])
def test_a_policy_step_advances_the_robot_by_action_repeat_control_periods(repeat: int, steps: int) -> None:
    """At 60 Hz, action repeat 2 (training) is a 30 Hz policy, action repeat 1 (evaluation) a
    60 Hz one: after k steps the backend has run to the first CPG period at or after k x repeat
    control periods, and a 0.5 s episode takes 15 or 30 policy steps."""
    env = _trot_env(action_repeat=repeat)
    env.reset(seed=0)
    advanced: list[float] = []
    advance = env.backend.advance
    env.backend.advance = lambda dt_s: (advanced.append(dt_s), advance(dt_s))[1]
    done, k = False, 0
    try:
        while not done:
            *_, terminated, truncated, info = env.step(np.zeros(4, dtype=np.float32))
            k += 1
            due_s = k * repeat / 60.0
            assert due_s - 1e-9 <= sum(advanced) < due_s + GENERATOR_DT_S
            assert info["time_s"] == pytest.approx(sum(advanced))
            done = terminated or truncated
    finally:
        env.close()
    assert k == steps and env.metadata["render_fps"] == 60.0 / repeat


def test_the_observation_ends_with_the_tracked_roll_pitch_and_yaw() -> None:
    env = _trot_env()
    try:
        obs, _ = env.reset(seed=1)
        for _ in range(3):
            obs, *_ = env.step(env.action_space.sample())
        np.testing.assert_allclose(obs[-3:], env.rollout.tracking[-1].rpy_rad, atol=1e-6)
        assert obs.shape == (observation_size(True),) == (49,)
    finally:
        env.close()
    legacy = _trot_env(observe_rpy=False)
    assert legacy.observation_space.shape == (46,)
    legacy.close()


def test_the_authors_rewards_are_the_envs_terms() -> None:
    """Trot: the speed task's terms add up to the step reward; pronk: the balance task's."""
    env = _trot_env()
    env.reset(seed=0)
    _, reward, *_, info = env.step(np.zeros(4, dtype=np.float32))
    env.close()
    assert set(info["reward_terms"]) == {"distance", "angular_velocity"}
    assert reward == pytest.approx(sum(info["reward_terms"].values()))
    pronk = ResidualCpgEnv("pronk", load_gait("pronk").hand_tuned, settings=SHORT)
    pronk.reset(seed=0)
    _, reward, *_, info = pronk.step(np.zeros(8, dtype=np.float32))
    pronk.close()
    assert set(info["reward_terms"]) == {"angular_velocity", "drift", "z_velocity"}
    assert reward == pytest.approx(sum(info["reward_terms"].values()))


def test_bad_settings_are_config_errors() -> None:
    trot = load_gait("trot")
    for kwargs, message in (
        ({"action_repeat": 0}, "action repeat"),
        ({"action_repeat": 1.5}, "action repeat"),
        ({"symmetry": "bound"}, "symmetry"),
        ({"reward": "distance"}, "reward"),
    ):
        with pytest.raises(ConfigError, match=message):
            ResidualCpgEnv(trot, trot.hand_tuned, **kwargs)  # type: ignore[arg-type]
    env = _trot_env()
    env.reset(seed=0)
    with pytest.raises(ConfigError, match="action of shape"):
        env.step(np.zeros(8, dtype=np.float32))
    env.close()


# -- specs: a new run's, and an old run's --------------------------------------------------------
def test_a_new_runs_spec_trains_at_30_hz_and_evaluates_at_60_hz() -> None:
    params = load_gait("trot").hand_tuned
    request = TrainRequest()
    spec = env_spec(
        gait="trot", cpg=True, params=params, control_hz=request.control_hz,
        residual_scale_m=request.residual_scale_m, pushes=False,
    )  # fmt: skip
    stored = json.loads(json.dumps(spec))["kwargs"]
    assert (stored["symmetry"], stored["reward"], stored["observe_rpy"]) == ("trot", "authors", True)
    assert (stored["control_hz"], stored["action_repeat"], stored["eval_action_repeat"]) == (60.0, 2, 1)
    assert stored["residual_scale_m"] == [0.004, 0.004]
    training, evaluation = env_kwargs(stored, training=True), env_kwargs(stored)
    assert training["action_repeat"] == 2 and evaluation["action_repeat"] == 1
    assert {k: v for k, v in training.items() if k != "action_repeat"} == {
        k: v for k, v in evaluation.items() if k != "action_repeat"
    }
    scratch = env_spec(gait="trot", cpg=False, params=None, control_hz=60.0, residual_scale_m=0.004, pushes=False)
    assert scratch["kwargs"]["symmetry"] == "none"  # RL from scratch gets no gait prior


def _older_spec() -> dict:
    """A spec as bertctl stored it before the authors' setting (and before robot models)."""
    spec = env_spec(
        gait="trot", cpg=True, params=load_gait("trot").hand_tuned, control_hz=30.0, residual_scale_m=0.02,
        pushes=False,
    )  # fmt: skip
    new_keys = ("model", "rigid", "symmetry", "action_repeat", "eval_action_repeat", "reward", "observe_rpy")
    return {k: v for k, v in json.loads(json.dumps(spec["kwargs"])).items() if k not in new_keys}


@pytest.mark.parametrize("training", [True, False])
def test_an_old_spec_still_builds_the_env_it_trained_on(training: bool) -> None:
    kwargs = env_kwargs(_older_spec(), training=training)
    assert (kwargs["symmetry"], kwargs["action_repeat"], kwargs["reward"], kwargs["observe_rpy"]) == (
        "none", 1, "objective", False,
    )  # fmt: skip
    env = ResidualCpgEnv(**{**kwargs, "settings": SHORT})
    try:
        assert env.action_space.shape == (8,) and env.observation_space.shape == (46,)
        env.reset(seed=0)
        steps, done = 0, False
        while not done:
            *_, terminated, truncated, info = env.step(np.zeros(8, dtype=np.float32))
            steps, done = steps + 1, terminated or truncated
    finally:
        env.close()
    assert steps == 15 and set(info["reward_terms"]) == {"forward_velocity"}  # 30 Hz, x_dot


def test_a_run_stored_before_env_specs_gets_the_legacy_env() -> None:
    run = RlRun(
        gait="trot", kind="residual", cpg_params_json=json.dumps(load_gait("trot").hand_tuned.as_dict()),
        config_json=json.dumps({"control_hz": 30.0, "residual_scale_m": 0.02, "pushes": False}),
    )  # fmt: skip
    stored = env_spec_of(run)["kwargs"]
    assert (stored["symmetry"], stored["action_repeat"], stored["eval_action_repeat"]) == ("none", 1, 1)
    assert (stored["reward"], stored["observe_rpy"], stored["control_hz"]) == ("objective", False, 30.0)


# -- presets -----------------------------------------------------------------------------------
def test_the_authors_preset_is_the_zoos_bert_entry_and_train_residuals_default() -> None:
    authors = get_preset("authors")
    kwargs = authors.tqc_kwargs()
    assert TrainRequest().preset_name == "authors" and TrainRequest(kind="scratch").preset_name == "scratch"
    assert (kwargs["learning_starts"], kwargs["use_sde"], kwargs["use_sde_at_warmup"], kwargs["sde_sample_freq"]) == (
        1_200, True, True, 4,
    )  # fmt: skip
    assert kwargs["policy_kwargs"] == {"log_std_init": -3.0, "net_arch": [256, 256]}
    assert authors.zero_init_policy and authors.policy() == "MlpPolicy"
    assert (kwargs["learning_rate"], kwargs["gamma"], kwargs["tau"], kwargs["batch_size"]) == (7.3e-4, 0.98, 0.02, 256)
    assert {"zoo", "zoo-residual"} <= set(PRESETS)  # today's presets stay, to be reported beside it


def test_the_authors_preset_starts_as_the_cpg_alone() -> None:
    """A new learner of the preset (as make_learner builds it) acts with zero offsets."""
    from bertctl.rl.run_setup import make_learner

    env = _trot_env()
    obs, _ = env.reset(seed=0)
    try:
        run = RlRun(seed=0, tensorboard_dir=None)
        model = make_learner(run, env, _small(get_preset("authors")), "cpu", resume=False)
        action, _ = model.predict(obs, deterministic=True)
    finally:
        env.close()
    assert action.shape == (4,) and np.all(action == 0.0)


def _small(preset: RlPreset) -> RlPreset:
    """The preset with a replay buffer small enough for a test."""
    from dataclasses import replace

    return replace(preset, buffer_size=1_000)


def test_the_scratch_preset_has_droqs_critics_and_they_survive_a_save(tmp_path: Path) -> None:
    """Dropout and layer norm after each hidden layer of every critic, acting only in training
    mode; the saved model loads back with them (bertctl.rl.checkpoint.load_model)."""
    import torch
    from sb3_contrib import TQC
    from torch import nn

    from bertctl.rl.checkpoint import load_model

    scratch = _small(get_preset("scratch"))
    env = ResidualCpgEnv("trot", cpg=False, settings=SHORT)
    try:
        model = TQC(scratch.policy(), env, seed=0, device="cpu", **scratch.tqc_kwargs())
        model.learn(total_timesteps=8)
        path = tmp_path / "model.zip"
        model.save(path)
        loaded = load_model(path, "the test's model", "none", fits=env, device="cpu")
    finally:
        env.close()
    for critic in (model.critic, loaded.critic, loaded.critic_target):
        for network in critic.q_networks:
            kinds = [type(m) for m in network]
            assert kinds.count(nn.LayerNorm) == 2 and sum(isinstance(m, nn.Dropout) for m in network) == 2
    assert not any(isinstance(m, (nn.Dropout, nn.LayerNorm)) for m in loaded.actor.modules())
    obs = np.zeros((64, *env.observation_space.shape), dtype=np.float32)
    inputs = torch.as_tensor(obs), torch.zeros((64, 8))
    loaded.critic.set_training_mode(False)
    assert torch.equal(loaded.critic(*inputs), loaded.critic(*inputs))  # no dropout when acting
    loaded.critic.set_training_mode(True)
    assert not torch.equal(loaded.critic(*inputs), loaded.critic(*inputs))  # dropout in training
