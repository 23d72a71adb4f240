"""Regressions of issue 14: hostile clients against the driver stub, a hostile driver against
bertctl's client (docs/reliability.md). Loopback only; every wait is bounded."""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bertctl.core.noise import NoiseSettings, sample_noise
from bertctl.hardware.client import HardwareBackend, HardwareFault
from bertctl.hardware.protocol import ProtocolError
from bertctl.testing.driver_stub import DriverStub, StubSettings
from tests.conftest import LOADED_WATCHDOG_S, bertctl_command
from tests.conftest import StubProcess as Stub

pytestmark = pytest.mark.sim

TOKEN = "s3cret"
CAP_RADPS = 4.0 + 1e-9
PROTOCOL_WATCHDOG_S = StubSettings.watchdog_s  # the stub's default, the protocol's 100 ms


def strict_json(line: bytes) -> dict[str, Any]:
    """A reply parsed as RFC 8259 JSON: no NaN or Infinity."""

    def no_constant(name: str) -> None:
        raise AssertionError(f"the stub sent {name}, which is not JSON")

    message = json.loads(line, parse_constant=no_constant)
    assert isinstance(message, dict) and isinstance(message.get("type"), str), line[:200]
    return message


class Raw:
    """A hand-rolled client: sends whatever it is told, reads the replies as strict JSON."""

    def __init__(self, address: str, timeout_s: float = 5.0) -> None:
        host, port = address.rsplit(":", 1)
        self.sock = socket.create_connection((host, int(port)), timeout=timeout_s)
        self.reader = self.sock.makefile("rb")

    def send_line(self, data: bytes) -> None:
        self.sock.sendall(data + b"\n")

    def send(self, message: dict[str, Any]) -> None:
        self.send_line(json.dumps(message).encode())

    def receive(self) -> dict[str, Any] | None:
        """The next reply; None once the stub has closed the connection."""
        try:
            line = self.reader.readline()
        except ConnectionResetError:
            return None
        return strict_json(line) if line else None

    def ask(self, message: dict[str, Any]) -> dict[str, Any] | None:
        self.send(message)
        return self.receive()

    def hello(self, token: str | None = TOKEN) -> None:
        assert self.ask({"type": "hello", "protocol": 1, "token": token})["type"] == "welcome"

    def close(self) -> None:
        self.reader.close()
        self.sock.close()


@contextmanager
def raw(address: str, timeout_s: float = 5.0) -> Iterator[Raw]:
    client = Raw(address, timeout_s)
    try:
        yield client
    finally:
        client.close()


class ManualClock:
    """A clock that moves only when the test moves it (``now``, in seconds)."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


@contextmanager
def in_process_stub(
    clock: Callable[[], float] = time.monotonic, watchdog_s: float = LOADED_WATCHDOG_S, **settings: Any
) -> Iterator[tuple[DriverStub, str]]:
    """A DriverStub serving from a thread of this process (fresh: never reset), its watchdog
    reading ``clock``."""
    stub = DriverStub(StubSettings(port=0, watchdog_s=watchdog_s, **settings), clock=clock)
    thread = threading.Thread(target=stub.serve_forever, daemon=True)
    thread.start()
    try:
        yield stub, f"{stub.address[0]}:{stub.address[1]}"
        assert thread.is_alive() and stub.watchdog is not None and stub.watchdog.is_alive()
    finally:
        stub.close()
        thread.join(timeout=5)


def _noise(seed: int = 0):
    return sample_noise(NoiseSettings(), np.random.default_rng(seed))


def assert_serves(address: str, token: str | None = TOKEN) -> None:
    """A correct client still gets a trial's worth of service, within the velocity cap."""
    backend = HardwareBackend(address, token=token)
    try:
        backend.reset(_noise(), np.zeros(8))
        for _ in range(5):
            backend.command(np.full(8, 50.0))
            backend.advance(0.005)
        assert backend.stats()["max_commanded_velocity_radps"] <= CAP_RADPS
    finally:
        backend.close()


@pytest.fixture(scope="module")
def guarded() -> Iterator[Stub]:
    """One ``bertctl driver-stub --token`` process for the module; it must never die or log a traceback."""
    stub = Stub("--token", TOKEN)
    yield stub
    alive = stub.process.poll() is None
    stub.stop()
    log = stub.process.stderr.read()
    assert alive and "Traceback" not in log, log


def _armed(client: Raw, token: str | None = TOKEN) -> None:
    client.hello(token)
    assert client.ask({"type": "reset", "seed": 0})["type"] == "reset_done"
    assert client.ask({"type": "arm"})["status"]["armed"]


# -- item 1: the watchdog cannot be switched off -------------------------------------------
def test_arming_before_any_reset_leaves_the_watchdog_alive_and_latching() -> None:
    with in_process_stub(watchdog_s=PROTOCOL_WATCHDOG_S) as (stub, address), raw(address) as client:
        client.hello(token=None)
        assert client.ask({"type": "arm"})["status"] == {"armed": False, "latched": None}  # not reset: disarmed
        time.sleep(0.4)
        assert stub.watchdog.is_alive()
        assert client.ask({"type": "reset", "seed": 0})["type"] == "reset_done"
        assert client.ask({"type": "arm"})["status"]["armed"]
        time.sleep(1.0)  # armed and silent
        assert client.ask({"type": "disarm"})["status"]["latched"] == "watchdog"


def _command(seq: int) -> dict[str, Any]:
    return {"type": "command", "seq": seq, "targets": [0.0] * 8, "duration_s": 0.005}


def test_the_default_watchdog_trips_after_100_ms_of_silence_and_not_before() -> None:
    """On the stub's clock, moved by the test: 99 ms between commands are taken, 101 ms latch
    the watchdog; it refuses commands and arming until rearmed, then the robot runs again."""
    clock = ManualClock()
    with in_process_stub(clock, PROTOCOL_WATCHDOG_S) as (_stub, address), raw(address) as client:
        _armed(client, token=None)
        for seq in range(3):
            clock.now += 0.099
            reply = client.ask(_command(seq))
            assert reply["refused"] is None and reply["status"] == {"armed": True, "latched": None}
        clock.now += 0.101
        reply = client.ask(_command(3))
        assert reply["refused"] == "latched: watchdog" and reply["status"] == {"armed": False, "latched": "watchdog"}
        assert client.ask({"type": "arm"})["status"] == {"armed": False, "latched": "watchdog"}
        assert client.ask({"type": "rearm"})["status"]["latched"] is None
        assert client.ask({"type": "reset", "seed": 1})["type"] == "reset_done"
        assert client.ask({"type": "arm"})["status"] == {"armed": True, "latched": None}
        assert client.ask(_command(4))["refused"] is None


def test_slow_physics_off_real_time_is_not_a_silent_client(monkeypatch: pytest.MonkeyPatch) -> None:
    """Off --realtime the client's window opens at its reply: a stub whose own physics takes longer
    than the watchdog (a loaded machine) does not trip it on a client that answers at once, and a
    client that is silent for longer still does (on the stub's clock, moved by the test)."""
    clock = ManualClock()
    with in_process_stub(clock, PROTOCOL_WATCHDOG_S) as (stub, address):
        slow = stub.sim.advance

        def advance(duration_s: float) -> object:
            clock.now += 2 * stub.settings.watchdog_s
            return slow(duration_s)

        monkeypatch.setattr(stub.sim, "advance", advance)
        backend = HardwareBackend(address)
        try:
            backend.reset(_noise(), np.zeros(8))
            for _ in range(3):
                backend.command(np.zeros(8))
                backend.advance(0.005)
            assert stub.latched is None
            clock.now += 2.5 * stub.settings.watchdog_s
            with pytest.raises(HardwareFault) as fault:
                backend.advance(0.005)
            assert fault.value.kind == "watchdog"
        finally:
            backend.close()


def test_end_trial_disarms_so_writing_the_study_trips_no_watchdog() -> None:
    """Between trials the client is silent for as long as the study takes to write: ``end_trial``
    disarms, so the watchdog (which watches an armed robot) has nothing to latch."""
    clock = ManualClock()
    with in_process_stub(clock, PROTOCOL_WATCHDOG_S) as (stub, address):
        backend = HardwareBackend(address)
        try:
            backend.reset(_noise(), np.zeros(8))
            assert stub.armed
            backend.end_trial()
            assert not stub.armed
            clock.now += 60.0  # a minute of writing
            time.sleep(4 * PROTOCOL_WATCHDOG_S)  # the watchdog looks, several times
            assert stub.latched is None
            backend.reset(_noise(1), np.zeros(8))
            backend.command(np.zeros(8))
            backend.advance(0.005)
        finally:
            backend.close()


# -- item 2: no client can crash the stub --------------------------------------------------
DEEP = b"[" * 100_000 + b"]" * 100_000


@pytest.mark.parametrize(
    "payload", [DEEP, b'{"type":' * 50_000, b"[" * 20 + b"]" * 20], ids=["list", "object", "short"]
)
def test_deeply_nested_json_before_hello_drops_only_that_client(guarded: Stub, payload: bytes) -> None:
    with raw(guarded.address) as client:
        with contextlib.suppress(BrokenPipeError, ConnectionResetError):  # dropped while we still send
            client.send_line(payload)
        assert client.receive() is None
    assert_serves(guarded.address)


BAD_COMMANDS = {
    "targets as a string": {"targets": "0,0,0,0,0,0,0,0"},
    "targets as a dict": {"targets": {"0": 0.0}},
    "ragged targets": {"targets": [[0.0, 0.0], [0.0]] + [0.0] * 6},
    "targets of 7": {"targets": [0.0] * 7},
    "a 10**400 target": {"targets": [10**400] + [0.0] * 7},
    "duration as a string": {"duration_s": "0.005"},
    "null duration": {"duration_s": None},
    "a 10**400 duration": {"duration_s": 10**400},
    "a 1e308 duration": {"duration_s": 1e308},
    "a boolean seq": {"seq": True},
}


@pytest.mark.parametrize("fields", BAD_COMMANDS.values(), ids=BAD_COMMANDS.keys())
def test_a_malformed_command_is_answered_with_error_and_dropped(guarded: Stub, fields: dict[str, Any]) -> None:
    with raw(guarded.address) as client:
        _armed(client)
        reply = client.ask({"type": "command", "seq": 1, "targets": [0.0] * 8, "duration_s": 0.005, **fields})
        assert reply["type"] == "error" and "command frame, field" in reply["reason"]
        assert client.receive() is None
    assert_serves(guarded.address)


@pytest.mark.parametrize("seed", [-1, None, "0", 2**64, 1.5, True])
def test_a_malformed_reset_seed_is_answered_with_error_and_dropped(guarded: Stub, seed: Any) -> None:
    with raw(guarded.address) as client:
        client.hello()
        reply = client.ask({"type": "reset", "seed": seed})
        assert reply["type"] == "error" and "field seed" in reply["reason"]
        assert client.receive() is None
    assert_serves(guarded.address)


@pytest.mark.parametrize("token", [{"a": 1}, ["s3cret"], 7, "\ud800"])
def test_a_malformed_token_is_refused(guarded: Stub, token: Any) -> None:
    with raw(guarded.address) as client:
        reply = client.ask({"type": "hello", "protocol": 1, "token": token})
        assert reply["type"] == "refused"
        assert client.receive() is None


def test_a_command_or_an_estop_before_the_first_reset() -> None:
    with in_process_stub() as (_stub, address):
        with raw(address) as client:
            client.hello(token=None)
            reply = client.ask({"type": "command", "seq": 1, "targets": [0.0] * 8, "duration_s": 0.005})
            assert reply["type"] == "error" and "reset" in reply["reason"]
            assert client.receive() is None
        with raw(address) as client:
            client.hello(token=None)
            assert client.ask({"type": "estop"})["status"] == {"armed": False, "latched": "estop"}  # from any state
            assert client.ask({"type": "rearm"})["status"]["latched"] is None
        assert_serves(address, token=None)


# -- item 3: a command's hold is bounded, and the clamp uses the time simulated --------------
@pytest.mark.parametrize("duration_s", [1e6, 0.1001, 0.0, -1.0])
def test_a_hold_out_of_bounds_is_refused_at_once(guarded: Stub, duration_s: float) -> None:
    with raw(guarded.address) as client:
        _armed(client)
        start = time.monotonic()
        reply = client.ask({"type": "command", "seq": 1, "targets": [0.0] * 8, "duration_s": duration_s})
        assert reply["type"] == "error" and "duration_s" in reply["reason"]
        assert time.monotonic() - start < 1.0
    with raw(guarded.address) as client:
        client.hello()
        stats = client.ask({"type": "stats"})  # strict JSON: no Infinity
        assert 0.0 <= stats["max_commanded_velocity_radps"] <= CAP_RADPS


@pytest.mark.parametrize("duration_s", [0.00149, 1e-9, 0.0999])
def test_the_drivers_clamp_uses_the_time_it_simulates(duration_s: float) -> None:
    simulated_s = max(1, round(duration_s * 1000)) / 1000  # whole 1 ms physics steps, at least one
    with in_process_stub() as (stub, address), raw(address) as client:
        client.hello(token=None)
        assert client.ask({"type": "reset", "seed": 0})["type"] == "reset_done"
        assert client.ask({"type": "arm"})["status"]["armed"]
        for seq in range(20):
            before = stub.targets.copy()
            command = {"type": "command", "seq": seq, "targets": [50.0 * (-1) ** seq] * 8, "duration_s": duration_s}
            reply = client.ask(command)
            assert reply["type"] == "state" and reply["refused"] is None
            assert np.max(np.abs(stub.targets - before)) <= min(4.0 * simulated_s, 0.2) + 1e-12
        assert client.ask({"type": "stats"})["max_commanded_velocity_radps"] <= CAP_RADPS


# -- item 8: no client can hold the stub ---------------------------------------------------
def _trickle(sock: socket.socket, stop: threading.Event, every_s: float) -> float:
    """Send one byte of a hello every ``every_s`` until the stub drops us; how long that took."""
    start = time.monotonic()
    with sock:
        sock.sendall(b"{")
        while not stop.wait(every_s):
            try:
                sock.sendall(b" ")
            except OSError:
                break
    return time.monotonic() - start


def test_a_slow_client_before_hello_cannot_hold_the_stub(tmp_path: Path) -> None:
    stub = Stub("--token", TOKEN)
    stop = threading.Event()
    host, port = stub.address.rsplit(":", 1)
    slow = socket.create_connection((host, int(port)))
    held: list[float] = []
    trickler = threading.Thread(target=lambda: held.append(_trickle(slow, stop, 0.2)), daemon=True)
    trickler.start()
    try:
        proc = subprocess.run(
            bertctl_command(
                "optimize",
                "trot",
                "--trials",
                "1",
                "--backend",
                "hardware",
                "--robot",
                stub.address,
                "--storage",
                str(tmp_path / "hw.db"),
            ),
            capture_output=True,
            text=True,
            timeout=240,
            env={**os.environ, "BERTCTL_ROBOT_TOKEN": TOKEN},
        )
        assert proc.returncode == 0, proc.stderr
        trickler.join(timeout=10)
        assert held and held[0] < 5.0  # dropped at the 2 s hello deadline
    finally:
        stop.set()
        stub.stop()


def test_an_idle_or_slow_client_after_hello_is_dropped_at_its_deadline() -> None:
    with in_process_stub(idle_timeout_s=0.5) as (_stub, address), raw(address) as client:
        client.hello(token=None)
        start = time.monotonic()
        client.sock.sendall(b'{"type":')  # and nothing more
        assert client.receive() is None
        assert time.monotonic() - start < 2.0
        assert_serves(address, token=None)


def test_a_second_client_is_refused_while_the_robot_is_held() -> None:
    # the stub's clock stands still: the first client is never idle long enough to be evicted
    with in_process_stub(ManualClock()) as (_stub, address), raw(address) as first, raw(address) as second:
        first.hello(token=None)
        reply = second.ask({"type": "hello", "protocol": 1, "token": None})
        assert reply == {"type": "refused", "reason": "busy: another client holds the robot"}


def test_silent_clients_past_the_limit_push_out_the_oldest_and_a_client_is_served() -> None:
    """Silent sockets past the per-address limit evict the oldest silent one (the old stub turned
    the newcomer away instead, so eight silent sockets kept every client out: issue 30)."""
    with in_process_stub(hello_deadline_s=30.0, max_per_address=4) as (_stub, address):
        waiting = [Raw(address) for _ in range(4)]
        try:
            with raw(address) as extra:
                assert waiting[0].receive() is None  # the oldest is closed, without an answer
                extra.hello(token=None)
            assert_serves(address, token=None)  # while three silent sockets are still open
        finally:
            for client in waiting:
                client.close()


def test_a_bug_in_a_handler_drops_only_its_client(monkeypatch: pytest.MonkeyPatch) -> None:
    with in_process_stub() as (stub, address):

        def broken(message: dict[str, Any]) -> dict[str, Any]:
            raise RuntimeError("a bug")

        with monkeypatch.context() as patch:
            patch.setattr(stub, "_reset", broken)
            with raw(address) as client:
                client.hello(token=None)
                assert client.ask({"type": "reset", "seed": 0}) == {
                    "type": "error",
                    "reason": "internal error in the driver stub",
                }
                assert client.receive() is None
        assert_serves(address, token=None)


# -- the client against a misbehaving driver -----------------------------------------------
LIMITS = {
    "max_motor_velocity_radps": 4.0,
    "position_low_rad": [-1.0, -2.8] * 4,
    "position_high_rad": [1.6] * 8,
    "max_step_change_rad": 0.2,
}
WELCOME = {
    "type": "welcome",
    "protocol": 1,
    "robot_id": "fake",
    "simulated": True,
    "joints": [f"{leg}_{joint}" for leg in ("FR", "FL", "HR", "HL") for joint in ("hip", "knee")],
    "limits": LIMITS,
    "total_mass_kg": 2.0,
}
SAMPLE = {"t": 0.0, "position": [0.0, 0.0, 0.2], "rpy": [0.0, 0.0, 0.0], "stale": False}
STATE = {
    **{name: [0.0] * 8 for name in ("q", "qd", "theta", "theta_dot", "tau")},
    "t": 0.0,
    "imu_acc": [0.0, 0.0, 9.81],
    "imu_gyro": [0.0] * 3,
    "tracking": SAMPLE,
}


def _good_reply(message: dict[str, Any]) -> dict[str, Any]:
    status = {"armed": message["type"] == "arm", "latched": None}
    if message["type"] == "hello":
        return WELCOME
    if message["type"] == "reset":
        return {"type": "reset_done", "status": status, "state": STATE}
    if message["type"] == "command":
        status["armed"] = True
        sample = {**SAMPLE, "t": message["seq"] * message["duration_s"]}  # robot time runs forward
        return {
            "type": "state",
            "seq": message["seq"],
            "status": status,
            "refused": None,
            "state": {**STATE, "t": sample["t"], "tracking": sample},
            "tracking": [sample],
            "peak_joint_radps": [0.0] * 8,
            "peak_motor_radps": [0.0] * 8,
        }
    return {"type": "ack", "of": message["type"], "status": status}


@contextmanager
def fake_driver(answer: Callable[[dict[str, Any]], dict[str, Any] | bytes]) -> Iterator[str]:
    """A driver on loopback that answers each frame with ``answer(frame)`` (a dict, or raw bytes)."""
    server = socket.create_server(("127.0.0.1", 0))

    def serve() -> None:
        while True:
            try:
                client, _ = server.accept()
            except OSError:
                return
            with client, client.makefile("rb") as reader:
                for line in reader:
                    reply = answer(json.loads(line))
                    data = reply if isinstance(reply, bytes) else json.dumps(reply).encode()
                    try:
                        _send(client, data + b"\n", trickle_s=TRICKLE_S if reply is TRICKLED else 0.0)
                    except OSError:
                        break

    threading.Thread(target=serve, daemon=True).start()
    try:
        yield f"127.0.0.1:{server.getsockname()[1]}"
    finally:
        server.close()


TRICKLE_S = 0.05
TRICKLED = b'{"type": "state", ' + b" " * 60 + b"}"  # 1 byte every 50 ms: whole after ~4 s


def _send(client: socket.socket, data: bytes, trickle_s: float) -> None:
    if not trickle_s:
        client.sendall(data)
        return
    for byte in data:
        client.sendall(bytes([byte]))
        time.sleep(trickle_s)


def _with_state(**changes: Any) -> Callable[[dict[str, Any]], dict[str, Any] | bytes]:
    def answer(message: dict[str, Any]) -> dict[str, Any] | bytes:
        reply = _good_reply(message)
        if message["type"] != "command":
            return reply
        if "raw" in changes:
            return changes["raw"]
        return {key: value for key, value in {**reply, **changes}.items() if value is not _DROP}

    return answer


_DROP = object()
BAD_STATES = {
    "no state": {"state": _DROP},
    "q as a string": {"state": {**STATE, "q": "0"}},
    "tracking not a list": {"tracking": {"t": 0.0}},
    "a ragged peak": {"peak_motor_radps": [0.0] * 7},
    "status missing": {"status": _DROP},
    "latched not a string": {"status": {"armed": True, "latched": 3}},
    "seq as a string": {"seq": "1"},
    "a wrong seq": {"seq": 99},
    "an error frame": {"raw": b'{"type":"error","reason":"no"}'},
    "not JSON": {"raw": b"garbage"},
    "NaN": {"raw": b'{"type":"state","seq":1,"t":NaN}'},
    "too deep": {"raw": b"[" * 5000 + b"]" * 5000},
}


@pytest.mark.parametrize("changes", BAD_STATES.values(), ids=BAD_STATES.keys())
def test_a_malformed_state_frame_is_a_hardware_fault(changes: dict[str, Any]) -> None:
    with fake_driver(_with_state(**changes)) as address:
        backend = HardwareBackend(address)
        try:
            backend.reset(_noise(), np.zeros(8))
            with pytest.raises(HardwareFault) as fault:
                backend.advance(0.005)
            assert fault.value.kind == "driver_protocol"
            backend.reset(_noise(1), np.zeros(8))  # a new session, as after a timeout
        finally:
            backend.close()


def test_a_driver_trickling_its_state_frame_times_out() -> None:
    with fake_driver(_with_state(raw=TRICKLED)) as address:
        backend = HardwareBackend(address)  # 1 s for each whole frame
        try:
            backend.reset(_noise(), np.zeros(8))
            start = time.monotonic()
            with pytest.raises(HardwareFault) as fault:
                backend.advance(0.005)
            assert fault.value.kind == "driver_timeout" and time.monotonic() - start < 2.0
        finally:
            backend.close()


def test_a_good_fake_driver_serves() -> None:
    with fake_driver(_good_reply) as address:
        backend = HardwareBackend(address)
        try:
            backend.reset(_noise(), np.zeros(8))
            assert backend.advance(0.005)[0].position_m.tolist() == [0.0, 0.0, 0.2]
        finally:
            backend.close()


@pytest.mark.parametrize(
    "welcome",
    [{**WELCOME, "limits": {}}, {**WELCOME, "total_mass_kg": "2"}, {**WELCOME, "protocol": True}, {"type": "welcome"}],
)
def test_a_malformed_welcome_is_a_protocol_error(welcome: dict[str, Any]) -> None:
    answer = lambda m: welcome if m["type"] == "hello" else _good_reply(m)  # noqa: E731
    with fake_driver(answer) as address, pytest.raises(ProtocolError):
        HardwareBackend(address)
