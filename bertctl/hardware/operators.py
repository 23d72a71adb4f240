"""Who puts bert back at the start between trials: a person at the robot, or the driver stub itself."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

__all__ = ["AutoOperator", "Controls", "Operator", "OperatorAbort", "PromptOperator"]


class Controls(Protocol):
    """What an operator may ask of the robot (``HardwareBackend`` is one)."""

    def control(self, kind: str) -> dict[str, Any]:
        """Send ``arm``, ``disarm``, ``estop`` or ``rearm``; the driver's ack."""
        ...


class OperatorAbort(KeyboardInterrupt):
    """The operator chose to abort between trials (handled like Ctrl-C)."""


class Operator(Protocol):
    """Who puts the robot back at the start between trials."""

    def between_trials(self, backend: Controls, fault: str | None) -> None:
        """Return when the robot is at the start and may be armed; raise ``OperatorAbort`` to stop."""
        ...


class AutoOperator:
    """The driver stub resets its simulation itself; latched faults are re-armed automatically."""

    def between_trials(self, backend: Controls, fault: str | None) -> None:
        if fault is not None:
            backend.control("rearm")


@dataclass
class PromptOperator:
    """A person at the robot: asked to reset it, and to re-arm after a fault (continue, pause, abort)."""

    ask: Callable[[str], str] = input

    def between_trials(self, backend: Controls, fault: str | None) -> None:
        note = f"The last trial ended with a {fault} fault. " if fault else ""
        while True:
            answer = self.ask(f"{note}Put bert at the start of the treadmill. [c]ontinue, [p]ause, [a]bort: ").strip()
            if answer in ("", "c", "continue"):
                break
            if answer in ("a", "abort"):
                raise OperatorAbort
            note = "Paused. "
        if fault is not None:
            backend.control("rearm")
