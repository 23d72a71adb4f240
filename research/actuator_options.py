"""Analysis: the paper's optimized trot on a robot model, as the robot's trace measures it.

For each model (a name under ``models/`` or a file), five 5 s ``paper-optimized`` trots (seeds
0-4, the default noise): the speed, R, falls, the peak |joint velocity| (any joint, the front-right
hip), the peak |motor velocity|, and the share of 1 kHz samples at >= 97.5% of the cap (3.9
rad/s, the robot's ~20%), for the front-right hip and all eight motors; then the medians. Written
for the actuator options (docs/model.md, "The actuator's options"). One process.

Run: .venv/bin/python research/actuator_options.py calibrated torque-speed-example
"""

from __future__ import annotations

import argparse

import numpy as np

KEYS = ("speed", "R", "peak_joint", "peak_joint_fr_hip", "peak_motor", "cap_share_fr_hip", "cap_share_all")


def _trial_row(result: object, cap: float) -> dict[str, float]:
    t = result.trajectory
    motor, joint = np.abs(t["motor_velocity_radps"]), np.abs(t["joint_velocity_radps"])
    return {
        "speed": result.speed_mps,
        "R": result.mean_ratio,
        "fell": float(result.fell),
        "peak_joint": float(joint.max()),
        "peak_joint_fr_hip": float(joint[:, 0].max()),
        "peak_motor": float(motor.max()),
        "cap_share_fr_hip": float((motor[:, 0] >= 0.975 * cap).mean()),
        "cap_share_all": float((motor >= 0.975 * cap).mean()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="+")
    parser.add_argument("--seeds", type=int, default=5)
    args = parser.parse_args()

    from bertctl.core.config import load_gait
    from bertctl.core.model import load_model
    from bertctl.core.param_set import resolve_params
    from bertctl.robot.factory import sim_backend
    from bertctl.robot.trial import run_trial

    gait = load_gait("trot")
    params = resolve_params(gait, "paper-optimized")
    for name in args.models:
        model = load_model(name)
        sim = sim_backend(model=model)
        try:
            rows = [
                _trial_row(run_trial(gait, params, sim, seed=seed, record=True), model.max_motor_velocity_radps)
                for seed in range(args.seeds)
            ]
        finally:
            sim.close()
        for seed, row in enumerate(rows):
            print(name, f"seed={seed}", " ".join(f"{k}={v:.3f}" for k, v in row.items()))
        medians = " ".join(f"{k}={np.median([r[k] for r in rows]):.3f}" for k in KEYS)
        print(name, "median", medians, f"falls={sum(r['fell'] for r in rows):.0f}", flush=True)


if __name__ == "__main__":
    main()
