"""Analysis: a residual policy against the zero residual (its CPG alone), on its own reward.

For a run folder (``studies/<db>.runs/run-N``), the run's deterministic policy and the zero
action in the env the run trained on, at the training action repeat and at the evaluation one,
on the evaluation seeds of ``bertctl evaluate`` (``EVAL_SEED_BASE`` + 0...``--episodes``-1): the
mean return, speed, falls and each reward term. It says whether a CPG+RL arm below its CPG lost on the
reward it was trained on (the learner did not improve) or traded speed for another term. One
process; prints one JSON line per (action repeat, policy).

Run: .venv/bin/python research/policy_vs_zero.py studies/rl-trot.runs/run-1
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_folder", type=Path)
    parser.add_argument("--episodes", type=int, default=5)
    args = parser.parse_args()

    import gymnasium as gym

    from bertctl.rl.env_spec import env_kwargs
    from bertctl.rl.run_loader import load_run
    from bertctl.study.episodes import EVAL_SEED_BASE

    with load_run(args.run_folder) as run:
        spec = run.config["env"]
        for training in (True, False):
            kwargs = env_kwargs(spec["kwargs"], training=training)
            env = gym.make(spec["id"], **kwargs)
            try:
                for who in ("zero", "policy"):
                    returns, speeds, fell, terms = [], [], [], {}
                    for k in range(args.episodes):
                        seed = EVAL_SEED_BASE + k
                        obs, _ = env.reset(seed=seed)
                        done, episode_return = False, 0.0
                        while not done:
                            if who == "zero":
                                action = np.zeros(env.action_space.shape, dtype=np.float32)
                            else:
                                action = run.model.predict(obs, deterministic=True)[0]
                            obs, reward, terminated, truncated, info = env.step(action)
                            episode_return += float(reward)
                            done = terminated or truncated
                            for name, value in (info.get("reward_terms") or {}).items():
                                terms[name] = terms.get(name, 0.0) + float(value) / args.episodes
                        returns.append(episode_return)
                        result = env.unwrapped.episode_result(seed)
                        speeds.append(result.speed_mps)
                        fell.append(bool(result.fell))
                    row = {
                        "run_folder": str(args.run_folder),
                        "action_repeat": kwargs["action_repeat"],
                        "policy": who,
                        "episodes": args.episodes,
                        "return": float(np.mean(returns)),
                        "speed_mps": float(np.mean(speeds)),
                        "falls": sum(fell),
                        "speed_mps_without_falls": float(
                            np.mean([v for v, f in zip(speeds, fell, strict=True) if not f])
                        )
                        if not all(fell)
                        else None,
                        "reward_terms": terms,
                    }
                    print(json.dumps(row), flush=True)
            finally:
                env.close()


if __name__ == "__main__":
    main()
