"""Errors raised by bertctl; the CLI maps each class to an exit code."""

from __future__ import annotations

__all__ = [
    "BertctlError",
    "ConfigError",
    "DuplicateKeyError",
    "InterruptError",
    "ModelError",
    "SimulationError",
    "StorageError",
    "StorageFault",
    "StudyError",
    "UnknownNameError",
]


class BertctlError(Exception):
    """Base class of every error bertctl raises on purpose.

    ``exit_code`` is what the CLI exits with; 2 means the user's input was wrong.
    """

    exit_code: int = 2


class ConfigError(BertctlError):
    """A configuration value or file is invalid (out of range, unknown key, broken TOML)."""


class UnknownNameError(ConfigError):
    """A name (gait, parameter, pattern) is not one bertctl knows."""


class ModelError(ConfigError):
    """The robot model (URDF) is missing or unusable."""


class SimulationError(BertctlError):
    """The simulation diverged (non-finite state); the run's result is not usable."""

    exit_code = 1


class StorageError(BertctlError):
    """The storage cannot be used as given: a bad URL, a missing folder, a corrupt, foreign or
    read-only file, an unreachable server. Bad input: nothing was written."""


class StorageFault(BertctlError):  # noqa: N818 - a fault, as HardwareFault
    """The storage failed while a command was running: a lock held past the timeout, a full
    disk, a connection lost. What was committed before stays."""

    exit_code = 1


class DuplicateKeyError(StorageFault):
    """A row's key was taken by another process meanwhile (``session_scope`` raises it so that
    the caller can pick another key)."""


class StudyError(ConfigError):
    """A study is missing, empty, or does not fit the request (another gait, too few trials)."""


class InterruptError(BertctlError):
    """The user stopped a long command (Ctrl-C, SIGTERM); what was finished is stored."""

    exit_code = 130
