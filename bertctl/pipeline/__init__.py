"""The whole experiment on one study: optimize, evaluate, train a residual, report (``bertctl demo``,
``bertctl reproduce``), and the demo's verdict on it.

The one wing above ``report``: it composes the stages (``optimize``, ``rl``, ``report``); only the
CLI imports it. It never prints: each stage's progress goes to the callbacks it is handed.
"""

from bertctl._lazy import lazy_exports

_EXPORTS = {
    "ArmOutcome": "arm_training",
    "ArmProgress": "arm_training",
    "DEMO": "stages",
    "PipelineRequest": "stages",
    "PipelineResult": "stages",
    "Verdict": "verdict",
    "paper_request": "stages",
    "parse_arms": "arms_plan",
    "rl_verdict": "verdict",
    "run_pipeline": "stages",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
