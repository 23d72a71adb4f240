"""The open-loop gait controller: CPG -> foot targets (+ residual) -> inverse kinematics -> motor targets.

This is the chain of the paper's Fig. "cpg_rl_combined". The policy's residual of eq. cpg_rl is
added by ``bertctl.core.gait_generator.CpgGenerator``; ``motor_targets_rad`` also takes one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bertctl.core import cpg
from bertctl.core.gaits import phase_bias_matrix_rad, phase_offsets_rad
from bertctl.core.kinematics import LegGeometry, inverse_kinematics_lists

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
    # on Python floats: the same bits as ``inverse_kinematics`` (see ``inverse_kinematics_lists``)
    x_list, z_list = np.asarray(x, dtype=float).tolist(), np.asarray(z, dtype=float).tolist()
    q1, q2 = inverse_kinematics_lists(x_list, z_list, geometry)
    return np.array([q1[0], q2[0], q1[1], q2[1], q1[2], q2[2], q1[3], q2[3]])  # (HIP, KNEE) per leg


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
        self._bias = np.asarray(phase_bias_matrix_rad(pattern), dtype=float).tolist()
        self._rk4_params: cpg.CpgParams | None = None
        self._rk4_settings: cpg.CpgSettings | None = None
        self.reset()

    @property
    def dt_s(self) -> float:
        """The integration (and control) period."""
        return 1.0 / self.settings.rate_hz

    def reset(self) -> None:
        """Back to small amplitude at the gait's phase offsets."""
        self.state = cpg.initial_state(self._offsets, self.settings)

    @property
    def state(self) -> cpg.CpgState:
        """The oscillators now (kept as Python floats between steps; the arrays built when read)."""
        if self._state is None:
            self._state = cpg.CpgState(rho=np.array(self._rho), phi_rad=np.array(self._phi))
        return self._state

    @state.setter
    def state(self, state: cpg.CpgState) -> None:
        self._rho, self._phi = state.rho.tolist(), state.phi_rad.tolist()
        self._state: cpg.CpgState | None = state

    def step(self) -> FootTargets:
        """Advance the oscillators by one period and return the new foot targets."""
        params, settings = self.params, self.settings
        dt_s = self.dt_s * settings.clock_scale  # CPG time: see CpgSettings.clock_scale
        if self._rk4_params is not params or self._rk4_settings is not settings:  # set up once (again if replaced)
            self._rk4_params, self._rk4_settings = params, settings
            self._rk4 = cpg.rk4_stepper(params, settings, self._bias)
        self._rho, self._phi = self._rk4(self._rho, self._phi, dt_s)
        self._state = None
        return self.foot_targets()

    def foot_targets(self) -> FootTargets:
        """Foot targets of the current state: nominal point plus eq. cpg_traj."""
        dx, dz = cpg.foot_offsets_lists(self._rho, self._phi, self.params)
        x0, z0 = self.geometry.nominal_foot_x_m, self.geometry.nominal_foot_z_m
        return FootTargets(x_m=np.array([x0 + v for v in dx]), z_m=np.array([z0 + v for v in dz]))

    def standing_targets_rad(self) -> np.ndarray:
        """Motor targets of the nominal standing pose."""
        return standing_motor_targets_rad(self.geometry)
