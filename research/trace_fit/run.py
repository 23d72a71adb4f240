"""Exploratory trace fit (issue 27, toward item 6): the fit's home and the check of its best model.

The target file (``paper-trace.toml``) fits the paper's optimized trot read plainly (stance =
swing = 0.29 s on the robot's clock, ``trot-plain.toml``). bertctl reads a parameter set only from
the gait's study file, so ``home`` builds a private ``BERTCTL_HOME``: links to this checkout's
``urdf/`` and ``models/``, copies of ``studies/*.toml`` with ``[param_sets.paper-optimized-plain]``
appended to ``trot.toml``. Nothing in the checkout changes.

``check MODEL``: the model's trials against the robot's trace and issue 27's bands: the plain
optimized trot over 10 seeds (trace features, speed, R, falls, the peak |joint velocity| of any
joint), the hand-tuned trot and pronk over 5; each searched parameter against its range. Prints
JSON (run under the same ``BERTCTL_HOME``).

Run (exact commands: README.md):
    python research/trace_fit/run.py home /tmp/trace_fit/home
    BERTCTL_HOME=/tmp/trace_fit/home python -m bertctl calibrate research/trace_fit/paper-trace.toml ...
    BERTCTL_HOME=/tmp/trace_fit/home python research/trace_fit/run.py check MODEL.toml
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
PLAIN_SET = "paper-optimized-plain"
ROBOT_TRACE = ROOT / "studies" / "calibration" / "robot" / "trot-optimized-fr-velocity.csv"
TRACE = (
    "fr_hip_cycle_period_s",
    "fr_hip_joint_peak_radps",
    "fr_hip_motor_stance_plateau_radps",
    "fr_hip_motor_cap_share",
    "fr_hip_ringing_frequency_hz",
    "fr_hip_ringing_damping_ratio",
    "fr_hip_peak_lag_s",
    "fr_hip_motor_peak_radps",
)


def make_home(home: Path) -> None:
    """The private BERTCTL_HOME (see the module's docstring)."""
    studies = home / "studies"
    studies.mkdir(parents=True, exist_ok=True)
    for name in ("urdf", "models"):
        link = home / name
        if not link.exists():
            link.symlink_to(ROOT / name)
    for gait_file in (ROOT / "studies").glob("*.toml"):
        shutil.copyfile(gait_file, studies / gait_file.name)
    plain = (HERE / "trot-plain.toml").read_text()
    with open(studies / "trot.toml", "a") as out:
        out.write(f"\n# appended by research/trace_fit/run.py (trot-plain.toml)\n[param_sets.{PLAIN_SET}]\n{plain}")


def _trials(gait_name: str, set_name: str, model: Any, seeds: range) -> list[dict[str, Any]]:
    from bertctl.core.config import load_gait
    from bertctl.core.features import compute_feature
    from bertctl.robot.factory import sim_backend
    from bertctl.robot.trial import run_trial

    gait = load_gait(gait_name)
    params = gait.named_params(set_name)
    sim = sim_backend(model=model)
    rows = []
    try:
        for seed in seeds:
            result = run_trial(gait, params, sim, seed=seed, record=True)
            metrics, trajectory = result.as_dict(), result.trajectory
            row = {name: compute_feature(name, metrics, trajectory) for name in ("speed_mps", "mean_ratio")}
            row["fell"] = bool(result.fell)
            row["max_height_gain_m"] = compute_feature("max_height_gain_m", metrics, trajectory)
            row["max_abs_joint_velocity_radps"] = float(np.abs(trajectory["joint_velocity_radps"]).max())
            if gait_name == "trot":
                row.update({name: compute_feature(name, metrics, trajectory) for name in TRACE})
            rows.append(row)
    finally:
        sim.close()
    return rows


def _median(rows: list[dict[str, Any]], key: str) -> float:
    values = [float(r[key]) for r in rows if r[key] is not None and math.isfinite(float(r[key]))]
    return float(np.median(values)) if values else float("nan")


def robot_trace() -> dict[str, float]:
    """The trace features of the robot's digitized figure."""
    from bertctl.core.features import compute_feature, load_recording

    metrics, arrays = load_recording(ROBOT_TRACE)
    return {name: compute_feature(name, metrics, arrays) for name in TRACE}


def _band(value: float, low: float, high: float) -> dict[str, Any]:
    return {"value": value, "band": [low, high], "pass": bool(low <= value <= high)}


def check(model_path: Path, target_file: Path) -> dict[str, Any]:
    """The model's trials against the robot and the bands, and its parameters against the ranges."""
    from bertctl.core.model import load_model

    model = load_model(str(model_path))
    robot = robot_trace()
    plain = _trials("trot", PLAIN_SET, model, range(10))
    trot = _trials("trot", "hand-tuned", model, range(5))
    pronk = _trials("pronk", "hand-tuned", model, range(5))
    cap_r = robot["fr_hip_motor_cap_share"]
    period, peak, ring = (
        robot[k] for k in ("fr_hip_cycle_period_s", "fr_hip_joint_peak_radps", "fr_hip_ringing_frequency_hz")
    )
    m = {k: _median(plain, k) for k in (*TRACE, "speed_mps", "mean_ratio", "max_abs_joint_velocity_radps")}
    checks = {
        "cycle_s (0.60 +-10%)": _band(m["fr_hip_cycle_period_s"], 0.54, 0.66),
        "steady joint peak (7.7 +-25%)": _band(m["fr_hip_joint_peak_radps"], 0.75 * 7.7, 1.25 * 7.7),
        "stance plateau (3.0 +-0.5)": _band(m["fr_hip_motor_stance_plateau_radps"], 2.5, 3.5),
        "cap share (robot +-15 pt)": _band(m["fr_hip_motor_cap_share"], cap_r - 0.15, cap_r + 0.15),
        "ringing Hz (robot +-30%)": _band(m["fr_hip_ringing_frequency_hz"], 0.7 * ring, 1.3 * ring),
        "max joint any (<= 12, every seed)": _band(max(r["max_abs_joint_velocity_radps"] for r in plain), 0.0, 12.0),
        "optimized speed (0.26 +-30%)": _band(m["speed_mps"], 0.182, 0.338),
        "optimized R (1.9 +-0.4)": _band(m["mean_ratio"], 1.5, 2.3),
        "optimized falls of 10 (0)": _band(sum(r["fell"] for r in plain), 0, 0),
        "hand-tuned trot speed (0.15 +-20%)": _band(_median(trot, "speed_mps"), 0.12, 0.18),
        "hand-tuned trot R (1.4 +-0.25)": _band(_median(trot, "mean_ratio"), 1.15, 1.65),
        "hand-tuned pronk height (0.073 +-25%)": _band(_median(pronk, "max_height_gain_m"), 0.05475, 0.09125),
        "hand-tuned pronk R (2.9 +-0.5)": _band(_median(pronk, "mean_ratio"), 2.4, 3.4),
    }
    return {
        "model": str(model_path),
        "robot_trace": robot,
        "robot_reference": {"cycle_s": period, "joint_peak_radps": peak, "ringing_hz": ring, "cap_share": cap_r},
        "checks": checks,
        "passed": sum(c["pass"] for c in checks.values()),
        "of": len(checks),
        "parameters": parameters(model, target_file),
        "trials": {"trot/paper-optimized-plain": plain, "trot/hand-tuned": trot, "pronk/hand-tuned": pronk},
    }


def parameters(model: Any, target_file: Path) -> list[dict[str, Any]]:
    """Each parameter the file searches on the model's engine: its value, range and where in it
    it lies (0 low, 1 high)."""
    from bertctl.core.calibration_targets import load_targets

    rows = []
    for entry in load_targets(target_file, model.engine).searched:
        name, low, high = entry.name, entry.low, entry.high
        value = float(getattr(model, entry.model_names[0]))
        if entry.log:
            position = (math.log(value) - math.log(low)) / (math.log(high) - math.log(low))
        else:
            position = (value - low) / (high - low)
        rows.append(
            {
                "name": name,
                "value": value,
                "low": low,
                "high": high,
                "position": position,
                "within_2pct_of_bound": bool(position <= 0.02 or position >= 0.98),
            }
        )
    return rows


def survey(storage: str, study_name: str, target_file: Path, top: int) -> dict[str, Any]:
    """Over the study's complete trials: each target's signed error (scales), the rank correlation
    of every pair of targets' squared errors and of each searched parameter with each target's
    signed error, why trials were pruned, and the best ``top`` trials' errors."""
    import optuna
    from scipy.stats import spearmanr

    from bertctl.core.calibration_targets import load_targets

    targets = load_targets(target_file).targets
    study = optuna.load_study(study_name=study_name, storage=storage)
    trials = study.get_trials(deepcopy=False)
    done = sorted((t for t in trials if t.state.name == "COMPLETE"), key=lambda t: t.value)
    labels = [t.label for t in targets]
    errors = np.array(
        [[target.error(trial.user_attrs[f"feature:{target.label}"]) for target in targets] for trial in done]
    )
    names = list(done[0].params)
    params = np.array([[trial.params[n] for n in names] for trial in done])
    pruned: dict[str, int] = {}
    for trial in trials:
        if trial.state.name == "PRUNED":
            why = str(trial.user_attrs.get("failure", "?"))
            key = "undefined feature: " + why.split("simulated ")[1].split(" is")[0] if "undefined" in why else why[:60]
            pruned[key] = pruned.get(key, 0) + 1
    pairs = _pair_correlations(errors**2, labels)
    best_quarter = _pair_correlations(errors[: max(8, len(done) // 4)] ** 2, labels)
    drivers = {
        label: {n: float(spearmanr(params[:, k], errors[:, i]).statistic) for k, n in enumerate(names)}
        for i, label in enumerate(labels)
    }
    return {
        "trials": len(trials),
        "complete": len(done),
        "pruned": pruned,
        "wall_s_per_trial": _wall_per_trial(trials),
        "best": [
            {"number": t.number, "error": t.value, "errors": dict(zip(labels, map(float, e), strict=True))}
            for t, e in zip(done[:top], errors[:top], strict=True)
        ],
        "squared_error_rank_correlation": pairs,
        "squared_error_rank_correlation_best_quarter": best_quarter,
        "parameter_vs_signed_error_rank_correlation": drivers,
    }


def _pair_correlations(squared: np.ndarray, labels: list[str]) -> dict[str, float]:
    """Spearman's rho of every pair of targets' squared errors over the rows, largest first (a
    negative rho: a trial that fits one misses the other, a conflict)."""
    from scipy.stats import spearmanr

    pairs = {}
    for i in range(len(labels)):
        for j in range(i + 1, len(labels)):
            if np.ptp(squared[:, i]) > 0 and np.ptp(squared[:, j]) > 0:
                pairs[f"{labels[i]} ~ {labels[j]}"] = float(spearmanr(squared[:, i], squared[:, j]).statistic)
    return dict(sorted(pairs.items(), key=lambda kv: kv[1]))


def _wall_per_trial(trials: list[Any]) -> dict[str, float]:
    walls = {"complete": [], "pruned": []}
    for t in trials:
        if t.datetime_complete and t.datetime_start and t.state.name in ("COMPLETE", "PRUNED"):
            walls[t.state.name.lower()].append((t.datetime_complete - t.datetime_start).total_seconds())
    return {k: float(np.median(v)) if v else float("nan") for k, v in walls.items()}


DAMPING_KEYS = (
    "speed_mps",
    "mean_ratio",
    "fell",
    "max_abs_joint_velocity_radps",
    "fr_hip_joint_peak_radps",
    "fr_hip_ringing_frequency_hz",
    "fr_hip_ringing_damping_ratio",
    "fr_hip_motor_cap_share",
)


def damping_probe(model_path: Path, settings: list[tuple[float, float]]) -> list[dict[str, Any]]:
    """The plain optimized trot (seeds 0-2) on the model with its spring and joint damping set to
    each (spring, joint) pair: what the damping does to the ringing, the joint peaks and R."""
    from bertctl.core.model import load_model

    base = load_model(str(model_path))
    rows = []
    for spring, joint in settings:
        model = base.with_parameters({"spring_damping_nms_per_rad": spring, "joint_damping_nms_per_rad": joint})
        trials = _trials("trot", PLAIN_SET, model, range(3))
        per_key = {k: [float(r[k]) for r in trials] for k in DAMPING_KEYS}
        rows.append({"spring_damping_nms_per_rad": spring, "joint_damping_nms_per_rad": joint, **per_key})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("home").add_argument("home", type=Path)
    checker = sub.add_parser("check")
    checker.add_argument("model", type=Path)
    checker.add_argument("--targets", type=Path, default=HERE / "paper-trace.toml")
    checker.add_argument("--out", type=Path)
    surveyor = sub.add_parser("survey")
    surveyor.add_argument("storage")
    surveyor.add_argument("--study", default="trace-fit")
    surveyor.add_argument("--targets", type=Path, default=HERE / "paper-trace.toml")
    surveyor.add_argument("--top", type=int, default=10)
    surveyor.add_argument("--out", type=Path)
    prober = sub.add_parser("damping")
    prober.add_argument("model", type=Path)
    prober.add_argument("--out", type=Path)
    args = parser.parse_args()
    if args.command == "damping":
        from bertctl.core.model import load_model

        fitted = load_model(str(args.model))
        pairs = [
            (fitted.spring_damping_nms_per_rad, fitted.joint_damping_nms_per_rad),
            (0.0, fitted.joint_damping_nms_per_rad),
            (0.0, 0.005),
            (0.01, 0.005),
        ]
        text = json.dumps(damping_probe(args.model, pairs), indent=1)
        if args.out:
            args.out.write_text(text + "\n")
        print(text)
        return
    if args.command == "survey":
        text = json.dumps(survey(args.storage, args.study, args.targets, args.top), indent=1)
        if args.out:
            args.out.write_text(text + "\n")
        print(text)
        return
    if args.command == "home":
        make_home(args.home)
        return
    result = check(args.model, args.targets)
    text = json.dumps(result, indent=1, default=float)
    if args.out:
        args.out.write_text(text + "\n")
    print(json.dumps({k: result[k] for k in ("checks", "passed", "of", "parameters")}, indent=1, default=float))


if __name__ == "__main__":
    main()
