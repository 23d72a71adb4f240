"""Analysis: every constant residual at the action space's corners and centre, on a run's env.

Each action in {-1, 0, 1}^n (n the run's actions: 4 with the trot's symmetry, 81 actions)
held for a whole episode in the env the run trained on, on the first evaluation seed; the best
five re-run on five evaluation seeds beside the zero residual. Says whether a constant offset
of up to the residual's scale already beats the CPG (a gain the optimizer could have found in
the CPG's own parameters) and how much of the action space breaks the gait (docs/results.md,
"Residual RL on the tables-only model"). One process; prints the ranking.

Run: .venv/bin/python research/constant_residuals.py studies/rl-trot.runs/run-1
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_folder", type=Path)
    parser.add_argument("--top", type=int, default=5)
    args = parser.parse_args()

    import gymnasium as gym

    from bertctl.rl.env import register_envs
    from bertctl.rl.env_spec import env_kwargs
    from bertctl.study.episodes import EVAL_SEED_BASE

    register_envs()
    config = json.loads((args.run_folder / "config.json").read_text(encoding="utf-8"))
    env = gym.make(config["env"]["id"], **env_kwargs(config["env"]["kwargs"], training=True))

    def speed(action: tuple[float, ...], seeds: range) -> float:
        speeds = []
        for k in seeds:
            env.reset(seed=EVAL_SEED_BASE + k)
            done = False
            while not done:
                _, _, terminated, truncated, _ = env.step(np.asarray(action, dtype=np.float32))
                done = terminated or truncated
            speeds.append(env.unwrapped.episode_result(EVAL_SEED_BASE + k).speed_mps)
        return float(np.mean(speeds))

    try:
        n = env.action_space.shape[0]
        zero = (0.0,) * n
        ranked = sorted(((speed(a, range(1)), a) for a in itertools.product((-1.0, 0.0, 1.0), repeat=n)), reverse=True)
        slower = sum(s < 0.9 * speed(zero, range(1)) for s, _ in ranked)
        print(json.dumps({"actions": len(ranked), "zero_1_seed": speed(zero, range(1)), "below_90pct_of_zero": slower}))
        print(json.dumps({"best_1_seed": ranked[: args.top], "worst_1_seed": ranked[-3:]}))
        for _, action in ranked[: args.top]:
            print(json.dumps({"action": action, "speed_mps_5_seeds": speed(action, range(5))}), flush=True)
        print(json.dumps({"action": zero, "speed_mps_5_seeds": speed(zero, range(5))}))
    finally:
        env.close()


if __name__ == "__main__":
    main()
