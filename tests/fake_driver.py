"""A malicious robot driver for the client's tests: a normal session of bert, then chosen frames perturbed.

``FakeDriver`` listens on loopback and serves protocol v1 as a well-behaved driver would: bert's
joints and limits in its welcome, a standing start pose at ``reset``, a robot clock that runs
with each hold, a trunk walking forward at 0.2 m/s tracked at 60 Hz. A test sets ``perturb``,
which sees each reply before it is sent and returns it changed (a dict, or raw bytes), or
None to send it as it is; ``commands`` records every target the client sent, so a test can
check none left bert's limits. No simulator: each case costs a few milliseconds.
"""

from __future__ import annotations

import contextlib
import json
import math
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from bertctl.hardware.safety import BERT_LIMITS

TRACKING_HZ = 60.0
WALK_MPS = 0.2
STANDING_RAD = [-0.5, 0.5] * 4  # hips and knees of a standing bert, inside the limits
JOINTS = [f"{leg}_{joint}" for leg in ("FR", "FL", "HR", "HL") for joint in ("hip", "knee")]  # bert's URDF

Perturb = Callable[[dict[str, Any], dict[str, Any]], "dict[str, Any] | bytes | None"]
"""``perturb(request, reply)``: the reply to send instead (a dict or raw bytes), or None."""


def sample_at(t_s: float) -> dict[str, Any]:
    """The tracking sample of the walking trunk at robot time ``t_s``."""
    return {"t": t_s, "position": [WALK_MPS * t_s, 0.0, 0.2], "rpy": [0.0, 0.0, 0.0], "stale": False}


def state_at(t_s: float) -> dict[str, Any]:
    """The robot's state at ``t_s``: standing, motors at their targets, the last tracking sample."""
    tracked_s = math.floor(t_s * TRACKING_HZ + 1e-9) / TRACKING_HZ
    return {
        "t": t_s,
        "q": list(STANDING_RAD),
        "qd": [0.0] * 8,
        "theta": list(STANDING_RAD),
        "theta_dot": [0.0] * 8,
        "tau": [0.0] * 8,
        "imu_acc": [0.0, 0.0, 9.81],
        "imu_gyro": [0.0] * 3,
        "tracking": sample_at(tracked_s),
    }


def welcome() -> dict[str, Any]:
    """A welcome as bert's driver sends it."""
    return {
        "type": "welcome",
        "protocol": 1,
        "robot_id": "fake-bert",
        "simulated": True,
        "driver_version": "fake",
        "joints": list(JOINTS),
        "limits": BERT_LIMITS.as_dict(),
        "total_mass_kg": 3.1,
        "watchdog_s": 0.1,
        "tracking_hz": TRACKING_HZ,
    }


@dataclass
class Session:
    """One client's session: the robot's clock and status."""

    t_s: float = 0.0
    armed: bool = False
    latched: str | None = None

    def status(self) -> dict[str, Any]:
        return {"armed": self.armed, "latched": self.latched}

    def answer(self, message: dict[str, Any]) -> dict[str, Any]:
        """A well-behaved driver's reply to ``message``."""
        kind = message["type"]
        if kind == "hello":
            return welcome()
        if kind == "reset":
            self.t_s, self.armed = 0.0, False
            return {"type": "reset_done", "status": self.status(), "state": state_at(0.0)}
        if kind == "command":
            return self._state(message)
        if kind == "stats":
            return {"type": "stats", "max_commanded_velocity_radps": 0.0, "commands": 0}
        if kind == "arm":
            self.armed = self.latched is None
        elif kind in ("disarm", "estop"):
            self.armed = False
            self.latched = "estop" if kind == "estop" else self.latched
        elif kind == "rearm":
            self.latched = None
        return {"type": "ack", "of": kind, "status": self.status()}

    def _state(self, message: dict[str, Any]) -> dict[str, Any]:
        start_s, self.t_s = self.t_s, self.t_s + message["duration_s"]
        ticks = range(math.floor(start_s * TRACKING_HZ + 1e-9) + 1, math.floor(self.t_s * TRACKING_HZ + 1e-9) + 1)
        return {
            "type": "state",
            "seq": message["seq"],
            "status": self.status(),
            "refused": None if self.armed else "not armed",
            "state": state_at(self.t_s),
            "tracking": [sample_at(tick / TRACKING_HZ) for tick in ticks],
            "peak_joint_radps": [1.0] * 8,
            "peak_motor_radps": [1.0] * 8,
        }


@dataclass
class FakeDriver:
    """Serve sessions on loopback until closed; ``address`` is ``HOST:PORT``.

    ``reset_delay_s``: how long the driver takes to answer a ``reset`` (its operator).
    """

    perturb: Perturb | None = None
    reset_delay_s: float = 0.0
    commands: list[list[float]] = field(default_factory=list)
    answered: int = 0

    def __post_init__(self) -> None:
        self._server = socket.create_server(("127.0.0.1", 0))
        self.address = f"127.0.0.1:{self._server.getsockname()[1]}"
        threading.Thread(target=self._serve, daemon=True).start()

    def close(self) -> None:
        self._server.close()

    def _serve(self) -> None:
        while True:
            try:
                client, _ = self._server.accept()
            except OSError:
                return
            threading.Thread(target=self._converse, args=(client,), daemon=True).start()

    def _converse(self, client: socket.socket) -> None:
        session = Session()
        with client, client.makefile("rb") as reader, contextlib.suppress(OSError, ValueError):
            for line in reader:
                message = json.loads(line)
                reply = self._reply(session, message)
                data = reply if isinstance(reply, bytes) else json.dumps(reply).encode()
                client.sendall(data + b"\n")

    def _reply(self, session: Session, message: dict[str, Any]) -> dict[str, Any] | bytes:
        if message["type"] == "command":
            self.commands.append(message["targets"])
        if message["type"] == "reset" and self.reset_delay_s:
            time.sleep(self.reset_delay_s)
        reply = session.answer(message)
        changed = self.perturb(message, reply) if self.perturb is not None else None
        self.answered += 1
        return reply if changed is None else changed


@contextlib.contextmanager
def fake_driver(perturb: Perturb | None = None, *, reset_delay_s: float = 0.0) -> Iterator[FakeDriver]:
    """A ``FakeDriver``, closed on exit."""
    driver = FakeDriver(perturb, reset_delay_s)
    try:
        yield driver
    finally:
        driver.close()


def outside_limits(targets: list[float]) -> bool:
    """Whether a command's targets leave bert's joint limits."""
    pairs = zip(targets, BERT_LIMITS.position_low_rad, BERT_LIMITS.position_high_rad, strict=True)
    return any(not low <= value <= high for value, low, high in pairs)
