"""bertctl's wire protocol to a robot driver, version 1 (docs/hardware.md).

One TCP connection; every message is one line of JSON (UTF-8, ``\\n``-terminated) with a ``type``.
The client speaks first (``hello`` with the protocol version and the shared token); the driver
answers ``welcome`` (robot id, joints, limits) or ``refused`` (reason) and closes.

Control is lock-step: the client sends a ``command`` (motor targets of the 8 joints, a sequence
number, a timestamp, and how long to hold them); the driver runs for that long and answers a
``state`` frame with the same sequence number (joint and motor positions and velocities, spring
torques, IMU, status flags, peak velocities) and the tracking samples taken meanwhile (each with
a staleness flag). Control messages (``arm``, ``disarm``, ``estop``, ``rearm``, ``reset``) get an
``ack`` with the status after them.
"""

from __future__ import annotations

import contextlib
import json
import math
import socket
from dataclasses import dataclass
from typing import Any

from bertctl.errors import BertctlError

__all__ = [
    "CONTROL_TYPES",
    "DEFAULT_PORT",
    "FAULTS",
    "PROTOCOL_VERSION",
    "Connection",
    "DriverLostError",
    "ProtocolError",
    "is_loopback",
    "parse_address",
]

PROTOCOL_VERSION = 1
DEFAULT_PORT = 7770
CONTROL_TYPES = ("arm", "disarm", "estop", "rearm", "reset")
FAULTS = ("drop_frames", "late_frames", "tracking_loss", "joint_limit", "estop", "die")
_MAX_LINE = 1 << 20


class ProtocolError(BertctlError):
    """The peer broke the protocol, or refused us (wrong token or version)."""

    exit_code = 2


class DriverLostError(BertctlError):
    """The connection to the driver dropped or timed out."""

    exit_code = 1


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (or ``HOST``) into its parts.

    Raises:
        ProtocolError: not of that form.
    """
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = text, str(DEFAULT_PORT)
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ProtocolError(f"--robot expects HOST:PORT, got {text!r}")
    return host, int(port)


def is_loopback(host: str) -> bool:
    """Whether ``host`` resolves to a loopback address only."""
    try:
        infos = socket.getaddrinfo(host, None)
    except socket.gaierror:
        return False
    addresses = {info[4][0] for info in infos}
    return all(a.startswith("127.") or a == "::1" for a in addresses)


def _finite(value: Any) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, list):
        return all(_finite(v) for v in value)
    if isinstance(value, dict):
        return all(_finite(v) for v in value.values())
    return True


@dataclass
class Connection:
    """One end of a protocol connection: send and receive whole messages."""

    sock: socket.socket

    def __post_init__(self) -> None:
        self._reader = self.sock.makefile("rb")

    def send(self, message: dict[str, Any]) -> None:
        """Send one message.

        Raises:
            DriverLostError: the connection is gone.
        """
        try:
            self.sock.sendall(json.dumps(message, separators=(",", ":")).encode() + b"\n")
        except OSError as exc:
            raise DriverLostError(f"connection lost: {exc.strerror or exc}") from None

    def receive(self) -> dict[str, Any]:
        """The next message.

        Raises:
            DriverLostError: closed or timed out.
            ProtocolError: not a JSON object with a ``type``, or with non-finite numbers.
        """
        try:
            line = self._reader.readline(_MAX_LINE)
        except (OSError, TimeoutError) as exc:
            raise DriverLostError(f"connection lost: {getattr(exc, 'strerror', None) or exc or 'timeout'}") from None
        if not line:
            raise DriverLostError("connection closed by the peer")
        try:
            message = json.loads(line)
        except ValueError:
            raise ProtocolError("received a frame that is not JSON") from None
        if not isinstance(message, dict) or not isinstance(message.get("type"), str):
            raise ProtocolError("received a frame without a type")
        if not _finite(message):
            raise ProtocolError(f"received a {message['type']} frame with non-finite numbers")
        return message

    def close(self) -> None:
        """Close both directions."""
        for closer in (self._reader.close, self.sock.close):
            with contextlib.suppress(OSError):
                closer()
