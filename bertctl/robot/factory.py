"""Which backend a command runs on: the PyBullet model, a robot driver or the fake robot, and what it describes.

Every command that runs trials (``optimize``, ``evaluate``, ``train-*``, ``report``'s trajectory)
builds its backend here, so a new backend is one entry of ``BACKENDS`` and one branch of
``make_backend``. ``fake`` is ``bertctl.robot.fake_backend.FakeBackend``: a numpy stand-in for
testing the tooling without PyBullet, not a model of bert.

The simulated robot is a robot model (``bertctl.core.model``, ``--model``) and, for the
no-spring ablation, ``rigid`` joints (``ActuatorParams.rigid``); ``robot_description`` records
both in a study's provenance. The fake backend and the hardware ignore the model (the real robot
is what it is); the study still records the one it was asked for.

Every function here takes the robot model as a ``RobotModel``: a name or a file becomes one
where it enters (``bertctl.core.model.resolve_model``, called by the CLI's ``--model``), and
travels as that object; nothing here reads a model file again. ``None`` is the default model,
for callers (tests, benches) that have none.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import TYPE_CHECKING, Any

from bertctl.core.model import RobotModel, load_model
from bertctl.errors import ConfigError, UnknownNameError

if TYPE_CHECKING:
    from bertctl.robot.backend import Backend
    from bertctl.robot.mujoco_sim import MujocoSim
    from bertctl.robot.pybullet_sim import PyBulletSim, SimSettings

__all__ = ["BACKENDS", "check_backend", "make_backend", "robot_description", "sim_backend"]

BACKENDS: tuple[str, ...] = ("sim", "hardware", "fake")


def _or_default(model: RobotModel | None) -> RobotModel:
    """``model``, or the default model where there is none."""
    return model if model is not None else load_model()


def check_backend(kind: str, robot: str | None) -> None:
    """A known backend, with the robot's address where it needs one.

    Raises:
        UnknownNameError, ConfigError: otherwise.
    """
    if kind not in BACKENDS:
        raise UnknownNameError(f"unknown backend {kind!r}; known: {', '.join(BACKENDS)}")
    if kind == "hardware" and not robot:
        raise ConfigError("--backend hardware needs --robot HOST:PORT")


def sim_backend(
    model: RobotModel | None = None, *, rigid: bool = False, settings: SimSettings | None = None
) -> PyBulletSim | MujocoSim:
    """The simulated bert of ``model`` (None: the default; rigid joints with ``rigid``), with
    ``settings``, on the model's engine: a ``PyBulletSim`` or a ``MujocoSim``.

    Raises:
        ConfigError: a model the physics step cannot hold.
        ModelError: the URDF is missing or broken.
    """
    from bertctl.core.actuator import ActuatorParams

    resolved = _or_default(model)
    actuator = ActuatorParams.from_model(resolved, rigid=rigid)
    if resolved.engine == "mujoco":
        from bertctl.robot.mujoco_sim import MujocoSim

        return MujocoSim(settings, actuator, model=resolved)
    from bertctl.robot.pybullet_sim import PyBulletSim

    return PyBulletSim(settings, actuator, model=resolved)


def make_backend(
    kind: str = "sim",
    robot: str | None = None,
    token: str | None = None,
    model: RobotModel | None = None,
    *,
    rigid: bool = False,
) -> Backend:
    """The backend trials run on: the simulated bert of ``model`` on its engine (None: the default; rigid
    joints with ``rigid``), a robot driver at ``robot``, or the fake robot (a worker process
    builds its own from the same ``kind`` and model). The fake robot and the hardware ignore
    the model.

    Raises:
        UnknownNameError, ConfigError: see ``check_backend``; a model the physics step cannot hold.
    """
    check_backend(kind, robot)
    if kind == "hardware":
        from bertctl.hardware.client import HardwareBackend

        return HardwareBackend(robot or "", token=token)
    if kind == "fake":
        from bertctl.robot.fake_backend import FakeBackend

        return FakeBackend()
    return sim_backend(model, rigid=rigid)


def robot_description(model: RobotModel, *, rigid: bool = False) -> dict[str, Any]:
    """The robot model and trial rules a study runs with (stored for provenance): the model's
    parameters (``model``), the actuator they make (``actuator``, with ``rigid``), the leg
    geometry, CPG, simulation, noise and trial settings."""
    from bertctl.core.actuator import ActuatorParams
    from bertctl.core.cpg import CpgSettings
    from bertctl.core.noise import NoiseSettings
    from bertctl.robot.pybullet_sim import SimSettings
    from bertctl.robot.trial import TrialSettings

    sim = asdict(SimSettings())
    sim["urdf_path"] = str(sim["urdf_path"])
    return {
        "model": model.as_dict(),
        "actuator": ActuatorParams.from_model(model, rigid=rigid).as_dict(),
        "geometry": asdict(model.geometry()),
        "cpg": asdict(CpgSettings()),
        "simulation": sim,
        "noise": asdict(NoiseSettings()),
        "trial": asdict(TrialSettings()),
    }
