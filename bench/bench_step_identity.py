"""Check: the per-physics-step code gives the same numbers, digit for digit, before and after a change.

Runs a fixed set of seeded trials on both engines (flat floor, rough floor, a lateral push; the
calibrated and the nominal model; trot, pronk and the paper's optimized trot, which falls; the
clamped, reference and torque-speed motors; the rigid ablation on PyBullet; a deterministic
trial; a recorded trajectory, hashed) and writes every trial's full metrics (``TrialResult``'s
JSON form, less its wall time) as one JSON file, floats in Python's shortest round-trip form.
Run it on the old code and on the new, then compare the two files byte for byte.

Run: .venv/bin/python bench/bench_step_identity.py --out after.json [--check before.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import sys
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

# (name, model, gait, parameter set, floor: flat, rough or push, option)
_GRID = tuple(
    (f"{model}/{gait}/{floor}", model, gait, "hand-tuned", floor, "")
    for model in ("calibrated", "nominal")
    for gait in ("trot", "pronk")
    for floor in ("flat", "rough", "push")
)
CASES: tuple[tuple[str, str, str, str, str, str], ...] = (
    *_GRID,
    ("calibrated/trot/paper-optimized", "calibrated", "trot", "paper-optimized", "flat", ""),
    ("calibrated-tables/trot/flat", "calibrated-tables", "trot", "hand-tuned", "flat", ""),
    ("nominal-reference/trot/flat", "nominal", "trot", "hand-tuned", "flat", "reference"),
    ("calibrated/trot/deterministic", "calibrated", "trot", "hand-tuned", "flat", "deterministic"),
    ("calibrated/trot/recorded", "calibrated", "trot", "hand-tuned", "flat", "record"),
    ("nominal/trot/recorded", "nominal", "trot", "hand-tuned", "flat", "record"),
    ("nominal/trot/rigid", "nominal", "trot", "hand-tuned", "flat", "rigid"),
)
ROUGH_FLOOR_M = 0.005
ENGINES = ("pybullet", "mujoco")


def _digest(trajectory: dict[str, Any]) -> dict[str, str]:
    """Each recorded series as the SHA-256 of its bytes (every bit of every sample)."""
    import numpy as np

    return {k: hashlib.sha256(np.ascontiguousarray(v).tobytes()).hexdigest() for k, v in sorted(trajectory.items())}


def run_case(engine: str, case: tuple[str, str, str, str, str, str], seed: int) -> dict[str, Any]:
    """One trial's metrics (and a recorded trajectory's digest) for one engine."""
    from bertctl.core.config import load_gait
    from bertctl.core.model import load_model
    from bertctl.core.noise import NoiseSettings
    from bertctl.core.push import PushSettings
    from bertctl.robot.factory import sim_backend
    from bertctl.robot.trial import run_trial

    _, model_name, gait_name, param_set, floor, option = case
    model = load_model(model_name).with_engine(engine)
    if option == "reference":
        model = dataclasses.replace(model, velocity_limit="reference")
    backend = sim_backend(model, rigid=option == "rigid")
    gait = load_gait(gait_name)
    params = gait.hand_tuned if param_set == "hand-tuned" else gait.param_sets[param_set]
    noise = NoiseSettings.off() if option == "deterministic" else NoiseSettings()
    if floor == "rough":
        noise = dataclasses.replace(noise, floor_roughness_m=ROUGH_FLOOR_M)
    push = PushSettings() if floor == "push" else None
    try:
        result = run_trial(gait, params, backend, seed=seed, noise=noise, push=push, record=option == "record")
    finally:
        backend.close()
    metrics = result.as_dict()
    metrics.pop("wall_s")
    if result.trajectory is not None:
        metrics["trajectory_sha256"] = _digest(result.trajectory)
    return metrics


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="where to write the metrics JSON")
    parser.add_argument("--check", type=Path, help="a JSON from before the change: compare byte for byte")
    parser.add_argument("--seed", type=int, default=3)
    args = parser.parse_args()
    results = {}
    for engine in ENGINES:
        for case in CASES:
            if engine == "mujoco" and case[5] == "rigid":
                continue  # the rigid ablation is PyBullet's alone
            results[f"{engine}/{case[0]}"] = run_case(engine, case, args.seed)
    text = json.dumps(results, indent=1, sort_keys=True) + "\n"
    args.out.write_text(text, encoding="utf-8")
    print(f"{len(results)} trials written to {args.out}")
    if args.check is None:
        return 0
    before, after = json.loads(args.check.read_text(encoding="utf-8")), json.loads(text)
    differ = [name for name in sorted(set(before) | set(after)) if before.get(name) != after.get(name)]
    same_bytes = args.check.read_bytes() == text.encode("utf-8")
    print(f"against {args.check}: {'identical, byte for byte' if same_bytes else 'DIFFERENT'}")
    for name in differ:
        print(f"  differs: {name}")
    return 0 if same_bytes else 1


if __name__ == "__main__":
    sys.exit(main())
