"""The schema of every protocol-v1 frame, checked before anything uses it (docs/hardware.md).

A line is first *read* (``protocol.decode_frame``: one JSON object with a string ``type``, at
most ``MAX_DEPTH`` containers deep, no non-finite numbers) and then *checked* here against the
schema of its type: each field's type, finite numbers, bounds. The driver stub checks what a
client sends (``CLIENT_FRAMES``); bertctl's client checks what a driver sends
(``DRIVER_FRAMES``). ``check_frame`` returns a clean copy (known fields only, defaults filled
in, numbers as floats) or raises ``FrameError`` naming the field, so that no handler ever sees
a string where it expects eight floats.

A driver's frame must then describe bert as well: ``bertctl.hardware.plausibility``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from bertctl.hardware.protocol import ProtocolError, excerpt

__all__ = [
    "CLIENT_FRAMES",
    "DRIVER_FRAMES",
    "MAX_DURATION_S",
    "MAX_SEED",
    "MAX_SEQ",
    "Field",
    "FrameError",
    "check_frame",
]

MAX_DURATION_S = 0.1  # the longest hold one command may ask for: the watchdog's period
MAX_SEED = 2**63 - 1
MAX_SEQ = 2**63 - 1
_MAX_TEXT = 4096
_MAX_SAMPLES = 1000  # tracking samples in one state frame

Check = Callable[[Any], Any]
"""Returns the clean value, or raises ``_InvalidError`` saying what is wrong with it."""


class FrameError(ProtocolError):
    """A frame that can be read but breaks the schema of its type (a field missing, of the
    wrong type or out of range, or a type the reader does not know)."""


class _InvalidError(Exception):
    def __init__(self, reason: str, path: str = "") -> None:
        super().__init__(reason)
        self.reason, self.path = reason, path


_REQUIRED: Any = object()


@dataclass(frozen=True)
class Field:
    """One field of a frame: its check, and its default when the frame leaves it out."""

    check: Check
    default: Any = _REQUIRED


def _kind(value: Any) -> str:
    return "null" if value is None else type(value).__name__


def real(low: float = -math.inf, high: float = math.inf, *, low_open: bool = False) -> Check:
    """A finite number (not a bool) in [low, high], or (low, high] with ``low_open``."""

    def check(value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise _InvalidError(f"expected a number, got {_kind(value)}")
        try:
            number = float(value)
        except OverflowError:
            raise _InvalidError("expected a number, got an integer too large for a float") from None
        if not math.isfinite(number) or number < low or number > high or (low_open and number == low):
            raise _InvalidError(f"expected a number in {'(' if low_open else '['}{low:g}, {high:g}], got {number:g}")
        return number

    return check


def integer(low: int, high: int) -> Check:
    """An integer (not a bool) in [low, high]."""

    def check(value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _InvalidError(f"expected an integer, got {_kind(value)}")
        if not low <= value <= high:
            raise _InvalidError(f"expected an integer in [{low}, {high}], got {excerpt(value)}")
        return value

    return check


def flag(value: Any) -> bool:
    """A bool."""
    if not isinstance(value, bool):
        raise _InvalidError(f"expected true or false, got {_kind(value)}")
    return value


def text(value: Any) -> str:
    """A string of at most 4096 characters."""
    if not isinstance(value, str) or len(value) > _MAX_TEXT:
        raise _InvalidError(f"expected a string of at most {_MAX_TEXT} characters, got {_kind(value)}")
    return value


def anything(value: Any) -> Any:
    """Any value; its reader checks it (the protocol version of a ``hello``)."""
    return value


def optional(check: Check) -> Check:
    """``check``, or null."""
    return lambda value: None if value is None else check(value)


def items(check: Check, *, length: int | None = None, max_length: int = _MAX_SAMPLES) -> Check:
    """A list of exactly ``length`` (or at most ``max_length``) values that pass ``check``."""

    def check_list(value: Any) -> list[Any]:
        if not isinstance(value, list):
            raise _InvalidError(f"expected a list, got {_kind(value)}")
        if (length is not None and len(value) != length) or len(value) > max_length:
            wanted = length if length is not None else f"at most {max_length}"
            raise _InvalidError(f"expected {wanted} items, got {len(value)}")
        clean = []
        for index, item in enumerate(value):
            try:
                clean.append(check(item))
            except _InvalidError as exc:
                raise _InvalidError(exc.reason, f"[{index}]{exc.path}") from None
        return clean

    return check_list


def vector(length: int) -> Check:
    """Exactly ``length`` finite numbers."""
    return items(real(), length=length)


def record(fields: Mapping[str, Field]) -> Check:
    """A JSON object with these fields (others are ignored: a newer peer may send more)."""

    def check(value: Any) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise _InvalidError(f"expected an object, got {_kind(value)}")
        clean = {}
        for name, spec in fields.items():
            if name not in value:
                if spec.default is _REQUIRED:
                    raise _InvalidError("missing", f".{name}")
                clean[name] = spec.default
                continue
            try:
                clean[name] = spec.check(value[name])
            except _InvalidError as exc:
                raise _InvalidError(exc.reason, f".{name}{exc.path}") from None
        return clean

    return check


def check_frame(message: Mapping[str, Any], schemas: Mapping[str, Mapping[str, Field]]) -> dict[str, Any]:
    """``message`` checked against the schema of its type: a clean copy.

    Raises:
        FrameError: the type is not in ``schemas``, or a field breaks its schema.
    """
    kind = message.get("type")
    if not isinstance(kind, str) or kind not in schemas:
        raise FrameError(f"unknown message type {excerpt(kind)}")
    try:
        return {"type": kind, **record(schemas[kind])(message)}
    except _InvalidError as exc:
        raise FrameError(f"{kind} frame, field {exc.path.lstrip('.')}: {exc.reason}") from None


_STATUS = record({"armed": Field(flag), "latched": Field(optional(text), None)})
_SAMPLE = record(
    {"t": Field(real()), "position": Field(vector(3)), "rpy": Field(vector(3)), "stale": Field(flag, False)}
)
_STATE = record(
    {
        **{name: Field(vector(8)) for name in ("q", "qd", "theta", "theta_dot", "tau")},
        "t": Field(real()),
        "imu_acc": Field(vector(3)),
        "imu_gyro": Field(vector(3)),
        "tracking": Field(_SAMPLE),
    }
)
_LIMITS = record(
    {
        "max_motor_velocity_radps": Field(real(0.0, low_open=True)),
        "position_low_rad": Field(vector(8)),
        "position_high_rad": Field(vector(8)),
        "max_step_change_rad": Field(real(0.0, low_open=True)),
    }
)
_SEQ = Field(optional(integer(0, MAX_SEQ)), None)
_REASON = Field(optional(text), None)

CLIENT_FRAMES: dict[str, dict[str, Field]] = {
    "hello": {"protocol": Field(anything, None), "token": Field(optional(text), None), "client": _REASON},
    "command": {
        "seq": _SEQ,
        "targets": Field(vector(8)),
        "duration_s": Field(real(0.0, MAX_DURATION_S, low_open=True), 0.005),
    },
    "reset": {"seed": Field(integer(0, MAX_SEED), 0), "deterministic": Field(flag, False)},
    **{kind: {} for kind in ("arm", "disarm", "estop", "rearm", "stats")},
}
"""What a driver accepts from a client, by message type."""

DRIVER_FRAMES: dict[str, dict[str, Field]] = {
    "welcome": {
        "protocol": Field(integer(0, MAX_SEQ)),
        "robot_id": Field(text),
        "simulated": Field(flag, False),
        "driver_version": _REASON,
        "joints": Field(items(text, length=8)),
        "limits": Field(_LIMITS),
        "total_mass_kg": Field(real(0.0, low_open=True)),
        "watchdog_s": Field(optional(real(0.0, low_open=True)), None),
        "tracking_hz": Field(optional(real(0.0, low_open=True)), None),
    },
    "refused": {"reason": _REASON},
    "error": {"reason": _REASON},
    "ack": {"of": Field(text), "status": Field(_STATUS)},
    "reset_done": {"status": Field(_STATUS), "state": Field(_STATE)},
    "state": {
        "seq": _SEQ,
        "status": Field(_STATUS),
        "refused": _REASON,
        "state": Field(_STATE),
        "tracking": Field(items(_SAMPLE)),
        "peak_joint_radps": Field(vector(8)),
        "peak_motor_radps": Field(vector(8)),
    },
    "stats": {"max_commanded_velocity_radps": Field(real(0.0)), "commands": Field(integer(0, MAX_SEQ))},
}
"""What bertctl's client accepts from a driver, by message type."""
