"""The hardware path end to end against ``bertctl driver-stub``: trials, faults, safety, security."""

from __future__ import annotations

import json
import socket
import subprocess
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import optuna
import pytest
from optuna.trial import TrialState

from bertctl.core.noise import NoiseSettings, sample_noise
from bertctl.errors import ConfigError
from bertctl.hardware.client import HardwareBackend, HardwareFault
from bertctl.hardware.protocol import Connection, DriverLostError, ProtocolError
from bertctl.hardware.safety import BERT_LIMITS, SafetyLimits, UnsafeCommandError, clamp_targets, tightest
from bertctl.testing.driver_stub import StubSettings
from tests.conftest import StubProcess, bertctl_command

pytestmark = pytest.mark.sim


@pytest.fixture
def stub() -> Iterator[StubProcess]:
    running = StubProcess()
    yield running
    running.stop()


def _noise(seed: int = 0):
    return sample_noise(NoiseSettings(), np.random.default_rng(seed))


def _standing(backend: HardwareBackend) -> np.ndarray:
    from bertctl.core.controller import CpgController
    from bertctl.core.cpg import CpgParams

    return CpgController("pronk", CpgParams(0, 0, 0, 10, 10), backend.geometry).standing_targets_rad()


def _study(db: Path) -> optuna.Study:
    return optuna.load_study(study_name="trot", storage=f"sqlite:///{db}")


def _optimize(stub: StubProcess, db: Path, trials: int, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        bertctl_command(
            "optimize",
            "trot",
            "--trials",
            str(trials),
            "--backend",
            "hardware",
            "--robot",
            stub.address,
            "--storage",
            str(db),
            "--json",
        ),
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_optimize_and_evaluate_over_the_driver_stub(stub: StubProcess, tmp_path: Path) -> None:
    db = tmp_path / "hw.db"
    proc = _optimize(stub, db, 10)
    assert proc.returncode == 0, proc.stderr
    trials = _study(db).get_trials()
    assert Counter(t.state for t in trials)[TrialState.COMPLETE] == 10
    sim_keys = {
        "speed_mps",
        "mean_ratio",
        "ratio_per_joint",
        "reward",
        "reward_terms",
        "max_height_gain_m",
        "termination",
        "fell",
        "sim_seed",
        "wall_s",
        "max_motor_velocity_radps",
    }
    assert all(sim_keys <= t.user_attrs.keys() and t.user_attrs["backend"] == "hardware" for t in trials)
    assert trials[0].user_attrs["baseline"] is True
    evaluation = subprocess.run(
        bertctl_command(
            "evaluate",
            "--top",
            "3",
            "--episodes",
            "1",
            "--backend",
            "hardware",
            "--robot",
            stub.address,
            "--storage",
            str(db),
            "--json",
        ),
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert evaluation.returncode == 0, evaluation.stderr
    data = json.loads(evaluation.stdout)
    assert len(data["candidates"]) == 3 and data["hand_tuned"]["objective"]["n"] == 1


def test_the_watchdog_trips_and_latches() -> None:
    """The protocol's 100 ms window, end to end: a robot armed and left silent holds and latches
    until rearmed (the exact boundary, on a clock the test moves: ``test_stub_attacks``)."""
    default = StubProcess(watchdog_s=None)
    try:
        backend = HardwareBackend(default.address)
        try:
            assert backend.welcome["watchdog_s"] == 0.1
            standing = _standing(backend)
            backend.reset(_noise(), standing)  # armed
            time.sleep(0.25)  # no command for 250 ms or more: the driver holds and latches
            with pytest.raises(HardwareFault) as fault:
                backend.advance(0.005)
            assert fault.value.kind == "watchdog"
            assert backend.control("arm")["status"] == {"armed": False, "latched": "watchdog"}  # until rearmed
            backend.control("rearm")
            backend.reset(_noise(1), standing)  # arms again (``reset`` raises where the robot does not arm)
        finally:
            backend.close()
    finally:
        default.stop()


def test_an_estop_latches_until_rearmed(stub: StubProcess) -> None:
    backend = HardwareBackend(stub.address)
    try:
        standing = _standing(backend)
        backend.reset(_noise(), standing)
        backend.control("estop")
        with pytest.raises(HardwareFault, match="estop"):
            backend.advance(0.005)
        assert backend.control("arm")["status"]["latched"] == "estop"
    finally:
        backend.close()


def test_the_client_never_goes_beyond_berts_own_limits() -> None:
    """A driver's welcome cannot loosen the client's clamp; the joint limits apply before the
    rate limit, so a start outside the range comes back at the capped rate."""
    loose = SafetyLimits(1e9, (-1e9,) * 8, (1e9,) * 8, 1e9)
    assert tightest(loose) == BERT_LIMITS
    with pytest.raises(ValueError, match="empty joint range"):
        tightest(SafetyLimits(4.0, (2.0,) * 8, (3.0,) * 8, 0.2))
    limits = tightest(loose)
    previous = np.zeros(8)
    previous[1] = -3.5  # a knee measured past its -2.8 rad limit
    safe = clamp_targets(np.full(8, 50.0), previous, limits, 0.005)
    assert np.max(np.abs(safe - previous)) == pytest.approx(4.0 * 0.005)  # no 0.7 rad jump


def _standing_ready(stub: StubProcess) -> tuple[HardwareBackend, np.ndarray]:
    """A backend reset, armed and holding the standing pose (close it when done)."""
    backend = HardwareBackend(stub.address)
    standing = _standing(backend)
    try:
        backend.reset(_noise(), standing)
    except BaseException:
        backend.close()
        raise
    backend.command(standing)
    return backend, standing


def test_a_command_the_robot_does_not_take_is_a_fault(stub: StubProcess) -> None:
    backend, _ = _standing_ready(stub)
    try:
        backend.advance(0.005)
        backend.control("disarm")  # the driver refuses every command: the gait is not running
        with pytest.raises(HardwareFault) as fault:
            backend.advance(0.005)
        assert fault.value.kind == "not_armed"
    finally:
        backend.close()


def test_silent_tracking_is_a_fault(stub: StubProcess, monkeypatch: pytest.MonkeyPatch) -> None:
    backend, _ = _standing_ready(stub)
    try:
        receive = backend.connection.receive

        def without_tracking() -> dict:
            frame = receive()
            return {**frame, "tracking": []} if frame.get("type") == "state" else frame

        monkeypatch.setattr(backend.connection, "receive", without_tracking)
        with pytest.raises(HardwareFault) as fault:
            for _ in range(100):  # 0.5 s of robot time
                backend.advance(0.005)
        assert fault.value.kind == "tracking_loss" and backend.sensors().time_s <= 0.2
    finally:
        backend.close()


def test_a_hold_longer_than_the_protocol_allows_is_refused_before_it_is_sent(stub: StubProcess) -> None:
    backend, _ = _standing_ready(stub)
    try:
        with pytest.raises(UnsafeCommandError, match=r"at most 0\.1 s"):
            backend.advance(0.5)
        backend.advance(0.005)  # nothing was sent: the session is still in step
    finally:
        backend.close()


def test_a_new_session_must_be_the_same_robot_with_the_same_limits(stub: StubProcess) -> None:
    backend, standing = _standing_ready(stub)
    try:
        backend.welcome = {**backend.welcome, "robot_id": "another-bert"}  # as if it had changed
        backend._broken = True  # a timeout: the next trial opens a new session
        with pytest.raises(ProtocolError, match="another robot"):
            backend.reset(_noise(1), standing)
    finally:
        backend.connection.close()


def test_a_second_ctrl_c_in_a_wait_ends_the_session_and_the_next_trial_reconnects(
    stub: StubProcess, monkeypatch: pytest.MonkeyPatch
) -> None:
    backend, standing = _standing_ready(stub)
    try:
        receive = backend.connection.receive

        def interrupted() -> dict:
            raise KeyboardInterrupt

        monkeypatch.setattr(backend.connection, "receive", interrupted)
        with pytest.raises(KeyboardInterrupt):  # not a protocol fault that hides the stop
            backend.advance(0.005)
        monkeypatch.setattr(backend.connection, "receive", receive)
        backend.end_trial()  # closes the session (the driver disarms on a lost connection)
        backend.reset(_noise(1), standing)  # a new session
        backend.command(standing)
        backend.advance(0.005)
    finally:
        backend.close()


@pytest.mark.parametrize("fault", ["tracking_loss", "estop", "joint_limit", "drop_frames"])
def test_a_fault_mid_trial_fails_the_trial_and_its_parameters_run_again(tmp_path: Path, fault: str) -> None:
    stub = StubProcess("--inject", f"{fault}@1500")  # in the middle of the second trial
    try:
        db = tmp_path / "hw.db"
        proc = _optimize(stub, db, 4)
        assert proc.returncode == 0, proc.stderr
    finally:
        stub.stop()
    trials = _study(db).get_trials()
    failed = [t for t in trials if t.state == TrialState.FAIL]
    expected = "driver_timeout" if fault == "drop_frames" else fault
    assert [t.user_attrs["fault"] for t in failed] == [expected]
    retries = [t for t in trials if t.system_attrs.get("failed_trial") == failed[0].number]
    assert len(retries) == 1 and retries[0].state == TrialState.COMPLETE
    assert retries[0].params == failed[0].params
    assert Counter(t.state for t in trials)[TrialState.COMPLETE] == 4


def test_a_dying_driver_gives_one_error_and_a_consistent_study(tmp_path: Path) -> None:
    db = tmp_path / "hw.db"
    dying = StubProcess("--inject", "die@1500")
    try:
        proc = _optimize(dying, db, 4)
    finally:
        dying.stop()
    assert proc.returncode == 1
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "lost the robot driver" in errors[0], proc.stderr
    assert "Traceback" not in proc.stderr
    trials = _study(db).get_trials()
    assert Counter(t.state for t in trials)[TrialState.RUNNING] == 0
    finished = {t.number: t.value for t in trials if t.state == TrialState.COMPLETE}
    lost = [t for t in trials if t.state == TrialState.FAIL]
    # the driver dies at its 1,500th command: inside the second trial, or the third where a trial
    # ended early (a fall on the default model); the trial it was running is the one lost
    assert len(finished) >= 1 and len(lost) == 1 and lost[0].user_attrs["fault"] == "driver_lost"
    assert lost[0].number == max(finished) + 1
    fresh = StubProcess()
    try:
        assert _optimize(fresh, db, 4).returncode == 0
    finally:
        fresh.stop()
    trials = _study(db).get_trials()
    assert {t.number: t.value for t in trials if t.number in finished} == finished
    assert any(t.system_attrs.get("failed_trial") == lost[0].number and t.state == TrialState.COMPLETE for t in trials)


def test_no_command_above_the_velocity_cap_reaches_the_motors(stub: StubProcess) -> None:
    backend = HardwareBackend(stub.address)
    rng = np.random.default_rng(0)
    try:
        backend.reset(_noise(), _standing(backend))
        for _ in range(200):
            backend.command(rng.uniform(-100, 100, 8))  # wild targets
            backend.advance(0.005)
        with pytest.raises(UnsafeCommandError):
            backend.command(np.full(8, np.nan))
            backend.advance(0.005)
        stats = backend.stats()
    finally:
        backend.close()
    assert stats["commands"] >= 200
    assert stats["max_commanded_velocity_radps"] <= 4.0 + 1e-9


def test_the_driver_enforces_the_cap_on_its_own(stub: StubProcess) -> None:
    """A client that skips its own clamping still cannot drive a motor past the cap."""
    host, port = stub.address.split(":")
    connection = Connection(socket.create_connection((host, int(port)), timeout=5))
    try:
        connection.send({"type": "hello", "protocol": 1, "token": None})
        assert connection.receive()["type"] == "welcome"
        connection.send({"type": "reset", "seed": 0})
        assert connection.receive()["type"] == "reset_done"
        connection.send({"type": "arm"})
        connection.receive()
        for seq in range(50):
            connection.send({"type": "command", "seq": seq, "targets": [50.0 * (-1) ** seq] * 8, "duration_s": 0.005})
            assert connection.receive()["type"] == "state"
        # 1e309 is a JSON number that no float holds (Connection.send refuses to write one)
        connection.sock.sendall(b'{"type":"command","seq":99,"targets":[' + b",".join([b"1e309"] * 8) + b"]}\n")
        with pytest.raises(DriverLostError):  # the driver drops a session that sends non-finite numbers
            connection.receive()
    finally:
        connection.close()
    backend = HardwareBackend(stub.address)
    try:
        assert backend.stats()["max_commanded_velocity_radps"] <= 4.0 + 1e-9
    finally:
        backend.close()


def test_wrong_token_or_protocol_is_refused() -> None:
    guarded = StubProcess("--token", "s3cret")
    try:
        with pytest.raises(ProtocolError, match="wrong token"):
            HardwareBackend(guarded.address, token="guess")
        with pytest.raises(ProtocolError, match="protocol 2 not supported"):
            HardwareBackend(guarded.address, token="s3cret", protocol=2)
        HardwareBackend(guarded.address, token="s3cret").close()
    finally:
        guarded.stop()


def test_a_non_loopback_address_needs_the_flag_and_a_token() -> None:
    with pytest.raises(ConfigError, match="not loopback"):
        StubSettings(host="0.0.0.0")
    with pytest.raises(ConfigError, match="--token"):
        StubSettings(host="0.0.0.0", allow_remote=True)
    proc = subprocess.run(
        bertctl_command("driver-stub", "--host", "0.0.0.0", "--port", "0"), capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1


def test_the_operator_resets_pauses_and_aborts(stub: StubProcess) -> None:
    from bertctl.hardware.client import OperatorAbort, PromptOperator

    answers = iter(["p", "c", "a"])
    asked: list[str] = []

    def ask(prompt: str) -> str:
        asked.append(prompt)
        return next(answers)

    backend = HardwareBackend(stub.address, operator=PromptOperator(ask=ask))
    try:
        backend.reset(_noise(), _standing(backend))  # pause, then continue
        assert len(asked) == 2 and asked[1].startswith("Paused.")
        assert backend.control("disarm")["status"]["latched"] is None
        with pytest.raises(OperatorAbort):  # abort: handled like Ctrl-C by the commands
            backend.reset(_noise(), _standing(backend))
        assert isinstance(OperatorAbort(), KeyboardInterrupt)
    finally:
        backend.close()


def test_the_watchdog_window_is_an_option_announced_in_the_welcome() -> None:
    slow = StubProcess("--watchdog-ms", "5000", watchdog_s=None)
    try:
        backend = HardwareBackend(slow.address)
        try:
            assert backend.welcome["watchdog_s"] == 5.0
            backend.reset(_noise(), _standing(backend))
            backend.advance(0.005)
            time.sleep(0.25)  # past the default 100 ms, well inside this driver's 5 s
            backend.advance(0.005)
            assert backend.control("disarm")["status"]["latched"] is None
        finally:
            backend.close()
    finally:
        slow.stop()
    proc = subprocess.run(
        bertctl_command("driver-stub", "--watchdog-ms", "0"), capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
