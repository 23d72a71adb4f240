"""Videos of a trial: the tracking camera's frames at a fixed rate of simulated time, each with the
time and the forward speed written on it, as ``.mp4`` (H.264) or ``.gif``.

In this field a gait is judged by watching it. The trial is ``run_trial``'s, its frames sampled
from the episode loop's ``on_step`` hook. The one engine-specific part is the frame grab, a
``RenderableBackend``'s ``render_rgb`` (PyBullet's CPU renderer, ``bertctl.robot.viewer``; MuJoCo's
offscreen OpenGL, ``bertctl.robot.mujoco_render``); the writers here are the engines' both. A
frame grab reads the simulation without changing it: a seed gives the same trial with a video as
without one (``tests/test_video.py``, ``tests/test_mujoco_render.py`` check it).
"""

from __future__ import annotations

import contextlib
import functools
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from bertctl.core.atomic_file import remove_quietly
from bertctl.core.config import GaitConfig
from bertctl.core.cpg import CpgParams, CpgSettings
from bertctl.core.metrics import forward_speed_mps
from bertctl.core.model import RobotModel
from bertctl.core.noise import NoiseSettings
from bertctl.core.push import PushSettings
from bertctl.core.sensors import TrackingSample
from bertctl.errors import ConfigError
from bertctl.robot.backend import Backend, supports_render
from bertctl.robot.factory import sim_backend
from bertctl.robot.rollout import Rollout, TrialSettings
from bertctl.robot.trial import TrialResult, run_trial
from bertctl.robot.viewer import CameraSettings

__all__ = [
    "VIDEO_SUFFIXES",
    "Film",
    "VideoResult",
    "VideoSettings",
    "VideoWriter",
    "film",
    "record_video",
    "video_suffix",
]

VIDEO_SUFFIXES: tuple[str, ...] = (".mp4", ".gif")
# A frame due "at" a time is due a hair before it (the episode clock's slack).
_CLOCK_SLACK_S = 1e-9


@dataclass(frozen=True)
class VideoSettings:
    """How a trial is filmed.

    Attributes:
        fps: frames per second of simulated time; the video plays in real time.
        camera: the tracking camera (frame size, view).
        speed_window_s: the speed written on a frame is the forward speed over this last
            stretch of tracking samples (the trial's speed measure, over a window).
    """

    fps: float = 30.0
    camera: CameraSettings = field(default_factory=CameraSettings)
    speed_window_s: float = 0.5

    def __post_init__(self) -> None:
        if not 1.0 <= self.fps <= 120.0:
            raise ConfigError(f"video frame rate must be in [1, 120] fps, got {self.fps!r}")
        if not self.speed_window_s > 0:
            raise ConfigError("speed_window_s must be positive")


@dataclass(frozen=True)
class VideoResult:
    """A written video: where, how many frames at what rate, the wall time it took, the trial."""

    path: Path
    frames: int
    fps: float
    wall_s: float
    trial: TrialResult


class VideoWriter(Protocol):
    """Where a ``Film`` puts its frames: ``close`` finishes the file, ``abort`` gives it up."""

    def append(self, image: Image.Image) -> None: ...
    def close(self) -> None: ...
    def abort(self) -> None: ...


def video_suffix(path: Path) -> str:
    """The video format a file name asks for: ``.mp4`` or ``.gif``.

    Raises:
        ConfigError: any other suffix.
    """
    suffix = Path(path).suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ConfigError(f"a video is written as .mp4 or .gif, not {Path(path).name!r}")
    return suffix


def record_video(
    gait: GaitConfig,
    params: CpgParams,
    path: Path,
    *,
    seed: int,
    backend: Backend | None = None,
    noise: NoiseSettings | None = None,
    settings: TrialSettings | None = None,
    cpg_settings: CpgSettings | None = None,
    record: bool = False,
    push: PushSettings | None = None,
    video: VideoSettings | None = None,
    model: RobotModel | None = None,
    rigid: bool = False,
) -> VideoResult:
    """Run one trial as ``run_trial`` does and film it into ``path`` (``.mp4`` or ``.gif``).

    The file is written to a temporary file beside ``path``, then renamed over it.

    Args:
        gait, params, seed, noise, settings, cpg_settings, record, push: as for ``run_trial``.
        path: the video file; its suffix picks the format.
        backend: where the trial runs; it must render (a ``RenderableBackend``: ``PyBulletSim`` or
            ``MujocoSim``). Default: a headless simulation of ``model`` on its engine, closed
            afterwards (a backend handed in stays open).
        video: frame rate, camera, overlay.
        model, rigid: the robot model of the default backend (None: the default model) and
            whether its joints are rigid.

    Raises:
        ConfigError: a suffix other than .mp4/.gif, a backend that cannot render, the file
            cannot be written.
        SimulationError: the backend diverged.
    """
    video_suffix(path)  # before a simulator starts
    video, settings = video or VideoSettings(), settings or TrialSettings()
    wall_start = time.perf_counter()
    owned = backend is None
    if backend is None:
        backend = sim_backend(model, rigid=rigid)
    try:
        with film(path, backend, gait.name, settings.duration_s, video) as hook:
            trial = run_trial(
                gait,
                params,
                backend,
                seed=seed,
                noise=noise,
                settings=settings,
                cpg_settings=cpg_settings,
                record=record,
                push=push,
                on_step=hook,
            )
    finally:
        if owned:
            backend.close()
    return VideoResult(Path(path), hook.frames, video.fps, time.perf_counter() - wall_start, trial)


@contextlib.contextmanager
def film(path: Path, backend: Backend, label: str, end_s: float, video: VideoSettings | None = None) -> Iterator[Film]:
    """The hook that films an episode into ``path`` (``.mp4`` or ``.gif``): call it with the
    episode's ``Rollout`` after the start and after every step (``run_trial``'s ``on_step``
    does). Frames stop at ``end_s`` of simulated time; ``label`` is written on each. The file
    replaces ``path`` when the block ends without an error, and is not written otherwise.

    Raises:
        ConfigError: a suffix other than .mp4/.gif, a backend that cannot render, the file
            cannot be written.
    """
    suffix, video = video_suffix(path), video or VideoSettings()
    if not supports_render(backend):
        raise ConfigError(f"the {backend.name} backend cannot render a video")
    with _replaced_atomically(Path(path)) as tmp, _opened_writer(suffix, tmp, video.fps) as writer:
        yield Film(backend.render_rgb, writer, video, label, end_s)


class Film:
    """The rollout's ``on_step`` hook: a frame each time the clock reaches the next frame's
    time; ``frames`` counts the frames written (``film`` makes one)."""

    def __init__(
        self,
        render: Callable[[CameraSettings], np.ndarray],
        writer: VideoWriter,
        video: VideoSettings,
        label: str,
        end_s: float,
    ) -> None:
        self._render, self._writer, self._video, self._label, self._end_s = render, writer, video, label, end_s
        self.frames = 0

    def _due(self, rollout: Rollout) -> bool:
        due_s = self.frames / self._video.fps
        return due_s < self._end_s - _CLOCK_SLACK_S and rollout.reached(due_s)

    def __call__(self, rollout: Rollout) -> None:
        if not self._due(rollout):
            return
        speed_mps = _recent_speed_mps(rollout.tracking, self._video.speed_window_s)
        image = _overlay(self._render(self._video.camera), self._label, rollout.time_s, speed_mps)
        while self._due(rollout):  # a generator period longer than a frame repeats the frame
            self._writer.append(image)
            self.frames += 1


def _recent_speed_mps(tracking: Sequence[TrackingSample], window_s: float) -> float:
    """Forward speed between the first tracking sample of the last ``window_s`` and the last."""
    first = len(tracking) - 1
    start_s = tracking[-1].time_s - window_s - _CLOCK_SLACK_S
    while first > 0 and tracking[first - 1].time_s >= start_s:
        first -= 1
    pair = (tracking[first], tracking[-1])
    return forward_speed_mps(np.array([s.time_s for s in pair]), np.stack([s.position_m for s in pair]))


@functools.lru_cache(maxsize=8)
def _font(size_px: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    return ImageFont.load_default(size=size_px)


def _overlay(frame: np.ndarray, label: str, time_s: float, speed_mps: float) -> Image.Image:
    """The frame with the gait, the simulated time and the forward speed in its top left corner."""
    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    pad_px = max(2, image.height // 60)
    font = _font(max(10, image.height // 22))
    text = f"{label}   t = {time_s:5.2f} s   v = {speed_mps:+.2f} m/s"
    left, top, right, bottom = draw.textbbox((2 * pad_px, 2 * pad_px), text, font=font)
    draw.rectangle((left - pad_px, top - pad_px, right + pad_px, bottom + pad_px), fill=(0, 0, 0))
    draw.text((2 * pad_px, 2 * pad_px), text, fill=(255, 255, 255), font=font)
    return image


class _Mp4Writer:
    """H.264 through imageio's ffmpeg plugin (the encoder ships with imageio-ffmpeg)."""

    def __init__(self, path: Path, fps: float) -> None:
        import imageio.v2 as imageio

        self._writer = imageio.get_writer(
            path,
            format="FFMPEG",
            mode="I",
            fps=fps,
            codec="libx264",
            pixelformat="yuv420p",
            macro_block_size=2,  # the camera's sizes are even: no rescaling
            ffmpeg_log_level="error",
        )

    def append(self, image: Image.Image) -> None:
        self._writer.append_data(np.asarray(image))

    def close(self) -> None:
        self._writer.close()

    abort = close  # the half-written file is removed with its temporary name


class _GifWriter:
    """A looping GIF through Pillow; each frame is reduced to its own 256-colour palette."""

    def __init__(self, path: Path, fps: float) -> None:
        self._path, self._fps = path, fps
        self._frames: list[Image.Image] = []

    def append(self, image: Image.Image) -> None:
        self._frames.append(image.quantize(256, method=Image.Quantize.FASTOCTREE))

    def close(self) -> None:
        if not self._frames:
            return
        # GIF delays are whole centiseconds: alternate them (30 fps: 30, 40, 30 ms, ...) so that
        # the video keeps to the simulated clock on average.
        ticks_cs = np.round(np.arange(len(self._frames) + 1) * 100.0 / self._fps)
        durations_ms = (10 * np.diff(ticks_cs)).astype(int).tolist()
        first, *rest = self._frames
        first.save(self._path, format="GIF", save_all=True, append_images=rest, duration=durations_ms, loop=0)

    def abort(self) -> None:
        self._frames.clear()


@contextlib.contextmanager
def _opened_writer(suffix: str, path: Path, fps: float) -> Iterator[VideoWriter]:
    writer: VideoWriter = _Mp4Writer(path, fps) if suffix == ".mp4" else _GifWriter(path, fps)
    try:
        yield writer
    except BaseException:
        writer.abort()
        raise
    writer.close()


@contextlib.contextmanager
def _replaced_atomically(path: Path) -> Iterator[Path]:
    """A temporary path beside ``path`` (same suffix, for the encoder), renamed over ``path``
    when the block succeeds and removed when it fails."""
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as exc:
        raise ConfigError(f"cannot write video {path}: {exc.strerror or exc}") from None
    finally:
        remove_quietly(tmp)
