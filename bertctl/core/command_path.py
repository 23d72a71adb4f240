"""The command path from the controller to the motors, as on the robot: a driver that takes the
newest motor targets at its own rate, and legs that receive them after their own latency.

Pure Python on floats (it runs at every physics step). Times are counted in physics steps.
"""

from __future__ import annotations

__all__ = ["CommandPath"]


class CommandPath:
    """Sample-and-hold at ``command_period_steps``, then a per-leg delay.

    ``command`` stores the controller's newest targets; ``deliver`` (once per physics step, before
    the motors move) latches them at every command tick and writes into the motors' target list
    each leg's newest latched command whose latency has passed. Between ticks the motors hold
    the last target they received, as a servo does.

    Args:
        command_period_steps: physics steps between two command ticks (physics rate over the
            driver's command rate; need not be whole).
        leg_delay_steps: each leg's latency, in whole physics steps (4,).
        targets: the motors' targets at the start (8,), already delivered.
    """

    def __init__(self, command_period_steps: float, leg_delay_steps: list[int], targets: list[float]) -> None:
        if command_period_steps <= 0:
            raise ValueError("command_period_steps must be positive")
        if len(leg_delay_steps) != 4 or any(d < 0 for d in leg_delay_steps):
            raise ValueError("leg_delay_steps must be 4 non-negative step counts")
        self.period = command_period_steps
        self.delays = list(leg_delay_steps)
        self.commanded = list(targets)
        self._pending: list[tuple[int, list[float]]] = []
        self._applied_at = [-1] * 4
        self._next_tick = 0

    def restart_clock(self) -> None:
        """Step 0 again (the trial clock starts after the settle phase): the next ``deliver`` is a
        command tick; what was latched before is forgotten, the motors keep what they hold."""
        self._pending = []
        self._applied_at = [-1] * 4
        self._next_tick = 0

    def command(self, targets: list[float]) -> None:
        """The controller's newest targets (8,); the driver takes them at its next tick."""
        self.commanded = list(targets)

    def deliver(self, step: int, target: list[float]) -> None:
        """At physics step ``step``: latch at a command tick, and update ``target`` (8,) in place
        with what each leg's latency lets through."""
        if step >= self._next_tick * self.period - 1e-9:
            self._pending.append((step, self.commanded))
            self._next_tick += 1
        pending, delays, applied = self._pending, self.delays, self._applied_at
        if not pending:
            return
        for issued, values in pending:
            for leg in range(4):
                if issued > applied[leg] and issued + delays[leg] <= step:
                    target[2 * leg], target[2 * leg + 1] = values[2 * leg], values[2 * leg + 1]
                    applied[leg] = issued
        oldest = min(applied)
        while len(pending) > 1 and pending[1][0] <= oldest:
            pending.pop(0)
