"""The driver stub's front door: accepts clients so that none can crash it or hold it.

It cannot tell a legitimate client from an attacker on the same address, so every guarantee
comes from rules that are fair to both (docs/hardware.md, "Sessions"):

- **Before ``hello``** a connection costs no thread: one loop reads every pending hello side
  by side, and each must arrive whole within the hello deadline (2 s). At most ``MAX_PENDING``
  wait at once, and at most ``SessionRules.max_per_address`` per peer address (pending and
  authenticated together); a newcomer past either limit evicts the oldest pending connection
  (of its own address first): silent sockets that reconnect when dropped cannot keep out a
  client, whose hello, sent as it connects, is read before newcomers could push it out.
- **Authentication** (``stub_rules.TokenBackoff``): after a few wrong tokens in a row, an
  address's next token is checked only after 0.1 s, doubling up to 2 s (a hello meanwhile is
  refused unchecked); a success resets it. Every failure is logged.
- **The robot** serves one authenticated client at a time (at most ``MAX_SESSIONS`` wait for
  it; more are refused as busy at once). A session ends when its socket closes, whatever its
  latch: the robot is disarmed and any latch stays latched for the next client to rearm. A
  waiting client evicts a holder that has not moved the robot (a command it took) for
  ``evict_idle_s`` (2 s), whatever keepalives that holder sends; and a holder that has not moved
  it for ``max_unarmed_s`` (5 min) is dropped even when no one waits.

Every later frame must arrive whole within the idle timeout and fit its schema
(``bertctl.hardware.frames``) before the session sees it. Whatever goes wrong while serving a
client drops that client only:

- a frame that cannot be read (too long, not JSON, too deep, non-finite numbers): dropped;
- a frame that breaks its schema, or a request the robot refuses to serve: answered with
  ``error`` and the reason, then dropped;
- any other error (a bug): logged with its traceback, answered with ``error``, dropped.
"""

from __future__ import annotations

import contextlib
import json
import logging
import selectors
import socket
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from bertctl.errors import BertctlError
from bertctl.hardware.frames import CLIENT_FRAMES, FrameError, check_frame
from bertctl.hardware.protocol import Connection, DriverLostError, ProtocolError, decode_frame, excerpt
from bertctl.testing.stub_rules import MAX_PENDING, SessionRules, TokenBackoff

__all__ = ["MAX_SESSIONS", "RefusedRequestError", "Session", "SessionServer"]

log = logging.getLogger(__name__)
MAX_SESSIONS = 8  # authenticated clients at once (one holds the robot, the others wait for it)
_MAX_CLIENT_FRAME_BYTES = 16384  # a command is ~200 bytes
_SESSION_WAIT_S = 0.5  # how long an authenticated client waits for the robot (bertctl's client: 1 s)
_SEND_TIMEOUT_S = 5.0  # a client that does not read its replies is dropped
_TICK_S = 0.05  # how often the front door checks deadlines when nothing arrives
_ACCEPT_BATCH = 8  # connections accepted per turn of the loop, before pending hellos are read again


class RefusedRequestError(BertctlError):
    """A well-formed request the robot will not serve (a command before the first reset):
    answered with ``error``, then the client is dropped."""


class Session(Protocol):
    """What the server serves: the robot behind protocol v1."""

    def refusal(self, hello: dict[str, Any]) -> str | None:
        """Why this hello is refused, its token aside (malformed, another protocol); None: go on."""
        ...

    def authenticates(self, hello: dict[str, Any]) -> bool:
        """Whether a well-formed hello carries the right token (compared in constant time)."""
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
        """The session's client is gone (disarm the robot; a latch stays latched)."""
        ...


@dataclass(eq=False)
class _Pending:
    """A connection that has not said hello yet."""

    sock: socket.socket
    address: str
    since_s: float  # time.monotonic() at accept
    line: bytearray = field(default_factory=bytearray)


@dataclass(eq=False)
class _Holder:
    """The session that holds the robot: when it last moved it, and whether it is being evicted."""

    sock: socket.socket
    moved_at_s: float = 0.0  # its last command the robot took, or its welcome (``clock``)
    busy: bool = False  # answering a request: never evicted mid-request
    evicted: str | None = None

    def evict(self, reason: str) -> None:
        """Stop reading from it: its handler sees the socket close, says why, and ends."""
        self.evicted = reason
        log.info("evicting the client that holds the robot: %s", reason)
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RD)


class SessionServer:
    """Accept clients on ``server`` until ``close()``; serve ``session`` to one at a time.

    ``clock`` (seconds, monotonic) is what the holder's idle rules and the token backoff read;
    the hello deadline and the frame deadlines are real time.
    """

    def __init__(
        self,
        server: socket.socket,
        session: Session,
        rules: SessionRules | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.server, self.session, self.rules, self.clock = server, session, rules or SessionRules(), clock
        self.server.setblocking(False)
        self.backoff = TokenBackoff(clock)
        self.closed = threading.Event()
        self._robot = threading.Lock()  # held by the one authenticated client that has the robot
        self._state = threading.Lock()  # the holder record and the counts below
        self._holder: _Holder | None = None
        self._sessions = 0
        self._pending: list[_Pending] = []  # oldest first
        self._open = Counter[str]()  # connections per address, pending and authenticated
        self._selector = selectors.DefaultSelector()

    # -- the front door ---------------------------------------------------------------------
    def serve_forever(self) -> None:
        """Accept clients until ``close()``; no client ends it."""
        self._selector.register(self.server, selectors.EVENT_READ)
        try:
            while not self.closed.is_set():
                self._turn()
        finally:
            for pending in list(self._pending):
                self._drop_pending(pending)
            self._selector.close()

    def close(self) -> None:
        """Stop accepting clients: ``serve_forever`` returns."""
        self.closed.set()
        with contextlib.suppress(OSError):
            self.server.close()

    def _turn(self) -> None:
        try:
            ready = [key.data for key, _ in self._selector.select(_TICK_S)]
        except (OSError, ValueError):  # the server socket closed under us
            return
        for pending in ready:  # hellos first: a client that has spoken is never pushed out by newcomers
            if pending is not None and pending in self._pending:
                self._guarded(self._read_hello, pending)
        if None in ready:
            self._accept_some()
        self._expire_pending()
        self._evict_holder(someone_waits=False)

    def _guarded(self, step: Callable[[_Pending], None], pending: _Pending) -> None:
        """One step of a pending client: a bug in it drops that client, never the front door."""
        try:
            step(pending)
        except Exception:
            log.exception("the front door failed on a client; dropped it")
            if pending in self._pending:
                self._drop_pending(pending, {"type": "error", "reason": "internal error in the driver stub"})

    def _accept_some(self) -> None:
        for _ in range(_ACCEPT_BATCH):
            try:
                client, peer = self.server.accept()
            except BlockingIOError:
                return
            except OSError as exc:
                if not self.closed.is_set():
                    log.warning("accept failed: %s", exc)  # out of file descriptors, say: try again
                    time.sleep(_TICK_S)
                return
            self._admit(client, str(peer[0]))

    def _admit(self, client: socket.socket, address: str) -> None:
        """Make room for a new connection (evicting the oldest pending one), then wait for its hello."""
        if self._open[address] >= self.rules.max_per_address and not self._evict_oldest(address):
            log.warning("too many connections from %s: turned one away", address)
            client.close()
            return
        if len(self._pending) >= MAX_PENDING:
            self._evict_oldest(None)
        client.setblocking(False)
        pending = _Pending(client, address, time.monotonic())
        self._pending.append(pending)
        with self._state:
            self._open[address] += 1
        self._selector.register(client, selectors.EVENT_READ, pending)
        self._guarded(self._read_hello, pending)  # its hello is often here already

    def _evict_oldest(self, address: str | None) -> bool:
        """Drop the oldest pending connection (of ``address``; None: of any); whether there was one."""
        for pending in self._pending:
            if address is None or pending.address == address:
                self._drop_pending(pending)
                return True
        return False

    def _drop_pending(self, pending: _Pending, reply: dict[str, Any] | None = None) -> None:
        self._forget_pending(pending)
        if reply is not None:
            with contextlib.suppress(OSError, ValueError):
                pending.sock.send(json.dumps(reply).encode() + b"\n")  # a short frame, an empty send buffer
        self._closed(pending)

    def _closed(self, pending: _Pending, session: bool = False) -> None:
        """A connection is gone: close it; it no longer counts against its address (nor, for an
        authenticated one, against the sessions)."""
        pending.sock.close()
        with self._state:
            self._sessions -= session
            self._open[pending.address] -= 1
            if self._open[pending.address] <= 0:
                del self._open[pending.address]  # the table holds only addresses with connections

    def _forget_pending(self, pending: _Pending) -> None:
        self._pending.remove(pending)
        with contextlib.suppress(KeyError, ValueError):
            self._selector.unregister(pending.sock)

    def _expire_pending(self) -> None:
        now = time.monotonic()
        while self._pending and now - self._pending[0].since_s > self.rules.hello_deadline_s:
            self._drop_pending(self._pending[0])

    def _read_hello(self, pending: _Pending) -> None:
        """Read what has arrived of ``pending``'s hello, never past its end (the frames after it
        are the session's)."""
        try:
            data = pending.sock.recv(_MAX_CLIENT_FRAME_BYTES + 1, socket.MSG_PEEK)
            end = data.find(b"\n")
            pending.line += pending.sock.recv(end + 1 if end >= 0 else len(data)) if data else b""
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data or len(pending.line) > _MAX_CLIENT_FRAME_BYTES + 1:  # gone, or a hello too long
            self._drop_pending(pending)
        elif pending.line.endswith(b"\n"):
            self._hello(pending, bytes(pending.line[:-1]))

    def _hello(self, pending: _Pending, line: bytes) -> None:
        """Answer a whole hello: refused (with why), or handed to a session thread."""
        try:
            hello = decode_frame(line)
        except ProtocolError as exc:  # a frame that cannot be read gets no answer
            log.info("dropped a client: %s", exc)
            self._drop_pending(pending)
            return
        reason = self._refusal(hello, pending.address)
        if reason is not None:
            self._drop_pending(pending, {"type": "refused", "reason": reason})
            return
        with self._state:
            full = self._sessions >= MAX_SESSIONS
            self._sessions += not full
        if full:
            self._drop_pending(pending, {"type": "refused", "reason": "busy: another client holds the robot"})
            return
        self._forget_pending(pending)
        try:
            threading.Thread(target=self._handle, args=(pending,), name="stub-client", daemon=True).start()
        except RuntimeError:  # no thread to spare
            self._closed(pending, session=True)

    def _refusal(self, hello: dict[str, Any], address: str) -> str | None:
        reason = self.session.refusal(hello)
        if reason is not None:
            return reason
        wait_s = self.backoff.wait_s(address)
        if wait_s > 0:
            return f"too many wrong tokens from this address: try again in {wait_s:.1f} s"
        if not self.session.authenticates(hello):
            self.backoff.failed(address)
            return "wrong token"
        self.backoff.succeeded(address)
        return None

    # -- a session ----------------------------------------------------------------------------
    def _handle(self, pending: _Pending) -> None:
        """One authenticated client, to its last frame; whatever it sends, only it is dropped."""
        client = pending.sock
        client.setblocking(True)
        client.settimeout(_SEND_TIMEOUT_S)
        connection = Connection(client, max_line_bytes=_MAX_CLIENT_FRAME_BYTES)
        holder = _Holder(client)
        try:
            self._converse(connection, holder)
        except DriverLostError as exc:
            if holder.evicted is not None:
                _try_send(connection, {"type": "error", "reason": f"evicted: {holder.evicted}"})
            log.info("client gone: %s", holder.evicted or exc)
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
            self._closed(pending, session=True)

    def _converse(self, connection: Connection, holder: _Holder) -> None:
        if not self._take_robot(holder):
            connection.send({"type": "refused", "reason": "busy: another client holds the robot"})
            return
        try:
            connection.send(self.session.welcome())
            while True:
                message = connection.receive(self.rules.idle_timeout_s)
                if message["type"] not in CLIENT_FRAMES or message["type"] == "hello":
                    connection.send({"type": "error", "reason": f"unknown message type {excerpt(message['type'])}"})
                    continue
                self._serve(connection, holder, check_frame(message, CLIENT_FRAMES))
        finally:
            with self._state:
                self._holder = None
            self.session.end()
            self._robot.release()

    def _serve(self, connection: Connection, holder: _Holder, message: dict[str, Any]) -> None:
        with self._state:
            holder.busy = True
        reply = None
        try:
            reply = self.session.answer(message)
            if reply is not None:
                connection.send(reply)
        finally:
            self._worked(holder, message["type"], reply)

    def _worked(self, holder: _Holder, kind: str, reply: dict[str, Any] | None) -> None:
        """Note whether a request moved the robot (a command it took)."""
        now = self.clock()
        moved = kind == "command" and reply is not None and reply.get("refused", "") is None
        with self._state:
            holder.busy = False
            if moved:
                holder.moved_at_s = now

    def _take_robot(self, holder: _Holder) -> bool:
        """Wait for the robot (evicting an idle holder); whether this client got it."""
        deadline = time.monotonic() + _SESSION_WAIT_S
        evicted = False
        while time.monotonic() < deadline:
            if self._robot.acquire(timeout=_TICK_S):
                with self._state:
                    now = self.clock()
                    holder.moved_at_s = now
                    self._holder = holder
                return True
            if not evicted and self._evict_holder(someone_waits=True):
                evicted, deadline = True, time.monotonic() + _SESSION_WAIT_S  # give it time to go
        return False

    def _evict_holder(self, someone_waits: bool) -> bool:
        """Evict the holder where the rules say it must go (``SessionRules.eviction``); whether it was."""
        with self._state:
            current = self._holder
            if current is None or current.busy or current.evicted is not None:
                return False
            reason = self.rules.eviction(self.clock() - current.moved_at_s, someone_waits)
            if reason is not None:
                current.evict(reason)
            return reason is not None


def _try_send(connection: Connection, message: dict[str, Any]) -> None:
    with contextlib.suppress(BertctlError):  # the client is being dropped anyway
        connection.send(message)
