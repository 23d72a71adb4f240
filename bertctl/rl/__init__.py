"""The residual-RL stage: Gymnasium environments, TQC presets, RL runs, training and policy evaluation.

Imports ``bertctl.core``, ``bertctl.robot`` and ``bertctl.study``; never ``bertctl.optimize``.
"""

from bertctl._lazy import lazy_exports

_EXPORTS = {
    "replay_policy": "replay",
    "PolicyReplayRequest": "replay",
    "PolicyReplay": "replay",
    "KINDS": "train_request",
    "LoadedRun": "run_loader",
    "MAX_STEPS": "train_request",
    "OBSERVATION_SIZE": "env",
    "PRESETS": "presets",
    "RUN_STATUSES": "run_table",
    "ResidualCpgEnv": "env",
    "RlPreset": "presets",
    "RlRun": "run_table",
    "RunEvaluation": "policy_eval",
    "SCRATCH_SCALE_M": "env",
    "SCRATCH_Z_RANGE_M": "env",
    "STALE_HEARTBEAT_S": "run_table",
    "TrainRequest": "train_request",
    "TrainResult": "training",
    "evaluate_run": "policy_eval",
    "evaluate_stored_run": "policy_eval",
    "find_run": "run_table",
    "get_preset": "presets",
    "get_run": "run_table",
    "is_dead": "run_table",
    "list_runs": "run_table",
    "load_run": "run_loader",
    "make_env": "run_setup",
    "reap_dead_runs": "run_table",
    "register_envs": "env",
    "run_folder": "run_table",
    "runs_of": "run_table",
    "train": "training",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
