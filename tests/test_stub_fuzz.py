"""Property-based fuzzing of protocol v1 against the driver stub (Hypothesis; docs/reliability.md).

Each case opens a session on loopback and sends random lines: well-formed frames with a random
value in any field (any JSON type, huge integers, NaN), frames of unknown or non-string types,
raw bytes, deep nesting; before the hello, after it, before the first reset and after arming.
Every reply must be strict JSON, and after each case the stub must still serve a correct
client, its watchdog must still latch, and no motor may have been commanded faster than 4 rad/s.

The budget is small by default (``FUZZ_SETTINGS``); ``bench/bench_stub_fuzz.py`` runs the same
cases with a longer one and counts those that broke.
"""

from __future__ import annotations

import json
import logging
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bertctl.testing.driver_stub import DriverStub, StubSettings

pytestmark = pytest.mark.sim

WATCHDOG_S = 0.02  # short, so that each case can check the watchdog still latches
CAP_RADPS = 4.0 + 1e-9
REPLY_TYPES = {"welcome", "refused", "ack", "reset_done", "state", "stats", "error"}
FUZZ_SETTINGS = settings(
    max_examples=25,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.large_base_example],
)
settings.register_profile("stub-fuzz", FUZZ_SETTINGS)
settings.register_profile("stub-fuzz-long", FUZZ_SETTINGS, max_examples=600)

# -- what a hostile client sends -----------------------------------------------------------
_ODD_NUMBERS = st.sampled_from([10**400, -(10**400), 2**63, 2**64, -1, 0, 1e308, -1e308, 5e-324, 1e-9])
SCALARS = (
    st.none()
    | st.booleans()
    | st.integers()
    | _ODD_NUMBERS
    | st.floats()  # NaN and infinities included: written as NaN / Infinity
    | st.text(max_size=12)
)
VALUES = st.recursive(
    SCALARS,
    lambda inner: st.lists(inner, max_size=9) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=12,
)
FIELDS: dict[str, dict[str, st.SearchStrategy[Any]]] = {
    "hello": {"protocol": st.just(1), "token": st.none(), "client": st.text(max_size=8)},
    "command": {
        "seq": st.integers(0, 10**6),
        "targets": st.lists(st.floats(-60.0, 60.0), min_size=8, max_size=8),
        "duration_s": st.floats(1e-9, 0.1) | st.floats(0.0005, 0.0025) | st.sampled_from([0.00149, 0.0049, 0.005]),
    },
    "reset": {"seed": st.integers(0, 2**31), "deterministic": st.booleans()},
    **{kind: {} for kind in ("arm", "disarm", "estop", "rearm", "stats")},
}
RAW_LINES = st.sampled_from(
    [
        b"[" * 100_000,
        b'{"type":' * 3000,
        b"[" * 9 + b"]" * 9,
        b"",
        b"\xff\xfe\x00",
        b"null",
        b'"hello"',
        b"{}",
        b"1e309",
    ]
) | st.binary(max_size=40).map(lambda data: data.replace(b"\n", b" "))


@st.composite
def frames(draw: st.DrawFn) -> bytes:
    """One line: mostly a frame of a known type whose fields are each valid, random or missing;
    now and then a frame of a random type, or raw bytes."""
    dice = draw(st.integers(0, 19))
    if dice == 0:
        return draw(RAW_LINES)
    kind = draw(VALUES) if dice == 1 else draw(st.sampled_from(["command"] * 4 + sorted(FIELDS)))
    message: dict[str, Any] = {"type": kind}
    known = FIELDS.get(kind, {}) if isinstance(kind, str) else {}
    for name, valid in known.items():
        choice = draw(st.integers(0, 9))  # 0: missing, 1: random, else valid
        if choice:
            message[name] = draw(VALUES if choice == 1 else valid)
    if draw(st.integers(0, 4)) == 0:
        message.update(draw(st.dictionaries(st.text(max_size=6), VALUES, max_size=2)))
    return json.dumps(message).encode()


STAGES = ("connected", "hello", "unreset", "reset", "armed")
"""How far a case gets with correct frames before its random ones."""


@dataclass(frozen=True)
class Case:
    stage: str
    lines: tuple[bytes, ...]


cases = st.builds(Case, st.sampled_from(STAGES), st.lists(frames(), min_size=1, max_size=8).map(tuple))

_PREFIX = {
    "connected": [],
    "hello": [{"type": "hello", "protocol": 1, "token": None}],
    "reset": [{"type": "hello", "protocol": 1, "token": None}, {"type": "reset", "seed": 0}],
}
_PREFIX["unreset"] = _PREFIX["hello"]
_PREFIX["armed"] = [*_PREFIX["reset"], {"type": "arm"}]


# -- running a case, and checking the stub after it ----------------------------------------
def strict_reply(line: bytes) -> dict[str, Any]:
    def no_constant(name: str) -> None:
        raise AssertionError(f"the stub sent {name}, which is not JSON")

    reply = json.loads(line, parse_constant=no_constant)
    assert isinstance(reply, dict) and reply.get("type") in REPLY_TYPES, line[:200]
    return reply


def run_case(stub: DriverStub, case: Case) -> list[dict[str, Any]]:
    """Send the case's lines in one session; the replies, each checked to be strict JSON."""
    if case.stage == "unreset":
        with stub._lock:  # as if the robot had never been reset
            stub.ready = stub.armed = False
    lines = [json.dumps(m).encode() for m in _PREFIX[case.stage]] + list(case.lines)
    with socket.create_connection(stub.address, timeout=5.0) as sock:
        try:
            sock.sendall(b"".join(line + b"\n" for line in lines))
            sock.shutdown(socket.SHUT_WR)
        except OSError:
            pass  # dropped while sending: fine, the stub is judged below
        received = _read_all(sock, deadline=time.monotonic() + 5.0)
    return [strict_reply(line) for line in received.split(b"\n") if line]


def _read_all(sock: socket.socket, deadline: float) -> bytes:
    chunks = []
    while time.monotonic() < deadline:
        try:
            chunk = sock.recv(65536)
        except (ConnectionResetError, TimeoutError):
            break
        if not chunk:
            break
        chunks.append(chunk)
    data = b"".join(chunks)
    return data[: data.rfind(b"\n") + 1]  # a reset connection may cut the last reply


def _wait_for_latch(stub: DriverStub, deadline: float) -> None:
    """Stay silent for three watchdog periods, and longer (up to ``deadline``) on a loaded machine."""
    time.sleep(3 * WATCHDOG_S)
    while stub.latched is None and time.monotonic() < deadline:
        time.sleep(WATCHDOG_S)


class ErrorLog(logging.Handler):
    """The stub's log records of ERROR and above: a handler or the watchdog that failed (the stub
    survives those, but each is a bug)."""

    def __init__(self) -> None:
        super().__init__(logging.ERROR)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


class MotorSpy:
    """What reaches the simulated motors, measured apart from the stub's own count: the fastest
    change of a motor target per second of time simulated. A hold (targets = the motors'
    positions, as a latch sends) demands no motion and starts afresh."""

    def __init__(self, sim: Any) -> None:
        self.sim, self.max_radps = sim, 0.0
        self._previous: np.ndarray | None = None
        self._pending: np.ndarray | None = None
        self._reset, self._command, self._advance = sim.reset, sim.command, sim.advance
        sim.reset, sim.command, sim.advance = self.reset, self.command, self.advance

    def reset(self, noise: Any, standing_targets_rad: np.ndarray) -> Any:
        self._previous, self._pending = np.array(standing_targets_rad, dtype=float), None
        return self._reset(noise, standing_targets_rad)

    def command(self, targets: np.ndarray) -> None:
        targets = np.array(targets, dtype=float)
        if np.array_equal(targets, self.sim._theta):
            self._previous, self._pending = targets, None
        else:
            self._pending = targets
        self._command(targets)

    def advance(self, duration_s: float) -> Any:
        steps = max(1, round(duration_s * self.sim.settings.physics_hz))
        if self._pending is not None and self._previous is not None:
            change = float(np.max(np.abs(self._pending - self._previous)))
            self.max_radps = max(self.max_radps, change / (steps * self.sim.dt_s))
            self._previous, self._pending = self._pending, None
        return self._advance(duration_s)


@dataclass
class Fuzzed:
    """An in-process stub under fuzzing: its serving thread, its error log, its motors' spy."""

    stub: DriverStub
    server: threading.Thread
    errors: ErrorLog
    spy: MotorSpy


def check_stub(fuzzed: Fuzzed) -> None:
    """The stub still serves a correct client, within the cap, and its watchdog latches; nothing
    in it failed."""
    stub, errors = fuzzed.stub, fuzzed.errors
    assert fuzzed.server.is_alive() and stub.watchdog is not None and stub.watchdog.is_alive()
    assert not errors.records, [errors.format(r) for r in errors.records]
    with socket.create_connection(stub.address, timeout=5.0) as sock, sock.makefile("rb") as reader:

        def ask(message: dict[str, Any]) -> dict[str, Any]:
            sock.sendall(json.dumps(message).encode() + b"\n")
            return strict_reply(reader.readline())

        assert ask({"type": "hello", "protocol": 1, "token": None})["type"] == "welcome"
        assert ask({"type": "rearm"})["status"]["latched"] is None
        assert ask({"type": "reset", "seed": 0})["type"] == "reset_done"
        assert ask({"type": "arm"})["status"] == {"armed": True, "latched": None}
        state = ask({"type": "command", "seq": 1, "targets": [50.0] * 8, "duration_s": 0.005})
        assert state["type"] == "state" and state["seq"] == 1
        assert ask({"type": "stats"})["max_commanded_velocity_radps"] <= CAP_RADPS
        _wait_for_latch(stub, deadline=time.monotonic() + 2.0)  # armed and silent
        assert ask({"type": "disarm"})["status"]["latched"] == "watchdog"
        assert ask({"type": "rearm"})["status"]["latched"] is None
    assert stub.max_commanded_velocity_radps <= CAP_RADPS and fuzzed.spy.max_radps <= CAP_RADPS


@contextmanager
def fuzzed_stub() -> Iterator[Fuzzed]:
    """An in-process stub with a 20 ms watchdog and short deadlines, watched."""
    errors = ErrorLog()
    logger = logging.getLogger("bertctl.testing.driver_stub")
    logger.addHandler(errors)
    stub = DriverStub(StubSettings(port=0, watchdog_s=WATCHDOG_S, hello_deadline_s=1.0, idle_timeout_s=1.0))
    spy = MotorSpy(stub.sim)
    server = threading.Thread(target=stub.serve_forever, daemon=True)
    server.start()
    try:
        yield Fuzzed(stub, server, errors, spy)
    finally:
        stub.close()
        server.join(timeout=5)
        logger.removeHandler(errors)


@pytest.fixture(scope="module")
def fuzzed() -> Iterator[Fuzzed]:
    """One stub for every case of the module."""
    with fuzzed_stub() as running:
        yield running


@FUZZ_SETTINGS
@given(case=cases)
def test_no_session_breaks_the_stub(fuzzed: Fuzzed, case: Case) -> None:
    run_case(fuzzed.stub, case)
    check_stub(fuzzed)
