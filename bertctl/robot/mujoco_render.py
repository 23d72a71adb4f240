"""What is seen of a MuJoCo bert: the tracking camera's frames (offscreen) and MuJoCo's passive
viewer, the two faces ``bertctl.robot.viewer`` gives PyBullet's.

The physics model discards the URDF's visual shapes (``bertctl.robot.mujoco_model``: the shanks
have none to collide with), so what is drawn is a model of its own (``MujocoPicture``): the same
URDF, hip width and free trunk with the URDF's visual shapes and colours, and a checkered floor,
posed each frame from the simulation's ``qpos`` and floor (``mj_kinematics``). The simulation's
model and data are only read: a trial filmed or shown runs as it does unseen.

Offscreen frames need an OpenGL context: ``MUJOCO_GL`` where it is set (``egl``, ``osmesa`` or
``glfw``), else ``glfw`` on a display and ``egl`` without one. Chosen here, not when ``mujoco``
is first imported, so that the choice holds whichever module imported it first.
"""

from __future__ import annotations

import os
import sys
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

from bertctl.core.model import RobotModel
from bertctl.errors import ConfigError
from bertctl.robot.floor import FLOOR_CELL_M, FLOOR_LENGTH_M, FLOOR_WIDTH_M
from bertctl.robot.mujoco_model import MujocoBert
from bertctl.robot.pybullet_model import urdf_with_hip_width
from bertctl.robot.pybullet_world import JOINT_NAMES
from bertctl.robot.sim_settings import SimSettings
from bertctl.robot.viewer import FLOOR_RGB, CameraSettings

__all__ = ["MujocoFrames", "MujocoPicture", "MujocoWindow", "gl_context_class", "open_window"]

_COMPILER = '<mujoco><compiler fusestatic="false" discardvisual="false" angle="radian"/></mujoco>'
_VISUAL_GROUP = 1  # MuJoCo's URDF import puts the visual shapes in group 1, the collision shapes in 0
_HIDDEN_GROUP = 3  # not drawn (MuJoCo draws groups 0-2): the floor that does not collide
# PyBullet's checkers are 0.25 m: 4 repeats of the texture per metre draw them so (measured on a frame)
_TEXTURE_REPEAT_PER_M = 4.0
_GL_CHOICES = ("egl", "osmesa", "glfw", "glx")  # glx: through glfw, as mujoco itself takes it
_NO_DISPLAY = "no display for MuJoCo's viewer ($DISPLAY is unset): run without --gui"


def _has_display() -> bool:
    return not sys.platform.startswith("linux") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def gl_context_class() -> Callable[[int, int], Any]:
    """The OpenGL context offscreen frames are drawn in: ``MUJOCO_GL``'s where it is set, else
    ``glfw`` on a display and ``egl`` without one.

    Raises:
        ConfigError: a ``MUJOCO_GL`` that cannot draw offscreen, or whose library is missing.
    """
    choice = _gl_choice()
    if choice not in _GL_CHOICES:
        raise ConfigError(f"MUJOCO_GL={choice} cannot render a frame: set MUJOCO_GL to egl, osmesa or glfw")
    try:
        return _imported_context_class(choice)
    except (ImportError, OSError, AttributeError, RuntimeError) as exc:
        failure = _one_line(exc)
    raise ConfigError(f"cannot render on MuJoCo with MUJOCO_GL={choice} ({failure}): try MUJOCO_GL=egl")


def _imported_context_class(choice: str) -> Callable[[int, int], Any]:
    """MuJoCo's context class for ``choice`` (its module imports the GL library)."""
    if choice == "egl":
        from mujoco.egl import GLContext
    elif choice == "osmesa":
        from mujoco.osmesa import GLContext
    else:
        from mujoco.glfw import GLContext
    return GLContext


def _gl_choice() -> str:
    """``MUJOCO_GL`` where it is set, else ``glfw`` on a display and ``egl`` without one."""
    return os.environ.get("MUJOCO_GL", "").strip().lower() or ("glfw" if _has_display() else "egl")


def _opened_gl(size_px: tuple[int, int]) -> Any:
    """A current OpenGL context for frames up to ``size_px`` (``gl_context_class``'s).

    Raises:
        ConfigError: it cannot be made (no EGL device, no OSMesa library...), on one line: the
            failed context is dropped here, and what its finalizer would print with it.
    """
    context_class, failure = gl_context_class(), ""
    previous_hook, sys.unraisablehook = sys.unraisablehook, lambda _: None
    try:
        try:
            context = context_class(*size_px)
            context.make_current()
        except Exception as exc:  # the GL libraries' own error classes, sorted out below
            if not _is_gl_failure(exc):
                raise
            failure = _one_line(exc)
    finally:
        sys.unraisablehook = previous_hook  # the failed context is gone: its finalizer ran quietly
    if failure:
        raise ConfigError(f"cannot render on MuJoCo with MUJOCO_GL={_gl_choice()} ({failure}): try MUJOCO_GL=egl")
    return context


def _is_gl_failure(exc: Exception) -> bool:
    """Whether ``exc`` says OpenGL is missing or refused here (not a bug of ours)."""
    if isinstance(exc, ImportError | OSError | RuntimeError | AttributeError):
        return True
    try:
        from OpenGL.error import Error as OpenGLError
    except ImportError:
        return False
    return isinstance(exc, OpenGLError)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


class MujocoPicture:
    """bert as drawn: a render-only MuJoCo model of ``model``'s URDF with its visual shapes, and
    its data, posed from a simulation's (``pose``)."""

    def __init__(self, settings: SimSettings, model: RobotModel, bert: MujocoBert, size_px: tuple[int, int]) -> None:
        self.model = _picture_spec(settings, model, bert, size_px).compile()
        if self.model.nq != bert.model.nq:
            raise ConfigError(f"the drawn bert has {self.model.nq} positions, the simulated one {bert.model.nq}")
        self.data = mujoco.MjData(self.model)
        self.plane_geom = self.model.geom("floor_plane").id
        self.field_geom = self.model.geom("floor_field").id
        self.field_id = self.model.hfield("bumps").id
        self.trunk_body = int(self.model.body_parentid[self.model.jnt_bodyid[self.model.joint(JOINT_NAMES[0]).id]])

    def pose(self, bert: MujocoBert, data: mujoco.MjData) -> bool:
        """Pose the picture as the simulation stands now, its floor as laid for the trial.

        Returns:
            Whether the bumps changed (a drawing context must upload the heightfield again).
        """
        m, sim = self.model, bert.model
        rough = bool(sim.geom_conaffinity[bert.field_geom])
        m.geom_group[self.plane_geom] = _HIDDEN_GROUP if rough else 0
        m.geom_group[self.field_geom] = 0 if rough else _HIDDEN_GROUP
        changed = rough and not np.array_equal(m.hfield_data, sim.hfield_data)
        if changed:
            m.hfield_data[:] = sim.hfield_data
            m.geom_pos[self.field_geom] = sim.geom_pos[bert.field_geom]
            mujoco.mj_setConst(m, self.data)  # a world geom's pose is a constant, computed here
        self.data.qpos[:] = data.qpos
        mujoco.mj_kinematics(m, self.data)
        mujoco.mj_camlight(m, self.data)
        return changed

    def aim(self, camera: mujoco.MjvCamera, settings: CameraSettings) -> None:
        """Point a free ``camera`` as ``settings`` points PyBullet's: at the trunk's ground track,
        from PyBullet's yaw (0 looks along +y; MuJoCo's azimuth 0 along +x) and pitch."""
        camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        camera.lookat[:] = settings.target_m(tuple(self.data.xpos[self.trunk_body].tolist()))
        camera.distance = settings.distance_m
        camera.azimuth = settings.yaw_deg + 90.0
        camera.elevation = settings.pitch_deg
        self.model.vis.global_.fovy = settings.fov_deg


def _picture_spec(
    settings: SimSettings, model: RobotModel, bert: MujocoBert, size_px: tuple[int, int]
) -> mujoco.MjSpec:
    """The URDF with its visual shapes only, a free trunk and the floor (both of ``bert``'s
    surfaces: the plane, and a heightfield of its grid and size), lit and sized for ``size_px``."""
    text = urdf_with_hip_width(settings.urdf_path, model.hip_half_width_m) or settings.urdf_path.read_text("utf-8")
    root = ET.fromstring(text)
    root.insert(0, ET.fromstring(_COMPILER))
    spec = mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode"))
    for geom in [g for g in spec.geoms if g.group != _VISUAL_GROUP]:
        spec.delete(geom)
    for geom in spec.geoms:
        geom.group, geom.contype, geom.conaffinity = 0, 0, 0
    spec.joint(JOINT_NAMES[0]).parent.parent.add_freejoint()
    spec.compiler.fusestatic = True  # the physics model's bodies, so that its qpos poses this one
    _add_floor(spec, bert.model.hfield_size[bert.model.geom_dataid[bert.field_geom]].tolist())
    spec.visual.global_.offwidth, spec.visual.global_.offheight = size_px
    spec.visual.quality.offsamples = 0  # no multisampling: a software renderer's frame in half the time
    spec.visual.headlight.ambient, spec.visual.headlight.diffuse = [0.45] * 3, [0.5] * 3
    spec.worldbody.add_light(pos=[0.0, 0.0, 3.0], dir=[0.0, 0.3, -1.0], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    return spec


def _add_floor(spec: mujoco.MjSpec, field_size: list[float]) -> None:
    light, dark = ([c / 255.0 for c in rgb] for rgb in FLOOR_RGB)
    kind, builtin = mujoco.mjtTexture, mujoco.mjtBuiltin
    checker = {"builtin": builtin.mjBUILTIN_CHECKER, "rgb1": light, "rgb2": dark, "width": 64, "height": 64}
    spec.add_texture(name="checker", type=kind.mjTEXTURE_2D, **checker)
    # a white sky, as PyBullet's renderer draws it
    spec.add_texture(type=kind.mjTEXTURE_SKYBOX, builtin=builtin.mjBUILTIN_FLAT, rgb1=[1.0] * 3, width=8, height=8)
    material = spec.add_material(name="floor", texrepeat=[_TEXTURE_REPEAT_PER_M] * 2, texuniform=True)
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "checker"
    # the physics model's grid (``mujoco_model``: rows along y, columns along x) and size
    field = spec.add_hfield(name="bumps", nrow=round(FLOOR_WIDTH_M / FLOOR_CELL_M) + 1)
    field.ncol, field.size = round(FLOOR_LENGTH_M / FLOOR_CELL_M) + 1, field_size
    field.userdata = [0.0] * (field.nrow * field.ncol)
    for name, kind in (("plane", mujoco.mjtGeom.mjGEOM_PLANE), ("field", mujoco.mjtGeom.mjGEOM_HFIELD)):
        geom = spec.worldbody.add_geom(name=f"floor_{name}", type=kind, size=[0.0, 0.0, 1.0], material="floor")
        geom.contype, geom.conaffinity = 0, 0
        if kind == mujoco.mjtGeom.mjGEOM_HFIELD:
            geom.hfieldname, geom.group = "bumps", _HIDDEN_GROUP


class MujocoFrames:
    """The tracking camera's frames of a MuJoCo bert, drawn offscreen (``MujocoSim.render_rgb``).

    Args:
        settings, model, bert: the simulation's settings, robot model and compiled bert.
        size_px: the largest frame (width, height) it will draw.

    Raises:
        ConfigError: no OpenGL context (``gl_context_class``), or MuJoCo cannot draw in it.
    """

    def __init__(self, settings: SimSettings, model: RobotModel, bert: MujocoBert, size_px: tuple[int, int]) -> None:
        self.size_px = size_px
        self._bert = bert
        self.picture = MujocoPicture(settings, model, bert, size_px)
        self._gl = _opened_gl(size_px)
        try:
            self._context = mujoco.MjrContext(self.picture.model, mujoco.mjtFontScale.mjFONTSCALE_150)
        except mujoco.FatalError as exc:
            self.close()
            raise ConfigError(f"MuJoCo cannot draw with MUJOCO_GL={_gl_choice()} ({_one_line(exc)})") from None
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        self._scene = mujoco.MjvScene(self.picture.model, maxgeom=100)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False  # shadows double a software frame's time
        self._option, self._camera, self._perturb = mujoco.MjvOption(), mujoco.MjvCamera(), mujoco.MjvPerturb()

    def render(self, data: mujoco.MjData, camera: CameraSettings) -> np.ndarray:
        """What ``camera`` sees of the simulation's ``data`` now: ``(height_px, width_px, 3)``
        uint8 RGB.

        Raises:
            ConfigError: a frame larger than ``size_px``.
        """
        width, height = camera.width_px, camera.height_px
        if width > self.size_px[0] or height > self.size_px[1]:
            raise ConfigError(f"a {width}x{height} frame is larger than this renderer's {self.size_px}")
        self._gl.make_current()
        if self.picture.pose(self._bert, data):
            mujoco.mjr_uploadHField(self.picture.model, self._context, self.picture.field_id)
        self.picture.aim(self._camera, camera)
        everything = mujoco.mjtCatBit.mjCAT_ALL
        model, scene = self.picture.model, self._scene
        mujoco.mjv_updateScene(model, self.picture.data, self._option, self._perturb, self._camera, everything, scene)
        rect = mujoco.MjrRect(0, 0, width, height)
        mujoco.mjr_render(rect, scene, self._context)
        rgb = np.empty((height, width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(rgb, None, rect, self._context)
        return np.flipud(rgb).copy()  # OpenGL's rows run bottom up

    def close(self) -> None:
        """Free the drawing context (the object is unusable afterwards)."""
        context, self._context = getattr(self, "_context", None), None
        if context is not None:
            context.free()
        if getattr(self, "_gl", None) is not None:
            self._gl.free()
            self._gl = None


class MujocoWindow:
    """MuJoCo's passive viewer on a simulation: ``show`` after each control step draws the bert
    as it stands, the camera on the trunk, and waits until the wall clock catches up with the
    simulated one (real time), as PyBullet's window does (``bertctl.robot.viewer.follow_in_window``).

    Args:
        handle: ``mujoco.viewer.launch_passive``'s handle on ``picture``'s model and data (a fake
            in tests: ``lock``, ``sync``, ``is_running``, ``update_hfield``, ``cam``, ``close``).
        picture: the drawn bert (the viewer's mouse pushes act on it, not on the simulation).
        clock, sleep: the wall clock (seconds) and how to wait (injected in tests).
    """

    def __init__(
        self,
        handle: Any,
        picture: MujocoPicture,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.handle, self.picture, self._clock, self._sleep = handle, picture, clock, sleep
        self.wall_start_s = clock()

    def start_clock(self) -> None:
        """The trial clock starts now: real time is counted from here."""
        self.wall_start_s = self._clock()

    def show(self, bert: MujocoBert, data: mujoco.MjData, sim_time_s: float) -> None:
        """Draw ``data`` now (while the window is open), then wait for real time."""
        if self.handle.is_running():
            with self.handle.lock():
                changed = self.picture.pose(bert, data)
                self.handle.cam.lookat[:] = CameraSettings().target_m(
                    tuple(self.picture.data.xpos[self.picture.trunk_body].tolist())
                )
            if changed:
                self.handle.update_hfield(self.picture.field_id)
            self.handle.sync()
        ahead_s = sim_time_s - (self._clock() - self.wall_start_s)
        if ahead_s > 0:
            self._sleep(ahead_s)

    def close(self) -> None:
        self.handle.close()


def open_window(settings: SimSettings, model: RobotModel, bert: MujocoBert) -> MujocoWindow:
    """MuJoCo's passive viewer on a drawn bert, its camera where the tracking camera stands.

    Raises:
        ConfigError: no display ($DISPLAY unset), or the viewer cannot open here (macOS
            outside ``mjpython``).
    """
    if not _has_display():
        raise ConfigError(_NO_DISPLAY)
    import mujoco.viewer

    picture = MujocoPicture(settings, model, bert, (640, 480))
    try:
        handle = mujoco.viewer.launch_passive(picture.model, picture.data, show_left_ui=False, show_right_ui=False)
    except RuntimeError as exc:
        raise ConfigError(f"MuJoCo's viewer cannot open: {_one_line(exc)}") from None
    with handle.lock():
        picture.aim(handle.cam, CameraSettings())
    return MujocoWindow(handle, picture)
