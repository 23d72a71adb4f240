"""Analysis: how much of a gait's time the motors spend at their velocity cap.

For each parameter set (a name of the gait file, or a ``bertctl export`` file), ``--seeds``
trials on the default model with the default noise: the speed, the share of 1 kHz samples after
the first second at which a motor runs at >= 95% of its cap (all eight motors pooled), and the
99th percentile of |joint velocity|. A gait whose motors sit at the cap leaves a residual policy
little to add (docs/results.md, "Residual RL on the tables-only model"). One process.

Run: .venv/bin/python research/motor_saturation.py trot hand-tuned paper-optimized studies/params/best.toml
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("gait")
    parser.add_argument("params", nargs="+", help="parameter set names or files")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--model", default=None, help="model name or file (default: the default model)")
    args = parser.parse_args()

    from bertctl.core.config import load_gait
    from bertctl.core.model import load_model
    from bertctl.core.param_set import resolve_params
    from bertctl.robot.factory import sim_backend
    from bertctl.robot.trial import run_trial

    model = load_model(args.model)
    cap = model.max_motor_velocity_radps
    sim = sim_backend(model=model)
    gait = load_gait(args.gait)
    try:
        for name in args.params:
            shares, peaks, speeds = [], [], []
            for seed in range(args.seeds):
                result = run_trial(gait, resolve_params(gait, name), sim, seed=seed, record=True)
                t = result.trajectory
                keep = t["time_s"] >= 1.0
                shares.append(float((np.abs(t["motor_velocity_radps"][keep]) >= 0.95 * cap).mean()))
                peaks.append(float(np.percentile(np.abs(t["joint_velocity_radps"][keep]), 99)))
                speeds.append(result.speed_mps)
            row = {
                "params": name,
                "model": model.name,
                "seeds": args.seeds,
                "speed_mps": float(np.mean(speeds)),
                "motor_at_cap_share": float(np.mean(shares)),
                "joint_velocity_p99_radps": float(np.mean(peaks)),
            }
            print(json.dumps(row), flush=True)
    finally:
        sim.close()


if __name__ == "__main__":
    main()
