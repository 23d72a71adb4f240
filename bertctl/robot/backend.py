"""The contract every backend fulfils, simulated or real, and the capabilities some add."""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar, Protocol, TypeGuard

import numpy as np

from bertctl.core.kinematics import LegGeometry
from bertctl.core.noise import TrialNoise
from bertctl.core.sensors import Sensors, TrackingSample

if TYPE_CHECKING:
    from bertctl.robot.viewer import CameraSettings

__all__ = [
    "Backend",
    "PeakRestartBackend",
    "PushableBackend",
    "RenderableBackend",
    "supports_peak_restart",
    "supports_push",
    "supports_render",
]


class Backend(Protocol):
    """A robot that takes motor position targets and reports its sensors.

    A trial is ``reset`` once, then alternates ``command`` and ``advance``; ``sensors`` reads
    everything on demand (``advance`` stays cheap for open-loop trials). Backends are not
    thread safe: one trial at a time per backend.
    """

    name: str
    geometry: LegGeometry
    total_mass_kg: float

    def reset(self, noise: TrialNoise, standing_targets_rad: np.ndarray, start_x_m: float | None = None) -> Sensors:
        """Put the robot at the start of the treadmill, standing on the given motor targets.

        Args:
            noise: this trial's variation (start pose, friction, mass, latency, sensor noise).
            standing_targets_rad: motor targets (8,) of the standing pose.
            start_x_m: where along the treadmill (from its centre) the gait starts
                (``GaitConfig.start_x_m``; None: the backend's default, a trot's start near the rear
                end). A real robot is placed by its operator and ignores it.

        Returns:
            The sensors at time 0 of the trial clock.
        """
        ...

    def command(self, motor_targets_rad: np.ndarray) -> None:
        """Set new motor position targets (8,), paper joint coordinates."""
        ...

    def advance(self, duration_s: float) -> tuple[TrackingSample, ...]:
        """Run for ``duration_s`` under the current targets.

        Returns:
            The tracking samples taken meanwhile (0 or 1 per 1/60 s on the robot).

        Raises:
            SimulationError: the state became non-finite.
        """
        ...

    def sensors(self) -> Sensors:
        """All sensor readings now (joint, motor, spring, IMU, latest tracking sample)."""
        ...

    def trunk_on_ground(self) -> bool | None:
        """Whether the trunk touches the ground now; None where the backend cannot tell."""
        ...

    def peak_velocities(self) -> tuple[np.ndarray, np.ndarray]:
        """The signed peaks max_t q_dot and max_t theta_dot (8,) of every joint and motor since the
        trial clock started, as eq. ratio takes them (no absolute value: the paper's figure marks
        the positive peak), sampled at the rate the robot logs its springs (1 kHz; every physics
        step in simulation)."""
        ...

    def end_trial(self) -> None:
        """The trial is over: no more commands until the next ``reset`` (a robot disarms and
        holds, so that its watchdog does not trip while the study is being written)."""
        ...

    def close(self) -> None:
        """Release the backend's resources."""
        ...


class PushableBackend(Backend, Protocol):
    """A backend that can also push the trunk (the lateral-push robustness tests).

    A backend declares the capability with ``supports_push = True`` (the PyBullet model does;
    a robot does not).
    """

    supports_push: ClassVar[bool]

    def push(self, force_n: tuple[float, float, float], duration_s: float) -> None:
        """Apply a constant world-frame force (N) at the trunk for ``duration_s``, from the
        next physics step on."""
        ...


def supports_push(backend: Backend) -> TypeGuard[PushableBackend]:
    """Whether ``backend`` declared the push capability (``PushableBackend``)."""
    return getattr(backend, "supports_push", False) is True


class PeakRestartBackend(Backend, Protocol):
    """A backend that can start its velocity peaks over mid-trial, so that a trial measures eq.
    ratio after the first gait cycle too (the steady-state R, ``bertctl.robot.rollout``).

    A backend declares the capability with ``supports_peak_restart = True`` (the PyBullet model
    and the fake robot do; protocol v1's driver reports its peaks since the reset only, so on
    the robot the steady-state R is not measured).
    """

    supports_peak_restart: ClassVar[bool]

    def restart_peaks(self) -> None:
        """From the next step on, ``peak_velocities`` holds the peaks since this call, not since
        the trial clock started (both start from zero)."""
        ...


def supports_peak_restart(backend: Backend) -> TypeGuard[PeakRestartBackend]:
    """Whether ``backend`` declared the peak-restart capability (``PeakRestartBackend``)."""
    return getattr(backend, "supports_peak_restart", False) is True


class RenderableBackend(Backend, Protocol):
    """A backend that can also show itself: the tracking camera's frame, for videos
    (``bertctl.robot.video``) and the RL env's ``rgb_array`` frames.

    Rendering reads the scene and changes nothing in it, so a trial runs the same filmed or
    not. A backend declares the capability with ``supports_render = True`` and ``render_rgb``
    (the PyBullet model does; a robot and the fake robot do not).
    """

    supports_render: ClassVar[bool]

    def render_rgb(self, camera: CameraSettings | None = None) -> np.ndarray:
        """The camera's view now, ``(height_px, width_px, 3)`` uint8 RGB (default camera:
        ``CameraSettings()``)."""
        ...


def supports_render(backend: Backend) -> TypeGuard[RenderableBackend]:
    """Whether ``backend`` declared the render capability (``RenderableBackend``)."""
    return getattr(backend, "supports_render", False) is True
