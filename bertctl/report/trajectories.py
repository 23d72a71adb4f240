"""Recorded trajectories of a candidate's episode, kept in ``bertctl_trajectories`` so that the
report's figures can be redrawn without simulating again.

A trajectory is the ``.npz`` bytes of one recorded episode (``run_trial(..., record=True)``):
its time series plus ``metrics_json``. It is keyed by study, candidate and seed; the seed is
``EVAL_SEED_BASE``, the first evaluation episode's, so the figures show an episode that
``evaluate`` also measured, on the robot model the study was optimized on (``study_model``).
"""

from __future__ import annotations

import datetime as dt
import io
import json
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from bertctl import __version__
from bertctl.core.config import GaitConfig
from bertctl.core.cpg import CpgParams
from bertctl.core.model import RobotModel
from bertctl.errors import DuplicateKeyError
from bertctl.study.storage import session_scope

if TYPE_CHECKING:
    import sqlalchemy as sa


__all__ = ["record_trajectory", "trajectory_of"]


def trajectory_of(
    engine: sa.Engine, study_name: str, candidate: str, seed: int, record: Callable[[], bytes]
) -> tuple[dict[str, np.ndarray], bool]:
    """The stored trajectory of ``candidate``, recorded with ``record`` (and stored) first if
    there is none.

    Returns:
        The arrays, and whether this call recorded them.

    Raises:
        StorageFault: the database failed while reading or writing.
    """
    blob = _stored(engine, study_name, candidate, seed)
    recorded = blob is None
    if blob is None:
        blob = record()
        _store(engine, study_name, candidate, seed, blob)
    with np.load(io.BytesIO(blob)) as arrays:
        return {k: arrays[k] for k in arrays.files}, recorded


def record_trajectory(
    gait: GaitConfig, params: CpgParams, seed: int, model: RobotModel | None = None, *, rigid: bool = False
) -> bytes:
    """Simulate one episode of ``params`` with ``seed`` on ``model`` (rigid joints with ``rigid``;
    a study's: ``bertctl.study.metadata.model_for_study``; None: the default model) and return
    its recorded ``.npz`` bytes.

    Raises:
        ConfigError: a model the physics step cannot hold.
        SimulationError: the simulation diverged.
    """
    from bertctl.robot.factory import sim_backend
    from bertctl.robot.trial import run_trial

    backend = sim_backend(model, rigid=rigid)
    try:
        result = run_trial(gait, params, backend, seed=seed, record=True)
    finally:
        backend.close()
    buffer = io.BytesIO()
    np.savez_compressed(buffer, metrics_json=np.array(json.dumps(result.as_dict())), **result.trajectory)
    return buffer.getvalue()


def _stored(engine: sa.Engine, study_name: str, candidate: str, seed: int) -> bytes | None:
    import sqlalchemy as sa

    from bertctl.study.schema import Trajectory

    with session_scope(engine) as session:
        row = session.scalar(
            sa.select(Trajectory).where(
                Trajectory.study_name == study_name, Trajectory.candidate == candidate, Trajectory.seed == seed
            )
        )
        return row.npz if row is not None else None


def _store(engine: sa.Engine, study_name: str, candidate: str, seed: int, blob: bytes) -> None:
    from bertctl.study.schema import Trajectory

    row = Trajectory(
        study_name=study_name,
        candidate=candidate,
        seed=seed,
        npz=blob,
        bertctl_version=__version__,
        created_at=dt.datetime.now(dt.UTC),
    )
    try:
        with session_scope(engine) as session:
            session.add(row)
    except DuplicateKeyError:
        pass  # another report recorded the same episode (same seed, same simulation) meanwhile
