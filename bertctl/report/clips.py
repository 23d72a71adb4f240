"""Short animated GIF clips of the gaits for the HTML report, kept in ``bertctl_trajectories``.

A clip is one whole evaluation episode (the first evaluation seed, ``EVAL_SEED_BASE``, so it
shows an episode ``evaluate`` also measured) filmed on the study's engine by the tracking camera at
``CLIP_FPS`` frames per second and ``CLIP_CAMERA``'s size: a CPG gait through
``bertctl.robot.video.record_video``, an RL policy through ``bertctl.rl.replay``
(filmed at the video defaults, then reduced to the clip's rate and size). The GIF's bytes are
stored as an ``.npz`` (array ``gif``) under the candidate ``<candidate>#clip``, so a second
report embeds them without rendering again.
"""

from __future__ import annotations

import io
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from bertctl.core.config import GaitConfig
from bertctl.core.cpg import CpgParams
from bertctl.report.trajectories import trajectory_of
from bertctl.robot.viewer import CameraSettings

if TYPE_CHECKING:
    import sqlalchemy as sa

    from bertctl.core.model import RobotModel

__all__ = ["CLIP_CAMERA", "CLIP_FPS", "CLIP_SUFFIX", "clip_of", "cpg_clip", "policy_clip"]

CLIP_FPS = 15.0
# the video's own frame size (480x360): at 240x180 the speed written on a frame could not be read
CLIP_CAMERA = CameraSettings()
# the stored candidate name of a clip, "<candidate>#clip-480x360": a clip stored at another size
# is filmed again, not embedded
CLIP_SUFFIX = f"#clip-{CLIP_CAMERA.width_px}x{CLIP_CAMERA.height_px}"

Render = Callable[[Path], None]  # films an episode into the ``.gif`` at the path


def clip_of(engine: sa.Engine, study_name: str, candidate: str, seed: int, render: Render) -> tuple[bytes, bool]:
    """The stored GIF clip of ``candidate``, filmed with ``render`` (and stored) first if there
    is none.

    Returns:
        The GIF's bytes, and whether this call rendered them.

    Raises:
        StorageFault: the database failed while reading or writing.
        ConfigError, SimulationError: the episode could not be filmed.
    """

    def record() -> bytes:
        with tempfile.TemporaryDirectory(prefix="bertctl-clip-") as folder:
            path = Path(folder) / "clip.gif"
            render(path)
            gif = path.read_bytes()
        buffer = io.BytesIO()
        np.savez(buffer, gif=np.frombuffer(gif, dtype=np.uint8))
        return buffer.getvalue()

    arrays, rendered = trajectory_of(engine, study_name, candidate + CLIP_SUFFIX, seed, record)
    return arrays["gif"].tobytes(), rendered


def cpg_clip(
    gait: GaitConfig, params: CpgParams, seed: int, model: RobotModel | None = None, rigid: bool = False
) -> Render:
    """A ``Render`` that films one trial of ``params`` on ``seed`` (headless, on ``model``'s engine)
    on the robot ``model`` (a ``RobotModel``; None: the default) with springs or ``rigid``."""

    def render(path: Path) -> None:
        from bertctl.robot.video import VideoSettings, record_video

        video = VideoSettings(fps=CLIP_FPS, camera=CLIP_CAMERA)
        record_video(gait, params, path, seed=seed, video=video, model=model, rigid=rigid)

    return render


def policy_clip(storage_url: str, run_id: int, seed: int) -> Render:
    """A ``Render`` that films one deterministic episode of RL run ``run_id``'s policy."""

    def render(path: Path) -> None:
        from bertctl.rl.replay import PolicyReplayRequest, replay_policy

        full = path.with_name("full.gif")
        replay_policy(PolicyReplayRequest(run_id=run_id, storage=storage_url, seed=seed, video=full))
        _reduce(full, path, CLIP_FPS, (CLIP_CAMERA.width_px, CLIP_CAMERA.height_px))

    return render


def _reduce(source: Path, target: Path, fps: float, size_px: tuple[int, int]) -> None:
    """``source``'s GIF at ``fps`` (frames taken at that rate of its clock) and ``size_px``."""
    from PIL import Image, ImageSequence

    with Image.open(source) as gif:
        frames, times_ms, clock_ms = [], [], 0.0
        for frame in ImageSequence.Iterator(gif):
            times_ms.append(clock_ms)
            clock_ms += frame.info.get("duration", 1000.0 / fps)
            frames.append(frame.convert("RGB"))
    kept, due_ms = [], 0.0
    for frame, at_ms in zip(frames, times_ms, strict=True):
        if at_ms + 1e-6 >= due_ms:
            small = frame.resize(size_px, Image.Resampling.BILINEAR)
            kept.append(small.quantize(256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE))
            due_ms += 1000.0 / fps
    ticks_cs = np.round(np.arange(len(kept) + 1) * 100.0 / fps)  # whole centiseconds, as video.py
    durations_ms = (10 * np.diff(ticks_cs)).astype(int).tolist()
    kept[0].save(target, format="GIF", save_all=True, append_images=kept[1:], duration=durations_ms, loop=0)
