"""One seed of a seed group in a process of its own: ``python -m bertctl.rl.seed_worker FD``.

It reads ``{"request": TrainRequest fields, "group": the seed group's record}`` as JSON on stdin,
trains the run (``bertctl.rl.training.train``) inside ``seed_group``, and writes its events to
the descriptor ``FD``, one JSON object a line: ``progress`` (steps, target, recent_return),
``episode`` (done, total), then ``result`` (``TrainResult.as_dict``) or ``error`` (message and
exit status, as the CLI would exit). Its exit status is the same. SIGTERM stops it as Ctrl-C
does: during training, at the next environment step with a checkpoint; before, at once.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import traceback
from typing import Any

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Train the seed read from stdin, reporting on the descriptor named by ``argv[0]``."""
    signal.signal(signal.SIGTERM, signal.default_int_handler)  # training installs its own handler
    args = sys.argv[1:] if argv is None else argv
    events = os.fdopen(int(args[0]), "w", encoding="utf-8", buffering=1)

    def emit(**event: Any) -> None:
        with contextlib.suppress(OSError):  # the parent is gone: the seed trains on, its row says how it ends
            events.write(json.dumps(event) + "\n")

    try:
        return _train(emit)
    finally:
        with contextlib.suppress(OSError):
            events.close()


def _train(emit: Any) -> int:
    from bertctl.errors import BertctlError

    try:
        from bertctl.rl.run_table import seed_group
        from bertctl.rl.seed_runner import request_from_record
        from bertctl.rl.training import train

        job = json.loads(sys.stdin.read())
        request = request_from_record(job["request"])
        with seed_group(job["group"]):
            result = train(
                request,
                lambda steps, target, recent: emit(event="progress", steps=steps, target=target, recent_return=recent),
                lambda done, total: emit(event="episode", done=done, total=total),
            )
    except BertctlError as exc:
        emit(event="error", error=str(exc), exit_code=exc.exit_code)
        return exc.exit_code
    except KeyboardInterrupt:
        emit(event="error", error="stopped before its training began", exit_code=130)
        return 130
    except Exception as exc:
        traceback.print_exc()
        emit(event="error", error=f"{type(exc).__name__}: {exc}", exit_code=1)
        return 1
    emit(event="result", result=result.as_dict())
    return 0


if __name__ == "__main__":
    sys.exit(main())
