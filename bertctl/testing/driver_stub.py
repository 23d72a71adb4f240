"""``bertctl driver-stub``: a stand-in for bert's driver, speaking protocol v1, backed by PyBullet.

It enforces the driver's half of the safety on its own: every command is clamped to the
motor velocity cap, the joint limits and the step limit, whatever the client sent; a watchdog
latches the robot into a hold when no command arrives for 100 ms while armed; an e-stop
latches the same way. Latched faults refuse commands until an explicit ``rearm``. Faults can be
injected (``--inject FAULT@N``: after N commands): dropped or late frames, tracking loss, a joint
at its limit, the driver dying.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bertctl import __version__
from bertctl.errors import ConfigError
from bertctl.hardware.protocol import FAULTS, PROTOCOL_VERSION, Connection, DriverLostError, ProtocolError, is_loopback
from bertctl.hardware.safety import SafetyLimits, UnsafeCommandError, clamp_targets, commanded_velocity

__all__ = ["DriverStub", "StubSettings", "parse_injection", "stub_limits"]

log = logging.getLogger(__name__)
_DROP_COUNT = 3
_LATE_S = 0.3
_TRACKING_LOSS_COMMANDS = 40  # 0.2 s at 200 Hz


@dataclass(frozen=True)
class StubSettings:
    """How the stub listens and behaves."""

    host: str = "127.0.0.1"
    port: int = 7770
    token: str | None = None
    allow_remote: bool = False
    realtime: bool = False
    watchdog_s: float = 0.1
    robot_id: str = "bert-stub"
    injections: tuple[tuple[str, int], ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if not is_loopback(self.host):
            if not self.allow_remote:
                raise ConfigError(f"refusing to listen on {self.host}: not loopback (pass --allow-remote and --token)")
            if not self.token:
                raise ConfigError("--allow-remote needs a shared --token")
        if not 0 <= self.port < 65536:
            raise ConfigError(f"--port must be in 0..65535, got {self.port}")


def parse_injection(text: str) -> tuple[str, int]:
    """``FAULT@N`` into (fault, N)."""
    fault, sep, count = text.partition("@")
    if fault not in FAULTS or not sep or not count.isdigit():
        raise ConfigError(f"--inject expects FAULT@N with FAULT one of {', '.join(FAULTS)}, got {text!r}")
    return fault, int(count)


def stub_limits(sim: Any) -> SafetyLimits:
    """The robot's limits in paper coordinates (hip and absolute-knee angle ranges)."""
    low = [-1.0, -2.8] * 4
    high = [1.6, 1.6] * 4
    return SafetyLimits(
        max_motor_velocity_radps=sim.actuator.max_motor_velocity_radps,
        position_low_rad=tuple(low),
        position_high_rad=tuple(high),
        max_step_change_rad=0.2,
    )


class DriverStub:
    """Serve one client at a time on ``settings.host:settings.port``."""

    def __init__(self, settings: StubSettings) -> None:
        from bertctl.robot.pybullet_sim import PyBulletSim

        self.settings = settings
        self.sim = PyBulletSim()
        self.limits = stub_limits(self.sim)
        self.server = socket.create_server((settings.host, settings.port))
        self.address = self.server.getsockname()[:2]
        self.max_commanded_velocity_radps = 0.0
        self.commands = 0
        self._lock = threading.Lock()
        self._reset_state()

    def _reset_state(self) -> None:
        self.armed = False
        self.latched: str | None = None
        self.last_command_at = time.monotonic()
        self.targets = np.zeros(8)
        self.tracking_lost_left = 0  # commands whose tracking samples are stale
        self.drop_left = 0
        self.late_left = 0

    # -- serving -----------------------------------------------------------------------
    def serve_forever(self) -> None:
        """Accept clients until the process is stopped."""
        watchdog = threading.Thread(target=self._watch, daemon=True)
        watchdog.start()
        while True:
            client, _ = self.server.accept()
            client.settimeout(30.0)
            connection = Connection(client)
            try:
                if self._handshake(connection):
                    self._serve(connection)
            except (DriverLostError, ProtocolError) as exc:
                log.info("client gone: %s", exc)
            finally:
                with self._lock:
                    self.armed = False  # a lost client disarms the robot
                connection.close()

    def _watch(self) -> None:
        while True:
            time.sleep(self.settings.watchdog_s / 4)
            with self._lock:
                late = time.monotonic() - self.last_command_at > self.settings.watchdog_s
                if self.armed and self.latched is None and late:
                    self._latch("watchdog")

    def _latch(self, fault: str) -> None:
        """Hold the motors where they are and refuse commands until rearmed."""
        self.latched = fault
        self.armed = False
        self.targets = self.sim._theta.copy()
        self.sim.command(self.targets)

    def _handshake(self, connection: Connection) -> bool:
        hello = connection.receive()
        reason = None
        if hello.get("type") != "hello":
            reason = "expected hello"
        elif hello.get("protocol") != PROTOCOL_VERSION:
            reason = f"protocol {hello.get('protocol')!r} not supported (driver speaks {PROTOCOL_VERSION})"
        elif self.settings.token and hello.get("token") != self.settings.token:
            reason = "wrong token"
        if reason:
            connection.send({"type": "refused", "reason": reason})
            return False
        connection.send(
            {
                "type": "welcome",
                "protocol": PROTOCOL_VERSION,
                "robot_id": self.settings.robot_id,
                "simulated": True,
                "driver_version": __version__,
                "joints": list(_joint_names()),
                "limits": self.limits.as_dict(),
                "total_mass_kg": self.sim.total_mass_kg,
                "watchdog_s": self.settings.watchdog_s,
                "tracking_hz": self.sim.settings.tracking_hz,
            }
        )
        return True

    def _serve(self, connection: Connection) -> None:
        while True:
            message = connection.receive()
            kind = message["type"]
            if kind == "command":
                reply = self._command(message)
                if reply is not None:
                    connection.send(reply)
            elif kind in ("arm", "disarm", "estop", "rearm"):
                connection.send(self._control(kind))
            elif kind == "reset":
                connection.send(self._reset(message))
            elif kind == "stats":
                connection.send(
                    {
                        "type": "stats",
                        "max_commanded_velocity_radps": self.max_commanded_velocity_radps,
                        "commands": self.commands,
                    }
                )
            else:
                connection.send({"type": "error", "reason": f"unknown message type {kind!r}"})

    # -- messages ----------------------------------------------------------------------
    def _status(self) -> dict[str, Any]:
        return {"armed": self.armed, "latched": self.latched}

    def _control(self, kind: str) -> dict[str, Any]:
        with self._lock:
            if kind == "arm" and self.latched is None:
                self.armed = True
                self.last_command_at = time.monotonic()
            elif kind == "disarm":
                self.armed = False
            elif kind == "estop":
                self._latch("estop")
            elif kind == "rearm":
                self.latched = None
            return {"type": "ack", "of": kind, "status": self._status()}

    def _reset(self, message: dict[str, Any]) -> dict[str, Any]:
        """The operator's reset, done by the simulation: the robot back at the start."""
        from bertctl.core.controller import CpgController
        from bertctl.core.noise import NoiseSettings, sample_noise

        with self._lock:
            self.armed = False
            noise_off = bool(message.get("deterministic", False))
            settings = NoiseSettings.off() if noise_off else NoiseSettings()
            noise = sample_noise(settings, np.random.default_rng(int(message.get("seed", 0))))
            standing = CpgController("pronk", _standing_params(), self.sim.geometry).standing_targets_rad()
            sensors = self.sim.reset(noise, standing)
            self.targets = standing.copy()
            self.tracking_lost_left = 0  # the operator put the robot back in view
            self.drop_left = self.late_left = 0
        return {"type": "reset_done", "status": self._status(), "state": _state_dict(sensors, self.sim)}

    def _command(self, message: dict[str, Any]) -> dict[str, Any] | None:
        with self._lock:
            self.commands += 1
            self._inject()
            now = time.monotonic()
            if self.armed and now - self.last_command_at > self.settings.watchdog_s:
                self._latch("watchdog")
            self.last_command_at = now
            if self.drop_left > 0:
                self.drop_left -= 1
                return None
            duration = float(message.get("duration_s", 0.005))
            refused = None
            if self.latched is not None:
                refused = f"latched: {self.latched}"
            elif not self.armed:
                refused = "not armed"
            else:
                try:
                    safe = clamp_targets(message.get("targets"), self.targets, self.limits, duration)
                except UnsafeCommandError as exc:
                    refused = str(exc)
                else:
                    self.max_commanded_velocity_radps = max(
                        self.max_commanded_velocity_radps, commanded_velocity(safe, self.targets, duration)
                    )
                    self.targets = safe
                    self.sim.command(safe)
            start = time.perf_counter()
            samples = self.sim.advance(duration)
            sensors = self.sim.sensors()
            peak_joint, peak_motor = self.sim.peak_velocities()
            stale = self.tracking_lost_left > 0
            self.tracking_lost_left = max(0, self.tracking_lost_left - 1)
        if self.late_left > 0:
            self.late_left -= 1
            time.sleep(_LATE_S)
        if self.settings.realtime:
            time.sleep(max(0.0, duration - (time.perf_counter() - start)))
        return {
            "type": "state",
            "seq": message.get("seq"),
            "status": self._status(),
            "refused": refused,
            "state": _state_dict(sensors, self.sim),
            "tracking": [
                {"t": s.time_s, "position": s.position_m.tolist(), "rpy": s.rpy_rad.tolist(), "stale": stale}
                for s in samples
            ],
            "peak_joint_radps": peak_joint.tolist(),
            "peak_motor_radps": peak_motor.tolist(),
        }

    def _inject(self) -> None:
        for fault, after in self.settings.injections:
            if self.commands != after:
                continue
            log.warning("injecting %s after %d commands", fault, after)
            if fault == "die":
                os._exit(3)
            elif fault == "drop_frames":
                self.drop_left = _DROP_COUNT
            elif fault == "late_frames":
                self.late_left = _DROP_COUNT
            elif fault == "tracking_loss":
                self.tracking_lost_left = _TRACKING_LOSS_COMMANDS
            elif fault in ("joint_limit", "estop"):
                self._latch(fault)


def _joint_names() -> tuple[str, ...]:
    from bertctl.robot.pybullet_sim import JOINT_NAMES

    return JOINT_NAMES


def _standing_params() -> Any:
    from bertctl.core.cpg import CpgParams

    return CpgParams(0.0, 0.0, 0.0, 10.0, 10.0)


def _state_dict(sensors: Any, sim: Any) -> dict[str, Any]:
    return {
        "t": sensors.time_s,
        "q": sensors.joint_position_rad.tolist(),
        "qd": sensors.joint_velocity_radps.tolist(),
        "theta": sensors.motor_position_rad.tolist(),
        "theta_dot": sensors.motor_velocity_radps.tolist(),
        "tau": sensors.spring_torque_nm.tolist(),
        "imu_acc": sensors.imu_acceleration_mps2.tolist(),
        "imu_gyro": sensors.imu_angular_velocity_radps.tolist(),
        "tracking": {
            "t": sensors.tracking.time_s,
            "position": sensors.tracking.position_m.tolist(),
            "rpy": sensors.tracking.rpy_rad.tolist(),
            "stale": False,
        },
    }
