"""Benchmark: where train-residual's wall time goes, and its env steps/s per preset.

For each preset, trains TQC on the residual trot env (the optimized-CPG setting is irrelevant
for cost: the hand-tuned CPG is used) for --warmup steps of random actions, then --steps
learning steps, and measures over the learning steps:
- env steps/s of the whole loop (what train-residual achieves),
- the share of wall time spent in env.step (PyBullet physics + bertctl's env code),
- the share spent in bertctl's own env code alone (env.step minus the backend's physics calls).

The presets' learning_starts are replaced by --warmup so that the steady state is reached
quickly; everything else is the preset's. One torch thread unless --threads says otherwise.

Run: .venv/bin/python bench/bench_train.py [--presets zoo cpu-light] [--steps 1500]
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

os.environ.setdefault("OMP_NUM_THREADS", "1")

from machine import machine_line  # bench/machine.py: the same line in every bench


class _Clock:
    def __init__(self) -> None:
        self.total_s = 0.0
        self.active = False

    def wrap(self, fn):
        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                if self.active:
                    self.total_s += time.perf_counter() - start

        return timed


def bench(preset_name: str, warmup: int, steps: int, threads: int) -> dict[str, float]:
    import torch
    from sb3_contrib import TQC
    from stable_baselines3.common.callbacks import BaseCallback

    from bertctl.core.config import load_gait
    from bertctl.rl.env import ResidualCpgEnv
    from bertctl.rl.presets import get_preset

    torch.set_num_threads(threads)
    preset = replace(get_preset(preset_name), learning_starts=warmup)
    env = ResidualCpgEnv("trot", load_gait("trot").hand_tuned)
    env.reset(seed=0)
    step_clock, physics_clock = _Clock(), _Clock()
    env.step = step_clock.wrap(env.step)
    env.backend.advance = physics_clock.wrap(env.backend.advance)
    env.backend.command = physics_clock.wrap(env.backend.command)
    marks: dict[str, float] = {}

    class Mark(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps == warmup:
                step_clock.active = physics_clock.active = True
                marks["start"] = time.perf_counter()
            return True

    model = TQC("MlpPolicy", env, seed=0, device="cpu", verbose=0, **preset.tqc_kwargs())
    model.learn(total_timesteps=warmup + steps, callback=Mark())
    wall = time.perf_counter() - marks["start"]
    env.close()
    return {
        "steps_per_s": steps / wall,
        "env_share": step_clock.total_s / wall,
        "env_code_share": (step_clock.total_s - physics_clock.total_s) / wall,
        "updates_per_step": preset.updates_per_step,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["zoo", "cpu-light"])
    parser.add_argument("--warmup", type=int, default=300)
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    print(f"machine: {machine_line()}; torch threads: {args.threads}")
    print(f"{'preset':<10} {'grad/env step':>13} {'env steps/s':>12} {'env.step share':>15} {'env code share':>15}")
    for name in args.presets:
        r = bench(name, args.warmup, args.steps, args.threads)
        print(
            f"{name:<10} {r['updates_per_step']:>13g} {r['steps_per_s']:>12.1f} "
            f"{100 * r['env_share']:>14.1f}% {100 * r['env_code_share']:>14.1f}%"
        )


if __name__ == "__main__":
    main()
