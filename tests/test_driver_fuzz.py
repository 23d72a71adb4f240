"""Property-based fuzzing of bertctl's client against a malicious driver (Hypothesis; docs/reliability.md).

Each case serves a normal session of bert (``tests/fake_driver.py``) with one frame perturbed
so that it no longer describes bert: the welcome's joints, the start pose, an ack, or a state
frame from a chosen command on (its sequence number, the robot's clock, the pose, the velocity
peaks, the number of tracking samples, a sample's time, position or angles, the status, a
field of the wrong type, raw bytes). A short trial of the trot gait runs on it. It must end
with a ``HardwareFault`` or, at connect, a ``ProtocolError`` (the objective stores the trial as
FAIL: ``tests/test_driver_faults.py``), never finish, never raise anything else, and no target
the client sent may leave bert's limits (``BERT_LIMITS``).

``FUZZ_SETTINGS`` keeps the default run short (600 cases, about 20 s here);
``bench/bench_driver_fuzz.py`` runs the same cases with a larger count and counts those that broke.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bertctl.core.config import load_gait
from bertctl.core.noise import NoiseSettings
from bertctl.hardware.client import HardwareBackend, HardwareFault
from bertctl.hardware.protocol import ProtocolError
from bertctl.hardware.safety import BERT_LIMITS
from bertctl.robot.rollout import TrialSettings
from bertctl.robot.trial import run_trial
from tests.fake_driver import JOINTS, FakeDriver, fake_driver, outside_limits, sample_at

FUZZ_SETTINGS = settings(
    max_examples=600, deadline=None, database=None, suppress_health_check=list(HealthCheck), derandomize=True
)
TRIAL = TrialSettings(duration_s=0.1)  # 20 commands of 5 ms: every state perturbation lands in it
LAST_AT = 14  # the latest command a state perturbation starts from (frames with samples follow)

Change = Callable[[dict[str, Any], dict[str, Any]], "dict[str, Any] | bytes | None"]


@dataclass
class Case:
    """One perturbation: ``change(request, reply)`` for the first reply of ``kind`` it applies to
    (a state frame from command ``at`` on, one with tracking samples where ``needs_samples``)."""

    label: str
    kind: str
    change: Change
    at: int = 0
    needs_samples: bool = False

    def __repr__(self) -> str:
        return f"Case({self.label!r}, at={self.at})"


big = st.floats(1e-3, 1e300)
sign = st.sampled_from([-1.0, 1.0])
index = st.integers(0, 7)
text = st.text(max_size=40)
wrong_type = st.one_of(st.none(), st.text(max_size=5), st.lists(st.integers(), min_size=1, max_size=3), st.booleans())


def _state(name: str, value: Callable[[dict[str, Any]], Any]) -> Change:
    return lambda request, reply: {**reply, "state": {**reply["state"], name: value(reply["state"])}}


def _samples(change: Callable[[dict[str, Any], dict[str, Any]], dict[str, Any]]) -> Change:
    """The state frame's first tracking sample changed by ``change(sample, reply)``."""

    def apply(request: dict[str, Any], reply: dict[str, Any]) -> dict[str, Any]:
        first, *rest = reply["tracking"]
        return {**reply, "tracking": [change(first, reply), *rest]}

    return apply


def _outside(i: int, offset: float, margin: float) -> Callable[[Any], list[float]]:
    """A pose with joint ``i`` ``offset`` beyond its range widened by ``margin`` (negative: below)."""
    low, high = BERT_LIMITS.position_low_rad[i], BERT_LIMITS.position_high_rad[i]
    value = high + margin + offset if offset > 0 else low - margin + offset

    def pose(state: Any) -> list[float]:
        values = list(state["theta"])
        values[i] = value
        return values

    return pose


@st.composite
def welcome_cases(draw: st.DrawFn) -> Case:
    names = draw(st.permutations(JOINTS) | st.lists(text, min_size=8, max_size=8) | st.lists(text, max_size=7))
    if names == JOINTS:
        names = [*JOINTS[1:], JOINTS[0]]
    return Case(f"welcome joints {names!r}", "welcome", lambda request, reply: {**reply, "joints": names})


@st.composite
def start_cases(draw: st.DrawFn) -> Case:
    name, i, offset = draw(st.sampled_from(["theta", "q"])), draw(index), draw(sign) * draw(big)
    if draw(st.booleans()):
        return Case(f"start {name}[{i}] {offset:+g} past its limit", "reset_done", _state(name, _outside(i, offset, 0)))
    if draw(st.booleans()):
        return Case(
            f"start {name} in degrees", "reset_done", _state(name, lambda s: [math.degrees(v) for v in s[name]])
        )
    late = draw(sign) * draw(st.floats(0.051, 1e15))
    sample = _state("tracking", lambda s: {**s["tracking"], "t": s["t"] + late})
    return Case(f"start sample {late:+g} s off the clock", "reset_done", sample)


@st.composite
def ack_cases(draw: st.DrawFn) -> Case:
    request = draw(st.sampled_from(["disarm", "arm"]))
    of = draw(text.filter(lambda t: t != request))
    if request == "disarm" and draw(st.booleans()):
        return Case(
            "armed after disarm",
            "ack",
            _on_request("disarm", lambda r: {**r, "status": {**r["status"], "armed": True}}),
        )
    return Case(f"an ack of {of!r} for {request}", "ack", _on_request(request, lambda r: {**r, "of": of}))


def _on_request(kind: str, change: Callable[[dict[str, Any]], dict[str, Any]]) -> Change:
    return lambda request, reply: change(reply) if request["type"] == kind else None


def state_cases(family: str) -> st.SearchStrategy[Case]:
    """Cases of one state-frame ``family`` (``STATE_FAMILIES``), from a command in [1, ``LAST_AT``]."""

    @st.composite
    def one(draw: st.DrawFn) -> Case:
        at = draw(st.integers(1, LAST_AT))
        label, change, needs_samples = STATE_FAMILIES[family](draw)
        return Case(f"{family}: {label}", "state", change, at, needs_samples)

    return one()


def _seq(draw: st.DrawFn) -> tuple[str, Change, bool]:
    shift = draw(st.integers(-(2**62), 2**62).filter(bool))
    return f"seq {shift:+d}", lambda request, reply: {**reply, "seq": max(0, request["seq"] + shift)}, False


def _clock(draw: st.DrawFn) -> tuple[str, Change, bool]:
    jump = draw(st.floats(-1e12, 0.0) | st.floats(0.0551, 1e12))
    return f"clock {jump:+g} s", _state("t", lambda s: s["t"] - 0.005 + jump), False


def _pose(draw: st.DrawFn) -> tuple[str, Change, bool]:
    name, i, offset = draw(st.sampled_from(["theta", "q"])), draw(index), draw(sign) * draw(big)
    return f"{name}[{i}] {offset:+g} past its range", _state(name, _outside(i, offset, 1.5)), False


def _peak(draw: st.DrawFn) -> tuple[str, Change, bool]:
    name = draw(st.sampled_from(["peak_joint_radps", "peak_motor_radps"]))
    value = draw(sign) * (draw(big) + (100.0 if name == "peak_joint_radps" else 8.0))
    return f"{name} {value:g}", lambda request, reply: {**reply, name: [value] * 8}, False


def _count(draw: st.DrawFn) -> tuple[str, Change, bool]:
    n = draw(st.integers(4, 1000))  # at most 3 for a 5 ms hold at 60 Hz

    def many(request: dict[str, Any], reply: dict[str, Any]) -> dict[str, Any]:
        end_s = reply["state"]["t"]
        return {**reply, "tracking": [sample_at(end_s - 0.005 + 0.005 * k / n) for k in range(1, n + 1)]}

    return f"{n} samples", many, False


def _sample_time(draw: st.DrawFn) -> tuple[str, Change, bool]:
    off = draw(st.floats(-1e12, -0.0551) | st.floats(0.0501, 1e12))
    return f"sample {off:+g} s off", _samples(lambda s, reply: {**s, "t": reply["state"]["t"] + off}), True


def _shifted(name: str, axis: int, by: float) -> Change:
    """The first sample's ``name`` (position or rpy) shifted by ``by`` along ``axis``."""

    def shifted(sample: dict[str, Any], reply: dict[str, Any]) -> dict[str, Any]:
        values = list(sample[name])
        values[axis] += by
        return {**sample, name: values}

    return _samples(shifted)


def _jump(draw: st.DrawFn) -> tuple[str, Change, bool]:
    axis, jump = draw(st.integers(0, 2)), draw(sign) * draw(st.floats(0.1, 1e300))
    return f"position[{axis}] {jump:+g} m", _shifted("position", axis, jump), True


def _turn(draw: st.DrawFn) -> tuple[str, Change, bool]:
    axis, turn = draw(st.integers(0, 2)), draw(sign) * draw(st.floats(0.6, math.pi) | st.floats(6.3, 1e300))
    return f"rpy[{axis}] {turn:+g} rad", _shifted("rpy", axis, turn), True


def _status(draw: st.DrawFn) -> tuple[str, Change, bool]:
    status = draw(st.sampled_from(["stale", "latched", "refused", "disarmed"]))
    said = draw(text)
    changes: dict[str, Change] = {
        "stale": _samples(lambda s, reply: {**s, "stale": True}),
        "latched": lambda request, reply: {**reply, "status": {"armed": False, "latched": said}},
        "refused": lambda request, reply: {**reply, "refused": said},
        "disarmed": lambda request, reply: {**reply, "status": {"armed": False, "latched": None}},
    }
    return f"{status} {said!r}", changes[status], status == "stale"


def _schema(draw: st.DrawFn) -> tuple[str, Change, bool]:
    field, value = draw(st.sampled_from(["seq", "status", "state", "tracking", "peak_motor_radps"])), draw(wrong_type)
    if draw(st.booleans()):
        data = draw(st.binary(max_size=200).filter(lambda b: b"\n" not in b))
        return f"raw {data!r}", lambda request, reply: data, False
    return f"{field} = {value!r}", lambda request, reply: {**reply, field: value}, False


STATE_FAMILIES = {
    f.__name__.lstrip("_"): f
    for f in (_seq, _clock, _pose, _peak, _count, _sample_time, _jump, _turn, _status, _schema)
}
cases = st.one_of(welcome_cases(), start_cases(), ack_cases(), *(state_cases(f) for f in sorted(STATE_FAMILIES)))
"""Every kind of perturbation, each about as likely as the others."""


def perturbation(case: Case) -> tuple[Change, list[bool]]:
    """The driver's ``perturb`` for ``case``, applied once, and a flag set when it was."""
    applied = [False]

    def perturb(request: dict[str, Any], reply: dict[str, Any]) -> dict[str, Any] | bytes | None:
        if applied[0] or reply["type"] != case.kind or (case.kind == "state" and request["seq"] < case.at):
            return None
        if case.needs_samples and not reply["tracking"]:
            return None
        changed = case.change(request, reply)
        applied[0] = changed is not None
        return changed

    return perturb, applied


def run_case(driver: FakeDriver, case: Case) -> str:
    """Run a short trot trial on ``driver`` perturbed by ``case``; how it ended.

    Returns:
        ``refused`` (a ``ProtocolError`` at connect) or ``fault:<kind>`` (a ``HardwareFault``).

    Raises:
        AssertionError: the trial finished, a target left bert's limits, or the perturbation
            never applied. Any other exception is the client's (a bug).
    """
    driver.perturb, applied = perturbation(case)
    driver.commands.clear()
    outcome = _trial_outcome(driver)
    assert applied[0], f"{case!r} never applied"
    assert outcome != "complete", f"{case!r}: the trial finished on a perturbed frame"
    assert not any(outside_limits(t) for t in driver.commands), f"{case!r}: a target left bert's limits"
    return outcome


def _trial_outcome(driver: FakeDriver) -> str:
    gait = load_gait("trot")
    try:
        backend = HardwareBackend(driver.address)
    except ProtocolError:
        return "refused"
    try:
        run_trial(gait, gait.hand_tuned, backend, seed=0, noise=NoiseSettings.off(), settings=TRIAL)
    except HardwareFault as fault:
        return f"fault:{fault.kind}"
    finally:
        backend.close()
    return "complete"


@pytest.fixture(scope="module")
def driver() -> Iterator[FakeDriver]:
    """One fake driver for every case of the module."""
    with fake_driver() as running:
        yield running


def test_an_unperturbed_short_trial_finishes(driver: FakeDriver) -> None:
    driver.perturb = None
    assert _trial_outcome(driver) == "complete"


@FUZZ_SETTINGS
@given(case=cases)
def test_no_perturbed_frame_gives_a_finished_trial_or_a_target_past_the_limits(driver: FakeDriver, case: Case) -> None:
    run_case(driver, case)
