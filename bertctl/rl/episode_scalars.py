"""bertctl's TensorBoard scalars of training, one point per finished training episode.

``EpisodeMeasure`` wraps a run's training env: at the end of each episode it measures the
episode as a trial is measured (``ResidualCpgEnv.episode_result``) and puts the measures into
``info["bertctl_episode"]``. The tracker's callback (``bertctl.rl.tracker``) turns them into
``episode_scalars`` and writes them through SB3's logger, so they land in SB3's own event
files beside its ``rollout/`` and ``train/`` scalars:

| tag | |
|---|---|
| ``bertctl/speed_mps`` | the episode's mean forward speed (m/s) |
| ``bertctl/mean_ratio`` | its mean velocity ratio R over the joints (left out when not measured) |
| ``bertctl/steady_mean_ratio`` | the same after the gait's first cycle (left out when not measured) |
| ``bertctl/fell`` | 1 if it ended in a fall, else 0 (TensorBoard's smoothing gives the fall rate) |
| ``bertctl/falls`` | the falls of this segment's training episodes so far |
| ``bertctl/reward/<term>`` | each reward term summed over the episode (they add up to its return) |
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

__all__ = ["INFO_KEY", "EpisodeMeasure", "episode_scalars"]

INFO_KEY = "bertctl_episode"


class EpisodeMeasure(gym.Wrapper):
    """Measures each episode at its end into ``info["bertctl_episode"]``: speed, R, whether it
    fell, the episode's reward terms, and the falls so far. The episode itself is unchanged
    (measuring reads the backend, it draws no random number)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._terms: dict[str, float] = {}
        self.falls = 0

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self._terms = {}
        return self.env.reset(**kwargs)

    def step(self, action: np.ndarray) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        for name, value in info.get("reward_terms", {}).items():
            self._terms[name] = self._terms.get(name, 0.0) + value
        if terminated or truncated:
            result = self.env.unwrapped.episode_result(seed=-1)  # the seed is not stored here
            self.falls += int(result.fell)
            info = {**info, INFO_KEY: self._measures(result)}
        return obs, reward, terminated, truncated, info

    def _measures(self, result: Any) -> dict[str, Any]:
        return {
            "speed_mps": result.speed_mps,
            "mean_ratio": result.mean_ratio,
            "steady_mean_ratio": result.steady_mean_ratio,
            "fell": result.fell,
            "falls": self.falls,
            "reward_terms": dict(self._terms),
        }


def episode_scalars(info: dict[str, Any]) -> dict[str, float]:
    """The ``bertctl/...`` scalars of the episode that ended with this step's ``info`` (empty if
    none ended)."""
    measures = info.get(INFO_KEY)
    if measures is None:
        return {}
    scalars = {
        "bertctl/speed_mps": float(measures["speed_mps"]),
        "bertctl/fell": float(measures["fell"]),
        "bertctl/falls": float(measures["falls"]),
    }
    for key in ("mean_ratio", "steady_mean_ratio"):
        if measures.get(key) is not None and math.isfinite(measures[key]):
            scalars[f"bertctl/{key}"] = float(measures[key])
    for name, value in measures["reward_terms"].items():
        scalars[f"bertctl/reward/{name}"] = float(value)
    return scalars
