"""A study's figures and clips, drawn from what it stores (the report's media).

Figures: the optimization history; from a recorded trajectory of the optimized candidate (of
the hand-tuned gait before any evaluation) the gait pattern, joint against motor velocity of the
front-right leg, and for pronking studies the energy over one cycle; the RL runs' learning
curves (a seed group's as the IQM over its seeds with a band). Clips: the hand-tuned gait, the
optimized gait and the newest finished RL run's policy.
Trajectories and clips not stored yet are simulated once and kept in ``bertctl_trajectories``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from bertctl.core.cpg import CpgParams
from bertctl.core.stats import stratified_bootstrap
from bertctl.report import plots
from bertctl.report.history import hand_tuned_level, trials_to_match
from bertctl.study.episodes import EVAL_SEED_BASE, HAND_TUNED

if TYPE_CHECKING:
    from optuna.storages import RDBStorage

__all__ = ["Media", "Medium", "study_clips", "study_figures"]

DEBOUNCE_S = 0.02  # contacts and gaps shorter than this are chatter, not a phase
BAND_POINTS = 200  # at most, per seed group's band
BAND_RESAMPLES = 2000  # per point of a band (its interval's ends move by well under a line's width)


@dataclass(frozen=True)
class Medium:
    """One figure (a PNG, its SVG beside it) or clip (GIF bytes) with its caption."""

    caption: str
    path: Path | None = None
    gif: bytes | None = None


@dataclass
class Media:
    """What the report's media cost: the trajectories and clips this report simulated."""

    recorded_trajectories: list[str] = field(default_factory=list)
    rendered_clips: list[str] = field(default_factory=list)


def _params_of(data: Any, candidate: str) -> CpgParams:
    if candidate == HAND_TUNED:
        return data.gait.hand_tuned
    return CpgParams.from_mapping(data.chosen["params"])


def study_figures(storage: RDBStorage, data: Any, out: Path, media: Media) -> list[Medium]:
    """Draw the study's figures into ``out`` (PNG and SVG); simulate its trajectory if needed."""
    made: list[Medium] = []

    def save(fig: Any, stem: str, caption: str) -> None:
        made.append(Medium(caption, plots.save(fig, out, f"{data.name}-{stem}")[0]))

    speed = data.gait.objective == "forward_speed"
    level, source = hand_tuned_level(data.episodes, data.trials)
    match = trials_to_match(data.trials, level, source)
    fig = plots.optimization_history(
        [t.number for t in data.trials],
        [t.value for t in data.trials],
        level,
        f"Optimization history: study {data.name}",
        "mean forward speed (m/s)" if speed else "episode reward",
        matched=(match.trial_number, match.trials) if match.trials is not None else None,
    )
    what = "its evaluated mean" if source == "evaluated" else "its baseline trial"
    caption = f"Each dot is one finished trial; the dashed line the hand-tuned gait ({what})"
    if match.trials is not None:
        caption += f"; dotted: trial-{match.trial_number}, the first to reach it, after {match.trials} trials"
    elif match.level is not None:
        caption += f"; no trial reached it in {match.finished}"
    save(fig, "optimization-history", caption + " (the baseline not counted).")
    candidate = data.optimized or HAND_TUNED
    traj = _trajectory(storage, data, candidate, media)
    label = f"{data.name}, {candidate}"
    t, contacts = traj["time_s"], traj["foot_contacts"]
    fig = plots.gait_pattern(t, contacts, f"Gait pattern ({label}): stance dark", min_phase_s=DEBOUNCE_S)
    save(
        fig,
        "gait-pattern",
        f"Simulated foot contacts over 2 s of the first evaluation episode; contacts and gaps shorter "
        f"than {DEBOUNCE_S * 1000:.0f} ms are treated as contact chatter (gaps bridged, touches dropped).",
    )
    window = (t >= t[-1] - 2.0) if t[-1] > 2.5 else np.ones_like(t, dtype=bool)
    fig = plots.joint_vs_motor_velocity(
        t[window],
        traj["joint_velocity_radps"][window][:, :2],
        traj["motor_velocity_radps"][window][:, :2],
        contacts[window][:, 0],
        f"Front-right leg, joint vs motor velocity ({label})",
    )
    save(
        fig,
        "joint-vs-motor-velocity",
        "The last 2 s of the episode; dashed: the time of each curve's positive peak; R is the ratio of the two "
        "positive peaks over this window (eq. ratio, R = max q̇ / max θ̇, signed as in the paper).",
    )
    if data.gait.pattern == "pronk":
        params = _params_of(data, candidate)
        cycle_s = np.pi / params.omega_swing_radps + np.pi / params.omega_stance_radps
        keep = (t >= t[-1] - cycle_s) if t[-1] > cycle_s else np.ones_like(t, dtype=bool)
        energies = {k: traj[k][keep] for k in ("spring_potential_j", "gravitational_j", "kinetic_j")}
        fig = plots.pronk_energy(t[keep], energies, f"Energy over one pronking cycle ({label})")
        save(fig, "pronk-energy", "The episode's last cycle (one swing and one stance).")
    made += _learning_curves(data, out)
    return made


def _learning_curves(data: Any, out: Path) -> list[Medium]:
    """The runs' curves; for the trot with the CPG alone's evaluated speed as reference."""
    from bertctl.rl.run_table import run_group

    runs = [r for r in data.runs if r.curve]
    if not runs:
        return []
    per_step = data.gait.objective == "forward_speed"
    groups: dict[str, list[Any]] = {}
    for run in runs:
        groups.setdefault(run_group(run) or run.name, []).append(run)
    curves, bands = [], []
    for name, members in groups.items():
        band = _band(name, members, per_step) if len(members) > 1 else None
        if band is not None:
            bands.append(band)
            continue
        curves += [
            plots.Curve(f"{r.name} {r.label} ({r.preset})", _per_step_curve(r) if per_step else r.curve,
                          _learning_starts(r))
            for r in members
        ]  # fmt: skip
    if per_step:
        references = []
        for cpg in dict.fromkeys(r.cpg_candidate for r in runs if r.cpg_candidate):
            speeds = [e.speed_mps for e in data.episodes if e.candidate == cpg]
            if speeds:
                references.append((f"CPG alone ({cpg}): evaluated speed, n={len(speeds)}", float(np.mean(speeds))))
        ylabel, per_step = "mean forward velocity per step (m/s)", True
        caption = (
            "Each run's mean training-episode return divided by its length, as a forward velocity: the "
            "optimization's step reward is one, the authors' speed task's 20 dx per policy step is divided "
            "by 20 x the policy period (its angular term, a fraction of a percent, left in); comparable "
            "with the CPG alone's mean evaluated speed (dashed), though training episodes explore. "
            "Dotted: the step where learning starts (the preset's learning_starts)."
        )
    else:
        references, ylabel, per_step = [], "training episode return", False
        caption = (
            "Mean return of the last 10 training episodes; no CPG-alone line, since the per-step "
            "reward summed over an episode is not the trial's reward. Dotted: where learning starts."
        )
    if bands:
        caption += (
            " A seed group is one line, the IQM over its seeds at each step (each seed's curve interpolated "
            "to the steps they share), and a shaded band, its 95% stratified-bootstrap interval."
        )
    title = f"RL learning curves: study {data.name}"
    fig = plots.learning_curves(curves, title, ylabel, per_step, references, bands)
    return [Medium(caption, plots.save(fig, out, f"{data.name}-learning-curves")[0])]


def _speed_scale(run: Any) -> float:
    """What turns a run's mean reward per policy step into m/s: 1 for the optimization's
    forward-velocity reward; for the authors' speed task (20 dx per step) 1 / (20 x the
    training policy period), ``bertctl.core.rewards.speed_from_step_reward``."""
    from bertctl.core.rewards import speed_from_step_reward

    kwargs = run.config.get("env", {}).get("kwargs", {})
    if kwargs.get("reward") != "authors":
        return 1.0
    return speed_from_step_reward(1.0, float(kwargs["action_repeat"]) / float(kwargs["control_hz"]))


def _per_step_curve(run: Any) -> list[list[float]]:
    """The run's curve with each return as the speed it stands for, times the episode length
    (so that ``plots.learning_curves``' return / length is the speed)."""
    scale = _speed_scale(run)
    return [[p[0], p[1] * scale, *p[2:]] for p in run.curve] if scale != 1.0 else run.curve


def _learning_starts(run: Any) -> int | None:
    return run.config.get("preset", {}).get("learning_starts")


def _band(name: str, runs: list[Any], per_step: bool) -> plots.Band | None:
    """A seed group's curve over its seeds (None where their curves share no steps)."""
    arrays = [np.asarray(_per_step_curve(r) if per_step else r.curve, dtype=float) for r in runs]
    values = [a[:, 1] / np.maximum(a[:, 2], 1.0) if per_step else a[:, 1] for a in arrays]
    low, high = max(a[0, 0] for a in arrays), min(a[-1, 0] for a in arrays)
    if high <= low:
        return None
    steps = np.unique(np.concatenate([a[:, 0] for a in arrays]))
    steps = steps[(steps >= low) & (steps <= high)]
    if steps.size > BAND_POINTS:
        steps = np.linspace(low, high, BAND_POINTS)
    matrix = np.stack([np.interp(steps, a[:, 0], y) for a, y in zip(arrays, values, strict=True)], axis=1)
    estimates = [stratified_bootstrap(row, "iqm", resamples=BAND_RESAMPLES) for row in matrix]
    first = runs[0]
    return plots.Band(
        f"{first.label} ({first.preset}): IQM of {len(runs)} seeds, group …{name[-4:]}",
        steps,
        [e.mean for e in estimates],
        [e.low for e in estimates],
        [e.high for e in estimates],
        _learning_starts(first),
    )


def _trajectory(storage: RDBStorage, data: Any, candidate: str, media: Media) -> dict[str, np.ndarray]:
    """The stored trajectory of ``candidate``, recorded (and stored) first if there is none."""
    from bertctl.report.trajectories import record_trajectory, trajectory_of

    def record() -> bytes:
        from bertctl.study.metadata import model_for_study

        model, rigid = model_for_study(data.study)  # the robot the study ran on
        return record_trajectory(data.gait, _params_of(data, candidate), EVAL_SEED_BASE, model, rigid=rigid)

    arrays, recorded = trajectory_of(storage.engine, data.name, candidate, EVAL_SEED_BASE, record)
    if recorded:
        media.recorded_trajectories.append(f"{data.name}/{candidate}")
    return arrays


def study_clips(storage: RDBStorage, url: str, data: Any, media: Media) -> list[Medium]:
    """GIF clips of the hand-tuned gait, the optimized gait and the newest finished RL policy."""
    from bertctl.report.clips import clip_of, cpg_clip, policy_clip
    from bertctl.study.metadata import model_for_study

    robot = model_for_study(data.study)  # the robot the study ran on: (model, rigid)
    wanted = [(HAND_TUNED, "CPG hand-tuned", cpg_clip(data.gait, data.gait.hand_tuned, EVAL_SEED_BASE, *robot))]
    if data.optimized:
        render = cpg_clip(data.gait, _params_of(data, data.optimized), EVAL_SEED_BASE, *robot)
        wanted.append((data.optimized, f"CPG optimized ({data.optimized})", render))
    finished = [r for r in data.runs if r.status == "finished" and r.model_path and Path(r.model_path).exists()]
    if finished:
        run = max(finished, key=lambda r: r.id)
        wanted.append((run.name, f"{run.label} ({run.name}, {run.preset})", policy_clip(url, run.id, EVAL_SEED_BASE)))
    clips = []
    for candidate, title, render in wanted:
        gif, rendered = clip_of(storage.engine, data.name, candidate, EVAL_SEED_BASE, render)
        if rendered:
            media.rendered_clips.append(f"{data.name}/{candidate}")
        clips.append(Medium(f"{title}: the first evaluation episode, simulated, in real time", gif=gif))
    return clips
