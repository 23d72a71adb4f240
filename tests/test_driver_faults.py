"""bertctl's client against a driver that lies (issue 30, "a client that trusts no driver").

Each case is a reproduction from the issue, served by ``tests/fake_driver.py``: a normal
session of bert with one kind of frame perturbed. The trial must fail with its fault (stored
FAIL, never COMPLETE), no target may leave bert's limits, and the driver's text reaches the
user escaped, on one line.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import optuna
import pytest
from optuna.trial import TrialState

from bertctl.core.config import load_gait
from bertctl.core.noise import NoiseSettings, sample_noise
from bertctl.hardware.client import HardwareBackend, HardwareFault
from bertctl.hardware.protocol import ProtocolError, is_loopback, parse_address
from bertctl.optimize.objective import Objective
from tests.fake_driver import STANDING_RAD, FakeDriver, fake_driver, outside_limits, sample_at

Perturb = Callable[[dict[str, Any], dict[str, Any]], Any]


def _noise(seed: int = 0):
    return sample_noise(NoiseSettings.off(), np.random.default_rng(seed))


def _on(kind: str, change: Callable[[dict[str, Any], dict[str, Any]], dict[str, Any]]) -> Perturb:
    """Perturb every reply of type ``kind`` with ``change(request, reply)``."""
    return lambda request, reply: change(request, reply) if reply["type"] == kind else None


def _from_command(number: int, change: Callable[[dict[str, Any]], dict[str, Any]]) -> Perturb:
    """Perturb the state frames from the ``number``-th command on that carry a tracking sample."""

    def perturb(request: dict[str, Any], reply: dict[str, Any]) -> dict[str, Any] | None:
        if reply["type"] != "state" or request["seq"] < number or not reply["tracking"]:
            return None
        return change(reply)

    return perturb


def _stored_trial(driver: FakeDriver) -> optuna.trial.FrozenTrial:
    """One optimization trial of the trot gait on ``driver``, as ``bertctl optimize`` runs it."""
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    backend = HardwareBackend(driver.address)
    try:
        study = optuna.create_study(direction="maximize")
        study.optimize(Objective(load_gait("trot"), backend, 0), n_trials=1, catch=(HardwareFault,))
    finally:
        backend.close()
    return study.trials[0]


def test_a_normal_session_of_the_fake_driver_is_a_complete_trial() -> None:
    with fake_driver() as driver:
        trial = _stored_trial(driver)
    assert trial.state == TrialState.COMPLETE and trial.value == pytest.approx(0.2, abs=0.02)
    assert driver.commands and not any(outside_limits(t) for t in driver.commands)


@pytest.mark.parametrize("start", ["degrees", "1e17"])
def test_a_start_pose_outside_the_limits_refuses_the_trial(start: str) -> None:
    """Before: targets up to 68.8 rad for the whole trial (1e17: never brought back), stored COMPLETE."""
    pose = [math.degrees(v) for v in STANDING_RAD] if start == "degrees" else [1e17] * 8

    def change(request: dict[str, Any], reply: dict[str, Any]) -> dict[str, Any]:
        return {**reply, "state": {**reply["state"], "theta": pose, "q": pose}}

    with fake_driver(_on("reset_done", change)) as driver:
        trial = _stored_trial(driver)
    assert trial.state == TrialState.FAIL and trial.user_attrs["fault"] == "driver_protocol"
    assert not any(outside_limits(t) for t in driver.commands)


@pytest.mark.parametrize(
    "joints",
    [
        ["FR_knee", "FR_hip", "FL_hip", "FL_knee", "HR_hip", "HR_knee", "HL_hip", "HL_knee"],
        ["x"] * 8,
        None,
    ],
    ids=["swapped", "x8", "missing"],
)
def test_a_welcome_without_berts_joints_in_order_is_refused(joints: list[str] | None) -> None:
    """Before: hip targets sent to knees, or to joints named ``x``, in a normal trial."""

    def change(request: dict[str, Any], reply: dict[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in {**reply, "joints": joints}.items() if v is not None}

    with fake_driver(_on("welcome", change)) as driver, pytest.raises(ProtocolError, match="joints"):
        HardwareBackend(driver.address)


@pytest.mark.parametrize(
    "change",
    [
        lambda request, reply: {**reply, "of": "arm"} if request["type"] == "disarm" else None,
        lambda request, reply: (
            {**reply, "status": {**reply["status"], "armed": True}} if request["type"] == "disarm" else None
        ),
    ],
    ids=["an ack of another request", "armed after disarm"],
)
def test_a_disarm_the_driver_does_not_confirm_is_a_fault(change: Perturb) -> None:
    """Before: the run completed normally; ``reset()`` read only ``latched``."""
    with fake_driver(lambda request, reply: change(request, reply) if reply["type"] == "ack" else None) as driver:
        backend = HardwareBackend(driver.address)
        try:
            with pytest.raises(HardwareFault) as fault:
                backend.reset(_noise(), np.array(STANDING_RAD))
            assert fault.value.kind in ("driver_protocol", "not_disarmed")
            assert not driver.commands
        finally:
            backend.close()


def test_an_estop_the_driver_does_not_latch_is_a_fault() -> None:
    unlatched = _on("ack", lambda request, reply: {**reply, "status": {"armed": False, "latched": None}})
    with fake_driver(unlatched) as driver:
        backend = HardwareBackend(driver.address)
        try:
            with pytest.raises(HardwareFault, match="did not confirm the estop") as fault:
                backend.control("estop")
            assert fault.value.kind == "not_disarmed"
        finally:
            backend.close()


def _moved(offset_m: float) -> Callable[[dict[str, Any]], dict[str, Any]]:
    def change(reply: dict[str, Any]) -> dict[str, Any]:
        moved = [{**s, "position": [s["position"][0] + offset_m, *s["position"][1:]]} for s in reply["tracking"]]
        return {**reply, "tracking": moved}

    return change


def _timed(t_s: Callable[[float], float]) -> Callable[[dict[str, Any]], dict[str, Any]]:
    return lambda reply: {**reply, "tracking": [{**s, "t": t_s(s["t"])} for s in reply["tracking"]]}


def _many_samples(reply: dict[str, Any]) -> dict[str, Any]:
    end_s = reply["state"]["t"]
    return {**reply, "tracking": [sample_at(end_s - 0.005 + i * 5e-6) for i in range(1000)]}


def _field(name: str, value: Any) -> Callable[[dict[str, Any]], dict[str, Any]]:
    return lambda reply: {**reply, name: value}


def _state_field(name: str, value: Callable[[dict[str, Any]], Any]) -> Callable[[dict[str, Any]], dict[str, Any]]:
    return lambda reply: {**reply, "state": {**reply["state"], name: value(reply["state"])}}


GARBAGE_TRACKING = {
    "a jump to infinity (stored COMPLETE with INF_POS)": _moved(1e308),
    "a 52 m/s jump (became the best trial)": _moved(52.0 / 60.0),
    "one sample stamped 1e12 s (COMPLETE at 1e-12)": _timed(lambda t: 1e12),
    "a sample from the past": _timed(lambda t: t - 1.0),
    "1,000 samples in one frame (815 MB, 42 s per trial)": _many_samples,
    "a robot clock that stands still": _state_field("t", lambda state: 0.001),
    "a joint velocity peak of 1e6 rad/s": _field("peak_joint_radps", [1e6] * 8),
    "a motor measured at 1e17 rad mid-trial": _state_field("theta", lambda state: [1e17] * 8),
}


@pytest.mark.parametrize("change", GARBAGE_TRACKING.values(), ids=GARBAGE_TRACKING.keys())
def test_garbage_from_the_driver_is_stored_as_a_failed_trial_with_its_fault(change: Callable) -> None:
    with fake_driver(_from_command(20, change)) as driver:
        trial = _stored_trial(driver)
    assert trial.state == TrialState.FAIL and trial.user_attrs["fault"] == "driver_protocol"
    assert len(driver.commands) <= 30  # stopped at the first perturbed frame
    assert not any(outside_limits(t) for t in driver.commands)


def test_a_reset_done_slower_than_the_reply_timeout_waits_for_the_operator() -> None:
    """Before: a reset_done after 1 s ended the run ("lost the robot driver … timed out")."""
    with fake_driver(reset_delay_s=1.5) as driver:
        backend = HardwareBackend(driver.address)  # each reply within 1 s; a reset as long as it takes
        try:
            assert backend.reset(_noise(), np.array(STANDING_RAD)).time_s == 0.0
        finally:
            backend.close()


def test_a_waiting_reset_says_so_and_ends_at_the_operator_timeout() -> None:
    waits: list[tuple[float, float]] = []
    with fake_driver(reset_delay_s=30.0) as driver:
        backend = HardwareBackend(
            driver.address, operator_timeout_s=0.6, wait_notice_s=0.2, on_wait=lambda *w: waits.append(w)
        )
        try:
            with pytest.raises(HardwareFault, match=r"did not finish its reset in 0\.6 s") as fault:
                backend.reset(_noise(), np.array(STANDING_RAD))
            assert fault.value.kind == "driver_timeout"
            assert [round(w, 1) for w, _ in waits] == [0.2, 0.4] and {t for _, t in waits} == {0.6}
        finally:
            backend.close()


HOSTILE_TEXT = "no\n\x1b[31mFAKE ALL TRIALS STORED\x1b[0m\r" + "x" * 500


def _assert_one_clean_line(message: str) -> None:
    assert "\n" not in message and "\r" not in message and "\x1b" not in message and len(message) < 400
    assert "FAKE ALL TRIALS STORED" in message


def test_a_drivers_refusal_is_shown_escaped_on_one_line() -> None:
    refused = _on("welcome", lambda request, reply: {"type": "refused", "reason": HOSTILE_TEXT})
    with fake_driver(refused) as driver, pytest.raises(ProtocolError) as error:
        HardwareBackend(driver.address)
    _assert_one_clean_line(str(error.value))


def test_a_drivers_latched_fault_text_is_shown_escaped_on_one_line() -> None:
    latched = _from_command(1, _field("status", {"armed": False, "latched": HOSTILE_TEXT}))
    with fake_driver(latched) as driver:
        backend = HardwareBackend(driver.address)
        try:
            backend.reset(_noise(), np.array(STANDING_RAD))
            with pytest.raises(HardwareFault) as fault:
                for _ in range(10):
                    backend.advance(0.005)
            _assert_one_clean_line(str(fault.value))
            assert fault.value.kind == "latched"  # not the driver's text as a fault name
        finally:
            backend.close()


@pytest.mark.parametrize("host", ["a" * 64, "a" * 64 + ".example.org", ".".join(["abc"] * 70), "a..b"])
def test_a_host_that_cannot_be_a_host_name_is_bad_input(host: str) -> None:
    """Before: a 64-character label raised UnicodeError (idna) from the socket library."""
    with pytest.raises(ProtocolError, match="not a host name") as error:
        parse_address(f"{host}:7770")
    assert error.value.exit_code == 2 and len(str(error.value)) < 200
    assert is_loopback(host) is False  # the stub's --host check: no UnicodeError either


def test_a_hardware_trial_that_measures_no_number_is_stored_as_failed(monkeypatch: pytest.MonkeyPatch) -> None:
    """The last line behind the client's checks: an infinite objective from a driver's numbers."""
    import bertctl.robot.trial as trial_module

    run_trial = trial_module.run_trial

    def infinite(*args: Any, **kwargs: Any) -> Any:
        result = run_trial(*args, **kwargs)
        result.objective = math.inf
        return result

    monkeypatch.setattr(trial_module, "run_trial", infinite)
    with fake_driver() as driver:
        trial = _stored_trial(driver)
    assert trial.state == TrialState.FAIL and trial.user_attrs["fault"] == "driver_protocol"
