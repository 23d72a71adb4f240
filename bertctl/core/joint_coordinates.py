"""The paper's joint coordinates and the URDF's, and torques between them, in pure numpy.

The paper measures both angles of a leg against the trunk's vertical (the knee motor sits in the
trunk and sets the shank's orientation through a belt, see ``bertctl.core.kinematics``); the
URDF's knee joint is relative to the thigh. Eight joints, ordered ``[FR_hip, FR_knee, FL_hip,
FL_knee, HR_hip, HR_knee, HL_hip, HL_knee]``: ``HIP`` and ``KNEE`` slice them.
"""

from __future__ import annotations

import numpy as np

__all__ = ["HIP", "KNEE", "paper_from_urdf", "paper_torques_from_urdf", "urdf_from_paper", "urdf_torques_from_paper"]

HIP = slice(0, 8, 2)
KNEE = slice(1, 8, 2)


def paper_from_urdf(q_urdf: np.ndarray) -> np.ndarray:
    """Paper joint coordinates (absolute knee angle) from the URDF's relative ones.
    The same map converts velocities."""
    return _shifted(q_urdf, KNEE, HIP, 1.0)


def urdf_from_paper(q_paper: np.ndarray) -> np.ndarray:
    """Inverse of ``paper_from_urdf``."""
    return _shifted(q_paper, KNEE, HIP, -1.0)


def urdf_torques_from_paper(tau_paper: np.ndarray) -> np.ndarray:
    """Generalized URDF joint torques from torques on the paper's coordinates.

    The knee spring acts between trunk and shank, i.e. on q2 = q_hip + q_knee_rel, so by virtual
    work it loads both the hip joint and the knee joint: Q = T^T tau with T = [[1, 0], [1, 1]].
    """
    return _shifted(tau_paper, HIP, KNEE, 1.0)


def paper_torques_from_urdf(tau_urdf: np.ndarray) -> np.ndarray:
    """Inverse of ``urdf_torques_from_paper``."""
    return _shifted(tau_urdf, HIP, KNEE, -1.0)


def _shifted(values: np.ndarray, into: slice, source: slice, sign: float) -> np.ndarray:
    """A float copy of ``values`` (8,) with ``sign`` times the ``source`` joints added to ``into``."""
    shifted = np.array(values, dtype=float)
    shifted[into] += sign * shifted[source]
    return shifted
