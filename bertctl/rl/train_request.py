"""What ``train-residual`` and ``train-scratch`` are asked: ``TrainRequest``, validated at construction.

Its field defaults are the training defaults, stated once: the CLI's options read them from here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from bertctl import defaults
from bertctl.core.param_set import is_param_file
from bertctl.errors import ConfigError
from bertctl.rl.learners import DEFAULT_LEARNER, get_learner
from bertctl.rl.presets import get_preset

if TYPE_CHECKING:
    from bertctl.core.model import RobotModel

__all__ = [
    "ACTION_REPEAT",
    "CONTROL_HZ",
    "CONTROL_HZ_RANGE",
    "DEFAULT_PRESETS",
    "EVAL_ACTION_REPEAT",
    "KINDS",
    "MAX_ACTION_REPEAT",
    "MAX_STEPS",
    "RESIDUAL_SCALE_M",
    "REWARD",
    "REWARDS",
    "SYMMETRIES",
    "TrainRequest",
    "default_symmetry",
    "is_trial_number",
]

KINDS = ("residual", "scratch")
MAX_STEPS = 100_000_000
# The authors' setting (their gym package ``custom_envs``, env ``BertTrotSpeed-v1`` and
# ``BertPronk-v1``; sources in docs/rl.md), the defaults of training and of
# ``bertctl.rl.env.ResidualCpgEnv`` alike: control at 60 Hz ("capped at 60Hz because of the
# tracking system"), the policy acting every ACTION_REPEAT control periods in training (30 Hz)
# and every one in evaluation (the paper: trained at 30 Hz, evaluated at 60 Hz), a residual of
# at most 4 mm per axis (``max_offset`` 0.004 m), the trot's diagonals sharing their offsets, and
# the authors' RL rewards. The rate's bounds are the env's too.
CONTROL_HZ = defaults.CONTROL_HZ
CONTROL_HZ_RANGE = (1.0, 200.0)
ACTION_REPEAT = 2
EVAL_ACTION_REPEAT = 1
MAX_ACTION_REPEAT = 100
RESIDUAL_SCALE_M = defaults.RESIDUAL_SCALE_M
# ``authors``: the authors' RL rewards (``bertctl.core.rewards.speed_task_reward`` and
# ``balance_task_reward``); ``objective``: the optimization's task reward over the step (what
# bertctl trained on before, and what a run stored without a reward kind ran on).
REWARDS = ("authors", "objective")
REWARD = "authors"
# ``auto``: the authors' symmetry for the gait (``default_symmetry``); ``trot``: 4 actions, the
# front feet's offsets mirrored onto the hind diagonal; ``none``: 8 actions, one offset per foot.
SYMMETRIES = ("auto", "none", "trot")
# the preset a run of each kind gets when none is asked
DEFAULT_PRESETS = {"residual": defaults.RESIDUAL_PRESET, "scratch": "scratch"}
_MAX_TRIAL_DIGITS = 9


def default_symmetry(pattern: str, cpg: bool) -> str:
    """The authors' action symmetry for a gait pattern: ``trot`` for the trot with a CPG
    (``BertTrotSpeed-v1``: ``symmetry="trot"``), ``none`` otherwise (``BertPronk-v1``:
    ``symmetry=None``; the RL-from-scratch baseline gets no gait prior)."""
    return "trot" if cpg and pattern == "trot" else "none"


def is_trial_number(text: str) -> bool:
    """Whether ``text`` is a trial number: ASCII digits only (``str.isdigit`` also takes ``²``
    and other digits ``int`` refuses), at most 9 of them."""
    return 0 < len(text) <= _MAX_TRIAL_DIGITS and text.isascii() and text.isdigit()


@dataclass(frozen=True)
class TrainRequest:
    """What ``train-residual`` (kind ``residual``) or ``train-scratch`` (``scratch``) was asked.

    Its field defaults are the training defaults (the CLI's options read them from here).

    Attributes:
        cpg: residual runs: ``best`` (the most reliable candidate of evaluate), ``hand-tuned``,
            a trial number, or a parameter set file (``FILE.toml``, ``bertctl export``'s).
        gait: scratch runs: the gait (its study is the gait's name unless ``study`` is given).
        steps: environment steps in total (a resumed run keeps its own target).
        checkpoint_every: steps between checkpoints (model and replay buffer).
        control_hz: the control rate: the policy acts every ``ACTION_REPEAT`` control periods
            in training and every ``EVAL_ACTION_REPEAT`` in evaluation (the defaults: 30 Hz and
            60 Hz).
        residual_scale_m: the largest foot offset per axis an action of 1 means (m).
        pushes: lateral pushes in training and in the final evaluation.
        resume: continue this interrupted run instead of starting one.
        torch_threads: torch's CPU threads (default: torch's choice).
        keep_replay_buffer: keep the replay buffer file once the run has finished (by default it
            is deleted after the final evaluation; an interrupted run always keeps its own, which
            its resume needs).
        model: the robot model, resolved by the caller (``--model``): a run trains on its
            study's model, so this must be that one (None: the study's; a resumed run keeps its own).
    """

    kind: str = "residual"
    study: str | None = None
    storage: str | None = None
    cpg: str = defaults.TRAIN_CPG
    gait: str | None = None
    steps: int = defaults.TRAIN_STEPS
    seed: int = defaults.TRAIN_SEED
    preset: str | None = None
    eval_episodes: int = defaults.TRAIN_EVAL_EPISODES
    checkpoint_every: int = defaults.TRAIN_CHECKPOINT_EVERY
    control_hz: float = CONTROL_HZ
    residual_scale_m: float = RESIDUAL_SCALE_M
    pushes: bool = False
    resume: int | None = None
    torch_threads: int | None = None
    device: str = defaults.TRAIN_DEVICE
    learner: str = DEFAULT_LEARNER
    keep_replay_buffer: bool = False
    command_line: str = ""
    model: RobotModel | None = None
    engine: str | None = None

    def __post_init__(self) -> None:
        get_learner(self.learner)  # an unknown learner: one line, exit 2
        if self.kind not in KINDS:
            raise ConfigError(f"unknown run kind {self.kind!r}; known: {', '.join(KINDS)}")
        if not 1 <= self.steps <= MAX_STEPS:
            raise ConfigError(f"--steps must be in [1, {MAX_STEPS}], got {self.steps}")
        if not 0 <= self.seed <= 2**31 - 1:
            raise ConfigError(f"--seed must be in [0, 2^31 - 1], got {self.seed}")
        if not 0 <= self.eval_episodes <= 1000:
            raise ConfigError(f"--eval-episodes must be in [0, 1000], got {self.eval_episodes}")
        if self.checkpoint_every < 1:
            raise ConfigError(f"--checkpoint-every must be at least 1, got {self.checkpoint_every}")
        low_hz, high_hz = CONTROL_HZ_RANGE
        if not low_hz <= self.control_hz <= high_hz:
            raise ConfigError(f"--control-hz must be in [{low_hz:g}, {high_hz:g}], got {self.control_hz}")
        if not 0 < self.residual_scale_m <= 0.05:
            raise ConfigError(f"--residual-scale must be in (0, 0.05] m, got {self.residual_scale_m}")
        if self.torch_threads is not None and self.torch_threads < 1:
            raise ConfigError(f"--torch-threads must be at least 1, got {self.torch_threads}")
        if self.cpg not in ("best", "hand-tuned") and not is_trial_number(self.cpg) and not is_param_file(self.cpg):
            raise ConfigError(
                f"--cpg must be best, hand-tuned or a trial number (or a parameter file FILE.toml), got {self.cpg!r}"
            )
        get_preset(self.preset_name)

    @property
    def preset_name(self) -> str:
        """The preset: as given, else ``authors`` for residual runs and ``scratch`` for scratch
        runs (``DEFAULT_PRESETS``)."""
        return self.preset or DEFAULT_PRESETS[self.kind]
