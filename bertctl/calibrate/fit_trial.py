"""One calibration trial: sample model parameters, simulate every target's trials on that model,
and score how far their features are from the targets.

The score is sum(weight * ((simulated - value) / scale)^2). Every trial runs the same seeds
(common random numbers: ``trial_seed(study seed, k)`` for k < ``seeds``), so two models are
compared on the same noise draws. A trial shares one simulated run among all the targets of
the same gait, parameters and seed.

A target file's nuisance parameters (``[nuisance.GAIT.SET]``: gait parameters the paper does
not give) are drawn with the model's, one value per trial for every seed of that set's runs;
the parameters each such set ran with are stored on the trial (``GAITS_ATTR``).

A model the simulation refuses (``ConfigError``: e.g. a physics step too coarse for its
damping) or that diverges (``SimulationError``) is a pruned trial, its reason in the trial's
``failure`` attribute: TPE ranks pruned trials below every finished one and steers away.
Anything else is a bug and fails loudly.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

from bertctl.core.calibration_targets import CalibrationTargets, Run
from bertctl.core.config import GaitConfig, load_gait
from bertctl.core.features import FEATURES, compute_feature
from bertctl.core.model import RobotModel
from bertctl.core.noise import NoiseSettings
from bertctl.errors import ConfigError, ModelError, SimulationError
from bertctl.optimize.objective import trial_seed
from bertctl.study.optuna_study import WORKER_ATTR, worker_id

if TYPE_CHECKING:
    import optuna

    from bertctl.robot.backend import Backend

__all__ = [
    "FAILURE_ATTR",
    "FEATURE_PREFIX",
    "GAITS_ATTR",
    "MODEL_ATTR",
    "CalibrationObjective",
    "Simulated",
    "base_result",
    "base_values",
    "calibration_error",
    "gait_parameters",
    "run_seeds",
    "sample_nuisance",
    "sample_parameters",
    "simulate_features",
    "simulate_model",
]

FEATURE_PREFIX = "feature:"  # user attribute "feature:<target label>": the simulated value
MODEL_ATTR = "model_parameters"  # every model parameter the trial set (fixed ones included)
FAILURE_ATTR = "failure"  # why a trial was pruned
GAITS_ATTR = "gait_parameters"  # "GAIT/SET" -> the five parameters it ran with (nuisance drawn)


class TrialLike(Protocol):
    """What ``sample_parameters`` needs of an Optuna trial (``optuna.Trial``, ``FixedTrial``)."""

    def suggest_float(self, name: str, low: float, high: float, *, log: bool = False) -> float: ...


@dataclass(frozen=True)
class Simulated:
    """What one model's simulation gave: each target's feature value (by label), and the trial
    time simulated and the wall time it took."""

    values: dict[str, float]
    sim_s: float
    wall_s: float


def sample_parameters(trial: TrialLike, targets: CalibrationTargets) -> dict[str, float]:
    """One draw of the searched parameters (search name -> value), log-scaled where asked."""
    return {p.name: trial.suggest_float(p.name, p.low, p.high, log=p.log) for p in targets.searched}


def sample_nuisance(trial: TrialLike, targets: CalibrationTargets) -> dict[str, float]:
    """One draw of the nuisance parameters (``GAIT/SET:NAME`` -> value), after the model's."""
    return {p.search_name: trial.suggest_float(p.search_name, p.low, p.high) for p in targets.nuisance}


def gait_parameters(targets: CalibrationTargets, nuisance: dict[str, float]) -> dict[str, dict[str, float]]:
    """``GAIT/SET`` -> the five parameters each set with nuisance parameters runs with."""
    return {
        f"{gait}/{name}": targets.run_params(_run_of(targets, gait, name), nuisance).as_dict()
        for gait, name in targets.nuisance_sets()
    }


def _run_of(targets: CalibrationTargets, gait: str, name: str) -> Run:
    return next(r for r in targets.runs() if (r.gait, r.params_name) == (gait, name))


def base_values(targets: CalibrationTargets, base: RobotModel) -> dict[str, float] | None:
    """The base model's values of the searched parameters (the calibration's first trial), with
    the named sets' own values of the nuisance parameters; None where one lies outside its range
    or a shared name's parameters differ in the base model."""
    values = {}
    sets = targets.nuisance_sets()
    for p in targets.nuisance:
        value = getattr(sets[(p.gait, p.params)], p.name)
        if not p.low <= value <= p.high:
            return None
        values[p.search_name] = value
    for entry in targets.searched:
        found = {getattr(base, name) for name in entry.model_names}
        value = found.pop()
        if found or not entry.low <= value <= entry.high:
            return None
        values[entry.name] = value
    return values


def run_seeds(run: Run, targets: CalibrationTargets, study_seed: int) -> list[int]:
    """The seeds ``run`` is simulated with: a recording's own, or the calibration's ``seeds``."""
    if run.seed is not None:
        return [run.seed]
    return [trial_seed(study_seed, k) for k in range(targets.seeds)]


def simulate_features(
    targets: CalibrationTargets,
    backend: Backend,
    study_seed: int,
    gaits: Callable[[str], GaitConfig] = load_gait,
    nuisance: dict[str, float] | None = None,
) -> Simulated:
    """Run every distinct trial setup of ``targets`` on ``backend`` (a model's simulation) and
    compute each target's feature, its seeds' values combined as the target asks
    (``Target.combine``: the mean, NaN where a seed leaves it undefined; or the median of the
    seeds that define it). ``nuisance``: the drawn nuisance parameters (none: each set's own
    values).

    Raises:
        SimulationError: the simulation diverged.
    """
    from bertctl.robot.trial import TrialSettings, run_trial

    values: dict[str, float] = {}
    sim_s, start = 0.0, time.perf_counter()
    for run in targets.runs():
        mine = [t for t in targets.targets if t.run == run]
        record = any(FEATURES[t.feature].needs_trajectory for t in mine)
        noise = None if run.noise else NoiseSettings.off()
        results = []
        params = targets.run_params(run, nuisance or {})
        for seed in run_seeds(run, targets, study_seed):
            result = run_trial(
                gaits(run.gait),
                params,
                backend,
                seed=seed,
                noise=noise,
                settings=TrialSettings(duration_s=run.duration_s),
                record=record,
            )
            sim_s += result.duration_s
            results.append((result.as_dict(), result.trajectory))
        for target in mine:
            per_seed = [compute_feature(target.feature, metrics, trajectory) for metrics, trajectory in results]
            values[target.label] = target.combine(per_seed)
    return Simulated(values, sim_s, time.perf_counter() - start)


def base_result(targets: CalibrationTargets, base: RobotModel, study_seed: int) -> dict[str, Any]:
    """The base model's score, with the target file's fixed parameters: ``values`` (each
    target's simulated feature), ``error``, ``sim_s`` and ``wall_s``; or ``failure`` where it
    cannot be scored."""
    try:
        model = base.with_parameters(targets.model_values({}))
    except ConfigError as exc:  # e.g. a fixed contact damping on the base's rigid contacts
        return {"failure": str(exc)}
    outcome = simulate_model(targets, model, study_seed)
    if isinstance(outcome, str):
        return {"failure": outcome}
    error = calibration_error(targets, outcome.values)
    return {"values": outcome.values, "error": error, "sim_s": outcome.sim_s, "wall_s": outcome.wall_s}


def calibration_error(targets: CalibrationTargets, values: dict[str, float]) -> float:
    """sum(weight * ((simulated - value) / scale)^2) over the targets (NaN if one is NaN)."""
    return float(sum(t.weight * t.error(values[t.label]) ** 2 for t in targets.targets))


class CalibrationObjective:
    """One calibration trial on the PyBullet simulation of ``base`` with the sampled parameters."""

    def __init__(self, targets: CalibrationTargets, base: RobotModel, study_seed: int) -> None:
        self.targets, self.base, self.study_seed = targets, base, study_seed
        self._gaits: dict[str, GaitConfig] = {}

    def gait(self, name: str) -> GaitConfig:
        """The gait's study file, read once per worker."""
        if name not in self._gaits:
            self._gaits[name] = load_gait(name)
        return self._gaits[name]

    def __call__(self, trial: optuna.Trial) -> float:
        import optuna

        sampled = sample_parameters(trial, self.targets)
        nuisance = sample_nuisance(trial, self.targets)
        if nuisance:
            trial.set_user_attr(GAITS_ATTR, gait_parameters(self.targets, nuisance))
        # ``worker`` marks a trial whose parameters are all chosen (bertctl.study.optuna_study)
        trial.set_user_attr(WORKER_ATTR, worker_id())
        values = self.targets.model_values(sampled)
        trial.set_user_attr(MODEL_ATTR, values)
        outcome: Simulated | str
        try:
            model = self.base.with_parameters(values)
        except ConfigError as exc:  # e.g. contact damping at a contact stiffness of 0
            outcome = str(exc)
        else:
            outcome = simulate_model(self.targets, model, self.study_seed, self.gait, nuisance)
        if isinstance(outcome, str):
            trial.set_user_attr(FAILURE_ATTR, outcome)
            raise optuna.TrialPruned(outcome)
        for label, value in outcome.values.items():
            trial.set_user_attr(f"{FEATURE_PREFIX}{label}", value)
        trial.set_user_attr("sim_s", outcome.sim_s)
        trial.set_user_attr("sim_wall_s", outcome.wall_s)
        return calibration_error(self.targets, outcome.values)


def simulate_model(
    targets: CalibrationTargets,
    model: RobotModel,
    study_seed: int,
    gaits: Callable[[str], GaitConfig] = load_gait,
    nuisance: dict[str, float] | None = None,
) -> Simulated | str:
    """``simulate_features`` on a simulation of ``model`` on its engine, or why the model cannot be
    scored: the simulation refuses it (``ConfigError``), it diverges (``SimulationError``), or a
    feature comes out undefined (NaN).

    Raises:
        ModelError: the URDF is missing or broken (every model would fail alike).
    """
    from bertctl.robot.factory import sim_backend

    try:
        backend = sim_backend(model=model)  # on the model's engine
    except ModelError:  # a missing or broken URDF is no property of the model: stop
        raise
    except ConfigError as exc:  # a model the physics step cannot hold
        return str(exc)
    try:
        simulated = simulate_features(targets, backend, study_seed, gaits, nuisance)
    except SimulationError as exc:
        return str(exc)
    finally:
        backend.close()
    undefined = [label for label, value in simulated.values.items() if not math.isfinite(value)]
    if undefined:
        return f"the simulated {undefined[0]} is undefined (NaN)"
    return simulated
