"""The hardware backend: bertctl's side of protocol v1, implementing ``bertctl.robot.Backend``.

The client's half of the safety: every command is clamped to the motor velocity cap, the joint
limits and the step limit the driver announced, and non-finite targets are refused before they
are sent. Faults of the robot or its surroundings (e-stop, watchdog, a joint at its limit,
tracking loss, a driver that stops answering or breaks the protocol) raise ``HardwareFault``:
the trial is failed and retried after the operator re-arms, so the optimizer never learns from
a fault. A fall is not a fault: it ends the trial with its measured value, as in simulation.

Every frame the driver sends is checked against its schema (``bertctl.hardware.frames``) and
against bert (``bertctl.hardware.plausibility``), acks against their requests, a disarm or an
e-stop against the status it returns: a misbehaving driver gives a ``HardwareFault``, never a
KeyError nor a trial stored as complete. The rate limit starts from the reported motor
positions clamped into the limits, so no target sent leaves them. A driver's free text is
shown escaped, on one line. A reply is due within ``timeout_s`` (1 s); a ``reset_done``
within ``operator_timeout_s`` (600 s: the operator puts bert back), ``on_wait`` told meanwhile.
"""

from __future__ import annotations

import contextlib
import logging
import re
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from bertctl import __version__
from bertctl.core.kinematics import LegGeometry
from bertctl.core.noise import TrialNoise
from bertctl.core.sensors import Sensors, TrackingSample
from bertctl.errors import BertctlError
from bertctl.hardware.frames import DRIVER_FRAMES, MAX_DURATION_S, check_frame
from bertctl.hardware.operators import AutoOperator, Operator, OperatorAbort, PromptOperator
from bertctl.hardware.plausibility import (
    MEASURED_MARGIN_RAD,
    ImplausibleFrameError,
    TrackingCheck,
    check_joints,
    check_peaks,
    check_pose,
)
from bertctl.hardware.protocol import (
    PROTOCOL_VERSION,
    DriverTimeoutError,
    ProtocolError,
    excerpt,
    open_session,
    parse_address,
    shown,
)
from bertctl.hardware.safety import SafetyLimits, UnsafeCommandError, clamp_targets, tightest

__all__ = ["AutoOperator", "HardwareBackend", "HardwareFault", "Operator", "OperatorAbort", "PromptOperator"]

log = logging.getLogger(__name__)

# Robot time without a tracking sample after which tracking counts as lost (falls are judged
# from tracking): 6 samples of the authors' 60 Hz system.
TRACKING_SILENCE_S = 0.1
OPERATOR_TIMEOUT_S = 600.0  # chosen: how long a reset may wait for the operator (ten minutes)
WAIT_NOTICE_S = 10.0  # how often a reset that waits says so
_FAULT_NAME = re.compile(r"[a-z][a-z0-9_]{0,31}")  # a latched fault usable as a fault kind


class HardwareFault(BertctlError):  # noqa: N818 - a fault, not a programming error
    """A fault that is not the gait's doing; ``kind`` says which (estop, watchdog, joint_limit,
    tracking_loss, driver_timeout, driver_protocol, not_armed, not_disarmed, or the driver's own
    name of a latched fault)."""

    exit_code = 1

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


def _array(values: Any) -> np.ndarray:
    return np.asarray(values, dtype=float)


def _reason(frame: dict[str, Any]) -> str:
    """A peer's ``reason``, escaped and cut short."""
    reason = frame.get("reason")
    return shown(reason) if isinstance(reason, str) else ""


def _status_text(status: dict[str, Any]) -> str:
    latched = status.get("latched")
    return f"armed {status['armed']}, latched {shown(latched) if latched is not None else None}"


def _latch_kind(latched: str) -> str:
    """The fault kind a latch gives: the driver's name of it if it is a short identifier."""
    return latched if _FAULT_NAME.fullmatch(latched) else "latched"


def _log_wait(waited_s: float, timeout_s: float) -> None:
    log.warning("waiting for the robot driver's reset (its operator): %g s of %g s", round(waited_s, 1), timeout_s)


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
        operator_timeout_s: float = OPERATOR_TIMEOUT_S,
        wait_notice_s: float = WAIT_NOTICE_S,
        on_wait: Callable[[float, float], None] = _log_wait,
        protocol: int = PROTOCOL_VERSION,
    ) -> None:
        """Connect to the driver at ``address`` and shake hands.

        Args:
            timeout_s: how long each reply may take (the driver's lock-step answer).
            operator_timeout_s: how long a ``reset`` may wait for its ``reset_done`` (the operator
                puts bert back at the start); then the trial fails with ``driver_timeout``.
            wait_notice_s, on_wait: while a reset waits, ``on_wait(waited_s, operator_timeout_s)``
                every ``wait_notice_s``.

        Raises:
            DriverLostError, ProtocolError: see ``_connect``.
        """
        self._address, self._token, self._timeout_s, self._protocol = address, token, timeout_s, protocol
        self._operator_timeout_s, self._wait_notice_s, self._on_wait = operator_timeout_s, wait_notice_s, on_wait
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
        self._low, self._high = np.array(self.limits.position_low_rad), np.array(self.limits.position_high_rad)
        self._seq = 0
        self._targets = np.zeros(8)
        self._sent = np.zeros(8)
        self._fault: str | None = None
        self._broken = False
        self._stream: TrackingCheck | None = None  # set by each reset

    def _connect(self) -> dict[str, Any]:
        """Open the connection and shake hands; the driver's welcome.

        Raises:
            DriverLostError: the driver cannot be reached or does not answer.
            ProtocolError: it refused us, speaks another protocol, or its welcome is malformed or not bert's.
        """
        host, port = parse_address(self._address)
        hello = {"type": "hello", "protocol": self._protocol, "token": self._token, "client": f"bertctl {__version__}"}
        self.connection, reply = open_session(host, port, hello, timeout_s=self._timeout_s)
        try:
            return self._welcome(reply)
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
        checked = check_frame(welcome, DRIVER_FRAMES)
        check_joints(checked["joints"])
        return checked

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
        latched = self.control("disarm")["status"]["latched"]  # the driver's text: not for the prompt
        self.operator.between_trials(self, self._fault or (_latch_kind(latched) if latched else None))
        self._fault = None
        deterministic = noise.settings.tracking_position_sigma_m == 0.0
        reply = self._await_reset({"type": "reset", "seed": noise.sensor_seed, "deterministic": deterministic})
        state = reply["state"]
        with self._plausible():  # the start pose inside the limits, or the trial never starts
            check_pose(state, self.limits.position_low_rad, self.limits.position_high_rad, 0.0)
            self._stream = TrackingCheck.start(state, self.welcome["tracking_hz"])
        status = self.control("arm")["status"]
        if not status["armed"]:
            latched = status.get("latched")
            kind = _latch_kind(latched) if latched else "not_armed"
            raise HardwareFault(kind, f"the robot did not arm: {_status_text(status)}")
        self._last = reply
        self._sent = np.clip(_array(state["theta"]), self._low, self._high)  # no float escapes the limits
        self._targets = _array(standing_targets_rad)
        self._tracked_t = float(state["t"])
        self._peaks = (np.zeros(8), np.zeros(8))
        return self._sensors(state)

    def command(self, motor_targets_rad: np.ndarray) -> None:
        self._targets = _array(motor_targets_rad)

    def advance(self, duration_s: float) -> tuple[TrackingSample, ...]:
        if not duration_s <= MAX_DURATION_S:  # the driver would refuse it as a protocol error
            raise UnsafeCommandError(f"refused a motor command held for {duration_s!r} s (at most {MAX_DURATION_S} s)")
        if self._stream is None:
            raise UnsafeCommandError("refused a motor command before the robot was reset")
        safe = clamp_targets(self._targets, self._sent, self.limits, duration_s)
        if not np.all((self._low <= safe) & (safe <= self._high)):  # cannot happen: _sent is inside
            raise UnsafeCommandError(f"refused to send targets outside bert's joint limits: {safe.tolist()}")
        self._seq += 1
        self.connection.send({"type": "command", "seq": self._seq, "targets": safe.tolist(), "duration_s": duration_s})
        reply = self._state_reply()
        self._sent = safe
        self._last = reply
        self._check_taken(reply)
        if any(t["stale"] for t in reply["tracking"]):
            self._tracking_lost()
        with self._plausible():
            check_pose(reply["state"], self.limits.position_low_rad, self.limits.position_high_rad, MEASURED_MARGIN_RAD)
            check_peaks(reply, self.limits.max_motor_velocity_radps)
            self._stream.frame(reply["state"]["t"], reply["tracking"], duration_s)
        samples = tuple(self._tracking(t) for t in reply["tracking"])
        self._tracked_t = max([self._tracked_t, *(s.time_s for s in samples)])
        if float(reply["state"]["t"]) - self._tracked_t > TRACKING_SILENCE_S:
            self._tracking_lost()
        self._peaks = (_array(reply["peak_joint_radps"]), _array(reply["peak_motor_radps"]))
        return samples

    def _state_reply(self) -> dict[str, Any]:
        """The state frame answering the command just sent, with its sequence number."""
        try:
            reply = self._receive("state")
        except DriverTimeoutError:
            self._fault, self._broken = "driver_timeout", True
            raise HardwareFault("driver_timeout", "the robot driver did not answer in time") from None
        if reply["seq"] != self._seq:
            self._broken = True
            raise self._protocol_fault(f"expected state {self._seq}, got state {excerpt(reply['seq'])}")
        return reply

    def _check_taken(self, reply: dict[str, Any]) -> None:
        """Raise the fault of a state frame that says the command was not applied."""
        latched = reply["status"]["latched"]
        if latched:
            self._fault = _latch_kind(latched)
            raise HardwareFault(self._fault, f"the robot stopped: {shown(latched)}")
        if reply["refused"] is not None or not reply["status"]["armed"]:  # the motors hold: no gait
            self._fault = "not_armed"
            why = shown(reply["refused"]) if reply["refused"] is not None else "disarmed"
            raise HardwareFault("not_armed", f"the robot did not take the command: {why}")

    def _tracking_lost(self) -> None:
        self._fault = "tracking_loss"
        raise HardwareFault("tracking_loss", "the tracking system lost the robot")

    @contextlib.contextmanager
    def _plausible(self) -> Iterator[None]:
        """Checks of a frame against bert: one that fails is a ``driver_protocol`` fault."""
        try:
            yield
        except ImplausibleFrameError as exc:
            self._broken = True  # a driver that says this cannot be trusted with the session
            raise self._protocol_fault(str(exc)) from None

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
        """Send arm, disarm, estop or rearm; the driver's ack with its status, which must answer
        this request, and after a disarm (or an e-stop) say the robot is disarmed (latched).

        Raises:
            HardwareFault: ``driver_protocol`` (an ack of another request), ``not_disarmed`` (the
                session is then closed: a lost connection disarms the robot).
        """
        ack = self._request({"type": kind}, "ack")
        if ack["of"] != kind:
            self._broken = True
            raise self._protocol_fault(f"{kind} answered by an ack of {excerpt(ack['of'])}")
        status = ack["status"]
        if kind in ("disarm", "estop") and (status["armed"] or (kind == "estop" and status["latched"] is None)):
            self._fault, self._broken = "not_disarmed", True
            raise HardwareFault("not_disarmed", f"the robot driver did not confirm the {kind}: {_status_text(status)}")
        return ack

    def stats(self) -> dict[str, Any]:
        """The driver stub's counters (largest commanded motor velocity, commands)."""
        return self._request({"type": "stats"}, "stats")

    def _request(self, message: dict[str, Any], expected: str) -> dict[str, Any]:
        self.connection.send(message)
        return self._receive(expected)

    def _await_reset(self, message: dict[str, Any]) -> dict[str, Any]:
        """Send a ``reset`` and wait for its ``reset_done`` as long as the operator may need.

        Raises:
            HardwareFault: ``driver_timeout`` after ``operator_timeout_s``.
        """
        self.connection.send(message)
        waited_s = 0.0
        while True:
            wait_s = min(self._wait_notice_s, self._operator_timeout_s - waited_s)
            try:
                return self._receive("reset_done", wait_s)
            except DriverTimeoutError:  # what arrived of the frame is kept for the next wait
                waited_s += wait_s
            if waited_s >= self._operator_timeout_s:
                self._fault, self._broken = "driver_timeout", True
                raise HardwareFault(
                    "driver_timeout", f"the robot driver did not finish its reset in {self._operator_timeout_s:g} s"
                )
            self._on_wait(waited_s, self._operator_timeout_s)

    def _receive(self, expected: str, timeout_s: float | None = None) -> dict[str, Any]:
        """The driver's next frame, checked: an ``expected`` frame that fits its schema.

        Raises:
            HardwareFault: (``driver_protocol``) anything else; the session is out of step and
                is replaced at the next reset.
            DriverLostError: the connection dropped or timed out (``DriverTimeoutError``).
        """
        try:
            reply = self.connection.receive() if timeout_s is None else self.connection.receive(timeout_s)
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
