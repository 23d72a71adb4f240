"""The MuJoCo backend: bert's URDF in MuJoCo, driven through the series-elastic actuator model.

The same robot as ``PyBulletSim`` on another engine: the actuators, the command path and the
noise are the numpy core's, unchanged; MuJoCo only integrates the rigid bodies and the contacts.
Every physics step reads the joints (two struct unpacks, ``_joint_io``), integrates the motors
(``bertctl.core.actuator.sea_step``), writes the joint torques into ``qfrc_applied`` and calls
``mj_step`` once. ``qfrc_applied`` rather than motor actuators: it is the same one write, and
``mj_step`` then has no actuator stage to run. The model applied to MuJoCo is
``bertctl.robot.mujoco_model``'s; the engine's settings are PyBullet's ``SimSettings``.
"""

from __future__ import annotations

import logging
import math
import struct
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

from bertctl.core.actuator import ActuatorParams, urdf_from_paper
from bertctl.core.controller import standing_motor_targets_rad
from bertctl.core.kinematics import LegGeometry
from bertctl.core.model import RobotModel
from bertctl.core.noise import TrialNoise
from bertctl.core.sensors import Sensors, TrackingSample
from bertctl.errors import ConfigError, SimulationError
from bertctl.robot.mujoco_model import build_bert, place_floor, set_trunk_mass
from bertctl.robot.mujoco_render import MujocoFrames, MujocoWindow, open_window
from bertctl.robot.pybullet_model import TO_PAPER
from bertctl.robot.pybullet_world import GRAVITY_MPS2
from bertctl.robot.sim_settings import SimSettings, check_physics_step, spring_rates
from bertctl.robot.simulated_robot import SimulatedRobot, track_peaks
from bertctl.robot.viewer import CameraSettings

__all__ = ["MujocoSim"]

_log = logging.getLogger(__name__)

_FOOT_CLEARANCE_M = 0.012 + 0.001  # foot radius plus 1 mm so the robot starts in the air
# MuJoCo's own verdict on a step: a position, velocity or acceleration non-finite or above 1e10
_BADQPOS, _BADQVEL, _BADQACC = (
    int(mujoco.mjtWarning.mjWARN_BADQPOS),
    int(mujoco.mjtWarning.mjWARN_BADQVEL),
    int(mujoco.mjtWarning.mjWARN_BADQACC),
)


_EIGHT_DOUBLES = struct.Struct("=8d")  # the eight joints' values, as MjData holds them (float64, in a row)


def _joint_io(index: slice | np.ndarray) -> tuple[Callable[..., Any], Callable[..., None], int]:
    """How the step loop reads and writes the eight joints' values in an MjData array
    (``qpos``, ``qvel``, ``qfrc_applied``) at ``index``: ``read(array, at)`` and
    ``write(array, at, *values)``, and ``at``. Where the joints run in a row (bert's URDF), they
    are the eight doubles' struct unpacked from and packed into the array's memory at their
    byte offset (0.6 us a physics step less than a numpy slice's ``tolist`` and assignment; the
    same bits); otherwise numpy's indexing."""
    if isinstance(index, slice) and index.step is None and index.stop - index.start == 8:
        return _EIGHT_DOUBLES.unpack_from, _EIGHT_DOUBLES.pack_into, index.start * _EIGHT_DOUBLES.size // 8

    def read(array: np.ndarray, _at: int) -> list[float]:
        return array[index].tolist()

    def write(array: np.ndarray, _at: int, *values: float) -> None:
        array[index] = values

    return read, write, 0


def _log_warning(text: str) -> None:
    _log.warning("MuJoCo: %s", text)


def _route_warnings() -> None:
    """MuJoCo writes its C-level warnings (a non-convex line search in a diverging step) to
    stdout unless a handler is set: the library logs them instead (a handler already set is kept)."""
    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(_log_warning)


class MujocoSim(SimulatedRobot):
    """A MuJoCo simulation of bert (headless, or in MuJoCo's viewer); implements ``bertctl.robot.Backend`` (its
    engine-free half is ``SimulatedRobot``'s, as ``PyBulletSim``'s is).

    The constructor is ``PyBulletSim``'s and so are the trial's semantics (settling, noise,
    tracking, peaks, sensors). The model runs on MuJoCo whatever its ``engine`` says
    (``self.model.engine`` is ``"mujoco"``).

    Frames (``render_rgb``) and MuJoCo's passive viewer (``SimSettings.gui``) come from
    ``bertctl.robot.mujoco_render``, which reads the simulation and changes nothing in it.

    Raises:
        ConfigError: the rigid ablation was asked for (PyBullet's alone), a window with no
            display, or the physics step is too coarse for the springs.
        ModelError: the URDF is missing or lacks a joint.
    """

    engine = "mujoco"
    supports_render = True  # a RenderableBackend: ``render_rgb`` films the tracking camera

    def __init__(
        self,
        settings: SimSettings | None = None,
        actuator: ActuatorParams | None = None,
        geometry: LegGeometry | None = None,
        model: RobotModel | str | None = None,
    ) -> None:
        self._configure(settings, actuator, geometry, model)
        if self.actuator.rigid:
            raise ConfigError("the rigid ablation (a stiff transmission) needs the pybullet engine")
        _route_warnings()
        self.bert = build_bert(self.settings, self.model)
        self._m = self.bert.model
        self.data = mujoco.MjData(self._m)
        self._qsel, self._vsel = self.bert.joint_qpos, self.bert.joint_dofs
        self._joint_io = _joint_io(self._qsel), _joint_io(self._vsel)  # the step loop's reads and write
        q_standing = urdf_from_paper(standing_motor_targets_rad(self.geometry))
        self.spring_frequency_radps, self.damping_rate_per_s = self._natural_rates(q_standing)
        check_physics_step(self.dt_s, self.actuator, self.spring_frequency_radps, self.damping_rate_per_s)
        self.total_mass_kg = sum(float(v) for v in self._m.body_mass[1:])
        self._feet = self.bert.foot_geoms
        self._frames: MujocoFrames | None = None  # drawn on the first ``render_rgb``
        self._window: MujocoWindow | None = None
        if self.settings.gui:
            self._window = open_window(self.settings, self.model, self.bert)
        self._init_state()

    # -- Backend contract ---------------------------------------------------------------
    def reset(self, noise: TrialNoise, standing_targets_rad: np.ndarray, start_x_m: float | None = None) -> Sensors:
        m, d = self._m, self.data
        mujoco.mj_resetData(m, d)  # also forgets the solver's warm start: a seed gives the same episode
        place_floor(self.bert, noise.settings.floor_roughness_m, noise.floor_seed)
        self._apply_dynamics_noise(noise)
        x0 = (self.settings.start_x_m if start_x_m is None else start_x_m) + noise.start_xy_m[0]
        base_z = -self.geometry.nominal_foot_z_m + _FOOT_CLEARANCE_M
        half_yaw = 0.5 * noise.start_yaw_rad
        d.qpos[0:7] = [x0, noise.start_xy_m[1], base_z, math.cos(half_yaw), 0.0, 0.0, math.sin(half_yaw)]
        targets = np.asarray(standing_targets_rad, dtype=float)
        d.qpos[self._qsel] = urdf_from_paper(targets + noise.joint_offsets_rad)
        d.qvel[:] = 0.0
        self._begin_trial(noise, targets)
        self._run_physics(round(self.settings.settle_s * self.settings.physics_hz), track=False)
        return self._start_clock()

    def advance(self, duration_s: float) -> tuple[TrackingSample, ...]:
        samples = super().advance(duration_s)
        if self._window is not None:
            self._window.show(self.bert, self.data, self._step * self.dt_s)
        return samples

    def render_rgb(self, camera: CameraSettings | None = None) -> np.ndarray:
        """The tracking camera's view now, ``(height_px, width_px, 3)`` uint8 RGB, drawn offscreen;
        it changes nothing in the simulation.

        Raises:
            ConfigError: no OpenGL context to draw in (``MUJOCO_GL``).
        """
        camera = camera or CameraSettings()
        size_px = (camera.width_px, camera.height_px)
        if self._frames is None or size_px[0] > self._frames.size_px[0] or size_px[1] > self._frames.size_px[1]:
            self._close_frames()
            self._frames = MujocoFrames(self.settings, self.model, self.bert, size_px)
        return self._frames.render(self.data, camera)

    def sensors(self) -> Sensors:
        d = self.data
        q = TO_PAPER @ d.qpos[self._qsel]
        qd = TO_PAPER @ d.qvel[self._vsel]
        # the free joint's linear velocity is the world frame's, its angular velocity the body's
        specific_force = (d.qvel[0:3] - self._lin_before) / self._period_s + np.array([0.0, 0.0, GRAVITY_MPS2])
        touching = self._touching()
        return self._read_out(
            q,
            qd,
            self._sea_torque_nm(q, qd),
            (self._trunk_rotation().T @ specific_force, d.qvel[3:6].copy()),
            (np.array([g in touching for g in self._feet]), not touching.isdisjoint(self.bert.trunk_geoms)),
        )

    def trunk_on_ground(self) -> bool:
        return not self._touching().isdisjoint(self.bert.trunk_geoms)

    def close(self) -> None:
        """Close the viewer and the drawing context, where there are (MjModel and MjData are
        freed with the object)."""
        self._close_frames()
        if getattr(self, "_window", None) is not None:
            self._window.close()
            self._window = None

    # -- internals ----------------------------------------------------------------------
    def _start_clock(self) -> Sensors:
        if self._window is not None:
            self._window.start_clock()
        return super()._start_clock()

    def _close_frames(self) -> None:
        if getattr(self, "_frames", None) is not None:
            self._frames.close()
            self._frames = None

    def _natural_rates(self, q_standing_urdf: np.ndarray) -> tuple[float, float]:
        """``spring_rates`` on MuJoCo's joint mass matrix in the standing pose."""
        m, d = self._m, self.data
        d.qpos[self._qsel] = q_standing_urdf
        mujoco.mj_forward(m, d)
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, full)
        dofs = np.arange(m.nv)[self._vsel]
        return spring_rates(full[np.ix_(dofs, dofs)], self.actuator)

    def _apply_dynamics_noise(self, noise: TrialNoise) -> None:
        set_trunk_mass(self.bert, self.data, noise.trunk_mass_scale)
        ground = self.settings.ground_friction
        for geom, friction, scale in zip(self._feet, self.model.foot_friction, noise.foot_friction_scale, strict=True):
            self._m.geom_friction[geom, 0] = friction * scale * ground  # PyBullet's product (mujoco_model)

    def _trunk_velocity_mps(self) -> list[float]:
        return self.data.qvel[0:3].tolist()

    def _run_physics(self, steps: int, *, track: bool) -> None:
        """The hot path: two joint reads, the actuator model, one write, one ``mj_step``; on
        Python floats, as ``PyBulletSim``'s (an 8-element numpy call costs about 1 us)."""
        m, d = self._m, self.data
        qpos, qvel, qfrc, step = d.qpos, d.qvel, d.qfrc_applied, mujoco.mj_step
        (read_q, _, q_at), (read_qd, write, qd_at) = self._joint_io
        theta, theta_dot, target = self._motor_theta, self._motor_theta_dot, self._motor_target  # updated in place
        peak_q, peak_m = self._peak_q, self._peak_m
        sea, deliver = self._sea_step, self._path.deliver
        first = self._step
        for n in range(first, first + steps):
            deliver(n, target)
            q_urdf = read_q(qpos, q_at)
            qd_urdf = read_qd(qvel, qd_at)
            write(qfrc, qd_at, *sea(theta, theta_dot, target, q_urdf, qd_urdf))  # theta, theta_dot in place
            if self._push_steps_left:
                self._apply_push()
                step(m, d)
                if not self._push_steps_left:
                    d.xfrc_applied[self.bert.trunk_body, 0:3] = 0.0
            else:
                step(m, d)
            self._step = n + 1
            if track:  # ``_track``, inline: this runs at every physics step
                track_peaks(peak_q, peak_m, qd_urdf, theta_dot)
                if n + 1 >= self._next_track_step:
                    self._sample_tracking()

    def _apply_push(self) -> None:
        self.data.xfrc_applied[self.bert.trunk_body, 0:3] = self._push_force  # at the trunk's centre of mass
        self._push_steps_left -= 1

    def _trunk_rotation(self) -> np.ndarray:
        """The trunk's rotation matrix from its state now (``xmat`` lags a step behind ``qpos``)."""
        rotation = np.zeros(9)
        mujoco.mju_quat2Mat(rotation, self.data.qpos[3:7])
        return rotation.reshape(3, 3)

    def _touching(self) -> set[int]:
        """The geoms in contact now (robot geoms meet the floor only)."""
        contact = self.data.contact
        return set(contact.geom1.tolist()) | set(contact.geom2.tolist())

    def _sample_tracking(self) -> None:
        d = self.data
        warnings, qpos = d.warning.number.tolist(), d.qpos.tolist()
        # a non-finite coordinate makes the sum non-finite (a finite one past 1e10 is MuJoCo's warning)
        if warnings[_BADQPOS] or warnings[_BADQVEL] or warnings[_BADQACC] or not math.isfinite(sum(qpos)):
            raise SimulationError("the simulation diverged (non-finite state, or beyond MuJoCo's 1e10 bound)")
        w, x, y, z = qpos[3:7]
        rpy = np.array(
            [
                math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)),
                math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x)))),
                math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)),
            ]
        )
        self._record_tracking(np.array(qpos[0:3]), rpy)
