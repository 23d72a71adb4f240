"""The command path from the controller to the motors, as on the robot: a driver that takes the
newest motor targets at its own rate, and legs that receive them after their own latency.

Pure Python on floats (it runs at every physics step). Times are counted in physics steps.
"""

from __future__ import annotations

__all__ = ["CommandPath"]

_DONE = -(10**12)  # a ramp's start step long past: the ramp has ended
_LEG_JOINTS = ((0, 0, 1), (1, 2, 3), (2, 4, 5), (3, 6, 7))  # each leg, its hip's and its knee's index


class CommandPath:
    """Sample-and-hold at ``command_period_steps``, then a per-leg delay.

    ``command`` stores the controller's newest targets; ``deliver`` (once per physics step, before
    the motors move) latches them at every command tick and writes into the motors' target list
    each leg's newest latched command whose latency has passed. Between ticks the motors hold
    the last target they received, as a servo does (``interpolation = "hold"``), or
    (``"linear"``) the driver ramps each leg's target linearly from where it stands to the
    command it received, over one command period: at the k-th physics step after the command
    arrives (k = 0, 1, ...) the target is the fraction min(1, (k + 1) / period) of the way, so
    half-way at k + 1 = period / 2 and there when the next command is due. A command that
    arrives before the ramp ends starts the next ramp from where the target stands.

    Args:
        command_period_steps: physics steps between two command ticks (physics rate over the
            driver's command rate; need not be whole).
        leg_delay_steps: each leg's latency, in whole physics steps (4,).
        targets: the motors' targets at the start (8,), already delivered.
        interpolation: ``"hold"`` or ``"linear"``.
    """

    def __init__(
        self,
        command_period_steps: float,
        leg_delay_steps: list[int],
        targets: list[float],
        interpolation: str = "hold",
    ) -> None:
        if command_period_steps <= 0:
            raise ValueError("command_period_steps must be positive")
        if len(leg_delay_steps) != 4 or any(d < 0 for d in leg_delay_steps):
            raise ValueError("leg_delay_steps must be 4 non-negative step counts")
        if interpolation not in ("hold", "linear"):
            raise ValueError(f"interpolation must be 'hold' or 'linear', got {interpolation!r}")
        if interpolation == "linear":  # the hold path stays the method itself: no cost by default
            self.deliver = self._deliver_linear  # type: ignore[method-assign]
            self._held, self._ramp_from, self._ramp_start = list(targets), list(targets), [_DONE] * 4
            self._ramp_span = [0.0] * 8  # held - origin, per joint, of each leg's ramp
        self.period = command_period_steps
        self.delays = list(leg_delay_steps)
        self.commanded = list(targets)
        self.restart_clock()

    def restart_clock(self) -> None:
        """Step 0 again (the trial clock starts after the settle phase): the next ``deliver`` is a
        command tick; what was latched before is forgotten, the motors keep what they hold."""
        self._pending: list[tuple[int, list[float]]] = []
        self._applied_at = [-1] * 4
        self._tick(0)
        # Every leg has received the newest latched command (or none is latched): until the next
        # tick, ``deliver``'s loop would change nothing, so it is skipped.
        self._idle = True
        if hasattr(self, "_ramp_start"):  # a ramp in flight ends: the targets go to what was received
            self._ramp_start = [_DONE] * 4

    def _tick(self, index: int) -> None:
        """The next command tick is the ``index``-th: the step it falls on, computed once."""
        self._next_tick = index
        self._tick_at = index * self.period - 1e-9

    def command(self, targets: list[float]) -> None:
        """The controller's newest targets (8,); the driver takes them at its next tick."""
        self.commanded = list(targets)

    def deliver(self, step: int, target: list[float]) -> None:
        """At physics step ``step``: latch at a command tick, and update ``target`` (8,) in place
        with what each leg's latency lets through."""
        if step >= self._tick_at:
            self._pending.append((step, self.commanded))
            self._tick(self._next_tick + 1)
            self._idle = False
        if self._idle:
            return
        pending, delays, applied = self._pending, self.delays, self._applied_at
        for issued, values in pending:
            for leg, j, k in _LEG_JOINTS:
                if issued > applied[leg] and issued + delays[leg] <= step:
                    target[j], target[k] = values[j], values[k]
                    applied[leg] = issued
        oldest = min(applied)
        while len(pending) > 1 and pending[1][0] <= oldest:
            pending.pop(0)
        self._idle = oldest >= pending[-1][0]

    def _deliver_linear(self, step: int, target: list[float]) -> None:
        """``deliver`` with the driver's ramp: the held targets as ``deliver`` gives them, and
        ``target`` ramped towards them. Each ramp's span ``held - origin`` is taken once, when
        it starts (the same operands, so the same bits as at every step)."""
        held, start, origin, span = self._held, self._ramp_start, self._ramp_from, self._ramp_span
        if step >= self._tick_at or not self._idle:  # a command may reach a leg: ramp from where it stands
            applied = self._applied_at
            before = applied[:]
            CommandPath.deliver(self, step, held)
            if applied != before:
                for leg, j, k in _LEG_JOINTS:
                    if applied[leg] != before[leg]:
                        origin[j], origin[k], start[leg] = target[j], target[k], step
                        span[j], span[k] = held[j] - target[j], held[k] - target[k]
        period = self.period
        for leg, j, k in _LEG_JOINTS:
            share = (step - start[leg] + 1) / period
            if share >= 1.0:
                target[j], target[k] = held[j], held[k]
            else:
                target[j] = origin[j] + span[j] * share
                target[k] = origin[k] + span[k] * share
