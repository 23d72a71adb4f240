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

Every frame is checked on arrival, on both sides: first that it can be read at all
(``decode_frame``: length, JSON, depth, finite numbers), then that it fits the schema of its type
(``bertctl.hardware.frames``). Each read has a deadline for the whole frame.
"""

from __future__ import annotations

import contextlib
import json
import math
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from bertctl.errors import BertctlError

__all__ = [
    "DEFAULT_PORT",
    "FAULTS",
    "HANDSHAKE_PATIENCE_S",
    "MAX_DEPTH",
    "MAX_LINE_BYTES",
    "PROTOCOL_VERSION",
    "Connection",
    "DriverLostError",
    "DriverTimeoutError",
    "ProtocolError",
    "check_host",
    "decode_frame",
    "excerpt",
    "is_loopback",
    "open_session",
    "parse_address",
    "shown",
]

PROTOCOL_VERSION = 1
DEFAULT_PORT = 7770
FAULTS = ("drop_frames", "late_frames", "tracking_loss", "joint_limit", "estop", "die")
MAX_LINE_BYTES = 1 << 20  # the longest frame read by default (a driver's state frame is ~2 KB)
MAX_DEPTH = 8  # containers within containers in one frame (a state frame has 4)
_CHUNK_BYTES = 65536
MAX_HOST_CHARS = 253  # a DNS name (RFC 1035), dots included
MAX_LABEL_CHARS = 63  # one label of it
# Chosen: how long a client keeps trying when a driver closes the connection before its first
# reply, as the stub does to its oldest unanswered socket while others flood it (a few
# milliseconds' chance under load). Long enough for a flood, short against the operator's wait.
HANDSHAKE_PATIENCE_S = 5.0


class ProtocolError(BertctlError):
    """The peer broke the protocol, or refused us (wrong token or version)."""

    exit_code = 2


class DriverLostError(BertctlError):
    """The connection to the driver dropped or timed out."""

    exit_code = 1


class DriverTimeoutError(DriverLostError):
    """The peer's frame did not arrive whole within its deadline (the connection may live on)."""


def check_host(host: str, option: str = "--robot") -> str:
    """``host`` if it can be a host name or address: at most 253 characters, each dot-separated
    label at most 63 once encoded (IDNA), as resolvers require (a longer one made the socket
    library raise ``UnicodeError``).

    Raises:
        ProtocolError: it cannot (bad input, exit 2).
    """
    try:
        encoded = host.encode("idna")
    except UnicodeError:
        encoded = b"?" * (MAX_HOST_CHARS + 1)  # a label too long, or not encodable
    longest = max((len(label) for label in encoded.split(b".")), default=0)
    if not host or len(encoded) > MAX_HOST_CHARS or longest > MAX_LABEL_CHARS:
        raise ProtocolError(
            f"{option}: {excerpt(host)} is not a host name (at most {MAX_HOST_CHARS} characters, "
            f"{MAX_LABEL_CHARS} between dots)"
        )
    return host


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (or ``HOST``) into its parts.

    Raises:
        ProtocolError: not of that form, or a host that cannot be a host name (``check_host``).
    """
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = text, str(DEFAULT_PORT)
    if not host or not (port.isascii() and port.isdigit()) or not 0 < int(port) < 65536:  # not '²'
        raise ProtocolError(f"--robot expects HOST:PORT, got {excerpt(text)}")
    return check_host(host), int(port)


def is_loopback(host: str) -> bool:
    """Whether ``host`` resolves to a loopback address only (a name that cannot be resolved,
    or cannot be a host name at all, is not)."""
    try:
        infos = socket.getaddrinfo(host, None)
    except (socket.gaierror, UnicodeError):
        return False
    addresses = {info[4][0] for info in infos}
    return all(a.startswith("127.") or a == "::1" for a in addresses)


def excerpt(value: Any, limit: int = 60) -> str:
    """``repr(value)``, cut to ``limit`` characters: safe to put a peer's value in a message."""
    shown = repr(value)
    return shown if len(shown) <= limit else shown[: limit - 3] + "..."


def shown(text: str, limit: int = 200) -> str:
    """A peer's free text (a refusal's reason, a latched fault) fit for a terminal: one line,
    newlines, escape sequences and other control characters escaped as ``repr`` writes them,
    cut to ``limit`` characters."""
    escaped = repr(text)[1:-1]
    return escaped if len(escaped) <= limit else escaped[: limit - 3] + "..."


def _shape_problem(message: dict[str, Any]) -> str | None:
    """What makes a parsed frame unreadable (too deep, non-finite numbers); walked without recursion."""
    stack: list[tuple[Any, int]] = [(message, 1)]
    while stack:
        value, depth = stack.pop()
        if isinstance(value, float) and not math.isfinite(value):
            return "non-finite numbers"
        if isinstance(value, dict | list):
            if depth > MAX_DEPTH:
                return f"more than {MAX_DEPTH} levels of nesting"
            children = value.values() if isinstance(value, dict) else value
            stack.extend((child, depth + 1) for child in children)
    return None


def decode_frame(line: bytes) -> dict[str, Any]:
    """One line read as a frame: a JSON object with a string ``type``, at most ``MAX_DEPTH``
    containers deep, without NaN or infinite numbers. Its fields are checked by
    ``bertctl.hardware.frames.check_frame``.

    Raises:
        ProtocolError: the line is not such a frame.
    """
    try:
        message = json.loads(line)
    except (ValueError, RecursionError):  # RecursionError: nested deeper than the parser goes
        raise ProtocolError("received a frame that is not JSON") from None
    if not isinstance(message, dict) or not isinstance(message.get("type"), str):
        raise ProtocolError("received a frame without a type")
    problem = _shape_problem(message)
    if problem is not None:
        raise ProtocolError(f"received a {excerpt(message['type'])} frame with {problem}")
    return message


@dataclass
class Connection:
    """One end of a protocol connection: send and receive whole messages.

    Each ``receive`` must get its whole frame within its timeout (by default the socket's
    timeout), however the peer trickles it in, and a frame longer than ``max_line_bytes`` is
    refused before it is parsed.
    """

    sock: socket.socket
    max_line_bytes: int = MAX_LINE_BYTES

    def __post_init__(self) -> None:
        self._buffer = bytearray()
        self._timeout_s = self.sock.gettimeout()

    def send(self, message: dict[str, Any]) -> None:
        """Send one message.

        Raises:
            DriverLostError: the connection is gone.
            ProtocolError: the message holds a non-finite number (never sent).
        """
        try:
            line = json.dumps(message, separators=(",", ":"), allow_nan=False).encode() + b"\n"
        except ValueError:
            raise ProtocolError(f"refused to send a {message.get('type')} frame with non-finite numbers") from None
        try:
            self.sock.sendall(line)
        except OSError as exc:
            raise DriverLostError(f"connection lost: {exc.strerror or exc}") from None

    def receive(self, timeout_s: float | None = None) -> dict[str, Any]:
        """The next message, which must arrive whole within ``timeout_s`` (default: the socket's
        timeout; None on a blocking socket: no limit).

        Raises:
            DriverLostError: closed, or timed out (``DriverTimeoutError``: what arrived of the
                frame is kept, so a later ``receive`` may finish it).
            ProtocolError: too long, not JSON, not an object with a ``type``, too deep, or with
                non-finite numbers.
        """
        return decode_frame(self._read_line(self._timeout_s if timeout_s is None else timeout_s))

    def _read_line(self, timeout_s: float | None) -> bytes:
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while (end := self._buffer.find(b"\n")) < 0:
            if len(self._buffer) > self.max_line_bytes:
                raise ProtocolError(f"received a frame longer than {self.max_line_bytes} bytes")
            chunk = self._recv(deadline)
            if not chunk:
                raise DriverLostError("connection closed by the peer")
            self._buffer += chunk
        if end > self.max_line_bytes:
            raise ProtocolError(f"received a frame longer than {self.max_line_bytes} bytes")
        line = bytes(self._buffer[:end])
        del self._buffer[: end + 1]
        return line

    def _recv(self, deadline: float | None) -> bytes:
        try:
            if deadline is not None:
                self.sock.settimeout(max(deadline - time.monotonic(), 1e-6))
            return self.sock.recv(_CHUNK_BYTES)
        except TimeoutError:
            raise DriverTimeoutError("connection lost: timed out") from None
        except OSError as exc:
            raise DriverLostError(f"connection lost: {exc.strerror or exc}") from None
        finally:
            if deadline is not None:
                with contextlib.suppress(OSError):
                    self.sock.settimeout(self._timeout_s)

    def close(self) -> None:
        """Close both directions."""
        with contextlib.suppress(OSError):
            self.sock.close()


def open_session(
    host: str,
    port: int,
    hello: dict[str, Any],
    *,
    timeout_s: float,
    patience_s: float = HANDSHAKE_PATIENCE_S,
    sleep: Callable[[float], None] = time.sleep,
) -> tuple[Connection, dict[str, Any]]:
    """Connect, send ``hello``: the connection and the driver's first reply (not yet checked).

    A connection the driver closes or resets before any reply is tried again, after a pause that
    grows from 20 ms to 0.5 s, for up to ``patience_s``; a reply that does not come within
    ``timeout_s`` is not.

    Raises:
        DriverLostError: the driver cannot be reached, does not answer in time, or closed every
            connection for ``patience_s``.
        ProtocolError: its first reply cannot be read.
    """
    deadline, pause = time.monotonic() + patience_s, 0.02
    while True:
        try:
            sock = socket.create_connection((host, port), timeout=5.0)
        except OSError as exc:
            raise DriverLostError(f"cannot reach the robot driver at {host}:{port}: {exc.strerror or exc}") from None
        sock.settimeout(timeout_s)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        connection = Connection(sock)
        try:
            connection.send(hello)
            return connection, connection.receive()
        except DriverTimeoutError:
            connection.close()
            raise
        except DriverLostError:
            connection.close()
            if time.monotonic() + pause > deadline:
                raise
        except BertctlError:
            connection.close()
            raise
        sleep(pause)
        pause = min(2 * pause, 0.5)
