"""Tables and figures of the paper from a study: Markdown, CSV, LaTeX, JSON, HTML.

Imports every wing below it (core, robot, study, rl), never the CLI.
"""

from bertctl._lazy import lazy_exports

_EXPORTS = {
    "Cell": "tables",
    "Curve": "figures",
    "Media": "figure_set",
    "Medium": "figure_set",
    "SummaryTable": "candidates",
    "candidate_table": "candidates",
    "clip_of": "clips",
    "cpg_clip": "clips",
    "debounced": "figures",
    "html_page": "page",
    "parameter_table": "candidates",
    "policy_clip": "clips",
    "render_summaries": "candidates",
    "study_clips": "figure_set",
    "study_figures": "figure_set",
    "PaperResults": "paper",
    "PaperValue": "paper",
    "SweepRequest": "sweep",
    "SweepResult": "sweep",
    "attach_paper": "paper",
    "build_sweep": "sweep",
    "comparison_table": "paper",
    "load_paper_results": "paper",
    "render_sweep": "sweep",
    "stiffness_sweep": "figures",
    "trials_to_match": "history",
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
