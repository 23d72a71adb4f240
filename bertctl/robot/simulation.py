"""``bertctl simulate``: one trial of a gait on a simulated backend, from plain request data;
and ``filming``, the video of an episode another loop steps (a policy's, ``simulate --run``)."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bertctl import defaults
from bertctl.core.config import load_gait
from bertctl.core.cpg import CpgParams, CpgSettings
from bertctl.core.model import RobotModel, load_model
from bertctl.core.noise import NoiseSettings
from bertctl.core.param_set import ParamSet, resolve_params
from bertctl.errors import ConfigError
from bertctl.robot.factory import sim_backend
from bertctl.robot.rollout import Rollout
from bertctl.robot.trial import TrialResult, TrialSettings, run_trial

if TYPE_CHECKING:
    from bertctl.robot.backend import Backend


__all__ = ["SimulationRequest", "filming", "simulate_trial"]


@dataclass(frozen=True)
class SimulationRequest:
    """What to simulate. ``param_set`` names the parameters to start from: a named set of the
    gait's study file (``hand-tuned``, the default, or ``paper-optimized``...), a parameter set
    already read (``ParamSet``: the CLI reads ``--params FILE.toml`` once) or a parameter set
    file (``.toml``, ``bertctl export``'s); ``overrides`` replaces some of them by name; ``video``
    films the trial into an ``.mp4`` or ``.gif`` file; ``gui`` shows it in the engine's window
    (PyBullet's, or MuJoCo's passive viewer; needs a display). ``model`` is the robot model,
    resolved by the caller (``--model``: ``bertctl.core.model.resolve_model``; None: the default);
    ``stiffness_nm_per_rad`` replaces its spring stiffness, ``rigid`` replaces the springs by rigid
    joints."""

    gait: str
    overrides: dict[str, float] = field(default_factory=dict)
    param_set: str | ParamSet | None = None
    seconds: float = defaults.SIMULATE_SECONDS
    seed: int = defaults.SIMULATE_SEED
    deterministic: bool = False
    stiffness_nm_per_rad: float | None = None
    rigid: bool = False
    model: RobotModel | None = None
    urdf_path: Path | None = None
    record: bool = False
    video: Path | None = None
    gui: bool = False


def simulate_trial(request: SimulationRequest) -> TrialResult:
    """Validate the request, run the trial and return its result.

    Raises:
        ConfigError: unknown gait, parameter or parameter set, a parameter set file that is
            missing, broken or another gait's, value out of range, bad duration, a video
            suffix other than .mp4/.gif or a video that cannot be written, no display for
            ``gui``, a stiffness out of range.
        ModelError: the URDF is missing or broken.
    """
    from bertctl.robot.pybullet_sim import SimSettings

    if not 0 <= request.seed < 2**63:
        raise ConfigError(f"--seed must be a non-negative integer below 2**63, got {request.seed}")
    gait = load_gait(request.gait)
    params = CpgParams.from_mapping({**resolve_params(gait, request.param_set).as_dict(), **request.overrides})
    settings = TrialSettings(duration_s=request.seconds)
    if settings.duration_s < 1.0 / CpgSettings().rate_hz:
        raise ConfigError(f"--seconds must cover at least one control step ({1.0 / CpgSettings().rate_hz:g} s)")
    if request.video is not None:
        from bertctl.robot.video import video_suffix

        video_suffix(request.video)  # before the robot is built
    model = request.model if request.model is not None else load_model()
    if request.stiffness_nm_per_rad is not None:
        model = model.with_parameters({"stiffness_nm_per_rad": request.stiffness_nm_per_rad})
    sim_settings = SimSettings(gui=request.gui)
    if request.urdf_path is not None:
        sim_settings = replace(sim_settings, urdf_path=request.urdf_path)
    backend = sim_backend(model, rigid=request.rigid, settings=sim_settings)
    try:
        noise = NoiseSettings.off() if request.deterministic else NoiseSettings()
        if request.video is not None:
            from bertctl.robot.video import record_video

            return record_video(
                gait,
                params,
                request.video,
                backend=backend,
                seed=request.seed,
                noise=noise,
                settings=settings,
                record=request.record,
            ).trial
        return run_trial(
            gait, params, backend, seed=request.seed, noise=noise, settings=settings, record=request.record
        )
    finally:
        backend.close()


@contextlib.contextmanager
def filming(path: Path, backend: Backend, label: str, end_s: float) -> Iterator[Callable[[Rollout], Any]]:
    """A hook that films an episode into ``path`` (``.mp4`` or ``.gif``) as ``record_video`` films
    a trial (same frame rate, camera and overlay), for a loop that is not ``run_trial``'s: call
    it with the episode's ``Rollout`` after the start and after every step. The file replaces
    ``path`` when the block ends without an error; the hook's ``frames`` counts what it holds.

    Raises:
        ConfigError: a suffix other than .mp4/.gif, a backend that cannot render, the file
            cannot be written.
    """
    from bertctl.robot.video import film  # PIL and the encoder load only to film

    with film(path, backend, label, end_s) as hook:
        yield hook
