"""``bertctl train-residual`` and ``train-scratch``: TQC with gSDE, every run a row of the study.

A run trains in the study it belongs to, so that its evaluation episodes sit beside the CPG's
(``bertctl_episodes``) and the report can compare them. Its artefacts live in a run folder
beside the database (``bertctl.rl.run_table.run_folder``): ``model-<step>.zip`` and
``replay_buffer-<step>.pkl`` (the last checkpoint, each written atomically), ``config.json``
and ``tb/`` (TensorBoard). A checkpoint is taken every ``checkpoint_every`` steps and on
Ctrl-C/SIGTERM; ``resume`` continues an interrupted run from its last checkpoint with its
replay buffer, and one stopped before its first checkpoint (step 0) from step 0, as it started.
Every run ends with E episodes of the deterministic policy (``evaluate_run``);
once they are stored the run is finished, and its replay buffer is deleted unless the request
said ``keep_replay_buffer`` (an interrupted run always keeps its own: its resume needs it).

``train`` runs a learn phase, then a final-evaluation phase. The parts: ``bertctl.rl.run_table``
(the rows), ``bertctl.rl.run_config`` (what a new run is made of), ``bertctl.rl.run_setup`` (env
and TQC model), ``bertctl.rl.tracker`` (progress and checkpoints while learning) and
``bertctl.rl.policy_eval`` (evaluating a policy); ``bertctl.rl.run_folder`` keeps the run folder's
``config.json``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import sqlalchemy as sa

from bertctl.errors import ConfigError, InterruptError, StudyError
from bertctl.rl.episode_scalars import EpisodeMeasure
from bertctl.rl.learners import device_used, limit_cpu_threads
from bertctl.rl.policy_eval import RunEvaluation, evaluate_run, evaluate_stored_run, top_up_evaluation
from bertctl.rl.presets import get_preset
from bertctl.rl.run_config import check_run_model, new_run, study_for
from bertctl.rl.run_folder import drop_replay_buffer
from bertctl.rl.run_setup import make_env, make_learner
from bertctl.rl.run_table import (
    RlRun,
    add_segment,
    claim_for_resume,
    fetch_run,
    find_run,
    finish_run,
    get_run,
    list_runs,
    opened_run_storage,
    reap_dead_runs,
)
from bertctl.rl.tracker import Tracker, beating, stop_on_signals
from bertctl.rl.train_request import KINDS, MAX_STEPS, TrainRequest
from bertctl.study.storage import display_url, resolve_storage_url, session_scope

if TYPE_CHECKING:
    from optuna.storages import RDBStorage

# KINDS, MAX_STEPS, TrainRequest (bertctl.rl.train_request), RunEvaluation, evaluate_run,
# evaluate_stored_run (bertctl.rl.policy_eval), find_run, list_runs (bertctl.rl.run_table) and make_env
# (bertctl.rl.run_setup) are re-exported here until every caller imports them from bertctl.rl.
__all__ = [
    "KINDS",
    "MAX_STEPS",
    "RunEvaluation",
    "TrainRequest",
    "TrainResult",
    "check_device",
    "evaluate_run",
    "evaluate_stored_run",
    "find_run",
    "list_runs",
    "make_env",
    "train",
]

ProgressCallback = Callable[[int, int, float | None], None]
EpisodeCallback = Callable[[int, int], None]


@dataclass
class TrainResult:
    """How a run ended."""

    run_id: int
    study: str
    storage: str
    status: str
    steps_done: int
    steps_target: int
    wall_s: float
    steps_per_s: float
    run_dir: str
    evaluation: RunEvaluation | None
    reaped_runs: list[int]
    device: str | None = None  # where its gradient steps ran (its newest segment's, learners.device_used)

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able data."""
        data = asdict(self)
        data["run"] = f"run-{self.run_id}"
        data["evaluation"] = self.evaluation.summary() if self.evaluation else None
        return data


def train(
    request: TrainRequest,
    on_progress: ProgressCallback | None = None,
    on_episode: EpisodeCallback | None = None,
) -> TrainResult:
    """Train (or resume) one RL run, then evaluate its deterministic policy.

    Args:
        request: the validated request.
        on_progress: called as ``on_progress(steps_done, steps_target, recent_return)``.
        on_episode: called as ``on_episode(done, total)`` after each evaluation episode.

    Raises:
        StorageError, StudyError, ConfigError: bad input; nothing is written (a resumed run
            whose checkpoint is missing or broken stays interrupted, its error noted).
        InterruptError: Ctrl-C or SIGTERM; a checkpoint was saved and the run is interrupted.
    """
    check_device(request.device)
    url = resolve_storage_url(request.storage, must_exist=True)
    with opened_run_storage(url) as storage:
        with session_scope(storage.engine) as session:
            reaped = reap_dead_runs(session)
        run = _run_to_train(storage, url, request)
        if request.torch_threads:
            limit_cpu_threads(request.torch_threads)
        checkpoint_every = run.config["checkpoint_every"]
        tracker = Tracker(
            storage.engine, run.id, Path(run.run_dir), checkpoint_every, run.steps_target, run.wall_s, on_progress,
            run.checkpoint_step,
        )  # fmt: skip
        start_step = _learn(storage.engine, run, request.resume is not None, tracker)
        evaluation = _final_evaluation(storage.engine, run.id, tracker, on_episode)
        finish_run(storage.engine, run.id, "finished", None)
        if not (request.keep_replay_buffer or run.config.get("keep_replay_buffer", False)):
            drop_replay_buffer(storage.engine, run.id)
        final = fetch_run(storage.engine, run.id)
    trained_s = max(final.wall_s - run.wall_s, 1e-9)
    return TrainResult(
        run_id=run.id,
        study=final.study_name,
        storage=display_url(url),
        status=final.status,
        steps_done=final.steps_done,
        steps_target=final.steps_target,
        wall_s=final.wall_s,
        steps_per_s=(final.steps_done - start_step) / trained_s,
        run_dir=final.run_dir,
        evaluation=evaluation,
        reaped_runs=reaped,
        device=final.segments[-1].get("device") if final.segments else None,
    )


def _run_to_train(storage: RDBStorage, url: str, request: TrainRequest) -> RlRun:
    """The run ``request`` trains: the interrupted one it resumes (on its own robot model, which
    ``--model`` must name if given), else a new one."""
    if request.resume is not None:
        if request.model is not None:
            with session_scope(storage.engine) as session:
                run = get_run(session, request.resume)
                session.expunge(run)
            check_run_model(run, request.model, request.engine)
        return claim_for_resume(storage.engine, request.resume)
    study = study_for(storage, request)
    return fetch_run(storage.engine, new_run(storage.engine, url, request, study))


def check_device(device: str) -> None:
    """``auto``, ``cpu`` or an available ``cuda[:N]``; anything else is bad input.

    Raises:
        ConfigError: an unknown or unavailable device.
    """
    if device in ("auto", "cpu"):
        return
    if device != "cuda" and not (device.startswith("cuda:") and device[5:].isdigit()):
        raise ConfigError(f"--device must be auto, cpu or cuda[:N], got {device!r}")
    import torch

    if not torch.cuda.is_available():
        raise ConfigError(f"--device {device}: torch sees no CUDA GPU here (this torch is {torch.__version__})")


# -- the two phases of a run --------------------------------------------------------------


def _learn(engine: sa.Engine, run: RlRun, resume: bool, tracker: Tracker) -> int:
    """The learn phase: train the run up to its target, checkpointing as it goes; returns the
    step this segment started from.

    Raises:
        InterruptError: Ctrl-C or SIGTERM; a checkpoint was saved and the run is interrupted.
        StudyError: a resumed run's checkpoint is missing or broken; the run stays interrupted.
    """
    from stable_baselines3.common.monitor import Monitor

    preset = get_preset(run.preset)
    # a run stopped before its first checkpoint resumes as it started: a new learner from step 0
    from_checkpoint = resume and run.checkpoint_step > 0
    start_step = run.checkpoint_step if resume else 0
    model = None
    env = None
    try:
        env = Monitor(EpisodeMeasure(make_env(run, training=True)))
        if run.checkpoint_step < run.steps_target:
            model = make_learner(run, env, preset, run.config.get("device", "auto"), from_checkpoint)
            start_step = model.num_timesteps
            add_segment(engine, run.id, start_step, model.replay_buffer.size(), resume, device_used(model))
            with stop_on_signals(tracker):
                model.learn(
                    total_timesteps=run.steps_target - start_step,  # SB3 adds num_timesteps back
                    callback=tracker.callback(),
                    reset_num_timesteps=not from_checkpoint,
                    tb_log_name="tqc",
                )
            if tracker.stop_requested:
                raise KeyboardInterrupt
            tracker.checkpoint(model, model.num_timesteps)
    except KeyboardInterrupt:
        steps = _checkpoint_on_stop(model, start_step, tracker)
        finish_run(engine, run.id, "interrupted", f"interrupted at step {steps}")
        raise InterruptError(_interrupted_message(run.id, steps)) from None
    except StudyError as exc:
        # the resumed checkpoint cannot be loaded (make_learner): nothing ran, the files are
        # as they were, and once they are restored the run resumes
        finish_run(engine, run.id, "interrupted", str(exc))
        raise
    except Exception as exc:
        finish_run(engine, run.id, "failed", f"{type(exc).__name__}: {exc}")
        raise
    finally:
        if env is not None:
            env.close()
    return start_step


def _interrupted_message(run_id: int, steps: int) -> str:
    """What a stopped run says: where it stands and how to resume it (from step 0 before its
    first checkpoint)."""
    if steps == 0:
        return (
            f"training interrupted at step 0, before its first checkpoint; resume with --resume {run_id}, "
            "which starts it again from step 0"
        )
    return f"training interrupted at step {steps}; resume with --resume {run_id}"


def _checkpoint_on_stop(model: Any, start_step: int, tracker: Tracker) -> int:
    """Save what a stopped segment learned (if anything); returns the run's step now.

    A first signal stops at an env step, outside any gradient step: the model is consistent
    with the transitions stored (``Tracker.stored_steps``; SB3 counts a step stopped from the
    callback but does not store it). A second signal may have cut a gradient step or a buffer
    write, so nothing is saved and the newest checkpoint (and its files) stay the run's."""
    if tracker.hard_stop:
        tracker.update(steps=tracker.checkpoint_step)
        return tracker.checkpoint_step
    if model is None or model.num_timesteps <= start_step:
        return start_step
    model.num_timesteps = min(model.num_timesteps, tracker.stored_steps)
    if model.num_timesteps <= tracker.checkpoint_step:
        return tracker.checkpoint_step
    tracker.checkpoint(model, model.num_timesteps)
    return model.num_timesteps


def _final_evaluation(
    engine: sa.Engine, run_id: int, tracker: Tracker, on_episode: EpisodeCallback | None
) -> RunEvaluation | None:
    """The final-evaluation phase: the trained policy's episodes (a resumed run's topped up).

    Raises:
        InterruptError: Ctrl-C or SIGTERM; the run is interrupted and its resume evaluates.
    """
    try:
        run = fetch_run(engine, run_id)
        config = run.config
        return top_up_evaluation(engine, run, config["eval_episodes"], config["pushes"], beating(tracker, on_episode))
    except KeyboardInterrupt:
        finish_run(engine, run_id, "interrupted", "interrupted in its final evaluation")
        raise InterruptError(
            f"run {run_id} trained but its evaluation was interrupted; resume with --resume {run_id}"
        ) from None
    except Exception as exc:
        finish_run(engine, run_id, "failed", f"evaluation: {type(exc).__name__}: {exc}")
        raise
