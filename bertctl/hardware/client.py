"""The hardware backend: bertctl's side of protocol v1, implementing ``bertctl.robot.Backend``.

The client's half of the safety: every command is clamped to the motor velocity cap, the joint
limits and the step limit the driver announced, and non-finite targets are refused before they
are sent. Faults of the robot or its surroundings (e-stop, watchdog, a joint at its limit,
tracking loss, a driver that stops answering or breaks the protocol) raise ``HardwareFault``:
the trial is failed and retried after the operator re-arms, so the optimizer never learns from
a fault. A fall is not a fault: it ends the trial with its measured value, as in simulation.

Every frame the driver sends is checked against its schema (``bertctl.hardware.frames``)
before it is used: a misbehaving driver gives a ``HardwareFault`` (``driver_protocol``), never a
KeyError or a TypeError deep in the trial loop.
"""

from __future__ import annotations

import contextlib
import socket
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from bertctl import __version__
from bertctl.core.kinematics import LegGeometry
from bertctl.core.noise import TrialNoise
from bertctl.core.sensors import Sensors, TrackingSample
from bertctl.errors import BertctlError
from bertctl.hardware.frames import DRIVER_FRAMES, MAX_DURATION_S, check_frame
from bertctl.hardware.protocol import (
    PROTOCOL_VERSION,
    Connection,
    DriverLostError,
    ProtocolError,
    excerpt,
    parse_address,
)
from bertctl.hardware.safety import SafetyLimits, UnsafeCommandError, clamp_targets, tightest

__all__ = ["AutoOperator", "HardwareBackend", "HardwareFault", "Operator", "OperatorAbort", "PromptOperator"]

# Robot time without a tracking sample after which tracking counts as lost (falls are judged
# from tracking): 6 samples of the authors' 60 Hz system.
TRACKING_SILENCE_S = 0.1


class HardwareFault(BertctlError):  # noqa: N818 - a fault, not a programming error
    """A fault that is not the gait's doing; ``kind`` says which (estop, watchdog, joint_limit,
    tracking_loss, driver_timeout, driver_protocol, not_armed)."""

    exit_code = 1

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


class OperatorAbort(KeyboardInterrupt):
    """The operator chose to abort between trials (handled like Ctrl-C)."""


class Operator(Protocol):
    """Who puts the robot back at the start between trials."""

    def between_trials(self, backend: HardwareBackend, fault: str | None) -> None:
        """Return when the robot is at the start and may be armed; raise ``OperatorAbort`` to stop."""
        ...


class AutoOperator:
    """The driver stub resets its simulation itself; latched faults are re-armed automatically."""

    def between_trials(self, backend: HardwareBackend, fault: str | None) -> None:
        if fault is not None:
            backend.control("rearm")


@dataclass
class PromptOperator:
    """A person at the robot: asked to reset it, and to re-arm after a fault (continue, pause, abort)."""

    ask: Callable[[str], str] = input

    def between_trials(self, backend: HardwareBackend, fault: str | None) -> None:
        note = f"The last trial ended with a {fault} fault. " if fault else ""
        while True:
            answer = self.ask(f"{note}Put bert at the start of the treadmill. [c]ontinue, [p]ause, [a]bort: ").strip()
            if answer in ("", "c", "continue"):
                break
            if answer in ("a", "abort"):
                raise OperatorAbort
            note = "Paused. "
        if fault is not None:
            backend.control("rearm")


def _array(values: Any) -> np.ndarray:
    return np.asarray(values, dtype=float)


def _reason(frame: dict[str, Any]) -> str:
    """A peer's ``reason``, cut short."""
    reason = frame.get("reason")
    return reason[:200] if isinstance(reason, str) else ""


class HardwareBackend:
    """A robot behind a driver that speaks protocol v1 (``bertctl driver-stub`` stands in for it)."""

    name = "hardware"

    def __init__(
        self,
        address: str,
        *,
        token: str | None = None,
        operator: Operator | None = None,
        geometry: LegGeometry | None = None,
        timeout_s: float = 1.0,
        protocol: int = PROTOCOL_VERSION,
    ) -> None:
        self._address, self._token, self._timeout_s, self._protocol = address, token, timeout_s, protocol
        welcome = self._connect()
        self.welcome = welcome
        try:  # the driver's limits, never looser than bert's own
            self.limits = tightest(SafetyLimits.from_dict(welcome["limits"]))
        except ValueError as exc:
            self.connection.close()
            raise ProtocolError(f"the robot driver announced unusable limits: {exc}") from None
        self.total_mass_kg = float(welcome["total_mass_kg"])
        self.geometry = geometry or LegGeometry()
        self.operator = operator or (AutoOperator() if welcome.get("simulated") else PromptOperator())
        self._seq = 0
        self._targets = np.zeros(8)
        self._sent = np.zeros(8)
        self._fault: str | None = None
        self._broken = False

    def _connect(self) -> dict[str, Any]:
        """Open the connection and shake hands; the driver's welcome.

        Raises:
            DriverLostError: the driver cannot be reached or does not answer.
            ProtocolError: it refused us, speaks another protocol, or sent a malformed welcome.
        """
        host, port = parse_address(self._address)
        try:
            sock = socket.create_connection((host, port), timeout=5.0)
        except OSError as exc:
            raise DriverLostError(f"cannot reach the robot driver at {host}:{port}: {exc.strerror or exc}") from None
        sock.settimeout(self._timeout_s)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.connection = Connection(sock)
        try:
            self.connection.send(
                {"type": "hello", "protocol": self._protocol, "token": self._token, "client": f"bertctl {__version__}"}
            )
            return self._welcome(self.connection.receive())
        except BertctlError:
            self.connection.close()
            raise

    @staticmethod
    def _welcome(welcome: dict[str, Any]) -> dict[str, Any]:
        if welcome["type"] == "refused":
            raise ProtocolError(f"the robot driver refused the connection: {_reason(welcome)}")
        if welcome["type"] != "welcome" or welcome.get("protocol") != PROTOCOL_VERSION:
            raise ProtocolError(
                f"the robot driver answered {excerpt(welcome['type'])} with protocol {excerpt(welcome.get('protocol'))}"
            )
        return check_frame(welcome, DRIVER_FRAMES)

    # -- Backend contract ---------------------------------------------------------------
    def reset(self, noise: TrialNoise, standing_targets_rad: np.ndarray, start_x_m: float | None = None) -> Sensors:
        """As ``Backend.reset``; ``start_x_m`` is the operator's to honour (the driver is not told)."""
        if self._broken:  # after a timeout the stream is out of step: start a new session
            self.connection.close()
            welcome = self._connect()
            if (welcome["robot_id"], welcome["limits"]) != (self.welcome["robot_id"], self.welcome["limits"]):
                self.connection.close()  # not the robot (or not the limits) this run started with
                raise ProtocolError("the robot driver came back as another robot, or with other limits")
            self._broken = False
        latched = self.control("disarm")["status"]["latched"]
        self.operator.between_trials(self, self._fault or latched)
        self._fault = None
        reply = self._request(
            {
                "type": "reset",
                "seed": noise.sensor_seed,
                "deterministic": noise.settings.tracking_position_sigma_m == 0.0,
            },
            "reset_done",
        )
        status = self.control("arm")["status"]
        if not status["armed"]:
            raise HardwareFault(status.get("latched") or "not_armed", f"the robot did not arm: {status}")
        self._last = reply
        self._sent = _array(reply["state"]["theta"])
        self._targets = _array(standing_targets_rad)
        self._tracked_t = float(reply["state"]["t"])
        self._peaks = (np.zeros(8), np.zeros(8))
        return self._sensors(reply["state"])

    def command(self, motor_targets_rad: np.ndarray) -> None:
        self._targets = _array(motor_targets_rad)

    def advance(self, duration_s: float) -> tuple[TrackingSample, ...]:
        if not duration_s <= MAX_DURATION_S:  # the driver would refuse it as a protocol error
            raise UnsafeCommandError(f"refused a motor command held for {duration_s!r} s (at most {MAX_DURATION_S} s)")
        safe = clamp_targets(self._targets, self._sent, self.limits, duration_s)
        self._seq += 1
        self.connection.send({"type": "command", "seq": self._seq, "targets": safe.tolist(), "duration_s": duration_s})
        try:
            reply = self._receive("state")
        except DriverLostError as exc:
            if "timed out" in str(exc) or "timeout" in str(exc):
                self._fault, self._broken = "driver_timeout", True
                raise HardwareFault("driver_timeout", "the robot driver did not answer in time") from None
            raise
        if reply["seq"] != self._seq:
            self._broken = True
            raise self._protocol_fault(f"expected state {self._seq}, got state {excerpt(reply['seq'])}")
        self._sent = safe
        self._last = reply
        latched = reply["status"]["latched"]
        if latched:
            self._fault = latched
            raise HardwareFault(latched, f"the robot stopped: {latched}")
        if reply["refused"] is not None or not reply["status"]["armed"]:  # the motors hold: no gait
            self._fault = "not_armed"
            raise HardwareFault("not_armed", f"the robot did not take the command: {reply['refused'] or 'disarmed'}")
        samples = tuple(self._tracking(t) for t in reply["tracking"])
        now_s = float(reply["state"]["t"])
        self._tracked_t = max([self._tracked_t, *(s.time_s for s in samples)])
        if any(t["stale"] for t in reply["tracking"]) or now_s - self._tracked_t > TRACKING_SILENCE_S:
            self._fault = "tracking_loss"
            raise HardwareFault("tracking_loss", "the tracking system lost the robot")
        self._peaks = (_array(reply["peak_joint_radps"]), _array(reply["peak_motor_radps"]))
        return samples

    def sensors(self) -> Sensors:
        return self._sensors(self._last["state"])

    def end_trial(self) -> None:
        if self._broken:  # out of step (a timeout, a bad frame, a second Ctrl-C in a wait): no
            self.connection.close()  # request can be trusted; a lost connection disarms the robot
        else:
            self.control("disarm")

    def trunk_on_ground(self) -> bool | None:
        return None  # the robot has no trunk contact sensor; falls are judged from the tracking

    def peak_velocities(self) -> tuple[np.ndarray, np.ndarray]:
        return self._peaks[0].copy(), self._peaks[1].copy()

    def close(self) -> None:
        with contextlib.suppress(BertctlError):
            self.control("disarm")
        self.connection.close()

    # -- protocol helpers ---------------------------------------------------------------
    def control(self, kind: str) -> dict[str, Any]:
        """Send arm, disarm, estop or rearm; the driver's ack with its status."""
        return self._request({"type": kind}, "ack")

    def stats(self) -> dict[str, Any]:
        """The driver stub's counters (largest commanded motor velocity, commands)."""
        return self._request({"type": "stats"}, "stats")

    def _request(self, message: dict[str, Any], expected: str) -> dict[str, Any]:
        self.connection.send(message)
        return self._receive(expected)

    def _receive(self, expected: str) -> dict[str, Any]:
        """The driver's next frame, checked: an ``expected`` frame that fits its schema.

        Raises:
            HardwareFault: (``driver_protocol``) anything else; the session is out of step and
                is replaced at the next reset.
            DriverLostError: the connection dropped or timed out.
        """
        try:
            reply = self.connection.receive()
            if reply["type"] != expected:
                raise ProtocolError(f"expected {expected}, got {excerpt(reply['type'])}: {_reason(reply)}")
            return check_frame(reply, DRIVER_FRAMES)
        except ProtocolError as exc:
            self._broken = True
            raise self._protocol_fault(str(exc)) from None
        except KeyboardInterrupt:  # a second Ctrl-C in the wait: the reply is still to come
            self._broken = True
            raise

    def _protocol_fault(self, detail: str) -> HardwareFault:
        self._fault = "driver_protocol"
        return HardwareFault("driver_protocol", f"the robot driver broke the protocol: {detail}")

    @staticmethod
    def _tracking(sample: dict[str, Any]) -> TrackingSample:
        return TrackingSample(
            time_s=float(sample["t"]), position_m=_array(sample["position"]), rpy_rad=_array(sample["rpy"])
        )

    def _sensors(self, state: dict[str, Any]) -> Sensors:
        return Sensors(
            time_s=float(state["t"]),
            joint_position_rad=_array(state["q"]),
            joint_velocity_radps=_array(state["qd"]),
            motor_position_rad=_array(state["theta"]),
            motor_velocity_radps=_array(state["theta_dot"]),
            spring_torque_nm=_array(state["tau"]),
            imu_acceleration_mps2=_array(state["imu_acc"]),
            imu_angular_velocity_radps=_array(state["imu_gyro"]),
            tracking=self._tracking(state["tracking"]),
            foot_contacts=None,
            trunk_contact=None,
        )
