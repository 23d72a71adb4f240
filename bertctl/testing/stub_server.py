"""The driver stub's front door: accepts clients so that none can crash it or hold it.

Each client gets a thread of its own (at most ``MAX_CONNECTIONS`` at once; more are turned
away), and must send its whole ``hello`` within the hello deadline: handshakes run side by
side, so a client trickling bytes before it authenticates keeps no one else out. The robot
serves one authenticated client at a time; another that says hello meanwhile waits up to half a
second and is refused as busy. Every later frame must arrive whole within the idle timeout and
fit its schema (``bertctl.hardware.frames``) before the session sees it. Whatever goes wrong
while serving a client drops that client only:

- a frame that cannot be read (too long, not JSON, too deep, non-finite numbers): dropped;
- a frame that breaks its schema, or a request the robot refuses to serve: answered with
  ``error`` and the reason, then dropped;
- any other error (a bug): logged with its traceback, answered with ``error``, dropped.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
import time
from typing import Any, Protocol

from bertctl.errors import BertctlError
from bertctl.hardware.frames import CLIENT_FRAMES, FrameError, check_frame
from bertctl.hardware.protocol import Connection, DriverLostError, ProtocolError, excerpt

__all__ = ["MAX_CONNECTIONS", "RefusedRequestError", "Session", "SessionServer"]

log = logging.getLogger(__name__)
MAX_CONNECTIONS = 8  # clients handled at once (one holds the robot, the others wait or are refused)
_MAX_CLIENT_FRAME_BYTES = 16384  # a command is ~200 bytes
_SESSION_WAIT_S = 0.5  # how long an authenticated client waits for the robot (bertctl's client: 1 s)
_SEND_TIMEOUT_S = 5.0  # a client that does not read its replies is dropped
_ACCEPT_POLL_S = 0.25


class RefusedRequestError(BertctlError):
    """A well-formed request the robot will not serve (a command before the first reset):
    answered with ``error``, then the client is dropped."""


class Session(Protocol):
    """What the server serves: the robot behind protocol v1."""

    def refusal(self, hello: dict[str, Any]) -> str | None:
        """Why this hello is refused (wrong token or protocol, malformed); None: welcome it."""
        ...

    def welcome(self) -> dict[str, Any]:
        """The ``welcome`` frame."""
        ...

    def answer(self, message: dict[str, Any]) -> dict[str, Any] | None:
        """The reply to a checked client frame (None: no reply).

        Raises:
            RefusedRequestError: the request is refused and its client dropped.
        """
        ...

    def end(self) -> None:
        """The session's client is gone (disarm the robot)."""
        ...


class SessionServer:
    """Accept clients on ``server`` until ``close()``; serve ``session`` to one at a time."""

    def __init__(self, server: socket.socket, session: Session, *, hello_deadline_s: float, idle_timeout_s: float):
        self.server, self.session = server, session
        self.hello_deadline_s, self.idle_timeout_s = hello_deadline_s, idle_timeout_s
        self.server.settimeout(_ACCEPT_POLL_S)
        self._session = threading.Lock()  # held by the one authenticated client
        self._slots = threading.BoundedSemaphore(MAX_CONNECTIONS)
        self.closed = threading.Event()

    def serve_forever(self) -> None:
        """Accept clients until ``close()``; no client ends it."""
        while not self.closed.is_set():
            try:
                client, _ = self.server.accept()
            except TimeoutError:
                continue
            except OSError as exc:
                if self.closed.is_set():
                    return
                log.warning("accept failed: %s", exc)  # out of file descriptors, say: try again
                time.sleep(_ACCEPT_POLL_S)
                continue
            self._start_handler(client)

    def close(self) -> None:
        """Stop accepting clients: ``serve_forever`` returns."""
        self.closed.set()
        self.server.close()

    def _start_handler(self, client: socket.socket) -> None:
        if not self._slots.acquire(blocking=False):
            log.warning("too many clients at once: turned one away")
            client.close()
            return
        try:
            threading.Thread(target=self._handle, args=(client,), name="stub-client", daemon=True).start()
        except RuntimeError:  # no thread to spare
            self._slots.release()
            client.close()

    def _handle(self, client: socket.socket) -> None:
        """One client, from its hello to its last frame; whatever it sends, only it is dropped."""
        client.settimeout(_SEND_TIMEOUT_S)
        connection = Connection(client, max_line_bytes=_MAX_CLIENT_FRAME_BYTES)
        try:
            self._converse(connection)
        except DriverLostError as exc:
            log.info("client gone: %s", exc)
        except (FrameError, RefusedRequestError) as exc:
            log.info("dropped a client: %s", exc)
            _try_send(connection, {"type": "error", "reason": str(exc)})
        except ProtocolError as exc:  # a frame that cannot be read gets no answer
            log.info("dropped a client: %s", exc)
        except Exception:  # a bug in a handler: the client is dropped, the stub serves on
            log.exception("a handler failed; dropped its client")
            _try_send(connection, {"type": "error", "reason": "internal error in the driver stub"})
        finally:
            connection.close()
            self._slots.release()

    def _converse(self, connection: Connection) -> None:
        hello = connection.receive(self.hello_deadline_s)
        reason = self.session.refusal(hello)
        if reason is None and not self._session.acquire(timeout=_SESSION_WAIT_S):
            reason = "busy: another client holds the robot"
        if reason is not None:
            connection.send({"type": "refused", "reason": reason})
            return
        try:
            connection.send(self.session.welcome())
            while True:
                message = connection.receive(self.idle_timeout_s)
                if message["type"] not in CLIENT_FRAMES or message["type"] == "hello":
                    connection.send({"type": "error", "reason": f"unknown message type {excerpt(message['type'])}"})
                    continue
                reply = self.session.answer(check_frame(message, CLIENT_FRAMES))
                if reply is not None:
                    connection.send(reply)
        finally:
            self.session.end()
            self._session.release()


def _try_send(connection: Connection, message: dict[str, Any]) -> None:
    with contextlib.suppress(BertctlError):  # the client is being dropped anyway
        connection.send(message)
