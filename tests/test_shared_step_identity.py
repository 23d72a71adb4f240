"""Regression pins of today's simulation: a change to the per-physics-step code (the shared
actuator step ``bertctl.core.actuator.sea_step``, the command path, the CPG, the engines' step
loops) must leave every simulated number identical, digit for digit, on both engines.

The values below are NOT outcomes and were not tuned: they were computed once, from main at
commit f215baf (before the shared step was made cheaper), by running each case below and writing
the metrics with 17 significant digits. Floats are compared with ``==``: the last bit counts.
Were the physics meant to change (a new model, a fixed bug), these pins are recomputed and the
change says why. The full check over many cases is ``bench/bench_step_identity.py``.
"""

from __future__ import annotations

import random
from collections.abc import Iterator

import pytest

from bertctl.core.actuator import ActuatorParams, sea_step
from bertctl.core.config import load_gait
from bertctl.core.model import load_model
from bertctl.core.sea_stepper import sea_stepper
from bertctl.robot.factory import sim_backend
from bertctl.robot.rollout import TrialSettings
from bertctl.robot.trial import run_trial

pytestmark = pytest.mark.sim
SEED = 7
SHORT = TrialSettings(duration_s=1.0)

# (engine, model, gait) -> metrics of its hand-tuned gait, seed 7, 1 s (settle phase before it).
# calibrated: the torque-speed motor, integral servo, damped spring, end-stop, ramped commands;
# nominal: the clamped motor, held commands, no end-stop.
PINS: dict[tuple[str, str, str], dict[str, float]] = {
    ("pybullet", "calibrated", "trot"): {
        "speed_mps": 0.13358876611977599,
        "mean_ratio": 1.2102506542867579,
        "steady_mean_ratio": 1.1341346829391741,
        "max_motor_velocity_radps": 3.9376980182174393,
        "max_joint_velocity_radps": 6.8564110326153367,
        "reward": 7.9030598523592444,
    },
    ("pybullet", "nominal", "pronk"): {
        "speed_mps": 0.072725976890577068,
        "mean_ratio": 4.9643992736374916,
        "steady_mean_ratio": 4.2498249339079379,
        "max_motor_velocity_radps": 4.0,
        "max_joint_velocity_radps": 23.543748866050873,
        "reward": 329.27752563818268,
    },
    ("mujoco", "calibrated", "trot"): {
        "speed_mps": 0.13305950063393895,
        "mean_ratio": 1.6368165782351525,
        "steady_mean_ratio": 1.5469596551240739,
        "max_motor_velocity_radps": 3.9306909812394601,
        "max_joint_velocity_radps": 8.1076636654239103,
        "reward": 7.8697432400377902,
    },
    ("mujoco", "nominal", "pronk"): {
        "speed_mps": 0.082134644791122743,
        "mean_ratio": 3.8092990273369569,
        "steady_mean_ratio": 3.2338738702991394,
        "max_motor_velocity_radps": 4.0,
        "max_joint_velocity_radps": 20.255827245200212,
        "reward": 334.51397776740868,
    },
}


@pytest.mark.parametrize("case", sorted(PINS), ids="/".join)
def test_a_short_trial_gives_todays_numbers_to_the_last_digit(case: tuple[str, str, str]) -> None:
    engine, model, gait_name = case
    backend = sim_backend(load_model(model).with_engine(engine))
    gait = load_gait(gait_name)
    try:
        result = run_trial(gait, gait.hand_tuned, backend, seed=SEED, settings=SHORT)
    finally:
        backend.close()
    assert result.termination == "timeout"
    assert {key: getattr(result, key) for key in PINS[case]} == PINS[case]


def _random_steps(steps: int, seed: int) -> Iterator[tuple[list[float], ...]]:
    """Inputs of ``steps`` physics steps: joints, velocities and targets spread wide enough to
    reach every clamp of the servo, the envelope and the end-stops (1.2 rad of deflection)."""
    rng = random.Random(seed)
    for _ in range(steps):
        yield (
            [rng.gauss(0.0, 1.0) for _ in range(8)],
            [rng.gauss(0.0, 15.0) for _ in range(8)],
            [rng.gauss(0.0, 1.5) for _ in range(8)],
        )


@pytest.mark.parametrize("model", ["calibrated", "nominal", "calibrated-tables", "torque-speed-example"])
def test_the_set_up_step_gives_sea_step_s_numbers_to_the_last_bit(model: str) -> None:
    """``sea_stepper``'s step (in place) against ``sea_step`` (new lists), state and all."""
    params = ActuatorParams.from_model(load_model(model))
    stiffness = [params.stiffness_nm_per_rad * (1.0 + 0.01 * i) for i in range(8)]
    theta, theta_dot, state = [0.1 * i for i in range(8)], [0.0] * 8, [0.0] * 8
    old = (list(theta), list(theta_dot), list(state))
    step = sea_stepper(params, 1e-3, stiffness, state)
    for q, qd, target in _random_steps(3000, seed=len(model)):
        new_theta, new_dot, torques = sea_step(old[0], old[1], target, q, qd, params, 1e-3, stiffness, old[2])
        old = (new_theta, new_dot, old[2])
        assert step(theta, theta_dot, target, q, qd) == torques
        assert (theta, theta_dot, state) == old
