"""``bertctl driver-stub``: a stand-in for bert's driver, speaking protocol v1, backed by PyBullet.

It enforces the driver's half of the safety on its own: every command is clamped to the
motor velocity cap (over the time it actually simulates), the joint limits and the step limit,
whatever the client sent; a watchdog latches the robot into a hold when no command arrives for
100 ms (``--watchdog-ms``) while armed (off real time counted from the reply to the last
command); an e-stop latches the same way, from any state. Latched faults refuse
commands until an explicit ``rearm``. A robot not yet reset is disarmed and cannot be armed.
No client can crash it or hold it: see ``stub_server`` and docs/reliability.md.

Faults can be injected (``--inject FAULT@N``: after N commands): dropped or late frames,
tracking loss, a joint at its limit, the driver dying.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import os
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from bertctl import __version__
from bertctl.errors import ConfigError
from bertctl.hardware.frames import CLIENT_FRAMES, FrameError, check_frame
from bertctl.hardware.protocol import FAULTS, PROTOCOL_VERSION, excerpt
from bertctl.hardware.safety import (
    BERT_LIMITS,
    SafetyLimits,
    UnsafeCommandError,
    clamp_targets,
    commanded_velocity,
    tightest,
)
from bertctl.robot.factory import sim_backend
from bertctl.testing.stub_rules import StubSettings
from bertctl.testing.stub_server import RefusedRequestError, SessionServer

if TYPE_CHECKING:
    from bertctl.core.sensors import Sensors
    from bertctl.robot.pybullet_sim import PyBulletSim

__all__ = ["DriverStub", "StubSettings", "parse_injection", "stub_limits"]

log = logging.getLogger(__name__)
_DROP_COUNT = 3
_LATE_S = 0.3
_TRACKING_LOSS_COMMANDS = 40  # 0.2 s at 200 Hz
_LISTEN_BACKLOG = 512  # connections the kernel queues for accept: a flood must not drop a client's SYN


def parse_injection(text: str) -> tuple[str, int]:
    """``FAULT@N`` into (fault, N)."""
    fault, sep, count = text.partition("@")
    if fault not in FAULTS or not sep or not count.isdigit():
        raise ConfigError(f"--inject expects FAULT@N with FAULT one of {', '.join(FAULTS)}, got {text!r}")
    return fault, int(count)


def stub_limits(sim: PyBulletSim) -> SafetyLimits:
    """The robot's limits in paper coordinates (hip and absolute-knee angle ranges): bert's,
    with the simulated model's motor cap where it is tighter, never looser (a model file with a
    cap of 100 rad/s still gets bert's 4), as the client's are."""
    return tightest(replace(BERT_LIMITS, max_motor_velocity_radps=sim.actuator.max_motor_velocity_radps))


class DriverStub:
    """Serve one client at a time on ``settings.host:settings.port``; ``close()`` stops it.

    ``clock`` is the time the watchdog, the session rules and the wrong-token backoff read
    (seconds, monotonic): the real one, unless a test moves time itself.
    """

    def __init__(self, settings: StubSettings, clock: Callable[[], float] = time.monotonic) -> None:
        self.settings = settings
        self.clock = clock
        self.sim = sim_backend(settings.model)
        self.limits = stub_limits(self.sim)
        server = socket.create_server((settings.host, settings.port), backlog=_LISTEN_BACKLOG)
        self.address = server.getsockname()[:2]
        self.front = SessionServer(server, self, settings.rules(), clock)
        self.max_commanded_velocity_radps = 0.0
        self.commands = 0
        self.watchdog: threading.Thread | None = None
        self.ready = False  # whether the robot was reset once: before, it has no state to hold
        self._lock = threading.Lock()  # the robot's state and the simulation
        self.armed = False
        self.latched: str | None = None
        self.last_command_at = self.clock()
        self.targets = np.zeros(8)
        self.tracking_lost_left = 0  # commands whose tracking samples are stale
        self.drop_left = 0
        self.late_left = 0

    # -- serving -----------------------------------------------------------------------
    def serve_forever(self) -> None:
        """Accept clients until ``close()`` (or the process is stopped); no client ends it."""
        self.watchdog = threading.Thread(target=self._watch, name="stub-watchdog", daemon=True)
        self.watchdog.start()
        self.front.serve_forever()

    def close(self) -> None:
        """Stop accepting clients (``serve_forever`` returns), stop the watchdog, close the simulation."""
        self.front.close()
        with self._lock:
            self.ready = self.armed = False
            self.sim.close()

    def __enter__(self) -> DriverStub:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _watch(self) -> None:
        while not self.front.closed.is_set():
            time.sleep(self.settings.watchdog_s / 4)
            try:
                with self._lock:
                    late = self.clock() - self.last_command_at > self.settings.watchdog_s
                    if self.armed and self.latched is None and late:
                        self._latch("watchdog")
            except Exception:  # the watchdog outlives any error: log it and keep watching
                log.exception("the watchdog's check failed")

    def _latch(self, fault: str) -> None:
        """Hold the motors where they are and refuse commands until rearmed (from any state)."""
        self.latched = fault
        self.armed = False
        if self.ready:  # a robot never reset has no motor positions to hold: it is simply disarmed
            self.targets = self.sim._theta.copy()
            self.sim.command(self.targets)

    # -- the session (``stub_server.Session``) ---------------------------------------------
    def refusal(self, hello: dict[str, Any]) -> str | None:
        """Why a hello is refused, its token aside (None: check the token)."""
        if hello["type"] != "hello":
            return "expected hello"
        try:
            hello = check_frame(hello, CLIENT_FRAMES)
        except FrameError as exc:
            return str(exc)
        protocol = hello["protocol"]
        if type(protocol) is not int or protocol != PROTOCOL_VERSION:
            return f"protocol {excerpt(protocol)} not supported (driver speaks {PROTOCOL_VERSION})"
        return None

    def authenticates(self, hello: dict[str, Any]) -> bool:
        """Whether a well-formed hello carries the token (any, when the stub has none). Both are
        hashed first, so the comparison takes the same time whatever their lengths."""
        token = self.settings.token
        offered = hello["token"]
        if not token:
            return True
        return bool(offered) and hmac.compare_digest(_digest(offered), _digest(token))

    def welcome(self) -> dict[str, Any]:
        """The handshake's answer: who the robot is and its limits."""
        return {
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

    def answer(self, message: dict[str, Any]) -> dict[str, Any] | None:
        """The reply to a checked frame (None: a dropped frame, injected)."""
        kind = message["type"]
        if kind == "command":
            return self._command(message)
        if kind == "reset":
            return self._reset(message)
        if kind == "stats":
            return self._stats()
        return self._control(kind)

    def end(self) -> None:
        """A lost client disarms the robot; a latch stays latched (the next client must rearm)."""
        with self._lock:
            self.armed = False

    # -- messages ----------------------------------------------------------------------
    def _status(self) -> dict[str, Any]:
        return {"armed": self.armed, "latched": self.latched}

    def _stats(self) -> dict[str, Any]:
        with self._lock:
            return {
                "type": "stats",
                "max_commanded_velocity_radps": self.max_commanded_velocity_radps,
                "commands": self.commands,
            }

    def _control(self, kind: str) -> dict[str, Any]:
        with self._lock:
            if kind == "arm" and self.latched is None and self.ready:
                self.armed = True
                self.last_command_at = self.clock()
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
            settings = NoiseSettings.off() if message["deterministic"] else NoiseSettings()
            noise = sample_noise(settings, np.random.default_rng(message["seed"]))
            standing = CpgController("pronk", _standing_params(), self.sim.geometry).standing_targets_rad()
            sensors = self.sim.reset(noise, standing)
            self.ready = True
            self.targets = standing.copy()
            self.tracking_lost_left = 0  # the operator put the robot back in view
            self.drop_left = self.late_left = 0
            return {"type": "reset_done", "status": self._status(), "state": _state_dict(sensors, self.sim)}

    def _command(self, message: dict[str, Any]) -> dict[str, Any] | None:
        with self._lock:
            if not self.ready:
                raise RefusedRequestError("command before the first reset: reset the robot first")
            self.commands += 1
            self._inject()
            now = self.clock()
            if self.armed and now - self.last_command_at > self.settings.watchdog_s:
                self._latch("watchdog")
            self.last_command_at = now
            if self.drop_left > 0:
                self.drop_left -= 1
                return None
            held_s = self._simulated_s(message["duration_s"])
            refused = self._apply(message["targets"], held_s)
            start = time.perf_counter()
            samples = self.sim.advance(held_s)
            reply = self._state_reply(message["seq"], refused, samples)
            if not self.settings.realtime:
                # off real time, the simulation's own compute is not robot time: the client's
                # window opens when its reply is ready, not when its command arrived (a loaded
                # machine that slows the physics must not be read as a silent client)
                self.last_command_at = self.clock()
        if self.late_left > 0:
            self.late_left -= 1
            time.sleep(_LATE_S)
        if self.settings.realtime:
            time.sleep(max(0.0, held_s - (time.perf_counter() - start)))
        return reply

    def _simulated_s(self, duration_s: float) -> float:
        """The time the simulation will run for ``duration_s``: whole physics steps, at least one
        (as ``PyBulletSim.advance`` rounds it)."""
        return max(1, round(duration_s / self.sim.dt_s)) * self.sim.dt_s

    def _apply(self, targets: list[float], held_s: float) -> str | None:
        """Send the targets, clamped for a hold of ``held_s``, to the motors; why not (None: sent)."""
        if self.latched is not None:
            return f"latched: {self.latched}"
        if not self.armed:
            return "not armed"
        try:
            safe = clamp_targets(targets, self.targets, self.limits, held_s)
        except UnsafeCommandError as exc:
            return str(exc)
        velocity = commanded_velocity(safe, self.targets, held_s)
        self.max_commanded_velocity_radps = max(self.max_commanded_velocity_radps, velocity)
        self.targets = safe
        self.sim.command(safe)
        return None

    def _state_reply(self, seq: int | None, refused: str | None, samples: tuple[Any, ...]) -> dict[str, Any]:
        sensors = self.sim.sensors()
        peak_joint, peak_motor = self.sim.peak_velocities()
        stale = self.tracking_lost_left > 0
        self.tracking_lost_left = max(0, self.tracking_lost_left - 1)
        return {
            "type": "state",
            "seq": seq,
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


def _state_dict(sensors: Sensors, sim: PyBulletSim) -> dict[str, Any]:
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


def _digest(text: str) -> bytes:
    return hashlib.sha256(text.encode("utf-8", "surrogatepass")).digest()  # JSON may carry a lone surrogate
