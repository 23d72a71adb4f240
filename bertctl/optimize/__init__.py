"""The CPG stage: black-box optimization of the gait parameters and re-evaluation of the best candidates.

Imports ``bertctl.core``, ``bertctl.robot`` and ``bertctl.study``; never ``bertctl.rl``.
"""

from bertctl._lazy import lazy_exports

_EXPORTS = {
    "BACKENDS": "optimizer",
    "EvaluateRequest": "evaluation",
    "EvaluationSummary": "evaluation",
    "OptimizeRequest": "optimizer",
    "OptimizeSummary": "optimizer",
    "Progress": "optimizer",
    "SAMPLERS": "optimizer",
    "evaluate": "evaluation",
    "optimize": "optimizer",
    "trial_seed": "optimizer",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
