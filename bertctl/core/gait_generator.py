"""Foot-target generators: where the episode loop asks, every CPG period, for the feet to go.

A generator turns the policy's latest action (or none, in a plain trial) into foot targets, one
control period at a time. Two ship here: ``CpgGenerator``, the CPG plus the policy's bounded
residual (eq. cpg_rl), and ``ScratchGenerator``, the RL-from-scratch baseline, where the action
is the whole foot target inside the CPG's own workspace.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from bertctl.core.controller import CpgController, FootTargets
from bertctl.core.cpg import CpgParams, CpgSettings
from bertctl.core.kinematics import LegGeometry

__all__ = [
    "SCRATCH_SCALE_M",
    "SCRATCH_Z_RANGE_M",
    "CpgGenerator",
    "FootTargetGenerator",
    "GeneratorFactory",
    "ScratchGenerator",
]

# The CPG's workspace (search-space bounds): step length up to 6 cm, clearance up to 8 cm,
# penetration up to 3 cm. The scratch policy's action spans the same box.
SCRATCH_SCALE_M = 0.06
SCRATCH_Z_RANGE_M = (-0.03, 0.08)
# The phase a generator without oscillators shows the policy: sin -1, cos 0, "no phase".
_NO_PHASE_RAD = -np.pi / 2


class FootTargetGenerator(Protocol):
    """Foot targets, one period ``dt_s`` at a time, from the policy's latest action.

    An action is (8,) in [-1, 1]: x offsets of the four feet, then z offsets. ``None`` means no
    policy (a plain trial).
    """

    dt_s: float
    params: CpgParams | None  # the CPG parameters the targets come from; None without a CPG

    def reset(self) -> None:
        """Back to the start of an episode."""
        ...

    def step(self, action: np.ndarray | None = None) -> FootTargets:
        """Advance one period and return the foot targets to command for it."""
        ...

    def foot_targets(self) -> FootTargets:
        """The generator's own targets now (the observation's "desired foot positions")."""
        ...

    def phase_rad(self) -> np.ndarray:
        """The phase (4,) the observation shows the policy."""
        ...

    def signals(self) -> dict[str, np.ndarray]:
        """Internal signals kept in a recorded trajectory (the CPG's amplitudes and phases)."""
        ...


class CpgGenerator:
    """The CPG, plus the policy's residual in the CPG's foot coordinates (eq. cpg_rl).

    Args:
        controller: the CPG controller (its rate is the loop's).
        residual_scale_m: the largest offset an action of 1 means, per axis (x, z).
    """

    def __init__(self, controller: CpgController, residual_scale_m: tuple[float, float] = (0.0, 0.0)) -> None:
        self.controller = controller
        self.params: CpgParams | None = controller.params
        self.dt_s = controller.dt_s
        self.residual_scale_m = np.asarray(residual_scale_m, dtype=float)

    def reset(self) -> None:
        self.controller.reset()

    def step(self, action: np.ndarray | None = None) -> FootTargets:
        feet = self.controller.step()
        if action is None:
            return feet
        # eq. cpg_rl: x_des = CPG x + pi_x(s), z_des = CPG z + pi_z(s)
        offset_m = self.residual_scale_m[:, None] * np.reshape(action, (2, 4))
        return FootTargets(x_m=feet.x_m + offset_m[0], z_m=feet.z_m + offset_m[1])

    def foot_targets(self) -> FootTargets:
        return self.controller.foot_targets()

    def phase_rad(self) -> np.ndarray:
        return self.controller.state.phi_rad

    def signals(self) -> dict[str, np.ndarray]:
        state = self.controller.state
        return {"cpg_rho": state.rho, "cpg_phi_rad": state.phi_rad}


class ScratchGenerator:
    """No CPG: the action is the whole foot target, x = nominal ± ``SCRATCH_SCALE_M`` and z from
    ``SCRATCH_Z_RANGE_M`` about the nominal point; without an action the feet hold still.

    Args:
        geometry: the legs (their nominal foot point).
        rate_hz: the loop's rate (the CPG's, so that both baselines step alike).
    """

    params: CpgParams | None = None

    def __init__(self, geometry: LegGeometry, rate_hz: float = CpgSettings().rate_hz) -> None:
        self.geometry = geometry
        self.dt_s = 1.0 / rate_hz
        self.reset()

    def reset(self) -> None:
        g = self.geometry
        self._feet = FootTargets(x_m=np.full(4, g.nominal_foot_x_m), z_m=np.full(4, g.nominal_foot_z_m))

    def step(self, action: np.ndarray | None = None) -> FootTargets:
        if action is not None:
            a, g = np.reshape(action, (2, 4)), self.geometry
            low, high = SCRATCH_Z_RANGE_M
            z = g.nominal_foot_z_m + low + (a[1] + 1.0) * 0.5 * (high - low)
            self._feet = FootTargets(x_m=g.nominal_foot_x_m + a[0] * SCRATCH_SCALE_M, z_m=z)
        return self._feet

    def foot_targets(self) -> FootTargets:
        return self._feet

    def phase_rad(self) -> np.ndarray:
        return np.full(4, _NO_PHASE_RAD)

    def signals(self) -> dict[str, np.ndarray]:
        return {}


GeneratorFactory = Callable[[LegGeometry], FootTargetGenerator]
"""Builds a generator for a backend's legs (the env makes its backend first, then its generator)."""
