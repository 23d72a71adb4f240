"""Running the robot: the backend protocol, the PyBullet backend, the backend factory and the episode loop.

Imports ``bertctl.core`` and ``bertctl.hardware`` only.
"""

from bertctl._lazy import lazy_exports

_EXPORTS = {
    "supports_render": "backend",
    "RenderableBackend": "backend",
    "BACKENDS": "factory",
    "Backend": "backend",
    "CameraSettings": "viewer",
    "FakeBackend": "fake_backend",
    "Film": "video",
    "JOINT_NAMES": "pybullet_world",
    "PushableBackend": "backend",
    "PyBulletSim": "pybullet_sim",
    "PyBulletWorld": "pybullet_world",
    "Rollout": "rollout",
    "SimSettings": "sim_settings",
    "SimulationRequest": "simulation",
    "TERMINATIONS": "trial",
    "TrialResult": "trial",
    "TrialSettings": "rollout",
    "VIDEO_SUFFIXES": "video",
    "VideoResult": "video",
    "VideoSettings": "video",
    "VideoWriter": "video",
    "apply_push": "rollout",
    "check_backend": "factory",
    "film": "video",
    "filming": "simulation",
    "make_backend": "factory",
    "measure_trial": "trial",
    "record_video": "video",
    "robot_description": "factory",
    "run_trial": "trial",
    "save_trajectory": "trial",
    "simulate_trial": "simulation",
    "supports_push": "backend",
    "termination_reason": "rollout",
    "video_suffix": "video",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
