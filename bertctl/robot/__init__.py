"""Running the robot: the backend protocol, the PyBullet backend, the backend factory and the episode loop.

Imports ``bertctl.core`` and ``bertctl.hardware`` only.
"""

from bertctl._lazy import lazy_exports

_EXPORTS = {
    "BACKENDS": "factory",
    "Backend": "backend",
    "JOINT_NAMES": "pybullet_sim",
    "PyBulletSim": "pybullet_sim",
    "SimSettings": "pybullet_sim",
    "SimulationRequest": "simulation",
    "TERMINATIONS": "trial",
    "TrialResult": "trial",
    "TrialSettings": "trial",
    "apply_push": "trial",
    "check_backend": "factory",
    "make_backend": "factory",
    "measure_trial": "trial",
    "robot_description": "factory",
    "run_trial": "trial",
    "save_trajectory": "trial",
    "simulate_trial": "simulation",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
