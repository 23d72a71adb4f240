"""Parameter set files: a gait's five CPG parameters and where they came from, as TOML.

``bertctl export`` writes one (by default ``studies/params/<gait>-<study>-trial<N>.toml``);
``bertctl simulate --params FILE.toml`` and ``bertctl train-residual --cpg FILE.toml`` read it.
Like a study file it is data, never code, and unknown keys are rejected::

    [param_set]
    gait = "trot"
    name = "trot-trot-trial12"

    [params]                       # all five, SI units in their names
    ground_clearance_m = 0.021
    ...

    [provenance]                   # what it was exported from (informative)
    study = "trot"
    storage = "sqlite:////.../studies/bertctl.db"
    trial = 12
    value = 0.312
    ...

    [provenance.evaluation]        # the trial's evaluate episodes, if it has any
    episodes = 5
    objective_mean = 0.298
    ...

``resolve_params`` reads what ``--params`` names: such a file, or a named set of the gait's own
study file (``hand-tuned``, or a ``[param_sets.NAME]`` table: ``GaitConfig.named_params``).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bertctl.core.atomic_file import atomic_write
from bertctl.core.config import GaitConfig
from bertctl.core.cpg import CpgParams
from bertctl.core.paths import studies_dir
from bertctl.core.toml_fields import read_toml
from bertctl.errors import ConfigError

__all__ = [
    "PARAM_FILE_SUFFIX",
    "ParamSet",
    "default_param_path",
    "is_param_file",
    "load_param_set",
    "param_set_toml",
    "parse_param_set",
    "resolve_params",
    "write_param_set",
]

PARAM_FILE_SUFFIX = ".toml"
PARAM_SET_NAME_MAX = 200
_NAME = re.compile(rf"[A-Za-z0-9][A-Za-z0-9._-]{{0,{PARAM_SET_NAME_MAX - 1}}}")
_TOP_KEYS = {"param_set", "params", "provenance"}
_HEADER_KEYS = {"gait", "name"}
# What [provenance] may hold (all optional): the export's facts, never read back as settings.
_PROVENANCE_KEYS = {
    "source",  # a calibration's identified gait values: "identified by calibration study ..."
    "base_set",  # ... the named set the values not identified come from
    "identified",  # ... each identified parameter's range and its source
    "study",
    "storage",
    "trial",
    "value",
    "metric",
    "sim_seed",
    "chosen_by",
    "evaluation",
    "bertctl_version",
    "created_at",
}
_EVALUATION_KEYS = {
    "candidate",
    "episodes",
    "objective_mean",
    "objective_low",
    "objective_high",
    "speed_mps_mean",
    "falls",
    "most_reliable",
}
_COMMENT = (
    "# A bertctl parameter set: run it with `bertctl simulate --params {path}`,\n"
    "# or put a policy on it with `bertctl train-residual --cpg {path}`.\n\n"
)


@dataclass(frozen=True)
class ParamSet:
    """A gait's five CPG parameters under a name, with where they came from.

    Attributes:
        gait: the gait they are for (a study file ``studies/<gait>.toml``).
        name: the set's name (letters, digits, ``.``, ``_``, ``-``), the file's stem by default.
        params: the five parameters.
        provenance: what they were exported from (``_PROVENANCE_KEYS``); informative only.
        source: the file they were read from (None for a set not read from a file).
    """

    gait: str
    name: str
    params: CpgParams
    provenance: dict[str, Any] = field(default_factory=dict, hash=False)
    source: Path | None = None

    def __post_init__(self) -> None:
        for what, text in (("gait", self.gait), ("name", self.name)):
            if not isinstance(text, str) or not _NAME.fullmatch(text):
                raise ConfigError(
                    f"parameter set {what} {_shown(text)}: use letters, digits, '.', '_' and '-' "
                    f"(at most {PARAM_SET_NAME_MAX})"
                )
        _check_keys(self.provenance, _PROVENANCE_KEYS, "[provenance]", self.source)
        evaluation = self.provenance.get("evaluation")
        if evaluation is None:  # none: not evaluated (left out of the file)
            return
        if not isinstance(evaluation, dict):
            raise ConfigError(f"{_where(self.source)}[provenance] evaluation must be a table")
        _check_keys(evaluation, _EVALUATION_KEYS, "[provenance.evaluation]", self.source)


def is_param_file(text: str) -> bool:
    """Whether ``--params`` / ``--cpg`` text names a parameter set file (it ends in ``.toml``)
    rather than a set's or a candidate's name."""
    return text.lower().endswith(PARAM_FILE_SUFFIX)


def resolve_params(gait: GaitConfig, source: str | ParamSet | None) -> CpgParams:
    """The parameters ``--params SOURCE`` names for ``gait``: a named set of its study file
    (``hand-tuned``, the default, or a ``[param_sets.NAME]``), a parameter set already read
    (``ParamSet``: the CLI reads ``--params FILE.toml`` once, where it is parsed), or a
    parameter set file (``.toml``) to read.

    Raises:
        UnknownNameError: the gait has no set of that name.
        ConfigError: a missing or broken file, or one of another gait.
    """
    if source is None:
        return gait.hand_tuned
    if isinstance(source, str) and not is_param_file(source):
        return gait.named_params(source)
    param_set = source if isinstance(source, ParamSet) else load_param_set(source)
    if param_set.gait != gait.name:
        shown = param_set.source or param_set.name
        raise ConfigError(f"{shown} holds parameters of the {param_set.gait} gait, not of {gait.name}")
    return param_set.params


def default_param_path(name: str) -> Path:
    """Where ``bertctl export`` writes the set ``name`` by default: ``studies/params/<name>.toml``."""
    return studies_dir() / "params" / f"{name}{PARAM_FILE_SUFFIX}"


def load_param_set(path: str | Path) -> ParamSet:
    """Read and validate a parameter set file.

    Raises:
        ConfigError: no such file, not TOML, a missing or unknown key, a value out of range.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"no parameter set file {path}")
    return parse_param_set(read_toml(path, f"{path}: not a readable TOML file"), path)


def parse_param_set(data: dict[str, Any], source: Path | None = None) -> ParamSet:
    """Validate the parsed TOML of a parameter set file.

    Raises:
        ConfigError: a missing or unknown key, a value out of range.
    """
    _check_keys(data, _TOP_KEYS, "the file", source)
    header = _required_table(data, "param_set", source)
    _check_keys(header, _HEADER_KEYS, "[param_set]", source)
    missing = sorted(_HEADER_KEYS - set(header))
    if missing:
        raise ConfigError(f"{_where(source)}[param_set] needs {missing[0]!r}")
    table = _required_table(data, "params", source)
    try:
        params = CpgParams.from_mapping(table)
    except ConfigError as exc:
        raise type(exc)(f"{_where(source)}[params] {exc}") from None
    provenance = data.get("provenance", {})
    if not isinstance(provenance, dict):
        raise ConfigError(f"{_where(source)}provenance must be a table [provenance]")
    return ParamSet(header["gait"], header["name"], params, provenance, source)


def param_set_toml(param_set: ParamSet, shown_path: str = "FILE.toml") -> str:
    """The file's text: a comment on how to use it, then the tables (None values left out)."""
    import tomli_w

    data = {
        "param_set": {"gait": param_set.gait, "name": param_set.name},
        "params": param_set.params.as_dict(),
        "provenance": _without_none(param_set.provenance),
    }
    return _COMMENT.format(path=shown_path) + tomli_w.dumps(data)


def write_param_set(param_set: ParamSet, path: str | Path) -> Path:
    """Write ``param_set`` to ``path`` atomically (a crash leaves the old file or the new one),
    creating its folder; returns the path.

    Raises:
        ConfigError: the path is a folder, or the file cannot be written.
    """
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{path} is a folder: give a file name ending in {PARAM_FILE_SUFFIX}")
    if not is_param_file(path.name):
        raise ConfigError(f"a parameter set file ends in {PARAM_FILE_SUFFIX}, not {path.name!r}")
    text = param_set_toml(param_set, _shown_path(path))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        return atomic_write(path, lambda handle: handle.write(text.encode("utf-8")))
    except OSError as exc:
        raise ConfigError(f"cannot write {path}: {exc.strerror or exc}") from None


def _shown_path(path: Path) -> str:
    """The path as the file's comment shows it: relative to the working folder where it lies below it."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _without_none(data: dict[str, Any]) -> dict[str, Any]:
    """TOML has no null: leave out None and non-finite values (nested tables too)."""
    kept: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, dict):
            value = _without_none(value)
        if value is None or (isinstance(value, float) and not math.isfinite(value)):
            continue
        kept[key] = value
    return kept


def _required_table(data: dict[str, Any], key: str, source: Path | None) -> dict[str, Any]:
    table = data.get(key)
    if not isinstance(table, dict):
        raise ConfigError(f"{_where(source)}missing table [{key}]")
    return table


def _check_keys(table: dict[str, Any], allowed: set[str], where: str, source: Path | None) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(f"{_where(source)}unknown key {unknown[0]!r} in {where}")


def _where(source: Path | None) -> str:
    return f"{source}: " if source is not None else ""


def _shown(text: object, limit: int = 40) -> str:
    shown = repr(text)
    return shown if len(shown) <= limit else f"{shown[:limit]}... ({len(shown)} characters)"
