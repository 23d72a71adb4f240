"""What a command does when an option is not given: each default stated once, in a module that
imports nothing.

The library's requests take their field defaults from here (``OptimizeRequest.sampler`` is
``OPTIMIZE_SAMPLER``), and so do the CLI's options, so that ``bertctl --help`` and
``bertctl simulate --help`` read them without loading numpy, SQLAlchemy or the simulator.
A value that only one heavy module needs stays in that module.
"""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "CALIBRATE_N_JOBS",
    "CALIBRATE_SAMPLER",
    "CALIBRATE_TRIALS",
    "CONTROL_HZ",
    "DEMO_EPISODES",
    "DEMO_GAIT",
    "DEMO_RL_STEPS",
    "DEMO_STUDY",
    "DEMO_TOP",
    "DEMO_TRIALS",
    "EVALUATE_BACKEND",
    "EVALUATE_EPISODES",
    "EVALUATE_TOP",
    "LEARNER",
    "MODEL",
    "OPTIMIZE_BACKEND",
    "OPTIMIZE_N_JOBS",
    "OPTIMIZE_SAMPLER",
    "OPTIMIZE_SEED",
    "PIPELINE_N_JOBS",
    "PIPELINE_SEED",
    "REPORT_DIR",
    "RESIDUAL_PRESET",
    "RESIDUAL_SCALE_M",
    "SIMULATE_SECONDS",
    "SIMULATE_SEED",
    "STUB_HOST",
    "STUB_PORT",
    "STUB_WATCHDOG_S",
    "TRAIN_CHECKPOINT_EVERY",
    "TRAIN_CPG",
    "TRAIN_DEVICE",
    "TRAIN_EVAL_EPISODES",
    "TRAIN_SEED",
    "TRAIN_STEPS",
]

# The robot model a command runs on when neither --model nor a study names one (models/<MODEL>.toml).
MODEL = "calibrated"

# simulate: one trial of the paper's length (5 s timeout) on noise seed 0.
SIMULATE_SECONDS = 5.0
SIMULATE_SEED = 0

# optimize and evaluate
OPTIMIZE_SAMPLER = "tpe"
OPTIMIZE_SEED = 0
OPTIMIZE_N_JOBS = 1
OPTIMIZE_BACKEND = "sim"
EVALUATE_TOP = 5  # the paper's: the top 5 candidates for 5 episodes each
EVALUATE_EPISODES = 5
EVALUATE_BACKEND = "sim"

# calibrate
CALIBRATE_TRIALS = 100
CALIBRATE_N_JOBS = 1
CALIBRATE_SAMPLER = "tpe"

# train-residual and train-scratch (bertctl.rl.train_request: the authors' setting, sourced there)
TRAIN_CPG = "best"
TRAIN_STEPS = 100_000  # the paper's residual budget
TRAIN_SEED = 0
TRAIN_EVAL_EPISODES = 5
TRAIN_CHECKPOINT_EVERY = 10_000
TRAIN_DEVICE = "auto"
CONTROL_HZ = 60.0
RESIDUAL_SCALE_M = 0.004
LEARNER = "sb3-tqc"
RESIDUAL_PRESET = "authors"  # the preset a residual run gets when none is asked

# demo and reproduce
PIPELINE_N_JOBS = 2
PIPELINE_SEED = 0

# report: the folder of the tables, figures and report.html
REPORT_DIR = Path("report")

# driver-stub
STUB_HOST = "127.0.0.1"
STUB_PORT = 7770
STUB_WATCHDOG_S = 0.1

# demo: the trot on a small budget, in its own study, with a short residual run past the
# authors' preset's 1,200-step warm-up (about 2 minutes of training on 2 cores)
DEMO_GAIT = "trot"
DEMO_STUDY = "demo-trot"
DEMO_TRIALS = 40
DEMO_TOP = 5
DEMO_EPISODES = 3
DEMO_RL_STEPS = 4_000
