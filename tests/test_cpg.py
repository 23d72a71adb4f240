"""Tests of the Hopf CPG (eq. hopf, eq. cpg_traj) and the gait phase patterns."""

import math

import numpy as np
import pytest

from bertctl.core import gaits
from bertctl.core.cpg import (
    PARAM_RANGES,
    CpgParams,
    CpgSettings,
    CpgState,
    foot_offsets_m,
    hopf_rates,
    in_swing,
    initial_state,
    rk4_step,
)
from bertctl.errors import ConfigError, UnknownNameError

RATE_HZ = 200.0
DT_S = 1.0 / RATE_HZ
SETTINGS = CpgSettings(rate_hz=RATE_HZ)
# Paper's hand-tuned trot: swing 0.14 s, symmetric stance, 2.5 cm step.
TROT = CpgParams(
    ground_clearance_m=0.034,
    ground_penetration_m=0.014,
    step_length_m=0.025,
    omega_swing_radps=math.pi / 0.14,
    omega_stance_radps=math.pi / 0.14,
)
# Paper's hand-tuned pronk: swing 0.18 s, stance 0.15 s, no step.
PRONK = CpgParams(
    ground_clearance_m=0.034,
    ground_penetration_m=0.02,
    step_length_m=0.0,
    omega_swing_radps=math.pi / 0.18,
    omega_stance_radps=math.pi / 0.15,
)
VALID = TROT.as_dict()
FR, FL, HR, HL = range(4)


def wrap(angle: np.ndarray | float) -> np.ndarray:
    """Wrap to (-pi, pi] through atan2 (independent of the library's wrapping)."""
    a = np.asarray(angle, dtype=float)
    return np.arctan2(np.sin(a), np.cos(a))


def integrate(
    state: CpgState, params: CpgParams, pattern: str, seconds: float, settings: CpgSettings = SETTINGS
) -> CpgState:
    """Run rk4_step at 200 Hz for ``seconds``."""
    bias = gaits.phase_bias_matrix_rad(pattern)
    for _ in range(round(seconds * RATE_HZ)):
        state = rk4_step(state, params, settings, bias, DT_S)
    return state


def random_state(seed: int) -> CpgState:
    """Small amplitudes and uniformly random phases."""
    rng = np.random.default_rng(seed)
    return CpgState(rho=np.full(4, 0.1), phi_rad=rng.uniform(0.0, 2 * math.pi, size=4))


def locked_state(pattern: str, theta_rad: float, rho: float = 1.0) -> CpgState:
    """The limit cycle: phi_i = theta + offset_i, rho = sqrt(mu)."""
    phi = np.mod(theta_rad + gaits.phase_offsets_rad(pattern), 2 * math.pi)
    return CpgState(rho=np.full(4, rho), phi_rad=phi)


# --- locking ---------------------------------------------------------------------------------


def assert_trot_locked(phi: np.ndarray) -> None:
    """FR with HL, FL with HR, and the two diagonals half a cycle apart."""
    assert abs(wrap(phi[FR] - phi[HL])) < 0.05
    assert abs(wrap(phi[FL] - phi[HR])) < 0.05
    assert abs(abs(wrap(phi[FR] - phi[FL])) - math.pi) < 0.05


def test_trot_diagonals_lock_from_initial_state() -> None:
    """Started at the trot's offsets, the diagonals stay locked and pi apart for 3 s."""
    state = integrate(initial_state(gaits.phase_offsets_rad("trot"), SETTINGS), TROT, "trot", 3.0)
    assert_trot_locked(state.phi_rad)


def test_pronk_phases_equal_from_initial_state() -> None:
    """Started at the pronk's offsets, all four legs stay in phase for 3 s."""
    state = integrate(initial_state(gaits.phase_offsets_rad("pronk"), SETTINGS), PRONK, "pronk", 3.0)
    assert np.all(np.abs(wrap(state.phi_rad - state.phi_rad[0])) < 0.05)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_trot_locks_from_random_phases(seed: int) -> None:
    """The coupling pulls random initial phases into the trot within 3 s."""
    start = random_state(seed)
    assert not np.allclose(wrap(start.phi_rad[FR] - start.phi_rad[HL]), 0.0, atol=0.05)
    assert_trot_locked(integrate(start, TROT, "trot", 3.0).phi_rad)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pronk_locks_from_random_phases(seed: int) -> None:
    """The coupling pulls random initial phases into the pronk, despite swing != stance speed."""
    state = integrate(random_state(seed), PRONK, "pronk", 3.0)
    assert np.all(np.abs(wrap(state.phi_rad - state.phi_rad[0])) < 0.05)


@pytest.mark.parametrize("pattern", ["walk", "pace", "bound"])
@pytest.mark.parametrize("seed", [3, 4])
def test_bias_matrix_locks_at_pattern_offsets(pattern: str, seed: int) -> None:
    """From random phases the network settles at phi_j - phi_FR = PHASE_OFFSETS_RAD[pattern][j]."""
    state = integrate(random_state(seed), TROT, pattern, 3.0)
    relative = state.phi_rad - state.phi_rad[FR]
    expected = np.array(gaits.PHASE_OFFSETS_RAD[pattern])
    assert np.all(np.abs(wrap(relative - expected)) < 0.05)


@pytest.mark.parametrize("mu", [1.0, 0.64])
def test_amplitude_converges_to_sqrt_mu(mu: float) -> None:
    """rho -> sqrt(mu) for every oscillator (eq. hopf)."""
    settings = CpgSettings(rate_hz=RATE_HZ, mu=mu)
    state = integrate(random_state(7), TROT, "trot", 3.0, settings)
    np.testing.assert_allclose(state.rho, math.sqrt(mu), atol=1e-6)


def test_amplitude_follows_closed_form_solution() -> None:
    """rho_dot = a(mu - rho^2) rho has rho^2(t) = mu / (1 + (mu/rho0^2 - 1) exp(-2 a mu t))."""
    settings = CpgSettings(rate_hz=RATE_HZ, mu=0.64, initial_amplitude=0.1)
    state = initial_state(gaits.phase_offsets_rad("pronk"), settings)
    t_s = 0.05
    state = integrate(state, PRONK, "pronk", t_s, settings)
    a, mu, rho0 = settings.convergence_gain, settings.mu, settings.initial_amplitude
    exact = math.sqrt(mu / (1 + (mu / rho0**2 - 1) * math.exp(-2 * a * mu * t_s)))
    np.testing.assert_allclose(state.rho, exact, atol=5e-4)


# --- the right-hand side ---------------------------------------------------------------------


def derivatives(
    rho: np.ndarray, phi_rad: np.ndarray, params: CpgParams, settings: CpgSettings, bias_rad: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``hopf_rates`` (what ``rk4_step`` integrates) on arrays."""
    rho_dot, phi_dot = hopf_rates(rho.tolist(), phi_rad.tolist(), params, settings, bias_rad.tolist())
    return np.array(rho_dot), np.array(phi_dot)


@pytest.mark.parametrize("pattern", sorted(gaits.PHASE_OFFSETS_RAD))
@pytest.mark.parametrize("theta_rad", [0.3, 1.2, 2.0, 3.5, 4.4, 5.9])
def test_locked_phase_velocity_is_omega_of_the_phase(pattern: str, theta_rad: float) -> None:
    """On the limit cycle coupling vanishes: phi_dot = omega_swing if sin(phi) > 0 else omega_stance."""
    state = locked_state(pattern, theta_rad)
    rho_dot, phi_dot = derivatives(state.rho, state.phi_rad, PRONK, SETTINGS, gaits.phase_bias_matrix_rad(pattern))
    swing = np.sin(state.phi_rad) > 0
    expected = np.where(swing, PRONK.omega_swing_radps, PRONK.omega_stance_radps)
    np.testing.assert_allclose(phi_dot, expected, atol=1e-9)
    np.testing.assert_allclose(rho_dot, 0.0, atol=1e-12)


def test_derivatives_match_eq_hopf_term_by_term() -> None:
    """hopf_rates() equals eq. hopf written out with explicit sums, for an arbitrary state."""
    rng = np.random.default_rng(11)
    settings = CpgSettings(convergence_gain=30.0, mu=0.81, coupling_weight=0.7)
    rho = rng.uniform(0.05, 1.5, size=4)
    phi = rng.uniform(0.0, 2 * math.pi, size=4)
    bias = gaits.phase_bias_matrix_rad("walk")
    rho_dot, phi_dot = derivatives(rho, phi, PRONK, settings, bias)
    for i in range(4):
        omega = PRONK.omega_swing_radps if math.sin(phi[i]) > 0 else PRONK.omega_stance_radps
        coupling = sum(rho[j] * 0.7 * math.sin(phi[j] - phi[i] - bias[i, j]) for j in range(4) if j != i)
        assert phi_dot[i] == pytest.approx(omega + coupling, abs=1e-12)
        assert rho_dot[i] == pytest.approx(30.0 * (0.81 - rho[i] ** 2) * rho[i], abs=1e-12)


def test_lagging_leg_speeds_up() -> None:
    """A leg behind its locked phase runs faster than omega, one ahead runs slower."""
    state = locked_state("pronk", 1.0)
    phi = state.phi_rad.copy()
    phi[HR] -= 0.2
    phi[HL] += 0.2
    _, phi_dot = derivatives(state.rho, phi, TROT, SETTINGS, gaits.phase_bias_matrix_rad("pronk"))
    assert phi_dot[HR] > TROT.omega_swing_radps
    assert phi_dot[HL] < TROT.omega_swing_radps


def test_locked_phase_advances_linearly() -> None:
    """With equal swing and stance speeds, the locked phases advance by exactly omega * t."""
    start = locked_state("trot", 0.4)
    state = integrate(start, TROT, "trot", 1.0)
    expected = start.phi_rad + TROT.omega_swing_radps * round(1.0 * RATE_HZ) * DT_S
    np.testing.assert_allclose(wrap(state.phi_rad - expected), 0.0, atol=1e-9)


def test_rk4_step_wraps_phases() -> None:
    """Phases returned by rk4_step lie in [0, 2 pi)."""
    state = integrate(random_state(5), PRONK, "trot", 1.3)
    assert np.all((state.phi_rad >= 0.0) & (state.phi_rad < 2 * math.pi))


def test_swing_and_stance_durations() -> None:
    """Time with sin(phi) > 0 in one cycle is pi/omega_swing, the rest pi/omega_stance (within a step)."""
    state = locked_state("pronk", 0.5 * math.pi)
    bias = gaits.phase_bias_matrix_rad("pronk")
    swing = []
    for _ in range(round(1.5 * RATE_HZ)):
        state = rk4_step(state, PRONK, SETTINGS, bias, DT_S)
        swing.append(bool(in_swing(state.phi_rad)[FR]))
    flags = np.array(swing)
    lift_offs = np.flatnonzero(~flags[:-1] & flags[1:]) + 1
    touch_downs = np.flatnonzero(flags[:-1] & ~flags[1:]) + 1
    first_lift = lift_offs[0]
    touch = touch_downs[touch_downs > first_lift][0]
    next_lift = lift_offs[lift_offs > touch][0]
    assert (touch - first_lift) * DT_S == pytest.approx(PRONK.swing_duration_s, abs=DT_S)
    assert (next_lift - touch) * DT_S == pytest.approx(PRONK.stance_duration_s, abs=DT_S)


def test_walk_lift_off_order_is_the_documented_lateral_sequence() -> None:
    """The walk lifts its legs in the documented order HL -> FL -> HR -> FR (cyclically)."""
    state = locked_state("walk", 0.01)
    bias = gaits.phase_bias_matrix_rad("walk")
    previous = in_swing(state.phi_rad)
    order: list[int] = []
    for _ in range(round(2.0 * TROT.swing_duration_s * RATE_HZ) + 2):
        state = rk4_step(state, TROT, SETTINGS, bias, DT_S)
        now = in_swing(state.phi_rad)
        order.extend(int(i) for i in np.flatnonzero(~previous & now))
        previous = now
    assert len(order) >= 4
    first = order[:4]
    documented = [HL, FL, HR, FR]
    start = documented.index(first[0])
    assert first == documented[start:] + documented[:start]


# --- the phase-bias matrices -----------------------------------------------------------------


@pytest.mark.parametrize("pattern", gaits.pattern_names())
def test_phase_bias_matrix_is_antisymmetric_offset_difference(pattern: str) -> None:
    """Phi[i, j] = offset_j - offset_i, so Phi = -Phi^T with a zero diagonal."""
    bias = gaits.phase_bias_matrix_rad(pattern)
    offsets = gaits.PHASE_OFFSETS_RAD[pattern]
    assert bias.shape == (4, 4)
    np.testing.assert_array_equal(bias, -bias.T)
    for i in range(4):
        for j in range(4):
            assert bias[i, j] == pytest.approx(offsets[j] - offsets[i])


def test_pronk_bias_matrix_is_all_zero() -> None:
    """All four legs in phase: no pair has a bias of pi (a published implementation used pi)."""
    np.testing.assert_array_equal(gaits.phase_bias_matrix_rad("pronk"), np.zeros((4, 4)))


def test_trot_offsets_pair_the_diagonals() -> None:
    """Trot: FR with HL and FL with HR in phase, the diagonals pi apart."""
    offsets = gaits.phase_offsets_rad("trot")
    assert offsets[FR] == offsets[HL]
    assert offsets[FL] == offsets[HR]
    assert abs(wrap(offsets[FL] - offsets[FR])) == pytest.approx(math.pi)


def test_unknown_pattern_raises() -> None:
    """An unknown pattern name is an UnknownNameError for offsets and bias matrix alike."""
    with pytest.raises(UnknownNameError):
        gaits.phase_offsets_rad("gallop")
    with pytest.raises(UnknownNameError):
        gaits.phase_bias_matrix_rad("gallop")


# --- CpgParams and CpgSettings validation ----------------------------------------------------


@pytest.mark.parametrize("name", list(PARAM_RANGES))
@pytest.mark.parametrize("side", ["below", "above"])
def test_params_out_of_range_raise(name: str, side: str) -> None:
    """A value just outside its physical range raises ConfigError."""
    low, high = PARAM_RANGES[name]
    value = low - 1e-6 if side == "below" else high + 1e-6
    with pytest.raises(ConfigError):
        CpgParams(**{**VALID, name: value})


@pytest.mark.parametrize("name", list(PARAM_RANGES))
def test_params_range_bounds_are_accepted(name: str) -> None:
    """The range bounds themselves are valid values."""
    low, high = PARAM_RANGES[name]
    assert getattr(CpgParams(**{**VALID, name: low}), name) == low
    assert getattr(CpgParams(**{**VALID, name: high}), name) == high


@pytest.mark.parametrize("value", [math.nan, math.inf, False, True, "0.01", None])
def test_params_non_numbers_raise(value: object) -> None:
    """NaN, infinity, bools (even False, which is in range as 0) and non-numbers raise ConfigError."""
    with pytest.raises(ConfigError):
        CpgParams(**{**VALID, "ground_penetration_m": value})


def test_from_mapping_unknown_name_raises_unknown_name_error() -> None:
    """An unknown parameter name is an UnknownNameError (a ConfigError)."""
    with pytest.raises(UnknownNameError):
        CpgParams.from_mapping({**VALID, "stride_m": 0.02})


def test_from_mapping_missing_name_raises() -> None:
    """A missing parameter is a ConfigError."""
    values = dict(VALID)
    del values["omega_stance_radps"]
    with pytest.raises(ConfigError):
        CpgParams.from_mapping(values)


def test_from_mapping_round_trips_as_dict() -> None:
    """from_mapping(as_dict()) rebuilds equal parameters."""
    assert CpgParams.from_mapping(PRONK.as_dict()) == PRONK


def test_from_mapping_rejects_bool() -> None:
    """A bool is not a parameter value, through from_mapping as through the constructor."""
    with pytest.raises(ConfigError):
        CpgParams.from_mapping({**VALID, "ground_penetration_m": False})


def test_from_mapping_rejects_non_numeric_string() -> None:
    """A non-numeric value is a ConfigError, not a crash."""
    with pytest.raises(ConfigError):
        CpgParams.from_mapping({**VALID, "step_length_m": "long"})


def test_error_classes_are_config_errors() -> None:
    """UnknownNameError is a ConfigError, so one except clause catches both."""
    assert issubclass(UnknownNameError, ConfigError)


def test_durations_are_half_cycles() -> None:
    """A phase that lasts T s has omega = pi / T."""
    assert PRONK.swing_duration_s == pytest.approx(0.18)
    assert PRONK.stance_duration_s == pytest.approx(0.15)


@pytest.mark.parametrize("name", ["convergence_gain", "mu", "rate_hz", "initial_amplitude"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan])
def test_settings_non_positive_raise(name: str, value: float) -> None:
    """Gain, mu, rate and initial amplitude must be positive."""
    with pytest.raises(ConfigError):
        CpgSettings(**{name: value})


@pytest.mark.parametrize("value", [-0.1, math.nan])
def test_settings_negative_coupling_raises(value: float) -> None:
    """The coupling weight may be 0 but not negative."""
    assert CpgSettings(coupling_weight=0.0).coupling_weight == 0.0
    with pytest.raises(ConfigError):
        CpgSettings(coupling_weight=value)


# --- eq. cpg_traj ------------------------------------------------------------------------------

PHASES = np.linspace(0.0, 2 * math.pi, 721)[:-1]  # includes 0, pi/2, pi, 3 pi/2


def offsets_over_cycle(params: CpgParams, rho: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Foot offsets of one leg over a grid of phases (four legs at a time)."""
    xs, zs = [], []
    for chunk in PHASES.reshape(-1, 4):
        x, z = foot_offsets_m(CpgState(rho=np.full(4, rho), phi_rad=chunk), params)
        xs.append(x)
        zs.append(z)
    return np.concatenate(xs), np.concatenate(zs)


def test_foot_lifts_only_in_swing() -> None:
    """z > 0 exactly where sin(phi) > 0 (the foot is in the air)."""
    _, z = offsets_over_cycle(TROT)
    np.testing.assert_array_equal(z > 0, np.sin(PHASES) > 0)


def test_foot_height_extremes_are_clearance_and_penetration() -> None:
    """At rho = 1, max z = clearance (swing) and min z = -penetration (stance)."""
    _, z = offsets_over_cycle(TROT)
    assert z.max() == pytest.approx(TROT.ground_clearance_m, abs=1e-12)
    assert z.min() == pytest.approx(-TROT.ground_penetration_m, abs=1e-12)
    swing = np.sin(PHASES) > 0
    assert np.abs(z[~swing]).max() == pytest.approx(TROT.ground_penetration_m, abs=1e-12)


def test_foot_x_spans_plus_minus_step_length() -> None:
    """x runs over [-step_length, +step_length] at rho = 1, and scales with rho."""
    x, _ = offsets_over_cycle(TROT)
    assert x.max() == pytest.approx(TROT.step_length_m, abs=1e-12)
    assert x.min() == pytest.approx(-TROT.step_length_m, abs=1e-12)
    x_half, z_half = offsets_over_cycle(TROT, rho=0.5)
    np.testing.assert_allclose(x_half, 0.5 * x, atol=1e-15)
    _, z = offsets_over_cycle(TROT)
    np.testing.assert_allclose(z_half, 0.5 * z, atol=1e-15)


def test_swing_moves_foot_forward_and_stance_backward() -> None:
    """x increases while sin(phi) > 0 (foot swings forward) and decreases in stance."""
    x, _ = offsets_over_cycle(TROT)
    phase = PHASES
    swing = (phase > 0) & (phase < math.pi)
    stance = phase > math.pi
    assert np.all(np.diff(x[swing]) > 0)
    assert np.all(np.diff(x[stance]) < 0)


def test_zero_step_length_keeps_foot_in_place() -> None:
    """The pronk's step length of 0 gives x = 0 at every phase."""
    x, _ = offsets_over_cycle(PRONK)
    np.testing.assert_array_equal(np.abs(x), 0.0)


def test_initial_state_wraps_offsets_and_uses_initial_amplitude() -> None:
    """initial_state puts rho at initial_amplitude and the phases at the offsets mod 2 pi."""
    settings = CpgSettings(initial_amplitude=0.2)
    state = initial_state(np.array([0.0, -math.pi / 2, 3 * math.pi, 1.0]), settings)
    np.testing.assert_array_equal(state.rho, 0.2)
    np.testing.assert_allclose(state.phi_rad, [0.0, 1.5 * math.pi, math.pi, 1.0], atol=1e-12)
