"""Benchmark: the least CPU time `bertctl reproduce GAIT --seeds N` can take here, from FLOPs.

A TQC gradient step is dense matrix products; on a CPU it cannot run faster than the machine
multiplies matrices. This bench measures that rate (one thread, fp32, ``--width``-square
products in torch, the size of the presets' hidden layers) and counts the multiply-adds of one
gradient step of each RL arm's preset from its nets and the env's spaces (sb3-contrib's TQC: 2
critics of 25 quantiles; the actor with gSDE's extra head left out, which only lowers the count):

- target: the actor on the next observations, the target critics on them;
- critic update: the critics forward, and backward at twice the forward's cost;
- actor update: the actor and the critics forward on the new actions, and back through both.

Each times the batch. From them it prints, per arm and for the whole plan, the gradient steps
(``steps x updates per env step``), the floor in CPU seconds (every product at the measured
peak, no env, no Python) and that floor spread over ``--cores``. A measured learner's CPU
seconds per gradient step (``bench/bench_learners.py``'s "CPU s/1k" over the preset's updates
per env step) set beside the floor says how close it already is.

(CrossQ's step, for ``--scratch-preset scratch-crossq``, is counted as TQC's, roughly: it has no
target critics, but its critics run on current and next states together, and its actor
updates every third step.)

Run: .venv/bin/python bench/bench_reproduce_floor.py [--gait trot] [--seeds 5] [--steps 100000] [--cores 2]
         [--scratch-preset scratch-crossq]
"""

from __future__ import annotations

import argparse
import os
import time
from itertools import pairwise

os.environ.setdefault("OMP_NUM_THREADS", "1")

from machine import machine_line  # bench/machine.py: the same line in every bench

N_CRITICS, N_QUANTILES = 2, 25  # sb3-contrib TQC's defaults, which the presets keep


def mlp_macs(sizes: list[int]) -> int:
    """Multiply-adds of one sample through a dense net with these layer sizes."""
    return sum(a * b for a, b in pairwise(sizes))


def gradient_step_macs(obs: int, act: int, hidden: tuple[int, ...], batch: int) -> int:
    """Multiply-adds of one TQC gradient step (see the module's docstring)."""
    actor = mlp_macs([obs, *hidden, 2 * act])
    critics = N_CRITICS * mlp_macs([obs + act, *hidden, N_QUANTILES])
    target = actor + critics
    critic_update = 3 * critics
    actor_update = 3 * (actor + critics)
    return batch * (target + critic_update + actor_update)


def matmul_gflops(width: int, seconds: float = 3.0) -> float:
    """fp32 GFLOP/s of one thread on ``width``-square products (process CPU time)."""
    import torch

    torch.set_num_threads(1)
    a, b = torch.rand(width, width), torch.rand(width, width)
    for _ in range(20):
        a @ b
    n, start = 0, time.process_time()
    while time.process_time() - start < seconds:
        for _ in range(50):
            a @ b
        n += 50
    return 2 * width**3 * n / (time.process_time() - start) / 1e9


def main() -> None:
    from bertctl.core.config import load_gait
    from bertctl.pipeline.arms_plan import RL_ARMS, arm_request, default_arms
    from bertctl.rl.env_spec import env_spec, make_spec_env
    from bertctl.rl.presets import get_preset
    from bertctl.rl.train_request import TrainRequest

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gait", default="trot")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--cores", type=int, default=2)
    parser.add_argument("--width", type=int, default=256)
    parser.add_argument("--scratch-preset", help="the rl-scratch arm's preset (reproduce's default: scratch)")
    args = parser.parse_args()

    print(f"machine: {machine_line()}; load average at start {os.getloadavg()[0]:.2f}")
    gflops = matmul_gflops(args.width)
    print(f"one thread, fp32 {args.width}x{args.width} products: {gflops:.1f} GFLOP/s per CPU second")
    print(f"plan: reproduce {args.gait} --seeds {args.seeds}, {args.steps} env steps per seed, {args.cores} cores")
    gait = load_gait(args.gait)
    print(f"{'arm':<24} {'preset':<15} {'obs':>4} {'act':>4} {'GFLOP/step':>10} {'updates':>9} {'floor CPU h':>11}")
    total_s = 0.0
    for arm in (a for a in default_arms(args.gait) if a in RL_ARMS):
        chosen = args.scratch_preset if arm == "rl-scratch" and args.scratch_preset else "authors"
        request = arm_request(arm, TrainRequest(gait=args.gait, preset=chosen))
        preset = get_preset(request.preset_name)
        cpg = request.kind == "residual"
        env = make_spec_env(
            env_spec(gait=args.gait, cpg=cpg, params=gait.hand_tuned, control_hz=request.control_hz,
                     residual_scale_m=request.residual_scale_m, pushes=request.pushes)
        )  # fmt: skip
        obs, act = env.observation_space.shape[0], env.action_space.shape[0]
        env.close()
        gflop = 2 * gradient_step_macs(obs, act, preset.net_arch, preset.batch_size) / 1e9
        updates = args.seeds * args.steps * preset.updates_per_step
        floor_s = updates * gflop / gflops
        total_s += floor_s
        print(f"{arm:<24} {preset.name:<15} {obs:>4} {act:>4} {gflop:>10.3f} {updates:>9.3g} {floor_s / 3600:>11.2f}")
    print(
        f"floor of the RL stage: {total_s / 3600:.2f} CPU h, {total_s / args.cores / 60:.0f} min of wall on "
        f"{args.cores} cores (every product at the measured peak; no env, no Python, no evaluation)"
    )
    print(f"load average at end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
