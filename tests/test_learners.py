"""The ``learner`` setting (``bertctl.rl.learners``): every learner trains on bertctl's env, saves
a checkpoint (model and replay buffer), resumes from it, and its saved policy is loaded and run
through the normal paths (``checkpoint.load_model``, ``load_run``, ``run_policy_episode``); an
unknown learner is one line, exit 2.

The runs are a few hundred steps of the ``smoke`` preset: they test the plumbing, not learning.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import zipfile
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bertctl.core.config import load_gait
from bertctl.errors import ConfigError, UnknownNameError
from bertctl.rl.checkpoint import load_model, load_replay_buffer, save_checkpoint
from bertctl.rl.learners import (
    DEFAULT_LEARNER,
    LEARNERS,
    LEGACY_LEARNER,
    build_model,
    device_used,
    get_learner,
    learner_of_archive,
    learner_of_config,
)
from bertctl.rl.presets import get_preset
from bertctl.rl.train_request import CONTROL_HZ, RESIDUAL_SCALE_M
from tests.conftest import run_cli

ADVICE = "train it again"
FIRST_STEPS, RESUMED_STEPS = 300, 100


def _spec() -> dict:
    from bertctl.rl.env_spec import env_spec

    trot = load_gait("trot")
    return env_spec(
        gait="trot",
        cpg=True,
        params=trot.hand_tuned,
        control_hz=CONTROL_HZ,
        residual_scale_m=RESIDUAL_SCALE_M,
        pushes=False,
    )


def _env(spec: dict) -> object:
    from bertctl.rl.env_spec import make_spec_env

    return make_spec_env(spec)


# -- pure: names and the preset's mapping -------------------------------------------------------


@pytest.mark.parametrize("name", ["nope", "", "SBX-TQC", "sbx_tqc"])
def test_an_unknown_learner_is_one_line_that_names_the_known_ones(name: str) -> None:
    with pytest.raises(UnknownNameError) as caught:
        get_learner(name)
    message = str(caught.value)
    assert caught.value.exit_code == 2 and "\n" not in message
    assert all(known in message for known in LEARNERS), message


def test_a_run_without_a_learner_was_trained_with_sb3_tqc() -> None:
    assert learner_of_config({}) == LEGACY_LEARNER == "sb3-tqc"
    assert learner_of_config({"learner": "sbx-crossq"}) == "sbx-crossq"
    assert DEFAULT_LEARNER in LEARNERS
    with pytest.raises(UnknownNameError):
        learner_of_config({"learner": "ppo"})


def test_tqc_takes_the_preset_as_it_is_and_crossq_its_own_defaults() -> None:
    zoo = get_preset("zoo")
    assert get_learner("sb3-tqc").kwargs(zoo) == get_learner("sbx-tqc").kwargs(zoo) == zoo.tqc_kwargs()
    for name in ("sbx-crossq", "sb3-crossq"):
        kwargs = get_learner(name).kwargs(zoo)
        assert "tau" not in kwargs and kwargs["learning_rate"] == 1e-3 and kwargs["policy_delay"] == 3
        kept = ("buffer_size", "batch_size", "gamma", "train_freq", "gradient_steps", "learning_starts", "use_sde")
        assert all(kwargs[key] == zoo.tqc_kwargs()[key] for key in kept)
        assert kwargs["policy_kwargs"]["net_arch"] == [400, 300]


def test_only_sb3_tqc_takes_the_droq_policy_class() -> None:
    scratch = get_preset("scratch")
    assert scratch.regularised_critic
    assert get_learner("sb3-tqc").policy(scratch) is scratch.policy()
    assert all(get_learner(name).policy(scratch) == "MlpPolicy" for name in LEARNERS if name != "sb3-tqc")
    sbx = get_learner("sbx-tqc").kwargs(scratch)["policy_kwargs"]
    assert sbx["dropout_rate"] == scratch.critic_dropout and sbx["layer_norm"] is True


def test_the_crossq_scratch_preset_costs_one_update_per_step_not_droqs_ten() -> None:
    """``scratch-crossq`` is RL from scratch at CrossQ's ratio: the budget of a residual run."""
    crossq, droq = get_preset("scratch-crossq"), get_preset("scratch")
    assert crossq.updates_per_step == 1.0 and droq.updates_per_step == 10.0
    assert crossq.net_arch == droq.net_arch == (256, 256)
    assert crossq.learning_starts == droq.learning_starts
    assert not crossq.zero_init_policy  # from scratch: no CPG for a zero output to stand on
    kwargs = get_learner("sbx-crossq").kwargs(crossq)
    assert kwargs["gradient_steps"] / kwargs["train_freq"] == 1.0
    assert kwargs["policy_kwargs"]["net_arch"] == [256, 256] and "tau" not in kwargs


# -- each learner: train, checkpoint, resume, load, evaluate -------------------------------------


@pytest.fixture(autouse=True)
def one_torch_thread() -> Iterator[None]:
    """One torch thread, as training runs with ``--torch-threads 1``: two threads on a shared
    2-core machine are several times slower (docs/performance.md)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _folder(tmp_path: Path, spec: dict, learner: str, model_path: Path) -> Path:
    """A run folder as training writes it (``config.json`` naming the model file and learner)."""
    from bertctl.rl.run_config import versions
    from bertctl.rl.run_folder import CONFIG_FILE

    config = {
        "env": spec,
        "model": model_path.name,
        "cpg_params": spec["kwargs"]["params"],
        "preset": get_preset("smoke").as_dict(),
        "seed": 0,
        "versions": versions(),
        "learner": learner,
    }
    (tmp_path / CONFIG_FILE).write_text(json.dumps(config))
    return tmp_path


@pytest.mark.slow
def _installed(name: str) -> object:
    """``name`` as a test parameter, skipped where its library (SBX: the ``sbx`` extra) is missing."""
    module = LEARNERS[name].module
    missing = importlib.util.find_spec(module) is None
    reason = f"{module} not installed (pip install -e .[sbx])"
    return pytest.param(name, marks=pytest.mark.skipif(missing, reason=reason))


@pytest.mark.parametrize("name", [_installed(n) for n in LEARNERS])
def test_each_learner_trains_checkpoints_resumes_and_its_policy_is_evaluated(name: str, tmp_path: Path) -> None:
    from bertctl.rl import load_run
    from bertctl.rl.policy_eval import run_policy_episode
    from bertctl.study.episodes import EVAL_SEED_BASE

    spec = _spec()
    env = _env(spec)
    try:
        model = build_model(name, env, get_preset("smoke"), seed=0, device="cpu")
        model.learn(total_timesteps=FIRST_STEPS)
        model_path, buffer_path = save_checkpoint(model, tmp_path)
        obs = env.observation_space.sample()
        before = model.predict(obs, deterministic=True)[0]

        resumed = load_model(model_path, "the model", ADVICE, learner=name, env=env, device="cpu")
        load_replay_buffer(resumed, buffer_path, "the buffer", ADVICE)
        assert type(resumed) is type(model) and resumed.num_timesteps == FIRST_STEPS
        assert resumed.replay_buffer.size() == FIRST_STEPS
        np.testing.assert_array_equal(resumed.predict(obs, deterministic=True)[0], before)

        resumed.learn(total_timesteps=RESUMED_STEPS, reset_num_timesteps=False)
        assert resumed.num_timesteps == FIRST_STEPS + RESUMED_STEPS
        assert resumed.replay_buffer.size() == FIRST_STEPS + RESUMED_STEPS
        after = resumed.predict(obs, deterministic=True)[0]
        assert not np.array_equal(after, before)  # the resumed segment's gradient steps changed it
        final_path, _ = save_checkpoint(resumed, tmp_path)
    finally:
        env.close()

    with zipfile.ZipFile(final_path) as archive, open(final_path, "rb") as handle:
        assert "data" in archive.namelist() and learner_of_archive(handle) == name
    with load_run(_folder(tmp_path, spec, name, final_path)) as run:
        assert run.learner == name and run.model.num_timesteps == FIRST_STEPS + RESUMED_STEPS
        np.testing.assert_array_equal(run.model.predict(obs, deterministic=True)[0], after)
        seed = EVAL_SEED_BASE
        first, _ = run.env.unwrapped.reset(seed=seed)
        episode = run_policy_episode(run.model, run.env.unwrapped, first, seed)
    assert episode.episode_steps > 0 and np.isfinite(episode.episode_return)


@pytest.mark.parametrize("name", [_installed(n) for n in LEARNERS])
def test_each_learner_says_where_its_gradient_steps_run(name: str) -> None:
    env = _env(_spec())
    try:
        model = build_model(name, env, get_preset("smoke"), seed=0, device="cpu")
    finally:
        env.close()
    used = device_used(model)
    if get_learner(name).is_jax:
        import jax

        leaf = jax.tree_util.tree_leaves(model.policy.actor_state.params)[0]
        assert used == f"jax-{next(iter(leaf.devices())).platform}"
    else:
        assert used == "cpu" and next(model.policy.parameters()).device.type == "cpu"


def test_a_run_gives_torch_and_jax_one_thread_each_before_jax_starts() -> None:
    code = (
        "import os, sys; os.environ.pop('XLA_FLAGS', None)\n"
        "from bertctl.rl.learners import limit_cpu_threads\n"
        "import torch\n"
        "assert limit_cpu_threads(1) and torch.get_num_threads() == 1\n"
        "assert 'intra_op_parallelism_threads=1' in os.environ['XLA_FLAGS']\n"
        "sys.modules['jax'] = object()  # JAX started: its threads are set, the flag is not touched\n"
        "before = os.environ['XLA_FLAGS']\n"
        "assert not limit_cpu_threads(2) and torch.get_num_threads() == 2 and os.environ['XLA_FLAGS'] == before\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize("name", [_installed(n) for n in LEARNERS])
def test_a_zero_initialised_policy_adds_no_residual(name: str) -> None:
    env = _env(_spec())
    try:
        preset = replace(get_preset("smoke"), zero_init_policy=True)
        model = build_model(name, env, preset, seed=0, device="cpu")
        observations = np.stack([env.observation_space.sample() for _ in range(8)])
        actions, _ = model.predict(observations, deterministic=True)
    finally:
        env.close()
    np.testing.assert_array_equal(actions, np.zeros_like(actions))


@pytest.mark.slow
@pytest.mark.parametrize("name", [DEFAULT_LEARNER, _installed("sbx-tqc")])
def test_a_learner_is_reproducible_from_its_seed(name: str) -> None:
    """Two runs of one learner with one seed on one machine learn the same policy (as SB3's do:
    tests/test_training.py); another seed learns another."""
    env = _env(_spec())
    try:
        obs = np.stack([env.observation_space.sample() for _ in range(4)])
        actions = []
        for seed in (0, 0, 1):
            model = build_model(name, env, get_preset("smoke"), seed=seed, device="cpu")
            model.learn(total_timesteps=160)
            actions.append(model.predict(obs, deterministic=True)[0])
    finally:
        env.close()
    np.testing.assert_array_equal(actions[0], actions[1])
    assert not np.array_equal(actions[0], actions[2])


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("sbx") is None, reason="sbx not installed (pip install -e .[sbx])")
def test_a_model_of_another_learner_is_refused_in_one_line(tmp_path: Path) -> None:
    env = _env(_spec())
    try:
        model = build_model("sbx-tqc", env, get_preset("smoke"), seed=0, device="cpu")
        model.learn(total_timesteps=8)
        path, _ = save_checkpoint(model, tmp_path)
        with pytest.raises(ConfigError) as caught:
            load_model(path, "run 1's model", ADVICE, learner="sb3-tqc", error=ConfigError, env=env)
        loaded = load_model(path, "run 1's model", ADVICE, error=ConfigError, env=env)  # the file says which
    finally:
        env.close()
    message = str(caught.value)
    assert "\n" not in message and message.count(path.name) == 1
    assert "holds a sbx-tqc model, not sb3-tqc's" in message and message.endswith(ADVICE)
    assert type(loaded).__module__.startswith("sbx")


def test_a_bad_learner_option_is_one_line_and_exit_2(capfd: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    from bertctl.rl.train_request import TrainRequest

    if "learner" not in TrainRequest.__dataclass_fields__:
        pytest.skip("--learner is not wired into train-residual yet")
    code, _, err = run_cli(capfd, "train-residual", "--storage", str(tmp_path / "x.db"), "--learner", "nope")
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "unknown learner 'nope'" in err and not (tmp_path / "x.db").exists()
