"""Analysis: how a robot model measures against the paper, on fitted and held-out gaits.

For one model (default: the default model), with the default trial noise:
- fitted: the hand-tuned trot and pronk (the calibration's targets), ``--seeds`` seeds each;
- held out: the paper's optimized trot and pronk (``--params paper-optimized``), same seeds;
- the failure mode: the open-loop hand-tuned pronk's falls over ``--fail-seeds`` seeds;
- the rigid ablation's R (trot and pronk);
- each gait's largest |roll| and |pitch| of a trial (a trial falls at 0.7 rad): how far the
  open-loop pronk is from the robot's failure, which "fails when the roll angle increases";
- a figure of the front-right hip's joint and motor velocity over 2 s of the paper-optimized
  trot, drawn like the paper's (``Motor_vel_vs_joint_vel_trotting_optimized.png``), stance shaded.
Prints a table and writes ``--out`` (JSON) and ``--figure`` (PNG).

Run: .venv/bin/python research/model_check.py --out research/results/model-check.json \
        --figure docs/figures/velocity-calibrated.png
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

PAPER = {  # paper, Tables I and II (CPG hand-tuned / optimized)
    ("trot", "hand-tuned"): {"speed_mps": 0.15, "mean_ratio": 1.4},
    ("trot", "paper-optimized"): {"speed_mps": 0.26, "mean_ratio": 1.9},
    ("pronk", "hand-tuned"): {"max_height_gain_m": 0.073, "mean_ratio": 2.9},
    ("pronk", "paper-optimized"): {"max_height_gain_m": 0.093, "mean_ratio": 3.3},
}


def _trials(job: tuple[str | None, str, str, list[int], bool]) -> list[dict[str, Any]]:
    model_name, gait_name, params, seeds, rigid = job
    from bertctl.core.actuator import ActuatorParams
    from bertctl.core.config import load_gait
    from bertctl.core.model import load_model
    from bertctl.core.param_set import resolve_params
    from bertctl.robot.pybullet_sim import PyBulletSim
    from bertctl.robot.trial import run_trial

    model = load_model(model_name)
    actuator = ActuatorParams.from_model(model, rigid=True) if rigid else None
    sim = PyBulletSim(model=model, actuator=actuator)
    gait = load_gait(gait_name)
    try:
        rows = []
        for seed in seeds:
            result = run_trial(gait, resolve_params(gait, params), sim, seed=seed, record=True)
            rpy = np.abs(np.asarray(result.trajectory["base_rpy_rad"]))  # at every control period
            row = result.as_dict()
            row["max_abs_roll_rad"], row["max_abs_pitch_rad"] = float(rpy[:, 0].max()), float(rpy[:, 1].max())
            rows.append(row)
        return rows
    finally:
        sim.close()


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    def stat(key: str) -> dict[str, float]:
        values = np.array([r[key] for r in rows], dtype=float)
        return {
            "mean": float(values.mean()),
            "std": float(values.std()),
            "min": float(values.min()),
            "max": float(values.max()),
        }

    return {
        "episodes": len(rows),
        "falls": int(sum(r["fell"] for r in rows)),
        "speed_mps": stat("speed_mps"),
        "mean_ratio": stat("mean_ratio"),
        "max_height_gain_m": stat("max_height_gain_m"),
        "max_abs_roll_rad": stat("max_abs_roll_rad"),
        "max_abs_pitch_rad": stat("max_abs_pitch_rad"),
    }


def _figure(model_name: str | None, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bertctl.core.config import load_gait
    from bertctl.core.model import load_model
    from bertctl.core.param_set import resolve_params
    from bertctl.robot.pybullet_sim import PyBulletSim
    from bertctl.robot.trial import run_trial

    sim = PyBulletSim(model=load_model(model_name))
    gait = load_gait("trot")
    result = run_trial(gait, resolve_params(gait, "paper-optimized"), sim, seed=0, record=True)
    sim.close()
    t = result.trajectory
    keep = (t["time_s"] >= 2.0) & (t["time_s"] < 4.0)
    time_s = t["time_s"][keep] - 2.0
    joint, motor = t["joint_velocity_radps"][keep, 0], t["motor_velocity_radps"][keep, 0]
    stance = t["foot_contacts"][keep, 0]
    fig, ax = plt.subplots(figsize=(10, 4.5))
    edges = np.flatnonzero(np.diff(np.r_[0, stance.astype(int), 0]))
    for start, end in zip(edges[::2], edges[1::2], strict=False):
        ax.axvspan(time_s[start], time_s[min(end, len(time_s) - 1)], color="#dbe8f7", lw=0)
    ax.plot(time_s, joint, color="#4c72b0", lw=2, label="joint velocity q̇ (FR hip)")
    ax.plot(time_s, motor, color="#dd8452", lw=2, label="motor velocity θ̇")
    ax.axhline(joint.max(), color="#4c72b0", ls="--", alpha=0.5)
    ax.axhline(motor.max(), color="#dd8452", ls="--", alpha=0.5)
    title = f"Front right hip - paper-optimized trot, model {sim.model.name}"
    ax.set(xlabel="Time (s)", ylabel="Rad/s", ylim=(-8, 8), title=title)
    ax.legend(loc="lower right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=None, help="model name or file (default: the default model)")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--fail-seeds", type=int, default=20)
    parser.add_argument(
        "--first-seed",
        type=int,
        default=0,
        help="the first trial seed (a calibration with study seed 0 and S seeds ran seeds 0..S-1: start past them "
        "for seeds the fit never saw)",
    )
    parser.add_argument("--out", type=Path)
    parser.add_argument("--figure", type=Path)
    args = parser.parse_args()
    start = time.perf_counter()
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    fail_seeds = list(range(seeds[-1] + 1, seeds[-1] + 1 + args.fail_seeds))
    jobs = {
        (g, p): (args.model, g, p, seeds, False) for g in ("trot", "pronk") for p in ("hand-tuned", "paper-optimized")
    }
    jobs[("pronk", "failure-mode")] = (args.model, "pronk", "hand-tuned", fail_seeds, False)
    jobs[("trot", "rigid")] = (args.model, "trot", "hand-tuned", seeds, True)
    jobs[("pronk", "rigid")] = (args.model, "pronk", "hand-tuned", seeds, True)
    with ProcessPoolExecutor(2) as pool:
        done = dict(zip(jobs, pool.map(_trials, jobs.values()), strict=True))
    results = {f"{g}/{p}": _summary(rows) for (g, p), rows in done.items()}
    print(
        f"{'gait/params':26s} {'speed (m/s)':>14s} {'R':>11s} {'height (cm)':>12s} {'falls':>7s}"
        f" {'max|roll|':>10s} {'max|pitch|':>10s}   paper"
    )
    for (g, p), rows in done.items():
        s = _summary(rows)
        paper = PAPER.get((g, p), {})
        print(
            f"{g + '/' + p:26s} {s['speed_mps']['mean']:7.3f}±{s['speed_mps']['std']:.3f}"
            f" {s['mean_ratio']['mean']:6.2f}±{s['mean_ratio']['std']:.2f}"
            f" {100 * s['max_height_gain_m']['mean']:8.1f}±{100 * s['max_height_gain_m']['std']:.1f}"
            f" {s['falls']:3d}/{s['episodes']:<3d}"
            f" {s['max_abs_roll_rad']['max']:10.3f} {s['max_abs_pitch_rad']['max']:10.3f}  {paper}"
        )
    if args.figure:
        _figure(args.model, args.figure)
    if args.out:
        from bertctl.core.model import load_model

        model = load_model(args.model)
        data = {"model": model.as_dict(), "seeds": seeds, "fail_seeds": fail_seeds, "results": results}
        data["paper"] = {f"{g}/{p}": v for (g, p), v in PAPER.items()}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(data, indent=2) + "\n")
    print(f"wall time {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
