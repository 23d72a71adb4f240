"""What bertctl knows about a study besides its trials: the configuration it ran with (the
study file, the robot model), its command history, and the candidate ``evaluate`` found most
reliable.

They live in bertctl's tables, keyed by the study's name: ``bertctl_study_meta`` (one JSON
value per key) and ``bertctl_invocations`` (one row per command, so that commands running at
once never lose each other's entry). The study itself carries one short attribute,
``bertctl_gait``, so ``optuna studies`` and optuna-dashboard show a line, not a study file.

Files written before schema 3 kept these as study attributes (``bertctl_config``,
``bertctl_invocations``, ``bertctl_version``, ``bertctl_optimized_cpg``). The first write of
this version moves them into the tables (``create_tables``); every reader here falls back to
them in a file this version never wrote to.
"""

from __future__ import annotations

import datetime as dt
import json
from dataclasses import asdict
from typing import TYPE_CHECKING, Any

import sqlalchemy as sa

from bertctl import __version__
from bertctl.core.config import GaitConfig
from bertctl.core.model import LEGACY_MODEL, RobotModel, load_model, model_from_dict
from bertctl.core.model_fields import STORED_ONLY_IF_CHANGED
from bertctl.errors import ConfigError, DuplicateKeyError
from bertctl.study.optuna_access import engine_of
from bertctl.study.schema import CONFIG_KEY, LEGACY_ATTRS, OPTIMIZED_KEY, Invocation, StudyMeta, replace_study_fact
from bertctl.study.sessions import session_scope
from bertctl.study.trial_rows import UNREADABLE_ERRORS, unreadable_row

if TYPE_CHECKING:
    import optuna

__all__ = [
    "CONFIG_KEY",
    "LEGACY_ATTRS",
    "OPTIMIZED_KEY",
    "check_model",
    "invocations_of",
    "model_for_study",
    "optimized_cpg",
    "provenance",
    "record_invocation",
    "set_optimized_cpg",
    "start_invocation",
    "study_config",
    "study_invocations",
    "study_model",
    "update_invocation",
]

_HISTORY_ATTR = "bertctl_invocations"


def provenance(gait: GaitConfig, robot: dict[str, Any]) -> dict[str, Any]:
    """What a study records about its configuration: the gait file and the robot model."""
    return {
        "gait": gait.name,
        "pattern": gait.pattern,
        "objective": gait.objective,
        "hand_tuned": gait.hand_tuned.as_dict(),
        "pronk_weights": asdict(gait.pronk_weights),
        "search_space": gait.search_space.as_dict(),
        "study_file": gait.source.read_text(encoding="utf-8"),
        "robot": robot,
    }


def record_invocation(
    study: optuna.Study, command_line: str, config: dict[str, Any] | None, extra: dict[str, Any]
) -> None:
    """Add this command to the study's history (a row of its own), with the version it ran
    with; ``config``, where given, becomes the study's configuration.

    Raises:
        StorageError, StorageFault: the database refused the write.
    """
    engine = engine_of(study)
    start_invocation(engine, study.study_name, command_line, extra)
    if config is not None:
        _put(engine, study.study_name, CONFIG_KEY, config)


def start_invocation(
    engine: sa.Engine, study_name: str, command_line: str, details: dict[str, Any], started: dt.datetime | None = None
) -> int:
    """Add a command to ``study_name``'s history (its own row, this version; ``started``: when
    the command began, default now) and return the row's id, which ``update_invocation`` takes
    while the command runs on.

    Raises:
        StorageError, StorageFault: the database refused the write.
    """
    row = Invocation(
        study_name=study_name,
        command_line=command_line,
        bertctl_version=__version__,
        started_at=(started or dt.datetime.now(dt.UTC)).isoformat(timespec="seconds"),
        details_json=json.dumps(details),
    )
    with session_scope(engine) as session:
        session.add(row)
        session.flush()
        return int(row.id)


def update_invocation(engine: sa.Engine, invocation_id: int, details: dict[str, Any]) -> None:
    """Replace the details of the history row ``start_invocation`` returned (one command's own
    row: no other process writes it).

    Raises:
        StorageError, StorageFault: the database refused the write.
    """
    with session_scope(engine) as session:
        row = session.get(Invocation, invocation_id)
        if row is not None:
            row.details_json = json.dumps(details)


def set_optimized_cpg(study: optuna.Study, optimized: dict[str, Any]) -> None:
    """Record the candidate ``evaluate`` found most reliable (``optimized_cpg`` reads it)."""
    _put(engine_of(study), study.study_name, OPTIMIZED_KEY, optimized)


def optimized_cpg(study: optuna.Study) -> dict[str, Any] | None:
    """The candidate ``evaluate`` found most reliable, as the study attribute
    ``bertctl_optimized_cpg`` held it (``candidate``, ``trial_number``, ``params``,
    ``mean_objective``, ``episodes``), or None before any evaluation."""
    return _fact(study, OPTIMIZED_KEY)


def study_config(study: optuna.Study) -> dict[str, Any]:
    """The configuration the study was last optimized with (``provenance``); {} if none."""
    return _fact(study, CONFIG_KEY) or {}


def study_model(study: optuna.Study) -> tuple[RobotModel, bool] | None:
    """The robot model the study was last optimized on, rebuilt from its provenance (never read
    from the model file again), and whether its joints were rigid. A study optimized before
    bertctl stored models ran on ``nominal``; None for a study with no provenance.

    Raises:
        ConfigError, UnknownNameError: the stored model is broken (or a later bertctl's).
    """
    robot = study_config(study).get("robot")
    if not isinstance(robot, dict):
        return None
    stored = robot.get("model")
    model = model_from_dict(stored) if isinstance(stored, dict) else load_model(LEGACY_MODEL)
    actuator = robot.get("actuator")
    rigid = isinstance(actuator, dict) and bool(actuator.get("rigid", False))
    return model, rigid


def model_for_study(
    study: optuna.Study, requested: RobotModel | None = None, rigid: bool | None = None, engine: str | None = None
) -> tuple[RobotModel, bool]:
    """The robot model (and rigid flag) a command that continues ``study`` runs on: the one it
    was optimized on (``study_model``; ``nominal`` for a study with no provenance). ``requested``
    (``--model``), ``rigid`` and ``engine`` (``--engine``, on ``requested`` or on the study's
    model), where given, must be that one.

    Raises:
        ConfigError: they are not (``study X was optimized on model A, not B``).
        UnknownNameError: an unknown engine.
    """
    stored = study_model(study) or (load_model(LEGACY_MODEL), False)  # before models were stored
    if engine is not None:
        requested = (requested or stored[0]).with_engine(engine)
    check_model(f"study {study.study_name} was optimized", stored, requested, rigid)
    return stored


def check_model(where: str, stored: tuple[RobotModel, bool], requested: RobotModel | None, rigid: bool | None) -> None:
    """Refuse a model (or rigid flag) other than the one a study was optimized on (or a run
    trained on): its name, then the joints, then each parameter.

    Args:
        where: what ran on ``stored``, the start of the message (``study trot was optimized``).
        stored: that model, and whether its joints were rigid.
        requested: the model asked for (None: any).
        rigid: the joints asked for (None: any).

    Raises:
        ConfigError: one line naming the difference.
    """
    model, was_rigid = stored
    if requested is not None and requested.name != model.name:
        raise ConfigError(f"{where} on model {model.name}, not {requested.name}")
    if rigid is not None and rigid != was_rigid:
        joints = {True: "rigid joints", False: "springs"}
        raise ConfigError(f"{where} with {joints[was_rigid]}, not {joints[rigid]}")
    if requested is None:
        return
    # a field stored only where it is not its default (``STORED_ONLY_IF_CHANGED``) is its default
    # where either side left it out: ``engine=pybullet`` against ``mujoco`` is refused both ways
    stored_values, asked_values = model.as_dict(), requested.as_dict()
    names = list(asked_values) + [n for n in stored_values if n not in asked_values]
    for name in (n for n in names if n not in ("name", "description")):  # in the model's order
        have = stored_values.get(name, STORED_ONLY_IF_CHANGED.get(name))
        asked = asked_values.get(name, STORED_ONLY_IF_CHANGED.get(name))
        if have != asked:
            raise ConfigError(f"{where} on model {model.name} with {name}={_shown(have)}, not {_shown(asked)}")


def _shown(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value).lower()


def study_invocations(study: optuna.Study) -> list[dict[str, Any]]:
    """Every command that wrote to the study, oldest first, as the study attribute
    ``bertctl_invocations`` held them (``command_line``, ``bertctl_version``, ``started_at``
    and the command's options)."""
    history = list(study.user_attrs.get(_HISTORY_ATTR, []))  # not moved yet: older than any row
    return history + invocations_of(engine_of(study), study.study_name)


def invocations_of(engine: sa.Engine, study_name: str) -> list[dict[str, Any]]:
    """The rows of ``study_name``'s history in bertctl's table, oldest first (none before the
    table exists)."""
    if not sa.inspect(engine).has_table(Invocation.__tablename__):
        return []
    with session_scope(engine) as session:
        query = sa.select(Invocation).where(Invocation.study_name == study_name).order_by(Invocation.id)
        return [row.as_dict() for row in session.scalars(query)]


def _fact(study: optuna.Study, key: str) -> Any | None:
    engine = engine_of(study)
    if sa.inspect(engine).has_table(StudyMeta.__tablename__):
        with session_scope(engine) as session:
            row = session.get(StudyMeta, (study.study_name, key))
            if row is not None:
                return _decoded(study.study_name, key, row.value_json)
    legacy = {moved: attr for attr, moved in LEGACY_ATTRS.items()}[key]
    try:
        return study.user_attrs.get(legacy)
    except UNREADABLE_ERRORS as exc:
        raise unreadable_row(study.study_name, "a study attribute", exc) from None


def _decoded(study_name: str, key: str, value_json: str) -> Any:
    """A fact's JSON, decoded.

    Raises:
        StorageError: it is not JSON, or nested past Python's recursion limit.
    """
    try:
        return json.loads(value_json)
    except (ValueError, RecursionError) as exc:
        raise unreadable_row(study_name, f"{StudyMeta.__tablename__} {key!r}", exc) from None


def _put(engine: sa.Engine, study_name: str, key: str, value: Any) -> None:
    """Replace one fact; of two processes writing it at once, the later one wins."""
    for attempt in range(3):
        try:
            with session_scope(engine) as session:
                replace_study_fact(session, study_name, key, value)
            return
        except DuplicateKeyError:  # PostgreSQL: the other process inserted it meanwhile
            if attempt == 2:
                raise
