"""The Hopf central pattern generator of the paper (eqs. hopf and cpg_traj); numpy and math only.

Four coupled oscillators, one per leg (order ``gaits.LEGS``). Each has an amplitude rho that
converges to sqrt(mu) and a phase phi whose speed is omega_swing while sin(phi) > 0 (the foot
is in the air) and omega_stance otherwise. The phase-bias matrix chooses the gait.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from bertctl.core.number import is_finite_number
from bertctl.errors import ConfigError, UnknownNameError

__all__ = [
    "PARAM_RANGES",
    "CpgParams",
    "CpgSettings",
    "CpgState",
    "foot_offsets_m",
    "hopf_rates",
    "in_swing",
    "initial_state",
    "rk4_step",
]

# Physical ranges of the five gait parameters: beyond them the foot leaves bert's workspace
# (two 8 cm segments) or a phase lasts longer than 1 s / shorter than 50 ms.
PARAM_RANGES: dict[str, tuple[float, float]] = {
    "ground_clearance_m": (0.0, 0.08),
    "ground_penetration_m": (0.0, 0.03),
    "step_length_m": (0.0, 0.06),
    "omega_swing_radps": (math.pi / 1.0, math.pi / 0.05),
    "omega_stance_radps": (math.pi / 1.0, math.pi / 0.05),
}


@dataclass(frozen=True)
class CpgParams:
    """The five parameters that shape a gait (the paper's theta).

    ``step_length_m`` is Delta x_len of eq. cpg_traj: the foot moves +/- step_length_m around the
    nominal point, so the fore-aft span of the foot ellipse is twice it. A phase that lasts T s
    has omega = pi / T (half a cycle).
    """

    ground_clearance_m: float
    ground_penetration_m: float
    step_length_m: float
    omega_swing_radps: float
    omega_stance_radps: float

    def __post_init__(self) -> None:
        for name, (low, high) in PARAM_RANGES.items():
            value = getattr(self, name)
            if not is_finite_number(value):
                raise ConfigError(f"{name} must be a finite number, got {value!r}")
            if not low <= value <= high:
                raise ConfigError(f"{name}={value:g} is outside its physical range [{low:g}, {high:g}]")
            object.__setattr__(self, name, float(value))

    @classmethod
    def names(cls) -> list[str]:
        """The parameter names, in declaration order."""
        return [f.name for f in fields(cls)]

    @classmethod
    def from_mapping(cls, values: dict[str, float]) -> CpgParams:
        """Build from a mapping; unknown or missing names raise ``ConfigError``."""
        unknown = sorted(set(values) - set(cls.names()))
        if unknown:
            raise UnknownNameError(f"unknown CPG parameter {unknown[0]!r}; known: {', '.join(cls.names())}")
        missing = [n for n in cls.names() if n not in values]
        if missing:
            raise ConfigError(f"missing CPG parameter {missing[0]!r}")
        return cls(**{n: values[n] for n in cls.names()})

    def as_dict(self) -> dict[str, float]:
        """The parameters as a plain dict."""
        return {n: float(getattr(self, n)) for n in self.names()}

    @property
    def swing_duration_s(self) -> float:
        """How long one swing phase lasts."""
        return math.pi / self.omega_swing_radps

    @property
    def stance_duration_s(self) -> float:
        """How long one stance phase lasts."""
        return math.pi / self.omega_stance_radps


@dataclass(frozen=True)
class CpgSettings:
    """Constants of the oscillator network (a published implementation: a = 50, coupling 1, 200 Hz).

    Attributes:
        convergence_gain: a in eq. hopf, the rate at which rho converges to sqrt(mu).
        mu: sqrt(mu) is the limit-cycle amplitude.
        coupling_weight: w_ij for every pair i != j.
        rate_hz: integration rate of the RK4 step.
        initial_amplitude: rho at the start of a trial (the feet start near the nominal point).
        clock_scale: CPG time per second of the robot's time. 1 integrates in real time; the
            authors' robot loop advances the CPG by int((1/60 s) / (1/200 s)) = 3 steps of 5 ms
            per 60 Hz control step, 0.9 (``RobotModel.cpg_clock_scale``).
    """

    convergence_gain: float = 50.0
    mu: float = 1.0
    coupling_weight: float = 1.0
    rate_hz: float = 200.0
    initial_amplitude: float = 0.1
    clock_scale: float = 1.0

    def __post_init__(self) -> None:
        for name in ("convergence_gain", "mu", "rate_hz", "initial_amplitude", "clock_scale"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0:
                raise ConfigError(f"CPG {name} must be positive, got {value!r}")
        if not math.isfinite(self.coupling_weight) or self.coupling_weight < 0:
            raise ConfigError(f"CPG coupling_weight must be >= 0, got {self.coupling_weight!r}")


@dataclass(frozen=True)
class CpgState:
    """Amplitudes ``rho`` (4,) and phases ``phi_rad`` (4,) of the oscillators."""

    rho: np.ndarray
    phi_rad: np.ndarray


def in_swing(phi_rad: np.ndarray) -> np.ndarray:
    """True where a leg is in swing (sin phi > 0, eq. hopf)."""
    return np.sin(phi_rad) > 0.0


def hopf_rates(
    rho: list[float],
    phi: list[float],
    params: CpgParams,
    settings: CpgSettings,
    bias: list[list[float]],
) -> tuple[list[float], list[float]]:
    """The right-hand side of eq. hopf, (d rho/dt, d phi/dt) for the four oscillators (what
    ``rk4_step`` integrates):

    d rho_i/dt = a (mu - rho_i^2) rho_i;
    d phi_i/dt = omega_i + sum_j rho_j w_ij sin(phi_j - phi_i - Phi_ij), with omega_i the swing
    frequency while sin(phi_i) > 0 and the stance frequency otherwise (w_ii plays no role:
    its term is sin(0) = 0).

    On Python floats, the coupling sum written out for bert's four oscillators: four values are
    too few for numpy's per-call overhead, and this runs four times per control step (2.6x
    faster than a generator sum, 5x faster than numpy here).
    """
    a, mu, w = settings.convergence_gain, settings.mu, settings.coupling_weight
    swing, stance = params.omega_swing_radps, params.omega_stance_radps
    sin = math.sin
    r0, r1, r2, r3 = rho
    p0, p1, p2, p3 = phi
    phi_dot = []
    for p_i, (b0, b1, b2, b3) in zip(phi, bias, strict=True):
        coupling = r0 * sin(p0 - p_i - b0) + r1 * sin(p1 - p_i - b1) + r2 * sin(p2 - p_i - b2) + r3 * sin(p3 - p_i - b3)
        phi_dot.append((swing if sin(p_i) > 0.0 else stance) + w * coupling)
    return [a * (mu - r0 * r0) * r0, a * (mu - r1 * r1) * r1, a * (mu - r2 * r2) * r2, a * (mu - r3 * r3) * r3], phi_dot


def rk4_step(
    state: CpgState,
    params: CpgParams,
    settings: CpgSettings,
    phase_bias_rad: np.ndarray,
    dt_s: float,
) -> CpgState:
    """One classical Runge-Kutta step of eq. hopf; phases are wrapped to [0, 2 pi).

    Four values a list, each written out (``_shifted``, ``_rk4_sum``): a comprehension's frame
    and zip cost more than the arithmetic here (18.6 against 23.7 us a step, the same bits).
    """
    bias = np.asarray(phase_bias_rad, dtype=float).tolist()
    r, p = state.rho.tolist(), state.phi_rad.tolist()
    half = 0.5 * dt_s
    k1r, k1p = hopf_rates(r, p, params, settings, bias)
    k2r, k2p = hopf_rates(_shifted(r, k1r, half), _shifted(p, k1p, half), params, settings, bias)
    k3r, k3p = hopf_rates(_shifted(r, k2r, half), _shifted(p, k2p, half), params, settings, bias)
    k4r, k4p = hopf_rates(_shifted(r, k3r, dt_s), _shifted(p, k3p, dt_s), params, settings, bias)
    sixth = dt_s / 6.0
    rho, phi = _rk4_sum(r, (k1r, k2r, k3r, k4r), sixth), _rk4_sum(p, (k1p, k2p, k3p, k4p), sixth)
    return CpgState(rho=np.array(rho), phi_rad=np.mod(phi, 2 * math.pi))


def _shifted(values: list[float], rates: list[float], factor: float) -> list[float]:
    """values + factor * rates, for four values."""
    return [
        values[0] + factor * rates[0],
        values[1] + factor * rates[1],
        values[2] + factor * rates[2],
        values[3] + factor * rates[3],
    ]


def _rk4_sum(values: list[float], k: tuple[list[float], ...], sixth: float) -> list[float]:
    """values + dt / 6 (k1 + 2 k2 + 2 k3 + k4), for four values."""
    k1, k2, k3, k4 = k
    return [values[i] + sixth * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) for i in (0, 1, 2, 3)]


def initial_state(phase_offsets_rad: np.ndarray, settings: CpgSettings) -> CpgState:
    """Oscillators at small amplitude, already at the gait's phase offsets."""
    return CpgState(
        rho=np.full(4, settings.initial_amplitude),
        phi_rad=np.mod(np.asarray(phase_offsets_rad, dtype=float), 2 * math.pi),
    )


def foot_offsets_m(state: CpgState, params: CpgParams) -> tuple[np.ndarray, np.ndarray]:
    """Eq. cpg_traj: foot offsets (x forward, z up) from the nominal foot point, each (4,).

    The paper's figure shows the foot moving forward in swing. With phi increasing, x = Δx ρ cos φ
    moves the foot from +Δx to -Δx during swing, so the paper's x points to the rear; in bertctl's
    body frame (x forward) that is x = -Δx ρ cos φ. The height term is the paper's exactly.
    """
    sin_phi = np.sin(state.phi_rad)
    dz = np.where(sin_phi > 0.0, params.ground_clearance_m, params.ground_penetration_m)
    x = -params.step_length_m * state.rho * np.cos(state.phi_rad)
    z = dz * state.rho * sin_phi
    return x, z
