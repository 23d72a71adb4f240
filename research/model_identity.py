"""Analysis (issue 27, "What it must show"): is a model bert, by every check that costs minutes?

On MODEL (a model name or file), with the default trial noise and no pushes, seeds 0..N-1:
1. the trace: the paper's optimized trot (``paper-optimized``: stance = swing = 0.29 s on the
   robot's clock) against the robot's digitized FR hip trace: the medians over the seeds of the
   trace features (each over the seeds that define it, counted), the robot's own values beside
   them, issue 27's bands (cycle 0.60 s +-10%, steady joint peak 7.7 rad/s +-25%, stance plateau
   3.0 +-0.5 rad/s, time at the cap the robot's +-15 points, ringing the robot's frequency +-30%)
   and the largest |joint velocity| of any joint in any trial (at most 12 rad/s, sampled at the
   control rate); the same features of ``paper-optimized-derived``, unchecked;
2. the fitted bands: hand-tuned trot (0.15 m/s +-20%, R 1.4 +-0.25), hand-tuned pronk (height
   7.3 cm +-25%, R 2.9 +-0.5), both readings of the optimized trot (0.26 m/s +-30%, R 1.9 +-0.4,
   no fall): median, min, max, falls; R over the whole trial (``mean_ratio``, the robot's, which
   the band checks) and after the first cycle (``steady_mean_ratio``). With ``--params-dir`` (a
   folder ``calibrate --params-out`` wrote) the hand-tuned sets calibration identified
   (``[provenance] base_set = "hand-tuned"``) are checked too, beside the paper's;
3. the open-loop hand-tuned pronk over ``--fail-seeds`` seeds: its falls (issue: 2-8 of 20; the
   band scales with the count). Its first ``--seeds`` seeds are item 2's pronk trials;
4. each searched parameter of ``--targets`` against its range (``trace_fit/run.py parameters``),
   and each identified nuisance value against its range;
5. ``--figure``: the FR hip's joint and motor velocity of ``paper-optimized`` (seed 0), 2 s from
   the motor's first rising edge after 1 s, over the robot's trace aligned on its first edge.
Every trial builds its own simulation (on the model's engine) in a worker of a process pool (``--n-jobs``).

Run: .venv/bin/python research/model_identity.py research/trace_fit/best.toml --out /tmp/h10-best.json \
        --figure docs/figures/velocity-trace-fit-best.png
Run: .venv/bin/python research/model_identity.py calibrated --params-dir studies/params \
        --out research/results/model-identity.json --figure docs/figures/velocity-calibrated-trace.png
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from types import ModuleType
from typing import Any, NamedTuple

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
OPTIMIZED_SETS = ("paper-optimized", "paper-optimized-derived")
JOINT_BOUND_RADPS = 12.0  # issue 27: no joint above 12 rad/s anywhere in the trial
FIGURE_WINDOW_S = 2.0  # the paper's figure: 2 s
ALIGN_AFTER_S = 1.0  # the simulated trace is aligned on the motor's first rising edge after this


def _trace_fit() -> ModuleType:
    """research/trace_fit/run.py, whose robot trace, feature names and parameter rows are reused."""
    spec = importlib.util.spec_from_file_location("trace_fit_run", HERE / "trace_fit" / "run.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


TRACE_FIT = _trace_fit()


class Job(NamedTuple):
    """One trial: ``params`` is a set's name or a parameter set file."""

    model: str
    gait: str
    params: str
    seed: int
    keep_trace: bool = False


def run_job(job: Job) -> dict[str, Any]:
    """One trial on its own simulation (in a worker): its metrics, its trace features (a trot)
    and, if asked, the FR hip's recorded joint and motor velocity."""
    from bertctl.core.config import load_gait
    from bertctl.core.features import compute_feature
    from bertctl.core.model import load_model
    from bertctl.core.param_set import resolve_params
    from bertctl.robot.factory import sim_backend
    from bertctl.robot.trial import run_trial

    gait = load_gait(job.gait)
    sim = sim_backend(model=load_model(job.model))
    try:
        result = run_trial(gait, resolve_params(gait, job.params), sim, seed=job.seed, record=True)
    finally:
        sim.close()
    metrics, trajectory = result.as_dict(), result.trajectory
    keys = ("speed_mps", "mean_ratio", "steady_mean_ratio", "max_height_gain_m", "max_joint_velocity_radps")
    row: dict[str, Any] = {"seed": job.seed, "fell": bool(result.fell), "termination": result.termination}
    row.update({key: float(metrics[key]) for key in keys})
    row["max_abs_joint_velocity_radps"] = float(np.abs(trajectory["joint_velocity_radps"]).max())
    if job.gait == "trot":
        row.update({name: compute_feature(name, metrics, trajectory) for name in TRACE_FIT.TRACE})
    if job.keep_trace:
        row["fr_hip"] = {
            "time_s": trajectory["time_s"].tolist(),
            "joint_radps": trajectory["joint_velocity_radps"][:, 0].tolist(),
            "motor_radps": trajectory["motor_velocity_radps"][:, 0].tolist(),
        }
    return row


# --- summaries -------------------------------------------------------------------------------


def _finite(rows: list[dict[str, Any]], key: str) -> list[float]:
    return [float(r[key]) for r in rows if r.get(key) is not None and math.isfinite(float(r[key]))]


def spread(rows: list[dict[str, Any]], key: str, band: tuple[float, float] | None = None) -> dict[str, Any]:
    """Median, min and max of ``key`` over the rows that define it (``defined`` of ``of``), and
    whether the median lies in ``band``."""
    values = _finite(rows, key)
    median = float(np.median(values)) if values else math.nan
    out: dict[str, Any] = {
        "median": median,
        "min": min(values, default=math.nan),
        "max": max(values, default=math.nan),
        "defined": len(values),
        "of": len(rows),
    }
    if band is not None:
        out["band"], out["pass"] = list(band), bool(band[0] <= median <= band[1])
    return out


def trace_bands(robot: dict[str, float]) -> dict[str, tuple[tuple[float, float], str]]:
    """Issue 27's band of each checked trace feature, and how it is set."""
    cap, ring = robot["fr_hip_motor_cap_share"], robot["fr_hip_ringing_frequency_hz"]
    return {
        "fr_hip_cycle_period_s": ((0.54, 0.66), "0.60 s +-10%"),
        "fr_hip_joint_peak_radps": ((0.75 * 7.7, 1.25 * 7.7), "7.7 rad/s +-25%"),
        "fr_hip_motor_stance_plateau_radps": ((2.5, 3.5), "3.0 rad/s +-0.5"),
        "fr_hip_motor_cap_share": ((cap - 0.15, cap + 0.15), f"the robot's {cap:.3f} +-0.15"),
        "fr_hip_ringing_frequency_hz": ((0.7 * ring, 1.3 * ring), f"the robot's {ring:.2f} Hz +-30%"),
    }


def trace_summary(rows: list[dict[str, Any]], robot: dict[str, float]) -> dict[str, Any]:
    """Item 1: each trace feature's spread over the seeds, the robot's value and the band."""
    bands = trace_bands(robot)
    features = {}
    for name in TRACE_FIT.TRACE:
        band, how = bands.get(name, (None, "not checked"))
        features[name] = {"robot": robot[name], **spread(rows, name, band), "band_source": how}
    peak = max(r["max_abs_joint_velocity_radps"] for r in rows)
    joints = {"value": peak, "band": [0.0, JOINT_BOUND_RADPS], "pass": bool(peak <= JOINT_BOUND_RADPS)}
    joints["per_seed"] = [r["max_abs_joint_velocity_radps"] for r in rows]
    return {"features": features, "max_abs_joint_velocity_radps": joints}


class Bands(NamedTuple):
    """Issue 27's fitted band of one gait: its outcome feature's band, R's band, and whether a
    fall fails it."""

    outcome: str
    outcome_band: tuple[float, float]
    ratio_band: tuple[float, float]
    no_fall: bool


BANDS = {
    "trot/hand-tuned": Bands("speed_mps", (0.12, 0.18), (1.15, 1.65), False),
    "pronk/hand-tuned": Bands("max_height_gain_m", (0.75 * 0.073, 1.25 * 0.073), (2.4, 3.4), False),
    "trot/paper-optimized": Bands("speed_mps", (0.7 * 0.26, 1.3 * 0.26), (1.5, 2.3), True),
}


def band_summary(rows: list[dict[str, Any]], bands: Bands) -> dict[str, Any]:
    """Item 2 for one set: the outcome, R (whole trial, checked; steady, in the same band) and falls."""
    falls = sum(r["fell"] for r in rows)
    out = {
        "episodes": len(rows),
        "falls": falls,
        bands.outcome: spread(rows, bands.outcome, bands.outcome_band),
        "mean_ratio": spread(rows, "mean_ratio", bands.ratio_band),
        "steady_mean_ratio": spread(rows, "steady_mean_ratio", bands.ratio_band),
    }
    if bands.no_fall:
        out["no_fall"] = {"value": falls, "band": [0, 0], "pass": falls == 0}
    return out


def failure_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Item 3: the open-loop pronk's falls against 2-8 of 20 (a share of 0.1-0.4)."""
    falls, seeds = sum(r["fell"] for r in rows), len(rows)
    band = [0.1 * seeds, 0.4 * seeds]
    return {"value": falls, "seeds": seeds, "band": band, "pass": bool(band[0] <= falls <= band[1])}


# --- the sets, the jobs, the checks ------------------------------------------------------------


def identified_sets(folder: Path | None) -> dict[str, Any]:
    """``gait`` -> the identified hand-tuned parameter sets in ``folder`` (by file), read."""
    from bertctl.core.param_set import load_param_set

    found: dict[str, Any] = {}
    for path in sorted(folder.glob("*.toml")) if folder else ():
        param_set = load_param_set(path)
        if param_set.provenance.get("base_set") == "hand-tuned" and param_set.gait in ("trot", "pronk"):
            found.setdefault(param_set.gait, []).append(param_set)
    return found


def plan(model: str, seeds: int, fail_seeds: int, identified: dict[str, Any]) -> dict[str, list[Job]]:
    """``gait/set`` (or ``gait/identified:NAME``) -> its trials; a pronk runs max(seeds, fail_seeds)."""
    sets = [("trot", name) for name in ("hand-tuned", *OPTIMIZED_SETS)] + [("pronk", "hand-tuned")]
    sets += [(gait, str(s.source)) for gait, found in identified.items() for s in found]
    jobs = {}
    for gait, params in sets:
        key = f"{gait}/{params}" if not params.endswith(".toml") else f"{gait}/identified:{Path(params).stem}"
        count = max(seeds, fail_seeds) if gait == "pronk" else seeds
        jobs[key] = [
            Job(model, gait, params, s, keep_trace=params == "paper-optimized" and s == 0) for s in range(count)
        ]
    return jobs


def nuisance_rows(target_file: Path, identified: dict[str, Any]) -> list[dict[str, Any]]:
    """Each identified set's nuisance values against their ranges in ``target_file``."""
    from bertctl.core.calibration_targets import load_targets

    rows = []
    for entry in load_targets(target_file).nuisance:
        for param_set in identified.get(entry.gait, []):
            value = float(getattr(param_set.params, entry.name))
            position = (value - entry.low) / (entry.high - entry.low)
            rows.append(
                {
                    "set": param_set.name,
                    "name": entry.search_name,
                    "value": value,
                    "low": entry.low,
                    "high": entry.high,
                    "position": position,
                    "within_2pct_of_bound": bool(position <= 0.02 or position >= 0.98),
                }
            )
    return rows


def checks(result: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Every pass/miss of the result, flat, by label."""
    flat = {f"trace {name}": f for name, f in result["trace"]["paper-optimized"]["features"].items() if "pass" in f}
    flat["trace max |joint velocity|"] = result["trace"]["paper-optimized"]["max_abs_joint_velocity_radps"]
    for key, summary in result["bands"].items():
        for what in ("speed_mps", "max_height_gain_m", "mean_ratio", "no_fall"):
            if what in summary:
                flat[f"{key} {what}"] = summary[what]
    flat.update({f"{key} open-loop falls": f for key, f in result["failure_mode"].items()})
    return {label: {k: c.get(k, c.get("median")) for k in ("value", "band", "pass")} for label, c in flat.items()}


def band_of(key: str) -> Bands:
    """The bands of ``gait/set``: an optimized reading's, or a hand-tuned set's (paper or identified)."""
    gait, params = key.split("/", 1)
    return BANDS[f"{gait}/paper-optimized"] if params in OPTIMIZED_SETS else BANDS[f"{gait}/hand-tuned"]


def identity(args: argparse.Namespace) -> tuple[dict[str, Any], dict[str, list[float]]]:
    """Run every trial in the pool; items 1-4, and the figure's trace (paper-optimized, seed 0)."""
    from bertctl.core.model import load_model

    model = load_model(args.model)
    identified = identified_sets(args.params_dir)
    jobs = plan(args.model, args.seeds, args.fail_seeds, identified)
    start = time.perf_counter()
    with ProcessPoolExecutor(args.n_jobs) as pool:
        flat = list(pool.map(run_job, [job for group in jobs.values() for job in group]))
    done, at = {}, 0
    for key, group in jobs.items():
        done[key], at = flat[at : at + len(group)], at + len(group)
    robot = TRACE_FIT.robot_trace()
    trace = {name: trace_summary(done[f"trot/{name}"], robot) for name in OPTIMIZED_SETS}
    bands = {key: band_summary(rows[: args.seeds], band_of(key)) for key, rows in done.items()}
    failure = {key: failure_summary(rows[: args.fail_seeds]) for key, rows in done.items() if key.startswith("pronk/")}
    figure_trace = done["trot/paper-optimized"][0].pop("fr_hip")
    result = {
        "model": {"spec": args.model, "name": model.name, "description": model.description},
        "targets": str(args.targets),
        "params_dir": str(args.params_dir) if args.params_dir else None,
        "identified_sets": [
            {"gait": g, "name": s.name, "file": str(s.source), "source": s.provenance.get("source")}
            for g, found in identified.items()
            for s in found
        ],
        "seeds": list(range(args.seeds)),
        "fail_seeds": list(range(args.fail_seeds)),
        "trials": sum(len(group) for group in jobs.values()),
        "n_jobs": args.n_jobs,
        "robot_trace": robot,
        "trace": trace,
        "bands": bands,
        "failure_mode": failure,
        "parameters": TRACE_FIT.parameters(model, args.targets),
        "nuisance": nuisance_rows(args.targets, identified),
        "per_trial": done,
    }
    result["checks"] = checks(result)
    result["passed"] = sum(c["pass"] for c in result["checks"].values())
    result["of"] = len(result["checks"])
    result["wall_s"] = time.perf_counter() - start
    return result, figure_trace


# --- the figure --------------------------------------------------------------------------------


def aligned(sim: dict[str, list[float]], robot: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The simulated FR hip trace on the robot's clock: shifted so that the motor's first rising
    edge after ``ALIGN_AFTER_S`` falls on the robot's first, cut to the robot's 2 s."""
    from bertctl.core.trace_features import rising_edges

    time_s, motor = np.asarray(sim["time_s"]), np.asarray(sim["motor_radps"])
    edges = rising_edges(time_s, motor)
    later = edges[edges > ALIGN_AFTER_S]
    robot_edge = rising_edges(robot["time_s"], robot["motor_velocity_radps"][:, 0])[0]
    shifted = time_s - (later[0] if len(later) else ALIGN_AFTER_S) + robot_edge
    keep = (shifted >= robot["time_s"][0]) & (shifted <= robot["time_s"][0] + FIGURE_WINDOW_S)
    return {
        "time_s": shifted[keep],
        "joint_radps": np.asarray(sim["joint_radps"])[keep],
        "motor_radps": motor[keep],
    }


def figure(sim: dict[str, list[float]], model_name: str, path: Path) -> None:
    """Item 5: two panels (joint, motor) of the simulated trace over the robot's, stance shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bertctl.core.features import load_recording
    from bertctl.core.trace_features import MOTOR_CAP_RADPS

    _, robot = load_recording(TRACE_FIT.ROBOT_TRACE)
    ours = aligned(sim, robot)
    robot_time, stance = robot["time_s"], robot["foot_stance"][:, 0] > 0.5
    fig, axes = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    panels = (
        ("joint_velocity_radps", "joint_radps", "joint velocity q̇"),
        ("motor_velocity_radps", "motor_radps", "motor velocity θ̇"),
    )
    for ax, (robot_key, sim_key, what) in zip(axes, panels, strict=True):
        edges = np.flatnonzero(np.diff(np.r_[0, stance.astype(int), 0]))
        for first, end in zip(edges[::2], edges[1::2], strict=False):
            ax.axvspan(robot_time[first], robot_time[min(end, len(robot_time) - 1)], color="#e6eef8", lw=0)
        ax.plot(robot_time, robot[robot_key][:, 0], color="#333333", lw=1.8, label="robot (paper's figure, digitized)")
        ax.plot(ours["time_s"], ours[sim_key], color="#dd5a2b", lw=1.5, label=f"model {model_name}, seed 0")
        ax.set(ylabel=f"{what} (rad/s)", title=f"FR hip {what}")
        ax.grid(alpha=0.3)
    for sign in (1, -1):
        axes[1].axhline(
            sign * MOTOR_CAP_RADPS, color="#4c72b0", ls="--", lw=1, label="4 rad/s cap" if sign > 0 else None
        )
    axes[1].set_ylim(-1.25 * MOTOR_CAP_RADPS, 1.25 * MOTOR_CAP_RADPS)
    axes[1].set_xlabel("time on the robot's trace (s); shaded: the robot's FR stance")
    fig.legend(*axes[1].get_legend_handles_labels(), loc="upper center", ncol=3, bbox_to_anchor=(0.5, 0.95))
    fig.suptitle("paper-optimized trot (stance = swing = 0.29 s): model over the robot")
    fig.tight_layout(rect=(0, 0, 1, 0.92))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", help="a model name (models/NAME.toml) or a model file")
    parser.add_argument("--targets", type=Path, default=ROOT / "studies" / "calibration" / "paper.toml")
    parser.add_argument("--params-dir", type=Path, help="the identified parameter sets (calibrate --params-out)")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--fail-seeds", type=int, default=20)
    parser.add_argument("--out", type=Path)
    parser.add_argument("--figure", type=Path)
    parser.add_argument("--n-jobs", type=int, default=2)
    args = parser.parse_args()
    if min(args.seeds, args.fail_seeds, args.n_jobs) < 1:
        parser.error("--seeds, --fail-seeds and --n-jobs must be at least 1")
    result, trace = identity(args)
    if args.figure:
        figure(trace, result["model"]["name"], args.figure)
    text = json.dumps(result, indent=1)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    for label, check in result["checks"].items():
        low, high = check["band"]
        print(f"{'pass' if check['pass'] else 'MISS'}  {label}: {check['value']:.4g} in [{low:.4g}, {high:.4g}]")
    print(f"{result['passed']} of {result['of']} pass; {result['trials']} trials in {result['wall_s']:.0f} s")


if __name__ == "__main__":
    main()
