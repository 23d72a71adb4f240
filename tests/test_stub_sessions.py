"""Regressions of issue 30, item 2: a stub that gives the robot back (docs/reliability.md,
"Sessions, eviction and authentication"). Each case held the robot, or let a token be guessed,
before its fix. The session rules run on a clock the test moves; loopback only, bounded waits."""

from __future__ import annotations

import contextlib
import hmac
import logging
import selectors
import socket
import threading
import time
from typing import Any

import pytest

from bertctl.core.model import load_model
from bertctl.errors import BertctlError
from bertctl.hardware.client import HardwareBackend
from bertctl.hardware.protocol import DriverLostError, open_session
from bertctl.testing.driver_stub import StubSettings
from bertctl.testing.stub_rules import FREE_FAILURES
from tests.test_stub_attacks import CAP_RADPS, TOKEN, ManualClock, Raw, assert_serves, in_process_stub, raw

pytestmark = pytest.mark.sim

HELLO = {"type": "hello", "protocol": 1, "token": None}
EVICT_IDLE_S = StubSettings.evict_idle_s


class SilentFlood:
    """``count`` sockets that connect and say nothing, each reconnected as soon as the stub drops
    it, from a thread of their own until ``stop()``; ``connects`` counts every connection made."""

    def __init__(self, address: tuple[str, int], count: int) -> None:
        self.address, self.count, self.connects = address, count, 0
        self._stop = threading.Event()
        self._selector = selectors.DefaultSelector()
        for _ in range(count):
            self._open()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _open(self) -> None:
        try:
            sock = socket.create_connection(self.address, timeout=5.0)
        except OSError:
            return  # refused or timed out: the next turn tries again
        sock.setblocking(False)
        self._selector.register(sock, selectors.EVENT_READ)
        self.connects += 1

    def _run(self) -> None:
        while not self._stop.is_set():
            for key, _ in self._selector.select(0.05):
                try:
                    data = key.fileobj.recv(4096)
                except BlockingIOError:
                    continue
                except OSError:
                    data = b""
                if not data:  # dropped: come straight back
                    self._selector.unregister(key.fileobj)
                    key.fileobj.close()
            while len(self._selector.get_map()) < self.count and not self._stop.is_set():
                self._open()

    def stop(self) -> None:
        """Stop reconnecting and close every socket."""
        self._stop.set()
        self._thread.join(timeout=10)
        for key in list(self._selector.get_map().values()):
            key.fileobj.close()
        self._selector.close()


def _welcomed_in_s(address: str, token: str | None = None) -> float:
    """How long a real client takes to be welcomed (it raises if it is not)."""
    start = time.monotonic()
    HardwareBackend(address, token=token).close()
    return time.monotonic() - start


def _moved(client: Raw) -> None:
    """Reset, arm and send one command the robot takes."""
    assert client.ask({"type": "reset", "seed": 0})["type"] == "reset_done"
    assert client.ask({"type": "arm"})["status"]["armed"]
    state = client.ask({"type": "command", "seq": 1, "targets": [0.0] * 8, "duration_s": 0.005})
    assert state["type"] == "state" and state["refused"] is None


def _assert_evicted(client: Raw) -> None:
    reply = client.receive()
    assert reply is not None and reply["type"] == "error" and reply["reason"].startswith("evicted: "), reply
    assert client.receive() is None


# -- the robot given back --------------------------------------------------------------------
def test_an_estop_then_a_dead_client_leaves_the_robot_latched_for_the_next_one() -> None:
    """hello + estop + disconnect: the next client gets the robot at once, still latched (it must
    rearm). The sweep's "disconnect" left the socket open (a file object kept it alive): that held
    the robot for 30 s; now the next client's hello evicts it once it has been idle 2 s."""
    clock = ManualClock()
    with in_process_stub(clock) as (stub, address):
        with raw(address) as first:
            first.hello(token=None)
            assert first.ask({"type": "estop"})["status"]["latched"] == "estop"
        with raw(address) as second:  # a closed socket ends its session, whatever the latch
            second.hello(token=None)
            assert second.ask({"type": "estop"})["status"]["latched"] == "estop"
            clock.now += EVICT_IDLE_S  # and silent, its socket left open
            with raw(address) as third:
                third.hello(token=None)  # before issue 30: busy for the idle timeout, 30 s
                _assert_evicted(second)
                assert third.ask({"type": "disarm"})["status"] == {"armed": False, "latched": "estop"}
                assert third.ask({"type": "rearm"})["status"]["latched"] is None
        assert not stub.armed


def test_keepalives_do_not_hold_the_robot_from_a_waiting_client() -> None:
    """A holder sending ``stats`` every 25 s held the robot for good; now a waiting client
    evicts a holder that has not moved the robot for 2 s, and never one that moves it."""
    clock = ManualClock()
    with in_process_stub(clock) as (_stub, address), raw(address) as idle:
        idle.hello(token=None)
        for _ in range(3):
            clock.now += 25.0
            assert idle.ask({"type": "stats"})["type"] == "stats"
        with raw(address) as waiting:
            waiting.hello(token=None)
            _assert_evicted(idle)
            _moved(waiting)
            clock.now += EVICT_IDLE_S / 2
            with raw(address) as late:
                assert late.ask(HELLO) == {"type": "refused", "reason": "busy: another client holds the robot"}


def test_a_holder_that_never_moves_the_robot_is_dropped_even_when_no_one_waits() -> None:
    clock = ManualClock()
    with in_process_stub(clock) as (_stub, address), raw(address) as idle:
        idle.hello(token=None)
        assert idle.ask({"type": "reset", "seed": 0})["type"] == "reset_done"
        clock.now += StubSettings.max_unarmed_s
        _assert_evicted(idle)  # within a tick of the stub's front door
        assert_serves(address, token=None)


# -- silent sockets ----------------------------------------------------------------------------
@pytest.mark.parametrize("silent", [8, 64])
def test_silent_sockets_that_reconnect_cannot_keep_a_client_out(silent: int) -> None:
    """Eight silent sockets, reconnected when dropped, let a client in 1 time in 99; now every
    try is welcomed, and a silent socket costs the stub no thread."""
    with in_process_stub() as (stub, address):
        threads_before = threading.active_count()
        flood = SilentFlood(stub.address, silent)
        try:
            for _ in range(3):
                assert _welcomed_in_s(address) < 5.0
            deadline = time.monotonic() + 5.0  # the last client's handler ends as it leaves
            while threading.active_count() > threads_before + 1 and time.monotonic() < deadline:
                time.sleep(0.05)
            assert threading.active_count() <= threads_before + 1  # the flood's own thread
        finally:
            flood.stop()
        assert flood.connects >= silent


def test_a_peer_address_gets_at_most_its_limit_and_newcomers_push_out_the_oldest() -> None:
    with in_process_stub(hello_deadline_s=30.0, max_per_address=8) as (_stub, address):
        silent = [Raw(address) for _ in range(8)]
        try:
            with raw(address) as newcomer:
                assert silent[0].receive() is None
                newcomer.hello(token=None)
        finally:
            for client in silent:
                client.close()


# -- authentication -----------------------------------------------------------------------------
def _hello(address: str, token: str) -> dict[str, Any] | None:
    with raw(address) as client:
        return client.ask({"type": "hello", "protocol": 1, "token": token})


def test_wrong_tokens_are_slowed_per_address_logged_and_forgiven_after_a_success(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """1,336 wrong tokens a second, unlogged, found a 4-digit token in 5.4 s; now an address
    past its first few failures has its next token checked only after 0.1 s, doubling."""
    clock = ManualClock()
    wrong = {"type": "refused", "reason": "wrong token"}
    with caplog.at_level(logging.WARNING), in_process_stub(clock, token=TOKEN) as (_stub, address):
        for _ in range(FREE_FAILURES + 1):
            assert _hello(address, "guess") == wrong
        for delay_s in (0.1, 0.2, 0.4):
            refused = _hello(address, TOKEN)  # unchecked, even the right one
            assert refused["type"] == "refused" and refused["reason"].startswith("too many wrong tokens")
            clock.now += delay_s * 0.99
            assert _hello(address, "guess")["reason"].startswith("too many wrong tokens")
            clock.now += delay_s * 0.01
            assert _hello(address, "guess") == wrong
        clock.now += 0.8
        with raw(address) as client:
            client.hello(TOKEN)
        assert [_hello(address, "guess") for _ in range(FREE_FAILURES)] == [wrong] * FREE_FAILURES
    logged = [r.getMessage() for r in caplog.records if "wrong token from 127.0.0.1" in r.getMessage()]
    assert len(logged) == FREE_FAILURES + 4 + FREE_FAILURES


def test_the_token_is_compared_in_constant_time(monkeypatch: pytest.MonkeyPatch) -> None:
    """The comparison takes the same time whatever the lengths (both sides hashed first)."""
    compared: list[tuple[int, int]] = []
    real = hmac.compare_digest

    def spy(a: bytes, b: bytes) -> bool:
        compared.append((len(a), len(b)))
        return real(a, b)

    monkeypatch.setattr(hmac, "compare_digest", spy)
    with in_process_stub(token=TOKEN) as (_stub, address):
        assert _hello(address, "a much longer guess than the token")["reason"] == "wrong token"
        with raw(address) as client:
            client.hello(TOKEN)
    assert len(compared) == 2 and all(a == b for a, b in compared), compared


# -- the stub's limits ----------------------------------------------------------------------------
def test_a_model_with_a_looser_cap_still_caps_the_stub_at_berts() -> None:
    """``driver-stub --model FILE`` with a cap of 100 let a raw client command 99.99 rad/s: the
    stub's limits are now the tighter of the model's and bert's, as the client's are."""
    loose = load_model("nominal").with_parameters({"max_motor_velocity_radps": 100.0}, name="loose")
    with in_process_stub(model=loose) as (stub, address), raw(address) as client:
        assert stub.sim.actuator.max_motor_velocity_radps == 100.0
        client.send(HELLO)
        limits = client.receive()["limits"]
        assert limits["max_motor_velocity_radps"] == 4.0 and max(limits["position_high_rad"]) <= 1.6
        assert client.ask({"type": "reset", "seed": 0})["type"] == "reset_done"
        assert client.ask({"type": "arm"})["status"]["armed"]
        for seq in range(1, 6):
            targets = [50.0 if seq % 2 else -50.0] * 8
            assert (
                client.ask({"type": "command", "seq": seq, "targets": targets, "duration_s": 0.001})["type"] == "state"
            )
        assert client.ask({"type": "stats"})["max_commanded_velocity_radps"] <= CAP_RADPS


def test_a_bug_while_reading_a_hello_drops_only_that_client(monkeypatch: pytest.MonkeyPatch) -> None:
    """Hellos are read by the one loop that accepts every client: a bug there must not end it."""
    with in_process_stub() as (stub, address):

        def broken(hello: dict[str, Any]) -> str | None:
            raise RuntimeError("a bug")

        with monkeypatch.context() as patch:
            patch.setattr(stub, "refusal", broken)
            with raw(address) as client:
                assert client.ask(HELLO) == {"type": "error", "reason": "internal error in the driver stub"}
                assert client.receive() is None
        assert_serves(address, token=None)


@pytest.mark.parametrize("allow_remote", [False, True])
def test_a_stub_host_that_cannot_be_a_host_name_is_bad_input(allow_remote: bool) -> None:
    """A 64-character label in ``driver-stub --host``: one line, exit 2 (with --allow-remote the
    socket library raised UnicodeError while binding)."""
    with pytest.raises(BertctlError, match="not a host name") as error:
        StubSettings(host="a" * 64 + ".example.org", allow_remote=allow_remote, token="t")
    assert error.value.exit_code == 2


# -- the client's side of a flood ----------------------------------------------------------------
def _closing_server(closes: int) -> tuple[socket.socket, threading.Thread]:
    """A server that closes its first ``closes`` connections unanswered, then answers one."""
    server = socket.create_server(("127.0.0.1", 0))

    def serve() -> None:
        with contextlib.suppress(OSError):  # the test closed the server
            for index in range(closes + 1):
                connection, _ = server.accept()
                with connection:
                    if index == closes:
                        connection.recv(4096)
                        connection.sendall(b'{"type": "refused", "reason": "answered"}\n')

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    return server, thread


def test_a_client_pushed_out_before_its_welcome_tries_again() -> None:
    """Under a flood the stub pushes out its oldest unanswered socket, which may be a real
    client whose hello it has not read yet (a 64-socket flood kept one out now and then on a
    loaded machine): a connection closed before any reply is tried again."""
    server, thread = _closing_server(3)
    with server:
        connection, reply = open_session(*server.getsockname()[:2], {"type": "hello"}, timeout_s=5.0, patience_s=30.0)
        connection.close()
        thread.join(5.0)
    assert reply == {"type": "refused", "reason": "answered"}


def test_a_driver_that_closes_every_connection_is_lost_after_the_patience() -> None:
    server, _ = _closing_server(10**9)
    pauses: list[float] = []
    with server, pytest.raises(DriverLostError):
        open_session(*server.getsockname()[:2], {"type": "hello"}, timeout_s=5.0, patience_s=1.0, sleep=pauses.append)
    assert pauses and pauses[:3] == [0.02, 0.04, 0.08] and max(pauses) <= 0.5
