"""Seeing a MuJoCo trial: the tracking camera's frames and clips as PyBullet's (framing, size,
rate, the one writer), MuJoCo's passive viewer at real time, and neither changing the trial.

Offscreen frames are drawn with EGL here (no display); the viewer is tested with a fake handle.
"""

from __future__ import annotations

import contextlib
import gc
import json
import sys
from collections.abc import Iterator
from pathlib import Path

import imageio.v2 as imageio
import mujoco
import numpy as np
import pytest
from PIL import Image

from bertctl.core.config import GaitConfig
from bertctl.core.controller import standing_motor_targets_rad
from bertctl.core.cpg import CpgSettings
from bertctl.core.model import load_model
from bertctl.core.noise import NoiseSettings, sample_noise
from bertctl.errors import ConfigError
from bertctl.report.clips import CLIP_FPS, cpg_clip
from bertctl.rl.env import ResidualCpgEnv
from bertctl.robot import mujoco_render, mujoco_sim
from bertctl.robot.mujoco_render import MujocoPicture, MujocoWindow
from bertctl.robot.mujoco_sim import MujocoSim
from bertctl.robot.sim_settings import SimSettings
from bertctl.robot.trial import TrialResult, TrialSettings, run_trial
from bertctl.robot.video import record_video
from bertctl.robot.viewer import CameraSettings
from tests.conftest import run_cli

pytestmark = pytest.mark.sim
SHORT = TrialSettings(duration_s=0.5)


@pytest.fixture(scope="module")
def mj() -> Iterator[MujocoSim]:
    backend = MujocoSim(model=load_model().with_engine("mujoco"))
    yield backend
    backend.close()


def _metrics(result: TrialResult) -> str:
    """The trial's numbers as JSON, comparable with ``==`` digit for digit (a NaN, which equals
    nothing, is written ``NaN``)."""
    data = result.as_dict()
    data.pop("wall_s")
    return json.dumps(data, sort_keys=True)


# -- clips ---------------------------------------------------------------------------------------
def test_a_short_mujoco_clip_has_pybullets_frame_count_size_and_rate(
    mj: MujocoSim, trot: GaitConfig, tmp_path: Path
) -> None:
    path = tmp_path / "trot.mp4"
    result = record_video(trot, trot.hand_tuned, path, seed=0, backend=mj, settings=SHORT)
    assert (result.frames, result.fps) == (15, 30.0)  # 0.5 s at 30 fps, as on PyBullet
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]
    reader = imageio.get_reader(path)
    assert reader.get_meta_data()["fps"] == 30.0
    frames = [frame[..., :3] for frame in reader]
    assert len(frames) == 15
    assert frames[0].shape == (360, 480, 3) and frames[0].dtype == np.uint8
    first, last = frames[0].astype(int), frames[-1].astype(int)
    assert np.abs(first[60:] - last[60:]).mean() > 1.0  # the robot and the floor under it moved


def test_filming_on_mujoco_does_not_change_the_trial(mj: MujocoSim, trot: GaitConfig, tmp_path: Path) -> None:
    plain = run_trial(trot, trot.hand_tuned, mj, seed=4, settings=SHORT, record=True)
    filmed = record_video(trot, trot.hand_tuned, tmp_path / "t.gif", seed=4, backend=mj, settings=SHORT, record=True)
    assert filmed.frames == 15
    assert _metrics(filmed.trial) == _metrics(plain)
    assert plain.trajectory is not None and filmed.trial.trajectory is not None
    for key, values in plain.trajectory.items():
        np.testing.assert_array_equal(filmed.trial.trajectory[key], values, err_msg=key)


def test_report_clips_and_the_envs_frames_come_from_mujoco_on_a_mujoco_model(trot: GaitConfig, tmp_path: Path) -> None:
    path = tmp_path / "clip.gif"
    cpg_clip(trot, trot.hand_tuned, 0, load_model().with_engine("mujoco"))(path)
    with Image.open(path) as gif:  # a whole 5 s episode at the clip's 15 fps and size
        assert (gif.n_frames, gif.size) == (round(TrialSettings().duration_s * CLIP_FPS), (480, 360))
    env = ResidualCpgEnv("trot", trot.hand_tuned, render_mode="rgb_array", settings=SHORT, engine="mujoco")
    try:
        env.reset(seed=0)
        first = env.render()
        for _ in range(5):
            env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        assert env.backend.engine == "mujoco"
        assert (
            isinstance(first, np.ndarray) and first.shape == (360, 480, 3) and not np.array_equal(first, env.render())
        )
    finally:
        env.close()


def test_the_mujoco_camera_stands_where_pybullets_does(mj: MujocoSim) -> None:
    """Same framing: MuJoCo's free camera, aimed from ``CameraSettings``, sits at the eye of
    PyBullet's view matrix for the same settings."""
    from pybullet_utils import bullet_client

    camera = CameraSettings(yaw_deg=37.0, pitch_deg=-25.0, distance_m=1.1)
    picture = MujocoPicture(mj.settings, mj.model, mj.bert, (480, 360))
    picture.pose(mj.bert, mj.data)
    free, scene = mujoco.MjvCamera(), mujoco.MjvScene(picture.model, maxgeom=100)
    picture.aim(free, camera)
    mujoco.mjv_updateScene(
        picture.model, picture.data, mujoco.MjvOption(), None, free, mujoco.mjtCatBit.mjCAT_ALL, scene
    )
    client = bullet_client.BulletClient()
    target = camera.target_m(tuple(picture.data.xpos[picture.trunk_body].tolist()))
    view = np.array(
        client.computeViewMatrixFromYawPitchRoll(target, camera.distance_m, camera.yaw_deg, camera.pitch_deg, 0.0, 2)
    ).reshape(4, 4)  # column-major: rows of this array are the matrix's columns
    rotation, translation = view[:3, :3].T, view[3, :3]
    eye_m = -rotation.T @ translation
    eyes_m = (np.asarray(scene.camera[0].pos) + scene.camera[1].pos) / 2  # a stereo pair about the head
    np.testing.assert_allclose(eyes_m, eye_m, atol=1e-6)
    assert picture.model.vis.global_.fovy == camera.fov_deg


def test_the_drawn_floor_is_the_trials_bumps_or_the_plane(mj: MujocoSim) -> None:
    standing = standing_motor_targets_rad(mj.geometry)
    frames, picture = [], MujocoPicture(mj.settings, mj.model, mj.bert, (480, 360))
    for roughness_m, seed in ((0.0, 0), (0.01, 1), (0.01, 2)):
        mj.reset(sample_noise(NoiseSettings(floor_roughness_m=roughness_m), np.random.default_rng(seed)), standing)
        frames.append(mj.render_rgb().astype(int))
        picture.pose(mj.bert, mj.data)
        shown = picture.field_geom if roughness_m else picture.plane_geom
        assert [picture.model.geom_group[g] < 3 for g in (picture.plane_geom, picture.field_geom)] == [
            g == shown for g in (picture.plane_geom, picture.field_geom)
        ]  # MuJoCo draws groups 0-2
        drawn_groups = np.array([1, 1, 1, 0, 0, 0], dtype=np.uint8)  # what MuJoCo draws
        for x, y in ((-0.5, 0.3), (0.2, -0.4), (1.0, 0.1)):  # away from the robot
            start, down = np.array([x, y, 1.0]), np.array([0.0, 0.0, -1.0])
            floor = mujoco.mj_rayHfield(mj.bert.model, mj.data, mj.bert.field_geom, start, down) if roughness_m else 1.0
            hit = np.zeros(1, np.int32)
            assert mujoco.mj_ray(picture.model, picture.data, start, down, drawn_groups, 1, -1, hit) == pytest.approx(
                floor, abs=1e-9
            )
    flat, rough, other = frames
    assert np.abs(flat[200:] - rough[200:]).mean() > 1.0 and np.abs(rough[200:] - other[200:]).mean() > 1.0


def test_no_opengl_is_one_line_naming_mujoco_gl(
    monkeypatch: pytest.MonkeyPatch, capfd: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    monkeypatch.setenv("MUJOCO_GL", "disable")
    with contextlib.closing(MujocoSim()) as backend, pytest.raises(ConfigError, match="MUJOCO_GL=disable"):
        backend.render_rgb()
    path = tmp_path / "t.mp4"
    code, _, err = run_cli(capfd, "simulate", "trot", "--engine", "mujoco", "--seconds", "0.1", "--video", str(path))
    assert code == 2 and "MUJOCO_GL" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1 and not path.exists()


def test_a_context_that_fails_is_refused_on_one_line_without_its_finalizers_noise(
    mj: MujocoSim, monkeypatch: pytest.MonkeyPatch
) -> None:
    class Broken:  # as mujoco.osmesa's without its library: fails in __init__, then in __del__
        def __init__(self, width: int, height: int) -> None:
            raise RuntimeError("Failed to create OSMesa GL context.")

        def __del__(self) -> None:
            raise AttributeError("'GLContext' object has no attribute '_context'")

    unraisable: list[object] = []  # what Python would print as "Exception ignored in ..."
    monkeypatch.setattr(sys, "unraisablehook", unraisable.append)
    monkeypatch.setattr(mujoco_render, "gl_context_class", lambda: Broken)
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    with pytest.raises(ConfigError, match=r"MUJOCO_GL=osmesa \(Failed to create OSMesa"):
        mujoco_render.MujocoFrames(mj.settings, mj.model, mj.bert, (480, 360))
    gc.collect()
    assert unraisable == []


# -- the viewer ----------------------------------------------------------------------------------
class FakeHandle:
    """``launch_passive``'s handle as ``MujocoWindow`` uses it."""

    def __init__(self) -> None:
        self.cam, self.syncs, self.uploads, self.running, self.closed = mujoco.MjvCamera(), 0, [], True, False

    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        yield

    def sync(self) -> None:
        self.syncs += 1

    def is_running(self) -> bool:
        return self.running

    def update_hfield(self, hfield_id: int) -> None:
        self.uploads.append(hfield_id)

    def close(self) -> None:
        self.closed = True


class FakeClock:
    def __init__(self) -> None:
        self.now_s, self.slept_s = 100.0, []

    def __call__(self) -> float:
        return self.now_s

    def sleep(self, seconds: float) -> None:
        self.slept_s.append(seconds)
        self.now_s += seconds


def test_the_viewer_follows_the_trunk_and_waits_for_real_time(mj: MujocoSim) -> None:
    clock, handle = FakeClock(), FakeHandle()
    window = MujocoWindow(handle, MujocoPicture(mj.settings, mj.model, mj.bert, (64, 48)), clock, clock.sleep)
    window.start_clock()
    clock.now_s += 0.03  # the simulation took 30 ms of wall time for 100 ms of its own
    window.show(mj.bert, mj.data, 0.1)
    assert handle.syncs == 1 and clock.slept_s == pytest.approx([0.07])
    trunk = mj.data.qpos[0:2]
    np.testing.assert_allclose(handle.cam.lookat, [*trunk, CameraSettings().target_height_m])
    clock.now_s += 0.5  # behind real time: no wait
    window.show(mj.bert, mj.data, 0.2)
    handle.running = False  # the window was closed: the trial goes on at real time, unseen
    window.show(mj.bert, mj.data, 0.7)  # 0.6 s of wall time gone: 0.1 s to wait
    assert handle.syncs == 2 and clock.slept_s == pytest.approx([0.07, 0.1])
    window.close()
    assert handle.closed


def test_gui_on_mujoco_syncs_every_control_step_at_real_time(monkeypatch: pytest.MonkeyPatch, trot: GaitConfig) -> None:
    clock, handle = FakeClock(), FakeHandle()

    def fake_window(settings: SimSettings, model: object, bert: object) -> MujocoWindow:
        return MujocoWindow(handle, MujocoPicture(settings, model, bert, (64, 48)), clock, clock.sleep)

    monkeypatch.setattr(mujoco_sim, "open_window", fake_window)
    backend = MujocoSim(SimSettings(gui=True))
    try:
        shown = run_trial(trot, trot.hand_tuned, backend, seed=4, settings=SHORT)
    finally:
        backend.close()
    assert handle.closed
    assert handle.syncs == round(SHORT.duration_s * CpgSettings().rate_hz)  # one per control step
    assert sum(clock.slept_s) == pytest.approx(SHORT.duration_s)  # the fake clock only moves by sleeping
    with contextlib.closing(MujocoSim()) as unseen:
        assert _metrics(run_trial(trot, trot.hand_tuned, unseen, seed=4, settings=SHORT)) == _metrics(shown)


def test_gui_on_mujoco_without_a_display_is_one_line(
    monkeypatch: pytest.MonkeyPatch, capfd: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(ConfigError, match="no display for MuJoCo's viewer"):
        MujocoSim(SimSettings(gui=True))
    code, _, err = run_cli(capfd, "simulate", "trot", "--engine", "mujoco", "--seconds", "0.1", "--gui")
    assert code == 2 and "no display" in err and len(err.strip().splitlines()) == 1
