"""Seeing the gait: the tracking camera, trial videos (.mp4, .gif) and the env's rgb_array frames.

Filming must not change the trial: the same seed gives the same result with a video as without.
"""

from __future__ import annotations

import math
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest
from PIL import Image

from bertctl.core.config import GaitConfig, load_gait
from bertctl.errors import ConfigError
from bertctl.rl.env import ResidualCpgEnv, register_envs
from bertctl.robot.fake_backend import FakeBackend
from bertctl.robot.pybullet_sim import PyBulletSim, SimSettings
from bertctl.robot.simulation import SimulationRequest, simulate_trial
from bertctl.robot.trial import TrialResult, TrialSettings, run_trial
from bertctl.robot.video import VideoSettings, record_video
from bertctl.robot.viewer import CameraSettings

pytestmark = pytest.mark.sim
SHORT = TrialSettings(duration_s=0.5)


def _metrics(result: TrialResult) -> dict:
    """The trial's numbers, comparable with ``==``: a NaN (no steady R in a trial shorter than its
    first cycle) becomes the text "nan", since NaN equals nothing, not even itself."""
    data = result.as_dict()
    data.pop("wall_s")
    return _nan_as_text(data)


def _nan_as_text(value: object) -> object:
    if isinstance(value, dict):
        return {key: _nan_as_text(item) for key, item in value.items()}
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    return value


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_a_short_trial_films_into_15_frames_that_show_it_moving(
    sim: PyBulletSim, trot: GaitConfig, tmp_path: Path, suffix: str
) -> None:
    path = tmp_path / f"trot{suffix}"
    result = record_video(trot, trot.hand_tuned, path, seed=0, backend=sim, settings=SHORT)
    assert (result.path, result.frames, result.fps) == (path, 15, 30.0)  # 0.5 s at 30 fps
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # no temporary file left
    frames = [frame[..., :3] for frame in imageio.mimread(path, memtest=False)]
    assert len(frames) == 15
    assert frames[0].shape == (360, 480, 3) and frames[0].dtype == np.uint8
    first, last = frames[0].astype(int), frames[-1].astype(int)
    assert np.abs(first[:40, :240] - last[:40, :240]).mean() > 1.0  # the overlay's clock moved on
    assert np.abs(first[60:] - last[60:]).mean() > 1.0  # and so did the robot and the floor under it


def test_a_gif_keeps_to_the_simulated_clock(sim: PyBulletSim, trot: GaitConfig, tmp_path: Path) -> None:
    path = tmp_path / "trot.gif"
    record_video(trot, trot.hand_tuned, path, seed=0, backend=sim, settings=SHORT)
    with Image.open(path) as gif:
        durations_ms = []
        for index in range(gif.n_frames):
            gif.seek(index)
            durations_ms.append(gif.info["duration"])
    assert sum(durations_ms) == 500 and set(durations_ms) == {30, 40}


def test_filming_does_not_change_the_trial(sim: PyBulletSim, trot: GaitConfig, tmp_path: Path) -> None:
    plain = run_trial(trot, trot.hand_tuned, sim, seed=4, settings=SHORT, record=True)
    filmed = record_video(trot, trot.hand_tuned, tmp_path / "t.mp4", seed=4, backend=sim, settings=SHORT, record=True)
    again = run_trial(trot, trot.hand_tuned, sim, seed=4, settings=SHORT, record=True)
    assert _metrics(filmed.trial) == _metrics(plain) == _metrics(again)
    assert plain.trajectory is not None and filmed.trial.trajectory is not None
    for key, values in plain.trajectory.items():
        np.testing.assert_array_equal(filmed.trial.trajectory[key], values, err_msg=key)


def test_simulate_trial_films_on_request(tmp_path: Path) -> None:
    path = tmp_path / "pronk.gif"
    request = SimulationRequest(gait="pronk", seconds=0.2, seed=1)
    filmed = simulate_trial(SimulationRequest(gait="pronk", seconds=0.2, seed=1, video=path))
    assert path.is_file() and len(imageio.mimread(path)) == 6
    assert _metrics(filmed) == _metrics(simulate_trial(request))


@pytest.mark.parametrize("name", ["trot.avi", "trot", "trot.mp4.txt"])
def test_a_suffix_other_than_mp4_or_gif_is_refused_before_anything_runs(
    trot: GaitConfig, tmp_path: Path, name: str
) -> None:
    with pytest.raises(ConfigError, match=r"\.mp4 or \.gif"):
        record_video(trot, trot.hand_tuned, tmp_path / name, seed=0, backend=FakeBackend())
    with pytest.raises(ConfigError, match=r"\.mp4 or \.gif"):
        simulate_trial(SimulationRequest(gait="trot", video=tmp_path / name))
    assert list(tmp_path.iterdir()) == []


def test_a_backend_that_cannot_render_or_a_missing_folder_leaves_no_file(
    sim: PyBulletSim, trot: GaitConfig, tmp_path: Path
) -> None:
    with pytest.raises(ConfigError, match="cannot render"):
        record_video(trot, trot.hand_tuned, tmp_path / "fake.mp4", seed=0, backend=FakeBackend())
    with pytest.raises(ConfigError, match="cannot write video"):
        record_video(trot, trot.hand_tuned, tmp_path / "no" / "t.gif", seed=0, backend=sim, settings=SHORT)
    assert list(tmp_path.iterdir()) == []


def test_frame_size_and_rate_are_settings(sim: PyBulletSim, trot: GaitConfig, tmp_path: Path) -> None:
    video = VideoSettings(fps=10.0, camera=CameraSettings(width_px=160, height_px=120))
    result = record_video(
        trot, trot.hand_tuned, tmp_path / "small.mp4", seed=0, backend=sim, settings=SHORT, video=video
    )
    frames = imageio.mimread(result.path)
    assert result.frames == len(frames) == 5 and frames[0].shape[:2] == (120, 160)
    assert sim.render_rgb(video.camera).shape == (120, 160, 3)
    with pytest.raises(ConfigError):
        CameraSettings(width_px=481)
    with pytest.raises(ConfigError):
        VideoSettings(fps=0.0)


def test_the_gui_needs_a_display(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.raises(ConfigError, match="no display"):
        PyBulletSim(SimSettings(gui=True))


# -- the env's frames ---------------------------------------------------------------------------
def test_the_env_renders_rgb_array_frames_of_the_episode() -> None:
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    register_envs()
    env = gym.make(
        "bertctl/ResidualTrot-v0",
        params=load_gait("trot").hand_tuned,
        render_mode="rgb_array",
        settings=TrialSettings(duration_s=0.5),
    )
    try:
        assert env.metadata["render_modes"] == ["rgb_array"] and env.metadata["render_fps"] == 30.0
        env.reset(seed=0)
        first = env.render()
        for _ in range(5):
            env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        later = env.render()
        assert isinstance(first, np.ndarray) and first.shape == (360, 480, 3) and first.dtype == np.uint8
        assert isinstance(later, np.ndarray) and not np.array_equal(first, later)
        check_env(env.unwrapped)  # with its render checks, on a fresh env made from the spec too
    finally:
        env.close()


def test_the_env_renders_nothing_by_default_and_refuses_unknown_modes() -> None:
    env = ResidualCpgEnv("trot", load_gait("trot").hand_tuned, settings=TrialSettings(duration_s=0.2))
    try:
        env.reset(seed=0)
        assert env.render() is None
    finally:
        env.close()
    with pytest.raises(ConfigError, match="render_mode"):
        ResidualCpgEnv("trot", load_gait("trot").hand_tuned, render_mode="human")


def test_a_backend_renders_only_if_it_declares_so(sim: PyBulletSim, tmp_path: Path) -> None:
    from bertctl.robot.backend import supports_render
    from bertctl.robot.video import film

    class Undeclared(FakeBackend):
        def render_rgb(self, camera: CameraSettings | None = None) -> np.ndarray:
            return np.zeros((2, 2, 3), np.uint8)

    assert PyBulletSim.supports_render is True and supports_render(sim)
    assert not supports_render(Undeclared()) and not supports_render(FakeBackend())
    with pytest.raises(ConfigError, match="cannot render"), film(tmp_path / "a.gif", Undeclared(), "trot", 1.0):
        pass
    assert list(tmp_path.iterdir()) == []


def _overlay_rows(frame: np.ndarray) -> int:
    """How many rows the overlay's black box spans, measured just left of its text."""
    column = frame[: frame.shape[0] // 4, frame.shape[1] // 50].astype(int).sum(axis=1)
    return int((column < 30).sum())


def test_report_clips_are_filmed_large_enough_to_read_their_overlay(
    sim: PyBulletSim, trot: GaitConfig, tmp_path: Path
) -> None:
    """Clips were 240x180: their time and speed overlay could not be read at 100% zoom."""
    from bertctl.report.clips import CLIP_CAMERA, CLIP_FPS, CLIP_SUFFIX

    path = tmp_path / "clip.gif"
    record_video(trot, trot.hand_tuned, path, seed=0, backend=sim, settings=SHORT,
                 video=VideoSettings(fps=CLIP_FPS, camera=CLIP_CAMERA))  # fmt: skip
    with Image.open(path) as gif:
        assert gif.size == (480, 360)
        frame = np.asarray(gif.convert("RGB"))
    assert _overlay_rows(frame) >= 24  # a 16 px font in a 26-row box (at 240x180: 10 px in 16 rows)
    assert CLIP_SUFFIX.endswith("480x360")  # a clip stored at 240x180 is filmed again
