"""Which backend a command runs on: the PyBullet model, a robot driver or the fake robot, and what it describes.

Every command that runs trials (``optimize``, ``evaluate``, ``train-*``, ``report``'s trajectory)
builds its backend here, so a new backend is one entry of ``BACKENDS`` and one branch of
``make_backend``. ``fake`` is ``bertctl.robot.fake_backend.FakeBackend``: a numpy stand-in for
testing the tooling without PyBullet, not a model of bert.

The simulated robot is a robot model (``bertctl.core.model``, ``--model``) and, for the
no-spring ablation, ``rigid`` joints (``ActuatorParams.rigid``); ``robot_description`` records
both in a study's provenance. The fake backend and the hardware ignore the model (the real robot
is what it is); the study still records the one it was asked for.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

from bertctl.core.model import RobotModel, model_from_dict, resolve_model
from bertctl.errors import ConfigError, UnknownNameError

__all__ = ["BACKENDS", "ModelSpec", "check_backend", "make_backend", "model_of", "robot_description", "sim_backend"]

BACKENDS: tuple[str, ...] = ("sim", "hardware", "fake")
# A robot model as requests carry it: a RobotModel, a name or a path (None: the default), or
# the JSON form a study or a run stored (``RobotModel.as_dict``).
ModelSpec = RobotModel | str | Path | dict[str, Any] | None


def model_of(model: ModelSpec) -> RobotModel:
    """The robot model ``model`` names: as given, loaded by name or path (None: the default), or
    rebuilt from its stored form (never read from the file again).

    Raises:
        UnknownNameError, ConfigError: no such model, a broken model file or stored form.
    """
    if isinstance(model, dict):
        return model_from_dict(model)
    return resolve_model(model)


def check_backend(kind: str, robot: str | None) -> None:
    """A known backend, with the robot's address where it needs one.

    Raises:
        UnknownNameError, ConfigError: otherwise.
    """
    if kind not in BACKENDS:
        raise UnknownNameError(f"unknown backend {kind!r}; known: {', '.join(BACKENDS)}")
    if kind == "hardware" and not robot:
        raise ConfigError("--backend hardware needs --robot HOST:PORT")


def sim_backend(model: ModelSpec = None, *, rigid: bool = False, settings: Any = None) -> Any:
    """A ``PyBulletSim`` of ``model`` (rigid joints with ``rigid``), with ``settings`` (``SimSettings``).

    Raises:
        UnknownNameError, ConfigError: see ``model_of``; a model the physics step cannot hold.
        ModelError: the URDF is missing or broken.
    """
    from bertctl.core.actuator import ActuatorParams
    from bertctl.robot.pybullet_sim import PyBulletSim

    resolved = model_of(model)
    return PyBulletSim(settings, ActuatorParams.from_model(resolved, rigid=rigid), model=resolved)


def make_backend(
    kind: str = "sim",
    robot: str | None = None,
    token: str | None = None,
    model: ModelSpec = None,
    *,
    rigid: bool = False,
) -> Any:
    """The backend trials run on: the PyBullet model of ``model`` (rigid joints with ``rigid``),
    a robot driver at ``robot``, or the fake robot (a worker process builds its own from the
    same ``kind`` and model). The fake robot and the hardware ignore the model.

    Raises:
        UnknownNameError, ConfigError: see ``check_backend`` and ``model_of``.
    """
    check_backend(kind, robot)
    resolved = model_of(model)  # a bad model is bad input on every backend
    if kind == "hardware":
        from bertctl.hardware.client import HardwareBackend

        return HardwareBackend(robot or "", token=token)
    if kind == "fake":
        from bertctl.robot.fake_backend import FakeBackend

        return FakeBackend()
    return sim_backend(resolved, rigid=rigid)


def robot_description(model: ModelSpec = None, *, rigid: bool = False) -> dict[str, Any]:
    """The robot model and trial rules a study runs with (stored for provenance): the model's
    parameters (``model``), the actuator they make (``actuator``, with ``rigid``), the leg
    geometry, CPG, simulation, noise and trial settings."""
    from bertctl.core.actuator import ActuatorParams
    from bertctl.core.cpg import CpgSettings
    from bertctl.core.noise import NoiseSettings
    from bertctl.robot.pybullet_sim import SimSettings
    from bertctl.robot.trial import TrialSettings

    resolved = model_of(model)
    sim = asdict(SimSettings())
    sim["urdf_path"] = str(sim["urdf_path"])
    return {
        "model": resolved.as_dict(),
        "actuator": asdict(ActuatorParams.from_model(resolved, rigid=rigid)),
        "geometry": asdict(resolved.geometry()),
        "cpg": asdict(CpgSettings()),
        "simulation": sim,
        "noise": asdict(NoiseSettings()),
        "trial": asdict(TrialSettings()),
    }
