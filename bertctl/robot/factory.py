"""Which backend a command runs on: the PyBullet model, a robot driver or the fake robot, and what it describes.

Every command that runs trials (``optimize``, ``evaluate``, ``train-*``, ``report``'s trajectory)
builds its backend here, so a new backend is one entry of ``BACKENDS`` and one branch of
``make_backend``. ``fake`` is ``bertctl.robot.fake_backend.FakeBackend``: a numpy stand-in for
testing the tooling without PyBullet, not a model of bert.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from bertctl.errors import ConfigError, UnknownNameError

__all__ = ["BACKENDS", "check_backend", "make_backend", "robot_description"]

BACKENDS: tuple[str, ...] = ("sim", "hardware", "fake")


def check_backend(kind: str, robot: str | None) -> None:
    """A known backend, with the robot's address where it needs one.

    Raises:
        UnknownNameError, ConfigError: otherwise.
    """
    if kind not in BACKENDS:
        raise UnknownNameError(f"unknown backend {kind!r}; known: {', '.join(BACKENDS)}")
    if kind == "hardware" and not robot:
        raise ConfigError("--backend hardware needs --robot HOST:PORT")


def make_backend(kind: str = "sim", robot: str | None = None, token: str | None = None) -> Any:
    """The backend trials run on: the PyBullet model, a robot driver at ``robot``, or the fake
    robot (a worker process builds its own from the same ``kind``).

    Raises:
        UnknownNameError, ConfigError: see ``check_backend``.
    """
    check_backend(kind, robot)
    if kind == "hardware":
        from bertctl.hardware.client import HardwareBackend

        return HardwareBackend(robot or "", token=token)
    if kind == "fake":
        from bertctl.robot.fake_backend import FakeBackend

        return FakeBackend()
    from bertctl.robot.pybullet_sim import PyBulletSim

    return PyBulletSim()


def robot_description() -> dict[str, Any]:
    """The robot model and trial rules a study runs with (stored for provenance)."""
    from bertctl.core.actuator import ActuatorParams
    from bertctl.core.cpg import CpgSettings
    from bertctl.core.kinematics import LegGeometry
    from bertctl.core.noise import NoiseSettings
    from bertctl.robot.pybullet_sim import SimSettings
    from bertctl.robot.trial import TrialSettings

    sim = asdict(SimSettings())
    sim["urdf_path"] = str(sim["urdf_path"])
    return {
        "actuator": asdict(ActuatorParams()),
        "geometry": asdict(LegGeometry()),
        "cpg": asdict(CpgSettings()),
        "simulation": sim,
        "noise": asdict(NoiseSettings()),
        "trial": asdict(TrialSettings()),
    }
