"""One optimization trial: its seeds, the sampler that proposes its parameters, and the
objective that runs them on a backend and stores every metric on the trial."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from bertctl.core.config import GaitConfig
from bertctl.errors import ConfigError
from bertctl.hardware.client import HardwareFault
from bertctl.hardware.protocol import DriverLostError
from bertctl.study.optuna_study import FAULT_ATTR, WORKER_ATTR, worker_id

if TYPE_CHECKING:
    import optuna

    from bertctl.robot.backend import Backend


__all__ = ["MAX_SEED", "SAMPLERS", "Objective", "make_sampler", "sampler_seed", "trial_seed"]

SAMPLERS: tuple[str, ...] = ("tpe", "cmaes", "random")
# Trial seeds are seed * 1_000_003 + trial number: below evaluate's 10**12 for any seed up to this.
MAX_SEED = 100_000


def trial_seed(study_seed: int, trial_number: int) -> int:
    """The simulation seed of trial ``trial_number``: reproducible, distinct per trial."""
    return study_seed * 1_000_003 + trial_number


def sampler_seed(seed: int, trials_stored: int, worker: int = 0) -> int:
    """The sampler's seed for a run that starts with ``trials_stored`` trials in the study.

    A resumed study must not restart the sampler's random stream, or its random draws (all of
    random search, TPE's first trials) would repeat the earlier ones; the same history still
    gives the same seed, so a resumed run stays reproducible.
    """
    import numpy as np

    return int(np.random.SeedSequence([seed, trials_stored, worker]).generate_state(1)[0])


def make_sampler(name: str, seed: int, gait: GaitConfig | None = None) -> optuna.samplers.BaseSampler:
    """The Optuna sampler called ``name``, seeded (``cmaes`` starts from ``gait``'s hand-tuned
    parameters, so it needs one; ``bertctl calibrate`` uses ``tpe`` and ``random``)."""
    import optuna

    if name == "tpe":
        return optuna.samplers.TPESampler(seed=seed, multivariate=True)
    if name == "cmaes":
        if gait is None:
            raise ConfigError("the cmaes sampler starts from a gait's hand-tuned parameters: give the gait")
        x0 = gait.search_space.searched_values(gait.hand_tuned)
        return optuna.samplers.CmaEsSampler(seed=seed, x0=x0, warn_independent_sampling=False)
    return optuna.samplers.RandomSampler(seed=seed)


class Objective:
    """One trial: sample parameters, run them on the backend, store every metric on the trial."""

    def __init__(self, gait: GaitConfig, backend: Backend, study_seed: int) -> None:
        self.gait, self.backend, self.study_seed = gait, backend, study_seed

    def __call__(self, trial: optuna.Trial) -> float:
        from bertctl.robot.trial import run_trial

        params = self.gait.search_space.sample(trial)
        # ``worker`` marks a trial whose parameters are all chosen: if its process dies, they
        # run again as they were (a trial killed before has a heartbeat, and Optuna retries it)
        trial.set_user_attr(WORKER_ATTR, worker_id())
        trial.set_user_attr("backend", self.backend.name)
        seed = trial_seed(self.study_seed, trial.number)
        try:
            result = run_trial(self.gait, params, self.backend, seed=seed)
        except (HardwareFault, DriverLostError) as fault:
            # not the gait's doing: the trial fails and its parameters are tried again
            trial.set_user_attr(FAULT_ATTR, getattr(fault, "kind", "driver_lost"))
            raise
        if self.backend.name == "hardware" and not math.isfinite(result.objective):
            # the last line behind the client's checks: a driver's numbers that measure no number
            trial.set_user_attr(FAULT_ATTR, "driver_protocol")
            raise HardwareFault("driver_protocol", f"the trial measured {result.objective!r} from the driver's numbers")
        metrics = result.as_dict()
        for key in ("gait", "params", "seed", "deterministic"):
            metrics.pop(key)
        metrics["sim_seed"] = seed
        metrics["all_params"] = params.as_dict()  # fixed parameters included
        for key, value in metrics.items():
            trial.set_user_attr(key, value)
        return result.objective
