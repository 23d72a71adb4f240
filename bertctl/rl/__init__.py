"""The residual-RL stage: Gymnasium environments, TQC presets, RL runs, training and policy evaluation.

Imports ``bertctl.core``, ``bertctl.robot`` and ``bertctl.study``; never ``bertctl.optimize``.
"""

from bertctl._lazy import lazy_exports

_EXPORTS = {
    "replay_policy": "replay",
    "PolicyReplayRequest": "replay",
    "PolicyReplay": "replay",
    "KINDS": "request",
    "LoadedRun": "loaded_run",
    "MAX_STEPS": "request",
    "OBSERVATION_SIZE": "env",
    "PRESETS": "presets",
    "RUN_STATUSES": "runs",
    "ResidualCpgEnv": "env",
    "RlPreset": "presets",
    "RlRun": "runs",
    "RunEvaluation": "policy_eval",
    "SCRATCH_SCALE_M": "env",
    "SCRATCH_Z_RANGE_M": "env",
    "STALE_HEARTBEAT_S": "runs",
    "TrainRequest": "request",
    "TrainResult": "training",
    "evaluate_run": "policy_eval",
    "evaluate_stored_run": "policy_eval",
    "find_run": "runs",
    "get_preset": "presets",
    "get_run": "runs",
    "is_dead": "runs",
    "list_runs": "runs",
    "load_run": "loaded_run",
    "make_env": "learner",
    "reap_dead_runs": "runs",
    "register_envs": "env",
    "run_folder": "runs",
    "runs_of": "runs",
    "train": "training",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
