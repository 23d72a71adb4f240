"""``bertctl simulate``: one trial of a gait on the PyBullet backend, from plain request data."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from bertctl.core.actuator import ActuatorParams
from bertctl.core.config import load_gait
from bertctl.core.cpg import CpgParams, CpgSettings
from bertctl.core.noise import NoiseSettings
from bertctl.errors import ConfigError
from bertctl.robot.trial import TrialResult, TrialSettings, run_trial

__all__ = ["SimulationRequest", "simulate_trial"]


@dataclass(frozen=True)
class SimulationRequest:
    """What to simulate. ``overrides`` replaces hand-tuned parameters by name."""

    gait: str
    overrides: dict[str, float] = field(default_factory=dict)
    seconds: float = 5.0
    seed: int = 0
    deterministic: bool = False
    stiffness_nm_per_rad: float | None = None
    rigid: bool = False
    urdf_path: Path | None = None
    record: bool = False


def simulate_trial(request: SimulationRequest) -> TrialResult:
    """Validate the request, run the trial and return its result.

    Raises:
        ConfigError: unknown gait or parameter, value out of range, bad duration.
        ModelError: the URDF is missing or broken.
    """
    from bertctl.robot.pybullet_sim import PyBulletSim, SimSettings

    if not 0 <= request.seed < 2**63:
        raise ConfigError(f"--seed must be a non-negative integer below 2**63, got {request.seed}")
    gait = load_gait(request.gait)
    params = CpgParams.from_mapping({**gait.hand_tuned.as_dict(), **request.overrides})
    settings = TrialSettings(duration_s=request.seconds)
    if settings.duration_s < 1.0 / CpgSettings().rate_hz:
        raise ConfigError(f"--seconds must cover at least one control step ({1.0 / CpgSettings().rate_hz:g} s)")
    actuator = ActuatorParams(rigid=request.rigid)
    if request.stiffness_nm_per_rad is not None:
        actuator = replace(actuator, stiffness_nm_per_rad=request.stiffness_nm_per_rad)
    sim_settings = SimSettings() if request.urdf_path is None else SimSettings(urdf_path=request.urdf_path)
    backend = PyBulletSim(sim_settings, actuator)
    try:
        noise = NoiseSettings.off() if request.deterministic else NoiseSettings()
        return run_trial(
            gait, params, backend, seed=request.seed, noise=noise, settings=settings, record=request.record
        )
    finally:
        backend.close()
