"""Tables and figures of the paper from a study: Markdown, CSV, LaTeX, JSON, HTML.

Imports every wing below it (core, robot, study, rl), never the CLI.
"""

from bertctl._lazy import lazy_exports

_EXPORTS = {
    "Cell": "paper_tables",
    "Curve": "plots",
    "Media": "media",
    "Medium": "media",
    "SummaryTable": "candidates",
    "candidate_table": "candidates",
    "clip_of": "clips",
    "cpg_clip": "clips",
    "debounced": "plots",
    "html_page": "page",
    "parameter_table": "candidates",
    "policy_clip": "clips",
    "render_summaries": "candidates",
    "study_clips": "media",
    "study_figures": "media",
    "PaperResults": "paper",
    "PaperValue": "paper",
    "SweepRequest": "sweep",
    "SweepResult": "sweep",
    "attach_paper": "paper",
    "build_sweep": "sweep",
    "comparison_table": "paper",
    "load_paper_results": "paper",
    "render_sweep": "sweep",
    "stiffness_sweep": "plots",
    "trials_to_match": "history",
    "EXTENSIONS": "build",
    "FORMATS": "paper_tables",
    "ReportRequest": "build",
    "ReportResult": "build",
    "ReportTable": "paper_tables",
    "build_report": "build",
    "build_table": "paper_tables",
    "gait_pattern": "plots",
    "joint_vs_motor_velocity": "plots",
    "learning_curves": "plots",
    "optimization_history": "plots",
    "pronk_energy": "plots",
    "record_trajectory": "trajectories",
    "render_tables": "paper_tables",
    "save": "plots",
    "trajectory_of": "trajectories",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
