"""Benchmark: how fast one 5 s trial runs, and what the actuator model costs per physics step.

Prints the real-time factor of a hand-tuned trot trial (settle phase included) on one core,
and the cost per physics step against the minimal loop for the same URDF: one stepSimulation,
one batched getJointStates and one batched TORQUE_CONTROL write per step, with the robot
standing on a spring law computed inline (so the contacts are comparable).

Run: .venv/bin/python bench/bench_trial.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from machine import machine_line  # bench/machine.py: the same line in every bench

os.environ.setdefault("OMP_NUM_THREADS", "1")


def _trial_runner():
    from bertctl.core.config import load_gait
    from bertctl.robot.pybullet_sim import PyBulletSim
    from bertctl.robot.trial import run_trial

    sim = PyBulletSim()
    gait = load_gait("trot")

    def run(seed: int) -> tuple[float, float]:
        start = time.perf_counter()
        result = run_trial(gait, gait.hand_tuned, sim, seed=seed)
        return time.perf_counter() - start, result.duration_s

    return sim, run


def _minimal_runner(sim):
    """The minimal loop on the same client, URDF, flags and time step: one batched read, one
    torque write (a plain spring law towards the standing pose, computed inline, so that the
    robot stands on its feet and the contacts are comparable) and one stepSimulation."""
    world = sim.world
    c, robot, ids, torque_mode = world.client, world.robot_id, world.joint_ids, world.pb.TORQUE_CONTROL
    get_states, set_array, step_sim = c.getJointStates, c.setJointMotorControlArray, c.stepSimulation
    world.restore_initial_state()
    stand = [s[0] for s in get_states(robot, ids)]

    def run(steps: int) -> float:
        world.restore_initial_state()
        start = time.perf_counter()
        for _ in range(steps):
            states = get_states(robot, ids)
            forces = [2.75 * (s0 - st[0]) - 0.01 * st[1] for s0, st in zip(stand, states, strict=True)]
            set_array(robot, ids, torque_mode, forces=forces)
            step_sim()
        return (time.perf_counter() - start) / steps

    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
    sim, trial = _trial_runner()
    minimal = _minimal_runner(sim)
    steps = round((5.0 + sim.settings.settle_s) * sim.settings.physics_hz)
    trial(0)  # warm-up
    walls, trial_steps, minimal_steps, ratios = [], [], [], []
    for seed in range(args.repeats):  # interleaved, so that a slow spell of the machine hits both
        wall_s, trial_s = trial(seed)
        per_step_s = minimal(steps)
        walls.append(wall_s)
        trial_steps.append(wall_s / steps)
        minimal_steps.append(per_step_s)
        ratios.append(wall_s / steps / per_step_s)
    median = statistics.median
    print(f"machine: {machine_line()}")
    print(
        f"trial: hand-tuned trot, {trial_s:g} s + {sim.settings.settle_s:g} s settle = {steps} physics steps at 1 kHz"
    )
    print(f"trial wall time, median of {args.repeats}: {median(walls):.3f} s (min {min(walls):.3f})")
    print(f"real-time factor, 5 s trial / wall: {trial_s / median(walls):.1f}x (best {trial_s / min(walls):.1f}x)")
    print(f"cost per physics step, whole trial: {median(trial_steps) * 1e6:.1f} us")
    print(f"cost per physics step, minimal loop: {median(minimal_steps) * 1e6:.1f} us")
    print(f"trial / minimal, median of interleaved pairs: {median(ratios):.2f}x")
    sim.close()


if __name__ == "__main__":
    main()
