"""The ``bertctl`` command line: parse, call one library function, render.

Library errors (``BertctlError``) become one red line on stderr and the error's exit code
(2 for bad input); usage errors exit 2 the same way; Ctrl-C exits 130. Heavy modules are
imported inside the commands, so ``bertctl --help`` stays fast.
"""

from __future__ import annotations

import json
import math
import shlex
import signal
import sys
import threading
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from bertctl.cli.render import evaluation_table, fmt, metrics_table, optimize_table, progress_bar
from bertctl.errors import BertctlError, ConfigError, InterruptError

__all__ = ["app", "main"]

app = typer.Typer(
    help="Learn legged locomotion on DLR's elastic quadruped bert (simulated or real).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
stdout = Console()
stderr = Console(stderr=True)

# Options several commands share.
GaitArg = Annotated[str, typer.Argument(help="Gait name: a study file studies/<GAIT>.toml (trot, pronk, ...).")]
StorageOpt = Annotated[str | None, typer.Option(help="Storage URL or SQLite file (default: studies/bertctl.db).")]
StudyOpt = Annotated[str | None, typer.Option(help="Study name (default: the storage's only study).")]
SeedOpt = Annotated[int, typer.Option(help="Seed of the sampler and of the trial noise.")]
JobsOpt = Annotated[int, typer.Option("--n-jobs", help="Simulation processes on this machine.")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print the result as JSON on stdout.")]
ReportDirOpt = Annotated[Path, typer.Option(help="Folder for the tables, figures and report.html.")]
BackendOpt = Annotated[str, typer.Option(help="Where trials run: sim (PyBullet) or hardware (a robot driver).")]
RobotOpt = Annotated[str | None, typer.Option(help="The robot driver's HOST:PORT (with --backend hardware).")]
TokenOpt = Annotated[str | None, typer.Option(help="Shared token of the robot driver.", envvar="BERTCTL_ROBOT_TOKEN")]


def _parse_params(pairs: list[str]) -> dict[str, float]:
    values: dict[str, float] = {}
    for pair in pairs:
        name, sep, raw = pair.partition("=")
        if not sep or not name:
            raise ConfigError(f"--param expects NAME=VALUE, got {pair!r}")
        try:
            values[name.strip()] = float(raw)
        except ValueError:
            raise ConfigError(f"--param {name}: {raw!r} is not a number") from None
    return values


def _parse_stiffness(raw: str | None) -> tuple[float | None, bool]:
    if raw is None:
        return None, False
    if raw.lower() == "rigid":
        return None, True
    try:
        value = float(raw)
    except ValueError:
        raise ConfigError(f"--stiffness expects a number in Nm/rad or 'rigid', got {raw!r}") from None
    return value, False


def _json_safe(value: Any) -> Any:
    """NaN and infinities are not JSON: write them as null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


@app.command()
def simulate(
    gait: GaitArg,
    param: Annotated[
        list[str] | None, typer.Option("--param", "-p", help="Override a CPG parameter, NAME=VALUE (SI units).")
    ] = None,
    seconds: Annotated[float, typer.Option(help="Trial timeout in seconds (the paper's: 5).")] = 5.0,
    seed: Annotated[int, typer.Option(help="Seed of the trial noise.")] = 0,
    deterministic: Annotated[bool, typer.Option("--deterministic", help="Turn all trial noise off.")] = False,
    stiffness: Annotated[
        str | None, typer.Option(help="Spring stiffness in Nm/rad, or 'rigid' for the no-spring ablation.")
    ] = None,
    urdf: Annotated[Path | None, typer.Option(help="Robot model (default: urdf/bert.urdf).")] = None,
    save_trajectory: Annotated[Path | None, typer.Option(help="Write the time series to this .npz file.")] = None,
    as_json: JsonOpt = False,
) -> None:
    """Run one trial of GAIT in simulation and print its metrics.

    Example: bertctl simulate trot --param step_length_m=0.04 --seed 3 --json
    """
    from bertctl.robot.simulation import SimulationRequest, simulate_trial

    rigid_k, rigid = _parse_stiffness(stiffness)
    if save_trajectory is not None and (save_trajectory.is_dir() or not save_trajectory.parent.is_dir()):
        raise ConfigError(f"--save-trajectory {save_trajectory}: give a file in an existing folder")
    request = SimulationRequest(
        gait=gait,
        overrides=_parse_params(param or []),
        seconds=seconds,
        seed=seed,
        deterministic=deterministic,
        stiffness_nm_per_rad=rigid_k,
        rigid=rigid,
        urdf_path=urdf,
        record=save_trajectory is not None,
    )
    result = simulate_trial(request)
    if save_trajectory is not None:
        from bertctl.robot.trial import save_trajectory as save

        written = save(result, save_trajectory)
        if not as_json:
            stderr.print(f"trajectory written to {written}")
    if as_json:
        print(json.dumps(_json_safe(result.as_dict())))
    else:
        stdout.print(metrics_table([result.as_dict()]))


def _pipeline(request: Any, as_json: bool) -> None:
    from bertctl.cli.pipeline import comparison, run_pipeline
    from bertctl.cli.render import training_progress

    with (
        progress_bar(stderr, f"optimize {request.study or request.gait}", request.trials) as trial_bar,
        progress_bar(stderr, "evaluate", (request.top + 1) * request.episodes) as episode_bar,
        training_progress(stderr, "train residual") as step_bar,
    ):
        result = run_pipeline(
            request,
            lambda p: trial_bar(p.complete, p.best_value, p.baseline_value),
            lambda done, total: episode_bar(done),
            step_bar,
        )
    data = result.evaluation.as_dict()
    if as_json:
        print(
            json.dumps(
                _json_safe(
                    {
                        "optimization": result.optimization.as_dict(),
                        "evaluation": data,
                        "report": result.report.as_dict(),
                        "training": result.training.as_dict() if result.training else None,
                    }
                )
            )
        )
        return
    stdout.print(evaluation_table(data))
    stdout.print(comparison(data), highlight=False, soft_wrap=True)
    for table in result.report.tables:
        rl = table.cells.get((table.rows[0], "CPG+RL optimized"))
        if rl is not None and rl.episodes and "push" not in table.title:
            source = table.sources.get("CPG+RL optimized", "")
            stdout.print(f"CPG+RL optimized ({source}): {table.rows[0]} {rl.text()}", highlight=False, soft_wrap=True)
    stdout.print(
        f"study {result.optimization.study} in {result.optimization.storage}; "
        f"report: {result.report.out / 'report.html'}",
        highlight=False,
        soft_wrap=True,
    )


@app.command()
def demo(
    trials: Annotated[int, typer.Option(help="Optimization budget (the paper's: 250).")] = 40,
    episodes: Annotated[int, typer.Option(help="Evaluation episodes per candidate.")] = 3,
    rl_steps: Annotated[int, typer.Option(help="Residual RL steps on the optimized CPG (0: no RL stage).")] = 8000,
    rl_preset: Annotated[str, typer.Option(help="TQC preset of the RL stage.")] = "cpu-light",
    seed: SeedOpt = 0,
    storage: StorageOpt = None,
    out: ReportDirOpt = Path("report"),
    as_json: JsonOpt = False,
) -> None:
    """The main job: optimize the trot on a small budget (study demo-trot, 2 processes),
    re-evaluate the 5 best trials and the hand-tuned gait, train a short residual policy on the
    optimized CPG, compare them, and write the report. The RL stage is a demonstration of the
    pipeline at 8000 steps; the paper's budget is train-residual --steps 100000.

    Example: bertctl demo --trials 40
    """
    from bertctl.cli.pipeline import PipelineRequest

    _pipeline(
        PipelineRequest(
            gait="trot",
            trials=trials,
            top=5,
            episodes=episodes,
            study="demo-trot",
            storage=storage,
            seed=seed,
            out=out,
            rl_steps=rl_steps,
            rl_preset=rl_preset,
            command_line=_command_line(),
        ),
        as_json,
    )


@app.command()
def reproduce(
    gait: Annotated[str, typer.Argument(help="trot or pronk (any gait with a study file).")],
    storage: StorageOpt = None,
    n_jobs: JobsOpt = 2,
    seed: SeedOpt = 0,
    rl_steps: Annotated[int, typer.Option(help="Residual RL steps on the optimized CPG (0: no RL stage).")] = 100_000,
    rl_preset: Annotated[str, typer.Option(help="TQC preset of the RL stage.")] = "zoo",
    out: ReportDirOpt = Path("report"),
    as_json: JsonOpt = False,
) -> None:
    """The paper's experiment for GAIT with its budgets: optimize (250 trials for trot, 160 for
    pronk), evaluate the top 5 for 5 episodes each, train a residual policy on the optimized CPG
    (TQC + gSDE, 100k steps: about an hour on a laptop CPU), report. Re-running resumes every stage.

    Example: bertctl reproduce trot
    """
    from bertctl.cli.pipeline import PipelineRequest
    from bertctl.core.config import load_gait

    config = load_gait(gait)
    _pipeline(
        PipelineRequest(
            gait=gait,
            trials=config.paper_trials,
            top=5,
            episodes=5,
            study=gait,
            storage=storage,
            seed=seed,
            n_jobs=n_jobs,
            out=out,
            rl_steps=rl_steps,
            rl_preset=rl_preset,
            command_line=_command_line(),
        ),
        as_json,
    )


def _command_line() -> str:
    return shlex.join(["bertctl", *sys.argv[1:]])


@app.command()
def optimize(
    gait: GaitArg,
    trials: Annotated[
        int | None, typer.Option(help="Finished trials the study should hold in total (default: the paper's budget).")
    ] = None,
    storage: StorageOpt = None,
    study: Annotated[str | None, typer.Option(help="Study name (default: the gait's name).")] = None,
    sampler: Annotated[str, typer.Option(help="tpe (multivariate), cmaes or random.")] = "tpe",
    seed: Annotated[int, typer.Option(help="Seed of the sampler and of the trials' noise.")] = 0,
    n_jobs: JobsOpt = 1,
    backend: BackendOpt = "sim",
    robot: RobotOpt = None,
    token: TokenOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Optimize GAIT's five CPG parameters with Optuna, every trial kept in the study.

    Re-running the command resumes the study until it holds --trials finished trials.
    Ctrl-C or SIGTERM stops it with a summary (exit 130); finished trials are never lost.

    Example: bertctl optimize trot --trials 250 --n-jobs 2
    """
    from bertctl.core.config import load_gait
    from bertctl.optimize.optimizer import OptimizeRequest
    from bertctl.optimize.optimizer import optimize as run

    budget = trials if trials is not None else load_gait(gait).paper_trials
    request = OptimizeRequest(
        gait=gait,
        trials=budget,
        storage=storage,
        study=study,
        sampler=sampler,
        seed=seed,
        n_jobs=n_jobs,
        backend=backend,
        robot=robot,
        token=token,
        command_line=_command_line(),
    )
    try:
        with progress_bar(stderr, f"optimize {request.study_name}", budget) as update:
            summary = run(request, lambda p: update(p.complete, p.best_value, p.baseline_value))
    except InterruptError as exc:
        _show(exc.summary.as_dict(), optimize_table, as_json, to_stderr=not as_json)  # type: ignore[attr-defined]
        raise
    _show(summary.as_dict(), optimize_table, as_json)


@app.command()
def evaluate(
    study: StudyOpt = None,
    top: Annotated[int, typer.Option(help="How many of the best finished trials to re-evaluate.")] = 5,
    episodes: Annotated[int, typer.Option(help="New episodes per candidate (and for the hand-tuned gait).")] = 5,
    storage: StorageOpt = None,
    backend: BackendOpt = "sim",
    robot: RobotOpt = None,
    token: TokenOpt = None,
    run_id: Annotated[
        int | None, typer.Option("--run", help="Re-evaluate this RL run's policy instead (see bertctl runs).")
    ] = None,
    pushes: Annotated[
        bool | None,
        typer.Option(
            "--pushes/--no-pushes",
            help="One random lateral push per episode, stored apart (@push). Default: none; with --run, as it trained.",
        ),
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """Re-evaluate the best trials of a study and the hand-tuned gait for more episodes.

    Prints each candidate's mean and 95% bootstrap interval and names the most reliable
    one, which later commands use as the optimized CPG. Running it again adds episodes.
    With --run RUN it evaluates a stored RL policy instead (deterministic actions).

    Example: bertctl evaluate --study trot --top 5 --episodes 5
    """
    from bertctl.optimize.evaluation import EvaluateRequest
    from bertctl.optimize.evaluation import evaluate as run

    if run_id is not None:
        from bertctl.cli.render import run_evaluation_table
        from bertctl.rl.training import evaluate_stored_run

        with progress_bar(stderr, f"evaluate run-{run_id}", episodes) as update:
            result = evaluate_stored_run(storage, run_id, episodes, pushes, lambda d, t: update(d))
        _show(result.summary(), run_evaluation_table, as_json)
        return
    request = EvaluateRequest(
        study=study,
        storage=storage,
        top=top,
        episodes=episodes,
        backend=backend,
        robot=robot,
        token=token,
        pushes=bool(pushes),
        command_line=_command_line(),
    )
    with progress_bar(stderr, "evaluate", (top + 1) * episodes) as update:
        summary = run(request, lambda done, total: update(done))
    _show(summary.as_dict(), evaluation_table, as_json)


PresetOpt = Annotated[
    str | None, typer.Option(help="TQC settings: zoo, cpu-light, scratch or smoke (bertctl presets lists them).")
]
StepsOpt = Annotated[int, typer.Option(help="Environment steps in total.")]
ResumeOpt = Annotated[
    int | None, typer.Option("--resume", help="Continue this interrupted run from its last checkpoint.")
]
EvalEpisodesOpt = Annotated[int, typer.Option(help="Episodes of the final evaluation (deterministic policy).")]
CheckpointOpt = Annotated[int, typer.Option(help="Steps between checkpoints (model and replay buffer).")]
ThreadsOpt = Annotated[int | None, typer.Option(help="torch CPU threads (default: torch's choice).")]
ControlOpt = Annotated[float, typer.Option(help="The policy's rate (Hz), in training and evaluation.")]
TrainPushOpt = Annotated[bool, typer.Option("--pushes", help="Random lateral pushes in training and evaluation.")]
DeviceOpt = Annotated[str, typer.Option(help="torch device: auto, cpu or cuda.")]


def _train(request: Any, as_json: bool) -> None:
    from bertctl.cli.render import training_progress, training_table
    from bertctl.rl.training import train

    label = f"resume run-{request.resume}" if request.resume is not None else f"train {request.kind}"
    with training_progress(stderr, label) as update, progress_bar(stderr, "evaluate", request.eval_episodes) as ep:

        def on_episode(done: int, total: int) -> None:
            update.stop()  # one live display at a time: the training bar ends where evaluation starts
            ep(done)

        result = train(request, update, on_episode)
    _show(result.as_dict(), training_table, as_json)


@app.command("train-residual")
def train_residual(
    study: StudyOpt = None,
    storage: StorageOpt = None,
    cpg: Annotated[
        str, typer.Option(help="best (evaluate's most reliable candidate), hand-tuned, or a trial number.")
    ] = "best",
    steps: StepsOpt = 100_000,
    seed: SeedOpt = 0,
    preset: PresetOpt = None,
    resume: ResumeOpt = None,
    eval_episodes: EvalEpisodesOpt = 5,
    checkpoint_every: CheckpointOpt = 10_000,
    control_hz: ControlOpt = 30.0,
    residual_scale: Annotated[
        float, typer.Option(help="Largest foot offset per axis (m) an action of 1 means.")
    ] = 0.02,
    pushes: TrainPushOpt = False,
    torch_threads: ThreadsOpt = None,
    device: DeviceOpt = "auto",
    as_json: JsonOpt = False,
) -> None:
    """Learn residual foot offsets on top of a CPG with TQC + gSDE (default preset: the RL Zoo's).

    The run, its learning curve and its artefacts are kept in the study; it ends with an
    evaluation of the deterministic policy. Ctrl-C saves a checkpoint and exits 130.

    Example: bertctl train-residual --study trot --steps 100000
    """
    from bertctl.rl.training import TrainRequest

    _train(
        TrainRequest(
            kind="residual",
            study=study,
            storage=storage,
            cpg=cpg,
            steps=steps,
            seed=seed,
            preset=preset,
            resume=resume,
            eval_episodes=eval_episodes,
            checkpoint_every=checkpoint_every,
            control_hz=control_hz,
            residual_scale_m=residual_scale,
            pushes=pushes,
            torch_threads=torch_threads,
            device=device,
            command_line=_command_line(),
        ),
        as_json,
    )


@app.command("train-scratch")
def train_scratch(
    gait: GaitArg,
    study: Annotated[str | None, typer.Option(help="Study to store the run in (default: the gait's name).")] = None,
    storage: StorageOpt = None,
    steps: StepsOpt = 100_000,
    seed: SeedOpt = 0,
    preset: PresetOpt = None,
    resume: ResumeOpt = None,
    eval_episodes: EvalEpisodesOpt = 5,
    checkpoint_every: CheckpointOpt = 10_000,
    control_hz: ControlOpt = 30.0,
    pushes: TrainPushOpt = False,
    torch_threads: ThreadsOpt = None,
    device: DeviceOpt = "auto",
    as_json: JsonOpt = False,
) -> None:
    """The RL baseline without a CPG: TQC at 10 gradient steps per env step (preset scratch),
    its actions foot targets in the CPG's workspace.

    Example: bertctl train-scratch trot --steps 100000
    """
    from bertctl.rl.training import TrainRequest

    _train(
        TrainRequest(
            kind="scratch",
            gait=gait,
            study=study,
            storage=storage,
            steps=steps,
            seed=seed,
            preset=preset,
            resume=resume,
            eval_episodes=eval_episodes,
            checkpoint_every=checkpoint_every,
            control_hz=control_hz,
            pushes=pushes,
            torch_threads=torch_threads,
            device=device,
            command_line=_command_line(),
        ),
        as_json,
    )


@app.command()
def runs(
    study: Annotated[str | None, typer.Option(help="Only this study's runs.")] = None,
    storage: StorageOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """List the RL runs: status, steps, wall time, last training return (dead runs are marked
    interrupted on the way).

    Example: bertctl runs --study trot
    """
    from bertctl.cli.render import runs_table
    from bertctl.rl.training import list_runs

    found = list_runs(storage, study)
    if as_json:
        print(json.dumps(_json_safe(found)))
    else:
        stdout.print(runs_table(found))


@app.command()
def presets() -> None:
    """The TQC presets of train-residual and train-scratch (see docs/rl.md).

    Example: bertctl presets
    """
    from bertctl.rl.presets import PRESETS

    table = Table(title="TQC presets")
    for column in ("preset", "net", "grad steps / env step", "learning starts", "batch", "buffer", "about"):
        table.add_column(column)
    for p in PRESETS.values():
        table.add_row(
            p.name,
            str(list(p.net_arch)),
            f"{p.updates_per_step:g}",
            str(p.learning_starts),
            str(p.batch_size),
            str(p.buffer_size),
            p.description,
        )
    stdout.print(table)


def _show(data: dict[str, Any], table: Any, as_json: bool, to_stderr: bool = False) -> None:
    if as_json:
        print(json.dumps(_json_safe(data)))
    else:
        (stderr if to_stderr else stdout).print(table(data))


@app.command()
def report(
    study: Annotated[
        list[str] | None, typer.Option("--study", help="Study to report (repeatable; default: all).")
    ] = None,
    fmt: Annotated[
        list[str] | None, typer.Option("--format", help="md, csv, latex, html or json (repeatable; default: all).")
    ] = None,
    out: ReportDirOpt = Path("report"),
    storage: StorageOpt = None,
    no_figures: Annotated[bool, typer.Option("--no-figures", help="Tables only.")] = False,
    as_json: JsonOpt = False,
) -> None:
    """Write the paper's tables (Table I for trot, Table II for pronk) and figures for studies.

    Every cell is a mean with its 95% bootstrap interval over stored evaluation episodes.

    Example: bertctl report --study trot --format md --format html --out report
    """
    from bertctl.report.build import ReportRequest, build_report
    from bertctl.report.tables import FORMATS, render_tables

    request = ReportRequest(
        studies=tuple(study or ()), storage=storage, formats=tuple(fmt or FORMATS), out=out, figures=not no_figures
    )
    result = build_report(request)
    if as_json:
        print(json.dumps(_json_safe(result.as_dict())))
        return
    print(render_tables(result.tables, "md"))
    stderr.print(
        f"report written to {result.out}/ ({len(result.files)} files, {result.wall_s:.1f} s)"
        + (f"; open {result.out / 'report.html'}" if "html" in request.formats else "")
    )


@app.command()
def studies(
    storage: StorageOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """List the studies in a storage with their gait, trial and episode counts.

    Example: bertctl studies --storage studies/bertctl.db
    """
    from bertctl.study.inspect import list_studies

    rows = list_studies(storage)
    if as_json:
        print(json.dumps(_json_safe(rows)))
        return
    table = Table(title="Studies")
    for column in ("study", "gait", "finished", "failed", "running", "best value", "episodes", "optimized CPG"):
        table.add_column(column)
    for row in rows:
        table.add_row(
            row["study"],
            str(row["gait"]),
            str(row["complete"]),
            str(row["failed"]),
            str(row["running"]),
            fmt(row["best_value"]),
            str(row["episodes"]),
            str(row["optimized"] or "—"),
        )
    stdout.print(table)


@app.command()
def trials(
    study: StudyOpt = None,
    top: Annotated[int | None, typer.Option(help="Only the K best finished trials.")] = None,
    storage: StorageOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """List a study's trials with their parameters and metrics, best first with --top.

    Example: bertctl trials --study trot --top 10
    """
    from bertctl.study.inspect import list_trials

    rows = list_trials(storage, study, top)
    if as_json:
        print(json.dumps(_json_safe(rows)))
        return
    columns = [
        "number",
        "state",
        "value",
        "speed_mps",
        "mean_ratio",
        "termination",
        *(rows[0]["params"] if rows else []),
    ]
    table = Table(title="Trials")
    for column in columns:
        table.add_column(column, justify="right")
    for row in rows:
        table.add_row(*(fmt(row.get(c, row["params"].get(c))) for c in columns))
    stdout.print(table)


@app.command("driver-stub")
def driver_stub(
    host: Annotated[str, typer.Option(help="Address to listen on (loopback unless --allow-remote).")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="Port to listen on (0: any free port, printed at start).")] = 7770,
    token: TokenOpt = None,
    allow_remote: Annotated[bool, typer.Option("--allow-remote", help="Listen on a non-loopback address.")] = False,
    realtime: Annotated[bool, typer.Option("--realtime", help="Run the simulation in real time.")] = False,
    inject: Annotated[
        list[str] | None,
        typer.Option(
            help="Inject a fault after N commands: FAULT@N (drop_frames, late_frames, "
            "tracking_loss, joint_limit, die); repeatable."
        ),
    ] = None,
) -> None:
    """A stand-in for bert's driver: protocol v1 over TCP, backed by the PyBullet model,
    enforcing the velocity cap, joint limits, a 100 ms watchdog and a latched e-stop.

    Example: bertctl driver-stub --port 7770 --inject tracking_loss@2000
    """
    from bertctl.testing.driver_stub import DriverStub, StubSettings, parse_injection

    settings = StubSettings(
        host=host,
        port=port,
        token=token,
        allow_remote=allow_remote,
        realtime=realtime,
        injections=tuple(parse_injection(i) for i in inject or ()),
    )
    stub = DriverStub(settings)
    stderr.print(f"driver stub listening on {stub.address[0]}:{stub.address[1]}", highlight=False)
    stub.serve_forever()


@app.command()
def gaits(
    as_json: JsonOpt = False,
) -> None:
    """List the gaits that have a study file, with their hand-tuned parameters.

    Example: bertctl gaits
    """
    from bertctl.core.config import gait_names, load_gait

    configs = [load_gait(name) for name in gait_names()]
    if as_json:
        print(
            json.dumps(
                [
                    {
                        "gait": c.name,
                        "pattern": c.pattern,
                        "objective": c.objective,
                        "hand_tuned": c.hand_tuned.as_dict(),
                    }
                    for c in configs
                ]
            )
        )
        return
    table = Table(title="Gaits (studies/*.toml)")
    for column in ("gait", "pattern", "objective", *(n for n in configs[0].hand_tuned.names())) if configs else ():
        table.add_column(column)
    for c in configs:
        table.add_row(c.name, c.pattern, c.objective, *(f"{v:.4g}" for v in c.hand_tuned.as_dict().values()))
    stdout.print(table)


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> None:
    """Entry point: run the app and map errors to exit codes. SIGTERM stops a command like
    Ctrl-C does, so that what it finished is stored and it exits 130."""
    command = typer.main.get_command(app)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _interrupt)
    try:
        # standalone_mode=False: typer returns, not raises, the Exit(130) of a Ctrl-C it caught
        code = command.main(args=argv, prog_name="bertctl", standalone_mode=False)
    except BertctlError as exc:
        _error(str(exc))
        sys.exit(exc.exit_code)
    except typer.TyperException as exc:  # usage errors: unknown option, missing argument, ...
        if not exc.format_message():  # bare ``bertctl``: the help was printed
            sys.exit(0)
        _error(exc.format_message())
        sys.exit(exc.exit_code or 2)
    except (KeyboardInterrupt, typer.Abort):
        code = 130
    except typer.Exit as exc:
        code = exc.exit_code
    if code == 130:
        stderr.print("interrupted; what was finished is stored")
    sys.exit(code if isinstance(code, int) else 0)


def _error(message: str) -> None:
    """One red line on stderr; the message itself is never read as markup."""
    stderr.print(f"[red]error:[/red] {escape(message)}", highlight=False, soft_wrap=True)
