"""Benchmark: one hand-tuned trot trial on each engine, PyBullet and MuJoCo, side by side.

The same model (the default, run on each engine), the same seed, the same 5 s trial (settle
phase included in the timings); the engines' trials are interleaved, so that a slow spell of the
machine hits both. Prints per engine the wall time, the process's CPU time (a loaded machine
stretches wall time, not CPU time), the real-time factor on each, physics steps per second, and
the trial's speed and R (they differ: two engines, one robot). With ``--breakdown``, one more
trial per engine with the engine's own calls timed (thread CPU time around ``mj_step``, or around
PyBullet's ``stepSimulation``, ``getJointStates`` and ``setJointMotorControlArray``): the cost per
physics step of the engine, and the rest of the untimed trials' (the shared actuator step, command
path, CPG, kinematics, peaks and tracking; what the timer adds inside its window, measured on a
call that does nothing, is taken off the engine's).

Run: .venv/bin/python bench/bench_engines.py [--repeats 3] [--seed 0] [--breakdown]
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


def _timer() -> tuple[list[int], object]:
    """A counter ``[ns, calls]`` and ``timed(call)``, which wraps a call to add its thread CPU time
    and one call to the counter."""
    spent = [0, 0]
    clock = time.thread_time_ns

    def timed(call):
        def run(*args, **kwargs):
            start = clock()
            try:
                return call(*args, **kwargs)
            finally:
                spent[0] += clock() - start
                spent[1] += 1

        return run

    return spent, timed


def _timer_bias_ns() -> float:
    """What the timer itself adds to each timed call (the clock read inside its window): the time
    it measures around a call that does nothing."""
    spent, timed = _timer()
    nothing = timed(lambda: None)
    for _ in range(100_000):
        nothing()
    return spent[0] / spent[1]


def _engine_timer(name: str, backend: object) -> list[int]:
    """Wrap the engine's calls of ``backend`` so that they add their thread CPU time (ns) and their
    count to the returned counter; the physics and every number are unchanged (the same calls)."""
    spent, timed = _timer()

    if name == "mujoco":
        import types

        import mujoco

        from bertctl.robot import mujoco_sim

        shim = types.ModuleType("mujoco")
        shim.__dict__.update(mujoco.__dict__)
        shim.mj_step = timed(mujoco.mj_step)
        mujoco_sim.mujoco = shim  # the step loop looks mj_step up at each call
    else:
        client = backend.world.client  # the client the step loop calls
        for call in ("stepSimulation", "getJointStates", "setJointMotorControlArray"):
            setattr(client, call, timed(getattr(client, call)))
    return spent


def _breakdown(backends: dict[str, object], gait: object, seed: int, steps: int, cpu_s: dict[str, float]) -> None:
    """One more trial per engine with the engine's calls timed: the engine's us per physics step,
    and the rest, the untimed trials' median CPU time per step less the engine's."""
    from bertctl.robot.trial import run_trial

    bias_ns = _timer_bias_ns()
    print(f"per physics step, CPU (timer bias {bias_ns:.0f} ns a call, taken off)   trial us   engine us   rest us")
    for name, backend in backends.items():
        spent = _engine_timer(name, backend)
        run_trial(gait, gait.hand_tuned, backend, seed=seed)
        engine_us, trial_us = (spent[0] - spent[1] * bias_ns) / steps / 1e3, cpu_s[name] / steps * 1e6
        print(f"  {name:<63} {trial_us:7.1f}   {engine_us:9.1f}   {trial_us - engine_us:7.1f}")


def main() -> None:
    from bertctl.core.config import load_gait
    from bertctl.robot.trial import run_trial

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--breakdown", action="store_true", help="time the engines' own calls in one more trial")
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
        "   (fastest: cpu s, x real time)"
    )
    cpu_median = {}
    for name in backends:
        wall_s, cpu_s = statistics.median(timings[name][0]), statistics.median(timings[name][1])
        cpu_median[name], fastest_s = cpu_s, min(timings[name][1])  # the fastest: the run least slowed by others
        result = results[name]
        print(
            f"  {name:<28} {wall_s:7.3f} {cpu_s:7.3f}   {sim_s / wall_s:6.1f} / {sim_s / cpu_s:5.1f}"
            f"            {steps / cpu_s:9.0f}      {result.speed_mps:7.4f}  {result.mean_ratio:.3f}"
            f"   ({fastest_s:.3f}, {sim_s / fastest_s:.1f})"
        )
    print(f"mujoco / pybullet speed-up (cpu): {cpu_median['pybullet'] / cpu_median['mujoco']:.2f}x")
    if args.breakdown:
        _breakdown(backends, gait, args.seed, steps, cpu_median)
    for backend in backends.values():
        backend.close()


if __name__ == "__main__":
    main()
