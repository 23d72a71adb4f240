"""The off-policy learners a run can train with, behind one ``learner`` setting.

A preset (``bertctl.rl.presets``) is hyper-parameter data; a learner maps it onto one library's
algorithm and builds, loads and names the model:

| learner | library | algorithm | |
|---|---|---|---|
| ``sb3-tqc`` | sb3-contrib (torch) | TQC | what every run before this setting trained with; SB3's own artefacts |
| ``sbx-tqc`` | SBX (``sbx-rl``, JAX) | TQC | the same preset; a rollout's gradient steps in one compiled call |
| ``sbx-crossq`` | SBX (JAX) | CrossQ | no target networks, batch renormalisation (Bhatt et al. 2024) |
| ``sb3-crossq`` | sb3-contrib (torch) | CrossQ | the same, in torch |

TQC takes the preset as it is (``RlPreset.tqc_kwargs``; DroQ's regularised critics, a
``bertctl.rl.droq.DroQPolicy`` in sb3-contrib, are SBX TQC's own ``dropout_rate`` and
``layer_norm``). CrossQ takes the preset's buffer, batch, gamma, ``train_freq`` and
``gradient_steps``, warm-up, entropy and exploration settings, and its own defaults where TQC's
make no sense: no target network (``tau``), its learning rate 1e-3 with Adam's β1 0.5 (the
libraries' CrossQ defaults) and a policy delay of 3. Actor and critic take the preset's
``net_arch``, not the libraries' wide [1024, 1024] critic (the CrossQ paper's 2048 made
smaller): on this 2-core CPU it cost 139 ms per gradient step against 11 ms at [256, 256]
(docs/performance.md), and the CrossQ paper's ablation found [256, 256] enough. The critic is
regularised by batch renormalisation, so a preset's DroQ settings (``critic_dropout``,
``critic_layer_norm``) are not used.

SBX differs from SB3 where the preset asks for gSDE: SBX has no exploration matrix; its
``use_sde`` holds one Gaussian noise sample for ``sde_sample_freq`` steps (or a rollout), and
its actor's log-std is a state-dependent head that starts near 0, so ``log_std_init`` is unused
(as in SB3 without gSDE). ``zero_init_policy`` zeroes the actor's mean layer in every library:
the first deterministic policy adds no residual.

An artefact (``model-<step>.zip``) is SB3's zip format for all four: ``data`` (JSON) and, for
torch, ``policy.pth``; an SBX model's networks are pickled inside ``data``. Load one with its
learner's class (``get_learner(name).algorithm_class().load(file)``) or let
``bertctl.rl.checkpoint.load_model`` find the learner from the file (``learner_of_archive``).

Heavy imports (torch, sb3-contrib, JAX) happen inside the functions that need them.
"""

from __future__ import annotations

import importlib
import json
import os
import sys
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from typing import IO, TYPE_CHECKING, Any

from bertctl import defaults
from bertctl.errors import ConfigError, UnknownNameError
from bertctl.rl.presets import RlPreset

if TYPE_CHECKING:
    import gymnasium as gym

__all__ = [
    "DEFAULT_LEARNER",
    "LEARNERS",
    "LEGACY_LEARNER",
    "Learner",
    "build_model",
    "device_used",
    "get_learner",
    "learner_of_archive",
    "learner_of_config",
    "limit_cpu_threads",
    "limit_xla_threads",
    "zero_policy_output",
]

# CrossQ's own settings (Bhatt et al. 2024, and the SBX/sb3-contrib defaults)
_CROSSQ_LEARNING_RATE = 1e-3
_CROSSQ_POLICY_DELAY = 3
_CROSSQ_ADAM_BETA1 = 0.5


@dataclass(frozen=True)
class Learner:
    """One library's algorithm.

    Attributes:
        name: the setting's value (``sbx-tqc``).
        package: the distribution to install (``sbx-rl``), as pip names it.
        module: the module that exports the algorithm class (``sbx``).
        algorithm: the class's name there (``TQC``).
        policy_modules: the modules of its policy classes, as SB3 records them in an artefact
            (bertctl's DroQ policy is sb3-contrib TQC's).
        description: one line for ``--help`` and the docs.
    """

    name: str
    package: str
    module: str
    algorithm: str
    policy_modules: tuple[str, ...]
    description: str

    @property
    def is_jax(self) -> bool:
        """Whether it runs on JAX (SBX) rather than torch."""
        return self.module == "sbx"

    def algorithm_class(self) -> type:
        """The algorithm class (``sbx.TQC``, ``sb3_contrib.CrossQ``, ...).

        Raises:
            ConfigError: its library is not installed (the message says what to install).
        """
        try:
            return getattr(importlib.import_module(self.module), self.algorithm)
        except ImportError as exc:
            raise ConfigError(
                f"learner {self.name} needs {self.package} ({exc.name or self.module} is not installed): "
                f"pip install {self.package}"
            ) from None

    def policy(self, preset: RlPreset) -> Any:
        """The policy argument for ``preset``: ``"MlpPolicy"``, or sb3-contrib TQC's DroQ policy
        class where the preset regularises its critics (``RlPreset.policy``)."""
        return preset.policy() if self.name == "sb3-tqc" else "MlpPolicy"

    def kwargs(self, preset: RlPreset) -> dict[str, Any]:
        """The algorithm's keyword arguments for ``preset`` (the policy's included)."""
        tqc = preset.tqc_kwargs()
        if self.algorithm == "TQC":
            return tqc  # SBX's TQC policy takes dropout_rate and layer_norm itself
        crossq = {k: v for k, v in tqc.items() if k not in ("tau", "learning_rate", "policy_kwargs")}
        # the preset's nets, not the libraries' [1024, 1024] critic (see the module's docstring)
        policy: dict[str, Any] = {"net_arch": list(preset.net_arch)}
        if not self.is_jax:
            policy["log_std_init"] = preset.log_std_init  # sb3-contrib's CrossQ has gSDE
            policy["optimizer_kwargs"] = {"betas": (_CROSSQ_ADAM_BETA1, 0.999)}
        # SBX's CrossQ sets Adam's b1 to 0.5 itself
        return {
            **crossq,
            "learning_rate": _CROSSQ_LEARNING_RATE,
            "policy_delay": _CROSSQ_POLICY_DELAY,
            "policy_kwargs": policy,
        }


LEARNERS: dict[str, Learner] = {
    learner.name: learner
    for learner in (
        Learner(
            "sb3-tqc",
            "sb3-contrib",
            "sb3_contrib",
            "TQC",
            ("sb3_contrib.tqc.policies", "bertctl.rl.droq"),
            "sb3-contrib's TQC (torch), gSDE: the learner of every run before this setting",
        ),
        Learner(
            "sbx-tqc",
            "sbx-rl",
            "sbx",
            "TQC",
            ("sbx.tqc.policies",),
            "SBX's TQC (JAX): the same preset, about 2x sb3-tqc's env steps/s on a CPU",
        ),
        Learner(
            "sbx-crossq",
            "sbx-rl",
            "sbx",
            "CrossQ",
            ("sbx.crossq.policies",),
            "SBX's CrossQ (JAX): no target networks, batch renormalisation",
        ),
        Learner(
            "sb3-crossq",
            "sb3-contrib",
            "sb3_contrib",
            "CrossQ",
            ("sb3_contrib.crossq.policies",),
            "sb3-contrib's CrossQ (torch)",
        ),
    )
}
# the learner of a run whose configuration names none (stored before the setting existed)
LEGACY_LEARNER = "sb3-tqc"
# bench/bench_learners.py (docs/performance.md) measured the candidates: sbx-tqc runs 2.55x
# sb3-tqc's env steps/s with the authors' preset, and five seeds of each on the optimized trot
# learned the same within their intervals (docs/performance.md, "The same preset on SBX"). It is
# opt-in (pip install -e .[sbx], ~600 MB) and not the authors' library (no gSDE exploration
# matrix): the default stays sb3-contrib's TQC.
DEFAULT_LEARNER = defaults.LEARNER


def get_learner(name: str) -> Learner:
    """The learner called ``name``.

    Raises:
        UnknownNameError: no such learner (one line, exit 2).
    """
    try:
        return LEARNERS[name]
    except (KeyError, TypeError):
        raise UnknownNameError(f"unknown learner {name!r}; known: {', '.join(LEARNERS)}") from None


def learner_of_config(config: Mapping[str, Any]) -> str:
    """The learner a run's configuration names (``LEGACY_LEARNER`` for one stored before bertctl
    stored it).

    Raises:
        UnknownNameError: a learner this bertctl does not know.
    """
    return get_learner(config.get("learner") or LEGACY_LEARNER).name


def build_model(
    name: str,
    env: gym.Env,
    preset: RlPreset,
    *,
    seed: int,
    device: str = "auto",
    tensorboard_log: str | None = None,
) -> Any:
    """A new model of learner ``name`` on ``env`` with ``preset``'s settings, seeded with ``seed``
    (its actor's mean layer zeroed where the preset says ``zero_init_policy``).

    Raises:
        UnknownNameError: no such learner.
        ConfigError: its library is not installed.
    """
    learner = get_learner(name)
    cls = learner.algorithm_class()
    model = cls(
        learner.policy(preset),
        env,
        seed=seed,
        device=device,
        tensorboard_log=tensorboard_log,
        verbose=0,
        **learner.kwargs(preset),
    )
    if preset.zero_init_policy:
        zero_policy_output(model)
    return model


def limit_cpu_threads(threads: int) -> bool:
    """Give torch ``threads`` CPU threads, and JAX's XLA CPU backend as many where JAX has not
    started yet in this process (``XLA_FLAGS``; a seed worker, ``train-residual``): two runs on
    two cores then keep one core each instead of fighting over both. Returns whether JAX's
    setting took (False: JAX was already running, its threads are as they were)."""
    import torch

    torch.set_num_threads(threads)
    return limit_xla_threads(threads)


def limit_xla_threads(threads: int) -> bool:
    """Ask JAX's XLA CPU backend for ``threads`` threads (``XLA_FLAGS``) unless JAX has started in
    this process or the flags already set them; returns False where JAX had started."""
    if "jax" in sys.modules:
        return False
    flags = os.environ.get("XLA_FLAGS", "")
    if "intra_op_parallelism_threads" not in flags:
        eigen = "false" if threads == 1 else "true"
        extra = f"--xla_cpu_multi_thread_eigen={eigen} intra_op_parallelism_threads={threads}"
        os.environ["XLA_FLAGS"] = f"{flags} {extra}".strip()
    return True


def device_used(model: Any) -> str:
    """Where ``model``'s gradient steps run, as a run records it: torch's device (``cpu``,
    ``cuda:0``) for an SB3 learner; for SBX, ``jax-cpu`` / ``jax-gpu``: the platform its actor's
    parameters live on, whatever ``device`` was asked (SBX leaves placement to JAX)."""
    if type(model).__module__.startswith("sbx"):
        import jax

        leaf = jax.tree_util.tree_leaves(model.policy.actor_state.params)[0]
        return f"jax-{next(iter(leaf.devices())).platform}"
    device = model.device
    if getattr(device, "type", None) == "cuda" and device.index is None:
        return "cuda:0"
    return str(device)


def zero_policy_output(model: Any) -> None:
    """Zero the actor's mean layer (weights and bias): the first deterministic policy adds no
    residual (the CPG alone), in torch (SB3) and in JAX (SBX) alike."""
    if hasattr(model.policy, "actor_state"):
        _zero_jax_mean(model)
        return
    import torch

    mu = model.actor.mu
    layer = mu[0] if isinstance(mu, torch.nn.Sequential) else mu  # gSDE wraps it with a Hardtanh
    with torch.no_grad():
        layer.weight.zero_()
        layer.bias.zero_()


def _zero_jax_mean(model: Any) -> None:
    """SBX's actors are ``Dense`` layers in order: one per hidden layer, then the mean, then the
    log-std; the mean is ``Dense_<number of hidden layers>``."""
    import jax.numpy as jnp

    state = model.policy.actor_state
    nested = "params" in state.params  # SBX's TQC keeps its actor's variables under "params"
    params = dict(state.params["params"] if nested else state.params)
    mean = f"Dense_{len(model.policy.net_arch_pi)}"
    params[mean] = {key: jnp.zeros_like(value) for key, value in params[mean].items()}
    model.policy.actor_state = state.replace(params={**state.params, "params": params} if nested else params)


def learner_of_archive(handle: IO[bytes]) -> str | None:
    """The learner that wrote an SB3 model archive (open, seekable), from the module of the
    policy class its ``data`` records; None where it names none of ``LEARNERS``' (the handle is
    left at its start)."""
    try:
        with zipfile.ZipFile(handle) as archive:
            data = json.loads(archive.read("data"))
        module = data["policy_class"]["__module__"]
    except (KeyError, TypeError, ValueError, zipfile.BadZipFile, UnicodeDecodeError):
        return None
    finally:
        handle.seek(0)
    return next((learner.name for learner in LEARNERS.values() if module in learner.policy_modules), None)
