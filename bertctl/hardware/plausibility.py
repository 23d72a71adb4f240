"""What a driver's frame must describe, beyond its schema (``bertctl.hardware.frames``): bert.

Its joints by name and in order, a pose inside (or, measured mid-trial, near) the joint limits,
velocity peaks a joint and a motor can reach, and tracking samples that a tracking system at the
announced rate can take of a trunk that moves as bert's can, on a robot clock that runs forward.
Each bound marked *chosen* is a physical one picked with a wide margin over what the model and
the paper show (``docs/hardware.md``); a frame past one raises ``ImplausibleFrameError``, which
bertctl's client turns into a ``driver_protocol`` fault: the trial fails, never completes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from bertctl.core.gaits import LEGS
from bertctl.hardware.frames import FrameError
from bertctl.hardware.protocol import excerpt

__all__ = [
    "BERT_JOINT_NAMES",
    "ImplausibleFrameError",
    "TrackingCheck",
    "check_joints",
    "check_peaks",
    "check_pose",
    "max_samples",
]

BERT_JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{joint}" for leg in LEGS for joint in ("hip", "knee"))
"""bert's joints in protocol order (the URDF's names): a welcome must announce exactly these."""
BERT_TRACKING_HZ = 60.0  # the authors' tracking system: assumed where a welcome announces no rate
MAX_TRACKING_HZ = 1000.0  # chosen: above any motion-capture rate; an announced rate is capped here
SAMPLE_SLACK = 2  # chosen: samples beyond hold x rate that one state frame may carry (one each end)
MAX_TRUNK_SPEED_MPS = 5.0  # chosen: bert trots at 0.34 m/s and falls from 0.2 m at 2 m/s
MAX_TURN_RATE_RADPS = 30.0  # chosen: the model's trunk turns at 1 rad/s; a tumbling one at a few
MAX_TRACKED_M = 100.0  # chosen: any tracked room (the treadmill area is 1 x 3 m)
MAX_ANGLE_RAD = 2 * math.pi  # a tracked angle, wrapped or not, is within one turn
CLOCK_SLACK_S = 0.05  # chosen: 3 tracking periods; the stub's samples lag its state by at most 4 ms
MEASURED_MARGIN_RAD = 1.5  # chosen: a spring's deflection at the motors' 4 Nm (4 / 2.75 = 1.45 rad)
MAX_PEAK_JOINT_RADPS = 100.0  # chosen: 4x the fastest joint of the calibrated model (25.6 rad/s)
MOTOR_PEAK_FACTOR = 2.0  # chosen: a motor measured at twice the cap it is commanded within is broken


class ImplausibleFrameError(FrameError):
    """A frame that fits its schema but cannot describe bert (other joints, a pose past the
    limits, a trunk that jumps, a clock that runs backwards, more samples than the rate gives)."""


def check_joints(names: list[str]) -> None:
    """A welcome's joint names, which must be bert's, in bert's order.

    Raises:
        ImplausibleFrameError: they are not (hip targets would reach knees).
    """
    if tuple(names) != BERT_JOINT_NAMES:
        raise ImplausibleFrameError(
            f"the driver's joints are {excerpt(names, 120)}, not bert's {', '.join(BERT_JOINT_NAMES)}"
        )


def check_pose(state: Mapping[str, Any], low: tuple[float, ...], high: tuple[float, ...], margin_rad: float) -> None:
    """A state's motor (``theta``) and joint (``q``) positions within ``margin_rad`` of the joint limits.

    Raises:
        ImplausibleFrameError: one is not (a pose in degrees, a motor at 1e17 rad).
    """
    for name in ("theta", "q"):
        for index, value in enumerate(state[name]):
            if not low[index] - margin_rad <= value <= high[index] + margin_rad:
                raise ImplausibleFrameError(
                    f"{name}[{index}] = {value:.6g} rad is outside bert's joint range "
                    f"[{low[index]:g}, {high[index]:g}]" + (f" by more than {margin_rad:g} rad" if margin_rad else "")
                )


def check_peaks(frame: Mapping[str, Any], max_motor_radps: float) -> None:
    """A state frame's velocity peaks within what bert's joints and motors can reach.

    Raises:
        ImplausibleFrameError: a peak beyond ``MAX_PEAK_JOINT_RADPS`` or twice the motor cap.
    """
    bounds = {"peak_joint_radps": MAX_PEAK_JOINT_RADPS, "peak_motor_radps": MOTOR_PEAK_FACTOR * max_motor_radps}
    for name, bound in bounds.items():
        peak = max(abs(v) for v in frame[name])
        if peak > bound:
            raise ImplausibleFrameError(f"{name} of {peak:.6g} rad/s, beyond bert's {bound:g} rad/s")


def max_samples(duration_s: float, tracking_hz: float | None) -> int:
    """The most tracking samples one state frame may carry for a hold of ``duration_s``: what
    the announced rate (``BERT_TRACKING_HZ`` if none, at most ``MAX_TRACKING_HZ``) gives, plus
    ``SAMPLE_SLACK``."""
    rate_hz = min(tracking_hz or BERT_TRACKING_HZ, MAX_TRACKING_HZ)
    return math.ceil(duration_s * rate_hz) + SAMPLE_SLACK


def _wrapped(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2 * math.pi) - math.pi


@dataclass
class TrackingCheck:
    """The robot's clock and the tracking stream of one trial, each new frame checked against
    the last: robot time moves forward by about the hold; samples come in time order, within
    ``CLOCK_SLACK_S`` of the robot's clock, no more than the rate gives, and the trunk moves
    no faster than ``MAX_TRUNK_SPEED_MPS`` (turns no faster than ``MAX_TURN_RATE_RADPS``)."""

    tracking_hz: float | None
    state_t_s: float
    sample: Mapping[str, Any]

    @classmethod
    def start(cls, state: Mapping[str, Any], tracking_hz: float | None) -> TrackingCheck:
        """At a reset: the state's own tracking sample must be near its clock and in the room.

        Raises:
            ImplausibleFrameError: it is not.
        """
        sample = state["tracking"]
        _check_place(sample)
        if abs(sample["t"] - state["t"]) > CLOCK_SLACK_S:
            raise ImplausibleFrameError(f"a tracking sample at t = {sample['t']:.6g} s, robot time {state['t']:.6g} s")
        return cls(tracking_hz, state["t"], sample)

    def frame(self, state_t_s: float, samples: list[Mapping[str, Any]], duration_s: float) -> None:
        """A state frame at robot time ``state_t_s`` answering a hold of ``duration_s``.

        Raises:
            ImplausibleFrameError: see the class.
        """
        if not 0 < state_t_s - self.state_t_s <= duration_s + CLOCK_SLACK_S:
            raise ImplausibleFrameError(
                f"robot time went from {self.state_t_s:.6g} s to {state_t_s:.6g} s over a {duration_s:g} s hold"
            )
        if len(samples) > (bound := max_samples(duration_s, self.tracking_hz)):
            raise ImplausibleFrameError(
                f"{len(samples)} tracking samples for a {duration_s:g} s hold (at most {bound})"
            )
        for sample in samples:
            self._follow(sample, state_t_s)
        self.state_t_s = state_t_s

    def _follow(self, sample: Mapping[str, Any], state_t_s: float) -> None:
        _check_place(sample)
        t_s, last_t_s = sample["t"], self.sample["t"]
        if not (last_t_s <= t_s <= state_t_s + CLOCK_SLACK_S and t_s >= self.state_t_s - CLOCK_SLACK_S):
            raise ImplausibleFrameError(
                f"a tracking sample at t = {t_s:.6g} s after one at {last_t_s:.6g} s, robot time {state_t_s:.6g} s"
            )
        period_s = max(t_s - last_t_s, 1.0 / min(self.tracking_hz or BERT_TRACKING_HZ, MAX_TRACKING_HZ))
        moved_m = math.dist(sample["position"], self.sample["position"])
        turned_rad = max(abs(_wrapped(a - b)) for a, b in zip(sample["rpy"], self.sample["rpy"], strict=True))
        if moved_m > MAX_TRUNK_SPEED_MPS * period_s or turned_rad > MAX_TURN_RATE_RADPS * period_s:
            raise ImplausibleFrameError(
                f"the trunk moved {moved_m:.6g} m and turned {turned_rad:.6g} rad in {period_s:.6g} s "
                f"(bert: at most {MAX_TRUNK_SPEED_MPS:g} m/s, {MAX_TURN_RATE_RADPS:g} rad/s)"
            )
        self.sample = sample


def _check_place(sample: Mapping[str, Any]) -> None:
    if max(abs(v) for v in sample["position"]) > MAX_TRACKED_M or max(abs(v) for v in sample["rpy"]) > MAX_ANGLE_RAD:
        raise ImplausibleFrameError(
            f"a tracking sample at {excerpt(sample['position'])} m, {excerpt(sample['rpy'])} rad: outside any room"
        )
