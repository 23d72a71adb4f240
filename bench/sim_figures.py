"""The figures of the simulated robot that docs/results.md records: hand-tuned trot and pronk
over 5 seeds, the rigid ablation, and standing still. Every number is simulated here.

Run: .venv/bin/python bench/sim_figures.py
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from bertctl.core.actuator import ActuatorParams
from bertctl.core.config import load_gait
from bertctl.robot.pybullet_sim import PyBulletSim
from bertctl.robot.trial import run_trial

SEEDS = range(5)


def _row(label: str, values: list[float], fmt: str = "{:.3f}") -> str:
    cells = " | ".join(fmt.format(v) for v in values)
    return f"| {label} | {cells} | {fmt.format(float(np.mean(values)))} |"


def main() -> None:
    trot, pronk = load_gait("trot"), load_gait("pronk")
    print("| metric | " + " | ".join(f"seed {s}" for s in SEEDS) + " | mean |")
    print("|---" * (len(SEEDS) + 2) + "|")
    for label, actuator in (("SEA k=2.75", ActuatorParams()), ("rigid", ActuatorParams(rigid=True))):
        sim = PyBulletSim(actuator=actuator)
        trots = [run_trial(trot, trot.hand_tuned, sim, seed=s, record=True) for s in SEEDS]
        pronks = [run_trial(pronk, pronk.hand_tuned, sim, seed=s, record=True) for s in SEEDS]
        print(_row(f"{label}: trot speed (m/s)", [r.speed_mps for r in trots]))
        print(_row(f"{label}: trot fell", [float(r.fell) for r in trots], "{:.0f}"))
        print(_row(f"{label}: trot mean R", [r.mean_ratio for r in trots], "{:.2f}"))
        print(_row(f"{label}: pronk max height gain (cm)", [100 * r.max_height_gain_m for r in pronks], "{:.1f}"))
        airborne = [float((~r.trajectory["foot_contacts"].any(axis=1)).mean()) for r in pronks]
        print(_row(f"{label}: pronk share of time all four feet airborne", airborne, "{:.2f}"))
        print(_row(f"{label}: pronk fell", [float(r.fell) for r in pronks], "{:.0f}"))
        print(_row(f"{label}: pronk mean R", [r.mean_ratio for r in pronks], "{:.2f}"))
        print(_row(f"{label}: pronk reward", [r.reward for r in pronks], "{:.0f}"))
        print(_row(f"{label}: pronk drift speed (m/s)", [r.speed_mps for r in pronks]))
        peak = max(max(r.max_motor_velocity_radps for r in trots), max(r.max_motor_velocity_radps for r in pronks))
        print(f"| {label}: largest motor velocity of all 10 trials (rad/s) | {peak:.6f} |")
        sim.close()
    sim = PyBulletSim()
    still = replace(trot.hand_tuned, step_length_m=0.0, ground_clearance_m=0.0, ground_penetration_m=0.0)
    deviations = []
    for seed in SEEDS:
        height = run_trial(trot, still, sim, seed=seed, record=True).trajectory["tracking_position_m"][:, 2]
        deviations.append(100 * float(np.abs(height - height[0]).max()))
    print(_row("standing still: largest height change over 5 s (cm)", deviations, "{:.2f}"))
    sim.close()


if __name__ == "__main__":
    main()
