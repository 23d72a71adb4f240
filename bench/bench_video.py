"""Benchmark: the wall time of filming a full 5 s hand-tuned trot (150 frames at 30 fps).

Prints, for the plain trial and for an .mp4 and a .gif of it, the wall time from the first step
to the renamed file, and what one frame costs (render, overlay, encode). Target: at most 30 s
per video on the project's 2-core machine.

Run: .venv/bin/python bench/bench_video.py [--width 480 --height 360]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

TARGET_S = 30.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--width", type=int, default=480)
    parser.add_argument("--height", type=int, default=360)
    args = parser.parse_args()

    from bertctl.core.config import load_gait
    from bertctl.robot.pybullet_sim import PyBulletSim
    from bertctl.robot.trial import run_trial
    from bertctl.robot.video import VideoSettings, record_video
    from bertctl.robot.viewer import CameraSettings

    gait, sim = load_gait("trot"), PyBulletSim()
    video = VideoSettings(camera=CameraSettings(width_px=args.width, height_px=args.height))
    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"
    print(f"machine: {machine}; frames {args.width}x{args.height}")
    start = time.perf_counter()
    plain = run_trial(gait, gait.hand_tuned, sim, seed=0)
    plain_s = time.perf_counter() - start
    print(f"plain trial: {plain_s:6.2f} s wall ({plain.duration_s:g} s simulated)")
    with tempfile.TemporaryDirectory() as folder:
        for suffix in (".mp4", ".gif"):
            result = record_video(
                gait, gait.hand_tuned, Path(folder) / f"trot{suffix}", seed=0, backend=sim, video=video
            )
            assert result.trial.speed_mps == plain.speed_mps, "filming changed the trial"
            per_frame_ms = 1e3 * (result.wall_s - plain_s) / result.frames
            size_mb = result.path.stat().st_size / 1e6
            verdict = "ok" if result.wall_s <= TARGET_S else f"OVER the {TARGET_S:g} s target"
            print(
                f"{suffix} video: {result.wall_s:6.2f} s wall, {result.frames} frames at {result.fps:g} fps, "
                f"{per_frame_ms:5.1f} ms per frame over the plain trial, {size_mb:.1f} MB ({verdict})"
            )
    sim.close()


if __name__ == "__main__":
    main()
