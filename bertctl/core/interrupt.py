"""Cooperative interruption: inside ``deferred_interrupts()``, Ctrl-C and SIGTERM become a request
that the episode loop and the optimizer honour at safe points, instead of an exception raised
wherever the main thread happens to be.

Why: Optuna runs a heartbeat thread per trial and stops it when the trial's ``with`` block
exits. A KeyboardInterrupt delivered while that block is being entered or left skips the stop,
and the process then waits for the (non-daemon) heartbeat thread forever after its work is done
(seen: 1 hang in about 40 interrupted runs of ``optimize --backend fake``). Raised at a safe
point, the interrupt leaves every ``with`` block the normal way.

A second signal while a request is pending raises at once: a user who presses Ctrl-C twice
means it.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from typing import Any

__all__ = ["deferred_interrupts", "raise_if_stop_requested", "stop_requested"]

_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_state = {"deferring": False, "requested": False}


def stop_requested() -> bool:
    """Whether a Ctrl-C or SIGTERM arrived inside ``deferred_interrupts`` and is not yet honoured."""
    return _state["requested"]


def raise_if_stop_requested() -> None:
    """A safe point: raise ``KeyboardInterrupt`` if a stop was requested (the request is then
    honoured and cleared)."""
    if _state["requested"]:
        _state["requested"] = False
        raise KeyboardInterrupt


def _request_stop(signum: int, frame: Any) -> None:
    if _state["requested"]:  # the second signal: stop now, wherever we are
        _state["requested"] = False
        raise KeyboardInterrupt
    _state["requested"] = True


@contextlib.contextmanager
def deferred_interrupts() -> Iterator[None]:
    """Defer Ctrl-C and SIGTERM to the next safe point inside the block (main thread only;
    elsewhere, and when nested, the block runs as it is). The previous handlers come back on exit,
    and a request still pending then is raised as ``KeyboardInterrupt``."""
    if threading.current_thread() is not threading.main_thread() or _state["deferring"]:
        yield
        return
    previous = {s: signal.getsignal(s) for s in _SIGNALS}
    _state.update(deferring=True, requested=False)
    for s in _SIGNALS:
        signal.signal(s, _request_stop)
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        pending = _state["requested"]
        _state.update(deferring=False, requested=False)
    if pending:
        raise KeyboardInterrupt
