"""Tables and figures of the paper from a study: Markdown, CSV, LaTeX, JSON, HTML.

Imports every wing below it (core, robot, study, rl), never the CLI.
"""

from bertctl._lazy import lazy_exports

_EXPORTS = {
    "Cell": "tables",
    "EXTENSIONS": "build",
    "FORMATS": "tables",
    "ReportRequest": "build",
    "ReportResult": "build",
    "ReportTable": "tables",
    "build_report": "build",
    "build_table": "tables",
    "gait_pattern": "figures",
    "joint_vs_motor_velocity": "figures",
    "learning_curves": "figures",
    "optimization_history": "figures",
    "pronk_energy": "figures",
    "record_trajectory": "trajectories",
    "render_tables": "tables",
    "save": "figures",
    "trajectory_of": "trajectories",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
