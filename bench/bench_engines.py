"""Benchmark: one hand-tuned trot trial on each engine, PyBullet and MuJoCo, side by side.

The same model (the default, run on each engine), the same seed, the same 5 s trial (settle
phase included in the timings); the engines' trials are interleaved, so that a slow spell of the
machine hits both. Prints per engine the wall time, the process's CPU time (a loaded machine
stretches wall time, not CPU time), the real-time factor on each, physics steps per second, and
the trial's speed and R (they differ: two engines, one robot).

Run: .venv/bin/python bench/bench_engines.py [--repeats 3] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from machine import machine_line  # bench/machine.py: the same line in every bench

os.environ.setdefault("OMP_NUM_THREADS", "1")


def _backends() -> dict[str, object]:
    from bertctl.core.model import load_model
    from bertctl.robot.mujoco_sim import MujocoSim
    from bertctl.robot.pybullet_sim import PyBulletSim

    model = load_model()
    return {"pybullet": PyBulletSim(model=model), "mujoco": MujocoSim(model=model.with_engine("mujoco"))}


def main() -> None:
    from bertctl.core.config import load_gait
    from bertctl.robot.trial import run_trial

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
    gait = load_gait("trot")
    backends = _backends()
    timings: dict[str, tuple[list[float], list[float]]] = {name: ([], []) for name in backends}
    results = {}
    for backend in backends.values():  # warm-up
        run_trial(gait, gait.hand_tuned, backend, seed=args.seed)
    for _ in range(args.repeats):
        for name, backend in backends.items():
            wall, cpu = time.perf_counter(), time.process_time()
            results[name] = run_trial(gait, gait.hand_tuned, backend, seed=args.seed)
            timings[name][0].append(time.perf_counter() - wall)
            timings[name][1].append(time.process_time() - cpu)
    sim_s = results["mujoco"].duration_s + backends["mujoco"].settings.settle_s
    steps = round(sim_s * backends["mujoco"].settings.physics_hz)
    print(f"machine: {machine_line()}")
    print(f"trial: hand-tuned trot, model {backends['mujoco'].model.name}, seed {args.seed}, {steps} physics steps")
    print(
        f"median of {args.repeats}, one core    wall s   cpu s   x real time (wall/cpu)   steps/s (cpu)   speed m/s   R"
    )
    cpu_median = {}
    for name in backends:
        wall_s, cpu_s = statistics.median(timings[name][0]), statistics.median(timings[name][1])
        cpu_median[name] = cpu_s
        result = results[name]
        print(
            f"  {name:<28} {wall_s:7.3f} {cpu_s:7.3f}   {sim_s / wall_s:6.1f} / {sim_s / cpu_s:5.1f}"
            f"            {steps / cpu_s:9.0f}      {result.speed_mps:7.4f}  {result.mean_ratio:.3f}"
        )
    print(f"mujoco / pybullet speed-up (cpu): {cpu_median['pybullet'] / cpu_median['mujoco']:.2f}x")
    for backend in backends.values():
        backend.close()


if __name__ == "__main__":
    main()
