"""The stiffness sweep: several studies of one gait, each optimized on a robot with other springs,
and their best trials' phase durations against the spring stiffness k.

The paper's claim that good gaits match the robot's natural dynamics predicts shorter optimal
phases for stiffer springs (a spring-mass period scales as 1/√k). Each study's k comes from its
provenance (``study_config(study)["robot"]``: ``model.stiffness_nm_per_rad``, else
``actuator.stiffness_nm_per_rad``; ``actuator.rigid`` marks the rigid ablation). The figure
(``sweep.png``, ``sweep.svg``) plots the best trial's swing and stance durations (``pi / omega``)
and speed against k on a log axis, rigid studies at the right end; ``sweep.json`` holds the
rows and the fitted exponents of duration against k (-0.5 would be the natural period's).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from bertctl.core.number import is_finite_number
from bertctl.errors import ConfigError, StudyError

if TYPE_CHECKING:
    from optuna.storages import RDBStorage

__all__ = ["SweepRequest", "SweepResult", "SweepRow", "build_sweep", "fitted_exponent", "render_sweep", "stiffness_of"]


@dataclass(frozen=True)
class SweepRequest:
    """The studies of one sweep: named (``studies``) or all those whose name starts with
    ``prefix``; one of the two."""

    studies: tuple[str, ...] = ()
    prefix: str | None = None
    storage: str | None = None
    out: Path = Path("report")

    def __post_init__(self) -> None:
        if bool(self.studies) == (self.prefix is not None):
            raise ConfigError("give the sweep's studies (--sweep A,B,...) or a prefix (--sweep-prefix), one of the two")
        if self.prefix is not None and not self.prefix.strip():
            raise ConfigError("--sweep-prefix is empty: give the start of the sweep's study names")
        for name in self.studies:
            if not name.strip():
                raise ConfigError("--sweep holds an empty study name: give names separated by commas")
        if len(set(self.studies)) != len(self.studies):
            raise ConfigError("--sweep names a study twice")


@dataclass(frozen=True)
class SweepRow:
    """One study of the sweep: its springs and its best trial (Optuna's)."""

    study: str
    gait: str
    stiffness_nm_per_rad: float | None  # None for a rigid study
    rigid: bool
    best_trial: int
    best_value: float
    swing_s: float
    stance_s: float
    speed_mps: float | None
    trials: int

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able data."""
        return asdict(self)


@dataclass
class SweepResult:
    """What the sweep wrote, and what it found."""

    out: Path
    rows: list[SweepRow]
    objective: str
    swing_exponent: float | None
    stance_exponent: float | None
    paper_stiffness_nm_per_rad: float
    files: list[Path] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able data (``sweep.json``)."""
        return {
            "gait": self.rows[0].gait,
            "objective": self.objective,
            "rows": [r.as_dict() for r in self.rows],
            "swing_exponent": self.swing_exponent,
            "stance_exponent": self.stance_exponent,
            "paper_stiffness_nm_per_rad": self.paper_stiffness_nm_per_rad,
            "files": [str(f) for f in self.files],
        }


def stiffness_of(config: dict[str, Any]) -> tuple[float | None, bool] | None:
    """(k, rigid) from a study's provenance; k is None for a rigid study. None where the
    provenance says neither."""
    robot = config.get("robot") if isinstance(config.get("robot"), dict) else {}
    parts = [robot.get(name) if isinstance(robot.get(name), dict) else {} for name in ("model", "actuator")]
    if robot.get("rigid") is True or any(part.get("rigid") is True for part in parts):
        return None, True
    for part in parts:
        k = part.get("stiffness_nm_per_rad")
        if is_finite_number(k) and k > 0:
            return float(k), False
    return None


def fitted_exponent(stiffness_nm_per_rad: Sequence[float], durations_s: Sequence[float]) -> float | None:
    """The slope of log(duration) against log(k), least squares; None with fewer than two
    distinct k (or a duration that is not positive)."""
    k, t = np.asarray(stiffness_nm_per_rad, dtype=float), np.asarray(durations_s, dtype=float)
    if len(set(k.tolist())) < 2 or np.any(t <= 0) or not np.all(np.isfinite(t)):
        return None
    return float(np.polyfit(np.log(k), np.log(t), 1)[0])


def build_sweep(request: SweepRequest) -> SweepResult:
    """Write ``sweep.png``, ``sweep.svg`` and ``sweep.json`` of the requested studies into
    ``request.out``.

    Raises:
        StudyError: a study is missing, has no finished trial or no stiffness in its
            provenance; the studies are of several gaits; fewer than two studies.
        StorageError, StorageFault: missing or broken storage.
        ConfigError: ``out`` cannot be written.
    """
    from bertctl.report.build import prepare_out, read_errors
    from bertctl.report.paper import load_paper_results
    from bertctl.study.storage import opened_storage, resolve_storage_url

    url = resolve_storage_url(request.storage, must_exist=True)
    with opened_storage(url, heartbeat=False, create=False, check_schema=False) as storage, read_errors(url):
        names = _names(storage, request)
        loaded = [_row(storage, name) for name in names]
    rows = [row for row, _ in loaded]
    if len({r.gait for r in rows}) > 1:
        gaits = ", ".join(f"{r.study} ({r.gait})" for r in rows)
        raise StudyError(f"a sweep compares studies of one gait; these are of several: {gaits}")
    if len(rows) < 2:
        raise StudyError(f"a sweep needs at least two studies; got {', '.join(names)}")
    rows.sort(key=lambda r: (r.rigid, r.stiffness_nm_per_rad or 0.0, r.study))
    springs = [r for r in rows if not r.rigid]
    ks = [r.stiffness_nm_per_rad or 0.0 for r in springs]
    result = SweepResult(
        out=prepare_out(Path(request.out)),
        rows=rows,
        objective=loaded[0][1],
        swing_exponent=fitted_exponent(ks, [r.swing_s for r in springs]),
        stance_exponent=fitted_exponent(ks, [r.stance_s for r in springs]),
        paper_stiffness_nm_per_rad=load_paper_results().stiffness_nm_per_rad,
    )
    _draw(result)
    path = result.out / "sweep.json"
    result.files.append(path)
    path.write_text(json.dumps(result.as_dict(), indent=1, allow_nan=False), encoding="utf-8")
    return result


def _names(storage: RDBStorage, request: SweepRequest) -> list[str]:
    from bertctl.study.optuna_access import study_names

    names = sorted(study_names(storage))  # the studies table alone: one bad attribute hides no study
    if request.prefix is not None:
        chosen = [n for n in names if n.startswith(request.prefix)]
        if not chosen:
            raise StudyError(f"no study name starts with {request.prefix!r}; studies: {', '.join(names) or 'none'}")
        return chosen
    for name in request.studies:
        if name not in names:
            raise StudyError(f"no study {name!r} in this storage; studies: {', '.join(names) or 'none'}")
    return list(request.studies)


def _row(storage: RDBStorage, name: str) -> tuple[SweepRow, str]:
    """One study's row, and its objective."""
    from bertctl.report.history import finished_trials
    from bertctl.study.metadata import study_config
    from bertctl.study.optuna_study import GAIT_ATTR, load_existing_study

    study = load_existing_study(storage, name)  # a row Optuna cannot decode: one line, exit 2
    gait = study.user_attrs.get(GAIT_ATTR)
    if gait is None:
        raise StudyError(f"study {name!r} was not made by bertctl optimize")
    finished = finished_trials(storage, study)
    if not finished:
        raise StudyError(f"study {name!r} has no finished trial yet; nothing to sweep")
    config = study_config(study)
    springs = stiffness_of(config)
    if springs is None:
        raise StudyError(f"study {name!r} has no spring stiffness in its provenance (robot.model or robot.actuator)")
    best = study.best_trial
    params = {**config.get("hand_tuned", {}), **best.params, **best.user_attrs.get("all_params", {})}
    missing = [p for p in ("omega_swing_radps", "omega_stance_radps") if p not in params]
    if missing:
        raise StudyError(f"study {name!r}: its best trial, trial-{best.number}, has no {missing[0]}")
    speed = best.user_attrs.get("speed_mps")
    row = SweepRow(
        study=name,
        gait=gait,
        stiffness_nm_per_rad=springs[0],
        rigid=springs[1],
        best_trial=best.number,
        best_value=float(best.value),
        swing_s=math.pi / float(params["omega_swing_radps"]),
        stance_s=math.pi / float(params["omega_stance_radps"]),
        speed_mps=float(speed) if isinstance(speed, (int, float)) else None,
        trials=len(finished),
    )
    return row, str(config.get("objective", "forward_speed"))


def _draw(result: SweepResult) -> None:
    from bertctl.report import plots

    rows = result.rows
    panels: list[tuple[str, Sequence[float | None], bool]] = [
        ("best swing duration (s)", [r.swing_s for r in rows], True),
        ("best stance duration (s)", [r.stance_s for r in rows], True),
        ("best trial's speed (m/s)", [r.speed_mps for r in rows], False),
    ]
    if result.objective != "forward_speed":
        panels.append((f"best value ({result.objective})", [r.best_value for r in rows], False))
    fig = plots.stiffness_sweep(
        [r.stiffness_nm_per_rad for r in rows],
        panels,
        f"Stiffness sweep: {rows[0].gait}, the best trial of each study",
        result.paper_stiffness_nm_per_rad,
    )
    result.files += plots.save(fig, result.out, "sweep")


def render_sweep(result: SweepResult) -> str:
    """The sweep's rows as a Markdown table, and the fitted exponents under it."""
    from tabulate import tabulate

    from bertctl.core.stats import significant

    headers = ["study", "k (Nm/rad)", "best trial", "best value", "swing (s)", "stance (s)", "speed (m/s)", "trials"]
    rows = [
        [r.study, "rigid" if r.rigid else significant(r.stiffness_nm_per_rad), f"trial-{r.best_trial}",
         significant(r.best_value), significant(r.swing_s), significant(r.stance_s), significant(r.speed_mps),
         str(r.trials)]
        for r in result.rows
    ]  # fmt: skip
    lines = [tabulate(rows, headers=headers, tablefmt="pipe", disable_numparse=True), ""]
    for what, exponent in (("swing", result.swing_exponent), ("stance", result.stance_exponent)):
        shown = "— (needs two spring stiffnesses)" if exponent is None else significant(exponent)
        lines.append(f"- {what} duration ∝ k^{shown} (a natural period: k^-0.5)")
    return "\n".join(lines)
