"""Benchmark: instructions per physics step, trial against the minimal loop, under callgrind.

Wall-clock figures on a shared virtual machine drift by 2x from minute to minute; instruction
counts do not. Each loop runs twice, with N and 3N steps, in its own process under
``valgrind --tool=callgrind``; the difference of the two totals divided by 2N is the cost of
one step, with start-up (imports, URDF loading) cancelled out.

- trial: a hand-tuned trot trial (CPG, inverse kinematics, SEA model, tracking, metrics);
- minimal: the same URDF and world, one batched getJointStates, one TORQUE_CONTROL write and
  one stepSimulation per step, the robot standing on a spring law computed inline.

Run: .venv/bin/python bench/bench_instructions.py [--steps 500]   (about 2 minutes)
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys


def _loop(mode: str, steps: int) -> None:
    from bertctl.robot.pybullet_sim import PyBulletSim

    sim = PyBulletSim()
    if mode == "trial":
        from bertctl.core.config import load_gait
        from bertctl.robot.trial import TrialSettings, run_trial

        gait = load_gait("trot")
        run_trial(
            gait, gait.hand_tuned, sim, seed=0, settings=TrialSettings(duration_s=steps / sim.settings.physics_hz)
        )
        return
    world = sim.world
    c, robot, ids, torque_mode = world.client, world.robot_id, world.joint_ids, world.pb.TORQUE_CONTROL
    world.restore_initial_state()
    stand = [s[0] for s in c.getJointStates(robot, ids)]
    for _ in range(round(sim.settings.settle_s * sim.settings.physics_hz) + steps):  # same settle as a trial
        states = c.getJointStates(robot, ids)
        forces = [2.75 * (s0 - st[0]) - 0.01 * st[1] for s0, st in zip(stand, states, strict=True)]
        c.setJointMotorControlArray(robot, ids, torque_mode, forces=forces)
        c.stepSimulation()


def _instructions(mode: str, steps: int) -> int:
    proc = subprocess.run(
        [
            "valgrind",
            "--tool=callgrind",
            "--callgrind-out-file=/dev/null",
            sys.executable,
            __file__,
            "--run",
            mode,
            "--steps",
            str(steps),
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    return int(re.search(r"Collected : (\d+)", proc.stderr).group(1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--run", choices=("trial", "minimal"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.run:
        _loop(args.run, args.steps)
        return
    if shutil.which("valgrind") is None:
        sys.exit("bench_instructions: valgrind is not installed (apt-get install valgrind)")
    per_step = {}
    for mode in ("minimal", "trial"):
        low, high = _instructions(mode, args.steps), _instructions(mode, 3 * args.steps)
        per_step[mode] = (high - low) / (2 * args.steps)
        print(f"{mode}: {per_step[mode] / 1e3:.1f} k instructions per physics step")
    print(f"trial / minimal: {per_step['trial'] / per_step['minimal']:.2f}x")


if __name__ == "__main__":
    main()
