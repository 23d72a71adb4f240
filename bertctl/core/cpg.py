"""The Hopf central pattern generator of the paper (eqs. hopf and cpg_traj); numpy and math only.

Four coupled oscillators, one per leg (order ``gaits.LEGS``). Each has an amplitude rho that
converges to sqrt(mu) and a phase phi whose speed is omega_swing while sin(phi) > 0 (the foot
is in the air) and omega_stance otherwise. The phase-bias matrix chooses the gait.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np

from bertctl.core.number import is_finite_number
from bertctl.errors import ConfigError, UnknownNameError

__all__ = [
    "PARAM_RANGES",
    "CpgParams",
    "CpgSettings",
    "CpgState",
    "CpgStep",
    "foot_offsets_lists",
    "foot_offsets_m",
    "hopf_rates",
    "in_swing",
    "initial_state",
    "rk4_step",
    "rk4_stepper",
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

    On Python floats, the coupling sum written out for bert's four oscillators (four values are
    too few for numpy's per-call overhead). ``rk4_stepper``, which integrates it at every control
    step, writes the same sums out once more per oscillator with the constants bound (the same
    operations in the same order, so the same bits: tests/test_scalar_math.py).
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
    """One classical Runge-Kutta step of eq. hopf; phases are wrapped to [0, 2 pi)."""
    step = rk4_stepper(params, settings, np.asarray(phase_bias_rad, dtype=float).tolist())
    rho, phi = step(state.rho.tolist(), state.phi_rad.tolist(), dt_s)
    return CpgState(rho=np.array(rho), phi_rad=np.array(phi))


CpgStep = Callable[[list[float], list[float], float], tuple[list[float], list[float]]]
"""``step(rho, phi_rad, dt_s) -> (rho, phi_rad)``: see ``rk4_stepper``."""


def rk4_stepper(params: CpgParams, settings: CpgSettings, bias: list[list[float]]) -> CpgStep:
    """``rk4_step`` set up once for a gait (the controller's, at every control step): on Python
    floats, eq. hopf's constants bound once, each oscillator's rates written out; the same float
    operations in the same order as ``hopf_rates`` and the classical RK4 sums (but for each
    oscillator's own coupling sine, a constant of the gait for a finite phase, taken once), so the
    same bits (tests/test_scalar_math.py).

    Eight values (four amplitudes, four phases) as plain floats: lists and numpy's per-call cost
    are most of the work on four oscillators. The wrap is Python's float ``%``, numpy's
    ``np.mod`` to the bit (both take ``fmod`` and add the divisor to a remainder of the other sign).
    """
    a, mu, w = settings.convergence_gain, settings.mu, settings.coupling_weight
    swing, stance, sin, two_pi = params.omega_swing_radps, params.omega_stance_radps, math.sin, 2 * math.pi
    (b00, b01, b02, b03), (b10, b11, b12, b13), (b20, b21, b22, b23), (b30, b31, b32, b33) = bias
    # an oscillator's own term, sin(phi_i - phi_i - Phi_ii): phi_i - phi_i is 0.0 for a finite
    # phase, so the sine is a constant of the gait, taken once (a non-finite phase gives NaN either way)
    s00, s11, s22, s33 = sin(0.0 - b00), sin(0.0 - b11), sin(0.0 - b22), sin(0.0 - b33)

    def rates(
        r0: float, r1: float, r2: float, r3: float, p0: float, p1: float, p2: float, p3: float
    ) -> tuple[float, ...]:
        """``hopf_rates``, the (d rho/dt, d phi/dt) of the four oscillators as eight floats."""
        return (
            a * (mu - r0 * r0) * r0,
            a * (mu - r1 * r1) * r1,
            a * (mu - r2 * r2) * r2,
            a * (mu - r3 * r3) * r3,
            (swing if sin(p0) > 0.0 else stance)
            + w * (r0 * s00 + r1 * sin(p1 - p0 - b01) + r2 * sin(p2 - p0 - b02) + r3 * sin(p3 - p0 - b03)),
            (swing if sin(p1) > 0.0 else stance)
            + w * (r0 * sin(p0 - p1 - b10) + r1 * s11 + r2 * sin(p2 - p1 - b12) + r3 * sin(p3 - p1 - b13)),
            (swing if sin(p2) > 0.0 else stance)
            + w * (r0 * sin(p0 - p2 - b20) + r1 * sin(p1 - p2 - b21) + r2 * s22 + r3 * sin(p3 - p2 - b23)),
            (swing if sin(p3) > 0.0 else stance)
            + w * (r0 * sin(p0 - p3 - b30) + r1 * sin(p1 - p3 - b31) + r2 * sin(p2 - p3 - b32) + r3 * s33),
        )

    def step(rho: list[float], phi_rad: list[float], dt_s: float) -> tuple[list[float], list[float]]:
        r0, r1, r2, r3 = rho
        p0, p1, p2, p3 = phi_rad
        h = 0.5 * dt_s
        a0, a1, a2, a3, a4, a5, a6, a7 = rates(r0, r1, r2, r3, p0, p1, p2, p3)
        b0, b1, b2, b3, b4, b5, b6, b7 = rates(
            r0 + h * a0, r1 + h * a1, r2 + h * a2, r3 + h * a3, p0 + h * a4, p1 + h * a5, p2 + h * a6, p3 + h * a7
        )
        c0, c1, c2, c3, c4, c5, c6, c7 = rates(
            r0 + h * b0, r1 + h * b1, r2 + h * b2, r3 + h * b3, p0 + h * b4, p1 + h * b5, p2 + h * b6, p3 + h * b7
        )
        h = dt_s
        d0, d1, d2, d3, d4, d5, d6, d7 = rates(
            r0 + h * c0, r1 + h * c1, r2 + h * c2, r3 + h * c3, p0 + h * c4, p1 + h * c5, p2 + h * c6, p3 + h * c7
        )
        s = dt_s / 6.0  # the classical weights: y + dt / 6 (k1 + 2 k2 + 2 k3 + k4)
        rho_new = [
            r0 + s * (a0 + 2 * b0 + 2 * c0 + d0),
            r1 + s * (a1 + 2 * b1 + 2 * c1 + d1),
            r2 + s * (a2 + 2 * b2 + 2 * c2 + d2),
            r3 + s * (a3 + 2 * b3 + 2 * c3 + d3),
        ]
        return rho_new, [
            (p0 + s * (a4 + 2 * b4 + 2 * c4 + d4)) % two_pi,
            (p1 + s * (a5 + 2 * b5 + 2 * c5 + d5)) % two_pi,
            (p2 + s * (a6 + 2 * b6 + 2 * c6 + d6)) % two_pi,
            (p3 + s * (a7 + 2 * b7 + 2 * c7 + d7)) % two_pi,
        ]

    return step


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


def foot_offsets_lists(rho: list[float], phi_rad: list[float], params: CpgParams) -> tuple[list[float], list[float]]:
    """``foot_offsets_m`` on Python floats (four legs: numpy's per-call cost is most of the
    arithmetic here), the same bits where numpy's ``sin`` and ``cos`` are libm's, as ``math``'s
    are (this build's: x86-64-v3, no AVX-512; tests/test_scalar_math.py checks it)."""
    sin, cos = math.sin, math.cos
    clearance, penetration, minus_length = params.ground_clearance_m, params.ground_penetration_m, -params.step_length_m
    x, z = [], []
    for r, p in zip(rho, phi_rad, strict=True):
        sin_phi = sin(p)
        x.append(minus_length * r * cos(p))
        z.append((clearance if sin_phi > 0.0 else penetration) * r * sin_phi)
    return x, z
