"""Gait patterns: the phase offsets of the four legs and the CPG phase-bias matrix they imply.

Leg order everywhere in bertctl is ``LEGS = ("FR", "FL", "HR", "HL")``.
"""

from __future__ import annotations

import math

import numpy as np

from bertctl.errors import UnknownNameError

__all__ = ["LEGS", "PHASE_OFFSETS_RAD", "pattern_names", "phase_bias_matrix_rad", "phase_offsets_rad"]

LEGS: tuple[str, str, str, str] = ("FR", "FL", "HR", "HL")

_PI = math.pi
# Phase of each leg (FR, FL, HR, HL) relative to FR, in rad. At the limit cycle of eq. hopf,
# phi_j - phi_i = Phi_ij, so Phi_ij = offset_j - offset_i.
PHASE_OFFSETS_RAD: dict[str, tuple[float, float, float, float]] = {
    # Trot: FR in phase with HL, the diagonals half a cycle apart (paper, Background).
    "trot": (0.0, _PI, _PI, 0.0),
    # Pronk: all four legs in phase (Phi = 0 for every pair).
    "pronk": (0.0, 0.0, 0.0, 0.0),
    # Pace: the legs of one side together, the two sides half a cycle apart.
    "pace": (0.0, _PI, 0.0, _PI),
    # Bound: the front pair together, the hind pair half a cycle later.
    "bound": (0.0, 0.0, _PI, _PI),
    # Lateral-sequence walk: HL, FL, HR, FR lift off a quarter cycle apart. A leg whose phase
    # leads by an extra quarter cycle lifts off a quarter cycle earlier.
    "walk": (0.0, _PI, 0.5 * _PI, 1.5 * _PI),
}


def pattern_names() -> list[str]:
    """Names of the gait patterns bertctl knows."""
    return sorted(PHASE_OFFSETS_RAD)


def phase_offsets_rad(pattern: str) -> np.ndarray:
    """Phase offsets (4,) of the legs for ``pattern``.

    Raises:
        UnknownNameError: ``pattern`` is not in ``PHASE_OFFSETS_RAD``.
    """
    try:
        return np.array(PHASE_OFFSETS_RAD[pattern], dtype=float)
    except KeyError:
        raise UnknownNameError(f"unknown gait pattern {pattern!r}; known: {', '.join(pattern_names())}") from None


def phase_bias_matrix_rad(pattern: str) -> np.ndarray:
    """The phase-bias matrix Phi (4, 4) of eq. hopf, with Phi[i, j] = offset_j - offset_i."""
    offsets = phase_offsets_rad(pattern)
    return offsets[None, :] - offsets[:, None]
