"""The residual-RL stage: Gymnasium environments, TQC presets, RL runs, training and policy evaluation.

Imports ``bertctl.core``, ``bertctl.robot`` and ``bertctl.study``; never ``bertctl.optimize``.
"""

from bertctl._lazy import lazy_exports

_EXPORTS = {
    "KINDS": "training",
    "MAX_STEPS": "training",
    "OBSERVATION_SIZE": "env",
    "PRESETS": "presets",
    "RUN_STATUSES": "runs",
    "ResidualCpgEnv": "env",
    "RlPreset": "presets",
    "RlRun": "runs",
    "RunEvaluation": "training",
    "SCRATCH_SCALE_M": "env",
    "SCRATCH_Z_RANGE_M": "env",
    "STALE_HEARTBEAT_S": "runs",
    "TrainRequest": "training",
    "TrainResult": "training",
    "evaluate_run": "training",
    "evaluate_stored_run": "training",
    "find_run": "training",
    "get_preset": "presets",
    "get_run": "runs",
    "is_dead": "runs",
    "list_runs": "training",
    "reap_dead_runs": "runs",
    "register_envs": "env",
    "run_folder": "runs",
    "runs_of": "runs",
    "train": "training",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
