"""Named TQC hyper-parameter sets for ``train-residual`` and ``train-scratch`` (plain data).

``authors`` (train-residual's default) is the RL Zoo's TQC entry for the authors' simulated
bert (``WalkingBertSim-v1`` in rl-baselines3-zoo's ``hyperparams/tqc.yml``): [256, 256] nets,
learning from step 1,200, gSDE resampled every 4 steps and used during the warm-up too, and
the residual's convention that the first policy is the CPG alone (its output layer zeroed).
``zoo`` is the RL Zoo's tuned setting for PyBullet robots, which the paper started from.
``cpu-light`` trades some sample efficiency for about twice the speed on a laptop CPU.
``scratch`` is the RL-from-scratch baseline of Smith et al. (2022): a high update-to-data ratio
(10 gradient steps per environment step) with DroQ's regularised critics (dropout 0.01 and
layer normalisation after each hidden layer, ``bertctl.rl.droq``), the authors' [256, 256] nets.
``scratch-crossq`` is the other published answer to that ratio, for ``--learner sbx-crossq``
(or ``sb3-crossq``): CrossQ (Bhatt et al. 2024) reaches DroQ's sample efficiency at one
gradient step per environment step, with batch renormalisation instead of target networks, so
a 100k-step run costs what a residual run costs, not ten times as much.
``zoo-residual`` is the Zoo's setting with two conventions of residual RL: the policy starts at
a zero residual and the warm-up explores with gSDE around it instead of uniform random actions.
``smoke`` is for tests only: tiny networks, learning from the 100th step; its results mean
nothing. Sources for every value: docs/rl.md.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from bertctl.errors import UnknownNameError

__all__ = ["PRESETS", "RlPreset", "get_preset"]


@dataclass(frozen=True)
class RlPreset:
    """TQC's settings (sb3-contrib's names); ``net_arch`` is shared by actor and critics."""

    name: str
    description: str
    learning_rate: float = 7.3e-4
    buffer_size: int = 300_000
    batch_size: int = 256
    gamma: float = 0.98
    tau: float = 0.02
    train_freq: int = 8
    gradient_steps: int = 8
    learning_starts: int = 10_000
    ent_coef: str = "auto"
    use_sde: bool = True
    log_std_init: float = -3.0
    net_arch: tuple[int, ...] = (400, 300)
    use_sde_at_warmup: bool = False
    sde_sample_freq: int = -1  # SB3's default: new gSDE noise at each rollout only
    zero_init_policy: bool = False  # applied by learner.make_learner to a new model
    critic_dropout: float = 0.0  # DroQ: dropout after each hidden layer of the critics
    critic_layer_norm: bool = False  # DroQ: layer normalisation after each hidden layer
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def updates_per_step(self) -> float:
        """Gradient steps per environment step (the update-to-data ratio)."""
        return self.gradient_steps / self.train_freq

    @property
    def regularised_critic(self) -> bool:
        """Whether the critics are DroQ's (dropout or layer normalisation)."""
        return self.critic_dropout > 0 or self.critic_layer_norm

    def policy(self) -> Any:
        """TQC's policy: ``"MlpPolicy"``, or with a regularised critic the DroQ policy class
        (``bertctl.rl.droq.DroQPolicy``, imported here: it imports torch)."""
        if not self.regularised_critic:
            return "MlpPolicy"
        from bertctl.rl.droq import DroQPolicy

        return DroQPolicy

    def tqc_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``sb3_contrib.TQC`` (its policy: ``policy()``)."""
        policy_kwargs: dict[str, Any] = {"log_std_init": self.log_std_init, "net_arch": list(self.net_arch)}
        if self.regularised_critic:
            policy_kwargs |= {"dropout_rate": self.critic_dropout, "layer_norm": self.critic_layer_norm}
        return {
            "learning_rate": self.learning_rate,
            "buffer_size": self.buffer_size,
            "batch_size": self.batch_size,
            "gamma": self.gamma,
            "tau": self.tau,
            "train_freq": self.train_freq,
            "gradient_steps": self.gradient_steps,
            "learning_starts": self.learning_starts,
            "ent_coef": self.ent_coef,
            "use_sde": self.use_sde,
            "use_sde_at_warmup": self.use_sde_at_warmup,
            "sde_sample_freq": self.sde_sample_freq,
            "policy_kwargs": policy_kwargs,
            **self.extra,
        }

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able data (stored with every run)."""
        data = asdict(self)
        data["net_arch"] = list(self.net_arch)
        return data


PRESETS: dict[str, RlPreset] = {
    p.name: p
    for p in (
        RlPreset(
            "authors",
            "the RL Zoo's TQC for the authors' bert: [256, 256], learning from step 1200, gSDE in "
            "the warm-up, resampled every 4 steps; the policy starts at zero residual",
            net_arch=(256, 256),
            learning_starts=1_200,
            use_sde_at_warmup=True,
            sde_sample_freq=4,
            zero_init_policy=True,
        ),
        RlPreset("zoo", "RL Zoo's tuned TQC for PyBullet robots (the paper's starting point)"),
        RlPreset(
            "zoo-residual",
            "the Zoo's setting; the policy starts at zero residual and warms up with gSDE around it",
            use_sde_at_warmup=True,
            zero_init_policy=True,
        ),
        RlPreset(
            "cpu-light",
            "[256, 256] nets, 1 gradient step per 2 env steps, learning from step 5000",
            net_arch=(256, 256),
            gradient_steps=4,
            learning_starts=5_000,
        ),
        RlPreset(
            "scratch",
            "10 gradient steps per env step with DroQ's critics (dropout 0.01, layer norm; Smith "
            "et al. 2022), [256, 256]",
            net_arch=(256, 256),
            train_freq=1,
            gradient_steps=10,
            critic_dropout=0.01,
            critic_layer_norm=True,
        ),
        RlPreset(
            "scratch-crossq",
            "RL from scratch with CrossQ (--learner sbx-crossq; Bhatt et al. 2024): 1 gradient step "
            "per env step, batch renormalisation in place of DroQ's 10, [256, 256]",
            net_arch=(256, 256),
        ),
        RlPreset(
            "smoke",
            "tests and demo only: [32, 32] nets, learning from step 100; results mean nothing",
            net_arch=(32, 32),
            buffer_size=20_000,
            batch_size=64,
            learning_starts=100,
            train_freq=4,
            gradient_steps=1,
        ),
    )
}


def get_preset(name: str) -> RlPreset:
    """The preset called ``name``.

    Raises:
        UnknownNameError: no such preset.
    """
    try:
        return PRESETS[name]
    except KeyError:
        raise UnknownNameError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}") from None
