"""Analysis: where the two engines' R differs on one robot model, measured by intervention.

The PyBullet-calibrated model (``calibrated``) runs the hand-tuned trot and the paper's optimized
trot on PyBullet and on MuJoCo, and on MuJoCo again with its contact set three ways: MuJoCo's
defaults (solref 20 ms, 1.0), PyBullet's fitted contact converted to solref, and MuJoCo's own fit's
(``calibrated-mujoco``'s solref and solimp). Per setting: speed, R, R per joint (hips, knees), over
the same noise seeds. If R moves to PyBullet's with the contact alone, the contact is the cause.

The conversion (chosen, approximate): MuJoCo's solref (tau, zeta) makes a contact the spring
k = m d / (dmax tau zeta)^2 and damper c = 2 m / (dmax tau) for the contact's effective mass m;
with m = 0.78 kg (a quarter of the robot) and d = dmax = 0.95, PyBullet's 6,290 N/m and
30.3 N s/m are tau = 2 m / (dmax c) and zeta = sqrt(m d / k) / (dmax tau).

Run: .venv/bin/python research/engine_gap.py --seeds 5 --out research/results/engine-gap.json
"""

from __future__ import annotations

import argparse
import json
import math
import platform
from pathlib import Path

import numpy as np

from bertctl import __version__
from bertctl.core.config import load_gait
from bertctl.core.model import load_model
from bertctl.robot.factory import sim_backend
from bertctl.robot.trial import run_trial

EFFECTIVE_MASS_KG = 0.78  # chosen: a quarter of the robot's 3.1 kg (see the docstring)


def pybullet_contact_as_solref(k_n_per_m: float, c_ns_per_m: float, dmax: float = 0.95) -> tuple[float, float]:
    """PyBullet's contact stiffness and damping as MuJoCo's (time constant s, damping ratio)."""
    m = EFFECTIVE_MASS_KG
    tau = 2 * m / (dmax * c_ns_per_m)
    zeta = math.sqrt(m * dmax / k_n_per_m) / (dmax * tau)
    return tau, zeta


def settings() -> dict[str, object]:
    """The engine settings compared, each a model on its engine."""
    base = load_model("calibrated")
    own = load_model("calibrated-mujoco")
    tau, zeta = pybullet_contact_as_solref(base.contact_stiffness_n_per_m, base.contact_damping_ns_per_m)
    contact = [n for n in own.parameters() if n.startswith("mujoco_")]
    return {
        "pybullet": base,
        "mujoco, default contact": base.with_engine("mujoco"),
        "mujoco, pybullet's contact converted": base.with_engine("mujoco").with_parameters(
            {"mujoco_solref_timeconst_s": tau, "mujoco_solref_dampratio": zeta}
        ),
        "mujoco, calibrated-mujoco's contact": base.with_engine("mujoco").with_parameters(
            {n: getattr(own, n) for n in contact}
        ),
    }


def run(model: object, gait_name: str, params_name: str, seeds: int) -> dict[str, object]:
    gait = load_gait(gait_name)
    params = gait.named_params(params_name)
    backend = sim_backend(model=model)  # type: ignore[arg-type]
    rows = []
    try:
        for seed in range(seeds):
            result = run_trial(gait, params, backend, seed=seed, record=True)
            joints = result.ratio_per_joint
            height = np.asarray(result.trajectory["base_position_m"])[:, 2]
            contacts = np.asarray(result.trajectory["foot_contacts"], dtype=float)
            rows.append(
                {
                    "seed": seed,
                    "speed_mps": result.speed_mps,
                    "mean_ratio": result.mean_ratio,
                    "hips_ratio": float(np.nanmean([v for k, v in joints.items() if "hip" in k])),
                    "knees_ratio": float(np.nanmean([v for k, v in joints.items() if "knee" in k])),
                    "standing_height_m": float(height[0]),
                    "mean_height_m": float(np.mean(height)),
                    "duty_factor": float(np.mean(contacts)),
                    "fell": result.fell,
                }
            )
    finally:
        backend.close()
    means = {k: float(np.mean([r[k] for r in rows])) for k in rows[0] if k not in ("seed", "fell")}
    return {**means, "falls": sum(r["fell"] for r in rows), "per_seed": rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    base = load_model("calibrated")
    tau, zeta = pybullet_contact_as_solref(base.contact_stiffness_n_per_m, base.contact_damping_ns_per_m)
    out: dict[str, object] = {
        "bertctl_version": __version__,
        "machine": f"{platform.machine()} {platform.python_version()}",
        "model": "calibrated",
        "seeds": args.seeds,
        "effective_mass_kg": EFFECTIVE_MASS_KG,
        "pybullet_contact_as_solref": {"timeconst_s": tau, "dampratio": zeta},
        "gaits": {},
    }
    for gait, params in (("trot", "hand-tuned"), ("trot", "paper-optimized")):
        rows = {name: run(model, gait, params, args.seeds) for name, model in settings().items()}
        out["gaits"][f"{gait}/{params}"] = rows  # type: ignore[index]
        for name, row in rows.items():
            print(
                f"{gait}/{params:16s} {name:38s} speed {row['speed_mps']:.3f}  R {row['mean_ratio']:.2f}  "
                f"hips {row['hips_ratio']:.2f}  knees {row['knees_ratio']:.2f}  "
                f"stand {row['standing_height_m'] * 1000:.1f} mm  "
                f"mean {row['mean_height_m'] * 1000:.1f} mm  duty {row['duty_factor']:.2f}  falls {row['falls']}",
                flush=True,
            )
    if args.out is not None:
        args.out.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
