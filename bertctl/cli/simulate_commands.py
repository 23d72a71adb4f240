"""``bertctl simulate``: one trial of a gait in simulation, or a stored trial, candidate or RL
policy run again (``bertctl.study.replay``, ``bertctl.rl.replay``)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.markup import escape

from bertctl import defaults
from bertctl.cli.options import EngineOpt, JsonOpt, ModelOpt, StiffnessOpt, StorageOpt, parse_stiffness
from bertctl.cli.output import print_json, stderr, stdout
from bertctl.cli.summaries import metrics_table, replay_lines
from bertctl.errors import ConfigError

if TYPE_CHECKING:
    from bertctl.core.model import RobotModel
    from bertctl.core.param_set import ParamSet
    from bertctl.study.replay import ReplayedTrial

__all__ = ["simulate"]

OptionalGaitArg = Annotated[
    str | None,
    typer.Argument(
        help="Gait name: a study file studies/<GAIT>.toml (trot, pronk, ...). May be left out with --trial, "
        "--candidate, --run or --params FILE.toml, which name their own.",
        metavar="GAIT",
        show_default=False,
    ),
]
ParamOpt = Annotated[
    list[str] | None,
    typer.Option("--param", "-p", help="Override a CPG parameter, NAME=VALUE (SI units), on top of the rest."),
]


def parse_params(raw: str) -> str | ParamSet:
    """``--params``: a parameter set file is read here, once (a ``ParamSet``); a set's name stays
    a name, looked up in the gait's study file once the gait is known.

    Raises:
        ConfigError: a missing or broken file.
    """
    from bertctl.core.param_set import is_param_file, load_param_set

    return load_param_set(raw) if is_param_file(raw) else raw


# a set's name or a ParamSet (``parse_params``): typer reads the type at run time
ParamsOpt = Annotated[
    Any,
    typer.Option(
        "--params",
        parser=parse_params,
        metavar="NAME|FILE.toml",
        help="Start from a parameter set: one of the gait's study file (hand-tuned, the default; paper-optimized) "
        "or a file bertctl export wrote.",
    ),
]
ReplayStudyOpt = Annotated[
    str | None, typer.Option("--study", help="The study of --trial or --candidate (default: the storage's only one).")
]
TrialOpt = Annotated[
    int | None,
    typer.Option(
        "--trial",
        metavar="N",
        help="Replay this trial of the study: all its parameters, on its own seed (it measures its value again).",
    ),
]
CandidateOpt = Annotated[
    str | None,
    typer.Option(
        "--candidate",
        metavar="best",
        help="Replay evaluate's most reliable candidate on the seed of its first evaluation episode.",
    ),
]
RunOpt = Annotated[
    int | None,
    typer.Option(
        "--run",
        metavar="RUN",
        help="Run one episode of this RL run's deterministic policy instead, as it trained (bertctl runs lists them).",
    ),
]
SecondsOpt = Annotated[float, typer.Option(help="Trial timeout in seconds (the paper's: 5).")]
NoiseSeedOpt = Annotated[
    int | None,
    typer.Option(
        help=f"Seed of the trial noise (default: {defaults.SIMULATE_SEED}; the trial's own with --trial; the first "
        "evaluation seed, "
        "10^12, with --candidate and --run).",
        show_default=False,
    ),
]
DeterministicOpt = Annotated[bool, typer.Option("--deterministic", help="Turn all trial noise off.")]
UrdfOpt = Annotated[Path | None, typer.Option(help="Robot model (default: urdf/bert.urdf).")]
TrajectoryOpt = Annotated[
    Path | None, typer.Option("--save-trajectory", help="Write the time series to this .npz file.")
]
VideoOpt = Annotated[
    Path | None,
    typer.Option(
        "--video",
        help="Film the trial (or --run's episode) into this .mp4 or .gif file: the tracking camera at 30 fps "
        "of simulated time, with the time and speed written on it; the same trial as without.",
    ),
]
GuiOpt = Annotated[
    bool,
    typer.Option("--gui", help="Show the trial in real time: PyBullet's window, or MuJoCo's viewer (needs a display)."),
]


def simulate(
    gait: OptionalGaitArg = None,
    param: ParamOpt = None,
    params: ParamsOpt = None,
    study: ReplayStudyOpt = None,
    trial: TrialOpt = None,
    candidate: CandidateOpt = None,
    run_id: RunOpt = None,
    storage: StorageOpt = None,
    seconds: SecondsOpt = defaults.SIMULATE_SECONDS,
    seed: NoiseSeedOpt = None,
    deterministic: DeterministicOpt = False,
    model: ModelOpt = None,
    engine: EngineOpt = None,
    stiffness: StiffnessOpt = None,
    urdf: UrdfOpt = None,
    trajectory_path: TrajectoryOpt = None,
    video: VideoOpt = None,
    gui: GuiOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Run one trial of GAIT in simulation and print its metrics.

    --params starts from a named parameter set or a file of bertctl export; --param overrides
    apply on top. --trial N replays a stored trial (its parameters and seed) and says whether it
    measured the stored value again; --candidate best replays evaluate's most reliable
    candidate; --run RUN runs one episode of a stored RL policy instead. A replay runs on the
    robot model its study was optimized on unless --model names another; --engine runs a replay
    (of a trial or of a --run policy) on another engine: a sim-to-sim replay.

    Example: bertctl simulate trot --param step_length_m=0.04 --seed 3 --json
    """
    if run_id is not None:
        _check_run_options(locals())
        _simulate_policy(run_id, gait, storage, seed, video, gui, as_json, engine)
        return
    _check_output_path(trajectory_path, "--save-trajectory")
    _check_output_path(video, "--video")
    stiffness_nm_per_rad, rigid = parse_stiffness(stiffness)
    overrides = _parse_params(param or [])
    stored = trial is not None or candidate is not None
    if not stored and (study is not None or storage is not None):
        raise ConfigError("--study and --storage say where --trial N or --candidate best is read: give one")
    if stored and params is not None:
        raise ConfigError("--params and --trial/--candidate both choose the parameters: give one of them")
    if stored:
        from bertctl.study.replay import ReplayRequest, replay_trial

        replayed = replay_trial(
            ReplayRequest(
                trial=trial, candidate=candidate, study=study, storage=storage, gait=gait, overrides=overrides,
                seed=seed, model=model, engine=engine, stiffness_nm_per_rad=stiffness_nm_per_rad, rigid=rigid,
                seconds=seconds,
                deterministic=deterministic, urdf_path=urdf, record=trajectory_path is not None, video=video, gui=gui,
            )
        )  # fmt: skip
        result, robot_model = replayed.trial, replayed.model
    else:
        from bertctl.robot import SimulationRequest, simulate_trial

        robot_model = _robot_model(model, stiffness_nm_per_rad).with_engine(engine)
        replayed = None
        result = simulate_trial(
            SimulationRequest(
                gait=_gait_of(gait, params), overrides=overrides, param_set=params, seconds=seconds,
                seed=defaults.SIMULATE_SEED if seed is None else seed, deterministic=deterministic, rigid=rigid,
                model=robot_model, urdf_path=urdf, record=trajectory_path is not None, video=video, gui=gui,
            )
        )  # fmt: skip
    if trajectory_path is not None:
        from bertctl.robot import save_trajectory

        _written(save_trajectory(result, trajectory_path), "trajectory", as_json)
    _written(video, "video", as_json)
    _show_trial({**result.as_dict(), "model": robot_model.name, "rigid": rigid}, replayed, as_json)


MISSING_GAIT = (
    "Missing argument 'GAIT': name a gait, or run a stored one with --trial N, --candidate best, "
    "--run RUN or --params FILE.toml"
)


def _gait_of(gait: str | None, params: str | ParamSet | None) -> str:
    """The gait to simulate: GAIT, else the parameter file's.

    Raises:
        ConfigError: neither.
    """
    from bertctl.core.param_set import ParamSet

    if gait is not None:
        return gait
    if isinstance(params, ParamSet):
        return params.gait  # a file of another gait than GAIT is refused later
    raise ConfigError(MISSING_GAIT)


def _robot_model(model: RobotModel | None, stiffness_nm_per_rad: float | None) -> RobotModel:
    """``--model``'s robot model (None: the default), with ``--stiffness`` on top.

    Raises:
        ConfigError: a stiffness out of range.
    """
    from bertctl.core.model import load_model

    chosen = model or load_model()
    if stiffness_nm_per_rad is not None:
        chosen = chosen.with_parameters({"stiffness_nm_per_rad": stiffness_nm_per_rad})
    return chosen


def _show_trial(data: dict[str, Any], replayed: ReplayedTrial | None, as_json: bool) -> None:
    """The trial's metrics; a replay's JSON holds what it replayed (``replay``), its table is
    followed by whether it measured the stored value again."""
    if replayed is not None:
        data["replay"] = {**replayed.replay.as_dict(), "same_value": replayed.same_value}
    for warning in replayed.warnings if replayed is not None else []:
        note = f"[yellow]note:[/yellow] {escape(warning)}: the replay may not measure the stored value"
        stderr.print(note, soft_wrap=True)
    if as_json:
        print_json(data)
        return
    stdout.print(metrics_table([data]))
    for line in replay_lines(replayed.replay, data) if replayed is not None else []:
        stderr.print(escape(line), highlight=False, soft_wrap=True)


# What shapes a CPG trial, by ``simulate``'s parameter name: ``--run`` takes none of them.
_NOT_FOR_RUN = {
    "param": "--param",
    "params": "--params",
    "study": "--study",
    "trial": "--trial",
    "candidate": "--candidate",
    "deterministic": "--deterministic",
    "model": "--model",
    "stiffness": "--stiffness",
    "urdf": "--urdf",
    "trajectory_path": "--save-trajectory",
}


def _check_run_options(options: dict[str, Any]) -> None:
    """``--run`` replays a policy as it trained: refuse the options (``simulate``'s arguments, by
    name) that shape a CPG trial.

    Raises:
        ConfigError: the first such option given.
    """
    given = [flag for name, flag in _NOT_FOR_RUN.items() if options[name] not in (None, False, [])]
    if options["seconds"] != defaults.SIMULATE_SECONDS:
        given.append("--seconds")
    if given:
        raise ConfigError(f"{given[0]} does not apply to --run: the policy runs on the CPG and rules it trained with")


def _simulate_policy(
    run_id: int,
    gait: str | None,
    storage: str | None,
    seed: int | None,
    video: Path | None,
    gui: bool,
    as_json: bool,
    engine: str | None = None,
) -> None:
    """``simulate --run``: one episode of the stored policy (on ``engine`` where given: a
    sim-to-sim replay), its metrics as simulate prints them."""
    from bertctl.rl.replay import PolicyReplayRequest, replay_policy

    _check_output_path(video, "--video")
    if seed is None:
        seed = PolicyReplayRequest.seed
    request = PolicyReplayRequest(run_id, gait, storage, seed=seed, video=video, gui=gui, engine=engine)
    replayed = replay_policy(request)
    data = replayed.episode.as_dict()
    data["replay"] = {
        "run": replayed.run,
        "status": replayed.status,
        "checkpoint_step": replayed.checkpoint_step,
        "pushes": replayed.pushes,
        "engine": engine,  # None: the engine it trained on
    }
    _written(video, "video", as_json)
    if as_json:
        print_json(data)
        return
    stdout.print(metrics_table([data]))
    state = "" if replayed.status == "finished" else f", {replayed.status}: its last checkpoint"
    stderr.print(
        f"one episode of {replayed.run}'s deterministic policy (step {replayed.checkpoint_step}{state}) "
        f"on seed {data['seed']}{f', on {engine}' if engine else ''}, "
        f"{'with' if replayed.pushes else 'without'} pushes; return "
        f"{data['episode_return']:.4g} over {data['episode_steps']} steps",
        highlight=False,
        soft_wrap=True,
    )


def _written(path: Path | None, what: str, as_json: bool) -> None:
    if path and not as_json:
        stderr.print(f"{what} written to {escape(str(path))}", highlight=False, soft_wrap=True)


def _parse_params(pairs: list[str]) -> dict[str, float]:
    """``--param NAME=VALUE`` pairs into overrides."""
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


def _check_output_path(path: Path | None, flag: str) -> None:
    """Refuse, before the trial runs, a file bertctl could not write (``check_output_file``)."""
    if path is not None:
        from bertctl.core.paths import check_output_file

        check_output_file(path, flag)
