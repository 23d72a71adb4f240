"""Analysis: how smooth a stored policy's motor commands are, beside the CPG's.

The paper's RL-from-scratch baseline ran on the robot, where "the smoothness of the controller
must be enforced to not damage the motors with high frequency control output"; bertctl's
simulated baseline has no such rule. For each run folder (``studies/<db>.runs/run-N``), the
run's deterministic policy (and with ``--zero`` for a residual run the zero residual too: its
CPG alone) in the run's env at the evaluation rate, on the evaluation seeds of ``bertctl
evaluate``, recording every generator period. Per episode, pooled over the eight motors:

- ``speed_mps``: the episode's speed, as ``evaluate`` measures it.
- ``target_path_radps``: how far the motor position targets travel per second (the mean of
  |Δ target| summed over a second): a 2.5 cm-step CPG trot moves its targets a few rad/s.
- ``target_power_above_hz``: the share of the targets' variance (mean removed) above
  ``--cutoff-hz`` in their spectrum; a gait's cycle is 1.5–4 Hz, so this is the jitter.
- ``motor_reversals_per_s``: how often a motor's velocity changes sign (ignoring |v| under
  0.5 rad/s), per motor and second; a smooth gait reverses each motor twice per cycle.
- ``motor_at_cap``: the share of samples with a motor at >= 95% of its velocity cap.

One process; prints one JSON line per (run, policy).

Run: .venv/bin/python research/policy_smoothness.py studies/rl-trot.runs/run-9 studies/rl-trot.runs/run-1 --zero
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np


def smoothness(trajectory: dict[str, np.ndarray], cap_radps: float, cutoff_hz: float) -> dict[str, float]:
    """The module docstring's measures of one recorded episode."""
    time_s = trajectory["time_s"]
    dt_s = float(np.median(np.diff(time_s)))
    targets = trajectory["motor_target_rad"]  # (periods, 8)
    velocity = trajectory["motor_velocity_radps"]
    duration_s = float(time_s[-1] - time_s[0])
    path = float(np.abs(np.diff(targets, axis=0)).sum(axis=0).mean() / duration_s)
    centred = targets - targets.mean(axis=0)
    power = np.abs(np.fft.rfft(centred, axis=0)) ** 2
    freqs = np.fft.rfftfreq(len(targets), dt_s)
    high = float(power[freqs > cutoff_hz].sum() / max(power[1:].sum(), 1e-12))
    moving = np.where(np.abs(velocity) >= 0.5, np.sign(velocity), 0.0)
    reversals = 0
    for motor in moving.T:
        signs = motor[motor != 0]
        reversals += int(np.count_nonzero(signs[1:] != signs[:-1]))
    return {
        "target_path_radps": path,
        "target_power_above_hz": high,
        "motor_reversals_per_s": reversals / velocity.shape[1] / duration_s,
        "motor_at_cap": float(np.mean(np.abs(velocity) >= 0.95 * cap_radps)),
    }


def _episode(env: Any, seed: int, act: Any, cap: float, cutoff_hz: float) -> dict[str, float]:
    env.reset(seed=seed)  # builds the rollout; the next reset records (same seed: same draws)
    env.unwrapped.rollout.record = True
    obs, _ = env.reset(seed=seed)
    done = False
    while not done:
        obs, _, terminated, truncated, _ = env.step(act(obs))
        done = terminated or truncated
    trajectory = env.unwrapped.rollout.trajectory()
    return {"speed_mps": env.unwrapped.episode_result(seed).speed_mps, **smoothness(trajectory, cap, cutoff_hz)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_folders", type=Path, nargs="+")
    parser.add_argument("--zero", action="store_true", help="also the zero action (a residual run's CPG alone)")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--cutoff-hz", type=float, default=10.0)
    args = parser.parse_args()

    import gymnasium as gym

    from bertctl.rl.env_spec import env_kwargs
    from bertctl.rl.run_loader import load_run
    from bertctl.study.episodes import EVAL_SEED_BASE

    for folder in args.run_folders:
        with load_run(folder) as run:
            spec = run.config["env"]
            env = gym.make(spec["id"], **env_kwargs(spec["kwargs"], training=False))
            cap = env.unwrapped.model.max_motor_velocity_radps
            zero = np.zeros(env.action_space.shape, dtype=np.float32)
            policies = {"policy": lambda obs, model=run.model: model.predict(obs, deterministic=True)[0]}
            if args.zero and spec["id"].startswith("bertctl/Residual"):
                policies["zero"] = lambda obs, action=zero: action
            try:
                for who, act in policies.items():
                    rows = [_episode(env, EVAL_SEED_BASE + k, act, cap, args.cutoff_hz) for k in range(args.episodes)]
                    means = {key: float(np.mean([r[key] for r in rows])) for key in rows[0]}
                    line = {"run_folder": str(folder), "env": spec["id"], "policy": who, "episodes": args.episodes}
                    print(json.dumps(line | {"cutoff_hz": args.cutoff_hz} | means), flush=True)
            finally:
                env.close()


if __name__ == "__main__":
    main()
