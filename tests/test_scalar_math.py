"""The control step's Python-float paths give numpy's bits: the CPG's RK4 step, its foot offsets
and the inverse kinematics run on Python floats (``math`` and complex ``abs``, libm's) because
numpy's per-call cost is most of the work on four legs; simulated numbers must stay identical
digit for digit, so each float function is checked against numpy's on many random inputs, and
each list path against its array form.

A numpy built with other vector kernels (AVX-512's SVML, say) could round ``sin`` or ``arccos``
differently from libm in the last bit: these tests then fail, and say which function differs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bertctl.core import cpg
from bertctl.core.controller import CpgController, motor_targets_rad
from bertctl.core.gaits import phase_bias_matrix_rad
from bertctl.core.kinematics import LegGeometry, inverse_kinematics, inverse_kinematics_lists

N = 20_000
RNG_SEED = 28


def _bits(values: np.ndarray | list[float]) -> np.ndarray:
    return np.asarray(values, dtype=float).view(np.int64)


@pytest.mark.parametrize(
    ("name", "numpy_call", "scalar_call", "ranges"),
    [
        ("sin", np.sin, math.sin, [(-50.0, 50.0)]),
        ("cos", np.cos, math.cos, [(-50.0, 50.0)]),
        ("arctan2", np.arctan2, math.atan2, [(-0.2, 0.2), (-0.2, 0.2)]),
        ("arccos", np.arccos, math.acos, [(-1.0, 1.0)]),
        ("hypot", np.hypot, lambda x, z: abs(complex(x, z)), [(-0.2, 0.2), (-0.2, 0.2)]),
        ("mod 2 pi", lambda p: np.mod(p, 2 * math.pi), lambda p: p % (2 * math.pi), [(-20.0, 40.0)]),
    ],
)
def test_scalar_function_matches_numpy_bit_for_bit(name, numpy_call, scalar_call, ranges) -> None:
    rng = np.random.default_rng(RNG_SEED)
    args = [rng.uniform(low, high, N) for low, high in ranges]
    expected = _bits(numpy_call(*(a[:4] for a in args)).tolist() + numpy_call(*(a[4:] for a in args)).tolist())
    got = _bits([scalar_call(*(float(a[i]) for a in args)) for i in range(N)])
    assert np.count_nonzero(got != expected) == 0, f"{name}: math and numpy round differently on this build"


def test_math_hypot_is_not_numpy_hypot() -> None:
    """Why the kinematics take ``abs(complex(x, z))``: ``math.hypot`` rounds otherwise."""
    rng = np.random.default_rng(RNG_SEED)
    x, z = rng.uniform(-0.2, 0.2, N), rng.uniform(-0.2, 0.2, N)
    differ = _bits([math.hypot(a, b) for a, b in zip(x.tolist(), z.tolist(), strict=True)]) != _bits(np.hypot(x, z))
    assert differ.any()


@pytest.mark.parametrize("knee_forward", [True, False])
def test_inverse_kinematics_lists_match_the_array_form(knee_forward: bool) -> None:
    """Every reach: inside the workspace, beyond it (clamped) and too short (clamped)."""
    geometry = LegGeometry(knee_forward=knee_forward)
    rng = np.random.default_rng(RNG_SEED)
    x, z = rng.uniform(-0.2, 0.2, N), rng.uniform(-0.2, 0.05, N)
    q1, q2 = inverse_kinematics(x, z, geometry)
    for start in range(0, N, 4):
        got = inverse_kinematics_lists(x[start : start + 4].tolist(), z[start : start + 4].tolist(), geometry)
        np.testing.assert_array_equal(_bits(got[0]), _bits(q1[start : start + 4]))
        np.testing.assert_array_equal(_bits(got[1]), _bits(q2[start : start + 4]))


def test_inverse_kinematics_lists_give_numpy_nan_out_of_acos_range() -> None:
    """A leg whose short reach leaves arccos's domain: NaN, as numpy gives (``math.acos`` raises)."""
    geometry = LegGeometry(thigh_length_m=0.1, shank_length_m=0.04, min_reach_m=0.03, nominal_foot_z_m=-0.1)
    with np.errstate(invalid="ignore"):
        q1, q2 = inverse_kinematics(np.array([0.0]), np.array([-0.031]), geometry)
        got = inverse_kinematics_lists([0.0], [-0.031], geometry)
    assert math.isnan(q1[0]) and math.isnan(got[0][0])
    np.testing.assert_array_equal(_bits(got[0]), _bits(q1))
    np.testing.assert_array_equal(_bits(got[1]), _bits(q2))


@pytest.mark.parametrize("pattern", ["trot", "pronk"])
def test_rk4_stepper_and_foot_offsets_match_hopf_rates_on_arrays(pattern: str) -> None:
    """The stepper against eq. hopf's rates summed the classical way on numpy arrays, 2 s of steps."""
    params = cpg.CpgParams(0.04, 0.01, 0.03, math.pi / 0.12, math.pi / 0.2)
    settings = cpg.CpgSettings()
    bias = phase_bias_matrix_rad(pattern)
    state = cpg.initial_state(np.zeros(4), settings)
    step = cpg.rk4_stepper(params, settings, np.asarray(bias, dtype=float).tolist())
    rho, phi, dt_s = state.rho.tolist(), state.phi_rad.tolist(), 1.0 / settings.rate_hz
    for _ in range(400):
        expected = _rk4_on_arrays(np.array(rho), np.array(phi), params, settings, bias, dt_s)
        rho, phi = step(rho, phi, dt_s)
        np.testing.assert_array_equal(_bits(rho), _bits(expected.rho))
        np.testing.assert_array_equal(_bits(phi), _bits(expected.phi_rad))
        x, z = cpg.foot_offsets_lists(rho, phi, params)
        x_ref, z_ref = cpg.foot_offsets_m(expected, params)
        np.testing.assert_array_equal(_bits(x), _bits(x_ref))
        np.testing.assert_array_equal(_bits(z), _bits(z_ref))


def _rk4_on_arrays(rho, phi, params, settings, bias, dt_s) -> cpg.CpgState:
    """The RK4 step written on numpy arrays, eq. hopf as ``hopf_rates`` states it."""

    def rates(r: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a, mu, w = settings.convergence_gain, settings.mu, settings.coupling_weight
        omega = np.where(np.sin(p) > 0.0, params.omega_swing_radps, params.omega_stance_radps)
        terms = r[None, :] * np.sin(p[None, :] - p[:, None] - np.asarray(bias))
        coupling = ((terms[:, 0] + terms[:, 1]) + terms[:, 2]) + terms[:, 3]  # left to right, as written
        return a * (mu - r * r) * r, omega + w * coupling

    k1 = rates(rho, phi)
    k2 = rates(rho + 0.5 * dt_s * k1[0], phi + 0.5 * dt_s * k1[1])
    k3 = rates(rho + 0.5 * dt_s * k2[0], phi + 0.5 * dt_s * k2[1])
    k4 = rates(rho + dt_s * k3[0], phi + dt_s * k3[1])
    sixth = dt_s / 6.0
    stages = zip((rho, phi), k1, k2, k3, k4, strict=True)
    new = [y + sixth * (d1 + 2 * d2 + 2 * d3 + d4) for y, d1, d2, d3, d4 in stages]
    return cpg.CpgState(rho=new[0], phi_rad=np.mod(new[1], 2 * math.pi))


def test_controller_motor_targets_match_the_array_chain() -> None:
    """A controller's foot targets and motor targets, step after step, as the array functions give them."""
    params = cpg.CpgParams(0.04, 0.01, 0.03, math.pi / 0.12, math.pi / 0.2)
    geometry = LegGeometry()
    controller = CpgController("trot", params, geometry)
    for _ in range(300):
        feet = controller.step()
        dx, dz = cpg.foot_offsets_m(controller.state, params)
        np.testing.assert_array_equal(_bits(feet.x_m), _bits(geometry.nominal_foot_x_m + dx))
        np.testing.assert_array_equal(_bits(feet.z_m), _bits(geometry.nominal_foot_z_m + dz))
        q1, q2 = inverse_kinematics(feet.x_m, feet.z_m, geometry)
        targets = motor_targets_rad(feet, geometry)
        np.testing.assert_array_equal(_bits(targets[0::2]), _bits(q1))
        np.testing.assert_array_equal(_bits(targets[1::2]), _bits(q2))
