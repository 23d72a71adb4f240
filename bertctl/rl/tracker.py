"""Following a training run from SB3's callback: progress, learning curve, heartbeats, checkpoints.

The tracker writes the run's row (``bertctl.rl.run_table.record_progress``) at every checkpoint and at
least every ``HEARTBEAT_EVERY_S`` (the heartbeat that tells a live run from a dead one). A
checkpoint is ``model-<step>.zip`` and ``replay_buffer-<step>.pkl`` in the run folder, each
written atomically (``bertctl.rl.checkpoint``); the row pointing at them is the commit point,
after which the older pair is deleted, and the run folder's ``config.json`` names the new pair
(``bertctl.rl.run_folder``).
Ctrl-C or SIGTERM asks for a stop at the next environment step (``stop_on_signals``). Each
finished training episode's ``bertctl/...`` scalars (``bertctl.rl.episode_scalars``) go to
TensorBoard through SB3's logger.
"""

from __future__ import annotations

import contextlib
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import sqlalchemy as sa

from bertctl.rl.checkpoint import remove_stale_checkpoints, save_checkpoint
from bertctl.rl.episode_scalars import episode_scalars
from bertctl.rl.run_folder import write_folder_config
from bertctl.rl.run_table import fetch_run, record_progress

__all__ = [
    "CURVE_EVERY_STEPS",
    "HEARTBEAT_EVERY_S",
    "Tracker",
    "beating",
    "stop_on_signals",
]

CURVE_EVERY_STEPS = 1_000  # at most; short runs take a point every 1/50 of their steps
HEARTBEAT_EVERY_S = 30.0
ProgressCallback = Callable[[int, int, float | None], None]


class Tracker:
    """Follows training from SB3's callback: learning curve, heartbeats, checkpoints, progress.

    Args:
        engine: the study database, where the run's row is.
        run_id: the run.
        run_dir: its folder (checkpoints).
        checkpoint_every: steps between checkpoints.
        target: the run's steps in total.
        wall_before_s: the wall time of the run's earlier segments.
        on_progress: called as ``on_progress(steps_done, steps_target, recent_return)``.
        checkpoint_step: the step of the run's checkpoint when this segment starts.

    Attributes:
        stored_steps: the steps whose transitions SB3 stores: ``_on_step`` returned True for
            them (a step stopped from ``_on_step`` is counted by SB3 but never stored).
        checkpoint_step: the newest consistent checkpoint's step.
        stop_requested: a first Ctrl-C or SIGTERM came; training stops at the next env step.
        hard_stop: a second one came and stopped training at once, perhaps inside a gradient
            step or a buffer write: the model in memory is not a consistent checkpoint.
    """

    def __init__(
        self,
        engine: sa.Engine,
        run_id: int,
        run_dir: Path,
        checkpoint_every: int,
        target: int,
        wall_before_s: float,
        on_progress: ProgressCallback | None,
        checkpoint_step: int = 0,
    ) -> None:
        self.engine, self.run_id, self.run_dir = engine, run_id, run_dir
        self.checkpoint_every, self.target = checkpoint_every, target
        self.curve_every = max(1, min(CURVE_EVERY_STEPS, target // 50))
        self.on_progress = on_progress
        self.returns: deque[float] = deque(maxlen=10)
        self.lengths: deque[int] = deque(maxlen=10)
        self.curve: list[list[float]] = []
        self.start = time.perf_counter()
        self.wall_before_s = wall_before_s
        self.last_beat = time.perf_counter()
        self.last_progress = 0.0
        self.checkpoint_due = False
        self.stop_requested = False
        self.hard_stop = False
        self.stored_steps = checkpoint_step
        self.checkpoint_step = checkpoint_step

    @property
    def wall_s(self) -> float:
        """The run's wall time so far, its earlier segments included."""
        return self.wall_before_s + time.perf_counter() - self.start

    def callback(self) -> Any:
        """SB3's callback that feeds this tracker (and stops learning when a stop is requested)."""
        from stable_baselines3.common.callbacks import BaseCallback

        tracker = self

        class _Callback(BaseCallback):
            def _on_step(self) -> bool:
                infos = self.locals.get("infos", [])
                tracker.on_step(self.model, self.num_timesteps, infos)
                self._log_episodes(infos)
                if tracker.stop_requested:
                    return False  # SB3 returns before it stores this step's transition
                tracker.stored_steps = self.num_timesteps
                return True

            def _log_episodes(self, infos: list[dict[str, Any]]) -> None:
                # one point per finished episode, in SB3's own event files (dumped at once:
                # SB3 dumps only every few episodes, and a record is overwritten until then)
                for info in infos:
                    scalars = episode_scalars(info)
                    for tag, value in scalars.items():
                        self.logger.record(tag, value)
                    if scalars:
                        self.logger.dump(self.num_timesteps)

            def _on_rollout_start(self) -> None:
                # Here (the start of the next rollout) every transition up to num_timesteps is
                # in the replay buffer and the gradient steps on it are done: a checkpoint then
                # holds exactly its steps (in _on_step the last transition is not stored yet).
                tracker.on_rollout_start(self.model, self.num_timesteps)

        return _Callback()

    def recent_return(self) -> float | None:
        """The mean return of the last 10 training episodes (None before the first ends)."""
        return sum(self.returns) / len(self.returns) if self.returns else None

    def on_step(self, model: Any, steps: int, infos: list[dict[str, Any]]) -> None:
        """One environment step: episodes that ended, curve points, heartbeats, progress."""
        for info in infos:
            episode = info.get("episode")
            if episode is not None:
                self.returns.append(float(episode["r"]))
                self.lengths.append(int(episode["l"]))
        if steps % self.curve_every == 0 and self.returns:
            mean_length = sum(self.lengths) / len(self.lengths)
            self.curve.append([steps, self.recent_return(), mean_length, round(self.wall_s, 2)])
        if steps % self.checkpoint_every == 0 and steps < self.target:
            self.checkpoint_due = True
        elif time.perf_counter() - self.last_beat > HEARTBEAT_EVERY_S:
            self.update(steps=steps)
        now = time.perf_counter()
        if self.on_progress is not None and (now - self.last_progress > 0.5 or steps == self.target):
            self.last_progress = now
            self.on_progress(steps, self.target, self.recent_return())

    def on_rollout_start(self, model: Any, steps: int) -> None:
        """Take the checkpoint that came due in the last rollout."""
        if self.checkpoint_due:
            self.checkpoint_due = False
            self.checkpoint(model, steps)

    def checkpoint(self, model: Any, steps: int) -> None:
        """Save model and buffer at ``steps`` (== model.num_timesteps), commit the row, then
        name the pair in ``config.json`` and delete the older one."""
        model_path, buffer_path = save_checkpoint(model, self.run_dir)
        self.update(steps=steps, checkpoint_step=steps, model_path=str(model_path), replay_buffer_path=str(buffer_path))
        self.checkpoint_step = steps  # the row is the commit point
        write_folder_config(fetch_run(self.engine, self.run_id))
        remove_stale_checkpoints(self.run_dir, {model_path, buffer_path})

    def update(self, **values: Any) -> None:
        """Write the row's progress (and ``values``) and refresh its heartbeat."""
        record_progress(self.engine, self.run_id, self.curve, self.wall_s, **values)
        self.curve = []
        self.last_beat = time.perf_counter()


@contextlib.contextmanager
def stop_on_signals(tracker: Tracker) -> Iterator[None]:
    """Ctrl-C or SIGTERM asks training to stop at the next environment step (never inside a
    gradient step, so the checkpoint is a consistent network); a second one stops at once, and
    then nothing is saved (``Tracker.hard_stop``): the run resumes from its last checkpoint."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def request_stop(signum: int, frame: object) -> None:
        if tracker.stop_requested:
            tracker.hard_stop = True
            raise KeyboardInterrupt
        tracker.stop_requested = True

    previous = {sig: signal.signal(sig, request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def beating(tracker: Tracker, on_episode: Callable[[int, int], None] | None) -> Callable[[int, int], None]:
    """An episode callback that also refreshes the run's heartbeat."""

    def beat(done: int, total: int) -> None:
        tracker.update()
        if on_episode is not None:
            on_episode(done, total)

    return beat
