"""The calibration stage: system identification of the simulated robot's model as an Optuna study.

Imports ``bertctl.core``, ``bertctl.robot``, ``bertctl.study`` and ``bertctl.optimize`` (its seeds
and trial-state helpers); never ``bertctl.rl``.
"""

from bertctl._lazy import lazy_exports

_EXPORTS = {
    "CALIBRATION_ATTR": "results",
    "CalibrateRequest": "calibrator",
    "CalibrationObjective": "objective",
    "CalibrationProgress": "calibrator",
    "CalibrationSummary": "results",
    "METRIC_NAME": "calibrator",
    "calibrate": "calibrator",
    "calibrated_model": "results",
    "export_model": "calibrator",
    "sample_parameters": "objective",
    "simulate_features": "objective",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
