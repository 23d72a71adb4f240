"""Analysis: spring damping, and dry joint friction, against the fitted and the held-out gaits.

The default model with only ``spring_damping_nms_per_rad`` changed, the hand-tuned (fitted) and
paper-optimized (held-out) trot and pronk, ``--seeds`` seeds each, default trial noise: does one
damping fit both? (docs/model.md, "The held-out trot's R"). One process. Prints one JSON line
per damping (per damping and friction with ``--dry-friction``) and writes ``--out``.

``--dry-friction MU ...`` adds, for every damping, Coulomb friction of MU Nm on each URDF joint:
a loss that, unlike a viscous one, grows with the swing's amplitude, not its speed (the other
suspect docs/model.md names). The model format has no such parameter, so this analysis applies it
through the simulator's knob ``PyBulletWorld.set_joint_dry_friction`` (``sim.world``), PyBullet's
own implicit idiom: each joint's velocity motor held at target 0 with MU as its largest force.

Run: .venv/bin/python research/model_damping.py 0.0048 0.02 0.04 --out research/results/model-damping.json
     .venv/bin/python research/model_damping.py 0.0048 --dry-friction 0 0.01 0.02 0.05 0.1 \
         --out research/results/model-dry-friction.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

GAITS = (("trot", "hand-tuned"), ("pronk", "hand-tuned"), ("trot", "paper-optimized"), ("pronk", "paper-optimized"))


def measure(damping: float, seeds: int, model_name: str | None, dry_friction_nm: float = 0.0) -> dict[str, Any]:
    from bertctl.core.config import load_gait
    from bertctl.core.model import load_model
    from bertctl.core.param_set import resolve_params
    from bertctl.robot.factory import sim_backend
    from bertctl.robot.trial import run_trial

    base = load_model(model_name)
    model = base.with_parameters({"spring_damping_nms_per_rad": damping}, name=f"{base.name}-damping-{damping}")
    sim = sim_backend(model=model)
    if dry_friction_nm:
        sim.world.set_joint_dry_friction(dry_friction_nm)  # set once: it outlives the resets
    row: dict[str, Any] = {}
    try:
        for gait_name, params in GAITS:
            gait = load_gait(gait_name)
            trials = [run_trial(gait, resolve_params(gait, params), sim, seed=s) for s in range(seeds)]
            row[f"{gait_name}/{params}"] = {
                "speed_mps": float(np.mean([t.speed_mps for t in trials])),
                "mean_ratio": float(np.mean([t.mean_ratio for t in trials])),
                "max_height_gain_m": float(np.mean([t.max_height_gain_m for t in trials])),
                "falls": int(sum(t.fell for t in trials)),
                "episodes": seeds,
            }
    finally:
        sim.close()
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("damping", type=float, nargs="+", help="spring damping values (Nm s/rad)")
    parser.add_argument("--dry-friction", type=float, nargs="+", metavar="MU", help="dry joint friction values (Nm)")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--model", default=None, help="model name or file (default: the default model)")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    if any(v < 0 for v in args.damping + (args.dry_friction or [])):
        parser.error("damping and dry friction must be >= 0")
    results = {}
    for damping in args.damping:
        for friction in args.dry_friction or [None]:
            key = str(damping) if friction is None else f"{damping}/{friction}"
            results[key] = measure(damping, args.seeds, args.model, friction or 0.0)
            labels = {"spring_damping_nms_per_rad": damping}
            if friction is not None:
                labels["dry_friction_nm"] = friction
            print(json.dumps({**labels, **results[key]}), flush=True)
    if args.out:
        from bertctl import __version__
        from bertctl.core.model import load_model

        data = {"model": load_model(args.model).name, "seeds": args.seeds, "bertctl_version": __version__}
        if args.dry_friction:
            data["keys"] = "spring damping (Nm s/rad) / dry joint friction (Nm)"
        data["results"] = results
        args.out.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
