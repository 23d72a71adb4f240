"""The open-loop gait controller: CPG -> foot targets (+ residual) -> inverse kinematics -> motor targets.

This is the chain of the paper's Fig. "cpg_rl_combined". The policy's residual of eq. cpg_rl is
added by ``bertctl.core.gait_generator.CpgGenerator``; ``motor_targets_rad`` also takes one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bertctl.core import cpg
from bertctl.core.actuator import HIP, KNEE
from bertctl.core.gaits import phase_bias_matrix_rad, phase_offsets_rad
from bertctl.core.kinematics import LegGeometry, inverse_kinematics

__all__ = ["CpgController", "FootTargets", "motor_targets_rad", "standing_motor_targets_rad"]


@dataclass(frozen=True)
class FootTargets:
    """Desired foot positions relative to each hip, x forward and z up, each (4,)."""

    x_m: np.ndarray
    z_m: np.ndarray


def motor_targets_rad(
    cpg_feet: FootTargets,
    geometry: LegGeometry,
    residual: FootTargets | None = None,
) -> np.ndarray:
    """Motor targets (8,) for foot targets from the CPG, plus an optional residual (eq. cpg_rl)."""
    x, z = cpg_feet.x_m, cpg_feet.z_m
    if residual is not None:
        x, z = x + residual.x_m, z + residual.z_m
    q1, q2 = inverse_kinematics(x, z, geometry)
    targets = np.empty(8)
    targets[HIP], targets[KNEE] = q1, q2
    return targets


def standing_motor_targets_rad(geometry: LegGeometry) -> np.ndarray:
    """Motor targets (8,) of the nominal standing pose (every foot at the nominal point)."""
    g = geometry
    return motor_targets_rad(FootTargets(x_m=np.full(4, g.nominal_foot_x_m), z_m=np.full(4, g.nominal_foot_z_m)), g)


class CpgController:
    """Stateful shell around ``bertctl.core.cpg``: integrates the oscillators and yields foot targets."""

    def __init__(
        self,
        pattern: str,
        params: cpg.CpgParams,
        geometry: LegGeometry,
        settings: cpg.CpgSettings | None = None,
    ) -> None:
        self.pattern = pattern
        self.params = params
        self.geometry = geometry
        self.settings = settings or cpg.CpgSettings()
        self._offsets = phase_offsets_rad(pattern)
        self._bias = phase_bias_matrix_rad(pattern)
        self.reset()

    @property
    def dt_s(self) -> float:
        """The integration (and control) period."""
        return 1.0 / self.settings.rate_hz

    def reset(self) -> None:
        """Back to small amplitude at the gait's phase offsets."""
        self.state = cpg.initial_state(self._offsets, self.settings)

    def step(self) -> FootTargets:
        """Advance the oscillators by one period and return the new foot targets."""
        dt_s = self.dt_s * self.settings.clock_scale  # CPG time: see CpgSettings.clock_scale
        self.state = cpg.rk4_step(self.state, self.params, self.settings, self._bias, dt_s)
        return self.foot_targets()

    def foot_targets(self) -> FootTargets:
        """Foot targets of the current state: nominal point plus eq. cpg_traj."""
        dx, dz = cpg.foot_offsets_m(self.state, self.params)
        g = self.geometry
        return FootTargets(x_m=g.nominal_foot_x_m + dx, z_m=g.nominal_foot_z_m + dz)

    def standing_targets_rad(self) -> np.ndarray:
        """Motor targets of the nominal standing pose."""
        return standing_motor_targets_rad(self.geometry)
