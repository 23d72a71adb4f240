"""``bertctl train-residual`` and ``train-scratch``: TQC with gSDE, every run a row of the study.

A run trains in the study it belongs to, so that its evaluation episodes sit beside the CPG's
(``bertctl_episodes``) and the report can compare them. Its artefacts live in a run folder
beside the database (``rl_runs.run_folder``): ``model.zip`` and ``replay_buffer.pkl`` (the last
checkpoint, each written atomically), ``config.json`` and ``tb/`` (TensorBoard). A checkpoint
is taken every ``checkpoint_every`` steps and on Ctrl-C/SIGTERM; ``resume`` continues an
interrupted run from its last checkpoint with its replay buffer. Every run ends with E episodes
of the deterministic policy (``evaluate_run``).
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import os
import signal
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from bertctl import __version__
from bertctl.core.atomic_file import atomic_write
from bertctl.core.config import GaitConfig, load_gait
from bertctl.core.cpg import CpgParams
from bertctl.core.push import PushSettings
from bertctl.errors import ConfigError, InterruptError, StudyError
from bertctl.rl.presets import RlPreset, get_preset
from bertctl.rl.runs import RlRun, get_run, reap_dead_runs, run_folder
from bertctl.robot.trial import TrialResult, TrialSettings
from bertctl.study.storage import close_storage, display_url, open_storage, resolve_storage_url, session_scope
from bertctl.study.tables import (
    CONDITION_NOMINAL,
    CONDITION_PUSH,
    LABEL_CPG_RL_HAND_TUNED,
    LABEL_CPG_RL_OPTIMIZED,
    LABEL_RL_SCRATCH,
    create_tables,
    next_episode_index,
)

__all__ = [
    "KINDS",
    "MAX_STEPS",
    "RunEvaluation",
    "TrainRequest",
    "TrainResult",
    "evaluate_run",
    "evaluate_stored_run",
    "find_run",
    "list_runs",
    "train",
]

KINDS = ("residual", "scratch")
MAX_STEPS = 100_000_000
CURVE_EVERY_STEPS = 1_000  # at most; short runs take a point every 1/50 of their steps
HEARTBEAT_EVERY_S = 30.0


@dataclass(frozen=True)
class TrainRequest:
    """What ``train-residual`` (kind ``residual``) or ``train-scratch`` (``scratch``) was asked.

    Attributes:
        cpg: residual runs: ``best`` (the most reliable candidate of evaluate), ``hand-tuned``,
            or a trial number.
        gait: scratch runs: the gait (its study is the gait's name unless ``study`` is given).
        steps: environment steps in total (a resumed run keeps its own target).
        checkpoint_every: steps between checkpoints (model and replay buffer).
        control_hz: the policy's rate in training and evaluation.
        pushes: lateral pushes in training and in the final evaluation.
        resume: continue this interrupted run instead of starting one.
        torch_threads: torch's CPU threads (default: torch's choice).
    """

    kind: str = "residual"
    study: str | None = None
    storage: str | None = None
    cpg: str = "best"
    gait: str | None = None
    steps: int = 100_000
    seed: int = 0
    preset: str | None = None
    eval_episodes: int = 5
    checkpoint_every: int = 10_000
    control_hz: float = 30.0
    residual_scale_m: float = 0.02
    pushes: bool = False
    resume: int | None = None
    torch_threads: int | None = None
    device: str = "auto"
    command_line: str = ""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ConfigError(f"unknown run kind {self.kind!r}; known: {', '.join(KINDS)}")
        if not 1 <= self.steps <= MAX_STEPS:
            raise ConfigError(f"--steps must be in [1, {MAX_STEPS}], got {self.steps}")
        if not 0 <= self.seed <= 2**31 - 1:
            raise ConfigError(f"--seed must be in [0, 2^31 - 1], got {self.seed}")
        if not 0 <= self.eval_episodes <= 1000:
            raise ConfigError(f"--eval-episodes must be in [0, 1000], got {self.eval_episodes}")
        if self.checkpoint_every < 1:
            raise ConfigError(f"--checkpoint-every must be at least 1, got {self.checkpoint_every}")
        if not 1.0 <= self.control_hz <= 200.0:
            raise ConfigError(f"--control-hz must be in [1, 200], got {self.control_hz}")
        if not 0 < self.residual_scale_m <= 0.05:
            raise ConfigError(f"--residual-scale must be in (0, 0.05] m, got {self.residual_scale_m}")
        if self.torch_threads is not None and self.torch_threads < 1:
            raise ConfigError(f"--torch-threads must be at least 1, got {self.torch_threads}")
        if self.cpg not in ("best", "hand-tuned") and not self.cpg.isdigit():
            raise ConfigError(f"--cpg must be best, hand-tuned or a trial number, got {self.cpg!r}")
        get_preset(self.preset_name)

    @property
    def preset_name(self) -> str:
        """The preset: as given, else ``zoo`` for residual runs and ``scratch`` for scratch runs."""
        return self.preset or ("zoo" if self.kind == "residual" else "scratch")


@dataclass
class RunEvaluation:
    """The deterministic policy's episodes of one evaluation."""

    run: str
    condition: str
    episodes: list[dict[str, Any]]

    def summary(self) -> dict[str, Any]:
        """Means over the episodes (speed, reward, R) and the falls."""
        from bertctl.core.stats import bootstrap_mean

        def estimate(key: str) -> dict[str, Any]:
            values = [e[key] for e in self.episodes if e[key] is not None and e[key] == e[key]]
            return bootstrap_mean(values).as_dict()

        return {
            "run": self.run,
            "condition": self.condition,
            "episodes": len(self.episodes),
            "speed_mps": estimate("speed_mps"),
            "reward": estimate("reward"),
            "mean_ratio": estimate("mean_ratio"),
            "angular_velocity_cost": estimate("angular_velocity_cost"),
            "falls": sum(e["fell"] for e in self.episodes),
        }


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

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able data."""
        data = asdict(self)
        data["run"] = f"run-{self.run_id}"
        data["evaluation"] = self.evaluation.summary() if self.evaluation else None
        return data


# -- the CPG a run sits on ----------------------------------------------------------------


def _cpg_choice(study: Any, gait: GaitConfig, choice: str) -> tuple[str, CpgParams, int | None, str]:
    """(candidate, params, trial number, episode label) of the CPG named by ``--cpg``."""
    from optuna.trial import TrialState

    from bertctl.study.episodes import HAND_TUNED, OPTIMIZED_ATTR

    optimized = study.user_attrs.get(OPTIMIZED_ATTR)
    if choice == "hand-tuned":
        return HAND_TUNED, gait.hand_tuned, None, LABEL_CPG_RL_HAND_TUNED
    if choice == "best":
        if not optimized:
            raise StudyError(
                f"study {study.study_name!r} has no evaluated candidates; run bertctl evaluate first "
                "(or choose --cpg hand-tuned or --cpg TRIAL)"
            )
        params = CpgParams.from_mapping({**gait.hand_tuned.as_dict(), **optimized["params"]})
        return optimized["candidate"], params, optimized.get("trial_number"), LABEL_CPG_RL_OPTIMIZED
    number = int(choice)
    trials = {t.number: t for t in study.get_trials(deepcopy=False)}
    trial = trials.get(number)
    if trial is None or trial.state != TrialState.COMPLETE:
        raise StudyError(f"study {study.study_name!r} has no finished trial {number}")
    params = CpgParams.from_mapping({**gait.hand_tuned.as_dict(), **trial.user_attrs.get("all_params", trial.params)})
    name = f"trial-{number}"
    is_optimized = optimized is not None and optimized.get("candidate") == name
    return name, params, number, LABEL_CPG_RL_OPTIMIZED if is_optimized else f"cpg+rl-{name}"


# -- environments and the learner ----------------------------------------------------------


def make_env(run: RlRun, *, push: bool | None = None) -> Any:
    """The run's environment, as it trained (``push`` overrides whether episodes are pushed)."""
    from bertctl.rl.env import ResidualCpgEnv

    config = run.config
    gait = load_gait(run.gait)
    params = CpgParams.from_mapping(json.loads(run.cpg_params_json)) if run.cpg_params_json else None
    pushes = config["pushes"] if push is None else push
    scale = config["residual_scale_m"]
    return ResidualCpgEnv(
        gait,
        params=params,
        control_hz=config["control_hz"],
        residual_scale_m=(scale, scale),
        cpg=run.kind == "residual",
        push=PushSettings() if pushes else None,
        settings=TrialSettings(),
    )


def _learner(run: RlRun, env: Any, preset: RlPreset, device: str, resume: bool) -> Any:
    from sb3_contrib import TQC

    tb = run.tensorboard_dir
    if resume:
        model = TQC.load(run.model_path, env=env, device=device, tensorboard_log=tb)
        model.load_replay_buffer(run.replay_buffer_path)
        return model
    model = TQC("MlpPolicy", env, seed=run.seed, device=device, tensorboard_log=tb, verbose=0, **preset.tqc_kwargs())
    if preset.zero_init_policy:
        _zero_policy_output(model)
    return model


def _zero_policy_output(model: Any) -> None:
    """Zero the actor's output layer: the first policy adds no residual (the CPG alone)."""
    import torch

    mu = model.actor.mu
    layer = mu[0] if isinstance(mu, torch.nn.Sequential) else mu
    with torch.no_grad():
        layer.weight.zero_()
        layer.bias.zero_()


def _save_checkpoint(model: Any, run_dir: Path) -> tuple[Path, Path]:
    """Write ``model-<step>.zip`` and ``replay_buffer-<step>.pkl`` (each atomically). The row
    pointing at them is the commit point: until it is updated, the previous pair stays the
    checkpoint, so a crash in between never pairs a model with another step's buffer."""
    step = model.num_timesteps
    model_path = atomic_write(run_dir / f"model-{step}.zip", model.save)
    buffer_path = atomic_write(run_dir / f"replay_buffer-{step}.pkl", model.save_replay_buffer)
    return model_path, buffer_path


def _remove_stale_checkpoints(run_dir: Path, keep: set[Path]) -> None:
    """Delete the checkpoint files the row no longer points at."""
    for pattern in ("model-*.zip", "replay_buffer-*.pkl"):
        for path in run_dir.glob(pattern):
            if path not in keep:
                with contextlib.suppress(FileNotFoundError):
                    path.unlink()


class _Tracker:
    """Follows training from SB3's callback: learning curve, heartbeats, checkpoints, progress."""

    def __init__(
        self,
        engine: Any,
        run_id: int,
        run_dir: Path,
        checkpoint_every: int,
        target: int,
        wall_before_s: float,
        on_progress: Callable[[int, int, float | None], None] | None,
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

    @property
    def wall_s(self) -> float:
        return self.wall_before_s + time.perf_counter() - self.start

    def callback(self) -> Any:
        from stable_baselines3.common.callbacks import BaseCallback

        tracker = self

        class _Callback(BaseCallback):
            def _on_step(self) -> bool:
                tracker.on_step(self.model, self.num_timesteps, self.locals.get("infos", []))
                return not tracker.stop_requested

            def _on_rollout_start(self) -> None:
                # Here (the start of the next rollout) every transition up to num_timesteps is
                # in the replay buffer and the gradient steps on it are done: a checkpoint then
                # holds exactly its steps (in _on_step the last transition is not stored yet).
                tracker.on_rollout_start(self.model, self.num_timesteps)

        return _Callback()

    def recent_return(self) -> float | None:
        return sum(self.returns) / len(self.returns) if self.returns else None

    def on_step(self, model: Any, steps: int, infos: list[dict[str, Any]]) -> None:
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
        if self.checkpoint_due:
            self.checkpoint_due = False
            self.checkpoint(model, steps)

    def checkpoint(self, model: Any, steps: int) -> None:
        """Save model and buffer at ``steps`` (== model.num_timesteps), then commit the row."""
        model_path, buffer_path = _save_checkpoint(model, self.run_dir)
        self.update(steps=steps, checkpoint_step=steps, model_path=str(model_path), replay_buffer_path=str(buffer_path))
        _remove_stale_checkpoints(self.run_dir, {model_path, buffer_path})

    def update(self, **values: Any) -> None:
        """Write the row's progress (and ``values``) and refresh its heartbeat."""
        with session_scope(self.engine) as session:
            run = session.get(RlRun, self.run_id)
            if "steps" in values:
                run.steps_done = values.pop("steps")
            for key, value in values.items():
                setattr(run, key, value)
            run.curve_json = json.dumps([*json.loads(run.curve_json), *self.curve])
            run.wall_s = self.wall_s
            run.heartbeat_at = dt.datetime.now(dt.UTC)
        self.curve = []
        self.last_beat = time.perf_counter()


# -- train ----------------------------------------------------------------------------------


def _open(request_storage: str | None) -> tuple[str, Any]:
    url = resolve_storage_url(request_storage, must_exist=True)
    storage = open_storage(url, heartbeat=False, create=False)
    create_tables(storage.engine)
    return url, storage


def _study_for(storage: Any, request: TrainRequest) -> Any:
    from bertctl.study.optuna_study import GAIT_ATTR, load_existing_study, pick_study

    if request.kind == "scratch":
        gait = load_gait(request.gait or "")
        name = request.study or gait.name
        study = load_existing_study(storage, name)
        if study.user_attrs.get(GAIT_ATTR) != gait.name:
            raise StudyError(f"study {name!r} is not a {gait.name} study")
        return study
    study = load_existing_study(storage, pick_study(storage, request.study))
    if study.user_attrs.get(GAIT_ATTR) is None:
        raise StudyError(f"study {study.study_name!r} was not made by bertctl optimize")
    return study


def _new_run(storage: Any, url: str, request: TrainRequest, study: Any) -> int:
    from bertctl.robot.factory import robot_description
    from bertctl.study.optuna_study import GAIT_ATTR

    gait = load_gait(study.user_attrs[GAIT_ATTR])
    if request.kind == "residual":
        candidate, params, trial_number, label = _cpg_choice(study, gait, request.cpg)
        params_json: str | None = json.dumps(params.as_dict())
    else:
        candidate, params_json, trial_number, label = None, None, None, LABEL_RL_SCRATCH
    preset = get_preset(request.preset_name)
    config = {
        "kind": request.kind,
        "preset": preset.as_dict(),
        "steps": request.steps,
        "seed": request.seed,
        "control_hz": request.control_hz,
        "residual_scale_m": request.residual_scale_m,
        "pushes": request.pushes,
        "push": asdict(PushSettings()) if request.pushes else None,
        "eval_episodes": request.eval_episodes,
        "checkpoint_every": request.checkpoint_every,
        "cpg_trial_number": trial_number,
        "cpg_choice": request.cpg,
        "robot": robot_description(),
        "command_line": request.command_line,
        "device": request.device,
        "versions": _versions(),
    }
    now = dt.datetime.now(dt.UTC)
    with session_scope(storage.engine) as session:
        run = RlRun(
            study_name=study.study_name,
            kind=request.kind,
            gait=gait.name,
            label=label,
            cpg_candidate=candidate,
            cpg_params_json=params_json,
            preset=preset.name,
            config_json=json.dumps(config),
            seed=request.seed,
            status="running",
            steps_target=request.steps,
            run_dir="",
            host=socket.gethostname(),
            pid=os.getpid(),
            heartbeat_at=now,
            bertctl_version=__version__,
            created_at=now,
        )
        session.add(run)
        session.flush()
        folder = run_folder(url, run.id)
        run.run_dir = str(folder)
        run.tensorboard_dir = str(folder / "tb")
        run_id = run.id
    try:
        folder.mkdir(parents=True, exist_ok=True)
        atomic_write(folder / "config.json", lambda h: h.write(json.dumps(config, indent=2).encode()))
    except OSError as exc:
        with session_scope(storage.engine) as session:
            row = session.get(RlRun, run_id)
            row.status, row.error = "failed", f"cannot create the run folder: {exc}"
        raise ConfigError(f"cannot create the run folder {folder}: {exc.strerror or exc}") from None
    return run_id


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    found = {"bertctl": __version__}
    for package in ("torch", "stable-baselines3", "sb3-contrib", "gymnasium", "pybullet", "optuna"):
        try:
            found[package] = version(package)
        except PackageNotFoundError:
            found[package] = "missing"
    return found


def _claim_for_resume(storage: Any, run_id: int) -> RlRun:
    """Take over an interrupted run: it must exist, be interrupted and have a checkpoint. The
    claim is one conditional UPDATE, so two resumes of one run cannot both win."""
    import sqlalchemy as sa

    with session_scope(storage.engine) as session:
        run = get_run(session, run_id)
        if run.status == "running":
            raise StudyError(f"run {run_id} is running (pid {run.pid} on {run.host}); it cannot be resumed twice")
        if run.status == "finished":
            raise StudyError(f"run {run_id} has finished; nothing to resume (bertctl evaluate --run {run_id})")
        if not run.model_path or run.checkpoint_step == 0:
            raise StudyError(f"run {run_id} has no checkpoint to resume from; start a new run")
        status = run.status
        # what the dead process logged after its last checkpoint is replayed by the resume
        curve = [p for p in run.curve if p[0] <= run.checkpoint_step]
    with session_scope(storage.engine) as session:
        claimed = session.execute(
            sa.update(RlRun)
            .where(RlRun.id == run_id, RlRun.status == status)
            .values(
                status="running",
                error=None,
                host=socket.gethostname(),
                pid=os.getpid(),
                heartbeat_at=dt.datetime.now(dt.UTC),
                steps_done=RlRun.checkpoint_step,
                curve_json=json.dumps(curve),
            )
        ).rowcount
    if claimed != 1:
        raise StudyError(f"run {run_id} was just taken over by another process")
    with session_scope(storage.engine) as session:
        run = get_run(session, run_id)
        session.expunge(run)
        return run


def train(
    request: TrainRequest,
    on_progress: Callable[[int, int, float | None], None] | None = None,
    on_episode: Callable[[int, int], None] | None = None,
) -> TrainResult:
    """Train (or resume) one RL run, then evaluate its deterministic policy.

    Args:
        request: the validated request.
        on_progress: called as ``on_progress(steps_done, steps_target, recent_return)``.
        on_episode: called as ``on_episode(done, total)`` after each evaluation episode.

    Raises:
        StorageError, StudyError, ConfigError: bad input; nothing is written.
        InterruptError: Ctrl-C or SIGTERM; a checkpoint was saved and the run is interrupted.
    """
    _check_device(request.device)
    url, storage = _open(request.storage)
    try:
        with session_scope(storage.engine) as session:
            reaped = reap_dead_runs(session)
        if request.resume is not None:
            run = _claim_for_resume(storage, request.resume)
        else:
            study = _study_for(storage, request)
            run = _load_run(storage, _new_run(storage, url, request, study))
        return _train_run(storage, url, run, request, reaped, on_progress, on_episode)
    finally:
        close_storage(storage)


def _check_device(device: str) -> None:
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


def _load_run(storage: Any, run_id: int) -> RlRun:
    with session_scope(storage.engine) as session:
        run = session.get(RlRun, run_id)
        session.expunge(run)
        return run


def _train_run(
    storage: Any,
    url: str,
    run: RlRun,
    request: TrainRequest,
    reaped: list[int],
    on_progress: Callable[[int, int, float | None], None] | None,
    on_episode: Callable[[int, int], None] | None,
) -> TrainResult:
    import torch
    from stable_baselines3.common.monitor import Monitor

    if request.torch_threads:
        torch.set_num_threads(request.torch_threads)
    config = run.config
    preset = get_preset(run.preset)
    resume = request.resume is not None
    run_dir = Path(run.run_dir)
    start_step = run.checkpoint_step if resume else 0
    tracker = _Tracker(
        storage.engine, run.id, run_dir, config["checkpoint_every"], run.steps_target, run.wall_s, on_progress
    )
    model = None
    env = None
    try:
        env = Monitor(make_env(run))
        if run.checkpoint_step < run.steps_target:
            model = _learner(run, env, preset, config.get("device", "auto"), resume)
            start_step = model.num_timesteps
            if resume:
                _check_buffer(model, run)
            _add_segment(storage.engine, run.id, start_step, model.replay_buffer.size(), resume)
            with _stop_on_signals(tracker):
                model.learn(
                    total_timesteps=run.steps_target - start_step,  # SB3 adds num_timesteps back
                    callback=tracker.callback(),
                    reset_num_timesteps=not resume,
                    tb_log_name="tqc",
                )
            if tracker.stop_requested:
                raise KeyboardInterrupt
            tracker.checkpoint(model, model.num_timesteps)
    except KeyboardInterrupt:
        steps = start_step
        if model is not None and model.num_timesteps > start_step:
            if tracker.stop_requested:
                # stopped from _on_step: SB3 counted this step but never stored its transition
                model.num_timesteps -= 1
            steps = model.num_timesteps
            tracker.checkpoint(model, steps)
        _finish(storage.engine, run.id, "interrupted", f"interrupted at step {steps}")
        raise InterruptError(f"training interrupted at step {steps}; resume with --resume {run.id}") from None
    except Exception as exc:
        _finish(storage.engine, run.id, "failed", f"{type(exc).__name__}: {exc}")
        raise
    finally:
        if env is not None:
            env.close()
    evaluation = None
    try:
        stored = _load_run(storage, run.id)
        candidate = _episode_candidate(stored, config["pushes"])
        with session_scope(storage.engine) as session:  # a resumed run only tops its evaluation up
            have = next_episode_index(session, stored.study_name, candidate)
        if config["eval_episodes"] > 0:
            todo = max(0, config["eval_episodes"] - have)
            evaluate_run(storage.engine, stored, todo, config["pushes"], _beating(tracker, on_episode))
            evaluation = _stored_evaluation(storage.engine, stored, candidate, config["pushes"])
    except KeyboardInterrupt:
        _finish(storage.engine, run.id, "interrupted", "interrupted in its final evaluation")
        raise InterruptError(
            f"run {run.id} trained but its evaluation was interrupted; resume with --resume {run.id}"
        ) from None
    except Exception as exc:
        _finish(storage.engine, run.id, "failed", f"evaluation: {type(exc).__name__}: {exc}")
        raise
    _finish(storage.engine, run.id, "finished", None)
    final = _load_run(storage, run.id)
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
    )


@contextlib.contextmanager
def _stop_on_signals(tracker: _Tracker) -> Iterator[None]:
    """Ctrl-C or SIGTERM asks training to stop at the next environment step (never inside a
    gradient step, so the checkpoint is a consistent network); a second one stops at once."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def request_stop(signum: int, frame: object) -> None:
        if tracker.stop_requested:
            raise KeyboardInterrupt
        tracker.stop_requested = True

    previous = {sig: signal.signal(sig, request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _check_buffer(model: Any, run: RlRun) -> None:
    """A resumed checkpoint must pair its model with its own replay buffer.

    Raises:
        StudyError: the buffer holds another number of transitions than the model's steps.
    """
    buffer = model.replay_buffer
    expected = min(model.num_timesteps, buffer.buffer_size)
    if model.num_timesteps != run.checkpoint_step or buffer.size() != expected:
        raise StudyError(
            f"run {run.id}'s checkpoint is inconsistent (model at step {model.num_timesteps}, row at "
            f"{run.checkpoint_step}, buffer of {buffer.size()} transitions); start a new run"
        )


def _beating(tracker: _Tracker, on_episode: Callable[[int, int], None] | None) -> Callable[[int, int], None]:
    """An episode callback that also refreshes the run's heartbeat."""

    def beat(done: int, total: int) -> None:
        tracker.update()
        if on_episode is not None:
            on_episode(done, total)

    return beat


def _stored_evaluation(engine: Any, run: RlRun, candidate: str, pushes: bool) -> RunEvaluation:
    """The run's whole final evaluation as stored (a resumed run's episodes included)."""
    import sqlalchemy as sa

    from bertctl.study.tables import Episode

    with session_scope(engine) as session:
        rows = session.scalars(
            sa.select(Episode)
            .where(Episode.study_name == run.study_name, Episode.candidate == candidate)
            .order_by(Episode.episode_index)
        )
        episodes = [_episode_summary_row(e) for e in rows]
    return RunEvaluation(run=run.name, condition=CONDITION_PUSH if pushes else CONDITION_NOMINAL, episodes=episodes)


def _episode_summary_row(episode: Any) -> dict[str, Any]:
    terms = episode.metrics.get("reward_terms", {})
    return {
        "seed": episode.seed,
        "speed_mps": episode.speed_mps,
        "reward": episode.reward,
        "mean_ratio": episode.mean_ratio,
        "fell": episode.fell,
        "termination": episode.termination,
        "angular_velocity_cost": terms.get("angular_velocity_cost"),
    }


def _add_segment(engine: Any, run_id: int, start_step: int, buffer_size: int, resume: bool) -> None:
    with session_scope(engine) as session:
        run = session.get(RlRun, run_id)
        segments = json.loads(run.segments_json)
        segments.append(
            {
                "start_step": start_step,
                "buffer_size": buffer_size,
                "resumed": resume,
                "pid": os.getpid(),
                "started_at": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
            }
        )
        run.segments_json = json.dumps(segments)


def _finish(engine: Any, run_id: int, status: str, error: str | None) -> None:
    with session_scope(engine) as session:
        run = session.get(RlRun, run_id)
        run.status, run.error = status, error
        run.heartbeat_at = dt.datetime.now(dt.UTC)
        if status == "finished":
            run.finished_at = dt.datetime.now(dt.UTC)
            run.evaluated = True


# -- evaluation of a stored policy ----------------------------------------------------------


def evaluate_run(
    engine: Any,
    run: RlRun,
    episodes: int,
    pushes: bool,
    on_episode: Callable[[int, int], None] | None = None,
    checkpoint: bool = False,
) -> RunEvaluation:
    """Run ``episodes`` episodes of the run's deterministic policy and store each one in
    ``bertctl_episodes`` (candidate ``run-<id>``, ``@push`` with pushes) as soon as it ends.

    Seeds are the evaluation seeds of ``bertctl evaluate`` (EVAL_SEED_BASE + index), so a
    policy and the CPG it sits on meet the same noise and the same pushes.
    """
    from sb3_contrib import TQC

    from bertctl.study.episodes import EVAL_SEED_BASE, Candidate, store_episode

    if not run.model_path or not Path(run.model_path).exists():
        raise StudyError(f"run {run.id} has no saved policy (its model file is missing)")
    model = TQC.load(run.model_path, device="cpu")
    env = make_env(run, push=pushes)
    condition = CONDITION_PUSH if pushes else CONDITION_NOMINAL
    name = _episode_candidate(run, pushes)
    label = run.label
    if checkpoint:  # an unfinished run's checkpoint: kept apart from the run's final evaluation
        name = f"{run.name}@step{run.checkpoint_step}" + name[len(run.name) :]
        label = f"{run.label}@checkpoint"
    params = CpgParams.from_mapping(json.loads(run.cpg_params_json)) if run.cpg_params_json else None
    trial_number = run.config.get("cpg_trial_number")
    candidate = Candidate(name, trial_number, params, None, label=label, condition=condition, run_id=run.id)
    config = json.dumps({"gait": run.gait, "run": run.id, "run_config": run.config})
    rows = []
    try:
        for done in range(1, episodes + 1):
            with session_scope(engine) as session:
                index = next_episode_index(session, run.study_name, name)
            seed = EVAL_SEED_BASE + index
            result = _policy_episode(model, env, seed)
            store_episode(engine, run.study_name, candidate, index, seed, result, config)
            rows.append(_episode_summary(result))
            if on_episode is not None:
                on_episode(done, episodes)
    finally:
        env.close()
    return RunEvaluation(run=run.name, condition=condition, episodes=rows)


def _episode_candidate(run: RlRun, pushes: bool) -> str:
    from bertctl.study.episodes import PUSH_SUFFIX

    return run.name + (PUSH_SUFFIX if pushes else "")


def _policy_episode(model: Any, env: Any, seed: int) -> TrialResult:
    obs, _ = env.reset(seed=seed)
    done = False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, _, terminated, truncated, _ = env.step(action)
        done = terminated or truncated
    return env.episode_result(seed)


def _episode_summary(result: TrialResult) -> dict[str, Any]:
    return {
        "seed": result.seed,
        "speed_mps": result.speed_mps,
        "reward": result.reward,
        "mean_ratio": result.mean_ratio,
        "fell": result.fell,
        "termination": result.termination,
        "angular_velocity_cost": result.reward_terms.get("angular_velocity_cost"),
    }


def find_run(request: TrainRequest) -> dict[str, Any] | None:
    """The newest run of the request's study that was started with the same kind, CPG choice,
    preset, steps and seed (and did not fail), or None."""
    for run in reversed(list_runs(request.storage, request.study)):
        if (
            run["kind"] == request.kind
            and run["preset"] == request.preset_name
            and run["steps_target"] == request.steps
            and run["seed"] == request.seed
            and run["config"].get("cpg_choice") == request.cpg
            and run["status"] != "failed"
        ):
            return run
    return None


def list_runs(storage_url: str | None, study: str | None = None) -> list[dict[str, Any]]:
    """Every RL run (of one study) as plain data, after marking dead runs interrupted.

    Raises:
        StorageError: missing or broken storage.
    """
    from bertctl.rl.runs import runs_of

    _url, storage = _open(storage_url)
    try:
        with session_scope(storage.engine) as session:
            reap_dead_runs(session)
        with session_scope(storage.engine) as session:
            return [_run_dict(run) for run in runs_of(session, study)]
    finally:
        close_storage(storage)


def _run_dict(run: RlRun) -> dict[str, Any]:
    curve = run.curve
    return {
        "run": run.name,
        "id": run.id,
        "study": run.study_name,
        "kind": run.kind,
        "gait": run.gait,
        "label": run.label,
        "cpg": run.cpg_candidate,
        "preset": run.preset,
        "seed": run.seed,
        "status": run.status,
        "steps_done": run.steps_done,
        "steps_target": run.steps_target,
        "checkpoint_step": run.checkpoint_step,
        "wall_s": run.wall_s,
        "last_return": curve[-1][1] if curve else None,
        "curve": curve,
        "config": run.config,
        "segments": run.segments,
        "run_dir": run.run_dir,
        "model_path": run.model_path,
        "replay_buffer_path": run.replay_buffer_path,
        "tensorboard_dir": run.tensorboard_dir,
        "error": run.error,
        "bertctl_version": run.bertctl_version,
    }


def evaluate_stored_run(
    storage_url: str | None,
    run_id: int,
    episodes: int,
    pushes: bool | None = None,
    on_episode: Callable[[int, int], None] | None = None,
) -> RunEvaluation:
    """``bertctl evaluate --run RUN``: more episodes of a stored policy (with or without pushes;
    default: as it trained). An unfinished run's last checkpoint is evaluated as candidate
    ``run-<id>@step<k>`` (label ``...@checkpoint``): never mixed with a final evaluation, and
    not in the report's columns.

    Raises:
        StorageError, StudyError: unknown run, or one without a saved policy.
    """
    if episodes < 1:
        raise ConfigError(f"--episodes must be at least 1, got {episodes}")
    _url, storage = _open(storage_url)
    try:
        with session_scope(storage.engine) as session:
            reap_dead_runs(session)
        with session_scope(storage.engine) as session:
            run = get_run(session, run_id)
            if run.status == "running":
                raise StudyError(f"run {run_id} is still training (pid {run.pid} on {run.host})")
            session.expunge(run)
        if not run.model_path:
            raise StudyError(f"run {run_id} has no saved policy yet")
        use_pushes = run.config["pushes"] if pushes is None else pushes
        unfinished = run.status != "finished"
        return evaluate_run(storage.engine, run, episodes, use_pushes, on_episode, checkpoint=unfinished)
    finally:
        close_storage(storage)
