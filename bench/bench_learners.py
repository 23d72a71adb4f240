"""Benchmark: env steps/s of each learner (``bertctl.rl.learners``) side by side, and a learning-curve check.

``speed`` (the default) trains each candidate on the same env, one after another in this one
process: bertctl's ``ResidualCpgEnv`` for the trot (hand-tuned CPG, the default robot model, the
env's default residual), the ``zoo`` preset with its warm-up replaced by ``--warmup`` uniform
random steps and a zero-initialised residual (``zero_init_policy``), seed 0. Each runs
``--warmup`` steps, then ``--settle`` learning steps (where SBX compiles its gradient step: a
one-off cost, reported apart), then ``--steps`` timed learning steps (at most ``--max-s``
seconds; a candidate with a named preset warms up for its preset's own ``learning_starts``:
``authors`` against ``authors-sbx`` is today's default against the same preset on SBX).
Printed per candidate: env steps/s over the timed steps (wall clock) and the CPU
seconds they took per 1,000 steps (process CPU time, which another job on the machine's other
core inflates far less than the wall clock), and the ratios to the first candidate listed, by
wall clock and by CPU time (by default ``zoo``: sb3-contrib TQC, [400, 300], one torch thread).

``curves`` trains each arm of ``--arms`` on ``--seeds`` for ``--eval-at`` steps and evaluates
the deterministic policy at each of them on ``--episodes`` episodes of the evaluation seeds
(``EVAL_SEED_BASE + k``, as ``bertctl evaluate``), through ``bertctl.rl.policy_eval``'s
``run_policy_episode``; ``--out FILE.json`` keeps the numbers. Four arms train with a named preset exactly as
``train-residual --preset`` does, ignoring ``--warmup``: ``zoo-preset`` (sb3-contrib TQC with
the ``zoo`` preset: [400, 300], 10,000 uniform random warm-up steps, train-residual's default
before the authors' setting) and ``authors-sbx`` (SBX TQC with the ``authors`` preset, what the
seed runs of docs/results.md trained with); ``zoo-preset-sbx`` (SBX TQC with the ``zoo`` preset)
tells the learner's part from the preset's; ``authors-crossq`` (SBX CrossQ with the ``authors``
preset) is the other fast learner, its curve set beside ``zoo-preset``'s on the same seeds.

Torch threads are set per candidate; JAX's (XLA's CPU threads) once for the process, before JAX
starts (``--jax-threads``, default 1). ``OMP_NUM_THREADS`` is 1 unless set.

Run: .venv/bin/python bench/bench_learners.py [speed] [--steps 1500] [--candidates zoo sbx-tqc-256 ...]
     .venv/bin/python bench/bench_learners.py curves --arms zoo sbx-tqc-256 --seeds 0 1 --eval-at 4000 8000
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import dataclass, replace
from importlib.metadata import PackageNotFoundError, version
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

from machine import machine_line  # bench/machine.py: the same line in every bench


@dataclass(frozen=True)
class Candidate:
    label: str
    learner: str
    net_arch: tuple[int, ...]
    torch_threads: int = 1
    preset: str | None = None  # a named preset as it is (else: zoo with --warmup, zero-init)


CANDIDATES = {
    c.label: c
    for c in (
        Candidate("zoo", "sb3-tqc", (400, 300)),
        Candidate("zoo-2-threads", "sb3-tqc", (400, 300), torch_threads=2),
        Candidate("sb3-tqc-256", "sb3-tqc", (256, 256)),
        Candidate("sbx-tqc-400", "sbx-tqc", (400, 300)),
        Candidate("sbx-tqc-256", "sbx-tqc", (256, 256)),
        Candidate("sbx-crossq", "sbx-crossq", (256, 256)),
        Candidate("sb3-crossq", "sb3-crossq", (256, 256)),
        Candidate("zoo-preset", "sb3-tqc", (400, 300), preset="zoo"),
        Candidate("authors", "sb3-tqc", (256, 256), preset="authors"),
        Candidate("authors-sbx", "sbx-tqc", (256, 256), preset="authors"),
        Candidate("zoo-preset-sbx", "sbx-tqc", (400, 300), preset="zoo"),
        Candidate("authors-crossq", "sbx-crossq", (256, 256), preset="authors"),
        # the RL-from-scratch arm's cost per env step: 10 gradient steps (DroQ), or CrossQ's one
        Candidate("scratch", "sb3-tqc", (256, 256), preset="scratch"),
        Candidate("scratch-sbx", "sbx-tqc", (256, 256), preset="scratch"),
        Candidate("scratch-crossq", "sbx-crossq", (256, 256), preset="scratch-crossq"),
    )
}


def _env() -> Any:
    from bertctl.core.config import load_gait
    from bertctl.rl.env import ResidualCpgEnv

    return ResidualCpgEnv("trot", load_gait("trot").hand_tuned)


def _preset(candidate: Candidate, warmup: int) -> Any:
    from bertctl.rl.presets import get_preset

    if candidate.preset is not None:
        return get_preset(candidate.preset)
    return replace(get_preset("zoo"), learning_starts=warmup, net_arch=candidate.net_arch, zero_init_policy=True)


def _model(candidate: Candidate, env: Any, warmup: int, seed: int) -> Any:
    import torch

    from bertctl.rl.learners import build_model

    torch.set_num_threads(candidate.torch_threads)
    return build_model(candidate.learner, env, _preset(candidate, warmup), seed=seed, device="cpu")


def bench_speed(candidate: Candidate, warmup: int, settle: int, steps: int, max_s: float) -> dict[str, float]:
    """One candidate's learning-phase throughput (see the module's docstring)."""
    from stable_baselines3.common.callbacks import BaseCallback

    env = _env()
    model = _model(candidate, env, warmup, seed=0)
    warmup = _preset(candidate, warmup).learning_starts  # a named preset's own warm-up
    marks: dict[str, float] = {}
    start_at = warmup + settle

    class Clock(BaseCallback):
        def _on_step(self) -> bool:
            n = self.num_timesteps
            if n == warmup:
                marks["settle"] = time.perf_counter()
            if n == start_at:
                marks["wall"], marks["cpu"] = time.perf_counter(), time.process_time()
                marks["settle"] = marks["wall"] - marks["settle"]
            if n > start_at and time.perf_counter() - marks["wall"] > max_s:
                return False
            marks["end_wall"], marks["end_cpu"], marks["steps"] = time.perf_counter(), time.process_time(), n
            return True

    model.learn(total_timesteps=start_at + steps, callback=Clock())
    env.close()
    done = marks["steps"] - start_at
    wall, cpu = marks["end_wall"] - marks["wall"], marks["end_cpu"] - marks["cpu"]
    return {"steps": done, "steps_per_s": done / wall, "cpu_s_per_1k": 1000 * cpu / done, "settle_s": marks["settle"]}


def evaluate(model: Any, episodes: int) -> dict[str, float]:
    """Mean return and speed of the deterministic policy on the evaluation seeds."""
    from bertctl.rl.policy_eval import run_policy_episode
    from bertctl.study.episodes import EVAL_SEED_BASE

    env = _env()
    returns, speeds = [], []
    try:
        for k in range(episodes):
            obs, _ = env.reset(seed=EVAL_SEED_BASE + k)
            episode = run_policy_episode(model, env, obs, EVAL_SEED_BASE + k)
            returns.append(episode.episode_return)
            speeds.append(episode.speed_mps)
    finally:
        env.close()
    return {"return": sum(returns) / episodes, "speed_mps": sum(speeds) / episodes}


def curves(arms: list[Candidate], seeds: list[int], eval_at: list[int], warmup: int, episodes: int) -> list[dict]:
    """Each arm on each seed, evaluated at each step of ``eval_at``."""
    rows = []
    for seed in seeds:
        for arm in arms:
            env = _env()
            model = _model(arm, env, warmup, seed)
            start = time.perf_counter()
            for step in eval_at:
                model.learn(total_timesteps=step - model.num_timesteps, reset_num_timesteps=False)
                result = evaluate(model, episodes)
                row = {"arm": arm.label, "learner": arm.learner, "net_arch": list(arm.net_arch), "seed": seed}
                row["preset"] = arm.preset or f"zoo, warm-up {warmup}, zero-init"
                row |= {"steps": model.num_timesteps, "wall_s": round(time.perf_counter() - start, 1), **result}
                rows.append(row)
                print(
                    f"{arm.label:<14} seed {seed} step {row['steps']:>6}: return {row['return']:8.2f}  "
                    f"speed {row['speed_mps']:.3f} m/s  ({row['wall_s']:.0f} s)",
                    flush=True,
                )
            env.close()
    return rows


def _versions() -> str:
    found = []
    for package in ("torch", "stable-baselines3", "sb3-contrib", "sbx-rl", "jax", "jaxlib", "flax", "optax"):
        try:
            found.append(f"{package} {version(package)}")
        except PackageNotFoundError:
            found.append(f"{package} missing")
    return ", ".join(found)


def _header(args: argparse.Namespace) -> None:
    print(f"machine: {machine_line()}; load average at start {os.getloadavg()[0]:.2f}")
    print(f"versions: {_versions()}")
    env = _env()
    print(
        f"env: ResidualCpgEnv trot, hand-tuned CPG, model {env.model.name}, observations "
        f"{env.observation_space.shape[0]}, actions {env.action_space.shape[0]} (symmetry {env.symmetry}), "
        f"residual {1000 * float(env.residual_scale_m[0]):g} mm, policy every {env.action_repeat} control "
        f"periods of {1000 * env.control_dt_s:.1f} ms"
    )
    env.close()
    print(
        f"threads: torch per candidate (below), OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}, "
        f"jax/XLA CPU threads {args.jax_threads} (XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r})"
    )


def set_jax_threads(threads: int | None) -> bool:
    """Ask XLA's CPU backend for ``threads`` threads (1: one thread; None: XLA's choice) before JAX
    starts; returns False where JAX has already started (the setting is then JAX's as it was)."""
    from bertctl.rl.learners import limit_xla_threads

    return True if threads is None else limit_xla_threads(threads)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mode", nargs="?", choices=("speed", "curves"), default="speed")
    parser.add_argument("--candidates", nargs="+", default=list(CANDIDATES), choices=list(CANDIDATES))
    parser.add_argument("--arms", nargs="+", default=["zoo", "sbx-tqc-256"], choices=list(CANDIDATES))
    parser.add_argument("--warmup", type=int, default=1000, help="uniform random steps before learning")
    parser.add_argument("--settle", type=int, default=50, help="learning steps before the clock starts")
    parser.add_argument("--steps", type=int, default=1500, help="timed learning steps per candidate")
    parser.add_argument("--max-s", type=float, default=120.0, help="at most this many timed seconds per candidate")
    parser.add_argument("--jax-threads", type=int, default=1)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    parser.add_argument("--eval-at", nargs="+", type=int, default=[4000, 8000])
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--out", help="curves: write the rows to this JSON file")
    args = parser.parse_args()

    set_jax_threads(args.jax_threads)
    _header(args)
    if args.mode == "curves":
        rows = curves([CANDIDATES[a] for a in args.arms], args.seeds, sorted(args.eval_at), args.warmup, args.episodes)
        if args.out:
            with open(args.out, "w", encoding="utf-8") as handle:
                json.dump({"warmup": args.warmup, "episodes": args.episodes, "rows": rows}, handle, indent=1)
        return
    print(
        f"warm-up {args.warmup} random steps, {args.settle} settle steps, then {args.steps} timed learning steps "
        f"(at most {args.max_s:g} s); seed 0; zoo preset with a zero-init residual unless the candidate names one"
    )
    print(
        f"{'candidate':<14} {'learner':<11} {'nets':<21} {'torch thr':>9} {'steps':>6} {'env steps/s':>11} "
        f"{'CPU s/1k':>9} {'x 1st':>6} {'x 1st CPU':>9} {'settle s':>8}"
    )
    base: float | None = None
    base_cpu: float | None = None
    for label in args.candidates:
        c = CANDIDATES[label]
        r = bench_speed(c, args.warmup, args.settle, args.steps, args.max_s)
        base = base or r["steps_per_s"]
        base_cpu = base_cpu or r["cpu_s_per_1k"]
        nets = "x".join(map(str, c.net_arch)) + (f" ({c.preset})" if c.preset else "")
        print(
            f"{label:<14} {c.learner:<11} {nets:<21} {c.torch_threads:>9} {r['steps']:>6.0f} {r['steps_per_s']:>11.1f} "
            f"{r['cpu_s_per_1k']:>9.1f} {r['steps_per_s'] / base:>6.2f} {base_cpu / r['cpu_s_per_1k']:>9.2f} "
            f"{r['settle_s']:>8.1f}",
            flush=True,
        )
    print(f"load average at end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    sys.exit(main())
