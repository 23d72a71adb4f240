"""The calibration stage: system identification of the simulated robot's model as an Optuna study.

Imports ``bertctl.core``, ``bertctl.robot``, ``bertctl.study`` and ``bertctl.optimize`` (its seeds
and trial-state helpers); never ``bertctl.rl``.
"""

from bertctl._lazy import lazy_exports

_EXPORTS = {
    "CALIBRATION_ATTR": "summary",
    "CalibrateRequest": "calibrator",
    "CalibrationObjective": "fit_trial",
    "CalibrationProgress": "calibrator",
    "CalibrationSummary": "summary",
    "METRIC_NAME": "calibrator",
    "calibrate": "calibrator",
    "calibrated_model": "summary",
    "export_model": "calibrator",
    "sample_parameters": "fit_trial",
    "simulate_features": "fit_trial",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
